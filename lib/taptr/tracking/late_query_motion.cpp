#include "taptr/tracking/late_query_motion.h"

#include "taptr/runtime/error.h"

#include <algorithm>
#include <cmath>

namespace taptr {

namespace {

// Median of v (the mean of the middle two for an even count); v is reordered.
float median(std::vector<float>& v) {
  const size_t n = v.size(), h = n / 2;
  std::nth_element(v.begin(), v.begin() + h, v.end());
  const float upper = v[h];
  if (n % 2) return upper;
  return 0.5f * (upper + *std::max_element(v.begin(), v.begin() + h));
}

}  // namespace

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

float LateQueryMotion::similarity(const float* a, float xa, float ya, const float* b, float xb, float yb) const {
  const int64_t r = options_.half_window, n = (2 * r + 1) * (2 * r + 1);
  const float max_x = static_cast<float>(width_) - 1.001f, max_y = static_cast<float>(height_) - 1.001f;
  auto sample = [&](const float* img, float x, float y) {
    x = std::clamp(x, 0.0f, max_x);
    y = std::clamp(y, 0.0f, max_y);
    const int64_t x0 = static_cast<int64_t>(std::floor(x)), y0 = static_cast<int64_t>(std::floor(y));
    const float fx = x - static_cast<float>(x0), fy = y - static_cast<float>(y0);
    const float* p = img + y0 * width_ + x0;
    return (p[0] * (1 - fx) + p[1] * fx) * (1 - fy) + (p[width_] * (1 - fx) + p[width_ + 1] * fx) * fy;
  };
  std::vector<float> pa(n), pb(n);
  double ma = 0, mb = 0;
  int64_t k = 0;
  for (int64_t dy = -r; dy <= r; ++dy)
    for (int64_t dx = -r; dx <= r; ++dx, ++k) {
      pa[k] = sample(a, xa + static_cast<float>(dx), ya + static_cast<float>(dy));
      pb[k] = sample(b, xb + static_cast<float>(dx), yb + static_cast<float>(dy));
      ma += pa[k];
      mb += pb[k];
    }
  ma /= static_cast<double>(n);
  mb /= static_cast<double>(n);
  double ab = 0, aa = 0, bb = 0;
  for (k = 0; k < n; ++k) {
    const double u = pa[k] - ma, v = pb[k] - mb;
    ab += u * v;
    aa += u * u;
    bb += v * v;
  }
  const double d = std::sqrt(aa * bb);
  return d > 1e-3 ? static_cast<float>(ab / d) : 0.0f;  // a flat patch says nothing
}

void LateQueryMotion::track_frame(int64_t frame_index, const torch::Tensor& gray, std::vector<MotionPoint>& points) {
  if (gray.dim() != 2 || gray.scalar_type() != torch::kFloat32 || !gray.device().is_cpu())
    throw Error("late-query motion: the frame must be float32 [H, W] on the CPU");
  const torch::Tensor g = gray.contiguous();
  const int64_t h = g.size(0), w = g.size(1);
  if (h < 2 || w < 2) throw Error("late-query motion: the frame must be at least 2x2");
  if (frame_index != last_frame_ + 1 || h != height_ || w != width_) {
    reset();
    height_ = h;
    width_ = w;
  }
  const float* now = g.data_ptr<float>();
  const bool has_previous = !previous_.empty();

  // The positions as given: a late point's neighbours are read before any is changed.
  struct Given {
    float x, y;
    bool visible;
  };
  std::unordered_map<int64_t, Given> by_id;
  for (const MotionPoint& p : points) by_id[p.id] = {p.x, p.y, p.visible};
  for (auto it = states_.begin(); it != states_.end();)  // points no longer given are forgotten
    it = by_id.count(it->first) ? std::next(it) : states_.erase(it);

  std::vector<float> dx, dy;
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
      struct Candidate {
        float distance;
        int64_t id;
        float x, y;
      };
      std::vector<Candidate> candidates;
      for (const MotionPoint& q : points) {
        const Given& at = by_id[q.id];
        if (q.query_frame < frame_index && at.visible && std::isfinite(at.x) && std::isfinite(at.y))
          candidates.push_back({std::hypot(at.x - p.query_x, at.y - p.query_y), q.id, at.x, at.y});
      }
      const size_t k = std::min(candidates.size(), static_cast<size_t>(options_.neighbours));
      std::partial_sort(candidates.begin(), candidates.begin() + k, candidates.end(), [](const Candidate& a, const Candidate& b) {
        return a.distance < b.distance || (a.distance == b.distance && a.id < b.id);
      });
      for (size_t i = 0; i < k; ++i) s.neighbours.push_back({candidates[i].id, candidates[i].x, candidates[i].y});
      states_.emplace(p.id, std::move(s));
      continue;
    }
    PointState& s = found->second;
    if (s.neighbours.empty()) continue;
    // The neighbours' median displacement since the query frame: of those
    // visible now, else of all still given.
    for (int pass = 0; pass < 2 && dx.empty(); ++pass) {
      for (const Neighbour& n : s.neighbours) {
        auto q = by_id.find(n.id);
        if (q == by_id.end() || !std::isfinite(q->second.x) || !std::isfinite(q->second.y)) continue;
        if (pass == 0 && !q->second.visible) continue;
        dx.push_back(q->second.x - n.x0);
        dy.push_back(q->second.y - n.y0);
      }
    }
    float moved_x = s.moved_x, moved_y = s.moved_y;  // no neighbour left: where it was
    if (!dx.empty()) {
      moved_x = p.query_x + median(dx);
      moved_y = p.query_y + median(dy);
    }
    dx.clear();
    dy.clear();
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !has_previous) {
      s.moved_x = moved_x;
      s.moved_y = moved_y;
      continue;
    }
    s.model_score += similarity(previous_.data(), s.model_x, s.model_y, now, p.x, p.y);
    s.moved_score += similarity(previous_.data(), s.moved_x, s.moved_y, now, moved_x, moved_y);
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
  previous_.assign(now, now + h * w);
  last_frame_ = frame_index;
}

}  // namespace taptr
