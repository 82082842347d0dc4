// taptr-baseline on synthetic clips whose motion is known exactly: a smooth
// texture translated by a sub-pixel shift per frame. Both methods must
// recover the motion (checked directly and through taptr-eval), flag an
// occluding patch (forward-backward and appearance checks), follow the output format
// of taptr-track, and refuse bad input with one line and no output.
#include <sys/stat.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "taptr/io/safetensors.h"
#include "test_common.h"

using namespace taptr;
using taptr_test::count_lines;
using taptr_test::exists;
using Run = taptr_test::ToolRun;

namespace {

std::string env_or(const char* name, const char* fallback) {
  const char* v = std::getenv(name);
  return v ? v : fallback;
}

Run baseline(const std::string& args, const std::string& dir) {
  return taptr_test::run_tool(env_or("TAPTR_BASELINE", "taptr-baseline"), args, dir);
}

Run eval(const std::string& args, const std::string& dir) {
  return taptr_test::run_tool(env_or("TAPTR_EVAL", "taptr-eval"), args, dir);
}

std::string q(const std::string& s) { return "'" + s + "'"; }

// Motion of the scene per frame, in pixels (sub-pixel on purpose).
const double kDx = 0.7, kDy = -0.4;
const int kT = 10, kH = 112, kW = 128;

// A smooth, non-periodic texture: a sum of sinusoids of several directions
// and periods (9 to 31 px), so that it can be sampled at any sub-pixel shift
// exactly and every window has gradients in two directions.
double texture(double x, double y) {
  static const double comps[][4] = {
      // amplitude, period, direction (rad), phase
      {28, 31.0, 0.3, 0.1}, {24, 23.0, 1.4, 1.7}, {20, 17.0, 2.3, 0.6},
      {16, 13.0, 0.9, 2.9}, {14, 11.0, 2.8, 4.1}, {10, 9.0, 1.9, 5.3},
  };
  double v = 128;
  for (const auto& c : comps) {
    const double k = 2 * M_PI / c[1];
    v += c[0] * std::sin(k * (std::cos(c[2]) * x + std::sin(c[2]) * y) + c[3]);
  }
  return v;
}

// Frame t shows the texture moved by t * (kDx, kDy); the three channels
// differ so that the grey conversion matters.
torch::Tensor moving_video() {
  auto video = torch::empty({kT, kH, kW, 3}, torch::kUInt8);
  auto a = video.accessor<uint8_t, 4>();
  for (int t = 0; t < kT; ++t)
    for (int y = 0; y < kH; ++y)
      for (int x = 0; x < kW; ++x) {
        const double v = texture(x - kDx * t, y - kDy * t);
        const double c[3] = {v, 0.8 * v + 20, 255 - v};
        for (int ch = 0; ch < 3; ++ch) a[t][y][x][ch] = static_cast<uint8_t>(std::lround(std::min(255.0, std::max(0.0, c[ch]))));
      }
  return video;
}

struct Point {
  double x0, y0;  // position at frame 0
  int query_frame;
};

// Interior points (at least 20 px from every border over the whole clip).
std::vector<Point> points() {
  std::vector<Point> p;
  int i = 0;
  for (double y : {28.0, 56.0, 84.0})
    for (double x : {24.0, 52.0, 80.0, 104.0}) p.push_back({x + 0.3 * (i % 3), y - 0.2 * (i % 2), (i++ % 4 == 3) ? 3 : 0});
  return p;
}

torch::Tensor gt_tracks(const std::vector<Point>& pts) {
  auto t = torch::empty({static_cast<int64_t>(pts.size()), kT, 2}, torch::kFloat32);
  for (size_t n = 0; n < pts.size(); ++n)
    for (int f = 0; f < kT; ++f) {
      t[n][f][0] = static_cast<float>(pts[n].x0 + kDx * f);
      t[n][f][1] = static_cast<float>(pts[n].y0 + kDy * f);
    }
  return t;
}

torch::Tensor queries(const std::vector<Point>& pts, const torch::Tensor& tracks) {
  auto out = torch::empty({static_cast<int64_t>(pts.size()), 3}, torch::kFloat32);
  for (size_t n = 0; n < pts.size(); ++n) {
    const int f = pts[n].query_frame;
    out[n][0] = static_cast<float>(f);
    out[n][1] = tracks[n][f][0].item<float>();
    out[n][2] = tracks[n][f][1].item<float>();
  }
  return out;
}

void write_clip(const std::string& path, const torch::Tensor& video, const std::vector<Point>& pts,
                const torch::Tensor& gt_occ) {
  auto tracks = gt_tracks(pts);
  write_safetensors(path, {{"video", video}, {"queries", queries(pts, tracks)}, {"gt.tracks", tracks}, {"gt.occluded", gt_occ}});
}

torch::Tensor all_visible(int64_t N) { return torch::zeros({N, kT}, torch::kUInt8); }

// Parses "AJ=a DAVG=b OA=c" (the last line of taptr-eval).
void parse_summary(const std::string& out, double& aj, double& davg, double& oa) {
  std::string last, line;
  std::istringstream in(out);
  while (std::getline(in, line)) last = line;
  ck_assert_msg(std::sscanf(last.c_str(), "AJ=%lf DAVG=%lf OA=%lf", &aj, &davg, &oa) == 3, "no summary in: %s", out.c_str());
}

// Largest error over the frames after each query frame.
double max_error_after_query(const torch::Tensor& pred, const torch::Tensor& gt, const std::vector<Point>& pts) {
  double worst = 0;
  for (size_t n = 0; n < pts.size(); ++n)
    for (int f = pts[n].query_frame + 1; f < kT; ++f) {
      const double dx = pred[n][f][0].item<double>() - gt[n][f][0].item<double>();
      const double dy = pred[n][f][1].item<double>() - gt[n][f][1].item<double>();
      worst = std::max(worst, std::sqrt(dx * dx + dy * dy));
    }
  return worst;
}

void check_motion_recovered(const char* method) {
  const std::string dir = taptr_test::scratch_dir(std::string("baseline-motion-") + method);
  const auto pts = points();
  const std::string clip = dir + "/clip.safetensors", pred = dir + "/pred.safetensors";
  write_clip(clip, moving_video(), pts, all_visible(pts.size()));
  Run r = baseline(std::string("--method ") + method + " --clip " + q(clip) + " --out " + q(pred), dir);
  ck_assert_msg(r.status == 0, "taptr-baseline --method %s failed: %s", method, r.err.c_str());
  ck_assert_msg(count_lines(r.err) == 1 && r.err.find("frames, 12 points") != std::string::npos, "summary: %s", r.err.c_str());

  SafetensorsFile f = read_safetensors(pred);
  ck_assert_msg(f.tensors.size() == 3, "expected tracks, visibility, occluded");
  const auto& tracks = f.tensors.at("tracks");
  const auto& occ = f.tensors.at("occluded");
  const auto& vis = f.tensors.at("visibility");
  ck_assert(tracks.scalar_type() == torch::kFloat32 && tracks.sizes() == c10::IntArrayRef({12, kT, 2}));
  ck_assert(occ.scalar_type() == torch::kUInt8 && occ.sizes() == c10::IntArrayRef({12, kT}));
  ck_assert(vis.scalar_type() == torch::kFloat32 && vis.sizes() == c10::IntArrayRef({12, kT}));
  ck_assert_msg(torch::equal(vis, 1 - occ.to(torch::kFloat32)), "visibility is not 1 - occluded");
  ck_assert_str_eq(f.metadata.at("taptr.baseline").c_str(), method);
  ck_assert_str_eq(f.metadata.at("taptr.clip").c_str(), clip.c_str());

  const auto gt = gt_tracks(pts);
  const double err = max_error_after_query(tracks, gt, pts);
  ck_assert_msg(err < 0.5, "%s: largest error after the query frame is %.3f px (want < 0.5)", method, err);

  // Before and at the query frame: the query position; occluded before, visible at it.
  for (size_t n = 0; n < pts.size(); ++n) {
    const int qf = pts[n].query_frame;
    for (int t = 0; t <= qf; ++t) {
      ck_assert_msg(tracks[n][t][0].item<float>() == gt[n][qf][0].item<float>() &&
                        tracks[n][t][1].item<float>() == gt[n][qf][1].item<float>(),
                    "%s: point %zu frame %d is not at the query position", method, n, t);
      ck_assert_msg(occ[n][t].item<int>() == (t < qf ? 1 : 0), "%s: point %zu frame %d: wrong occluded flag", method, n, t);
    }
  }

  Run e = eval("--gt " + q(clip) + " --pred " + q(pred), dir);
  ck_assert_msg(e.status == 0, "taptr-eval failed: %s", e.err.c_str());
  double aj, davg, oa;
  parse_summary(e.out, aj, davg, oa);
  ck_assert_msg(davg == 100.0 && oa == 100.0 && aj == 100.0, "%s: expected AJ=DAVG=OA=100, got %s", method, e.out.c_str());
}

// A static noise patch covering point 5 (x0 = 52, y0 = 56) in frames 4..6.
const int kPatchFirst = 4, kPatchLast = 6, kOccludedPoint = 5;

torch::Tensor occluded_video(const std::vector<Point>& pts) {
  auto video = moving_video();
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> noise(0, 255);
  const auto& p = pts[kOccludedPoint];
  const int cx = static_cast<int>(std::lround(p.x0 + kDx * 5)), cy = static_cast<int>(std::lround(p.y0 + kDy * 5));
  // Noise at 3-px cells: strong texture that matches nothing in the scene.
  std::vector<uint8_t> cells(100 * 3);
  for (auto& c : cells) c = static_cast<uint8_t>(noise(rng));
  auto a = video.accessor<uint8_t, 4>();
  for (int t = kPatchFirst; t <= kPatchLast; ++t)
    for (int y = cy - 14; y < cy + 14; ++y)
      for (int x = cx - 14; x < cx + 14; ++x) {
        const int cell = ((y - cy + 14) / 3) * 10 + (x - cx + 14) / 3;
        for (int ch = 0; ch < 3; ++ch) a[t][y][x][ch] = cells[cell * 3 + ch];
      }
  return video;
}

void check_occlusion_flagged(const char* method) {
  const std::string dir = taptr_test::scratch_dir(std::string("baseline-occlusion-") + method);
  const auto pts = points();
  auto gt_occ = all_visible(pts.size());
  for (int t = kPatchFirst; t <= kPatchLast; ++t) gt_occ[kOccludedPoint][t] = 1;
  const std::string clip = dir + "/clip.safetensors", pred = dir + "/pred.safetensors";
  write_clip(clip, occluded_video(pts), pts, gt_occ);
  Run r = baseline(std::string("--method ") + method + " --clip " + q(clip) + " --out " + q(pred), dir);
  ck_assert_msg(r.status == 0, "taptr-baseline failed: %s", r.err.c_str());
  SafetensorsFile f = read_safetensors(pred);
  const auto& occ = f.tensors.at("occluded");
  const auto& tracks = f.tensors.at("tracks");

  int flagged = 0;
  for (int t = kPatchFirst; t <= kPatchLast; ++t) flagged += occ[kOccludedPoint][t].item<int>();
  ck_assert_msg(flagged > 0, "%s: the covered point is never marked occluded in frames %d..%d", method, kPatchFirst,
                kPatchLast);
  ck_assert_msg(occ[kOccludedPoint][kPatchFirst - 1].item<int>() == 0, "%s: occluded before the patch appears", method);
  // Points far from the patch stay visible.
  for (size_t n = 0; n < pts.size(); ++n) {
    const double dx = pts[n].x0 - pts[kOccludedPoint].x0, dy = pts[n].y0 - pts[kOccludedPoint].y0;
    if (std::sqrt(dx * dx + dy * dy) < 40) continue;
    for (int t = pts[n].query_frame; t < kT; ++t)
      ck_assert_msg(occ[n][t].item<int>() == 0, "%s: point %zu (far from the patch) occluded at frame %d", method, n, t);
  }
  if (std::string(method) == "lk") {
    // lk matches from the last visible frame, so it finds the point again once the patch is gone.
    const auto gt = gt_tracks(pts);
    const double dx = tracks[kOccludedPoint][kT - 1][0].item<double>() - gt[kOccludedPoint][kT - 1][0].item<double>();
    const double dy = tracks[kOccludedPoint][kT - 1][1].item<double>() - gt[kOccludedPoint][kT - 1][1].item<double>();
    ck_assert_msg(std::sqrt(dx * dx + dy * dy) < 0.5 && occ[kOccludedPoint][kT - 1].item<int>() == 0,
                  "lk: the covered point is not found again after the patch (error %.2f px, occluded %d)",
                  std::sqrt(dx * dx + dy * dy), occ[kOccludedPoint][kT - 1].item<int>());
    for (int t = kPatchFirst; t <= kPatchLast; ++t)
      ck_assert_msg(occ[kOccludedPoint][t].item<int>() == 1, "lk: the covered point is visible at frame %d", t);
  }
}

using taptr_test::entries;

// Failure: non-zero exit, exactly one line on stderr naming the fault, nothing at `out`.
void expect_failure(const std::string& args, const std::string& dir, const std::string& out, const char* needle) {
  Run r = baseline(args, dir);
  ck_assert_msg(r.status != 0, "expected failure for: %s", args.c_str());
  ck_assert_msg(count_lines(r.err) == 1, "expected one line on stderr for %s, got: %s", args.c_str(), r.err.c_str());
  ck_assert_msg(r.err.rfind("taptr-baseline: error: ", 0) == 0, "stderr: %s", r.err.c_str());
  ck_assert_msg(r.err.find(needle) != std::string::npos, "stderr lacks \"%s\": %s", needle, r.err.c_str());
  ck_assert_msg(r.out.empty(), "stdout not empty: %s", r.out.c_str());
  ck_assert_msg(!exists(out), "%s was written on failure", out.c_str());
}

}  // namespace

