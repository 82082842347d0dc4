// The taptr-eval command-line contract: the summary line, the JSON file,
// directories of clips, both modes, NaN, a visibility threshold, and a
// one-line error with no JSON left behind for every kind of bad input.
#include <sys/stat.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "taptr/io/json.h"
#include "taptr/io/safetensors.h"
#include "test_common.h"

using namespace taptr;

namespace {

std::string tool() {
  const char* t = std::getenv("TAPTR_EVAL");
  return t ? t : "taptr-eval";
}

using taptr_test::count_lines;
using taptr_test::exists;
using taptr_test::slurp;
using Run = taptr_test::ToolRun;

Run run(const std::string& args, const std::string& dir) { return taptr_test::run_tool(tool(), args, dir); }

std::vector<std::string> lines(const std::string& s) {
  std::vector<std::string> v;
  std::istringstream in(s);
  for (std::string l; std::getline(in, l);) v.push_back(l);
  return v;
}

std::string last_line(const std::string& s) {
  auto v = lines(s);
  return v.empty() ? "" : v.back();
}

// (Check's string macros keep the pointer: the string must outlive them.)
void expect_last_line(const std::string& out, const char* want) {
  const std::string got = last_line(out);
  ck_assert_msg(got == want, "last line of stdout is \"%s\", expected \"%s\"; stdout: %s", got.c_str(), want, out.c_str());
}

bool has_line(const std::string& s, const std::string& line) {
  for (const auto& l : lines(s))
    if (l == line) return true;
  return false;
}

using taptr_test::entries;

std::string make_dir(const std::string& dir) {
  ::mkdir(dir.c_str(), 0755);
  return dir;
}

using taptr_test::gt_positions;

torch::Tensor flags(const std::vector<std::vector<int>>& rows) {
  auto t = torch::zeros({static_cast<int64_t>(rows.size()), static_cast<int64_t>(rows[0].size())}, torch::kUInt8);
  for (int64_t n = 0; n < t.size(0); ++n)
    for (int64_t f = 0; f < t.size(1); ++f) t[n][f] = rows[n][f];
  return t;
}

// Queries (t, x, y) at the given frames, at the ground-truth positions there.
torch::Tensor queries_at(const torch::Tensor& tracks, const std::vector<int64_t>& frames) {
  auto q = torch::empty({static_cast<int64_t>(frames.size()), 3}, torch::kFloat32);
  for (int64_t n = 0; n < q.size(0); ++n) {
    q[n][0] = static_cast<float>(frames[n]);
    q[n][1] = tracks[n][frames[n]][0].item<float>();
    q[n][2] = tracks[n][frames[n]][1].item<float>();
  }
  return q;
}

struct Case {
  torch::Tensor queries, gt_tracks, gt_occ, pred_tracks, pred_occ;
};

void write_gt(const std::string& path, const Case& c) {
  const int64_t T = c.gt_tracks.size(1);
  write_safetensors(path, {{"video", torch::zeros({T, 48, 64, 3}, torch::kUInt8)},
                           {"queries", c.queries},
                           {"gt.tracks", c.gt_tracks},
                           {"gt.occluded", c.gt_occ}});
}

void write_pred(const std::string& path, const Case& c) {
  write_safetensors(path, {{"tracks", c.pred_tracks},
                           {"visibility", (1 - c.pred_occ.to(torch::kFloat32)).contiguous()},
                           {"occluded", c.pred_occ}});
}

// 2 points, 5 frames, queries at 0 and 1, predicted exactly.
Case perfect_case() {
  Case c;
  c.gt_tracks = gt_positions(2, 5);
  c.gt_occ = flags({{0, 0, 1, 1, 0}, {1, 0, 0, 0, 0}});
  c.queries = queries_at(c.gt_tracks, {0, 1});
  c.pred_tracks = c.gt_tracks.clone();
  c.pred_occ = c.gt_occ.clone();
  return c;
}

// 1 point, 2 frames, query at 0; frame 1 predicted 1 px off: pts_within and
// jaccard 0 at 1 px (strict), 1 above: AJ = DAVG = 80 %, OA = 100 %.
Case one_px_case() {
  Case c;
  c.gt_tracks = gt_positions(1, 2);
  c.gt_occ = flags({{0, 0}});
  c.queries = queries_at(c.gt_tracks, {0});
  c.pred_tracks = c.gt_tracks.clone();
  c.pred_tracks[0][1][0] += 1.f;
  c.pred_occ = c.gt_occ.clone();
  return c;
}

// 1 point, 4 frames, query at 2, visible. Frame 0: 100 px off, predicted
// occluded; frame 1: 100 px off, predicted visible; frame 3 exact.
// 'first' (frame 3): 100 / 100 / 100. 'strided' (frames 0, 1, 3):
// pts_within 1/3, jaccard 1 / (3 + 1) = 1/4, OA 2/3 -> AJ=25.0 DAVG=33.3 OA=66.7.
Case before_query_case() {
  Case c;
  c.gt_tracks = gt_positions(1, 4);
  c.gt_occ = flags({{0, 0, 0, 0}});
  c.queries = queries_at(c.gt_tracks, {2});
  c.pred_tracks = c.gt_tracks.clone();
  c.pred_tracks[0][0][0] += 100.f;
  c.pred_tracks[0][1][1] -= 100.f;
  c.pred_occ = flags({{1, 0, 0, 0}});
  return c;
}

double number(const Json& j, const std::string& a, const std::string& b) { return j.at(a).at(b).as_number(); }

void expect_near(double got, double want, const char* what) {
  ck_assert_msg(std::fabs(got - want) < 1e-9, "%s: expected %g, got %g", what, want, got);
}

// Expects failure: non-zero exit, exactly one line on stderr containing
// `needle`, nothing on stdout, and nothing in the (empty) JSON directory.
// (--json comes first, so a later --json in `args` overrides it.)
void expect_failure(const std::string& args, const std::string& dir, const char* needle) {
  static int counter = 0;
  const std::string json_dir = make_dir(dir + "/json-" + std::to_string(counter++));
  Run r = run("--json '" + json_dir + "/out.json' " + args, dir);
  ck_assert_msg(r.status != 0, "expected failure for: %s", args.c_str());
  ck_assert_msg(count_lines(r.err) == 1, "expected one line on stderr for %s, got: %s", args.c_str(), r.err.c_str());
  ck_assert_msg(r.err.rfind("taptr-eval: error: ", 0) == 0, "stderr does not start with \"taptr-eval: error: \": %s",
                r.err.c_str());
  ck_assert_msg(r.err.find(needle) != std::string::npos, "stderr lacks \"%s\": %s", needle, r.err.c_str());
  ck_assert_msg(r.out.empty(), "stdout not empty on failure: %s", r.out.c_str());
  ck_assert_msg(entries(json_dir).empty(), "something was written into %s on failure", json_dir.c_str());
}

}  // namespace

