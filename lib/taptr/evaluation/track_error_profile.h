// Where a tracker's position error comes from (not in tapnet): pooled over
// clips, for each number of frames a after the query frame, the end-point
// error of the ground-truth-visible entries and its split along and across
// the true motion since the previous frame; and the correlation of the error
// between consecutive frames.
//
//   along  = e . u, u the unit true motion from frame t-1 to t (entries whose
//            true motion is at least kMinMotion pixels and whose frame t-1 is
//            visible); negative = the prediction lags behind the motion
//   across = |e x u|
//   lag-1 correlation: Pearson's r between e(t-1) and e(t) (x and y pooled)
//            over consecutive visible frames after the query whose errors
//            are both below kPrecisionRadius pixels. Near 1: slowly varying
//            offsets that smoothing over time cannot remove; near 0: jitter.
//
// Rounds query frames half to even, as compute_tapvid_metrics does.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <vector>

namespace taptr {

class TrackErrorProfile {
 public:
  static constexpr double kMinMotion = 0.5;        // pixels
  static constexpr double kPrecisionRadius = 4.0;  // pixels

  struct Age {
    int64_t frames_from_query = 0;
    int64_t entries = 0;  // visible entries
    double median_error = 0;
    int64_t moving_entries = 0;  // of which the along/across split is taken
    double median_along = 0, median_abs_along = 0, median_abs_across = 0;
  };

  // Ages 1..max_ages (>= 1).
  explicit TrackErrorProfile(int64_t max_ages);

  // One clip: query_frames [N] (floating or integer), gt_occluded [N, T]
  // (non-zero = occluded), gt_tracks and pred_tracks [N, T, 2] (x, y pixels).
  // Throws taptr::Error for wrong shapes.
  void add_clip(const torch::Tensor& query_frames, const torch::Tensor& gt_occluded, const torch::Tensor& gt_tracks,
                const torch::Tensor& pred_tracks);

  // Medians are NaN where an age has no entry.
  std::vector<Age> by_age() const;
  int64_t correlation_pairs() const { return pairs_; }
  double lag1_correlation() const;  // NaN without pairs

 private:
  struct Samples {
    std::vector<double> error, along, abs_along, abs_across;
  };
  std::vector<Samples> ages_;
  int64_t pairs_ = 0;
  double sum_a_ = 0, sum_b_ = 0, sum_aa_ = 0, sum_bb_ = 0, sum_ab_ = 0;
};

}  // namespace taptr
