#include "taptr/tracking/reacquisition.h"

#include "taptr/runtime/error.h"

#include <cmath>

namespace taptr {

namespace {

// The place within `radius` whole pixels of (cx, cy) whose patch looks most
// like `query` (zero-mean NCC; flat places score 0). The patches share their
// samples: one window of (2 (radius + half_window) + 1)^2 is sampled once,
// and as `query` has zero mean, its dot product with a patch needs no mean.
double best_place(const GrayImage& image, const ZeroMeanPatch& query, float cx, float cy, int64_t radius,
                  int64_t half_window, float* bx, float* by) {
  const int64_t reach = radius + half_window, side = 2 * reach + 1, size = 2 * half_window + 1;
  std::vector<float> window(static_cast<size_t>(side * side));
  for (int64_t j = 0; j < side; ++j)
    for (int64_t i = 0; i < side; ++i)
      window[j * side + i] = sample_bilinear(image, cx + static_cast<float>(i - reach), cy + static_cast<float>(j - reach));
  const double n = static_cast<double>(size * size);
  double best = -2;
  *bx = cx;
  *by = cy;
  for (int64_t oy = -radius; oy <= radius; ++oy)
    for (int64_t ox = -radius; ox <= radius; ++ox) {
      double sum = 0, squares = 0, dot = 0;
      const float* q = query.value.data();
      for (int64_t dy = 0; dy < size; ++dy) {
        const float* row = window.data() + (oy + radius + dy) * side + (ox + radius);
        for (int64_t dx = 0; dx < size; ++dx, ++q) {
          const double v = row[dx];
          sum += v;
          squares += v * v;
          dot += *q * v;
        }
      }
      const double variance = squares - sum * sum / n;  // the patch's squared norm about its mean
      const double similarity = variance >= 1e-6 ? dot / (std::sqrt(variance) * query.norm) : 0.0;
      if (similarity > best) {
        best = similarity;
        *bx = cx + static_cast<float>(ox);
        *by = cy + static_cast<float>(oy);
      }
    }
  return best;
}

}  // namespace

Reacquisition::Reacquisition(ReacquisitionOptions options) : options_(options) {
  const auto& o = options_;
  if (o.neighbours < 1) throw Error("re-acquisition: neighbours must be at least 1");
  if (o.half_window < 1) throw Error("re-acquisition: half window must be at least 1");
  if (o.search_radius < 0 || o.search_radius > 16) throw Error("re-acquisition: search radius must be 0..16 pixels");
  if (!(o.min_similarity >= -1 && o.min_similarity <= 1)) throw Error("re-acquisition: min similarity must be within -1..1");
  if (!(o.min_distance >= 0) || !std::isfinite(o.min_distance))
    throw Error("re-acquisition: min distance must be a non-negative number of pixels");
}

void Reacquisition::reset() {
  states_.clear();
  last_frame_ = -1;
  height_ = width_ = 0;
}

void Reacquisition::track_frame(int64_t frame_index, const torch::Tensor& gray, std::vector<ReacquisitionPoint>& points) {
  const torch::Tensor g = gray.contiguous();
  const GrayImage image = gray_image(g, "re-acquisition");
  if (frame_index <= last_frame_ || image.height != height_ || image.width != width_) {
    reset();
    height_ = image.height;
    width_ = image.width;
  }
  last_frame_ = frame_index;

  // The positions as given: the scene's hypotheses are read before any point is changed.
  std::unordered_map<int64_t, GivenPosition> given = given_positions(points, states_);

  const int64_t r = options_.search_radius, hw = options_.half_window;
  for (ReacquisitionPoint& p : points) {
    p.reacquired = false;
    if (!p.changeable || p.query_frame > frame_index) continue;
    auto found = states_.find(p.id);
    if (found != states_.end() && found->second.query_frame != p.query_frame) {  // queried again
      states_.erase(found);
      found = states_.end();
    }
    if (found == states_.end()) {
      if (p.query_frame != frame_index || !std::isfinite(p.query_x) || !std::isfinite(p.query_y))
        continue;  // joined after its query frame: left alone
      PointState s;
      s.query_frame = p.query_frame;
      s.query_patch = cut_zero_mean_patch(image, p.query_x, p.query_y, hw);
      // Points queried at this frame are where they were asked for; earlier
      // ones count where the tracker sees them.
      std::vector<Neighbour> candidates;
      for (const ReacquisitionPoint& q : points) {
        const GivenPosition& at = given[q.id];
        if (q.id != p.id && q.query_frame <= frame_index && (at.visible || q.query_frame == frame_index) &&
            std::isfinite(at.x) && std::isfinite(at.y))
          candidates.push_back({q.id, at.x, at.y});
      }
      s.neighbours = nearest_neighbours(std::move(candidates), p.query_x, p.query_y, options_.neighbours);
      states_.emplace(p.id, std::move(s));
      continue;
    }
    const PointState& s = found->second;
    float dx = 0, dy = 0;
    if (s.neighbours.empty() || s.query_patch.flat() || !std::isfinite(p.x) || !std::isfinite(p.y) ||
        !(options_.scene_fit ? scene_displacement(s.neighbours, given, p.query_x, p.query_y, &dx, &dy)
                             : median_displacement(s.neighbours, given, &dx, &dy)))
      continue;
    // Every place searched lies within r sqrt(2) of the scene's hypothesis:
    // when that keeps them all within min_distance of the reported position,
    // none could be taken and the search is skipped (most points, well tracked).
    const float cx = p.query_x + dx, cy = p.query_y + dy;
    if (std::hypot(cx - p.x, cy - p.y) + static_cast<float>(r) * std::sqrt(2.0f) < options_.min_distance - 1e-3f)
      continue;
    float bx = 0, by = 0;
    const double best = best_place(image, s.query_patch, cx, cy, r, hw, &bx, &by);
    if (std::hypot(bx - p.x, by - p.y) <= options_.min_distance || best < options_.min_similarity) continue;
    const double reported = patch_similarity(s.query_patch, cut_zero_mean_patch(image, p.x, p.y, hw));
    if (best < reported) continue;
    p.x = bx;
    p.y = by;
    p.reacquired = true;
  }
}

}  // namespace taptr
