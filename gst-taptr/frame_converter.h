/* Frame conversion of the taptr element: each input frame to RGB at the
 * model's input size (scaled and colour-converted in one pass, bilinear,
 * no dithering) and, when asked, to gray at the frame's own size for the
 * refinement's second alignment. Owns its GstVideoConverters and buffers. */
#pragma once

#include <gst/video/video.h>

#include <torch/torch.h>

namespace gsttaptr {

class FrameConverter {
 public:
  FrameConverter(int model_width, int model_height);
  ~FrameConverter();
  FrameConverter(const FrameConverter&) = delete;
  FrameConverter& operator=(const FrameConverter&) = delete;

  /* For frames described by `in`. gray_detail: also gray at the frame's size
   * when the frame is larger than the model input (in either direction).
   * Throws std::runtime_error if the format cannot be converted; the
   * previous configuration then stays. A gray converter that cannot be made
   * leaves gray() undefined (warned by the caller via has_gray()). */
  void configure(const GstVideoInfo& in, bool gray_detail);
  bool configured() const { return rgb_converter_ != nullptr; }
  const GstVideoInfo& input() const { return in_; }
  bool wants_gray() const { return wants_gray_; }  // the frame is larger and gray was asked for
  bool has_gray() const { return gray_converter_ != nullptr; }

  /* uint8 [model_height, model_width, 3]. Throws std::runtime_error when the
   * buffer is not a frame of the configured format (too small). */
  torch::Tensor rgb(GstBuffer* buffer);
  /* uint8 [height, width], or an undefined tensor without has_gray(). */
  torch::Tensor gray(GstBuffer* buffer);

 private:
  torch::Tensor convert(GstBuffer* buffer, GstVideoConverter* converter, const GstVideoInfo& out_info,
                        GstBuffer* out_buffer, int64_t channels);
  void free_gray();

  GstVideoInfo in_, rgb_info_, gray_info_;
  GstVideoConverter* rgb_converter_ = nullptr;
  GstVideoConverter* gray_converter_ = nullptr;
  GstBuffer* rgb_buffer_ = nullptr;
  GstBuffer* gray_buffer_ = nullptr;
  bool wants_gray_ = false;
};

}  // namespace gsttaptr