TAPTR_TEST(test_help) {
  const std::string dir = taptr_test::scratch_dir("eval-help");
  Run r = run("--help", dir);
  ck_assert_int_eq(r.status, 0);
  ck_assert(r.out.find("--gt") != std::string::npos && r.out.find("--mode") != std::string::npos);
}
END_TEST

TAPTR_TEST(test_perfect_prediction) {
  const std::string dir = taptr_test::scratch_dir("eval-perfect");
  Case c = perfect_case();
  write_gt(dir + "/clip.safetensors", c);
  write_pred(dir + "/pred.safetensors", c);
  const std::string json = dir + "/metrics.json";
  Run r = run("--gt '" + dir + "/clip.safetensors' --pred '" + dir + "/pred.safetensors' --json '" + json + "'", dir);
  ck_assert_msg(r.status == 0, "taptr-eval failed: %s", r.err.c_str());
  expect_last_line(r.out, "AJ=100.0 DAVG=100.0 OA=100.0");
  ck_assert_msg(has_line(r.out, "clip: AJ=100.0 DAVG=100.0 OA=100.0"), "no per-clip line: %s", r.out.c_str());
  Json j = Json::parse(slurp(json));
  ck_assert_str_eq(j.at("mode").as_string().c_str(), "first");
  ck_assert_int_eq(j.at("num_clips").as_int(), 1);
  ck_assert_int_eq(j.at("clips").size(), 1);
  ck_assert_int_eq(j.at("mean").size(), 13);
  for (const auto& kv : j.at("mean").as_object()) {
    ck_assert_msg(kv.second.as_number() == 100.0, "mean %s = %g", kv.first.c_str(), kv.second.as_number());
    ck_assert(j.at("clips").at("clip").at(kv.first).as_number() == 100.0);
  }
  for (const char* k : {"occlusion_accuracy", "pts_within_1", "pts_within_16", "jaccard_1", "jaccard_16",
                        "average_jaccard", "average_pts_within_thresh"})
    ck_assert_msg(j.at("mean").contains(k), "JSON lacks %s", k);
  // The same in strided mode (the point queried at frame 1 is occluded at
  // frame 0 and predicted so).
  Run s = run("--gt '" + dir + "/clip.safetensors' --pred '" + dir + "/pred.safetensors' --mode strided", dir);
  ck_assert_msg(s.status == 0, "strided failed: %s", s.err.c_str());
  expect_last_line(s.out, "AJ=100.0 DAVG=100.0 OA=100.0");
}
END_TEST

