// The matching loss's cross-entropy in one pass per row, with its own
// backward (a training kernel, runtime/training_kernels.h).
#pragma once

#include <torch/torch.h>

namespace taptr {

// sum over rows r of row_weight[r] * (logsumexp(logits[r]) * sum_k w[r,k] -
// sum_k w[r,k] * logits[r, index[r,k]]): the cross-entropy of the softmax
// of each row against a target with at most four non-zero cells (the
// bilinear corners of the true position; weights zero where a corner is off
// the map), weighted. logits [R, P] float32 CPU; index [R, 4] int64 in
// [0, P); weight [R, 4]; row_weight [R]. Differentiable in logits only: its
// gradient is row_weight * (softmax * sum_k w - w at the corners), computed
// without the [R, P] log-probabilities and targets that the tensor-op form
// builds.
torch::Tensor matching_cross_entropy(const torch::Tensor& logits, const torch::Tensor& index,
                                     const torch::Tensor& weight, const torch::Tensor& row_weight);

}  // namespace taptr
