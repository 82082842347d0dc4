#include "taptr/model/kernels/local_correlation_cpu.h"

#include <ATen/Parallel.h>
#include <torch/csrc/autograd/custom_function.h>

#include <algorithm>
#include <cmath>

#include "taptr/model/kernels/bilinear_grid.h"
#include "taptr/model/kernels/cpu_clones.h"
#include "taptr/model/kernels/float8.h"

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

// The 8x8 block at (x0, y0) of a channel-major plane (p[(y*C + c)*W + x]):
// the positions sit in the vector lanes, so there are no horizontal sums,
// and the eight row sums share each broadcast channel value without waiting
// on one another.
TAPTR_ALWAYS_INLINE inline void correlate_block8(const float* __restrict q, const float* __restrict plane, int64_t W,
                                                 int64_t C, int64_t x0, int64_t y0, float scale,
                                                 float* __restrict grid, int64_t G) {
  Float8 acc[8] = {};
  const float* base = plane + y0 * C * W + x0;
  for (int64_t c = 0; c < C; ++c) {
    const Float8 qc = broadcast8(q[c]);
#pragma GCC unroll 8
    for (int64_t r = 0; r < 8; ++r) acc[r] += qc * load8(base + (r * C + c) * W);
  }
#pragma GCC unroll 8
  for (int64_t r = 0; r < 8; ++r) store8(grid + r * G, acc[r] * scale);
}

// floor(v) as an index, for centres far outside a map too (where casting
// the float would overflow); the clamped samples then read the border.
TAPTR_ALWAYS_INLINE inline int64_t cell_of(float v) {
  return static_cast<int64_t>(std::floor(std::min(std::max(v, -1e6f), 1e6f)));
}

// The integer positions every (clamped) sample around a centre reads:
// [x_lo, x_hi] x [y_lo, y_hi], at most (2r+2)^2; (ix, iy) is the centre's cell.
struct SampleWindow {
  int64_t ix, iy, x_lo, x_hi, y_lo, y_hi;
};

TAPTR_ALWAYS_INLINE inline SampleWindow sample_window(float cx, float cy, int64_t W, int64_t H, int64_t radius) {
  auto clamp = [](int64_t v, int64_t hi) { return std::min(std::max(v, int64_t(0)), hi); };
  SampleWindow w;
  w.ix = cell_of(cx);
  w.iy = cell_of(cy);
  w.x_lo = clamp(w.ix - radius, W - 1);
  w.y_lo = clamp(w.iy - radius, H - 1);
  w.x_hi = std::max(clamp(w.ix + radius + 1, W - 1), std::min(w.x_lo + 1, W - 1));
  w.y_hi = std::max(clamp(w.iy + radius + 1, H - 1), std::min(w.y_lo + 1, H - 1));
  return w;
}

struct LocalCorrelationArgs {
  const float* queries;                     // [S*N, C]
  const float* cx;                          // [S*N]
  const float* cy;                          // [S*N]
  const std::vector<const float*>* rows;    // [S*L] mapped features [H*W, C]
  const std::vector<const float*>* planes;  // [S*L] the same as [H, C, W], or null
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
  const auto& rows = *a.rows;
  const auto& planes = *a.planes;
  const auto& heights = *a.heights;
  const auto& widths = *a.widths;
  std::vector<float> grid(static_cast<size_t>(G * G));
  for (int64_t sn = begin; sn < end; ++sn) {
    const int64_t s = sn / N;
    const float* q = a.queries + sn * C;
    for (int64_t l = 0; l < L; ++l) {
      const int64_t H = heights[l], W = widths[l];
      const float div = static_cast<float>(int64_t(1) << l);
      float* dst = a.out + sn * L * K * K + l * K * K;
      const float cxl = a.cx[sn] / div, cyl = a.cy[sn] / div;
      // Correlate the positions the samples read once.
      const SampleWindow win = sample_window(cxl, cyl, W, H, radius);
      const int64_t ix = win.ix, iy = win.iy, x_lo = win.x_lo, x_hi = win.x_hi, y_lo = win.y_lo, y_hi = win.y_hi;
      // The grid holds the correlations from (gx, gy) on: [x_lo, x_hi] x
      // [y_lo, y_hi] itself, or the 8x8 block that covers it inside the map.
      int64_t gx = x_lo, gy = y_lo;
      const float* plane = planes[s * L + l];
      if (plane != nullptr) {
        gx = std::min(x_lo, W - 8);
        gy = std::min(y_lo, H - 8);
        correlate_block8(q, plane, W, C, gx, gy, scale, grid.data(), G);
      } else {
        const float* f = rows[s * L + l];
        for (int64_t y = y_lo; y <= y_hi; ++y)
          for (int64_t x = x_lo; x <= x_hi; ++x)
            grid[(y - gy) * G + (x - gx)] = dot(q, f + (y * W + x) * C, C) * scale;
      }
      if (grid_inside(ix, iy, W, H, radius)) {  // then (gx, gy) = (x_lo, y_lo)
        const float fx = cxl - static_cast<float>(ix), fy = cyl - static_cast<float>(iy);
        sample_grid_inside([&](int64_t b) { return grid.data() + b * G; }, fx, fy, radius, dst);
      } else {
        // A float sum that rounds onto an integer can put x1 (or y1) one
        // past the range; its weight is then exactly zero, so the clamp
        // changes nothing.
        auto value_at = [&](int64_t x, int64_t y) {
          return grid[(std::min(y, y_hi) - gy) * G + (std::min(x, x_hi) - gx)];
        };
        sample_grid_clamped(value_at, cxl, cyl, W, H, radius, dst);
      }
    }
  }
}

