// The guard in front of grid_sample in training.
#pragma once

#include <torch/torch.h>

#include <string>

#include "taptr/runtime/error.h"

namespace taptr {

// LibTorch's CPU grid_sample backward with border padding turns a NaN
// location into a wild offset and writes outside the gradient buffer (a
// segmentation fault at best), so a grid that takes part in a backward pass
// (through itself or through the sampled input) must be finite. Inference
// grids are not checked.
// The same for a sampler that knows whether a backward pass will run
// (its own, such as the cost volume's local correlation).
inline void require_finite_grid(const torch::Tensor& grid, bool backward, const char* where) {
  if (backward && !torch::isfinite(grid).all().item<bool>())
    throw NonFiniteError(std::string("non-finite sampling location in ") + where);
}

inline void require_finite_grid(const torch::Tensor& grid, const torch::Tensor& input, const char* where) {
  require_finite_grid(grid, torch::GradMode::is_enabled() && (grid.requires_grad() || input.requires_grad()), where);
}

}  // namespace taptr
