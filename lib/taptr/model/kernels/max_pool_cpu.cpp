#include "taptr/model/kernels/max_pool_cpu.h"

#include <ATen/Parallel.h>

#include <cstring>
#include <limits>
#include <vector>

#include "taptr/model/kernels/cpu_clones.h"
#include "taptr/model/kernels/float8.h"

namespace taptr {

namespace {

// max_pool2d's rule: a NaN wins over any number.
TAPTR_ALWAYS_INLINE inline float max_nan(float m, float v) { return ((v > m) | (v != v)) ? v : m; }

TAPTR_ALWAYS_INLINE inline Float8 max_nan8(Float8 m, Float8 v) { return ((v > m) | (v != v)) ? v : m; }

// Lanes 0, 2, ..., 14 of the sixteen floats at p.
TAPTR_ALWAYS_INLINE inline Float8 evens8(const float* p) {
  const Float8 a = load8(p), b = load8(p + 8);
#if defined(__clang__)
  return __builtin_shufflevector(a, b, 0, 2, 4, 6, 8, 10, 12, 14);
#else
  return __builtin_shuffle(a, b, Int8{0, 2, 4, 6, 8, 10, 12, 14});
#endif
}

// rowmax[x] = max(rowmax[x], row[x]), eight lanes at a time.
TAPTR_ALWAYS_INLINE inline void max_into(float* __restrict rowmax, const float* __restrict row, int64_t W) {
  int64_t x = 0;
  for (; x + 8 <= W; x += 8) store8(rowmax + x, max_nan8(load8(rowmax + x), load8(row + x)));
  for (; x < W; ++x) rowmax[x] = max_nan(rowmax[x], row[x]);
}

// One [H, W] plane: the maximum over the (up to) three input rows of each
// output row first, into rowmax, then over three columns. rowmax has W
// values with -inf around them (rowmax[-8..-1] and rowmax[W..W+23]), so
// the column pass needs no edge cases and no branches: with random data a
// branch per value was mispredicted often enough to cost ten times more.
TAPTR_CPU_CLONES
void pool_plane(const float* in, int64_t H, int64_t W, float* out, int64_t Ho, int64_t Wo, float* rowmax) {
  for (int64_t oy = 0; oy < Ho; ++oy) {
    std::memcpy(rowmax, in + 2 * oy * W, W * sizeof(float));
    if (oy > 0) max_into(rowmax, in + (2 * oy - 1) * W, W);
    if (2 * oy + 1 < H) max_into(rowmax, in + (2 * oy + 1) * W, W);
    float* o = out + oy * Wo;
    int64_t k = 0;
    for (; k + 8 <= Wo; k += 8) {
      const float* r = rowmax + 2 * k;
      store8(o + k, max_nan8(max_nan8(evens8(r - 1), evens8(r)), evens8(r + 1)));
    }
    for (; k < Wo; ++k) o[k] = max_nan(max_nan(rowmax[2 * k - 1], rowmax[2 * k]), rowmax[2 * k + 1]);
  }
}

}  // namespace

torch::Tensor max_pool_3x3_s2_cpu(const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 4 && x.device().is_cpu() && x.scalar_type() == torch::kFloat32,
              "max_pool_3x3_s2_cpu expects a float32 CPU tensor [N, C, H, W]");
  const auto in = x.contiguous();
  const int64_t planes = in.size(0) * in.size(1), H = in.size(2), W = in.size(3);
  TORCH_CHECK(H > 0 && W > 0, "max_pool_3x3_s2_cpu: empty plane");
  const int64_t Ho = (H - 1) / 2 + 1, Wo = (W - 1) / 2 + 1;
  auto out = torch::empty({in.size(0), in.size(1), Ho, Wo}, in.options());
  const float* src = in.data_ptr<float>();
  float* dst = out.data_ptr<float>();
  at::parallel_for(0, planes, 1, [&](int64_t begin, int64_t end) {
    std::vector<float> rowmax(W + 32, -std::numeric_limits<float>::infinity());
    for (int64_t p = begin; p < end; ++p)
      pool_plane(src + p * H * W, H, W, dst + p * Ho * Wo, Ho, Wo, rowmax.data() + 8);
  });
  return out;
}

}  // namespace taptr
