#include "taptr/model/kernels/long_attention_cpu.h"

#include <ATen/Parallel.h>

#include <limits>
#include <vector>

#include "taptr/model/kernels/float8.h"
#include "taptr/runtime/error.h"

namespace taptr {

namespace {

struct LongAttentionArgs {
  const float* q;
  const float* k;
  const float* v;
  const bool* forbidden;  // [B, L, L] or null
  float* out;
  int64_t L, B, E, H, D;
};

// One (batch element, head): keys transposed and values gathered into
// contiguous buffers, then one pass per query row.
TAPTR_CPU_CLONES
void attend_head(const LongAttentionArgs& a, int64_t b, int64_t h, std::vector<float>& keys_t,
                 std::vector<float>& values, std::vector<float>& scores) {
  const int64_t L = a.L, D = a.D, step = a.B * a.E, col = b * a.E + h * a.D;
  const int64_t Lp = (L + 63) / 64 * 64;  // score blocks of 8 vectors
  keys_t.assign(static_cast<size_t>(D * Lp), 0.f);
  values.resize(static_cast<size_t>(L * D));
  scores.resize(static_cast<size_t>(Lp));
  for (int64_t j = 0; j < L; ++j)
    for (int64_t d = 0; d < D; ++d) {
      keys_t[d * Lp + j] = a.k[j * step + col + d];
      values[j * D + d] = a.v[j * step + col + d];
    }
  const float minus_inf = -std::numeric_limits<float>::infinity();
  float* s = scores.data();
  for (int64_t i = 0; i < L; ++i) {
    const float* qi = a.q + i * step + col;
    // Scores, eight vectors (64 keys) at a time: independent sums.
    for (int64_t j0 = 0; j0 < Lp; j0 += 64) {
      Float8 acc[8] = {};
      for (int64_t d = 0; d < D; ++d) {
        const Float8 qd = broadcast8(qi[d]);
        const float* kt = keys_t.data() + d * Lp + j0;
#pragma GCC unroll 8
        for (int r = 0; r < 8; ++r) acc[r] += qd * load8(kt + 8 * r);
      }
#pragma GCC unroll 8
      for (int r = 0; r < 8; ++r) store8(s + j0 + 8 * r, acc[r]);
    }
    for (int64_t j = L; j < Lp; ++j) s[j] = minus_inf;
    if (a.forbidden) {
      const bool* f = a.forbidden + (b * L + i) * L;
      for (int64_t j = 0; j < L; ++j) s[j] = f[j] ? minus_inf : s[j];
    }
    Float8 best8 = broadcast8(minus_inf);
    for (int64_t j = 0; j < Lp; j += 8) best8 = max8(best8, load8(s + j));
    const float best = max_lane8(best8);
    Float8 total8 = {};
    for (int64_t j = 0; j < Lp; j += 8) {
      const Float8 p = exp_nonpositive8(load8(s + j) - best);
      store8(s + j, p);
      total8 += p;
    }
    const float inv_total = 1.f / sum8(total8);
    // Weighted values: four interleaved partial sums per 8 channels.
    float* o = a.out + i * step + col;
    if (D == 16) {  // the usual head width: one broadcast per key
      Float8 lo[4] = {}, hi[4] = {};
      int64_t j = 0;
      for (; j + 4 <= L; j += 4)
#pragma GCC unroll 4
        for (int r = 0; r < 4; ++r) {
          const Float8 p = broadcast8(s[j + r]);
          const float* vj = values.data() + (j + r) * 16;
          lo[r] += p * load8(vj);
          hi[r] += p * load8(vj + 8);
        }
      for (; j < L; ++j) {
        const Float8 p = broadcast8(s[j]);
        lo[0] += p * load8(values.data() + j * 16);
        hi[0] += p * load8(values.data() + j * 16 + 8);
      }
      store8(o, ((lo[0] + lo[1]) + (lo[2] + lo[3])) * inv_total);
      store8(o + 8, ((hi[0] + hi[1]) + (hi[2] + hi[3])) * inv_total);
      continue;
    }
    for (int64_t d0 = 0; d0 < D; d0 += 8) {
      Float8 acc[4] = {};
      int64_t j = 0;
      for (; j + 4 <= L; j += 4)
#pragma GCC unroll 4
        for (int r = 0; r < 4; ++r) acc[r] += broadcast8(s[j + r]) * load8(values.data() + (j + r) * D + d0);
      for (; j < L; ++j) acc[0] += broadcast8(s[j]) * load8(values.data() + j * D + d0);
      store8(o + d0, ((acc[0] + acc[1]) + (acc[2] + acc[3])) * inv_total);
    }
  }
}

}  // namespace

bool long_attention_supported(int64_t head_dim) { return head_dim > 0 && head_dim % 8 == 0; }

torch::Tensor long_attention_cpu(const torch::Tensor& q_in, const torch::Tensor& k_in, const torch::Tensor& v_in,
                                 int64_t heads, const torch::Tensor& forbidden_in) {
  const int64_t L = q_in.size(0), B = q_in.size(1), E = q_in.size(2), H = heads, D = E / heads;
  if (D * H != E || !long_attention_supported(D))
    throw Error("long attention: the head width must be a multiple of 8");
  auto q = q_in.contiguous(), k = k_in.contiguous(), v = v_in.contiguous();
  auto forbidden = forbidden_in.defined() ? forbidden_in.to(torch::kBool).contiguous() : torch::Tensor();
  auto out = torch::empty({L, B, E}, q.options());
  const LongAttentionArgs args{q.data_ptr<float>(), k.data_ptr<float>(), v.data_ptr<float>(),
                               forbidden.defined() ? forbidden.data_ptr<bool>() : nullptr,
                               out.data_ptr<float>(), L, B, E, H, D};
  at::parallel_for(0, B * H, 1, [&](int64_t begin, int64_t end) {
    std::vector<float> keys_t, values, scores;
    for (int64_t bh = begin; bh < end; ++bh) attend_head(args, bh / H, bh % H, keys_t, values, scores);
  });
  return out;
}

}  // namespace taptr
