#include "taptr/model/kernels/cpu_inference.h"

#include <ATen/Context.h>

namespace taptr {

bool cpu_float_inference(const torch::Tensor& x, const torch::Tensor& weight) {
  const bool grad = torch::GradMode::is_enabled() && (x.requires_grad() || weight.requires_grad());
  return !grad && x.device().is_cpu() && x.scalar_type() == torch::kFloat32;
}

bool onednn_conv_applies(const torch::Tensor& x, const torch::Tensor& weight) {
  return cpu_float_inference(x, weight) && at::hasMKLDNN();
}

torch::Tensor onednn_conv(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                          torch::IntArrayRef stride) {
  const int64_t kh = weight.size(2), kw = weight.size(3);
  return at::mkldnn_convolution(x, weight, bias, {kh / 2, kw / 2}, stride, {1, 1}, 1);
}

}  // namespace taptr