TAPTR_TEST(test_help) {
  const std::string dir = taptr_test::scratch_dir("baseline-help");
  Run r = baseline("--help", dir);
  ck_assert_int_eq(r.status, 0);
  ck_assert(r.out.find("--method") != std::string::npos && r.out.find("forward") != std::string::npos);
}
END_TEST

TAPTR_TEST(test_lk_recovers_motion) { check_motion_recovered("lk"); }
END_TEST

TAPTR_TEST(test_dis_recovers_motion) { check_motion_recovered("dis"); }
END_TEST

TAPTR_TEST(test_lk_flags_occlusion) { check_occlusion_flagged("lk"); }
END_TEST

TAPTR_TEST(test_dis_flags_occlusion) { check_occlusion_flagged("dis"); }
END_TEST

// static keeps every point at its query position, visible from there on.
TAPTR_TEST(test_static_keeps_the_query_position) {
  const std::string dir = taptr_test::scratch_dir("baseline-static");
  const auto pts = points();
  const std::string clip = dir + "/clip.safetensors", pred = dir + "/pred.safetensors";
  write_clip(clip, moving_video(), pts, all_visible(pts.size()));
  Run r = baseline("--method static --clip " + q(clip) + " --out " + q(pred), dir);
  ck_assert_msg(r.status == 0, "taptr-baseline --method static failed: %s", r.err.c_str());
  SafetensorsFile f = read_safetensors(pred);
  const auto& tracks = f.tensors.at("tracks");
  const auto& occ = f.tensors.at("occluded");
  const auto gt = gt_tracks(pts);
  for (size_t n = 0; n < pts.size(); ++n) {
    const int qf = pts[n].query_frame;
    for (int t = 0; t < kT; ++t) {
      ck_assert(tracks[n][t][0].item<float>() == gt[n][qf][0].item<float>() &&
                tracks[n][t][1].item<float>() == gt[n][qf][1].item<float>());
      ck_assert_int_eq(occ[n][t].item<int>(), t < qf ? 1 : 0);
    }
  }
  ck_assert_str_eq(f.metadata.at("taptr.baseline").c_str(), "static");
  // The points move, so static scores below a tracker.
  ck_assert_msg(max_error_after_query(tracks, gt, pts) > 1.0, "the test motion is too small");
}
END_TEST

