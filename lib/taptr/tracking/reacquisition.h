// Re-acquisition of lost points where the scene's motion puts them (an
// addition to TAPTR, with the refinement).
//
// A point the model loses (a background point a passer-by dragged along, a
// point under camera motion that slid onto a similar edge) rarely comes back
// by itself: the model tracks on from where it went. Its neighbours still
// say where it should be. At its query frame a point keeps its patch there and
// takes its `neighbours` nearest points queried then or before and visible
// there; at every later frame:
//   - the scene's hypothesis is its query position moved as the neighbours
//     moved since then (of those visible now, else of all): by the similarity
//     transform their motion fits (scene_displacement), or with `scene_fit`
//     off by their median displacement;
//   - around it, within `search_radius` pixels (whole-pixel steps), the place
//     that looks most like the query patch (zero-mean NCC) is found;
//   - when that place is more than `min_distance` pixels from the reported
//     position, looks like the query patch by at least `min_similarity`, and
//     at least as much as the reported position does, it is reported instead.
// The sub-pixel refinement's anchor recovery does this for a point's last
// home, with a strict similarity; here the home moves with the scene, so it
// also works under camera motion, and the place found need only look more
// like the point than where the model put it.
// A point on an object that moves by itself keeps the model's position: the
// place where its neighbours went looks like something else. Frames at or
// before the query frame, points that joined after their query frame, flat
// query patches and points without neighbours are left as they are; the
// visibility is never changed here.
#pragma once

#include <torch/torch.h>

#include "taptr/tracking/neighbour_motion.h"
#include "taptr/tracking/patch_similarity.h"

#include <cstdint>
#include <unordered_map>
#include <vector>

namespace taptr {

struct ReacquisitionOptions {
  int64_t neighbours = 16;      // points whose motion gives the scene's hypothesis
  int64_t half_window = 5;      // the compared patches are (2 half_window + 1)^2 pixels
  int64_t search_radius = 2;    // pixels around the scene's hypothesis, in whole-pixel steps
  float min_similarity = 0.4f;  // NCC with the query patch the place found must reach
  float min_distance = 4.0f;    // pixels from the reported position beyond which it is taken
  bool scene_fit = true;        // the neighbours' similarity fit (false: their median shift)
};

// One point of one frame, in pixels of the image given to track_frame().
struct ReacquisitionPoint {
  int64_t id = 0;
  float x = 0, y = 0;          // in: the reported position; out: the position to report
  bool visible = false;        // the tracker's visibility decision
  int64_t query_frame = 0;     // stream frame index
  float query_x = 0, query_y = 0;
  bool changeable = true;      // false: a neighbour only (a support point), never changed
  bool reacquired = false;     // out: the place found was taken
};

class Reacquisition {
 public:
  explicit Reacquisition(ReacquisitionOptions options = {});

  // gray: float32 [H, W] on the CPU, 0..255. Frames come in stream order (a
  // smaller or equal index, or another image size, starts over). Every frame
  // lists every point (ids distinct): those not given are forgotten.
  void track_frame(int64_t frame_index, const torch::Tensor& gray, std::vector<ReacquisitionPoint>& points);
  void reset();

  const ReacquisitionOptions& options() const { return options_; }

 private:
  struct PointState {
    int64_t query_frame = -1;
    ZeroMeanPatch query_patch;
    std::vector<Neighbour> neighbours;  // at the query frame
  };

  ReacquisitionOptions options_;
  std::unordered_map<int64_t, PointState> states_;
  int64_t last_frame_ = -1;
  int64_t height_ = 0, width_ = 0;
};

}  // namespace taptr
