// taptr-eval: TAP-Vid metrics of predicted tracks against ground truth.
//
//   taptr-eval --gt GT --pred PRED [--mode first|strided] [--json OUT.json] [--by-frames-from-query A,B,...]
//              [--visibility-threshold P] [--error-profile N]
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <iterator>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "cli_common.h"
#include "taptr/evaluation/tapvid_metrics.h"
#include "taptr/evaluation/track_error_profile.h"
#include "taptr/io/atomic_file.h"
#include "taptr/io/json.h"
#include "taptr/io/safetensors.h"

namespace {

const char* kUsage =
    "Usage: taptr-eval --gt GT --pred PRED [--mode first|strided] [--json OUT.json]\n"
    "                  [--by-frames-from-query A,B,...] [--visibility-threshold P] [--error-profile N]\n"
    "\n"
    "TAP-Vid metrics (average Jaccard AJ, average points within threshold DAVG, occlusion\n"
    "accuracy OA) of predicted tracks against ground truth, as tapnet's compute_tapvid_metrics\n"
    "defines them.\n"
    "\n"
    "  --gt GT        a TAP clip (safetensors: queries float32 [N,3] rows (t, x, y), gt.tracks\n"
    "                 float32 [N,T,2] (x, y) pixels, gt.occluded uint8 [N,T], 1 = occluded), or a\n"
    "                 directory of them\n"
    "  --pred PRED    predictions as taptr-track writes them (tracks float32 [N,T,2], occluded\n"
    "                 uint8 [N,T]), or a directory of them; directories are matched by file name\n"
    "                 and must hold the same *.safetensors names\n"
    "  --mode M       first (default: frames after the query frame are evaluated) or strided\n"
    "                 (every frame but the query frame)\n"
    "  --json FILE    all 13 metrics x100 per clip and their mean over clips, written atomically;\n"
    "                 NaN (no ground-truth-visible evaluated point) is written as null\n"
    "  --by-frames-from-query A,B,...\n"
    "                 also the metrics of the entries |t - q| frames from their query frame,\n"
    "                 in the ranges A..B-1, B..C-1, ..., and from the last edge on (increasing\n"
    "                 edges >= 1): how accuracy decays as tracks age. Each range is the mean over\n"
    "                 the clips that reach it (not in tapnet); printed before the overall mean,\n"
    "                 and in the JSON under \"by_frames_from_query\"\n"
    "  --visibility-threshold P\n"
    "                 judge occlusion from PRED's visibility tensor (float32 [N,T], probability\n"
    "                 visible) instead of its occluded flags: occluded = visibility <= P, from each\n"
    "                 point's query frame on (before it the flags are kept). taptr-track writes its\n"
    "                 flags at 0.5; this measures another threshold, e.g. for the taptr element's\n"
    "                 visibility-threshold property, without tracking again\n"
    "  --error-profile N\n"
    "                 also where the position error comes from, pooled over the clips, for 1..N\n"
    "                 frames after the query (ground-truth-visible entries): the median error, and\n"
    "                 its median along the true motion since the previous frame (negative = lagging)\n"
    "                 and the medians of its size along and across that motion; then the\n"
    "                 correlation of the error between consecutive frames (errors under 4 px): near\n"
    "                 1 slowly varying offsets, near 0 jitter. Printed before the overall mean, and\n"
    "                 in the JSON under \"error_profile\" (pixels)\n"
    "  --help         this text\n"
    "\n"
    "Prints one line per clip, then the mean over clips; the last line is\n"
    "  AJ=<x> DAVG=<x> OA=<x>\n"
    "in percent with one decimal (nan where undefined). Coordinates of GT and PRED must use the\n"
    "same convention (ours: pixel centres at integer coordinates). On bad input the exit status\n"
    "is 1 with a one-line reason, and nothing is written at the --json path.\n";

struct Args {
  std::string gt, pred, json;
  taptr::EvalMode mode = taptr::EvalMode::First;
  std::vector<taptr::FramesFromQuery> ranges;  // --by-frames-from-query
  double visibility_threshold = std::nan("");  // NaN: the file's occluded flags
  int64_t error_profile_ages = 0;              // --error-profile; 0: none
};

std::vector<taptr::FramesFromQuery> parse_ranges(const std::string& v) {
  std::vector<int64_t> edges;
  std::stringstream ss(v);
  for (std::string item; std::getline(ss, item, ',');)
    edges.push_back(taptr_cli::parse_int("--by-frames-from-query", item, 1, 1000000));
  if (edges.empty()) throw taptr::Error("--by-frames-from-query expects increasing frame counts like 1,2,5,9");
  std::vector<taptr::FramesFromQuery> ranges;
  for (size_t i = 0; i < edges.size(); ++i) {
    if (i > 0 && edges[i] <= edges[i - 1])
      throw taptr::Error("--by-frames-from-query edges must increase, got \"" + v + "\"");
    ranges.push_back({edges[i], i + 1 < edges.size() ? edges[i + 1] - 1 : -1});
  }
  return ranges;
}

Args parse_args(int argc, char** argv) {
  Args a;
  taptr_cli::parse_flags(argc, argv, kUsage, [&](const std::string& f, const taptr_cli::FlagValue& value) {
    if (f == "--gt") a.gt = value();
    else if (f == "--pred") a.pred = value();
    else if (f == "--json") a.json = value();
    else if (f == "--by-frames-from-query") a.ranges = parse_ranges(value());
    else if (f == "--visibility-threshold") a.visibility_threshold = taptr_cli::parse_number(f, value(), 0, 1);
    else if (f == "--error-profile") a.error_profile_ages = taptr_cli::parse_int(f, value(), 1, 100000);
    else if (f == "--mode") {
      const std::string m = value();
      if (m != "first" && m != "strided") throw taptr::Error("--mode expects first or strided, got \"" + m + "\"");
      a.mode = taptr::parse_eval_mode(m);
    } else return false;
    return true;
  });
  if (a.gt.empty()) throw taptr::Error("--gt is required (see --help)");
  if (a.pred.empty()) throw taptr::Error("--pred is required (see --help)");
  return a;
}

struct ClipPair {
  std::string name, gt, pred;
};

const std::string kExt = ".safetensors";

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

std::string clip_name(const std::string& file_name) {
  return ends_with(file_name, kExt) ? file_name.substr(0, file_name.size() - kExt.size()) : file_name;
}

// Kind of a path: 'd' directory, 'f' anything else that exists; throws when it does not exist.
char path_kind(const std::string& flag, const std::string& path) {
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) {
    const int err = errno;
    throw taptr::Error(path + ": cannot open (" + flag + "): " + std::strerror(err));
  }
  return S_ISDIR(st.st_mode) ? 'd' : 'f';
}

