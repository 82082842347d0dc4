#include "taptr/model/taptr_model.h"

#include <mutex>

#include "taptr/model/finite_grid.h"
#include "taptr/model/kernels/cpu_inference.h"
#include "taptr/model/kernels/level_tokens_cpu.h"
#include "taptr/model/mlp.h"
#include "taptr/model/position_encoding.h"
#include "taptr/runtime/error.h"
#include "taptr/runtime/phase_clock.h"

namespace taptr {

TaptrModelImpl::TaptrModelImpl(const ModelConfig& c) : config_(c) {
  c.validate("model config");
  const int64_t C = c.hidden_dim;
  // Registration order follows the official state_dict: transformer,
  // input_proj, backbone, then the top-level heads and updater.
  transformer = register_module("transformer", Transformer(c));
  input_proj = register_module("input_proj", torch::nn::ModuleList());
  for (int l = 0; l < c.num_feature_levels; ++l) {
    const int64_t in = c.backbone_channels(c.return_interm_indices[l]);
    input_proj_.emplace_back(torch::nn::Conv2d(torch::nn::Conv2dOptions(in, C, 1)),
                             torch::nn::GroupNorm(torch::nn::GroupNormOptions(32, C)));
    input_proj->push_back(input_proj_.back());
  }
  backbone_ = Backbone(c);
  backbone = register_module("backbone", torch::nn::ModuleList(backbone_));
  // The official model holds the heads twice (TAPTR.bbox_embed is
  // transformer.decoder.bbox_embed): same modules, two names.
  register_module("bbox_embed", transformer->decoder->bbox_embed);
  register_module("class_embed", transformer->decoder->class_embed);
  query_between_window_updater = register_module("query_between_window_updater", two_layer_sequential(3 * C, C, C));
}

void TaptrModelImpl::set_input_size(int height, int width) {
  ModelConfig c = config_;
  c.input_height = height;
  c.input_width = width;
  c.validate("model input size");
  config_ = c;
}

FeatureLevels TaptrModelImpl::feature_levels(int64_t height, int64_t width) const {
  // Stem: conv stride 2 (k7 p3) and max-pool stride 2 (k3 p1); then each
  // stage after layer1 halves with k3 p1 stride 2: ceil division each time.
  auto half = [](int64_t s) { return (s - 1) / 2 + 1; };
  int64_t h = half(half(height)), w = half(half(width));
  FeatureLevels levels;
  int stage = 0;
  for (int s : config_.return_interm_indices) {
    while (stage < s) {
      h = half(h);
      w = half(w);
      ++stage;
    }
    levels.add(h, w);
  }
  return levels;
}

torch::Tensor TaptrModelImpl::level_map(const torch::Tensor& tokens, const FeatureLevels& levels, int64_t l) {
  const int64_t B = tokens.size(0), C = tokens.size(2);
  return tokens.narrow(1, levels.starts[l], levels.size(l)).transpose(1, 2).reshape({B, C, levels.heights[l], levels.widths[l]});
}

torch::Tensor TaptrModelImpl::level_position(const FeatureLevels& levels, int64_t l,
                                             const torch::TensorOptions& options) const {
  const int64_t C = config_.hidden_dim;
  return sine_position_map(C, levels.heights[l], levels.widths[l], config_.pe_temperatureH, config_.pe_temperatureW,
                           options) +
         transformer->level_embed[l].view({C, 1, 1});
}

torch::Tensor TaptrModelImpl::encoder_positions(const FeatureLevels& levels, const torch::TensorOptions& options) {
  // The encodings depend on the level sizes and level_embed only, so
  // inference computes them once per input size instead of every frame
  // (the sines were about 1 % of a streamed frame).
  const auto& embed = transformer->level_embed;
  const bool reusable = !torch::GradMode::is_enabled() || !embed.requires_grad();
  std::lock_guard<std::mutex> lock(positions_mutex_);  // trackers may share one model across threads
  if (reusable && positions_.defined() && positions_levels_ == levels && positions_.device() == options.device() &&
      positions_.dtype() == options.dtype() && positions_embed_ptr_ == embed.data_ptr() &&
      positions_embed_version_ == embed._version())
    return positions_;
  std::vector<torch::Tensor> per_level;
  for (int64_t l = 0; l < levels.count(); ++l)
    per_level.push_back(level_position(levels, l, options).flatten(1).transpose(0, 1));
  auto pos = torch::cat(per_level, 0);  // [Len, C]
  if (reusable) {
    positions_ = pos;
    positions_levels_ = levels;
    positions_embed_ptr_ = embed.data_ptr();
    positions_embed_version_ = embed._version();
  } else {
    positions_ = torch::Tensor();
  }
  return pos;
}

torch::Tensor TaptrModelImpl::project_input(size_t level, const torch::Tensor& feature) {
  auto& seq = input_proj_[level];
  auto& conv = *seq[0]->as<torch::nn::Conv2dImpl>();
  const bool one_by_one = conv.weight.size(2) == 1 && conv.weight.size(3) == 1;
  if (!one_by_one || !onednn_conv_applies(feature, conv.weight)) return seq->forward(feature);
  // 1x1 convolution, then GroupNorm.
  return seq[1]->as<torch::nn::GroupNormImpl>()->forward(onednn_conv(feature, conv.weight, conv.bias, {1, 1}));
}

torch::Tensor TaptrModelImpl::encode_frames(const torch::Tensor& frames, const DebugSink& sink, int64_t debug_index,
                                            EncodeTiming* timing) {
  PhaseClock lap(timing != nullptr, frames.is_cuda());
  const bool debug = sink && debug_index >= 0;
  auto emit = [&](const std::string& name, const torch::Tensor& batch_map) {
    if (debug) sink(name, batch_map[debug_index]);
  };
  const int64_t B = frames.size(0), C = config_.hidden_dim;
  emit("debug.input", frames);
  auto features = backbone_->body->forward(frames);
  lap(timing ? &timing->backbone_s : nullptr);
  FeatureLevels levels;
  std::vector<torch::Tensor> srcs, poss;  // srcs: the projected maps [B, C, H, W]
  for (size_t l = 0; l < features.size(); ++l) {
    emit("debug.backbone.l" + std::to_string(l), features[l]);
    auto src = project_input(l, features[l]);  // [B, C, H, W]
    emit("debug.input_proj.l" + std::to_string(l), src);
    const int64_t H = src.size(2), W = src.size(3);
    levels.add(H, W);
    if (debug) sink("debug.lvl_pos.l" + std::to_string(l), level_position(levels, l, src.options()));
    srcs.push_back(src);
  }
  auto pos = encoder_positions(levels, srcs.front().options()).unsqueeze(0).expand({B, levels.tokens, C});
  lap(timing ? &timing->input_proj_s : nullptr);
  auto src = level_tokens(srcs);  // [B, tokens, C]
  DebugSink layer_sink = nullptr;
  if (debug) {
    layer_sink = [&](const std::string& name, const torch::Tensor& tokens) {
      for (int64_t l = 0; l < levels.count(); ++l)
        sink("debug." + name + ".l" + std::to_string(l), level_map(tokens, levels, l)[debug_index]);
    };
  }
  auto memory = transformer->encoder->forward(src, pos, levels, layer_sink);
  lap(timing ? &timing->encoder_s : nullptr);
  if (debug)
    for (int64_t l = 0; l < levels.count(); ++l)
      sink("debug.memory.l" + std::to_string(l), level_map(memory, levels, l)[debug_index]);
  return memory;
}

torch::Tensor TaptrModelImpl::sample_query_features(const torch::Tensor& frame_memory, const torch::Tensor& xy,
                                                    const FeatureLevels& levels, bool swap_hw) const {
  namespace F = torch::nn::functional;
  const int64_t n = xy.size(0);
  auto tokens = frame_memory.unsqueeze(0);
  std::vector<torch::Tensor> samples;
  for (int64_t l = 0; l < levels.count(); ++l) {
    const int64_t H = levels.heights[l], W = levels.widths[l];
    auto map = level_map(tokens, levels, l);  // [1, C, H, W]
    torch::Tensor gx, gy;
    if (!swap_hw) {
      gx = 2 * xy.select(1, 0) - 1;
      gy = 2 * xy.select(1, 1) - 1;
    } else {
      // Official quirk: x scaled by H-1 and y by W-1, then normalised by the true size.
      gx = W > 1 ? xy.select(1, 0) * static_cast<double>(H - 1) * (2.0 / static_cast<double>(W - 1)) - 1 : torch::zeros({n}, xy.options());
      gy = H > 1 ? xy.select(1, 1) * static_cast<double>(W - 1) * (2.0 / static_cast<double>(H - 1)) - 1 : torch::zeros({n}, xy.options());
    }
    auto grid = torch::stack({gx, gy}, -1).view({1, 1, n, 2});
    require_finite_grid(grid, map, "the query content sampling");
    auto s = F::grid_sample(map, grid,
                            F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kBorder).align_corners(true));
    samples.push_back(s.view({map.size(1), n}).t());
  }
  return torch::cat(samples, 1);
}

torch::Tensor TaptrModelImpl::initial_content(const torch::Tensor& samples) {
  return transformer->query_feature_initializer(samples);
}

torch::Tensor TaptrModelImpl::between_window_delta(const torch::Tensor& initial, const torch::Tensor& current,
                                                   const torch::Tensor& decoder_output) {
  return two_layer_forward(query_between_window_updater, torch::cat({initial, current, decoder_output}, -1));
}

}  // namespace taptr
