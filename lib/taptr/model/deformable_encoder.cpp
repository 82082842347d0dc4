#include "taptr/model/deformable_encoder.h"

#include "taptr/model/kernels/fast_linear.h"
#include "taptr/model/kernels/residual_norm_cpu.h"

namespace taptr {

DeformableEncoderLayerImpl::DeformableEncoderLayerImpl(const ModelConfig& c) {
  const int64_t C = c.hidden_dim;
  self_attn = register_module("self_attn", MSDeformAttn(C, c.num_feature_levels, c.nheads, c.enc_n_points));
  norm1 = register_module("norm1", torch::nn::LayerNorm(torch::nn::LayerNormOptions({C})));
  linear1 = register_module("linear1", torch::nn::Linear(C, c.dim_feedforward));
  linear2 = register_module("linear2", torch::nn::Linear(c.dim_feedforward, C));
  norm2 = register_module("norm2", torch::nn::LayerNorm(torch::nn::LayerNormOptions({C})));
}

torch::Tensor DeformableEncoderLayerImpl::forward(const torch::Tensor& src, const torch::Tensor& pos,
                                                  const torch::Tensor& reference, const FeatureLevels& levels) {
  auto x = residual_layer_norm(src, self_attn->forward_batched(src + pos, reference, self_attn->project_value(src), levels),
                               norm1);
  if (torch::GradMode::is_enabled()) return norm2(x + linear_rows(linear_relu_rows(x, linear1), linear2));
  // Inference: the FFN row block by row block. Its hidden activations
  // (tokens x dim_feedforward) then stay small enough to be reused from the
  // heap instead of being freshly mapped for every frame, which at 512x512
  // input roughly halves the encoder time. Rows are independent, so the
  // result is the same.
  const int64_t rows_per_block = 2048;
  auto flat = x.reshape({-1, x.size(-1)});
  auto out = torch::empty_like(flat);
  for (int64_t r = 0; r < flat.size(0); r += rows_per_block) {
    const int64_t n = std::min(rows_per_block, flat.size(0) - r);
    auto rows = flat.narrow(0, r, n);
    residual_layer_norm(rows, linear_rows(linear_relu_rows(rows, linear1), linear2), norm2, out.narrow(0, r, n));
  }
  return out.view_as(x);
}

DeformableEncoderImpl::DeformableEncoderImpl(const ModelConfig& c) {
  layers = register_module("layers", torch::nn::ModuleList());
  for (int i = 0; i < c.enc_layers; ++i) {
    layers_.emplace_back(DeformableEncoderLayer(c));
    layers->push_back(layers_.back());
  }
}

torch::Tensor DeformableEncoderImpl::reference_points(const FeatureLevels& levels, const torch::TensorOptions& options) {
  std::vector<torch::Tensor> refs;
  for (int64_t l = 0; l < levels.count(); ++l) {
    const int64_t H = levels.heights[l], W = levels.widths[l];
    // linspace then divide, as the official code does (same rounding).
    auto ys = torch::linspace(0.5, H - 0.5, H, options) / static_cast<double>(H);
    auto xs = torch::linspace(0.5, W - 0.5, W, options) / static_cast<double>(W);
    auto ry = ys.view({H, 1}).expand({H, W}).reshape({-1});
    auto rx = xs.view({1, W}).expand({H, W}).reshape({-1});
    refs.push_back(torch::stack({rx, ry}, -1));
  }
  return torch::cat(refs, 0);
}

torch::Tensor DeformableEncoderImpl::forward(const torch::Tensor& src, const torch::Tensor& pos,
                                             const FeatureLevels& levels, const DebugSink& sink) {
  const int64_t B = src.size(0);
  auto ref = reference_points(levels, src.options()).unsqueeze(0).expand({B, levels.tokens, 2});
  auto x = src;
  for (size_t i = 0; i < layers_.size(); ++i) {
    x = layers_[i]->forward(x, pos, ref, levels);
    if (sink) sink("encoder.layer" + std::to_string(i), x);
  }
  return x;
}

}  // namespace taptr