// File names (not paths) of the *.safetensors files in a directory, sorted.
std::vector<std::string> list_clips(const std::string& dir) {
  std::vector<std::string> names;
  std::error_code ec;
  for (std::filesystem::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string n = it->path().filename().string();
    if (ends_with(n, kExt) && n.size() > kExt.size()) names.push_back(n);
  }
  if (ec) throw taptr::Error(dir + ": cannot list: " + ec.message());
  std::sort(names.begin(), names.end());
  return names;
}

std::string join_some(const std::vector<std::string>& v) {
  std::string s;
  const size_t shown = std::min<size_t>(v.size(), 5);
  for (size_t i = 0; i < shown; ++i) s += (i ? ", " : "") + v[i];
  if (v.size() > shown) s += " and " + std::to_string(v.size() - shown) + " more";
  return s;
}

std::vector<ClipPair> match_inputs(const Args& a) {
  const char gk = path_kind("--gt", a.gt), pk = path_kind("--pred", a.pred);
  if (gk != pk)
    throw taptr::Error(gk == 'd' ? "--gt " + a.gt + " is a directory but --pred " + a.pred + " is not"
                                 : "--pred " + a.pred + " is a directory but --gt " + a.gt + " is not");
  if (gk == 'f') return {{clip_name(std::filesystem::path(a.gt).filename().string()), a.gt, a.pred}};

  const auto g = list_clips(a.gt), p = list_clips(a.pred);
  std::vector<std::string> only_gt, only_pred;
  std::set_difference(g.begin(), g.end(), p.begin(), p.end(), std::back_inserter(only_gt));
  std::set_difference(p.begin(), p.end(), g.begin(), g.end(), std::back_inserter(only_pred));
  if (!only_gt.empty() || !only_pred.empty()) {
    std::string m = "GT directory " + a.gt + " and PRED directory " + a.pred + " hold different clips:";
    if (!only_gt.empty()) m += " missing from PRED: " + join_some(only_gt) + (only_pred.empty() ? "" : ";");
    if (!only_pred.empty()) m += " missing from GT: " + join_some(only_pred);
    throw taptr::Error(m);
  }
  if (g.empty()) throw taptr::Error(a.gt + ": no *.safetensors files in the GT directory");
  std::vector<ClipPair> out;
  for (const auto& n : g) out.push_back({clip_name(n), a.gt + "/" + n, a.pred + "/" + n});
  return out;
}