// Each check can mark points occluded on its own: set to reject everything,
// it flags nearly every frame of the plain moving clip.
TAPTR_TEST(test_checks_are_applied) {
  const std::string dir = taptr_test::scratch_dir("baseline-checks");
  const auto pts = points();
  const std::string clip = dir + "/clip.safetensors", pred = dir + "/pred.safetensors";
  write_clip(clip, moving_video(), pts, all_visible(pts.size()));
  const char* settings[] = {"--fb-threshold 0.000001 --min-similarity -1", "--fb-threshold 1000 --min-similarity 1"};
  for (const char* method : {"lk", "dis"})
    for (const char* setting : settings) {
      Run r = baseline(std::string("--method ") + method + " " + setting + " --clip " + q(clip) + " --out " + q(pred), dir);
      ck_assert_msg(r.status == 0, "taptr-baseline failed: %s", r.err.c_str());
      const auto occ = read_safetensors(pred).tensors.at("occluded");
      int after_query = 0, flagged = 0;
      for (size_t n = 0; n < pts.size(); ++n)
        for (int t = pts[n].query_frame + 1; t < kT; ++t) {
          ++after_query;
          flagged += occ[n][t].item<int>();
        }
      ck_assert_msg(flagged > after_query * 9 / 10, "%s %s: only %d of %d frames occluded", method, setting, flagged,
                    after_query);
    }
}
END_TEST

