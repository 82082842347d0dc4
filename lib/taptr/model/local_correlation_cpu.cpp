#include "taptr/model/local_correlation_cpu.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>

#include "taptr/model/bilinear_grid.h"
#include "taptr/model/cpu_clones.h"

namespace taptr {

namespace {

// Eight independent partial sums, so that the compiler vectorises the loop
// without reassociating a single float sum.
TAPTR_ALWAYS_INLINE inline float dot(const float* __restrict a, const float* __restrict b, int64_t n) {
  float acc[8] = {0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f};
  int64_t c = 0;
  for (; c + 8 <= n; c += 8)
    for (int k = 0; k < 8; ++k) acc[k] += a[c + k] * b[c + k];
  float tail = 0.f;
  for (; c < n; ++c) tail += a[c] * b[c];
  return ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail;
}

struct LocalCorrelationArgs {
  const float* queries;                  // [S*N, C]
  const float* cx;                       // [S*N]
  const float* cy;                       // [S*N]
  const std::vector<const float*>* base;  // [S*L] mapped feature rows
  const std::vector<int64_t>* heights;
  const std::vector<int64_t>* widths;
  int64_t N, C, L, radius;
  float scale;
  float* out;  // [S*N, L*K*K]
};

// Queries [begin, end) of the flattened [S, N].
TAPTR_CPU_CLONES
void local_correlation_range(const LocalCorrelationArgs& a, int64_t begin, int64_t end) {
  const int64_t N = a.N, C = a.C, L = a.L, radius = a.radius;
  const int64_t K = 2 * radius + 1, G = K + 1;
  const float scale = a.scale;
  const float* qp = a.queries;
  const float* xs = a.cx;
  const float* ys = a.cy;
  const auto& base = *a.base;
  const auto& heights = *a.heights;
  const auto& widths = *a.widths;
  float* o = a.out;
  std::vector<float> grid(static_cast<size_t>(G * G));
  for (int64_t sn = begin; sn < end; ++sn) {
    const int64_t s = sn / N;
    const float* q = qp + sn * C;
    for (int64_t l = 0; l < L; ++l) {
      const int64_t H = heights[l], W = widths[l];
      const float* f = base[s * L + l];
      const float div = static_cast<float>(int64_t(1) << l);
      float* dst = o + sn * L * K * K + l * K * K;
      const float cxl = xs[sn] / div, cyl = ys[sn] / div;
      const int64_t ix = static_cast<int64_t>(std::floor(cxl)), iy = static_cast<int64_t>(std::floor(cyl));
      // The integer positions every (clamped) sample reads lie in
      // [x_lo, x_hi] x [y_lo, y_hi]: correlate those once.
      auto clamp = [](int64_t v, int64_t hi) { return std::min(std::max(v, int64_t(0)), hi); };
      const int64_t x_lo = clamp(ix - radius, W - 1), y_lo = clamp(iy - radius, H - 1);
      const int64_t x_hi = std::max(clamp(ix + radius + 1, W - 1), std::min(x_lo + 1, W - 1));
      const int64_t y_hi = std::max(clamp(iy + radius + 1, H - 1), std::min(y_lo + 1, H - 1));
      for (int64_t y = y_lo; y <= y_hi; ++y)
        for (int64_t x = x_lo; x <= x_hi; ++x) grid[(y - y_lo) * G + (x - x_lo)] = dot(q, f + (y * W + x) * C, C) * scale;
      if (grid_inside(ix, iy, W, H, radius)) {
        const float fx = cxl - static_cast<float>(ix), fy = cyl - static_cast<float>(iy);
        sample_grid_inside([&](int64_t b) { return grid.data() + b * G; }, fx, fy, radius, dst);
      } else {
        // A float sum that rounds onto an integer can put x1 (or y1) one
        // past the range; its weight is then exactly zero, so the clamp
        // changes nothing.
        auto value_at = [&](int64_t x, int64_t y) {
          return grid[(std::min(y, y_hi) - y_lo) * G + (std::min(x, x_hi) - x_lo)];
        };
        sample_grid_clamped(value_at, cxl, cyl, W, H, radius, dst);
      }
    }
  }
}

}  // namespace

torch::Tensor local_correlation_cpu(const std::vector<std::vector<torch::Tensor>>& rows,
                                    const std::vector<int64_t>& heights, const std::vector<int64_t>& widths,
                                    const torch::Tensor& queries, const torch::Tensor& cx_in, const torch::Tensor& cy_in,
                                    int64_t radius, float scale) {
  const int64_t S = queries.size(0), N = queries.size(1), C = queries.size(2);
  const int64_t K = 2 * radius + 1, L = static_cast<int64_t>(heights.size());
  auto cx = cx_in.contiguous(), cy = cy_in.contiguous();
  auto out = torch::empty({S, N, L * K * K}, queries.options());
  const float* qp = queries.data_ptr<float>();
  const float* xs = cx.data_ptr<float>();
  const float* ys = cy.data_ptr<float>();
  float* o = out.data_ptr<float>();
  std::vector<const float*> base(static_cast<size_t>(S * L));
  for (int64_t s = 0; s < S; ++s)
    for (int64_t l = 0; l < L; ++l) base[s * L + l] = rows[s][l].data_ptr<float>();

  const LocalCorrelationArgs args{qp, xs, ys, &base, &heights, &widths, N, C, L, radius, scale, o};
  at::parallel_for(0, S * N, 16, [&](int64_t begin, int64_t end) { local_correlation_range(args, begin, end); });
  return out;
}

}  // namespace taptr
