// One point decoder layer: correlation fusion, then temporal self-attention
// (per point, over the window's frames), spatial self-attention (per frame,
// over points), deformable cross-attention into the frame's encoder memory,
// and the FFN; all post-norm.
#pragma once

#include <torch/torch.h>

#include "taptr/io/config.h"
#include "taptr/model/feature_levels.h"
#include "taptr/model/ms_deform_attn.h"
#include "taptr/model/multihead_attention.h"

namespace taptr {

class PointDecoderLayerImpl : public torch::nn::Module {
 public:
  explicit PointDecoderLayerImpl(const ModelConfig& config);

  // x, query_pos: [S, N, C] (window frame, point). corr: [S, N, L*(2r+1)^2].
  // reference: [S, N, 2]. ca_values: per frame cross_attn->project_value(memory) [Len, C].
  // temporal_forbidden: bool [N, S, S]; spatial_forbidden: bool [S, N, N].
  torch::Tensor forward(torch::Tensor x, const torch::Tensor& query_pos, const torch::Tensor& corr,
                        const torch::Tensor& reference, const std::vector<torch::Tensor>& ca_values, const FeatureLevels& levels,
                        const torch::Tensor& temporal_forbidden, const torch::Tensor& spatial_forbidden);

  MSDeformAttn cross_attn{nullptr};
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr}, norm3{nullptr}, norm_temp{nullptr};
  MultiheadAttention self_attn{nullptr}, temp_self_attn{nullptr};
  torch::nn::Linear linear1{nullptr}, linear2{nullptr};
  torch::nn::Sequential corr_fuser{nullptr};
};
TORCH_MODULE(PointDecoderLayer);

}  // namespace taptr