const torch::Tensor& need(const taptr::SafetensorsFile& f, const std::string& path, const std::string& name,
                          const char* what) {
  auto it = f.tensors.find(name);
  if (it == f.tensors.end()) throw taptr::Error(path + ": tensor \"" + name + "\" is missing (" + what + ")");
  return it->second;
}

std::string desc(const torch::Tensor& t) {
  return std::string(c10::toString(t.scalar_type())) + " " + c10::str(t.sizes());
}

void check_float(const torch::Tensor& t, const std::string& path, const std::string& name, const std::string& shape) {
  if (t.scalar_type() != torch::kFloat32 && t.scalar_type() != torch::kFloat64)
    throw taptr::Error(path + ": tensor \"" + name + "\" must be float32 " + shape + ", found " + desc(t));
}

void check_flags(const torch::Tensor& t, const std::string& path, const std::string& name, const std::string& shape) {
  if (t.scalar_type() != torch::kUInt8 && t.scalar_type() != torch::kBool)
    throw taptr::Error(path + ": tensor \"" + name + "\" must be uint8 " + shape + " (1 = occluded), found " + desc(t));
  if (t.scalar_type() == torch::kUInt8 && t.numel() > 0 && t.max().item<int64_t>() > 1)
    throw taptr::Error(path + ": tensor \"" + name + "\" must hold only 0 and 1 (1 = occluded), found " +
                       std::to_string(t.max().item<int64_t>()));
}

bool same_shape(const torch::Tensor& t, std::initializer_list<int64_t> s) {
  return t.sizes() == c10::IntArrayRef(s);
}

// The metrics of every frame, then of each range; adds the clip to `profile` when given.
std::vector<taptr::TapVidMetrics> evaluate(const ClipPair& c, taptr::EvalMode mode,
                                           const std::vector<taptr::FramesFromQuery>& ranges,
                                           double visibility_threshold, taptr::TrackErrorProfile* profile) {
  const taptr::SafetensorsFile g = taptr::read_safetensors(c.gt);
  const char* gt_what = "expected a TAP clip with ground truth";
  const auto& queries = need(g, c.gt, "queries", gt_what);
  const auto& gt_tracks = need(g, c.gt, "gt.tracks", gt_what);
  const auto& gt_occ = need(g, c.gt, "gt.occluded", gt_what);
  check_float(queries, c.gt, "queries", "[N, 3]");
  check_float(gt_tracks, c.gt, "gt.tracks", "[N, T, 2]");
  check_flags(gt_occ, c.gt, "gt.occluded", "[N, T]");
  if (queries.dim() != 2 || queries.size(1) != 3)
    throw taptr::Error(c.gt + ": tensor \"queries\" must have shape [N, 3] (t, x, y), found " + c10::str(queries.sizes()));
  const int64_t N = queries.size(0);
  if (N == 0) throw taptr::Error(c.gt + ": tensor \"queries\" holds no points");
  if (gt_tracks.dim() != 3 || gt_tracks.size(2) != 2 || gt_tracks.size(1) < 1)
    throw taptr::Error(c.gt + ": tensor \"gt.tracks\" must have shape [N, T, 2] with T >= 1, found " +
                       c10::str(gt_tracks.sizes()));
  const int64_t T = gt_tracks.size(1);
  if (gt_tracks.size(0) != N)
    throw taptr::Error(c.gt + ": tensor \"gt.tracks\" has " + std::to_string(gt_tracks.size(0)) +
                       " points but \"queries\" has " + std::to_string(N));
  if (!same_shape(gt_occ, {N, T}))
    throw taptr::Error(c.gt + ": tensor \"gt.occluded\" has shape " + c10::str(gt_occ.sizes()) + ", \"gt.tracks\" needs [" +
                       std::to_string(N) + ", " + std::to_string(T) + "]");

  const taptr::SafetensorsFile p = taptr::read_safetensors(c.pred);
  const char* pred_what = "expected a taptr-track output";
  const auto& pred_tracks = need(p, c.pred, "tracks", pred_what);
  torch::Tensor pred_occ = need(p, c.pred, "occluded", pred_what);
  check_float(pred_tracks, c.pred, "tracks", "[N, T, 2]");
  check_flags(pred_occ, c.pred, "occluded", "[N, T]");
  if (!same_shape(pred_tracks, {N, T, 2}))
    throw taptr::Error(c.pred + ": tensor \"tracks\" has shape " + c10::str(pred_tracks.sizes()) + " but the ground truth " +
                       c.gt + " has [" + std::to_string(N) + ", " + std::to_string(T) + ", 2]");
  if (!same_shape(pred_occ, {N, T}))
    throw taptr::Error(c.pred + ": tensor \"occluded\" has shape " + c10::str(pred_occ.sizes()) + " but the ground truth " +
                       c.gt + " has [" + std::to_string(N) + ", " + std::to_string(T) + "]");
  if (!std::isnan(visibility_threshold)) {
    const auto& vis = need(p, c.pred, "visibility", "needed by --visibility-threshold");
    check_float(vis, c.pred, "visibility", "[N, T]");
    if (!same_shape(vis, {N, T}))
      throw taptr::Error(c.pred + ": tensor \"visibility\" has shape " + c10::str(vis.sizes()) + " but the ground truth " +
                         c.gt + " has [" + std::to_string(N) + ", " + std::to_string(T) + "]");
    if (vis.isnan().any().item<bool>()) throw taptr::Error(c.pred + ": tensor \"visibility\" holds NaN");
    // Before its query frame a point has no prediction of its own in the
    // online tracker (it is marked occluded whatever its visibility), so
    // only the frames from the query frame on are re-judged.
    const auto frame = torch::arange(T, torch::kFloat64).view({1, T});
    const auto before_query = frame < queries.select(1, 0).to(torch::kFloat64).view({N, 1});
    const auto flags = pred_occ.to(torch::kBool);
    pred_occ = torch::where(before_query, flags, vis.to(torch::kFloat64) <= visibility_threshold).to(torch::kUInt8);
  }

  try {
    std::vector<taptr::TapVidMetrics> m{
        taptr::compute_tapvid_metrics(queries.select(1, 0), gt_occ, gt_tracks, pred_occ, pred_tracks, mode)};
    for (const auto& r : ranges)
      m.push_back(
          taptr::compute_tapvid_metrics(queries.select(1, 0), gt_occ, gt_tracks, pred_occ, pred_tracks, mode, r));
    if (profile) profile->add_clip(queries.select(1, 0), gt_occ, gt_tracks, pred_tracks);
    return m;
  } catch (const taptr::Error& e) {
    throw taptr::Error(c.gt + ": " + e.what());
  }
}

