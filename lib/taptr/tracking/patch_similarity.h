// Zero-mean patches of grey frames and their normalized cross-correlation:
// how the refinement's later stages (late-query motion, re-acquisition, the
// visibility check) ask whether a point looks like itself.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <vector>

namespace taptr {

// A grey frame: float32 [height, width], row-major, intensities 0..255.
struct GrayImage {
  const float* data = nullptr;
  int64_t height = 0, width = 0;
};

// Checks that `gray` is float32 [H, W] (at least 2x2) on the CPU and
// contiguous; `who` names the stage in the error.
GrayImage gray_image(const torch::Tensor& gray, const char* who);

struct ZeroMeanPatch {
  std::vector<float> value;  // the (2 half_window + 1)^2 samples less their mean
  double norm = 0;
  bool flat() const { return norm < 1e-3; }  // a flat patch says nothing
};

// The image at (x, y), bilinear, with the position clamped to the image.
float sample_bilinear(const GrayImage& image, float x, float y);

// The patch around (x, y), sampled with sample_bilinear().
ZeroMeanPatch cut_zero_mean_patch(const GrayImage& image, float x, float y, int64_t half_window);

// Zero-mean NCC of two patches of one size, in -1..1; 0 when either is flat.
double patch_similarity(const ZeroMeanPatch& a, const ZeroMeanPatch& b);

}  // namespace taptr
