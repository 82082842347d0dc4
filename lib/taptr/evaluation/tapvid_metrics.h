// The TAP-Vid metrics of one clip, defined as google-deepmind/tapnet's
// compute_tapvid_metrics defines them (docs/evaluation.md):
//
//   E[n,t]  evaluated: 'first' t > q_n, 'strided' t != q_n (q_n the rounded query frame)
//   V, P    visible in the ground truth / in the prediction
//   W_d     squared pixel distance < d*d (strict), d in {1, 2, 4, 8, 16}
//   occlusion_accuracy = sum E*[pred_occ == gt_occ] / sum E
//   pts_within_d       = sum E*V*W_d / sum E*V
//   jaccard_d          = sum E*V*P*W_d / (sum E*V + sum E*P*(!V | !W_d))
//   average_jaccard, average_pts_within_thresh: the means over d
//
// Fractions in [0, 1], computed in double precision; 0/0 is NaN and is kept
// (it propagates into the averages and into the mean over clips).
#pragma once

#include <torch/torch.h>

#include <string>
#include <utility>
#include <vector>

namespace taptr {

enum class EvalMode { First, Strided };

// "first" or "strided"; throws taptr::Error for anything else.
EvalMode parse_eval_mode(const std::string& s);
const char* eval_mode_name(EvalMode m);

// The distance thresholds in pixels, in the order of the arrays below.
constexpr int kTapVidThresholds[5] = {1, 2, 4, 8, 16};

struct TapVidMetrics {
  double occlusion_accuracy = 0;
  double pts_within[5] = {0, 0, 0, 0, 0};  // per threshold 1, 2, 4, 8, 16
  double jaccard[5] = {0, 0, 0, 0, 0};
  double average_jaccard = 0;
  double average_pts_within_thresh = 0;

  // The 13 tapnet key names, in this order: occlusion_accuracy,
  // pts_within_1 ... pts_within_16, jaccard_1 ... jaccard_16,
  // average_jaccard, average_pts_within_thresh.
  static const std::vector<std::string>& keys();
  // (key, value) for all 13 keys, in the order of keys().
  std::vector<std::pair<std::string, double>> items() const;
  // The value of one key; throws taptr::Error for an unknown key.
  double at(const std::string& key) const;
};

// Metrics of one clip of N points and T frames.
//   query_frames   [N], an integer dtype, or floating (rounded half to even, as numpy does)
//   gt_occluded    [N, T], bool or an integer dtype (non-zero = occluded)
//   gt_tracks      [N, T, 2], floating, (x, y) pixels
//   pred_occluded  [N, T], like gt_occluded
//   pred_tracks    [N, T, 2], like gt_tracks
// Throws taptr::Error for wrong shapes or dtypes, and for query frames that
// are not finite or (after rounding) outside [0, T-1].
// `frames_from_query` (not in tapnet) keeps only the evaluated entries whose
// distance |t - q| from their query frame lies in [first, last] (last < 0:
// no upper bound), e.g. to see how accuracy decays as a track ages.
struct FramesFromQuery {
  int64_t first = 0, last = -1;
};
TapVidMetrics compute_tapvid_metrics(const torch::Tensor& query_frames, const torch::Tensor& gt_occluded,
                                     const torch::Tensor& gt_tracks, const torch::Tensor& pred_occluded,
                                     const torch::Tensor& pred_tracks, EvalMode mode,
                                     FramesFromQuery frames_from_query = {});

// The plain mean over clips of every metric (a NaN in any clip makes that
// metric's mean NaN, like numpy.mean); all NaN for an empty list.
TapVidMetrics mean_tapvid_metrics(const std::vector<TapVidMetrics>& clips);

// The mean over the clips where each metric is defined (NaN entries are
// skipped; NaN only when no clip defines it). For subsets of frames
// (FramesFromQuery), which some clips do not reach.
TapVidMetrics mean_of_defined_tapvid_metrics(const std::vector<TapVidMetrics>& clips);

}  // namespace taptr
