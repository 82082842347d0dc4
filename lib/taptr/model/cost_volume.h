// The cost volume (CorrBlock): per window, each (frame, point) query vector
// is correlated with 1x1-conv-mapped encoder memory of its own frame at all
// levels; every decoder layer samples a (2r+1)^2 grid per level around its
// current reference point.
#pragma once

#include <torch/torch.h>

#include <vector>

#include "taptr/config.h"
#include "taptr/model/feature_levels.h"

namespace taptr {

class CostVolumeImpl : public torch::nn::Module {
 public:
  explicit CostVolumeImpl(const ModelConfig& config);

  // One frame's memory tokens [Len, C] -> per level mapped maps [C, H_l, W_l]
  // (per frame, so cacheable across windows).
  std::vector<torch::Tensor> map_memory(const torch::Tensor& memory, const FeatureLevels& levels);

  // Correlation samples for queries [S, N, C] (already through
  // corr_query_proj) at references [S, N, 2] (normalised x, y), each frame s
  // against its own maps (maps[s][level]): [S, N, L*(2r+1)^2], per level
  // index a*(2r+1)+b with x offset a-r, y offset b-r.
  // swap_hw reproduces the official H/W mix-up of the sampling centre.
  torch::Tensor sample(const std::vector<std::vector<torch::Tensor>>& maps, const torch::Tensor& queries,
                       const torch::Tensor& reference, bool swap_hw) const;

  torch::nn::ModuleList fmap_mappers{nullptr};

 private:
  int64_t radius_, channels_;
  std::vector<torch::nn::Conv2d> mappers_;
};
TORCH_MODULE(CostVolume);

}  // namespace taptr
