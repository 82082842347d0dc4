#include "taptr/tracking/patch_similarity.h"

#include "taptr/runtime/error.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace taptr {

GrayImage gray_image(const torch::Tensor& gray, const char* who) {
  if (gray.dim() != 2 || gray.scalar_type() != torch::kFloat32 || !gray.device().is_cpu() || !gray.is_contiguous())
    throw Error(std::string(who) + ": the frame must be float32 [H, W], contiguous, on the CPU");
  if (gray.size(0) < 2 || gray.size(1) < 2) throw Error(std::string(who) + ": the frame must be at least 2x2");
  return {gray.data_ptr<float>(), gray.size(0), gray.size(1)};
}

float sample_bilinear(const GrayImage& image, float x, float y) {
  const int64_t w = image.width;
  x = std::clamp(x, 0.0f, static_cast<float>(w) - 1.001f);
  y = std::clamp(y, 0.0f, static_cast<float>(image.height) - 1.001f);
  const int64_t x0 = static_cast<int64_t>(std::floor(x)), y0 = static_cast<int64_t>(std::floor(y));
  const float fx = x - static_cast<float>(x0), fy = y - static_cast<float>(y0);
  const float* p = image.data + y0 * w + x0;
  return (p[0] * (1 - fx) + p[1] * fx) * (1 - fy) + (p[w] * (1 - fx) + p[w + 1] * fx) * fy;
}

ZeroMeanPatch cut_zero_mean_patch(const GrayImage& image, float x, float y, int64_t half_window) {
  const int64_t r = half_window;
  ZeroMeanPatch patch;
  std::vector<float>& v = patch.value;
  v.reserve(static_cast<size_t>((2 * r + 1) * (2 * r + 1)));
  double mean = 0;
  for (int64_t dy = -r; dy <= r; ++dy)
    for (int64_t dx = -r; dx <= r; ++dx) {
      v.push_back(sample_bilinear(image, x + static_cast<float>(dx), y + static_cast<float>(dy)));
      mean += v.back();
    }
  mean /= static_cast<double>(v.size());
  double ss = 0;
  for (float& a : v) {
    a = static_cast<float>(a - mean);
    ss += static_cast<double>(a) * a;
  }
  patch.norm = std::sqrt(ss);
  return patch;
}

double patch_similarity(const ZeroMeanPatch& a, const ZeroMeanPatch& b) {
  if (a.flat() || b.flat() || a.value.size() != b.value.size()) return 0.0;
  double dot = 0;
  for (size_t k = 0; k < a.value.size(); ++k) dot += static_cast<double>(a.value[k]) * b.value[k];
  return dot / (a.norm * b.norm);
}

}  // namespace taptr
