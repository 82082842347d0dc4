#include "taptr/model/transformer.h"

namespace taptr {

TransformerImpl::TransformerImpl(const ModelConfig& c) {
  const int64_t C = c.hidden_dim;
  level_embed = register_parameter("level_embed", torch::randn({c.num_feature_levels, C}));
  encoder = register_module("encoder", DeformableEncoder(c));
  decoder = register_module("decoder", PointDecoder(c));
  query_feature_initializer =
      register_module("query_feature_initializer", torch::nn::Linear(c.num_feature_levels * C, C));
}

}  // namespace taptr
