// Synthetic training and validation clips with exact ground truth, in the
// manner of Kubric: a textured background plane under a smooth camera
// motion (a per-frame homography) and 2-6 textured objects, each under its
// own smooth affine motion and at its own depth, entering and leaving the
// view and occluding each other; smooth lighting changes, some blur, noise.
// Every layer is rendered by one grid_sample of its texture under the
// inverse per-frame transform; the tracks are texture points mapped through
// the forward transforms, so they are exact. See docs/synthetic-data.md.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <map>
#include <string>

#include "taptr/io/tap_clip.h"
#include "taptr/synthetic/texture_bank.h"

namespace taptr {

struct SyntheticVideoOptions {
  int64_t frames = 24, height = 256, width = 256;
  int64_t points = 256;              // tracked points per clip
  double late_start_fraction = 0.25; // fraction of points whose query frame is > 0
  int64_t min_objects = 2, max_objects = 6;
  double motion_scale = 1.0;         // scales all camera/object speeds
  const TextureBank* textures = nullptr;  // nullptr = procedural textures only
  double texture_bank_fraction = 0.5;     // with a bank: share of layers textured from it
  double object_point_fraction = 0.4;     // share of points placed on objects (when one is visible)
  bool photometric = true;                // lighting changes, blur, noise (off: exact texture colours)
  double still_camera_fraction = 0.15;    // share of clips whose camera does not move

  // Effects of real footage; all off by default (the clips are then the
  // same as before these options existed). See docs/synthetic-data.md.
  bool motion_blur = false;          // average the layers rendered at 3 sub-frame times (exposure 0.2-1 frame per clip)
  bool jpeg_artefacts = false;       // 8x8 block DCT quantisation, 4:2:0 chroma (quality 30-95 per clip)
  double crossing_clip_fraction = 0; // share of clips with a still camera and 1-3 objects crossing the view
  double ground_crossing_fraction = 0; // share of the crossing clips whose background is a low-texture ground (asphalt, gravel, grass)
  // Share of the crossing clips whose camera moves after all, gently (0.2-1x
  // the motion of the other clips): a hand-held or panning camera over a
  // street that people walk across.
  double moving_crossing_fraction = 0;
  // Share of points queried at their first visible frame t > 0 (hidden or
  // outside at every frame before t: emerging from behind a nearer layer or
  // entering the view); where a clip has none left, at frame 0.
  double first_visible_query_fraction = 0;
};

// Turns on the effects of real footage: motion blur, JPEG artefacts and
// crossing_clip_fraction 0.3 (what `taptr-train --real-effects` uses).
void enable_real_effects(SyntheticVideoOptions& options);

struct SyntheticVideo {
  torch::Tensor video;     // uint8 [T, H, W, 3] RGB
  torch::Tensor queries;   // float32 [N, 3] (t, x, y) pixels, pixel centres at integers; the point is visible at its query frame
  torch::Tensor tracks;    // float32 [N, T, 2] (x, y) pixels, defined for every frame (also when occluded / outside the view)
  torch::Tensor occluded;  // bool [N, T]: true when hidden behind a nearer surface or outside the frame
  torch::Tensor point_layer;    // int64 [N]: surface of each point, 0 = background, k = k-th object from the back
  torch::Tensor visible_layer;  // uint8 [T, H, W]: nearest layer covering each pixel by more than half
  std::map<std::string, std::string> metadata;  // "synthetic.*": seed, sizes, object count, textures
};

// Throws taptr::Error naming the option when one is out of range.
void validate_synthetic_options(const SyntheticVideoOptions& options);

// Deterministic: the same options and seed give the same clip.
SyntheticVideo generate_synthetic_video(const SyntheticVideoOptions& options, uint64_t seed);

// Seed of clip `index` of a set generated from `base_seed` (well mixed, so
// neighbouring clips are unrelated).
uint64_t synthetic_clip_seed(uint64_t base_seed, uint64_t index);

// A TAP clip as taptr-eval reads it: video, queries, and extra "gt.tracks"
// float32 [N,T,2], "gt.occluded" uint8 [N,T] (1 = occluded); the metadata
// is carried along.
TapClip to_tap_clip(const SyntheticVideo& v);

}  // namespace taptr
