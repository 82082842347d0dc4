// Training-time augmentation of a synthetic clip, after the official
// pipeline (reference §10), scaled to small inputs: boxes erased with their
// mean colour (covered points become occluded), per-frame colour jitter,
// whole-clip flips, and random trajectory restarts. Camera panning, blur
// and lighting changes come from the generator itself.
#pragma once

#include <torch/torch.h>

#include "taptr/synthetic_video.h"

namespace taptr {

struct AugmentationOptions {
  double erase_probability = 0.5;   // per frame after the first
  int64_t max_erase_boxes = 3;
  double erase_min_side = 0.03, erase_max_side = 0.2;  // fractions of the frame side
  double color_jitter_probability = 0.25;  // per clip
  double flip_probability = 0.5;           // each of horizontal, vertical
  double restart_fraction = 0.25;          // points whose query moves to a later visible frame
};

// Changes v in place, consistently (video, tracks, occlusion, queries).
// Random numbers come from `gen`.
void augment_training_clip(SyntheticVideo& v, const AugmentationOptions& options, torch::Generator& gen);

}  // namespace taptr
