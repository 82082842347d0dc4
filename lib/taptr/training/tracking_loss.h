// The official training criterion (PointTrackingCriterion with
// multi_layer_full_seq): on the full-sequence buffers after the last window,
// L1 on the point locations of every decoder layer and a sigmoid focal loss
// on the 3 visibility logits of the last layer, over the (frame, point)
// entries the model updates (frames after the query frame).
#pragma once

#include <torch/torch.h>

#include "taptr/training/unrolled_tracker.h"

namespace taptr {

struct TrackingLossWeights {
  double location = 5.0;    // bbox_loss_coef, each layer
  double visibility = 1.0;  // cls_loss_coef, last layer only
  double focal_alpha = 0.25, focal_gamma = 2.0;
  // Not in the official criterion: weight of the matching loss on the query
  // correlation (run_unrolled_windows with query_correlation). 0 = off.
  double matching = 0.0;
};

struct TrackingLoss {
  torch::Tensor total;       // scalar, what is minimised
  torch::Tensor location;    // sum over layers of the weighted L1 (detached)
  torch::Tensor visibility;  // weighted focal loss (detached)
  torch::Tensor matching;    // weighted matching loss (detached; 0 when off)
};

// gt_tracks [N, T, 2] normalised (x, y); gt_occluded bool [N, T];
// query_frames long [N].
TrackingLoss tracking_loss(const UnrolledOutput& out, const torch::Tensor& gt_tracks, const torch::Tensor& gt_occluded,
                           const torch::Tensor& query_frames, const TrackingLossWeights& weights = {});

// Cell coordinates (x, y) at feature level `level` of normalised positions
// xy [..., 2], as CostVolume::sample() places them: the first level's
// (h0 x w0 cells) corners at 0 and 1, each further level at half the scale.
torch::Tensor cost_volume_cells(const torch::Tensor& xy, int64_t level, int64_t h0, int64_t w0);

// The matching loss: per feature level, the cross-entropy between the softmax
// of a point's query correlation over the frame's positions and the bilinear
// weights of its true position, over the frames after the query frame where
// the point is visible. It teaches a from-scratch backbone to match
// appearance, which the location loss alone reaches only slowly through the
// decoder. correlation: per level [T, N, H_l, W_l]; the rest as above.
torch::Tensor matching_loss(const std::vector<torch::Tensor>& correlation, const torch::Tensor& gt_tracks,
                            const torch::Tensor& gt_occluded, const torch::Tensor& query_frames);

// Sigmoid focal loss per element (RetinaNet form), same shape as logits.
torch::Tensor sigmoid_focal_loss(const torch::Tensor& logits, const torch::Tensor& targets, double alpha, double gamma);

}  // namespace taptr
