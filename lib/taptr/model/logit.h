// inverse_sigmoid of the official code: clamps to [0, 1] and keeps eps = 1e-3
// away from 0 and 1, so logits saturate at about +-6.907.
#pragma once

#include <torch/torch.h>

namespace taptr {

inline torch::Tensor inverse_sigmoid(const torch::Tensor& x, double eps = 1e-3) {
  auto c = x.clamp(0, 1);
  return torch::log(c.clamp_min(eps) / (1 - c).clamp_min(eps));
}

}  // namespace taptr
