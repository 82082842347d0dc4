// Frames as the model wants them: RGB float, resized (bilinear) to the model
// input, then ((x/255) - mean) / std with the ImageNet statistics.
#pragma once

#include <torch/torch.h>

namespace taptr {

// video: uint8 [T, H, W, 3] RGB -> float32 [T, 3, out_h, out_w] normalised.
// No resize when the sizes already match.
torch::Tensor prepare_frames(const torch::Tensor& video, int64_t out_h, int64_t out_w);

// frame: uint8 [H, W, 3] RGB -> float32 [out_h, out_w] on the CPU, the mean
// of the channels (0..255), resized like prepare_frames(): the image of the
// sub-pixel refinement.
torch::Tensor prepare_gray(const torch::Tensor& frame, int64_t out_h, int64_t out_w);

// gray: float32 [H, W] (from prepare_gray) -> float32 [out_h, out_w], resized
// the same way; the same tensor when the sizes already match.
torch::Tensor resize_gray(const torch::Tensor& gray, int64_t out_h, int64_t out_w);

}  // namespace taptr
