#include "taptr/tracking/visibility_check.h"

#include "taptr/runtime/error.h"

#include <algorithm>
#include <cmath>
#include <unordered_set>

namespace taptr {

namespace {

constexpr double kFlat = 1e-3;  // a patch norm below this: flat, it says nothing

}  // namespace

VisibilityCheck::VisibilityCheck(VisibilityCheckOptions options) : options_(options) {
  const auto& o = options_;
  if (o.half_window < 1) throw Error("visibility check: half window must be at least 1");
  if (!(o.uncertain_low >= 0 && o.uncertain_low <= 0.5f && o.uncertain_high >= 0.5f && o.uncertain_high <= 1))
    throw Error("visibility check: the uncertain band must hold 0.5, within 0..1");
  if (!(o.reveal_similarity >= -1 && o.reveal_similarity <= 1 && o.hide_similarity >= -1 && o.hide_similarity <= 1 &&
        o.hide_similarity <= o.reveal_similarity))
    throw Error("visibility check: similarities must be within -1..1, the hiding one at most the revealing one");
}

void VisibilityCheck::reset() {
  patches_.clear();
  height_ = width_ = 0;
}

std::vector<float> VisibilityCheck::cut(const float* image, float x, float y, double* norm) const {
  const int64_t r = options_.half_window;
  const float max_x = static_cast<float>(width_) - 1.001f, max_y = static_cast<float>(height_) - 1.001f;
  std::vector<float> v;
  v.reserve(static_cast<size_t>((2 * r + 1) * (2 * r + 1)));
  double mean = 0;
  for (int64_t dy = -r; dy <= r; ++dy)
    for (int64_t dx = -r; dx <= r; ++dx) {
      const float sx = std::clamp(x + static_cast<float>(dx), 0.0f, max_x);
      const float sy = std::clamp(y + static_cast<float>(dy), 0.0f, max_y);
      const int64_t x0 = static_cast<int64_t>(std::floor(sx)), y0 = static_cast<int64_t>(std::floor(sy));
      const float fx = sx - static_cast<float>(x0), fy = sy - static_cast<float>(y0);
      const float* p = image + y0 * width_ + x0;
      v.push_back((p[0] * (1 - fx) + p[1] * fx) * (1 - fy) + (p[width_] * (1 - fx) + p[width_ + 1] * fx) * fy);
      mean += v.back();
    }
  mean /= static_cast<double>(v.size());
  double ss = 0;
  for (float& a : v) {
    a = static_cast<float>(a - mean);
    ss += static_cast<double>(a) * a;
  }
  *norm = std::sqrt(ss);
  return v;
}

void VisibilityCheck::check_frame(const torch::Tensor& gray, std::vector<VisibilityPoint>& points) {
  if (gray.dim() != 2 || gray.scalar_type() != torch::kFloat32 || !gray.device().is_cpu())
    throw Error("visibility check: the frame must be float32 [H, W] on the CPU");
  const torch::Tensor g = gray.contiguous();
  if (g.size(0) < 2 || g.size(1) < 2) throw Error("visibility check: the frame must be at least 2x2");
  if (g.size(0) != height_ || g.size(1) != width_) {
    reset();
    height_ = g.size(0);
    width_ = g.size(1);
  }
  const float* image = g.data_ptr<float>();
  std::unordered_set<int64_t> given;
  for (VisibilityPoint& p : points) {
    p.changed = false;
    given.insert(p.id);
    if (p.frames_since_query == 0 && std::isfinite(p.query_x) && std::isfinite(p.query_y)) {
      QueryPatch q;
      q.value = cut(image, p.query_x, p.query_y, &q.norm);
      patches_[p.id] = std::move(q);
      continue;
    }
    const float v = p.visibility;
    const bool uncertain = v > options_.uncertain_low && v <= options_.uncertain_high;
    auto found = patches_.find(p.id);
    if (p.frames_since_query <= 0 || !uncertain || found == patches_.end() || found->second.norm < kFlat ||
        !std::isfinite(p.x) || !std::isfinite(p.y))
      continue;
    double norm = 0;
    const std::vector<float> here = cut(image, p.x, p.y, &norm);
    if (norm < kFlat) continue;
    double dot = 0;
    for (size_t k = 0; k < here.size(); ++k) dot += static_cast<double>(here[k]) * found->second.value[k];
    const double similarity = dot / (norm * found->second.norm);
    const bool visible = v > 0.5f;
    if ((!visible && similarity >= options_.reveal_similarity) || (visible && similarity < options_.hide_similarity)) {
      // Mirrored about 0.5; a model exactly at 0.5 is moved just past it.
      p.visibility = visible ? std::min(1.0f - v, 0.5f) : std::max(1.0f - v, std::nextafter(0.5f, 1.0f));
      p.changed = true;
    }
  }
  for (auto it = patches_.begin(); it != patches_.end();)
    it = given.count(it->first) ? std::next(it) : patches_.erase(it);
}

}  // namespace taptr