struct LocalCorrelationGradArgs {
  const float* queries;                   // [S*N, C]
  const float* cx;                        // [S*N]
  const float* cy;                        // [S*N]
  const float* grad;                      // [S*N, L*K*K]
  const std::vector<const float*>* rows;  // [S*L] [H*W, C]
  const std::vector<float*>* grad_rows;   // [S*L] [H*W, C], zeroed
  const std::vector<int64_t>* heights;
  const std::vector<int64_t>* widths;
  int64_t N, C, L, radius;
  float scale;
  float* grad_queries;  // [S*N, C]
  float* grad_cx;       // [S*N]
  float* grad_cy;       // [S*N]
};

// The gradients of the queries of frame s (every query of a frame adds to
// the same rows' gradients, so frames are the unit of parallel work). Per
// query and level: the correlations of the positions the samples read
// (recomputed), the gradient of each of them (the upstream gradients
// spread by the bilinear weights), then the query's and the rows' gradients
// from those, and the centre's from the weights' derivatives.
TAPTR_CPU_CLONES
void local_correlation_backward_frame(const LocalCorrelationGradArgs& a, int64_t s) {
  const int64_t N = a.N, C = a.C, L = a.L, radius = a.radius;
  const int64_t K = 2 * radius + 1, G = K + 1;
  const float scale = a.scale;
  const auto& rows = *a.rows;
  const auto& grad_rows = *a.grad_rows;
  const auto& heights = *a.heights;
  const auto& widths = *a.widths;
  std::vector<float> corr(static_cast<size_t>(G * G)), gcorr(static_cast<size_t>(G * G));
  for (int64_t sn = s * N; sn < (s + 1) * N; ++sn) {
    const float* q = a.queries + sn * C;
    float* gq = a.grad_queries + sn * C;
    float gcx = 0.f, gcy = 0.f;
    for (int64_t l = 0; l < L; ++l) {
      const int64_t H = heights[l], W = widths[l];
      const float div = static_cast<float>(int64_t(1) << l);
      const float* go = a.grad + sn * L * K * K + l * K * K;
      const float cxl = a.cx[sn] / div, cyl = a.cy[sn] / div;
      const SampleWindow win = sample_window(cxl, cyl, W, H, radius);
      const int64_t x_lo = win.x_lo, x_hi = win.x_hi, y_lo = win.y_lo, y_hi = win.y_hi;
      const float* f = rows[s * L + l];
      float* gf = grad_rows[s * L + l];
      for (int64_t y = y_lo; y <= y_hi; ++y)
        for (int64_t x = x_lo; x <= x_hi; ++x) {
          corr[(y - y_lo) * G + (x - x_lo)] = dot(q, f + (y * W + x) * C, C) * scale;
          gcorr[(y - y_lo) * G + (x - x_lo)] = 0.f;
        }
      auto at = [&](int64_t x, int64_t y) { return (std::min(y, y_hi) - y_lo) * G + (std::min(x, x_hi) - x_lo); };
      float gfx = 0.f, gfy = 0.f;
      for (int64_t i = 0; i < K; ++i) {
        // Column i: x offset i - r, clamped into the map as grid_sample's
        // border padding does; no centre gradient where the clamp acts.
        const float ux = cxl + static_cast<float>(i - radius);
        const float px = std::min(std::max(ux, 0.f), static_cast<float>(W - 1));
        const int64_t x0 = static_cast<int64_t>(std::floor(px)), x1 = std::min(x0 + 1, W - 1);
        const float fx = px - static_cast<float>(x0);
        const float mx = (ux > 0.f && ux < static_cast<float>(W - 1)) ? 1.f : 0.f;
        for (int64_t j = 0; j < K; ++j) {
          const float g = go[i * K + j];
          const float uy = cyl + static_cast<float>(j - radius);
          const float py = std::min(std::max(uy, 0.f), static_cast<float>(H - 1));
          const int64_t y0 = static_cast<int64_t>(std::floor(py)), y1 = std::min(y0 + 1, H - 1);
          const float fy = py - static_cast<float>(y0);
          const float my = (uy > 0.f && uy < static_cast<float>(H - 1)) ? 1.f : 0.f;
          const int64_t k00 = at(x0, y0), k10 = at(x1, y0), k01 = at(x0, y1), k11 = at(x1, y1);
          gcorr[k00] += g * (1 - fx) * (1 - fy);
          gcorr[k10] += g * fx * (1 - fy);
          gcorr[k01] += g * (1 - fx) * fy;
          gcorr[k11] += g * fx * fy;
          gfx += mx * g * ((1 - fy) * (corr[k10] - corr[k00]) + fy * (corr[k11] - corr[k01]));
          gfy += my * g * ((1 - fx) * (corr[k01] - corr[k00]) + fx * (corr[k11] - corr[k10]));
        }
      }
      gcx += gfx / div;
      gcy += gfy / div;
      for (int64_t y = y_lo; y <= y_hi; ++y)
        for (int64_t x = x_lo; x <= x_hi; ++x) {
          const float w = gcorr[(y - y_lo) * G + (x - x_lo)] * scale;
          if (w == 0.f) continue;
          const float* fr = f + (y * W + x) * C;
          float* gfr = gf + (y * W + x) * C;
          for (int64_t c = 0; c < C; ++c) {
            gq[c] += w * fr[c];
            gfr[c] += w * q[c];
          }
        }
    }
    a.grad_cx[sn] = gcx;
    a.grad_cy[sn] = gcy;
  }
}

