#include "taptr/frame_preprocessing.h"

#include "taptr/error.h"

namespace taptr {

namespace {

// [B, C, H, W] float -> [B, C, out_h, out_w], bilinear; unchanged when the sizes match.
torch::Tensor resize_bilinear(const torch::Tensor& x, int64_t out_h, int64_t out_w) {
  if (x.size(2) == out_h && x.size(3) == out_w) return x;
  namespace F = torch::nn::functional;
  return F::interpolate(x, F::InterpolateFuncOptions()
                               .size(std::vector<int64_t>{out_h, out_w})
                               .mode(torch::kBilinear)
                               .align_corners(false));
}

}  // namespace

torch::Tensor prepare_frames(const torch::Tensor& video, int64_t out_h, int64_t out_w) {
  if (video.dim() != 4 || video.size(3) != 3 || video.scalar_type() != torch::kUInt8)
    throw Error("frames must be uint8 [T, H, W, 3] RGB");
  auto x = resize_bilinear(video.permute({0, 3, 1, 2}).to(torch::kFloat32) / 255.0, out_h, out_w);
  auto opts = x.options();
  auto mean = torch::tensor({0.485f, 0.456f, 0.406f}, opts.device(torch::kCPU)).to(opts.device()).view({1, 3, 1, 1});
  auto std = torch::tensor({0.229f, 0.224f, 0.225f}, opts.device(torch::kCPU)).to(opts.device()).view({1, 3, 1, 1});
  return ((x - mean) / std).contiguous();
}

torch::Tensor prepare_gray(const torch::Tensor& frame, int64_t out_h, int64_t out_w) {
  if (frame.dim() != 3 || frame.size(2) != 3 || frame.scalar_type() != torch::kUInt8)
    throw Error("frame must be uint8 [H, W, 3] RGB");
  auto g = frame.to(torch::kCPU).to(torch::kFloat32).mean(2);
  return resize_bilinear(g.view({1, 1, g.size(0), g.size(1)}), out_h, out_w)[0][0].contiguous();
}

}  // namespace taptr
