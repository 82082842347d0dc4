#include "frame_converter.h"

#include <stdexcept>
#include <string>

namespace gsttaptr {

namespace {

GstStructure* converter_config() {
  return gst_structure_new("GstVideoConverter", GST_VIDEO_CONVERTER_OPT_RESAMPLER_METHOD,
                           GST_TYPE_VIDEO_RESAMPLER_METHOD, GST_VIDEO_RESAMPLER_METHOD_LINEAR,
                           GST_VIDEO_CONVERTER_OPT_DITHER_METHOD, GST_TYPE_VIDEO_DITHER_METHOD, GST_VIDEO_DITHER_NONE,
                           nullptr);
}

/* The converter only scales and converts: frame rate and interlacing pass as they are. */
void copy_timing(const GstVideoInfo& from, GstVideoInfo* to) {
  GST_VIDEO_INFO_FPS_N(to) = GST_VIDEO_INFO_FPS_N(&from);
  GST_VIDEO_INFO_FPS_D(to) = GST_VIDEO_INFO_FPS_D(&from);
  GST_VIDEO_INFO_INTERLACE_MODE(to) = GST_VIDEO_INFO_INTERLACE_MODE(&from);
}

}  // namespace

FrameConverter::FrameConverter(int model_width, int model_height) {
  gst_video_info_init(&in_);
  gst_video_info_init(&gray_info_);
  gst_video_info_set_format(&rgb_info_, GST_VIDEO_FORMAT_RGB, model_width, model_height);
  rgb_buffer_ = gst_buffer_new_allocate(nullptr, GST_VIDEO_INFO_SIZE(&rgb_info_), nullptr);
}

FrameConverter::~FrameConverter() {
  if (rgb_converter_) gst_video_converter_free(rgb_converter_);
  gst_buffer_unref(rgb_buffer_);
  free_gray();
}

void FrameConverter::free_gray() {
  if (gray_converter_) gst_video_converter_free(gray_converter_);
  gray_converter_ = nullptr;
  if (gray_buffer_) gst_buffer_unref(gray_buffer_);
  gray_buffer_ = nullptr;
}

void FrameConverter::configure(const GstVideoInfo& in, bool gray_detail) {
  GstVideoInfo rgb = rgb_info_;
  copy_timing(in, &rgb);
  GstVideoConverter* converter = gst_video_converter_new(const_cast<GstVideoInfo*>(&in), &rgb, converter_config());
  if (!converter) throw std::runtime_error(std::string("cannot convert ") + GST_VIDEO_INFO_NAME(&in) + " to RGB");
  if (rgb_converter_) gst_video_converter_free(rgb_converter_);
  rgb_converter_ = converter;
  rgb_info_ = rgb;
  in_ = in;
  free_gray();
  wants_gray_ = gray_detail && (GST_VIDEO_INFO_WIDTH(&in) > GST_VIDEO_INFO_WIDTH(&rgb_info_) ||
                                GST_VIDEO_INFO_HEIGHT(&in) > GST_VIDEO_INFO_HEIGHT(&rgb_info_));
  if (!wants_gray_) return;
  gst_video_info_set_format(&gray_info_, GST_VIDEO_FORMAT_GRAY8, GST_VIDEO_INFO_WIDTH(&in), GST_VIDEO_INFO_HEIGHT(&in));
  copy_timing(in, &gray_info_);
  gray_converter_ = gst_video_converter_new(const_cast<GstVideoInfo*>(&in), &gray_info_, converter_config());
  if (gray_converter_) gray_buffer_ = gst_buffer_new_allocate(nullptr, GST_VIDEO_INFO_SIZE(&gray_info_), nullptr);
}

torch::Tensor FrameConverter::convert(GstBuffer* buffer, GstVideoConverter* converter, const GstVideoInfo& out_info,
                                      GstBuffer* out_buffer, int64_t channels) {
  GstVideoFrame in, out;
  if (!gst_video_frame_map(&in, &in_, buffer, GST_MAP_READ))
    throw std::runtime_error("cannot map a buffer of " + std::to_string(gst_buffer_get_size(buffer)) + " bytes as a " +
                             std::to_string(GST_VIDEO_INFO_WIDTH(&in_)) + "x" +
                             std::to_string(GST_VIDEO_INFO_HEIGHT(&in_)) + " " + GST_VIDEO_INFO_NAME(&in_) +
                             " frame (" + std::to_string(GST_VIDEO_INFO_SIZE(&in_)) + " bytes)");
  GstVideoInfo info = out_info;
  if (!gst_video_frame_map(&out, &info, out_buffer, GST_MAP_WRITE)) {
    gst_video_frame_unmap(&in);
    throw std::runtime_error("cannot map the conversion buffer");
  }
  gst_video_converter_frame(converter, &in, &out);
  auto* data = static_cast<uint8_t*>(GST_VIDEO_FRAME_PLANE_DATA(&out, 0));
  const int64_t stride = GST_VIDEO_FRAME_PLANE_STRIDE(&out, 0);
  const int64_t h = GST_VIDEO_INFO_HEIGHT(&info), w = GST_VIDEO_INFO_WIDTH(&info);
  torch::Tensor t = torch::from_blob(data, {h, w, channels}, {stride, channels, 1}, torch::kUInt8).clone();
  gst_video_frame_unmap(&out);
  gst_video_frame_unmap(&in);
  return t;
}

torch::Tensor FrameConverter::rgb(GstBuffer* buffer) {
  if (!rgb_converter_) throw std::runtime_error("no caps: the frame format is not known");
  return convert(buffer, rgb_converter_, rgb_info_, rgb_buffer_, 3);
}

torch::Tensor FrameConverter::gray(GstBuffer* buffer) {
  if (!gray_converter_) return torch::Tensor();
  return convert(buffer, gray_converter_, gray_info_, gray_buffer_, 1).squeeze(2);
}

}  // namespace gsttaptr
