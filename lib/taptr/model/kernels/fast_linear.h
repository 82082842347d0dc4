// Linear layers on many rows (tokens, queries) on CPU. Where LibTorch's
// oneDNN is a shared library (Debian's LibTorch), its sgemm computes them:
// oneDNN picks its kernels from the CPU's instruction sets, so it runs
// AVX-512 code on CPUs that OpenBLAS 0.3.21 does not know (AMD Zen 4, where
// OpenBLAS falls back to its Haswell kernels), 1.7-1.9x faster than
// torch::linear there for the default model's shapes (docs/performance.md).
// With gradients (training) the same sgemm computes the backward products,
// where training_kernels() (runtime/training_kernels.h). Otherwise oneDNN's
// 1x1 convolution on a channels-last view of the token matrix (no copy), and
// with gradients, on other devices or for few rows, torch::linear.
#pragma once

#include <string>

#include <torch/torch.h>

namespace taptr {

// x [..., in] -> [..., out] with weight [out, in] and bias [out] (may be undefined).
torch::Tensor linear_rows(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias);

inline torch::Tensor linear_rows(const torch::Tensor& x, const torch::nn::Linear& layer) {
  return linear_rows(x, layer->weight, layer->bias);
}

// relu(linear_rows(x, weight, bias)), the ReLU in place where the product is fresh.
torch::Tensor linear_relu_rows(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias);

inline torch::Tensor linear_relu_rows(const torch::Tensor& x, const torch::nn::Linear& layer) {
  return linear_relu_rows(x, layer->weight, layer->bias);
}

// Which product linear_rows uses at CPU inference: "oneDNN sgemm", or
// "LibTorch" when oneDNN's sgemm is not reachable or TAPTR_ONEDNN_GEMM=0
// is set in the environment.
std::string linear_rows_kernel();

}  // namespace taptr
