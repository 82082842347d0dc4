// The sliding-window recurrence of the official training: every window of
// the clip is decoded in order and gradients flow through the trajectory
// buffers from window to window. Unlike track_offline(), nothing is written
// in place, so autograd can see every step.
#pragma once

#include <torch/torch.h>

#include <vector>

#include "taptr/model/taptr_model.h"

namespace taptr {

struct UnrolledOutput {
  // Full-sequence buffers after the last window, per decoder layer:
  // location logits [T, N, 4] (E_l) and visibility logits [T, N, 3] (V_l).
  std::vector<torch::Tensor> loc_logits, vis_logits;
  // With `query_correlation`: per feature level, the cost-volume correlation
  // of each point's initial content (its query appearance) with every
  // position of every frame, [T, N, H_l, W_l], scaled as in the cost volume.
  // Not part of the official model output: the matching loss reads it.
  std::vector<torch::Tensor> query_correlation;
};

// Wall-clock seconds of the forward stages of run_unrolled_windows.
struct UnrolledTiming {
  EncodeTiming encode;  // backbone, input projection, encoder
  double query_s = 0;   // query content and the matching loss's correlation
  double windows_s = 0;  // per-frame decoder features and the windows
};

// frames: normalised [T, 3, H, W] (prepare_frames), T >= window size.
// queries: [N, 3] (t, x, y) with x, y normalised to [0, 1] (pixel / (size - 1)).
// `training` turns on the dropout of the between-window content delta.
UnrolledOutput run_unrolled_windows(TaptrModel& model, const torch::Tensor& frames, const torch::Tensor& queries,
                                    bool training, bool query_correlation = false,
                                    UnrolledTiming* timing = nullptr);

}  // namespace taptr