TAPTR_TEST(test_directory_mean) {
  const std::string dir = taptr_test::scratch_dir("eval-dirs");
  const std::string gt = make_dir(dir + "/gt"), pred = make_dir(dir + "/pred");
  write_gt(gt + "/a.safetensors", perfect_case());
  write_pred(pred + "/a.safetensors", perfect_case());
  write_gt(gt + "/b.safetensors", one_px_case());
  write_pred(pred + "/b.safetensors", one_px_case());
  std::ofstream(gt + "/README.txt") << "not a clip\n";  // ignored
  const std::string json = dir + "/metrics.json";
  Run r = run("--gt '" + gt + "' --pred '" + pred + "' --json '" + json + "'", dir);
  ck_assert_msg(r.status == 0, "taptr-eval failed: %s", r.err.c_str());
  ck_assert_msg(has_line(r.out, "a: AJ=100.0 DAVG=100.0 OA=100.0"), "line for a: %s", r.out.c_str());
  ck_assert_msg(has_line(r.out, "b: AJ=80.0 DAVG=80.0 OA=100.0"), "line for b: %s", r.out.c_str());
  // Mean of 100 and 80.
  expect_last_line(r.out, "AJ=90.0 DAVG=90.0 OA=100.0");
  Json j = Json::parse(slurp(json));
  ck_assert_int_eq(j.at("num_clips").as_int(), 2);
  expect_near(number(j.at("clips"), "b", "jaccard_1"), 0, "b jaccard_1");
  expect_near(number(j.at("clips"), "b", "pts_within_1"), 0, "b pts_within_1");
  expect_near(number(j.at("clips"), "b", "pts_within_2"), 100, "b pts_within_2");
  expect_near(number(j, "mean", "jaccard_1"), 50, "mean jaccard_1");
  expect_near(number(j, "mean", "jaccard_2"), 100, "mean jaccard_2");
  expect_near(number(j, "mean", "average_jaccard"), 90, "mean AJ");
  expect_near(number(j, "mean", "occlusion_accuracy"), 100, "mean OA");
}
END_TEST

TAPTR_TEST(test_modes) {
  const std::string dir = taptr_test::scratch_dir("eval-modes");
  write_gt(dir + "/gt.safetensors", before_query_case());
  write_pred(dir + "/pred.safetensors", before_query_case());
  const std::string base = "--gt '" + dir + "/gt.safetensors' --pred '" + dir + "/pred.safetensors'";
  Run d = run(base, dir);
  ck_assert_msg(d.status == 0, "%s", d.err.c_str());
  expect_last_line(d.out, "AJ=100.0 DAVG=100.0 OA=100.0");
  Run f = run(base + " --mode first", dir);
  expect_last_line(f.out, "AJ=100.0 DAVG=100.0 OA=100.0");
  Run s = run(base + " --mode strided --json '" + dir + "/s.json'", dir);
  ck_assert_msg(s.status == 0, "%s", s.err.c_str());
  expect_last_line(s.out, "AJ=25.0 DAVG=33.3 OA=66.7");
  Json j = Json::parse(slurp(dir + "/s.json"));
  ck_assert_str_eq(j.at("mode").as_string().c_str(), "strided");
  expect_near(number(j, "mean", "pts_within_4"), 100.0 / 3, "strided pts_within_4");
}
END_TEST

