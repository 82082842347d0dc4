// Frames as the model wants them: RGB float, resized (bilinear) to the model
// input, then ((x/255) - mean) / std with the ImageNet statistics.
#pragma once

#include <torch/torch.h>

namespace taptr {

// video: uint8 [T, H, W, 3] RGB -> float32 [T, 3, out_h, out_w] normalised.
// No resize when the sizes already match.
torch::Tensor prepare_frames(const torch::Tensor& video, int64_t out_h, int64_t out_w);

}  // namespace taptr
