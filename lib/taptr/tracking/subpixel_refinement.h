// Sub-pixel refinement of tracked points (an addition to TAPTR, off unless
// asked for). The model places a point to within about a pixel but carries
// an offset of under a pixel that stays with the track (docs/training.md,
// "What the position error is like"). Starting from the model's position,
// a translational Lucas-Kanade alignment of a small patch finds the point to
// a tenth of a pixel where the image allows it; the model keeps the track
// through occlusion and fast motion, which Lucas-Kanade alone loses.
//
// Per point and frame, for visible points after their query frame:
//   - two templates are aligned, starting at the model's position: the patch
//     around the query position in the query frame (the anchor, which does not
//     drift) and the patch around the point's last output position in the last
//     frame where it was visible (which follows changes of appearance);
//   - the residual is taken between zero-mean patches, so that brightness
//     changes do not pull the alignment;
//   - an alignment is trusted when it ends within max_shift pixels of the
//     model's position, its patch correlates (zero-mean NCC) at least
//     min_similarity with the template, and the template has gradient in
//     both directions; the anchor wins when it correlates at least
//     anchor_similarity, else the last-frame template, else the model's
//     position stands.
// Anchor recovery (anchor_recovery, on by default): a point also remembers
// its home, the last position where the anchor was found. When the chosen
// position is more than recovery_distance pixels from home, the anchor is
// aligned at home as well; if it is found there (anchor_similarity, within
// max_shift of home) and correlates better than at the chosen position by
// recovery_margin, the point goes back home. A still background point that
// the model drags away with a passing occluder returns to its place as soon
// as its surface is seen again; under camera motion home follows the point.
// Still hold (still_hold, on by default): when the camera has not moved for
// hold_still_frames frames (each time, the model's positions moved by a
// median of under hold_motion pixels, and most points' homes looked as they
// did a frame before), a point whose home is unchanged since the last frame
// (mean absolute difference of the patch at most hold_frame_difference grey
// levels) and still looks like its query patch (at most
// hold_anchor_difference) is put there, whatever the model says, occluded or
// not; else, if its last position passes the same two checks, it stays there. The background does not move, so neither does a point on it: a
// person walking past cannot drag it along, and it is back as soon as its
// patch is seen again.
// Other occluded points, frames before and at the query frame, and positions
// that are not finite are left as the model gave them.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <limits>
#include <unordered_map>
#include <unordered_set>
#include <vector>

namespace taptr {

struct SubpixelRefinementOptions {
  int64_t half_window = 5;         // the patch is (2 half_window + 1)^2 pixels
  int64_t iterations = 8;          // Gauss-Newton steps per alignment
  float max_shift = 5.0f;          // pixels from the model's position
  float min_similarity = 0.8f;     // zero-mean NCC of an alignment to be trusted
  float anchor_similarity = 0.9f;  // NCC above which the query-frame template is preferred
  bool anchor_recovery = true;     // go back to where the anchor was last found (above)
  float recovery_distance = 2.0f;  // pixels from home beyond which home is tried
  float recovery_margin = 0.05f;   // NCC by which home must beat the chosen position
  bool still_hold = true;          // hold points at home under a still camera (above)
  float hold_motion = 0.1f;             // pixels: median motion of the model's positions below which the camera may be still
  int64_t hold_still_frames = 8;        // frames in a row the camera must have been still
  float hold_stable_share = 0.5f;       // share of homes unchanged since the last frame for a still camera
  float hold_frame_difference = 3.0f;   // grey levels: a home unchanged since the last frame
  float hold_anchor_difference = 8.0f;  // grey levels: a home that still looks like the query patch
};

// One point of one frame, in pixels of the image given to refine_frame().
struct RefinementPoint {
  int64_t id = 0;
  float x = 0, y = 0;                 // in: the model's position; out: the refined one
  bool visible = false;               // the model's visibility decision
  int64_t frames_since_query = 0;     // < 0 before the query frame, 0 at it
  float query_x = 0, query_y = 0;     // the query position (read at the query frame)
  // Where the max_shift limit is measured from, when the start (x, y) is not
  // the model's position (an alignment that starts from an earlier one's
  // result); not finite: from (x, y).
  float limit_x = std::numeric_limits<float>::quiet_NaN(), limit_y = std::numeric_limits<float>::quiet_NaN();
  bool refined = false;               // out: the position was replaced
  bool recovered = false;             // out: replaced by the anchor's home (anchor recovery)
  bool held = false;                  // out: held at home under a still camera (still hold)
};

class SubpixelRefinement {
 public:
  explicit SubpixelRefinement(SubpixelRefinementOptions options = {});

  // gray: float32 [H, W] on the CPU, intensities 0..255, pixel centres at
  // integer coordinates. Frames must come in stream order (frame_index
  // increasing); a smaller index or another image size starts over.
  // Every frame lists every point (ids distinct): those not given are forgotten. A point
  // starts at its query frame, or at the first visible frame it is given
  // after it (a point that joined late).
  void refine_frame(int64_t frame_index, const torch::Tensor& gray, std::vector<RefinementPoint>& points);
  void reset();

  const SubpixelRefinementOptions& options() const { return options_; }

 private:
  // A template: intensities and gradients at the patch offsets, and the
  // normal matrix of the alignment (sum of gradient outer products).
  struct Patch {
    std::vector<float> value, gx, gy;
    double hxx = 0, hxy = 0, hyy = 0;
    bool usable = false;  // finite and with gradient in both directions
  };
  struct PointState {
    Patch anchor, last;
    float home_x = std::numeric_limits<float>::quiet_NaN(), home_y = std::numeric_limits<float>::quiet_NaN();
    float model_x = std::numeric_limits<float>::quiet_NaN(), model_y = std::numeric_limits<float>::quiet_NaN();
    float out_x = std::numeric_limits<float>::quiet_NaN(), out_y = std::numeric_limits<float>::quiet_NaN();  // the last output
  };
  struct Image;
  struct Alignment;

  Patch cut_patch(const Image& image, float x, float y) const;
  Alignment align(const Image& image, const Patch& t, float x0, float y0) const;
  void refine_point(const Image& image, RefinementPoint& p, PointState& s) const;
  // Mean absolute difference of the patches of two images at (x, y), or of
  // one image's patch and a template.
  float patch_difference(const Image& a, const Image& b, float x, float y) const;
  float patch_difference(const Image& a, float x, float y, const Patch& t) const;

  SubpixelRefinementOptions options_;
  std::vector<float> offsets_;  // (dx, dy) pairs of the patch
  std::unordered_map<int64_t, PointState> states_;
  std::vector<float> previous_;  // the last frame, for the still hold
  int64_t still_frames_ = 0;     // frames in a row that looked still
  int64_t last_frame_ = -1;
  int64_t height_ = 0, width_ = 0;
};

}  // namespace taptr