TAPTR_TEST(test_frames_from_query_ranges) {
  // before_query_case in strided mode: frames 0 and 1 (2 and 1 from the
  // query) are 100 px off, frame 3 (1 from the query) exact.
  const std::string dir = taptr_test::scratch_dir("eval-ranges");
  write_gt(dir + "/gt.safetensors", before_query_case());
  write_pred(dir + "/pred.safetensors", before_query_case());
  const std::string base = "--gt '" + dir + "/gt.safetensors' --pred '" + dir + "/pred.safetensors' --mode strided";
  Run r = run(base + " --by-frames-from-query 1,2,5 --json '" + dir + "/r.json'", dir);
  ck_assert_msg(r.status == 0, "%s", r.err.c_str());
  // 1 from the query: frames 1 (off, predicted visible) and 3: pts 1/2, jaccard 1/3, OA 1.
  ck_assert_msg(has_line(r.out, "frames from the query 1-1: AJ=33.3 DAVG=50.0 OA=100.0 (1 clip)"), "%s", r.out.c_str());
  // 2: frame 0, off and predicted occluded: jaccard 0 / 1, OA 0.
  ck_assert_msg(has_line(r.out, "frames from the query 2-4: AJ=0.0 DAVG=0.0 OA=0.0 (1 clip)"), "%s", r.out.c_str());
  ck_assert_msg(has_line(r.out, "frames from the query 5+: AJ=nan DAVG=nan OA=nan (0 clips)"), "%s", r.out.c_str());
  expect_last_line(r.out, "AJ=25.0 DAVG=33.3 OA=66.7");  // unchanged by the ranges
  Json j = Json::parse(slurp(dir + "/r.json"));
  const auto& ranges = j.at("by_frames_from_query").as_array();
  ck_assert_int_eq(ranges.size(), 3);
  ck_assert_int_eq(ranges[1].at("first").as_int(), 2);
  ck_assert_int_eq(ranges[1].at("last").as_int(), 4);
  ck_assert(ranges[2].at("last").is_null());
  ck_assert_int_eq(ranges[0].at("num_clips").as_int(), 1);
  expect_near(ranges[0].at("mean").at("pts_within_4").as_number(), 50, "range 1 pts_within_4");
  ck_assert(ranges[2].at("mean").at("average_jaccard").is_null());
  expect_failure(base + " --by-frames-from-query 3,2", dir, "must increase");
  expect_failure(base + " --by-frames-from-query 0,4", dir, "--by-frames-from-query");
}
END_TEST

TAPTR_TEST(test_error_profile) {
  // one_px_case: frame 1, one frame after the query, is 1 px off.
  const std::string dir = taptr_test::scratch_dir("eval-error-profile");
  write_gt(dir + "/gt.safetensors", one_px_case());
  write_pred(dir + "/pred.safetensors", one_px_case());
  const std::string base = "--gt '" + dir + "/gt.safetensors' --pred '" + dir + "/pred.safetensors'";
  Run r = run(base + " --error-profile 2 --json '" + dir + "/p.json'", dir);
  ck_assert_msg(r.status == 0, "%s", r.err.c_str());
  ck_assert_msg(r.out.find("position error by frames from the query") != std::string::npos, "%s", r.out.c_str());
  ck_assert_msg(r.out.find("error correlation between consecutive frames") != std::string::npos, "%s", r.out.c_str());
  expect_last_line(r.out, "AJ=80.0 DAVG=80.0 OA=100.0");  // unchanged by the profile
  Json j = Json::parse(slurp(dir + "/p.json"));
  const auto& ages = j.at("error_profile").at("by_frames_from_query").as_array();
  ck_assert_int_eq(ages.size(), 2);
  ck_assert_int_eq(ages[0].at("entries").as_int(), 1);
  expect_near(ages[0].at("median_error").as_number(), 1, "median error one frame after the query");
  ck_assert_int_eq(ages[1].at("entries").as_int(), 0);  // the clip has 2 frames
  ck_assert(ages[1].at("median_error").is_null());
  ck_assert(j.at("error_profile").at("lag1_correlation").is_null());  // no pair of frames after the query
  expect_failure(base + " --error-profile 0", dir, "--error-profile");

  // A NaN prediction is lost: the median of one such entry is infinite,
  // printed "inf" and written as null (JSON has no infinity).
  Case lost = one_px_case();
  lost.pred_tracks[0][1][0] = std::nanf("");
  write_pred(dir + "/lost.safetensors", lost);
  Run rl = run("--gt '" + dir + "/gt.safetensors' --pred '" + dir + "/lost.safetensors' --error-profile 1 --json '" +
                   dir + "/l.json'",
               dir);
  ck_assert_msg(rl.status == 0, "%s", rl.err.c_str());
  ck_assert_msg(rl.out.find("     inf") != std::string::npos, "%s", rl.out.c_str());
  Json jl = Json::parse(slurp(dir + "/l.json"));
  const auto& lost_age = jl.at("error_profile").at("by_frames_from_query").as_array()[0];
  ck_assert_int_eq(lost_age.at("entries").as_int(), 1);
  ck_assert(lost_age.at("median_error").is_null());
}
END_TEST

