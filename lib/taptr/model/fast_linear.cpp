#include "taptr/model/fast_linear.h"

namespace taptr {

torch::Tensor linear_rows(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias) {
  const int64_t in = weight.size(1), out = weight.size(0);
  const int64_t rows = x.numel() / in;
  const bool grad = torch::GradMode::is_enabled() && (x.requires_grad() || weight.requires_grad());
  if (grad || !x.device().is_cpu() || x.scalar_type() != torch::kFloat32 || rows < 256)
    return torch::nn::functional::linear(x, weight, bias);
  auto flat = x.reshape({rows, in}).contiguous();
  // [rows, in] row-major is a [1, in, rows, 1] image in channels-last layout,
  // and a [out, in] weight is a channels-last [out, in, 1, 1] kernel.
  auto image = flat.as_strided({1, in, rows, 1}, {rows * in, 1, in, in});
  auto kernel = weight.view({out, in, 1, 1});
  auto y = torch::conv2d(image, kernel, bias).contiguous(at::MemoryFormat::ChannelsLast);
  std::vector<int64_t> shape(x.sizes().begin(), x.sizes().end());
  shape.back() = out;
  return y.as_strided({rows, out}, {out, 1}).view(shape);
}

}  // namespace taptr
