// The motion of a point's neighbours: where the scene around a point says it
// went. Late-query motion and re-acquisition both take, at a point's query
// frame, its nearest points tracked since then or earlier, and later move its
// query position by their median displacement, or (re-acquisition) by the
// local similarity transform their motion fits.
#pragma once

#include <cstdint>
#include <iterator>
#include <unordered_map>
#include <vector>

namespace taptr {

// A point's position as given at one frame.
struct GivenPosition {
  float x = 0, y = 0;
  bool visible = false;
};

struct Neighbour {
  int64_t id;
  float x0, y0;  // its position at the frame the neighbours were chosen
};

// The positions of a frame's points by id, as given (read before a stage
// changes any); `states` forgets the points not given.
template <typename StagePoint, typename State>
std::unordered_map<int64_t, GivenPosition> given_positions(const std::vector<StagePoint>& points,
                                                          std::unordered_map<int64_t, State>& states) {
  std::unordered_map<int64_t, GivenPosition> given;
  for (const StagePoint& p : points) given[p.id] = {p.x, p.y, p.visible};
  for (auto it = states.begin(); it != states.end();) it = given.count(it->first) ? std::next(it) : states.erase(it);
  return given;
}

// The `count` candidates nearest to (x, y), nearest first (ties by id).
std::vector<Neighbour> nearest_neighbours(std::vector<Neighbour> candidates, float x, float y, int64_t count);

// The neighbours' median displacement since they were chosen: of those given
// now and visible, else of all given now. False when none is given with a
// finite position.
bool median_displacement(const std::vector<Neighbour>& neighbours,
                         const std::unordered_map<int64_t, GivenPosition>& now, float* dx, float* dy);

// Where the scene moved the point that was at (x0, y0) when the neighbours
// were chosen: the similarity transform (shift, scale, roll) that the
// neighbours' motion fits, evaluated there. Under a camera that zooms or rolls
// a median shift is off by the scale change times the neighbours' distance
// (pixels, on one side more than the other where some are hidden); the fit is
// not. Robust to neighbours carried off by something else: it fits the
// neighbours near the median displacement (within twice their median distance
// from it, at least 2 px), then refits on those within 2.5 times the first
// fit's median residual (at least 1.5 px). Falls back to the median
// displacement with fewer than 6 such neighbours or a degenerate fit. Uses the
// neighbours given now and visible, else all given now; false when none is
// given with a finite position.
bool scene_displacement(const std::vector<Neighbour>& neighbours,
                        const std::unordered_map<int64_t, GivenPosition>& now, float x0, float y0, float* dx,
                        float* dy);

}  // namespace taptr