TAPTR_TEST(test_nan_is_reported) {
  // One point, 3 frames, query at 0, GT occluded at both evaluated frames and
  // predicted occluded: pts_within and jaccard are 0/0; OA = 100 %.
  const std::string dir = taptr_test::scratch_dir("eval-nan");
  Case c;
  c.gt_tracks = gt_positions(1, 3);
  c.gt_occ = flags({{0, 1, 1}});
  c.queries = queries_at(c.gt_tracks, {0});
  c.pred_tracks = c.gt_tracks.clone();
  c.pred_occ = c.gt_occ.clone();
  const std::string gt = make_dir(dir + "/gt"), pred = make_dir(dir + "/pred");
  write_gt(gt + "/empty.safetensors", c);
  write_pred(pred + "/empty.safetensors", c);
  write_gt(gt + "/good.safetensors", perfect_case());
  write_pred(pred + "/good.safetensors", perfect_case());
  Run r = run("--gt '" + gt + "' --pred '" + pred + "' --json '" + dir + "/m.json'", dir);
  ck_assert_msg(r.status == 0, "%s", r.err.c_str());
  ck_assert_msg(has_line(r.out, "empty: AJ=nan DAVG=nan OA=100.0"), "%s", r.out.c_str());
  expect_last_line(r.out, "AJ=nan DAVG=nan OA=100.0");
  Json j = Json::parse(slurp(dir + "/m.json"));
  ck_assert(j.at("mean").at("average_jaccard").is_null());
  ck_assert(j.at("mean").at("pts_within_1").is_null());
  ck_assert(j.at("clips").at("empty").at("jaccard_8").is_null());
  expect_near(number(j, "mean", "occlusion_accuracy"), 100, "OA");
  expect_near(number(j.at("clips"), "good", "jaccard_8"), 100, "good jaccard_8");
}
END_TEST

TAPTR_TEST(test_visibility_threshold) {
  // 1 point, 4 frames, query at 1, visible throughout and predicted exactly.
  // Visibility 0.9 / 1 / 0.7 / 0.55; frame 0 is flagged occluded (before the
  // query frame, as taptr-track does whatever the visibility there).
  const std::string dir = taptr_test::scratch_dir("eval-visibility");
  Case c;
  c.gt_tracks = gt_positions(1, 4);
  c.gt_occ = flags({{0, 0, 0, 0}});
  c.queries = queries_at(c.gt_tracks, {1});
  const std::string gt = dir + "/gt.safetensors", pred = dir + "/pred.safetensors";
  write_gt(gt, c);
  const auto vis = torch::tensor({{0.9f, 1.f, 0.7f, 0.55f}});
  const auto occ = flags({{1, 0, 0, 0}});
  write_safetensors(pred, {{"tracks", c.gt_tracks}, {"visibility", vis}, {"occluded", occ}});
  const std::string pair = "--gt '" + gt + "' --pred '" + pred + "'";
  expect_last_line(run(pair, dir).out, "AJ=100.0 DAVG=100.0 OA=100.0");
  expect_last_line(run(pair + " --visibility-threshold 0.5", dir).out, "AJ=100.0 DAVG=100.0 OA=100.0");
  // At 0.6 frame 3 becomes occluded: one hit, one miss.
  Run r = run(pair + " --visibility-threshold 0.6 --json '" + dir + "/m.json'", dir);
  ck_assert_msg(r.status == 0, "%s", r.err.c_str());
  expect_last_line(r.out, "AJ=50.0 DAVG=100.0 OA=50.0");
  expect_near(Json::parse(slurp(dir + "/m.json")).at("visibility_threshold").as_number(), 0.6, "JSON threshold");
  // Strided: frame 0 keeps its flag (occluded, a miss) although 0.9 > 0.6.
  expect_last_line(run(pair + " --visibility-threshold 0.6 --mode strided", dir).out, "AJ=33.3 DAVG=100.0 OA=33.3");
  expect_last_line(run(pair + " --visibility-threshold 0.95 --mode strided", dir).out, "AJ=0.0 DAVG=100.0 OA=0.0");

  expect_failure(pair + " --visibility-threshold 1.5", dir, "expects a number in [0, 1]");
  expect_failure(pair + " --visibility-threshold x", dir, "--visibility-threshold");
  const std::string novis = dir + "/novis.safetensors", nan = dir + "/nan.safetensors", shortv = dir + "/short.safetensors";
  write_safetensors(novis, {{"tracks", c.gt_tracks}, {"occluded", occ}});
  write_safetensors(nan, {{"tracks", c.gt_tracks}, {"visibility", torch::full({1, 4}, NAN)}, {"occluded", occ}});
  write_safetensors(shortv, {{"tracks", c.gt_tracks}, {"visibility", vis.narrow(1, 0, 3).contiguous()}, {"occluded", occ}});
  expect_failure("--gt '" + gt + "' --pred '" + novis + "' --visibility-threshold 0.6", dir, "\"visibility\" is missing");
  expect_failure("--gt '" + gt + "' --pred '" + nan + "' --visibility-threshold 0.6", dir, "NaN");
  expect_failure("--gt '" + gt + "' --pred '" + shortv + "' --visibility-threshold 0.6", dir, "shape");
  // Without the option the visibility tensor is not needed.
  expect_last_line(run("--gt '" + gt + "' --pred '" + novis + "'", dir).out, "AJ=100.0 DAVG=100.0 OA=100.0");
}
END_TEST