TAPTR_TEST(test_directories) {
  const std::string dir = taptr_test::scratch_dir("baseline-dirs");
  const std::string clips = dir + "/clips", preds = dir + "/preds";
  ::mkdir(clips.c_str(), 0755);
  const auto pts = points();
  const auto video = moving_video();
  write_clip(clips + "/a.safetensors", video, pts, all_visible(pts.size()));
  write_clip(clips + "/b.safetensors", video.flip({0}).contiguous(), {pts[0], pts[1]}, all_visible(2));
  // (b runs backwards in time: its ground truth is wrong, which only lowers its score.)
  Run r = baseline("--method lk --threads 1 --clip " + q(clips) + " --out " + q(preds), dir);
  ck_assert_msg(r.status == 0, "taptr-baseline failed: %s", r.err.c_str());
  ck_assert_int_eq(count_lines(r.err), 2);
  auto names = entries(preds);
  std::sort(names.begin(), names.end());
  ck_assert_msg(names.size() == 2 && names[0] == "a.safetensors" && names[1] == "b.safetensors", "unexpected output files");
  ck_assert_int_eq(read_safetensors(preds + "/b.safetensors").tensors.at("tracks").size(0), 2);
  Run e = eval("--gt " + q(clips) + " --pred " + q(preds), dir);
  ck_assert_msg(e.status == 0, "taptr-eval on the directories failed: %s", e.err.c_str());
  ck_assert_msg(e.out.find("a: AJ=100.0 DAVG=100.0 OA=100.0") != std::string::npos, "clip a not perfect: %s", e.out.c_str());

  // One bad clip in the directory: nothing is written, not even the directory.
  write_safetensors(clips + "/c.safetensors", {{"video", video.to(torch::kFloat32)}, {"queries", torch::zeros({1, 3})}});
  expect_failure("--method dis --clip " + q(clips) + " --out " + q(dir + "/preds2"), dir, dir + "/preds2", "\"video\"");
}
END_TEST

