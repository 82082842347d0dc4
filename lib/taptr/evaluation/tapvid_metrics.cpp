#include "taptr/evaluation/tapvid_metrics.h"

#include <cmath>
#include <limits>
#include <sstream>

#include "taptr/runtime/error.h"

namespace taptr {

namespace {

std::string shape_str(const torch::Tensor& t) { return c10::str(t.sizes()); }

// [N, T] occlusion flags as a contiguous bool tensor.
torch::Tensor flags(const torch::Tensor& t, const char* name, int64_t N, int64_t T) {
  if (t.scalar_type() != torch::kBool && !c10::isIntegralType(t.scalar_type(), /*includeBool=*/false))
    throw Error(std::string(name) + " must be bool or an integer dtype, found " + c10::toString(t.scalar_type()));
  if (t.dim() != 2 || t.size(0) != N || t.size(1) != T)
    throw Error(std::string(name) + " must have shape [" + std::to_string(N) + ", " + std::to_string(T) + "], found " +
                shape_str(t));
  return (t.to(torch::kCPU) != 0).contiguous();
}

// [N, T, 2] positions as a contiguous double tensor.
torch::Tensor positions(const torch::Tensor& t, const char* name, int64_t N, int64_t T) {
  if (!c10::isFloatingType(t.scalar_type()))
    throw Error(std::string(name) + " must be a floating dtype, found " + c10::toString(t.scalar_type()));
  if (t.dim() != 3 || t.size(0) != N || t.size(1) != T || t.size(2) != 2)
    throw Error(std::string(name) + " must have shape [" + std::to_string(N) + ", " + std::to_string(T) +
                ", 2], found " + shape_str(t));
  return t.to(torch::kCPU).to(torch::kFloat64).contiguous();
}

}  // namespace

EvalMode parse_eval_mode(const std::string& s) {
  if (s == "first") return EvalMode::First;
  if (s == "strided") return EvalMode::Strided;
  throw Error("unknown evaluation mode \"" + s + "\" (expected first or strided)");
}

const char* eval_mode_name(EvalMode m) { return m == EvalMode::First ? "first" : "strided"; }

const std::vector<std::string>& TapVidMetrics::keys() {
  static const std::vector<std::string> k = [] {
    std::vector<std::string> v = {"occlusion_accuracy"};
    for (int d : kTapVidThresholds) v.push_back("pts_within_" + std::to_string(d));
    for (int d : kTapVidThresholds) v.push_back("jaccard_" + std::to_string(d));
    v.push_back("average_jaccard");
    v.push_back("average_pts_within_thresh");
    return v;
  }();
  return k;
}

std::vector<std::pair<std::string, double>> TapVidMetrics::items() const {
  const auto& k = keys();
  std::vector<std::pair<std::string, double>> out;
  out.reserve(k.size());
  out.emplace_back(k[0], occlusion_accuracy);
  for (int i = 0; i < 5; ++i) out.emplace_back(k[1 + i], pts_within[i]);
  for (int i = 0; i < 5; ++i) out.emplace_back(k[6 + i], jaccard[i]);
  out.emplace_back(k[11], average_jaccard);
  out.emplace_back(k[12], average_pts_within_thresh);
  return out;
}

double TapVidMetrics::at(const std::string& key) const {
  for (const auto& kv : items())
    if (kv.first == key) return kv.second;
  throw Error("unknown TAP-Vid metric \"" + key + "\"");
}

TapVidMetrics compute_tapvid_metrics(const torch::Tensor& query_frames, const torch::Tensor& gt_occluded,
                                     const torch::Tensor& gt_tracks, const torch::Tensor& pred_occluded,
                                     const torch::Tensor& pred_tracks, EvalMode mode,
                                     FramesFromQuery frames_from_query) {
  if (query_frames.dim() != 1) throw Error("query frames must have shape [N], found " + shape_str(query_frames));
  const int64_t N = query_frames.size(0);
  if (gt_occluded.dim() != 2) throw Error("gt_occluded must have shape [N, T], found " + shape_str(gt_occluded));
  const int64_t T = gt_occluded.size(1);
  auto gocc = flags(gt_occluded, "gt_occluded", N, T);
  auto pocc = flags(pred_occluded, "pred_occluded", N, T);
  auto gtr = positions(gt_tracks, "gt_tracks", N, T);
  auto ptr = positions(pred_tracks, "pred_tracks", N, T);

  // Query frames, rounded half to even like numpy.round.
  std::vector<int64_t> q(N);
  if (c10::isIntegralType(query_frames.scalar_type(), /*includeBool=*/false)) {
    auto qa = query_frames.to(torch::kCPU).to(torch::kInt64).contiguous();
    for (int64_t n = 0; n < N; ++n) q[n] = qa.data_ptr<int64_t>()[n];
  } else if (c10::isFloatingType(query_frames.scalar_type())) {
    auto qa = query_frames.to(torch::kCPU).to(torch::kFloat64).contiguous();
    for (int64_t n = 0; n < N; ++n) {
      const double v = qa.data_ptr<double>()[n];
      if (!std::isfinite(v)) throw Error("query frame of point " + std::to_string(n) + " is not a finite number");
      const double r = std::nearbyint(v);
      q[n] = r < -1 ? -1 : (r > static_cast<double>(T) ? T : static_cast<int64_t>(r));
    }
  } else {
    throw Error(std::string("query frames must be an integer or floating dtype, found ") +
                c10::toString(query_frames.scalar_type()));
  }
  for (int64_t n = 0; n < N; ++n)
    if (q[n] < 0 || q[n] >= T) {
      std::ostringstream m;
      m << "query frame of point " << n << " is outside [0, " << T - 1 << "]";
      throw Error(m.str());
    }

  const bool* go = gocc.data_ptr<bool>();
  const bool* po = pocc.data_ptr<bool>();
  const double* g = gtr.data_ptr<double>();
  const double* p = ptr.data_ptr<double>();

  // Counts over the evaluated frames.
  double n_eval = 0, n_occ_ok = 0, n_visible = 0;
  double n_within_visible[5] = {0, 0, 0, 0, 0};  // E*V*W
  double n_true_pos[5] = {0, 0, 0, 0, 0};        // E*V*P*W
  double n_false_pos[5] = {0, 0, 0, 0, 0};       // E*P*(!V | !W)
  for (int64_t n = 0; n < N; ++n)
    for (int64_t t = 0; t < T; ++t) {
      const bool evaluated = mode == EvalMode::First ? t > q[n] : t != q[n];
      const int64_t distance = t > q[n] ? t - q[n] : q[n] - t;
      if (!evaluated || distance < frames_from_query.first ||
          (frames_from_query.last >= 0 && distance > frames_from_query.last))
        continue;
      const int64_t i = n * T + t;
      const bool vis = !go[i], pvis = !po[i];
      n_eval += 1;
      n_occ_ok += go[i] == po[i];
      n_visible += vis;
      const double dx = p[2 * i] - g[2 * i], dy = p[2 * i + 1] - g[2 * i + 1];
      const double d2 = dx * dx + dy * dy;  // NaN compares false: never within
      for (int k = 0; k < 5; ++k) {
        const double th = kTapVidThresholds[k];
        const bool within = d2 < th * th;
        n_within_visible[k] += vis && within;
        n_true_pos[k] += vis && pvis && within;
        n_false_pos[k] += pvis && (!vis || !within);
      }
    }

  TapVidMetrics m;
  m.occlusion_accuracy = n_occ_ok / n_eval;  // 0/0 = NaN
  double sum_j = 0, sum_p = 0;
  for (int k = 0; k < 5; ++k) {
    m.pts_within[k] = n_within_visible[k] / n_visible;
    m.jaccard[k] = n_true_pos[k] / (n_visible + n_false_pos[k]);
    sum_j += m.jaccard[k];
    sum_p += m.pts_within[k];
  }
  m.average_jaccard = sum_j / 5;
  m.average_pts_within_thresh = sum_p / 5;
  return m;
}

namespace {

// The mean over clips of every metric; skip_nan leaves out the clips where
// a metric is NaN (0 clips: NaN).
TapVidMetrics mean_over_clips(const std::vector<TapVidMetrics>& clips, bool skip_nan) {
  auto mean = [&](auto get) {
    double sum = 0, count = 0;
    for (const auto& c : clips) {
      const double v = get(c);
      if (skip_nan && std::isnan(v)) continue;
      sum += v;
      count += 1;
    }
    return sum / count;  // 0/0 = NaN
  };
  TapVidMetrics m;
  m.occlusion_accuracy = mean([](const TapVidMetrics& c) { return c.occlusion_accuracy; });
  for (int k = 0; k < 5; ++k) {
    m.pts_within[k] = mean([k](const TapVidMetrics& c) { return c.pts_within[k]; });
    m.jaccard[k] = mean([k](const TapVidMetrics& c) { return c.jaccard[k]; });
  }
  m.average_jaccard = mean([](const TapVidMetrics& c) { return c.average_jaccard; });
  m.average_pts_within_thresh = mean([](const TapVidMetrics& c) { return c.average_pts_within_thresh; });
  return m;
}

}  // namespace

TapVidMetrics mean_tapvid_metrics(const std::vector<TapVidMetrics>& clips) { return mean_over_clips(clips, false); }

TapVidMetrics mean_of_defined_tapvid_metrics(const std::vector<TapVidMetrics>& clips) {
  return mean_over_clips(clips, true);
}

}  // namespace taptr
