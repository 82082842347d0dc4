// The guard in front of grid_sample in training.
#pragma once

#include <torch/torch.h>

#include <string>

#include "taptr/error.h"

namespace taptr {

// LibTorch's CPU grid_sample backward with border padding turns a NaN
// location into a wild offset and writes outside the gradient buffer (a
// segmentation fault at best), so a grid that takes part in training must be
// finite. Inference grids are not checked (no backward pass).
inline void require_finite_grid(const torch::Tensor& grid, const char* where) {
  if (grid.requires_grad() && !torch::isfinite(grid).all().item<bool>())
    throw NonFiniteError(std::string("non-finite sampling location in ") + where);
}

}  // namespace taptr
