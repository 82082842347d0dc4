// The point decoder: runs all its layers on one window of (frame, point)
// queries, refining the reference box in logit space after every layer.
#pragma once

#include <torch/torch.h>

#include <string>
#include <vector>

#include "taptr/io/config.h"
#include "taptr/model/cost_volume.h"
#include "taptr/model/debug_sink.h"
#include "taptr/model/feature_levels.h"
#include "taptr/model/mlp.h"
#include "taptr/model/point_decoder_layer.h"

namespace taptr {

// What a window needs of one frame: computed once per frame, however many
// windows the frame belongs to.
struct FrameFeatures {
  std::vector<torch::Tensor> ca_values;  // per decoder layer: cross-attention values [Len, C]
  std::vector<torch::Tensor> corr_maps;  // per level: cost-volume mapped memory [C, H_l, W_l]
};

// The S frames of a window, in order (pointers into a cache; not owned).
using WindowFeatures = std::vector<const FrameFeatures*>;

struct DecoderOutput {
  std::vector<torch::Tensor> hidden;      // per layer [S, N, C]
  std::vector<torch::Tensor> loc_logits;  // per layer [S, N, 4]
  std::vector<torch::Tensor> vis_logits;  // per layer [S, N, 3]
};

class PointDecoderImpl : public torch::nn::Module {
 public:
  explicit PointDecoderImpl(const ModelConfig& config);

  // Features of one frame's memory [Len, C].
  FrameFeatures frame_features(const torch::Tensor& memory, const FeatureLevels& levels);

  // content [S, N, C]; loc_logit [S, N, 4] (last-layer buffer slice);
  // update_mask, tracking_mask: bool [S, N].
  DecoderOutput forward(const torch::Tensor& content, const torch::Tensor& loc_logit,
                        const torch::Tensor& update_mask, const torch::Tensor& tracking_mask,
                        const WindowFeatures& features, const FeatureLevels& levels, bool swap_hw,
                        const DebugSink& sink = nullptr);

  torch::nn::ModuleList layers{nullptr};
  MLP ref_point_head{nullptr};
  torch::nn::ModuleList bbox_embed{nullptr}, class_embed{nullptr};
  torch::nn::Sequential corr_query_proj{nullptr}, query_updater{nullptr};
  CostVolume corr_block{nullptr};

 private:
  ModelConfig config_;
  std::vector<PointDecoderLayer> layers_;
  std::vector<MLP> bbox_heads_;
  std::vector<torch::nn::Linear> class_heads_;
};
TORCH_MODULE(PointDecoder);

}  // namespace taptr
