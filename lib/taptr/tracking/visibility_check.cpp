#include "taptr/tracking/visibility_check.h"

#include "taptr/runtime/error.h"

#include <algorithm>
#include <cmath>
#include <unordered_set>

namespace taptr {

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

void VisibilityCheck::check_frame(const torch::Tensor& gray, std::vector<VisibilityPoint>& points) {
  const torch::Tensor g = gray.contiguous();
  const GrayImage image = gray_image(g, "visibility check");
  if (image.height != height_ || image.width != width_) {
    reset();
    height_ = image.height;
    width_ = image.width;
  }
  std::unordered_set<int64_t> given;
  for (VisibilityPoint& p : points) {
    p.changed = false;
    given.insert(p.id);
    if (p.frames_since_query == 0 && std::isfinite(p.query_x) && std::isfinite(p.query_y)) {
      patches_[p.id] = cut_zero_mean_patch(image, p.query_x, p.query_y, options_.half_window);
      continue;
    }
    const float v = p.visibility;
    const bool uncertain = v > options_.uncertain_low && v <= options_.uncertain_high;
    auto found = patches_.find(p.id);
    if (p.frames_since_query <= 0 || !uncertain || found == patches_.end() || found->second.flat() ||
        !std::isfinite(p.x) || !std::isfinite(p.y))
      continue;
    const ZeroMeanPatch here = cut_zero_mean_patch(image, p.x, p.y, options_.half_window);
    if (here.flat()) continue;
    const double similarity = patch_similarity(here, found->second);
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
