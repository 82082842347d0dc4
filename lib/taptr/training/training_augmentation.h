// Training-time augmentation of a synthetic clip, after the official
// pipeline (reference §10), scaled to small inputs: boxes erased with their
// mean colour and boxes pasted from a colour-jittered copy of the clip
// (covered points become occluded), per-frame colour jitter, per-frame
// Gaussian blur, the temporal camera panning (a drifting zoom and crop),
// whole-clip flips, and random trajectory restarts. Lighting changes come
// from the generator itself.
#pragma once

#include <torch/torch.h>

#include "taptr/io/json.h"
#include "taptr/synthetic/video.h"

namespace taptr {

struct AugmentationOptions {
  double erase_probability = 0.5;   // per frame after the first
  int64_t max_erase_boxes = 3;      // per frame, for erased and for pasted boxes
  double erase_min_side = 0.03, erase_max_side = 0.2;  // fractions of the frame side
  // Per frame after the first (official: 0.5). 0 draws no random numbers,
  // so runs made before this option existed take the same steps.
  double paste_probability = 0.0;
  double color_jitter_probability = 0.25;  // per clip
  double blur_probability = 0.0;           // per clip (official: 0.25); sigma per frame in [0.1, 2] px
  // Per clip (official: 1): pad, zoom and crop back to the frame's size with
  // a zoom and an offset that drift from frame to frame (the official
  // camera panning). Its pixel sizes are the official ones for 512x512
  // clips, scaled to the frame.
  double panning_probability = 0.0;
  int64_t panning_max_pad = 25;            // px at 512: each side padded by [0, this)
  double panning_min_scale = 0.75, panning_max_scale = 1.25;
  double panning_scale_drift = 0.05;       // per frame, smoothed
  int64_t panning_max_offset = 15;         // px at 512: per-frame crop shift, smoothed
  int64_t panning_margin = 10;             // px at 512: the zoomed frame exceeds the crop by at least this
  double flip_probability = 0.5;           // each of horizontal, vertical
  double restart_fraction = 0.25;          // points whose query moves to a later visible frame

  // Only the options a run may change (paste, blur, panning); absent keys mean 0,
  // the behaviour of runs recorded before they existed.
  Json to_json() const;
  static AugmentationOptions from_json(const Json& j);
};

// Changes v in place, consistently (video, tracks, occlusion, queries).
// Random numbers come from `gen`.
void augment_training_clip(SyntheticVideo& v, const AugmentationOptions& options, torch::Generator& gen);

}  // namespace taptr