std::string fixed(double x, int decimals) {
  if (std::isnan(x)) return "nan";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, x);
  return buf;
}

std::string pct(double x) { return fixed(100.0 * x, 1); }

std::string summary(const taptr::TapVidMetrics& m) {
  return "AJ=" + pct(m.average_jaccard) + " DAVG=" + pct(m.average_pts_within_thresh) + " OA=" + pct(m.occlusion_accuracy);
}

taptr::Json metrics_json(const taptr::TapVidMetrics& m) {
  taptr::Json o = taptr::Json::object();
  for (const auto& kv : m.items()) o[kv.first] = std::isnan(kv.second) ? taptr::Json() : taptr::Json(100.0 * kv.second);
  return o;
}


std::string profile_text(const taptr::TrackErrorProfile& p) {
  std::string s = "position error by frames from the query (pixels, visible entries of all clips):\n";
  s += "  frames  entries  median  moving  along  |along|  |across|\n";
  for (const auto& a : p.by_age()) {
    char line[160];
    std::snprintf(line, sizeof line, "  %6lld  %7lld  %6s  %6lld  %5s  %7s  %8s\n",
                  static_cast<long long>(a.frames_from_query), static_cast<long long>(a.entries),
                  fixed(a.median_error, 2).c_str(), static_cast<long long>(a.moving_entries),
                  fixed(a.median_along, 2).c_str(), fixed(a.median_abs_along, 2).c_str(),
                  fixed(a.median_abs_across, 2).c_str());
    s += line;
  }
  s += "error correlation between consecutive frames (errors under " +
       fixed(taptr::TrackErrorProfile::kPrecisionRadius, 0) + " px): " + fixed(p.lag1_correlation(), 2) + " over " +
       std::to_string(p.correlation_pairs()) + " pairs\n";
  return s;
}

// null for NaN (no entry) and for an infinite median (more than half of the entries lost).
taptr::Json number_or_null(double x) { return std::isfinite(x) ? taptr::Json(x) : taptr::Json(); }

