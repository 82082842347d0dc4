// "transformer" of the official model: level embedding, deformable encoder,
// point decoder and the query content initializer.
#pragma once

#include <torch/torch.h>

#include "taptr/io/config.h"
#include "taptr/model/deformable_encoder.h"
#include "taptr/model/point_decoder.h"

namespace taptr {

class TransformerImpl : public torch::nn::Module {
 public:
  explicit TransformerImpl(const ModelConfig& config);

  torch::Tensor level_embed;  // [L, C]
  DeformableEncoder encoder{nullptr};
  PointDecoder decoder{nullptr};
  torch::nn::Linear query_feature_initializer{nullptr};  // L*C -> C
};
TORCH_MODULE(Transformer);

}  // namespace taptr
