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

// A neighbour's offset from the point and its displacement since then.
struct Motion {
  float ox, oy, dx, dy;
};

// The neighbours' motions: of those given now and visible, else of all given now.
std::vector<Motion> motions(const std::vector<Neighbour>& neighbours,
                            const std::unordered_map<int64_t, GivenPosition>& now, float x0, float y0) {
  std::vector<Motion> m;
  for (int pass = 0; pass < 2 && m.empty(); ++pass)
    for (const Neighbour& n : neighbours) {
      auto q = now.find(n.id);
      if (q == now.end() || !std::isfinite(q->second.x) || !std::isfinite(q->second.y)) continue;
      if (pass == 0 && !q->second.visible) continue;
      m.push_back({n.x0 - x0, n.y0 - y0, q->second.x - n.x0, q->second.y - n.y0});
    }
  return m;
}

// d = t + [[a, -b], [b, a]] o, least squares over the motions marked in `use`:
// the shift t at the point (offset 0). False when the offsets barely spread.
bool fit_similarity(const std::vector<Motion>& m, const std::vector<char>& use, double* tx, double* ty, double* a,
                    double* b) {
  double n = 0, mox = 0, moy = 0, mdx = 0, mdy = 0;
  for (size_t i = 0; i < m.size(); ++i)
    if (use[i]) {
      n += 1;
      mox += m[i].ox, moy += m[i].oy, mdx += m[i].dx, mdy += m[i].dy;
    }
  if (n < 2) return false;
  mox /= n, moy /= n, mdx /= n, mdy /= n;
  double ss = 0, sa = 0, sb = 0;
  for (size_t i = 0; i < m.size(); ++i)
    if (use[i]) {
      const double ox = m[i].ox - mox, oy = m[i].oy - moy, dx = m[i].dx - mdx, dy = m[i].dy - mdy;
      ss += ox * ox + oy * oy;
      sa += ox * dx + oy * dy;
      sb += ox * dy - oy * dx;
    }
  if (ss < 1e-6 * n) return false;
  *a = sa / ss;
  *b = sb / ss;
  *tx = mdx - (*a * mox - *b * moy);
  *ty = mdy - (*b * mox + *a * moy);
  return true;
}

// The componentwise median of the motions' displacements; m is not empty.
void median_of(const std::vector<Motion>& m, float* dx, float* dy) {
  std::vector<float> xs, ys;
  for (const Motion& k : m) xs.push_back(k.dx), ys.push_back(k.dy);
  *dx = median(xs);
  *dy = median(ys);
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
  const std::vector<Motion> m = motions(neighbours, now, 0, 0);
  if (m.empty()) return false;
  median_of(m, dx, dy);
  return true;
}

bool scene_displacement(const std::vector<Neighbour>& neighbours,
                        const std::unordered_map<int64_t, GivenPosition>& now, float x0, float y0, float* dx,
                        float* dy) {
  constexpr size_t kMinFit = 6;
  const std::vector<Motion> m = motions(neighbours, now, x0, y0);
  if (m.empty()) return false;
  median_of(m, dx, dy);
  const float mx = *dx, my = *dy;
  if (m.size() < kMinFit) return true;
  std::vector<float> r(m.size());
  for (size_t i = 0; i < m.size(); ++i) r[i] = std::hypot(m[i].dx - mx, m[i].dy - my);
  std::vector<float> sorted = r;
  const float start = std::max(2.0f, 2.0f * median(sorted));
  std::vector<char> use(m.size());
  for (size_t i = 0; i < m.size(); ++i) use[i] = r[i] <= start;
  double tx = 0, ty = 0, a = 0, b = 0;
  auto fit = [&] {
    return static_cast<size_t>(std::count(use.begin(), use.end(), 1)) >= kMinFit &&
           fit_similarity(m, use, &tx, &ty, &a, &b);
  };
  if (!fit()) return true;  // the median shift
  // Refit on the neighbours the first fit explains.
  std::vector<float> inlier;
  for (size_t i = 0; i < m.size(); ++i) {
    r[i] = static_cast<float>(std::hypot(m[i].dx - (tx + a * m[i].ox - b * m[i].oy),
                                         m[i].dy - (ty + b * m[i].ox + a * m[i].oy)));
    if (use[i]) inlier.push_back(r[i]);
  }
  const float keep = std::max(1.5f, 2.5f * median(inlier));
  for (size_t i = 0; i < m.size(); ++i) use[i] = r[i] <= keep;
  if (!fit()) return true;
  // A scale change beyond a factor of 2 is no camera's between two frames of one scene.
  if (!std::isfinite(tx) || !std::isfinite(ty) || std::hypot(1 + a, b) < 0.5 || std::hypot(1 + a, b) > 2)
    return true;
  *dx = static_cast<float>(tx);
  *dy = static_cast<float>(ty);
  return true;
}

}  // namespace taptr
