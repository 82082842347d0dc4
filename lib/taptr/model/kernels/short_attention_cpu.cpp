#include "taptr/model/kernels/short_attention_cpu.h"

#include <ATen/Parallel.h>

#include <cmath>
#include <limits>

#include "taptr/runtime/error.h"

namespace taptr {

torch::Tensor short_attention_cpu(const torch::Tensor& q_in, const torch::Tensor& k_in, const torch::Tensor& v_in,
                                  int64_t heads, const torch::Tensor& forbidden_in) {
  const int64_t L = q_in.size(0), B = q_in.size(1), E = q_in.size(2), H = heads, D = E / heads;
  if (L > kShortAttentionMaxLength || D * H != E)
    throw Error("short attention: sequence too long or width not divisible by the heads");
  auto q = q_in.contiguous(), k = k_in.contiguous(), v = v_in.contiguous();
  const bool masked = forbidden_in.defined();
  auto forbidden = masked ? forbidden_in.to(torch::kBool).contiguous() : torch::Tensor();
  auto out = torch::empty({L, B, E}, q.options());
  const float* qp = q.data_ptr<float>();
  const float* kp = k.data_ptr<float>();
  const float* vp = v.data_ptr<float>();
  const bool* fp = masked ? forbidden.data_ptr<bool>() : nullptr;
  float* op = out.data_ptr<float>();
  const int64_t step = B * E;  // between consecutive sequence positions
  const float minus_inf = -std::numeric_limits<float>::infinity();

  at::parallel_for(0, B, 16, [&](int64_t begin, int64_t end) {
    float scores[kShortAttentionMaxLength];
    for (int64_t b = begin; b < end; ++b) {
      for (int64_t h = 0; h < H; ++h) {
        const int64_t col = b * E + h * D;
        for (int64_t i = 0; i < L; ++i) {
          const float* qi = qp + i * step + col;
          float best = minus_inf;
          for (int64_t j = 0; j < L; ++j) {
            float s = 0.f;
            if (fp && fp[(b * L + i) * L + j]) {
              s = minus_inf;
            } else {
              const float* kj = kp + j * step + col;
              for (int64_t d = 0; d < D; ++d) s += qi[d] * kj[d];
            }
            scores[j] = s;
            best = std::max(best, s);
          }
          // A fully forbidden row gives NaN, as softmax over -inf does.
          float total = 0.f;
          for (int64_t j = 0; j < L; ++j) {
            scores[j] = std::exp(scores[j] - best);
            total += scores[j];
          }
          float* o = op + i * step + col;
          for (int64_t d = 0; d < D; ++d) o[d] = 0.f;
          for (int64_t j = 0; j < L; ++j) {
            const float a = scores[j] / total;
            const float* vj = vp + j * step + col;
            for (int64_t d = 0; d < D; ++d) o[d] += a * vj[d];
          }
        }
      }
    }
  });
  return out;
}

}  // namespace taptr
