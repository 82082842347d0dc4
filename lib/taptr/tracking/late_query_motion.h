// Neighbour motion for late queries (an addition to TAPTR, with the refinement).
//
// A point queried after the stream has started (one that comes out from
// behind an occluder, or into the view) is tracked by the model at about half
// the accuracy of the points queried at the first frame: its query feature is
// sampled next to what just uncovered it (or at the border), and the model
// carries it away with the occluder. The points tracked since earlier know
// how the scene moves around it. At its query frame, a late point takes its
// `neighbours` nearest points queried before that frame and visible there;
// from then on it has two hypotheses:
//   - the model's position;
//   - the query position moved as the neighbours moved since the query frame
//     (of those visible at the frame, else of all): by the similarity
//     transform their motion fits (scene_displacement), or with `scene_fit`
//     off by their median displacement.
// Each hypothesis scores, per frame, how much its patch looks like its own
// patch a frame before (zero-mean NCC of the gray frames); the point takes the
// neighbours' position at the frames where their score, summed since the
// query, leads the model's by more than `margin` per frame. A point on the
// background keeps the look of the background where the neighbours put it;
// a point the model drags along with an occluder looks like the occluder's
// moving edge. A point on an object that moves on its own keeps the model's
// position, whose patch follows the object.
// Points queried at the first frame, points without neighbours, and frames
// at or before a point's query frame are left as they are.
#pragma once

#include <torch/torch.h>

#include "taptr/tracking/neighbour_motion.h"
#include "taptr/tracking/patch_similarity.h"

#include <cstdint>
#include <unordered_map>
#include <vector>

namespace taptr {

struct LateQueryMotionOptions {
  int64_t neighbours = 16;  // points whose motion a late point may follow
  int64_t half_window = 5;  // the compared patches are (2 half_window + 1)^2 pixels
  float margin = 0.0f;      // NCC per frame by which the neighbours' hypothesis must lead
  bool scene_fit = true;    // the neighbours' similarity fit (false: their median shift)
};

// One point of one frame, in pixels of the image given to track_frame().
struct MotionPoint {
  int64_t id = 0;
  float x = 0, y = 0;          // in: the (refined) position; out: the position to report
  bool visible = false;        // the tracker's visibility decision
  int64_t query_frame = 0;     // stream frame index
  float query_x = 0, query_y = 0;
  bool changeable = true;      // false: a neighbour only (a support point), never changed
  bool replaced = false;       // out: the neighbours' position was taken
};

class LateQueryMotion {
 public:
  explicit LateQueryMotion(LateQueryMotionOptions options = {});

  // gray: float32 [H, W] on the CPU, 0..255. Frames must come in stream order
  // without gaps; another order or image size starts over. Every frame lists
  // every point (ids distinct): those not given are forgotten.
  void track_frame(int64_t frame_index, const torch::Tensor& gray, std::vector<MotionPoint>& points);
  void reset();

  const LateQueryMotionOptions& options() const { return options_; }

 private:
  struct PointState {
    int64_t query_frame = -1;
    std::vector<Neighbour> neighbours;  // at the query frame; empty: none were there, the model's position stands
    float model_x = 0, model_y = 0;     // the hypotheses at the last frame
    float moved_x = 0, moved_y = 0;
    double model_score = 0, moved_score = 0;
    int64_t frames = 0;                 // frames scored
  };

  // Zero-mean NCC of the patch of `a` at (xa, ya) and the patch of `b` at (xb, yb).
  double similarity(const GrayImage& a, float xa, float ya, const GrayImage& b, float xb, float yb) const;

  LateQueryMotionOptions options_;
  std::unordered_map<int64_t, PointState> states_;
  std::vector<float> previous_;  // the last frame
  int64_t last_frame_ = -1;
  int64_t height_ = 0, width_ = 0;
};

}  // namespace taptr
