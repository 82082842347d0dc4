#include "taptr/tracking/neighbour_motion.h"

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

std::vector<Neighbour> nearest_neighbours(std::vector<Neighbour> candidates, float x, float y, int64_t count) {
  const size_t k = std::min(candidates.size(), static_cast<size_t>(std::max<int64_t>(count, 0)));
  std::partial_sort(candidates.begin(), candidates.begin() + k, candidates.end(), [&](const Neighbour& a, const Neighbour& b) {
    const float da = std::hypot(a.x0 - x, a.y0 - y), db = std::hypot(b.x0 - x, b.y0 - y);
    return da < db || (da == db && a.id < b.id);
  });
  candidates.resize(k);
  return candidates;
}

bool median_displacement(const std::vector<Neighbour>& neighbours,
                         const std::unordered_map<int64_t, GivenPosition>& now, float* dx, float* dy) {
  std::vector<float> xs, ys;
  for (int pass = 0; pass < 2 && xs.empty(); ++pass)
    for (const Neighbour& n : neighbours) {
      auto q = now.find(n.id);
      if (q == now.end() || !std::isfinite(q->second.x) || !std::isfinite(q->second.y)) continue;
      if (pass == 0 && !q->second.visible) continue;
      xs.push_back(q->second.x - n.x0);
      ys.push_back(q->second.y - n.y0);
    }
  if (xs.empty()) return false;
  *dx = median(xs);
  *dy = median(ys);
  return true;
}

}  // namespace taptr
