// CPU kernel of the cost-volume samples without the volume:
// each query is correlated with its frame's mapped features only at the
// (2r+2)^2 integer positions that its (2r+1)^2 bilinear samples touch, per
// level. A decoder layer needs 64 positions of a 40x40 map at radius 3, so
// this does far less work than the full volume, and touches far less memory.
#pragma once

#include <torch/torch.h>

#include <vector>

namespace taptr {

// Per level of one frame, maps [C, H, W] -> the channel-major copies
// [H, C, W] that the kernel's 8x8 block path reads (radius 3, maps of at
// least 8x8); undefined where that path cannot run.
std::vector<torch::Tensor> local_correlation_planes(const std::vector<torch::Tensor>& maps, int64_t radius);

// rows[s][l]: frame s, level l mapped features as [H_l*W_l, C] contiguous
// rows (heights[l] x widths[l]); planes[s][l]: local_correlation_planes of
// the same maps (or empty: rows only); queries [S, N, C] contiguous; cx, cy
// [S, N]: the sampling centres in level-0 pixels (level l divides them by
// 2^l). Samples are border-clamped, align-corners bilinear, scaled by
// `scale`, in the cost volume's order: [S, N, L*(2r+1)^2], index a*(2r+1)+b
// for x offset a-r and y offset b-r.
torch::Tensor local_correlation_cpu(const std::vector<std::vector<torch::Tensor>>& rows,
                                    const std::vector<std::vector<torch::Tensor>>& planes,
                                    const std::vector<int64_t>& heights, const std::vector<int64_t>& widths,
                                    const torch::Tensor& queries, const torch::Tensor& cx, const torch::Tensor& cy,
                                    int64_t radius, float scale);

// local_correlation_cpu with its own backward pass (training): gradients
// flow to the rows, the queries and the centres (cx, cy), as autograd
// through the full volume and grid_sample gives them up to float rounding
// (a centre's gradient is zero where border clamping moves a sample, as
// there). planes are only read, never differentiated.
torch::Tensor local_correlation_differentiable(const std::vector<std::vector<torch::Tensor>>& rows,
                                               const std::vector<std::vector<torch::Tensor>>& planes,
                                               const std::vector<int64_t>& heights,
                                               const std::vector<int64_t>& widths, const torch::Tensor& queries,
                                               const torch::Tensor& cx, const torch::Tensor& cy, int64_t radius,
                                               float scale);

}  // namespace taptr
