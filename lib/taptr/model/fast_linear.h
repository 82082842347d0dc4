// Linear layers on many rows (tokens) at inference on CPU, through oneDNN's
// 1x1 convolution on a channels-last view of the token matrix (no copy):
// faster here than the BLAS path of torch::linear for the encoder's token x
// channel products. Elsewhere (gradients, other devices, few rows)
// it is torch::linear.
#pragma once

#include <torch/torch.h>

namespace taptr {

// x [..., in] -> [..., out] with weight [out, in] and bias [out] (may be undefined).
torch::Tensor linear_rows(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias);

inline torch::Tensor linear_rows(const torch::Tensor& x, const torch::nn::Linear& layer) {
  return linear_rows(x, layer->weight, layer->bias);
}

}  // namespace taptr