TAPTR_TEST(test_bad_inputs) {
  const std::string dir = taptr_test::scratch_dir("eval-bad");
  const Case good = perfect_case();
  const std::string gt = dir + "/gt.safetensors", pred = dir + "/pred.safetensors";
  write_gt(gt, good);
  write_pred(pred, good);
  const std::string pair = "--gt '" + gt + "' --pred '" + pred + "'";
  // The good pair works.
  {
    Run r = run(pair + " --json '" + dir + "/good.json'", dir);
    ck_assert_msg(r.status == 0 && exists(dir + "/good.json"), "good pair failed: %s", r.err.c_str());
  }

  // Options.
  expect_failure(pair + " --mode bogus", dir, "--mode");
  expect_failure(pair + " --frobnicate", dir, "unknown option");
  expect_failure("--gt '" + gt + "'", dir, "--pred is required");
  expect_failure("--pred '" + pred + "'", dir, "--gt is required");
  expect_failure(pair + " --mode", dir, "needs a value");

  // Paths.
  expect_failure("--gt '" + dir + "/none.safetensors' --pred '" + pred + "'", dir, "cannot open");
  expect_failure("--gt '" + gt + "' --pred '" + dir + "/none.safetensors'", dir, "cannot open");
  expect_failure("--gt '" + dir + "' --pred '" + pred + "'", dir, "is a directory");
  expect_failure(pair + " --json '" + dir + "/no/such/dir/out.json'", dir, "cannot write");

  // Missing tensors, wrong dtypes, wrong shapes: one file replaced at a time.
  auto bad_gt = [&](const std::string& name, std::map<std::string, torch::Tensor> t, const char* needle) {
    const std::string p = dir + "/" + name + ".safetensors";
    write_safetensors(p, t);
    expect_failure("--gt '" + p + "' --pred '" + pred + "'", dir, needle);
  };
  auto bad_pred = [&](const std::string& name, std::map<std::string, torch::Tensor> t, const char* needle) {
    const std::string p = dir + "/" + name + ".safetensors";
    write_safetensors(p, t);
    expect_failure("--gt '" + gt + "' --pred '" + p + "'", dir, needle);
  };
  const auto& q = good.queries;
  const auto& tr = good.gt_tracks;
  const auto& oc = good.gt_occ;
  bad_gt("gt-notracks", {{"queries", q}, {"gt.occluded", oc}}, "\"gt.tracks\" is missing");
  bad_gt("gt-noocc", {{"queries", q}, {"gt.tracks", tr}}, "\"gt.occluded\" is missing");
  bad_gt("gt-noqueries", {{"gt.tracks", tr}, {"gt.occluded", oc}}, "\"queries\" is missing");
  bad_gt("gt-int-tracks", {{"queries", q}, {"gt.tracks", tr.to(torch::kInt32)}, {"gt.occluded", oc}}, "float32");
  bad_gt("gt-float-occ", {{"queries", q}, {"gt.tracks", tr}, {"gt.occluded", oc.to(torch::kFloat32)}}, "uint8");
  bad_gt("gt-occ-255", {{"queries", q}, {"gt.tracks", tr}, {"gt.occluded", (oc * 255).contiguous()}}, "0 and 1");
  bad_gt("gt-3-queries", {{"queries", torch::cat({q, q.narrow(0, 0, 1)}).contiguous()}, {"gt.tracks", tr}, {"gt.occluded", oc}},
         "points");
  bad_gt("gt-queries-2col", {{"queries", q.narrow(1, 0, 2).contiguous()}, {"gt.tracks", tr}, {"gt.occluded", oc}}, "[N, 3]");
  bad_gt("gt-occ-short", {{"queries", q}, {"gt.tracks", tr}, {"gt.occluded", oc.narrow(1, 0, 4).contiguous()}},
         "gt.occluded");
  {
    auto late = q.clone();
    late[1][0] = 5.f;  // T = 5
    bad_gt("gt-late-query", {{"queries", late}, {"gt.tracks", tr}, {"gt.occluded", oc}}, "query frame");
  }
  bad_pred("pred-notracks", {{"occluded", good.pred_occ}}, "\"tracks\" is missing");
  bad_pred("pred-noocc", {{"tracks", good.pred_tracks}}, "\"occluded\" is missing");
  bad_pred("pred-short", {{"tracks", good.pred_tracks.narrow(1, 0, 4).contiguous()},
                          {"occluded", good.pred_occ.narrow(1, 0, 4).contiguous()}},
           "shape");
  bad_pred("pred-occ-short", {{"tracks", good.pred_tracks}, {"occluded", good.pred_occ.narrow(1, 0, 4).contiguous()}},
           "shape");
  bad_pred("pred-one-point", {{"tracks", good.pred_tracks.narrow(0, 0, 1).contiguous()},
                              {"occluded", good.pred_occ.narrow(0, 0, 1).contiguous()}},
           "shape");
  bad_pred("pred-f16", {{"tracks", good.pred_tracks.to(torch::kFloat16)}, {"occluded", good.pred_occ}}, "float32");
  bad_pred("pred-float-occ", {{"tracks", good.pred_tracks}, {"occluded", good.pred_occ.to(torch::kFloat32)}}, "uint8");
  {
    std::ofstream(dir + "/junk.safetensors") << "junk";
    expect_failure("--gt '" + gt + "' --pred '" + dir + "/junk.safetensors'", dir, "junk.safetensors");
  }
}
END_TEST

