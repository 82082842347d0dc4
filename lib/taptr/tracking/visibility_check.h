// Visibility check by appearance (an addition to TAPTR, with the refinement).
//
// The model's visibility is least sure between about 0.3 and 0.6, and there it
// is wrong both ways: a background point that a person has just uncovered is
// called occluded, and a point the model has lost (under camera motion, one
// that left the view or was dragged off) is called visible at a position that
// has nothing to do with it. The point's own patch settles it: each point keeps
// the patch around its query position in its query frame, and where the
// model's visibility is uncertain, the patch at the reported position is
// compared with it (zero-mean NCC):
//   - visibility in (uncertain_low, 0.5], similarity at least reveal_similarity:
//     the point is seen where it is reported, so it is visible;
//   - visibility in (0.5, uncertain_high], similarity below hide_similarity:
//     nothing there looks like it, so it is occluded.
// A changed decision mirrors the probability about 0.5 (v -> 1 - v), so it
// keeps the model's confidence and takes the other side of the 0.5 rule.
// Frames at or before the query, sure decisions, flat patches (which say
// nothing) and points without a query patch are left as they are.
#pragma once

#include <torch/torch.h>

#include "taptr/tracking/patch_similarity.h"

#include <cstdint>
#include <unordered_map>
#include <vector>

namespace taptr {

struct VisibilityCheckOptions {
  int64_t half_window = 5;         // the compared patches are (2 half_window + 1)^2 pixels
  float uncertain_low = 0.3f;      // visibility above which a point may be revealed
  float uncertain_high = 0.6f;     // visibility up to which a point may be hidden
  float reveal_similarity = 0.7f;  // NCC with the query patch that makes an uncertain point visible
  float hide_similarity = 0.2f;    // NCC with the query patch below which an uncertain point is occluded
};

// One point of one frame, in pixels of the image given to check_frame().
struct VisibilityPoint {
  int64_t id = 0;
  float x = 0, y = 0;            // the reported position
  float visibility = 0;          // in: the model's probability; out: the one to report
  int64_t frames_since_query = 0;
  float query_x = 0, query_y = 0;
  bool changed = false;          // out: the decision was turned
};

class VisibilityCheck {
 public:
  explicit VisibilityCheck(VisibilityCheckOptions options = {});

  // gray: float32 [H, W] on the CPU, 0..255. A point's query patch is cut when
  // its query frame is given (frames_since_query == 0); another image size
  // starts over. Every frame lists every point: those not given are forgotten.
  void check_frame(const torch::Tensor& gray, std::vector<VisibilityPoint>& points);
  void reset();

  const VisibilityCheckOptions& options() const { return options_; }

 private:
  VisibilityCheckOptions options_;
  std::unordered_map<int64_t, ZeroMeanPatch> patches_;
  int64_t height_ = 0, width_ = 0;
};

}  // namespace taptr
