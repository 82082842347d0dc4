// The deformable transformer encoder: per frame, every token of every level
// attends (multi-scale deformable self-attention) around its own position.
#pragma once

#include <torch/torch.h>

#include "taptr/io/config.h"
#include "taptr/model/debug_sink.h"
#include "taptr/model/feature_levels.h"
#include "taptr/model/ms_deform_attn.h"

namespace taptr {

class DeformableEncoderLayerImpl : public torch::nn::Module {
 public:
  explicit DeformableEncoderLayerImpl(const ModelConfig& config);
  torch::Tensor forward(const torch::Tensor& src, const torch::Tensor& pos, const torch::Tensor& reference,
                        const FeatureLevels& levels);

  MSDeformAttn self_attn{nullptr};
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr};
  torch::nn::Linear linear1{nullptr}, linear2{nullptr};
};
TORCH_MODULE(DeformableEncoderLayer);

class DeformableEncoderImpl : public torch::nn::Module {
 public:
  explicit DeformableEncoderImpl(const ModelConfig& config);
  // src, pos: [B, Len, C] -> memory [B, Len, C]. The sink, if set, gets each
  // layer's output as "encoder.layer{i}" ([B, Len, C]).
  torch::Tensor forward(const torch::Tensor& src, const torch::Tensor& pos, const FeatureLevels& levels,
                        const DebugSink& sink = nullptr);

  // Centres of the tokens, ((j+0.5)/W_l, (i+0.5)/H_l): [Len, 2].
  static torch::Tensor reference_points(const FeatureLevels& levels, const torch::TensorOptions& options);

  torch::nn::ModuleList layers{nullptr};

 private:
  std::vector<DeformableEncoderLayer> layers_;
};
TORCH_MODULE(DeformableEncoder);

}  // namespace taptr