TAPTR_TEST(test_bad_directories) {
  const std::string dir = taptr_test::scratch_dir("eval-bad-dirs");
  const Case good = perfect_case();
  const std::string gt = make_dir(dir + "/gt"), pred = make_dir(dir + "/pred");
  for (const char* n : {"a", "b"}) write_gt(gt + "/" + n + ".safetensors", good);
  for (const char* n : {"a", "c"}) write_pred(pred + "/" + n + ".safetensors", good);
  const std::string dirs = "--gt '" + gt + "' --pred '" + pred + "'";
  expect_failure(dirs, dir, "missing from PRED: b.safetensors");
  expect_failure(dirs, dir, "missing from GT: c.safetensors");
  // PRED a directory, GT a file.
  expect_failure("--gt '" + gt + "/a.safetensors' --pred '" + pred + "'", dir, "is a directory");
  // Empty directories.
  const std::string e1 = make_dir(dir + "/empty1"), e2 = make_dir(dir + "/empty2");
  expect_failure("--gt '" + e1 + "' --pred '" + e2 + "'", dir, "no *.safetensors");
  // Matching names (a, b, c), but one clip is bad: no JSON for the good ones either.
  write_pred(pred + "/b.safetensors", good);
  write_gt(gt + "/c.safetensors", good);
  write_safetensors(pred + "/c.safetensors", {{"tracks", good.pred_tracks}});
  expect_failure(dirs, dir, "\"occluded\" is missing");
  // With c fixed, the three clips evaluate.
  write_pred(pred + "/c.safetensors", good);
  Run r = run(dirs, dir);
  ck_assert_msg(r.status == 0, "%s", r.err.c_str());
  expect_last_line(r.out, "AJ=100.0 DAVG=100.0 OA=100.0");
  ck_assert_int_eq(count_lines(r.out), 5);  // 3 clips, the mean heading, the mean
}
END_TEST

int main() {
  torch::set_num_threads(1);
  return taptr_test::run_cases("taptr-eval", {{"cli", 300, false}});
}
