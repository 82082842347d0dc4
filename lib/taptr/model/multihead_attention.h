// nn.MultiheadAttention (batch_first = False) with the official parameter
// names: in_proj_weight [3E, E] (rows q, k, v), in_proj_bias, out_proj.
#pragma once

#include <torch/torch.h>

namespace taptr {

class MultiheadAttentionImpl : public torch::nn::Module {
 public:
  MultiheadAttentionImpl(int64_t embed_dim, int64_t num_heads);
  // query/key: [L, B, E], value: [L, B, E]; forbidden: bool [B, L, L], true
  // where attention is not allowed (undefined = no mask). Returns [L, B, E].
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& key, const torch::Tensor& value,
                        const torch::Tensor& forbidden = {});

  torch::Tensor in_proj_weight, in_proj_bias;
  torch::nn::Linear out_proj{nullptr};

 private:
  int64_t embed_dim_, num_heads_;
};
TORCH_MODULE(MultiheadAttention);

}  // namespace taptr
