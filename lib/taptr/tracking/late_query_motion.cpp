#include "taptr/tracking/late_query_motion.h"

#include "taptr/runtime/error.h"

#include <algorithm>
#include <cmath>

namespace taptr {

LateQueryMotion::LateQueryMotion(LateQueryMotionOptions options) : options_(options) {
  if (options_.neighbours < 1) throw Error("late-query motion: neighbours must be at least 1");
  if (options_.half_window < 1) throw Error("late-query motion: half window must be at least 1");
  if (!std::isfinite(options_.margin)) throw Error("late-query motion: margin must be finite");
}

void LateQueryMotion::reset() {
  states_.clear();
  previous_.clear();
  last_frame_ = -1;
  height_ = width_ = 0;
}

double LateQueryMotion::similarity(const GrayImage& a, float xa, float ya, const GrayImage& b, float xb, float yb) const {
  return patch_similarity(cut_zero_mean_patch(a, xa, ya, options_.half_window),
                          cut_zero_mean_patch(b, xb, yb, options_.half_window));
}

void LateQueryMotion::track_frame(int64_t frame_index, const torch::Tensor& gray, std::vector<MotionPoint>& points) {
  const torch::Tensor g = gray.contiguous();
  const GrayImage now = gray_image(g, "late-query motion");
  const int64_t h = now.height, w = now.width;
  if (frame_index != last_frame_ + 1 || h != height_ || w != width_) {
    reset();
    height_ = h;
    width_ = w;
  }
  const bool has_previous = !previous_.empty();
  const GrayImage previous{previous_.data(), h, w};

  // The positions as given: a late point's neighbours are read before any is changed.
  std::unordered_map<int64_t, GivenPosition> by_id = given_positions(points, states_);

  for (MotionPoint& p : points) {
    p.replaced = false;
    if (!p.changeable || p.query_frame > frame_index) continue;
    auto found = states_.find(p.id);
    if (found != states_.end() && found->second.query_frame != p.query_frame) {  // queried again
      states_.erase(found);
      found = states_.end();
    }
    if (found == states_.end()) {
      if (p.query_frame != frame_index) continue;  // joined after its query frame: left alone
      PointState s;
      s.query_frame = p.query_frame;
      s.model_x = s.moved_x = p.query_x;
      s.model_y = s.moved_y = p.query_y;
      // The nearest points queried before this frame and visible at it.
      std::vector<Neighbour> candidates;
      for (const MotionPoint& q : points) {
        const GivenPosition& at = by_id[q.id];
        if (q.query_frame < frame_index && at.visible && std::isfinite(at.x) && std::isfinite(at.y))
          candidates.push_back({q.id, at.x, at.y});
      }
      s.neighbours = nearest_neighbours(std::move(candidates), p.query_x, p.query_y, options_.neighbours);
      states_.emplace(p.id, std::move(s));
      continue;
    }
    PointState& s = found->second;
    if (s.neighbours.empty()) continue;
    float moved_x = s.moved_x, moved_y = s.moved_y;  // no neighbour left: where it was
    float dx = 0, dy = 0;
    if (options_.scene_fit ? scene_displacement(s.neighbours, by_id, p.query_x, p.query_y, &dx, &dy)
                           : median_displacement(s.neighbours, by_id, &dx, &dy)) {
      moved_x = p.query_x + dx;
      moved_y = p.query_y + dy;
    }
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !has_previous) {
      s.moved_x = moved_x;
      s.moved_y = moved_y;
      continue;
    }
    s.model_score += similarity(previous, s.model_x, s.model_y, now, p.x, p.y);
    s.moved_score += similarity(previous, s.moved_x, s.moved_y, now, moved_x, moved_y);
    s.frames += 1;
    s.model_x = p.x;
    s.model_y = p.y;
    s.moved_x = moved_x;
    s.moved_y = moved_y;
    if (s.moved_score > s.model_score + options_.margin * static_cast<double>(s.frames)) {
      p.x = moved_x;
      p.y = moved_y;
      p.replaced = true;
    }
  }
  previous_.assign(now.data, now.data + h * w);
  last_frame_ = frame_index;
}

}  // namespace taptr
