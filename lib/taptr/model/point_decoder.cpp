#include "taptr/model/point_decoder.h"

#include "taptr/model/kernels/fast_linear.h"
#include "taptr/model/logit.h"
#include "taptr/model/position_encoding.h"

namespace taptr {

PointDecoderImpl::PointDecoderImpl(const ModelConfig& c) : config_(c) {
  const int64_t C = c.hidden_dim;
  layers = register_module("layers", torch::nn::ModuleList());
  bbox_embed = torch::nn::ModuleList();
  class_embed = torch::nn::ModuleList();
  for (int l = 0; l < c.dec_layers; ++l) {
    layers_.emplace_back(PointDecoderLayer(c));
    layers->push_back(layers_.back());
    bbox_heads_.emplace_back(MLP(C, C, 4, 3));
    bbox_embed->push_back(bbox_heads_.back());
    class_heads_.emplace_back(torch::nn::Linear(C, 3));
    class_embed->push_back(class_heads_.back());
  }
  // Registration order follows the official state_dict.
  ref_point_head = register_module("ref_point_head", MLP(4 * 128, C, C, 2));
  register_module("bbox_embed", bbox_embed);
  register_module("class_embed", class_embed);
  corr_query_proj = register_module("corr_query_proj", two_layer_sequential(C, C, C));
  corr_block = register_module("corr_block", CostVolume(c));
  query_updater = register_module("query_updater", two_layer_sequential(2 * C, C, C));
}

FrameFeatures PointDecoderImpl::frame_features(const torch::Tensor& memory, const FeatureLevels& levels) {
  FrameFeatures f;
  for (auto& layer : layers_) f.ca_values.push_back(layer->cross_attn->project_value(memory));
  f.corr_maps = corr_block->map_memory(memory, levels);
  return f;
}

DecoderOutput PointDecoderImpl::forward(const torch::Tensor& content, const torch::Tensor& loc_logit,
                                        const torch::Tensor& update_mask, const torch::Tensor& tracking_mask,
                                        const WindowFeatures& features, const FeatureLevels& levels, bool swap_hw,
                                        const DebugSink& sink) {
  auto emit = [&](const std::string& name, const torch::Tensor& t) {
    if (sink) sink(name, t);
  };
  // Masks (true = forbidden): attention between a tracked and an untracked
  // query. A mask that would forbid nothing stays undefined, so that the
  // attention calls of every layer need not test it.
  auto mixed = [](const torch::Tensor& m) {  // some row holds both values
    return (m.any(1) & ~m.all(1)).any().item<bool>();
  };
  auto track_ns = tracking_mask.transpose(0, 1);  // [N, S]
  torch::Tensor temporal, spatial;
  if (mixed(track_ns)) temporal = track_ns.unsqueeze(2).logical_xor(track_ns.unsqueeze(1));  // [N, S, S]
  if (mixed(tracking_mask))
    spatial = tracking_mask.unsqueeze(2).logical_xor(tracking_mask.unsqueeze(1));  // [S, N, N]
  auto u = update_mask.unsqueeze(-1).to(content.scalar_type());

  emit("in_content", content);
  emit("in_loc_logit", loc_logit);
  auto corr_query = two_layer_forward(corr_query_proj, content);
  emit("corr_query", corr_query);

  const size_t S = features.size();
  std::vector<std::vector<torch::Tensor>> corr_maps(S);
  for (size_t s = 0; s < S; ++s) corr_maps[s] = features[s]->corr_maps;

  const auto cost_volume = corr_block->prepare(corr_maps, corr_query);

  auto x = content;
  const auto x_init = content;
  auto ref = torch::sigmoid(loc_logit);
  DecoderOutput out;
  for (size_t l = 0; l < layers_.size(); ++l) {
    const std::string sfx = ".layer" + std::to_string(l);
    auto query_pos = ref_point_head(sine_box_embedding(ref, config_.transformer_pe_temperature));
    emit("query_pos" + sfx, query_pos);
    x = x + two_layer_forward(query_updater, torch::cat({x, x_init}, -1));
    auto ref_xy = ref.narrow(-1, 0, 2);
    auto corr = corr_block->sample(cost_volume, ref_xy, swap_hw);
    emit("corr" + sfx, corr);
    std::vector<torch::Tensor> ca_values(S);
    for (size_t s = 0; s < S; ++s) ca_values[s] = features[s]->ca_values[l];
    x = layers_[l]->forward(x, query_pos, corr, ref_xy, ca_values, levels, temporal, spatial);
    emit("hs" + sfx, x);
    auto new_logit = bbox_heads_[l]->forward(x) * u + inverse_sigmoid(ref);
    auto cls = linear_rows(x, class_heads_[l]);
    emit("loc_logit" + sfx, new_logit);
    emit("cls" + sfx, cls);
    out.hidden.push_back(x);
    out.loc_logits.push_back(new_logit);
    out.vis_logits.push_back(cls);
    // The next layer starts from the refined box (detached in training).
    ref = torch::sigmoid(new_logit).detach();
  }
  return out;
}

}  // namespace taptr
