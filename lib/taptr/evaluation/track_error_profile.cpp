#include "taptr/evaluation/track_error_profile.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "taptr/runtime/error.h"

namespace taptr {

namespace {

double median(std::vector<double> v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + mid, v.end());
  const double upper = v[mid];
  if (v.size() % 2) return upper;
  return 0.5 * (upper + *std::max_element(v.begin(), v.begin() + mid));
}

std::string shape(const torch::Tensor& t) { return c10::str(t.sizes()); }

}  // namespace

TrackErrorProfile::TrackErrorProfile(int64_t max_ages) {
  if (max_ages < 1) throw Error("the error profile needs at least one frame after the query");
  ages_.resize(static_cast<size_t>(max_ages));
}

void TrackErrorProfile::add_clip(const torch::Tensor& query_frames, const torch::Tensor& gt_occluded,
                                 const torch::Tensor& gt_tracks, const torch::Tensor& pred_tracks) {
  if (gt_tracks.dim() != 3 || gt_tracks.size(2) != 2)
    throw Error("gt_tracks must have shape [N, T, 2], found " + shape(gt_tracks));
  const int64_t N = gt_tracks.size(0), T = gt_tracks.size(1);
  if (pred_tracks.sizes() != gt_tracks.sizes())
    throw Error("pred_tracks has shape " + shape(pred_tracks) + ", gt_tracks " + shape(gt_tracks));
  if (gt_occluded.dim() != 2 || gt_occluded.size(0) != N || gt_occluded.size(1) != T)
    throw Error("gt_occluded has shape " + shape(gt_occluded) + ", gt_tracks needs [N, T] = [" + std::to_string(N) +
                ", " + std::to_string(T) + "]");
  if (query_frames.dim() != 1 || query_frames.size(0) != N)
    throw Error("query_frames must have shape [" + std::to_string(N) + "], found " + shape(query_frames));

  const auto q = query_frames.to(torch::kCPU).to(torch::kFloat64).contiguous();
  const auto occ = gt_occluded.to(torch::kCPU).ne(0).contiguous();
  const auto g = gt_tracks.to(torch::kCPU).to(torch::kFloat64).contiguous();
  const auto p = pred_tracks.to(torch::kCPU).to(torch::kFloat64).contiguous();
  const double* qd = q.data_ptr<double>();
  const bool* od = occ.data_ptr<bool>();
  const double* gd = g.data_ptr<double>();
  const double* pd = p.data_ptr<double>();

  for (int64_t n = 0; n < N; ++n) {
    if (!std::isfinite(qd[n])) throw Error("query frame of point " + std::to_string(n) + " is not a finite number");
    const int64_t q0 = static_cast<int64_t>(std::nearbyint(qd[n]));
    const auto visible = [&](int64_t t) { return t >= 0 && t < T && !od[n * T + t]; };
    const auto at = [&](const double* d, int64_t t, int c) { return d[(n * T + t) * 2 + c]; };
    for (int64_t t = std::max<int64_t>(q0 + 1, 0); t < T; ++t) {
      if (!visible(t)) continue;
      const double ex = at(pd, t, 0) - at(gd, t, 0), ey = at(pd, t, 1) - at(gd, t, 1);
      const int64_t age = t - q0;
      if (age <= static_cast<int64_t>(ages_.size())) {
        Samples& s = ages_[static_cast<size_t>(age - 1)];
        const double error = std::hypot(ex, ey);
        // A non-finite prediction counts as lost: infinitely far in the
        // median, left out of the split.
        s.error.push_back(std::isfinite(error) ? error : std::numeric_limits<double>::infinity());
        if (std::isfinite(error) && visible(t - 1)) {
          const double mx = at(gd, t, 0) - at(gd, t - 1, 0), my = at(gd, t, 1) - at(gd, t - 1, 1);
          const double m = std::hypot(mx, my);
          if (m >= kMinMotion) {
            const double along = (ex * mx + ey * my) / m;
            s.along.push_back(along);
            s.abs_along.push_back(std::abs(along));
            s.abs_across.push_back(std::abs(ex * my - ey * mx) / m);
          }
        }
      }
      if (t - 1 > q0 && visible(t - 1)) {
        const double px = at(pd, t - 1, 0) - at(gd, t - 1, 0), py = at(pd, t - 1, 1) - at(gd, t - 1, 1);
        if (std::hypot(px, py) < kPrecisionRadius && std::hypot(ex, ey) < kPrecisionRadius) {
          for (const auto& [a, b] : {std::pair{px, ex}, std::pair{py, ey}}) {
            sum_a_ += a, sum_b_ += b, sum_aa_ += a * a, sum_bb_ += b * b, sum_ab_ += a * b;
          }
          ++pairs_;
        }
      }
    }
  }
}

std::vector<TrackErrorProfile::Age> TrackErrorProfile::by_age() const {
  std::vector<Age> out;
  for (size_t i = 0; i < ages_.size(); ++i) {
    const Samples& s = ages_[i];
    Age a;
    a.frames_from_query = static_cast<int64_t>(i) + 1;
    a.entries = static_cast<int64_t>(s.error.size());
    a.median_error = median(s.error);
    a.moving_entries = static_cast<int64_t>(s.along.size());
    a.median_along = median(s.along);
    a.median_abs_along = median(s.abs_along);
    a.median_abs_across = median(s.abs_across);
    out.push_back(a);
  }
  return out;
}

double TrackErrorProfile::lag1_correlation() const {
  const double n = 2.0 * static_cast<double>(pairs_);  // x and y pooled
  if (pairs_ == 0) return std::numeric_limits<double>::quiet_NaN();
  const double cov = sum_ab_ / n - (sum_a_ / n) * (sum_b_ / n);
  const double va = sum_aa_ / n - (sum_a_ / n) * (sum_a_ / n);
  const double vb = sum_bb_ / n - (sum_b_ / n) * (sum_b_ / n);
  if (va <= 0 || vb <= 0) return std::numeric_limits<double>::quiet_NaN();
  return cov / std::sqrt(va * vb);
}

}  // namespace taptr
