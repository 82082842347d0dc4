// CPU kernels of the multi-scale deformable attention sampling: for every
// query and head, the attention-weighted sum of bilinear samples (zero
// padding, pixel centres at +0.5) of that head's value channels, and its
// gradients. Same result as the grid_sample formulation, without
// materialising the [B*M, D, Lq, L*P] sample tensor or, in training, one
// zero-filled value gradient per level and frame.
#pragma once

#include <torch/torch.h>

#include <vector>

#include "taptr/model/feature_levels.h"

namespace taptr {

// values: B tensors [Len, M*D] (one per batch element, e.g. per frame),
// reference [B, Lq, 2] (normalised x, y), offsets [B, Lq, M, L, P, 2] in
// pixels of each level (location = reference + offset / (W_l, H_l)),
// weights [B, Lq, M, L, P]; float32 CPU. Returns [B, Lq, M*D].
torch::Tensor ms_deform_attn_sample_cpu(const std::vector<torch::Tensor>& values, int64_t heads,
                                        const torch::Tensor& reference, const torch::Tensor& offsets,
                                        const torch::Tensor& weights, const FeatureLevels& levels);

// The same with the attention weights given as logits [B, Lq, M, L, P]:
// softmax over each head's L*P logits inside the kernel (inference).
torch::Tensor ms_deform_attn_sample_cpu_from_logits(const std::vector<torch::Tensor>& values, int64_t heads,
                                                    const torch::Tensor& reference, const torch::Tensor& offsets,
                                                    const torch::Tensor& logits, const FeatureLevels& levels);

// The same, differentiable (autograd) with respect to the values, the
// reference, the offsets and the weights: the training path on CPU.
torch::Tensor ms_deform_attn_sample_cpu_differentiable(const std::vector<torch::Tensor>& values, int64_t heads,
                                                       const torch::Tensor& reference, const torch::Tensor& offsets,
                                                       const torch::Tensor& weights, const FeatureLevels& levels);

}  // namespace taptr
