// Scenes whose motion is known exactly, for the tests of the refinement's
// stages (late-query motion, re-acquisition).
#pragma once

#include <torch/torch.h>

#include <cmath>
#include <cstdint>

namespace taptr_test {

// A smooth texture of three waves, 128 +- 100: every 11x11 patch is distinct.
inline double textured_background(double x, double y) {
  return 128 + 40 * std::sin(0.31 * x + 0.11 * y) + 35 * std::cos(0.07 * x - 0.45 * y + 1.0) +
         25 * std::sin(0.52 * x + 0.38 * y + 2.0);
}

// textured_background seen by a camera zoomed in by `scale` about (cx, cy):
// float32 [height, width]; what was at (x, y) is at c + scale (x - c).
inline torch::Tensor zoomed_background(int64_t height, int64_t width, float cx, float cy, float scale) {
  auto g = torch::zeros({height, width}, torch::kFloat32);
  auto a = g.accessor<float, 2>();
  for (int64_t y = 0; y < height; ++y)
    for (int64_t x = 0; x < width; ++x)
      a[y][x] = static_cast<float>(textured_background(cx + (x - cx) / scale, cy + (y - cy) / scale));
  return g;
}

}  // namespace taptr_test