struct LocalCorrelationFunction : public torch::autograd::Function<LocalCorrelationFunction> {
  // rows: the S*L row tensors, frame-major; planes ride along for the forward only.
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, at::TensorList rows, const torch::Tensor& queries,
                               const torch::Tensor& cx, const torch::Tensor& cy,
                               const std::vector<std::vector<torch::Tensor>>& planes, std::vector<int64_t> heights,
                               std::vector<int64_t> widths, int64_t radius, double scale) {
    const int64_t S = queries.size(0), L = static_cast<int64_t>(heights.size());
    std::vector<std::vector<torch::Tensor>> nested(static_cast<size_t>(S));
    for (int64_t s = 0; s < S; ++s)
      for (int64_t l = 0; l < L; ++l) nested[s].push_back(rows[s * L + l]);
    torch::autograd::variable_list saved(rows.begin(), rows.end());
    saved.push_back(queries);
    saved.push_back(cx);
    saved.push_back(cy);
    ctx->save_for_backward(saved);
    ctx->saved_data["heights"] = heights;
    ctx->saved_data["widths"] = widths;
    ctx->saved_data["radius"] = radius;
    ctx->saved_data["scale"] = scale;
    return local_correlation_cpu(nested, planes, heights, widths, queries, cx, cy, radius, static_cast<float>(scale));
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grad_outputs) {
    auto saved = ctx->get_saved_variables();
    const int64_t SL = static_cast<int64_t>(saved.size()) - 3;
    auto queries = saved[SL].contiguous(), cx = saved[SL + 1].contiguous(), cy = saved[SL + 2].contiguous();
    const auto heights = ctx->saved_data["heights"].toIntVector();
    const auto widths = ctx->saved_data["widths"].toIntVector();
    const int64_t radius = ctx->saved_data["radius"].toInt();
    const float scale = static_cast<float>(ctx->saved_data["scale"].toDouble());
    const int64_t S = queries.size(0), N = queries.size(1), C = queries.size(2);
    const int64_t L = static_cast<int64_t>(heights.size());
    auto grad = grad_outputs[0].contiguous();
    std::vector<torch::Tensor> grad_rows;
    std::vector<const float*> row_ptrs;
    std::vector<float*> grad_row_ptrs;
    for (int64_t i = 0; i < SL; ++i) {
      row_ptrs.push_back(saved[i].data_ptr<float>());  // contiguous: made so by the caller
      grad_rows.push_back(torch::zeros_like(saved[i]));
      grad_row_ptrs.push_back(grad_rows.back().data_ptr<float>());
    }
    auto grad_queries = torch::zeros_like(queries);
    auto grad_cx = torch::empty_like(cx), grad_cy = torch::empty_like(cy);
    const LocalCorrelationGradArgs args{queries.data_ptr<float>(), cx.data_ptr<float>(), cy.data_ptr<float>(),
                                        grad.data_ptr<float>(), &row_ptrs, &grad_row_ptrs, &heights, &widths,
                                        N, C, L, radius, scale, grad_queries.data_ptr<float>(),
                                        grad_cx.data_ptr<float>(), grad_cy.data_ptr<float>()};
    at::parallel_for(0, S, 1, [&](int64_t begin, int64_t end) {
      for (int64_t s = begin; s < end; ++s) local_correlation_backward_frame(args, s);
    });
    torch::autograd::variable_list out(grad_rows.begin(), grad_rows.end());
    out.push_back(grad_queries);
    out.push_back(grad_cx);
    out.push_back(grad_cy);
    for (int k = 0; k < 5; ++k) out.push_back(torch::Tensor());  // planes, heights, widths, radius, scale
    return out;
  }
};

}  // namespace

