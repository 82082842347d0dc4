// The feature levels as one token sequence: the input projections' maps
// [B, C, H_l, W_l] flattened and transposed to [B, H_l*W_l, C] and joined
// over the levels, as the official flatten(2).transpose(1, 2) and cat. At
// CPU float inference a blocked transpose writes the sequence directly:
// LibTorch's cat of the transposed views took 1.1 ms per 256x256 frame of
// the default model at one thread, the blocked loop 0.3 in a harness
// (docs/performance.md).
#pragma once

#include <torch/torch.h>

#include <vector>

namespace taptr {

// maps: one [B, C, H_l, W_l] tensor per level, the same B and C. Returns
// [B, sum of H_l*W_l, C], contiguous.
torch::Tensor level_tokens(const std::vector<torch::Tensor>& maps);

}  // namespace taptr
