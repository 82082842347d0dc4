#include "taptr/model/ms_deform_attn_cpu.h"

#include <ATen/Parallel.h>

#include <cmath>

namespace taptr {

torch::Tensor ms_deform_attn_sample_cpu(const std::vector<torch::Tensor>& values_in, int64_t heads,
                                        const torch::Tensor& locations_in, const torch::Tensor& weights_in,
                                        const FeatureLevels& levels) {
  auto locations = locations_in.contiguous();
  auto weights = weights_in.contiguous();
  const int64_t B = locations.size(0), Lq = locations.size(1), L = locations.size(3), P = locations.size(4);
  const int64_t M = heads, D = values_in.at(0).size(-1) / heads;
  std::vector<torch::Tensor> values;
  std::vector<const float*> vptrs;
  for (const auto& v : values_in) {
    values.push_back(v.contiguous());
    vptrs.push_back(values.back().data_ptr<float>());
  }
  auto out = torch::zeros({B, Lq, M, D}, locations.options());

  const float* lptr = locations.data_ptr<float>();
  const float* wptr = weights.data_ptr<float>();
  float* optr = out.data_ptr<float>();
  const int64_t* heights = levels.heights.data();
  const int64_t* widths = levels.widths.data();
  const int64_t* starts = levels.starts.data();

  at::parallel_for(0, B * Lq, 16, [&](int64_t begin, int64_t end) {
    for (int64_t bq = begin; bq < end; ++bq) {
      const int64_t b = bq / Lq;
      for (int64_t m = 0; m < M; ++m) {
        float* o = optr + (bq * M + m) * D;
        const float* loc = lptr + (bq * M + m) * L * P * 2;
        const float* w = wptr + (bq * M + m) * L * P;
        for (int64_t l = 0; l < L; ++l) {
          const int64_t H = heights[l], W = widths[l];
          const float* base = vptrs[b] + (starts[l] * M + m) * D;
          const int64_t row_stride = W * M * D, col_stride = M * D;
          for (int64_t p = 0; p < P; ++p) {
            const float x = loc[(l * P + p) * 2] * static_cast<float>(W) - 0.5f;
            const float y = loc[(l * P + p) * 2 + 1] * static_cast<float>(H) - 0.5f;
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
              const float* v = base + cy[c] * row_stride + cx[c] * col_stride;
              for (int64_t d = 0; d < D; ++d) o[d] += k * v[d];
            }
          }
        }
      }
    }
  });
  return out.view({B, Lq, M * D});
}

}  // namespace taptr
