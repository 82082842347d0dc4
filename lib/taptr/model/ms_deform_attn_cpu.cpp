#include "taptr/model/ms_deform_attn_cpu.h"

#include <ATen/Parallel.h>

#include <cmath>

namespace taptr {

namespace {

// Weighted bilinear accumulation of one head of one query over all levels
// and points. D is a compile-time constant for the common head widths so
// that the channel loop vectorises.
template <int64_t kD>
inline void accumulate_head(float* __restrict out, const float* __restrict ref, const float* __restrict off,
                            const float* __restrict w,
                            const float* const* bases, const int64_t* heights, const int64_t* widths, int64_t L,
                            int64_t P, int64_t col_stride, int64_t dyn_d) {
  const int64_t D = kD > 0 ? kD : dyn_d;
  float acc[kD > 0 ? kD : 1];
  float* a = kD > 0 ? acc : out;
  for (int64_t d = 0; d < D; ++d) a[d] = 0.f;
  for (int64_t l = 0; l < L; ++l) {
    const int64_t H = heights[l], W = widths[l];
    const float* __restrict base = bases[l];
    const int64_t row_stride = W * col_stride;
    for (int64_t p = 0; p < P; ++p) {
      // Sampling location ref + offset / (W, H), then pixel coordinates.
      const float lx = ref[0] + off[(l * P + p) * 2] / static_cast<float>(W);
      const float ly = ref[1] + off[(l * P + p) * 2 + 1] / static_cast<float>(H);
      const float x = lx * static_cast<float>(W) - 0.5f;
      const float y = ly * static_cast<float>(H) - 0.5f;
      const float aw = w[l * P + p];
      if (!(x > -1.f && y > -1.f && x < static_cast<float>(W) && y < static_cast<float>(H))) continue;
      const float fx0 = std::floor(x), fy0 = std::floor(y);
      const int64_t x0 = static_cast<int64_t>(fx0), y0 = static_cast<int64_t>(fy0);
      const float ax = x - fx0, ay = y - fy0;
      const float cw[4] = {(1 - ay) * (1 - ax), (1 - ay) * ax, ay * (1 - ax), ay * ax};
      const int64_t cx[4] = {x0, x0 + 1, x0, x0 + 1};
      const int64_t cy[4] = {y0, y0, y0 + 1, y0 + 1};
      for (int c = 0; c < 4; ++c) {
        if (cx[c] < 0 || cy[c] < 0 || cx[c] >= W || cy[c] >= H) continue;
        const float k = aw * cw[c];
        const float* __restrict v = base + cy[c] * row_stride + cx[c] * col_stride;
        for (int64_t d = 0; d < D; ++d) a[d] += k * v[d];
      }
    }
  }
  if (kD > 0)
    for (int64_t d = 0; d < D; ++d) out[d] = a[d];
}

}  // namespace

torch::Tensor ms_deform_attn_sample_cpu(const std::vector<torch::Tensor>& values_in, int64_t heads,
                                        const torch::Tensor& reference_in, const torch::Tensor& offsets_in,
                                        const torch::Tensor& weights_in, const FeatureLevels& levels) {
  auto reference = reference_in.contiguous();
  auto offsets = offsets_in.contiguous();
  auto weights = weights_in.contiguous();
  const int64_t B = offsets.size(0), Lq = offsets.size(1), L = offsets.size(3), P = offsets.size(4);
  const int64_t M = heads, D = values_in.at(0).size(-1) / heads;
  std::vector<torch::Tensor> values;
  std::vector<const float*> vptrs;
  for (const auto& v : values_in) {
    values.push_back(v.contiguous());
    vptrs.push_back(values.back().data_ptr<float>());
  }
  auto out = torch::empty({B, Lq, M, D}, offsets.options());

  const float* rptr = reference.data_ptr<float>();
  const float* optr_in = offsets.data_ptr<float>();
  const float* wptr = weights.data_ptr<float>();
  float* optr = out.data_ptr<float>();
  const int64_t* heights = levels.heights.data();
  const int64_t* widths = levels.widths.data();
  const int64_t col_stride = M * D;

  at::parallel_for(0, B * Lq, 16, [&](int64_t begin, int64_t end) {
    std::vector<const float*> bases(L);
    for (int64_t bq = begin; bq < end; ++bq) {
      const int64_t b = bq / Lq;
      for (int64_t m = 0; m < M; ++m) {
        for (int64_t l = 0; l < L; ++l) bases[l] = vptrs[b] + (levels.starts[l] * M + m) * D;
        float* o = optr + (bq * M + m) * D;
        const float* ref = rptr + bq * 2;
        const float* off = optr_in + (bq * M + m) * L * P * 2;
        const float* w = wptr + (bq * M + m) * L * P;
        switch (D) {
          case 16: accumulate_head<16>(o, ref, off, w, bases.data(), heights, widths, L, P, col_stride, D); break;
          case 32: accumulate_head<32>(o, ref, off, w, bases.data(), heights, widths, L, P, col_stride, D); break;
          case 64: accumulate_head<64>(o, ref, off, w, bases.data(), heights, widths, L, P, col_stride, D); break;
          default: accumulate_head<0>(o, ref, off, w, bases.data(), heights, widths, L, P, col_stride, D); break;
        }
      }
    }
  });
  return out.view({B, Lq, M * D});
}

}  // namespace taptr