TAPTR_TEST(test_bad_input) {
  const std::string dir = taptr_test::scratch_dir("baseline-bad");
  const auto pts = points();
  const std::string clip = dir + "/clip.safetensors", out = dir + "/out.safetensors";
  write_clip(clip, moving_video(), pts, all_visible(pts.size()));

  // (Option parsing is shared with the other tools; only this tool's own options are tried.)
  expect_failure("--method lk --clip " + q(dir + "/missing.safetensors") + " --out " + q(out), dir, out, "missing.safetensors");
  expect_failure("--method sift --clip " + q(clip) + " --out " + q(out), dir, out, "--method expects lk, dis or static");
  expect_failure("--method lk --clip " + q(clip) + " --out " + q(out) + " --fb-threshold -1", dir, out, "--fb-threshold");
  expect_failure("--method lk --clip " + q(clip) + " --out " + q(out) + " --min-similarity 2", dir, out, "--min-similarity");

  const std::string float_video = dir + "/float-video.safetensors";
  write_safetensors(float_video, {{"video", moving_video().to(torch::kFloat32)}, {"queries", queries(pts, gt_tracks(pts))}});
  expect_failure("--method lk --clip " + q(float_video) + " --out " + q(out), dir, out, "tensor \"video\" must be uint8");

  const std::string no_queries = dir + "/no-queries.safetensors";
  write_safetensors(no_queries, {{"video", moving_video()}});
  expect_failure("--method dis --clip " + q(no_queries) + " --out " + q(out), dir, out, "\"queries\" is missing");

  const std::string bad_query = dir + "/bad-query.safetensors";
  auto bq = queries(pts, gt_tracks(pts));
  bq[0][1] = static_cast<float>(kW + 5);
  write_safetensors(bad_query, {{"video", moving_video()}, {"queries", bq}});
  expect_failure("--method lk --clip " + q(bad_query) + " --out " + q(out), dir, out, "query 0");

  const std::string not_safetensors = dir + "/garbage.safetensors";
  {
    std::ofstream g(not_safetensors);
    g << "not a safetensors file at all";
  }
  expect_failure("--method lk --clip " + q(not_safetensors) + " --out " + q(out), dir, out, "garbage.safetensors");
  expect_failure("--method lk --clip " + q(clip) + " --out " + q(dir), dir, out, "is a directory");
}
END_TEST

int main() {
  return taptr_test::run_cases("taptr-baseline", {{"baseline", 120, false}});
}
