#include "taptr/model/point_decoder_layer.h"

#include "taptr/model/kernels/fast_linear.h"
#include "taptr/model/kernels/residual_norm_cpu.h"
#include "taptr/model/mlp.h"

namespace taptr {

PointDecoderLayerImpl::PointDecoderLayerImpl(const ModelConfig& c) {
  const int64_t C = c.hidden_dim;
  auto ln = [&] { return torch::nn::LayerNorm(torch::nn::LayerNormOptions({C})); };
  cross_attn = register_module("cross_attn", MSDeformAttn(C, c.num_feature_levels, c.nheads, c.dec_n_points));
  norm1 = register_module("norm1", ln());
  self_attn = register_module("self_attn", MultiheadAttention(C, c.nheads));
  norm2 = register_module("norm2", ln());
  temp_self_attn = register_module("temp_self_attn", MultiheadAttention(C, c.nheads));
  norm_temp = register_module("norm_temp", ln());
  linear1 = register_module("linear1", torch::nn::Linear(C, c.dim_feedforward));
  linear2 = register_module("linear2", torch::nn::Linear(c.dim_feedforward, C));
  norm3 = register_module("norm3", ln());
  const int64_t corr_dim = static_cast<int64_t>(c.num_feature_levels) * c.corr_samples_per_level();
  corr_fuser = register_module("corr_fuser", two_layer_sequential(C + corr_dim, C, C));
}

torch::Tensor PointDecoderLayerImpl::forward(torch::Tensor x, const torch::Tensor& query_pos, const torch::Tensor& corr,
                                             const torch::Tensor& reference, const std::vector<torch::Tensor>& ca_values,
                                             const FeatureLevels& levels, const torch::Tensor& temporal_forbidden,
                                             const torch::Tensor& spatial_forbidden) {
  // Correlation fusion replaces the content (no residual).
  x = two_layer_forward(corr_fuser, torch::cat({x, corr}, -1));

  // Temporal self-attention: sequence = frames, batch = points.
  auto q = x + query_pos;
  x = residual_layer_norm(x, temp_self_attn(q, q, x, temporal_forbidden), norm_temp);

  // Spatial self-attention: sequence = points, batch = frames.
  auto xt = x.transpose(0, 1);
  auto qt = (x + query_pos).transpose(0, 1);
  x = residual_layer_norm(x, self_attn(qt, qt, xt, spatial_forbidden).transpose(0, 1), norm2);

  // Deformable cross-attention into each frame's own memory.
  x = residual_layer_norm(x, cross_attn(x + query_pos, reference, ca_values, levels), norm1);

  return residual_layer_norm(x, linear_rows(linear_relu_rows(x, linear1), linear2), norm3);
}

}  // namespace taptr