taptr::Json profile_json(const taptr::TrackErrorProfile& p) {
  taptr::Json ages = taptr::Json::array();
  for (const auto& a : p.by_age()) {
    taptr::Json o = taptr::Json::object();
    o["frames_from_query"] = taptr::Json(a.frames_from_query);
    o["entries"] = taptr::Json(a.entries);
    o["median_error"] = number_or_null(a.median_error);
    o["moving_entries"] = taptr::Json(a.moving_entries);
    o["median_along"] = number_or_null(a.median_along);
    o["median_abs_along"] = number_or_null(a.median_abs_along);
    o["median_abs_across"] = number_or_null(a.median_abs_across);
    ages.push_back(o);
  }
  taptr::Json j = taptr::Json::object();
  j["by_frames_from_query"] = ages;
  j["lag1_correlation"] = number_or_null(p.lag1_correlation());
  j["correlation_pairs"] = taptr::Json(p.correlation_pairs());
  return j;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    const Args args = parse_args(argc, argv);
    taptr_cli::set_threads(1);
    const std::vector<ClipPair> clips = match_inputs(args);

    std::vector<taptr::TapVidMetrics> per_clip;
    std::vector<std::vector<taptr::TapVidMetrics>> per_range(args.ranges.size());
    std::unique_ptr<taptr::TrackErrorProfile> profile;
    if (args.error_profile_ages > 0) profile = std::make_unique<taptr::TrackErrorProfile>(args.error_profile_ages);
    for (const auto& c : clips) {
      auto m = evaluate(c, args.mode, args.ranges, args.visibility_threshold, profile.get());
      per_clip.push_back(m[0]);
      for (size_t r = 0; r < args.ranges.size(); ++r) per_range[r].push_back(m[r + 1]);
    }
    const taptr::TapVidMetrics mean = taptr::mean_tapvid_metrics(per_clip);
    std::vector<taptr::TapVidMetrics> range_means;
    std::vector<int64_t> range_clips;  // clips where the range has an evaluated entry
    for (const auto& r : per_range) {
      range_means.push_back(taptr::mean_of_defined_tapvid_metrics(r));
      int64_t n = 0;
      for (const auto& m : r) n += !std::isnan(m.occlusion_accuracy);
      range_clips.push_back(n);
    }
    auto range_name = [](const taptr::FramesFromQuery& r) {
      return std::to_string(r.first) + (r.last < 0 ? "+" : "-" + std::to_string(r.last));
    };

    if (!args.json.empty()) {
      taptr::Json j = taptr::Json::object();
      j["mode"] = taptr::Json(taptr::eval_mode_name(args.mode));
      j["units"] = taptr::Json("percent");
      j["gt"] = taptr::Json(args.gt);
      j["pred"] = taptr::Json(args.pred);
      if (!std::isnan(args.visibility_threshold)) j["visibility_threshold"] = taptr::Json(args.visibility_threshold);
      j["num_clips"] = taptr::Json(static_cast<int64_t>(clips.size()));
      taptr::Json per = taptr::Json::object();
      for (size_t i = 0; i < clips.size(); ++i) per[clips[i].name] = metrics_json(per_clip[i]);
      j["clips"] = per;
      j["mean"] = metrics_json(mean);
      if (!args.ranges.empty()) {
        taptr::Json ranges = taptr::Json::array();
        for (size_t r = 0; r < args.ranges.size(); ++r) {
          taptr::Json o = taptr::Json::object();
          o["first"] = taptr::Json(args.ranges[r].first);
          o["last"] = args.ranges[r].last < 0 ? taptr::Json() : taptr::Json(args.ranges[r].last);
          o["num_clips"] = taptr::Json(range_clips[r]);
          o["mean"] = metrics_json(range_means[r]);
          ranges.push_back(o);
        }
        j["by_frames_from_query"] = ranges;
      }
      if (profile) j["error_profile"] = profile_json(*profile);
      taptr::write_text_atomically(args.json, j.dump() + "\n");
    }

    std::string out;
    for (size_t i = 0; i < clips.size(); ++i) out += clips[i].name + ": " + summary(per_clip[i]) + "\n";
    for (size_t r = 0; r < args.ranges.size(); ++r)
      out += "frames from the query " + range_name(args.ranges[r]) + ": " + summary(range_means[r]) + " (" +
             std::to_string(range_clips[r]) + (range_clips[r] == 1 ? " clip)\n" : " clips)\n");
    if (profile) out += profile_text(*profile);
    out += "mean of " + std::to_string(clips.size()) + (clips.size() == 1 ? " clip" : " clips") + " (mode " +
           taptr::eval_mode_name(args.mode) + "):\n";
    out += summary(mean) + "\n";
    std::cout << out << std::flush;
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "taptr-eval: error: %s\n", taptr_cli::one_line(e.what()).c_str());
    return 1;
  }
}
