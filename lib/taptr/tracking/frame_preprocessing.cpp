#include "taptr/tracking/frame_preprocessing.h"

#include "taptr/runtime/error.h"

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
  // A plain loop: ATen's mean over a last dimension of 3 is several times slower.
  const torch::Tensor rgb = frame.to(torch::kCPU).contiguous();
  const int64_t h = rgb.size(0), w = rgb.size(1);
  torch::Tensor g = torch::empty({h, w}, torch::kFloat32);
  const uint8_t* in = rgb.data_ptr<uint8_t>();
  float* out = g.data_ptr<float>();
  for (int64_t i = 0; i < h * w; ++i)
    out[i] = static_cast<float>(in[3 * i] + in[3 * i + 1] + in[3 * i + 2]) / 3.0f;
  return resize_gray(g, out_h, out_w);
}

torch::Tensor resize_gray(const torch::Tensor& gray, int64_t out_h, int64_t out_w) {
  if (gray.dim() != 2 || gray.scalar_type() != torch::kFloat32) throw Error("gray image must be float32 [H, W]");
  return resize_bilinear(gray.view({1, 1, gray.size(0), gray.size(1)}), out_h, out_w)[0][0].contiguous();
}

}  // namespace taptr
