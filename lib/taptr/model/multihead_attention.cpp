#include "taptr/model/multihead_attention.h"

#include <cmath>
#include <limits>

#include "taptr/model/kernels/fast_linear.h"
#include "taptr/model/kernels/long_attention_cpu.h"
#include "taptr/model/kernels/short_attention_cpu.h"

namespace taptr {

MultiheadAttentionImpl::MultiheadAttentionImpl(int64_t embed_dim, int64_t num_heads)
    : embed_dim_(embed_dim), num_heads_(num_heads) {
  in_proj_weight = register_parameter("in_proj_weight", torch::empty({3 * embed_dim, embed_dim}));
  in_proj_bias = register_parameter("in_proj_bias", torch::zeros({3 * embed_dim}));
  out_proj = register_module("out_proj", torch::nn::Linear(embed_dim, embed_dim));
  torch::nn::init::xavier_uniform_(in_proj_weight);
}

torch::Tensor MultiheadAttentionImpl::forward(const torch::Tensor& query, const torch::Tensor& key,
                                              const torch::Tensor& value, const torch::Tensor& forbidden) {
  const int64_t L = query.size(0), B = query.size(1), E = embed_dim_, H = num_heads_, D = E / H;
  auto w = in_proj_weight.chunk(3, 0);
  auto b = in_proj_bias.chunk(3, 0);
  auto heads = [&](const torch::Tensor& t) {  // [L, B, E] -> [B, H, L, D]
    return t.reshape({L, B, H, D}).permute({1, 2, 0, 3});
  };
  auto q_rows = linear_rows(query, w[0], b[0]) / std::sqrt(static_cast<double>(D));
  auto k_rows = linear_rows(key, w[1], b[1]);
  auto v_rows = linear_rows(value, w[2], b[2]);
  const bool short_sequence = L <= kShortAttentionMaxLength;
  const bool masked = forbidden.defined() && forbidden.any().item<bool>();
  const bool grad = torch::GradMode::is_enabled() &&
                    (q_rows.requires_grad() || k_rows.requires_grad() || v_rows.requires_grad());
  const bool cpu_float = query.device().is_cpu() && query.scalar_type() == torch::kFloat32;
  if (short_sequence && !grad && cpu_float)
    return linear_rows(short_attention_cpu(q_rows, k_rows, v_rows, H, masked ? forbidden : torch::Tensor()), out_proj);
  if (!short_sequence && !grad && cpu_float && long_attention_supported(D))
    return linear_rows(long_attention_cpu(q_rows, k_rows, v_rows, H, masked ? forbidden : torch::Tensor()), out_proj);

  auto q = heads(q_rows), k = heads(k_rows), v = heads(v_rows);
  if (!short_sequence && !grad && query.device().is_cpu()) {
    // Inference: one batch element (frame) at a time, so that its [H, L, L]
    // scores stay in cache between the products and the softmax.
    auto mixed = torch::empty({L, B, H, D}, q.options());
    auto scores = torch::empty({H, L, L}, q.options());
    auto attn = torch::empty({H, L, L}, q.options());
    auto keys_t = k.transpose(-2, -1);
    for (int64_t i = 0; i < B; ++i) {
      at::bmm_out(scores, q[i], keys_t[i]);
      if (masked) scores.masked_fill_(forbidden[i].unsqueeze(0), -std::numeric_limits<float>::infinity());
      at::softmax_out(attn, scores, -1);
      auto mixed_i = mixed.select(1, i).transpose(0, 1);  // [H, L, D] view of [L, H, D]
      at::bmm_out(mixed_i, attn, v[i]);
    }
    return linear_rows(mixed.view({L, B, E}), out_proj);
  }
  // Short sequences (temporal attention in training) as broadcast
  // products: CPU batched matmul would run B x H tiny products.
  auto scores = short_sequence ? (q.unsqueeze(-2) * k.unsqueeze(-3)).sum(-1)  // [B, H, L, L]
                               : torch::matmul(q, k.transpose(-2, -1));
  if (masked) scores = scores.masked_fill(forbidden.unsqueeze(1), -std::numeric_limits<float>::infinity());
  auto attn = torch::softmax(scores, -1);
  auto mixed = short_sequence ? (attn.unsqueeze(-1) * v.unsqueeze(-3)).sum(-2) : torch::matmul(attn, v);
  auto out = mixed.permute({2, 0, 1, 3}).reshape({L, B, E});
  return linear_rows(out, out_proj);
}

}  // namespace taptr
