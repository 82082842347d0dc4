// CPU kernel of the backbone stem's 3x3 max pooling with stride 2 and
// padding 1 (inference).
#pragma once

#include <torch/torch.h>

namespace taptr {

// x: [N, C, H, W] float32 on the CPU, any strides. Returns the same values as
// torch::max_pool2d(x, 3, 2, 1) (NaN propagates), contiguous [N, C, Ho, Wo]
// with Ho = (H - 1) / 2 + 1 and Wo = (W - 1) / 2 + 1.
torch::Tensor max_pool_3x3_s2_cpu(const torch::Tensor& x);

}  // namespace taptr
