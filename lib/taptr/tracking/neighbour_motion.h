// The motion of a point's neighbours: where the scene around a point says it
// went. Late-query motion and re-acquisition both take, at a point's query
// frame, its nearest points tracked since then or earlier, and later move its
// query position by their median displacement.
#pragma once

#include <cstdint>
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

// The `count` candidates nearest to (x, y), nearest first (ties by id).
std::vector<Neighbour> nearest_neighbours(std::vector<Neighbour> candidates, float x, float y, int64_t count);

// The neighbours' median displacement since they were chosen: of those given
// now and visible, else of all given now. False when none is given with a
// finite position.
bool median_displacement(const std::vector<Neighbour>& neighbours,
                         const std::unordered_map<int64_t, GivenPosition>& now, float* dx, float* dy);

}  // namespace taptr
