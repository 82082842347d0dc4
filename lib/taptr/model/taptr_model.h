// The TAPTR v1 model: backbone, input projection and transformer, with the
// official submodule names so that named_parameters()/named_buffers() are
// the official state_dict keys (including the aliased top-level heads).
//
// The blocks of the paper map onto methods:
//   video preparation   encode_frames()            backbone, input_proj, encoder
//   query preparation   sample_query_features(), initial_content()
//   point decoder       transformer->decoder
//   window update       between_window_delta()     (see window_update.h)
#pragma once

#include <torch/torch.h>

#include <mutex>

#include "taptr/io/config.h"
#include "taptr/model/backbone.h"
#include "taptr/model/debug_sink.h"
#include "taptr/model/feature_levels.h"
#include "taptr/model/transformer.h"

namespace taptr {

// Wall-clock seconds of the stages of encode_frames (accumulated).
struct EncodeTiming {
  double backbone_s = 0;
  double input_proj_s = 0;
  double encoder_s = 0;
};

class TaptrModelImpl : public torch::nn::Module {
 public:
  explicit TaptrModelImpl(const ModelConfig& config);
  const ModelConfig& config() const { return config_; }
  // The resolution frames are resized to (config input_size). No weight
  // depends on it, so a trained model may be fine-tuned or run at another.
  void set_input_size(int height, int width);

  // Feature levels for a model input of height x width.
  FeatureLevels feature_levels(int64_t height, int64_t width) const;

  // Normalised frames [B, 3, H, W] -> encoder memory [B, Len, C]. If
  // debug_index >= 0 the sink receives that frame's intermediates
  // ("debug.backbone.l0", ..., "debug.memory.l3"), each [C, H_l, W_l].
  torch::Tensor encode_frames(const torch::Tensor& frames, const DebugSink& sink = nullptr, int64_t debug_index = -1,
                              EncodeTiming* timing = nullptr);

  // Bilinear samples (align corners, border) of one frame's memory [Len, C]
  // at normalised points xy [n, 2], levels concatenated: [n, L*C].
  torch::Tensor sample_query_features(const torch::Tensor& frame_memory, const torch::Tensor& xy,
                                      const FeatureLevels& levels, bool swap_hw) const;
  // query_feature_initializer of the samples: [n, C].
  torch::Tensor initial_content(const torch::Tensor& samples);

  // Content delta of the between-window update from the initial content, the
  // current content and the last decoder layer's output (all [S, N, C]).
  torch::Tensor between_window_delta(const torch::Tensor& initial, const torch::Tensor& current,
                                     const torch::Tensor& decoder_output);

  // One level of flattened tokens [B, Len, C] as a map [B, C, H_l, W_l].
  static torch::Tensor level_map(const torch::Tensor& tokens, const FeatureLevels& levels, int64_t level);

  torch::nn::ModuleList backbone{nullptr};
  torch::nn::ModuleList input_proj{nullptr};
  Transformer transformer{nullptr};
  torch::nn::Sequential query_between_window_updater{nullptr};

 private:
  // Position encoding of the encoder tokens (sine map + level_embed), [Len, C].
  torch::Tensor level_position(const FeatureLevels& levels, int64_t level, const torch::TensorOptions& options) const;
  torch::Tensor encoder_positions(const FeatureLevels& levels, const torch::TensorOptions& options);
  // input_proj[level] (1x1 convolution + GroupNorm) of one backbone output.
  torch::Tensor project_input(size_t level, const torch::Tensor& feature);

  ModelConfig config_;
  // encoder_positions' last result, reused while its key holds.
  torch::Tensor positions_;
  FeatureLevels positions_levels_;
  const void* positions_embed_ptr_ = nullptr;
  int64_t positions_embed_version_ = -1;
  std::mutex positions_mutex_;
  Backbone backbone_{nullptr};
  std::vector<torch::nn::Sequential> input_proj_;
};
TORCH_MODULE(TaptrModel);

}  // namespace taptr
