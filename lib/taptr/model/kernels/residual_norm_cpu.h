// The LayerNorm of a residual sum, norm(x + y), in one pass over each row at
// CPU float inference. The encoder and every decoder layer end their
// sub-blocks with it; as LibTorch's add and then its layer_norm it took
// about 2.5 ms per frame of the default model's stream at one thread
// (docs/performance.md). Elsewhere (training, other devices, other shapes)
// it is the tensor-op expression.
#pragma once

#include <torch/torch.h>

namespace taptr {

// x and y of the same shape, normalised over the last dimension with the
// norm's weight, bias and eps. With `out` defined (contiguous, x's shape) the
// result is written there and returned.
torch::Tensor residual_layer_norm(const torch::Tensor& x, const torch::Tensor& y, const torch::nn::LayerNorm& norm,
                                  const torch::Tensor& out = {});

}  // namespace taptr
