// What the CPU inference paths check, and convolutions through oneDNN directly.
//
// At one thread LibTorch sends batch-one convolutions of at most 20480 input
// values to its slow_conv2d path (the default model's backbone stages 3 and
// 4, and the input projections of levels 2 and 3), which is slower than
// oneDNN there and, for the 1x1 input projections, slower at two threads
// than at one.
#pragma once

#include <torch/torch.h>

namespace taptr {

// True when `x` is float32 on the CPU and no gradient is wanted through x
// or weight: where the inference-only CPU kernels apply.
bool cpu_float_inference(const torch::Tensor& x, const torch::Tensor& weight);

// cpu_float_inference() in a LibTorch built with oneDNN.
bool onednn_conv_applies(const torch::Tensor& x, const torch::Tensor& weight);

// A convolution with "same" padding (kernel/2) and the given stride; bias
// may be undefined; groups and dilation 1. Only where onednn_conv_applies().
torch::Tensor onednn_conv(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                          torch::IntArrayRef stride);

}  // namespace taptr
