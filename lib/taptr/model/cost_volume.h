// The cost volume (CorrBlock): per window, each (frame, point) query vector
// is correlated with 1x1-conv-mapped encoder memory of its own frame at all
// levels; every decoder layer samples a (2r+1)^2 grid per level around its
// current reference point.
#pragma once

#include <torch/torch.h>

#include <vector>

#include "taptr/io/config.h"
#include "taptr/model/feature_levels.h"

namespace taptr {

class CostVolumeImpl : public torch::nn::Module {
 public:
  explicit CostVolumeImpl(const ModelConfig& config);

  // One frame's memory tokens [Len, C] -> per level mapped maps [C, H_l, W_l]
  // (per frame, so cacheable across windows).
  std::vector<torch::Tensor> map_memory(const torch::Tensor& memory, const FeatureLevels& levels);

  // How a window's correlation samples are computed; all give the same
  // numbers up to float rounding.
  enum class Method {
    automatic,  // local on CPU (with gradients: where training_kernels()), else volumes (features if too large)
    volumes,    // one matrix product per frame and level, sampled per layer
    features,   // features sampled per layer, then correlated (bilinear sampling is linear)
    local,      // correlations only where the samples need them (CPU; its own backward in training)
  };
  // The cost volume of a window, ready to be sampled by every decoder layer.
  struct Prepared {
    Method method = Method::volumes;
    std::vector<torch::Tensor> volumes;  // volumes: per level [S*N, 1, H_l, W_l]
    std::vector<std::vector<torch::Tensor>> maps;  // features: maps[s][level] [C, H_l, W_l]
    std::vector<std::vector<torch::Tensor>> rows;    // local: rows[s][level] [H_l*W_l, C]
    std::vector<std::vector<torch::Tensor>> planes;  // local: the same as [H_l, C, W_l] where used
    std::vector<int64_t> heights, widths;
    torch::Tensor queries;
    int64_t S = 0, N = 0, H0 = 0, W0 = 0;
  };
  // maps[s][level] for the S frames; queries [S, N, C] (corr_query_proj of
  // the window's content). Automatic volumes stay under max_volume_values
  // floats in all.
  Prepared prepare(const std::vector<std::vector<torch::Tensor>>& maps, const torch::Tensor& queries,
                   Method method = Method::automatic, int64_t max_volume_values = int64_t(1) << 27) const;
  // Samples at references [S, N, 2]: [S, N, L*(2r+1)^2] (order as below).
  torch::Tensor sample(const Prepared& prepared, const torch::Tensor& reference, bool swap_hw) const;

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