std::vector<torch::Tensor> local_correlation_planes(const std::vector<torch::Tensor>& maps, int64_t radius) {
  std::vector<torch::Tensor> planes;
  for (const auto& m : maps) {
    const bool block_fits = 2 * radius + 2 == 8 && m.size(1) >= 8 && m.size(2) >= 8;
    planes.push_back(block_fits ? m.permute({1, 0, 2}).contiguous() : torch::Tensor());
  }
  return planes;
}

torch::Tensor local_correlation_cpu(const std::vector<std::vector<torch::Tensor>>& rows,
                                    const std::vector<std::vector<torch::Tensor>>& planes,
                                    const std::vector<int64_t>& heights, const std::vector<int64_t>& widths,
                                    const torch::Tensor& queries, const torch::Tensor& cx_in, const torch::Tensor& cy_in,
                                    int64_t radius, float scale) {
  const int64_t S = queries.size(0), N = queries.size(1), C = queries.size(2);
  const int64_t K = 2 * radius + 1, L = static_cast<int64_t>(heights.size());
  auto cx = cx_in.contiguous(), cy = cy_in.contiguous();
  auto out = torch::empty({S, N, L * K * K}, queries.options());
  std::vector<const float*> row_ptrs(static_cast<size_t>(S * L)), plane_ptrs(static_cast<size_t>(S * L), nullptr);
  for (int64_t s = 0; s < S; ++s)
    for (int64_t l = 0; l < L; ++l) {
      row_ptrs[s * L + l] = rows[s][l].data_ptr<float>();
      if (!planes.empty() && planes[s][l].defined()) plane_ptrs[s * L + l] = planes[s][l].data_ptr<float>();
    }
  const LocalCorrelationArgs args{queries.data_ptr<float>(), cx.data_ptr<float>(), cy.data_ptr<float>(),
                                  &row_ptrs, &plane_ptrs, &heights, &widths, N, C, L, radius, scale,
                                  out.data_ptr<float>()};
  at::parallel_for(0, S * N, 16, [&](int64_t begin, int64_t end) { local_correlation_range(args, begin, end); });
  return out;
}

torch::Tensor local_correlation_differentiable(const std::vector<std::vector<torch::Tensor>>& rows,
                                               const std::vector<std::vector<torch::Tensor>>& planes,
                                               const std::vector<int64_t>& heights,
                                               const std::vector<int64_t>& widths, const torch::Tensor& queries,
                                               const torch::Tensor& cx, const torch::Tensor& cy, int64_t radius,
                                               float scale) {
  std::vector<torch::Tensor> flat;
  for (const auto& frame : rows)
    for (const auto& r : frame) flat.push_back(r.contiguous());
  return LocalCorrelationFunction::apply(at::TensorList(flat), queries.contiguous(), cx.contiguous(), cy.contiguous(),
                                         planes, heights, widths, radius, static_cast<double>(scale));
}

}  // namespace taptr
