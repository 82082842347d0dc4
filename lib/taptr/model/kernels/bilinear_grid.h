// The bilinear (2r+1)^2 sampling grid of the cost volume around one centre
// (align-corners, border-clamped), shared by the CPU sampling kernels: they
// differ only in where a value at an integer position comes from.
// Output order: dst[a*(2r+1)+b] for x offset a-r and y offset b-r.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "taptr/model/kernels/cpu_clones.h"

namespace taptr {

// The largest radius the samplers take (the model config and the cost volume check it).
constexpr int64_t kMaxGridRadius = 16;

// True when the grid and its right/bottom neighbours lie inside a W x H map
// for a centre in cell (ix, iy): no clamping, and every sample has the
// fractional part of the centre.
TAPTR_ALWAYS_INLINE inline bool grid_inside(int64_t ix, int64_t iy, int64_t W, int64_t H, int64_t radius) {
  return ix - radius >= 0 && ix + radius + 1 <= W - 1 && iy - radius >= 0 && iy + radius + 1 <= H - 1;
}

// Inside the map: row_at(b) points at the 2r+2 values of grid row b (y
// offset b-r) from x offset -r on; (fx, fy) is the centre's fractional part.
template <class RowAt>
TAPTR_ALWAYS_INLINE inline void sample_grid_inside(RowAt row_at, float fx, float fy, int64_t radius, float* dst) {
  const int64_t K = 2 * radius + 1;
  for (int64_t b = 0; b < K; ++b) {
    const float* r0 = row_at(b);
    const float* r1 = row_at(b + 1);
    for (int64_t a = 0; a < K; ++a)
      dst[a * K + b] = (1 - fy) * ((1 - fx) * r0[a] + fx * r0[a + 1]) + fy * ((1 - fx) * r1[a] + fx * r1[a + 1]);
  }
}

// Near or beyond the border: every sample clamped into [0, W-1] x [0, H-1];
// value_at(x, y) is the value at an integer position; (cx, cy) the centre.
template <class ValueAt>
TAPTR_ALWAYS_INLINE inline void sample_grid_clamped(ValueAt value_at, float cx, float cy, int64_t W, int64_t H,
                                                    int64_t radius, float* dst) {
  // Corners and fractions per column and per row, then the (2r+1)^2 samples.
  constexpr int64_t kMaxK = 2 * kMaxGridRadius + 1;
  const int64_t K = 2 * radius + 1;
  int64_t xs0[kMaxK], xs1[kMaxK], ys0[kMaxK], ys1[kMaxK];
  float fxs[kMaxK], fys[kMaxK];
  for (int64_t a = 0; a < K; ++a) {
    float px = cx + static_cast<float>(a - radius);
    px = std::min(std::max(px, 0.f), static_cast<float>(W - 1));
    xs0[a] = static_cast<int64_t>(std::floor(px));
    xs1[a] = std::min(xs0[a] + 1, W - 1);
    fxs[a] = px - static_cast<float>(xs0[a]);
    float py = cy + static_cast<float>(a - radius);
    py = std::min(std::max(py, 0.f), static_cast<float>(H - 1));
    ys0[a] = static_cast<int64_t>(std::floor(py));
    ys1[a] = std::min(ys0[a] + 1, H - 1);
    fys[a] = py - static_cast<float>(ys0[a]);
  }
  for (int64_t a = 0; a < K; ++a) {
    const int64_t x0 = xs0[a], x1 = xs1[a];
    const float fx = fxs[a];
    for (int64_t b = 0; b < K; ++b) {
      const int64_t y0 = ys0[b], y1 = ys1[b];
      const float fy = fys[b];
      dst[a * K + b] = (1 - fy) * ((1 - fx) * value_at(x0, y0) + fx * value_at(x1, y0)) +
                       fy * ((1 - fx) * value_at(x0, y1) + fx * value_at(x1, y1));
    }
  }
}

}  // namespace taptr
