// Multi-scale deformable attention (MSDeformAttn): every query samples
// n_points locations per head and level around its reference point, with
// bilinear interpolation and zero padding (grid_sample, align_corners=False).
#pragma once

#include <torch/torch.h>

#include "taptr/model/feature_levels.h"

namespace taptr {

class MSDeformAttnImpl : public torch::nn::Module {
 public:
  MSDeformAttnImpl(int64_t d_model, int64_t n_levels, int64_t n_heads, int64_t n_points);

  // value_proj applied to value tokens [B, Len, C] (cacheable per frame).
  torch::Tensor project_value(const torch::Tensor& value_tokens);

  // query [B, Lq, C]; reference [B, Lq, 2] normalised (x, y), shared by all
  // levels; values: B tensors [Len, C] from project_value (one per batch
  // element, so cached per-frame values need no stacking). Returns [B, Lq, C].
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& reference,
                        const std::vector<torch::Tensor>& values, const FeatureLevels& levels);
  // The same with the values of all batch elements in one tensor [B, Len, C].
  torch::Tensor forward_batched(const torch::Tensor& query, const torch::Tensor& reference,
                                const torch::Tensor& projected_value, const FeatureLevels& levels) {
    return forward(query, reference, projected_value.unbind(0), levels);
  }

  // Forces the grid_sample formulation everywhere (to compare the two).
  void set_use_grid_sample(bool on) { use_grid_sample_ = on; }

  torch::nn::Linear sampling_offsets{nullptr}, attention_weights{nullptr}, value_proj{nullptr},
      output_proj{nullptr};

 private:
  int64_t d_model_, n_levels_, n_heads_, n_points_;
  bool use_grid_sample_ = false;
};
TORCH_MODULE(MSDeformAttn);

}  // namespace taptr
