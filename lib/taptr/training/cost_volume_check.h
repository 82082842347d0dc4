// How well the cost volume alone locates points: for each feature level, the
// share of (point, frame) entries after the query frame, with the point
// visible, whose query correlation peaks (over the whole frame) within one
// cell of the true position. A diagnostic of training from scratch: the
// decoder can only learn to track once this is well above chance.
#pragma once

#include <torch/torch.h>

#include <vector>

#include "taptr/model/taptr_model.h"
#include "taptr/synthetic/video.h"

namespace taptr {

struct CostVolumeLevelCheck {
  int64_t height = 0, width = 0;  // cells of the level
  double peak_within_cell = 0;    // share of the entries, 0..1
};

struct CostVolumeCheck {
  std::vector<CostVolumeLevelCheck> levels;
  int64_t entries = 0;  // (point, frame) entries counted per level
};

// Clips are resized to the model input; their tracks are in their own pixels.
CostVolumeCheck check_cost_volume(TaptrModel& model, const std::vector<SyntheticVideo>& clips);

}  // namespace taptr
