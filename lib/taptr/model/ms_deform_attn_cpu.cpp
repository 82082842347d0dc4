#include "taptr/model/ms_deform_attn_cpu.h"

#include <ATen/Parallel.h>

#include <cmath>

namespace taptr {

namespace {

// Weighted bilinear accumulation of one head of one query over all levels
// and points. D is a compile-time constant for the common head widths so
// that the channel loop vectorises. The sampling position ref * size + offset
// - 0.5 (pixel coordinates, align_corners=False) equals the official
// (ref + offset / size) * size - 0.5 up to float rounding; out-of-map
// corners get weight zero on a clamped address, so the inner loop has no
// branches.
template <int64_t kD>
inline void accumulate_head(float* __restrict out, const float* __restrict ref, const float* __restrict off,
                            const float* __restrict w, const float* const* bases, const int64_t* heights,
                            const int64_t* widths, int64_t L, int64_t P, int64_t col_stride, int64_t dyn_d) {
  const int64_t D = kD > 0 ? kD : dyn_d;
  float acc[kD > 0 ? kD : 1];
  float* a = kD > 0 ? acc : out;
  for (int64_t d = 0; d < D; ++d) a[d] = 0.f;
  for (int64_t l = 0; l < L; ++l) {
    const int H = static_cast<int>(heights[l]), W = static_cast<int>(widths[l]);
    const float fH = static_cast<float>(H), fW = static_cast<float>(W);
    const float* __restrict base = bases[l];
    const int64_t row_stride = static_cast<int64_t>(W) * col_stride;
    const float rx = ref[0] * fW - 0.5f, ry = ref[1] * fH - 0.5f;
    for (int64_t p = 0; p < P; ++p) {
      const float x = rx + off[(l * P + p) * 2];
      const float y = ry + off[(l * P + p) * 2 + 1];
      if (!(x > -1.f && y > -1.f && x < fW && y < fH)) continue;
      // floor() without a libm call: x + 1 > 0 here, so truncation floors.
      const int x0 = static_cast<int>(x + 1.f) - 1, y0 = static_cast<int>(y + 1.f) - 1;
      const float ax = x - static_cast<float>(x0), ay = y - static_cast<float>(y0);
      const float aw = w[l * P + p];
      const float wx0 = x0 >= 0 ? 1.f - ax : 0.f, wx1 = x0 + 1 < W ? ax : 0.f;
      const float wy0 = y0 >= 0 ? (1.f - ay) * aw : 0.f, wy1 = y0 + 1 < H ? ay * aw : 0.f;
      const int64_t cx0 = x0 >= 0 ? x0 : 0, cx1 = x0 + 1 < W ? x0 + 1 : W - 1;
      const int64_t cy0 = y0 >= 0 ? y0 : 0, cy1 = y0 + 1 < H ? y0 + 1 : H - 1;
      const float* __restrict v00 = base + cy0 * row_stride + cx0 * col_stride;
      const float* __restrict v01 = base + cy0 * row_stride + cx1 * col_stride;
      const float* __restrict v10 = base + cy1 * row_stride + cx0 * col_stride;
      const float* __restrict v11 = base + cy1 * row_stride + cx1 * col_stride;
      const float k00 = wy0 * wx0, k01 = wy0 * wx1, k10 = wy1 * wx0, k11 = wy1 * wx1;
      for (int64_t d = 0; d < D; ++d) a[d] += k00 * v00[d] + k01 * v01[d] + k10 * v10[d] + k11 * v11[d];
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
