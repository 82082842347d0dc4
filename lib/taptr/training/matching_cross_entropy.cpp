#include "taptr/training/matching_cross_entropy.h"

#include <ATen/Parallel.h>
#include <torch/csrc/autograd/custom_function.h>

#include <cmath>

#include "taptr/model/kernels/cpu_clones.h"
#include "taptr/model/kernels/float8.h"
#include "taptr/runtime/error.h"

namespace taptr {

namespace {

// The log-sum-exp of a row: its maximum, then the sum of exp(x - max).
TAPTR_CPU_CLONES
void row_logsumexp(const float* logits, int64_t rows, int64_t P, float* lse) {
  for (int64_t r = 0; r < rows; ++r) {
    const float* x = logits + r * P;
    float m = -INFINITY;
    for (int64_t j = 0; j < P; ++j) m = x[j] > m ? x[j] : m;
    Float8 acc{};
    int64_t j = 0;
    for (; j + 8 <= P; j += 8) acc += exp_nonpositive8(load8(x + j) - m);
    float sum = sum8(acc);
    for (; j < P; ++j) sum += std::exp(x[j] - m);
    lse[r] = m + std::log(sum);
  }
}

// grad[r, :] = scale[r] * exp(logits[r, :] - lse[r]): the softmax part.
TAPTR_CPU_CLONES
void row_softmax_scaled(const float* logits, const float* lse, const float* scale, int64_t rows, int64_t P,
                        float* grad) {
  for (int64_t r = 0; r < rows; ++r) {
    const float* x = logits + r * P;
    float* g = grad + r * P;
    const float s = scale[r];
    if (s == 0.f) {
      for (int64_t j = 0; j < P; ++j) g[j] = 0.f;
      continue;
    }
    const Float8 l8 = broadcast8(lse[r]);
    int64_t j = 0;
    for (; j + 8 <= P; j += 8) store8(g + j, exp_nonpositive8(load8(x + j) - l8) * s);
    for (; j < P; ++j) g[j] = std::exp(x[j] - lse[r]) * s;
  }
}

struct MatchingCrossEntropy : public torch::autograd::Function<MatchingCrossEntropy> {
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& logits_in,
                               const torch::Tensor& index_in, const torch::Tensor& weight_in,
                               const torch::Tensor& row_weight_in) {
    auto logits = logits_in.contiguous();
    auto index = index_in.contiguous();
    auto weight = weight_in.contiguous();
    auto row_weight = row_weight_in.contiguous();
    const int64_t R = logits.size(0), P = logits.size(1);
    auto lse = torch::empty({R}, logits.options());
    const float* x = logits.data_ptr<float>();
    float* l = lse.data_ptr<float>();
    at::parallel_for(0, R, 16, [&](int64_t b, int64_t e) { row_logsumexp(x + b * P, e - b, P, l + b); });
    const int64_t* idx = index.data_ptr<int64_t>();
    const float* w = weight.data_ptr<float>();
    const float* rw = row_weight.data_ptr<float>();
    double total = 0;
    for (int64_t r = 0; r < R; ++r) {
      if (rw[r] == 0.f) continue;
      double wsum = 0, picked = 0;
      for (int k = 0; k < 4; ++k) {
        wsum += w[r * 4 + k];
        picked += static_cast<double>(w[r * 4 + k]) * x[r * P + idx[r * 4 + k]];
      }
      total += static_cast<double>(rw[r]) * (static_cast<double>(l[r]) * wsum - picked);
    }
    ctx->save_for_backward({logits, index, weight, row_weight, lse});
    return torch::tensor(static_cast<float>(total), logits.options());
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grad_outputs) {
    auto saved = ctx->get_saved_variables();
    const auto& logits = saved[0];
    const auto& index = saved[1];
    const auto& weight = saved[2];
    const auto& row_weight = saved[3];
    const auto& lse = saved[4];
    const int64_t R = logits.size(0), P = logits.size(1);
    const float g = grad_outputs[0].item<float>();
    const int64_t* idx = index.data_ptr<int64_t>();
    const float* w = weight.data_ptr<float>();
    const float* rw = row_weight.data_ptr<float>();
    // Per row: g * row_weight * sum_k w, the scale of its softmax.
    auto scale = torch::empty({R}, logits.options());
    float* sc = scale.data_ptr<float>();
    for (int64_t r = 0; r < R; ++r)
      sc[r] = g * rw[r] * (((w[r * 4] + w[r * 4 + 1]) + (w[r * 4 + 2] + w[r * 4 + 3])));
    auto grad = torch::empty_like(logits);
    const float* x = logits.data_ptr<float>();
    const float* l = lse.data_ptr<float>();
    float* gp = grad.data_ptr<float>();
    at::parallel_for(0, R, 16, [&](int64_t b, int64_t e) { row_softmax_scaled(x + b * P, l + b, sc + b, e - b, P, gp + b * P); });
    for (int64_t r = 0; r < R; ++r)
      for (int k = 0; k < 4; ++k) gp[r * P + idx[r * 4 + k]] -= g * rw[r] * w[r * 4 + k];
    return {grad, torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

}  // namespace

torch::Tensor matching_cross_entropy(const torch::Tensor& logits, const torch::Tensor& index,
                                     const torch::Tensor& weight, const torch::Tensor& row_weight) {
  if (!logits.device().is_cpu() || logits.scalar_type() != torch::kFloat32 || logits.dim() != 2)
    throw Error("matching cross-entropy: logits must be a float32 CPU matrix");
  const int64_t R = logits.size(0);
  if (index.sizes() != torch::IntArrayRef({R, 4}) || weight.sizes() != torch::IntArrayRef({R, 4}) ||
      row_weight.sizes() != torch::IntArrayRef({R}))
    throw Error("matching cross-entropy: index and weight must be [rows, 4], row weights [rows]");
  auto idx = index.to(torch::kLong);
  if (R > 0 && (idx.min().item<int64_t>() < 0 || idx.max().item<int64_t>() >= logits.size(1)))
    throw Error("matching cross-entropy: a corner index is outside the row (a non-finite true position?)");
  return MatchingCrossEntropy::apply(logits, idx, weight.to(torch::kFloat32),
                                     row_weight.to(torch::kFloat32));
}

}  // namespace taptr
