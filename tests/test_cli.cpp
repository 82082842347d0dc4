// The taptr-track command-line contract: outputs, short clips, resizing,
// and a one-line error with nothing written for every kind of bad input.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>

#include "taptr/io/safetensors.h"
#include "test_common.h"

using namespace taptr;

namespace {

std::string tool() {
  const char* t = std::getenv("TAPTR_TRACK");
  return t ? t : "taptr-track";
}
std::string model_path() { return taptr_test::fixture("tiny-r18.weights.safetensors"); }

using taptr_test::count_lines;
using taptr_test::exists;
using Run = taptr_test::ToolRun;

Run run(const std::string& args, const std::string& dir) { return taptr_test::run_tool(tool(), args, dir); }

// Expects failure: non-zero exit, exactly one line on stderr containing
// `needle`, and no output file.
void expect_failure(const std::string& args, const std::string& out, const std::string& dir, const char* needle) {
  Run r = run(args + " --out '" + out + "'", dir);
  ck_assert_msg(r.status != 0, "expected failure for: %s", args.c_str());
  ck_assert_msg(count_lines(r.err) == 1, "expected one line on stderr, got: %s", r.err.c_str());
  ck_assert_msg(r.err.find(needle) != std::string::npos, "stderr lacks \"%s\": %s", needle, r.err.c_str());
  ck_assert_msg(!exists(out), "output %s was written on failure", out.c_str());
}

std::string write_clip(const std::string& dir, const std::string& name, const std::map<std::string, torch::Tensor>& t) {
  const std::string p = dir + "/" + name;
  write_safetensors(p, t);
  return p;
}

}  // namespace

static void check_clip_a(const std::string& extra) {
  const std::string dir = taptr_test::scratch_dir("cli-clip-a");
  const std::string out = dir + "/out.safetensors";
  Run r = run("--model '" + model_path() + "' --clip '" + taptr_test::fixture("clip-a.safetensors") + "' --out '" + out +
                  "' --threads 2 " + extra,
              dir);
  ck_assert_msg(r.status == 0, "taptr-track failed: %s", r.err.c_str());
  ck_assert_msg(r.err.find("points/s") != std::string::npos, "no summary line: %s", r.err.c_str());
  auto got = read_safetensors(out);
  auto ref = read_safetensors(taptr_test::fixture("clip-a.safetensors"));
  const auto& tracks = got.tensors.at("tracks");
  const auto& vis = got.tensors.at("visibility");
  const auto& occ = got.tensors.at("occluded");
  ck_assert(tracks.scalar_type() == torch::kFloat32 && vis.scalar_type() == torch::kFloat32 &&
            occ.scalar_type() == torch::kUInt8);
  ck_assert(tracks.sizes() == ref.tensors.at("ref.tracks").sizes());
  auto q = ref.tensors.at("queries").select(1, 0).to(torch::kLong);
  auto counted = torch::arange(tracks.size(1)).unsqueeze(0) >= q.unsqueeze(1);
  auto terr = ((tracks - ref.tensors.at("ref.tracks")).abs().amax(-1) * counted).max().item<double>();
  auto verr = ((vis - ref.tensors.at("ref.visibility")).abs() * counted).max().item<double>();
  ck_assert_msg(terr <= 1e-2, "tracks differ from the reference by %g px", terr);
  ck_assert_msg(verr <= 1e-3, "visibility differs from the reference by %g", verr);
  auto ref_occ = ref.tensors.at("ref.occluded");
  ck_assert_msg(torch::equal(torch::where(counted, occ, ref_occ), ref_occ), "occlusion flags differ");
  // Frames before the query frame are marked occluded.
  ck_assert(torch::all(torch::where(counted, torch::ones_like(occ), occ) == 1).item<bool>());
}

TAPTR_TEST(test_clip_a_matches_reference) {
  check_clip_a("--no-refine");  // the online tracker with the clip's length known, plain TAPTR
  check_clip_a("--offline");    // the reference path: the model alone, without any flag
}
END_TEST

TAPTR_TEST(test_short_clip_is_padded_with_last_frame) {
  const std::string dir = taptr_test::scratch_dir("cli-short");
  auto ref = read_safetensors(taptr_test::fixture("clip-a.safetensors"));
  auto video = ref.tensors.at("video").narrow(0, 0, 5).contiguous();
  auto queries = torch::tensor({{0.f, 20.f, 30.f}, {1.f, 64.f, 64.f}, {4.f, 100.f, 10.f}});
  auto padded = torch::cat({video, video.narrow(0, 4, 1).expand({3, -1, -1, -1})}, 0).contiguous();
  const std::string short_clip = write_clip(dir, "short.safetensors", {{"video", video}, {"queries", queries}});
  const std::string long_clip = write_clip(dir, "padded.safetensors", {{"video", padded}, {"queries", queries}});
  Run a = run("--model '" + model_path() + "' --clip '" + short_clip + "' --out '" + dir + "/a.safetensors'", dir);
  ck_assert_msg(a.status == 0, "short clip failed: %s", a.err.c_str());
  Run b = run("--model '" + model_path() + "' --clip '" + long_clip + "' --out '" + dir + "/b.safetensors'", dir);
  ck_assert_msg(b.status == 0, "padded clip failed: %s", b.err.c_str());
  auto ta = read_safetensors(dir + "/a.safetensors").tensors.at("tracks");
  auto tb = read_safetensors(dir + "/b.safetensors").tensors.at("tracks");
  ck_assert_int_eq(ta.size(1), 5);
  ck_assert_msg(torch::allclose(ta, tb.narrow(1, 0, 5), 0, 1e-4), "short clip differs from the explicitly padded one");
}
END_TEST

TAPTR_TEST(test_resized_clip_maps_coordinates_both_ways) {
  // clip-b is 64x64, the model input 128x128: frames are resized, and at its
  // query frame a point must come back where it was asked for.
  const std::string dir = taptr_test::scratch_dir("cli-resize");
  auto clip = read_safetensors(taptr_test::fixture("clip-b.safetensors"));
  auto queries = torch::tensor({{0.f, 10.f, 20.f}, {3.f, 40.5f, 12.25f}, {10.f, 31.f, 60.f}});
  const std::string path = write_clip(dir, "clip.safetensors", {{"video", clip.tensors.at("video")}, {"queries", queries}});
  Run r = run("--model '" + model_path() + "' --clip '" + path + "' --out '" + dir + "/out.safetensors'", dir);
  ck_assert_msg(r.status == 0, "failed: %s", r.err.c_str());
  auto tracks = read_safetensors(dir + "/out.safetensors").tensors.at("tracks");
  ck_assert_int_eq(tracks.size(0), 3);
  ck_assert_int_eq(tracks.size(1), 50);
  for (int n = 0; n < 3; ++n) {
    int64_t t = static_cast<int64_t>(queries[n][0].item<float>());
    auto err = (tracks[n][t] - queries[n].narrow(0, 1, 2)).abs().max().item<double>();
    ck_assert_msg(err < 1e-3, "query %d comes back %g px away at its query frame", n, err);
  }
  ck_assert(torch::isfinite(tracks).all().item<bool>());
}
END_TEST

TAPTR_TEST(test_bidirectional) {
  // Frames from the query frame on: the forward run; frames before it: the
  // run over the reversed clip, flipped back.
  const std::string dir = taptr_test::scratch_dir("cli-bidirectional");
  auto clip = read_safetensors(taptr_test::fixture("clip-a.safetensors"));
  auto video = clip.tensors.at("video");
  auto queries = clip.tensors.at("queries");
  const int64_t T = video.size(0);
  auto rq = queries.clone();
  rq.select(1, 0).copy_((T - 1) - rq.select(1, 0));
  const std::string fwd_clip = taptr_test::fixture("clip-a.safetensors");
  const std::string rev_clip = write_clip(dir, "reversed.safetensors", {{"video", video.flip({0}).contiguous()}, {"queries", rq}});
  const std::string m = "--model '" + model_path() + "' ";
  ck_assert_int_eq(run(m + "--clip '" + fwd_clip + "' --out '" + dir + "/bi.safetensors' --bidirectional", dir).status, 0);
  ck_assert_int_eq(run(m + "--clip '" + fwd_clip + "' --out '" + dir + "/fwd.safetensors'", dir).status, 0);
  ck_assert_int_eq(run(m + "--clip '" + rev_clip + "' --out '" + dir + "/bwd.safetensors'", dir).status, 0);
  auto bi = read_safetensors(dir + "/bi.safetensors").tensors;
  auto fwd = read_safetensors(dir + "/fwd.safetensors").tensors;
  auto bwd = read_safetensors(dir + "/bwd.safetensors").tensors;
  auto before = torch::arange(T).unsqueeze(0) < queries.select(1, 0).to(torch::kLong).unsqueeze(1);
  auto want = torch::where(before.unsqueeze(-1), bwd.at("tracks").flip({1}), fwd.at("tracks"));
  ck_assert_msg(torch::allclose(bi.at("tracks"), want, 0, 1e-4), "bidirectional tracks are not the fused runs");
  auto want_occ = (torch::where(before, bwd.at("visibility").flip({1}), fwd.at("visibility")) <= 0.5).to(torch::kUInt8);
  ck_assert(torch::equal(bi.at("occluded"), want_occ));
  expect_failure(m + "--clip '" + fwd_clip + "' --offline --bidirectional", dir + "/x.safetensors", dir, "cannot be combined");
}
END_TEST

// The refinement is the default, with 256 support points: no flag and
// --refine give the same tracks, --no-refine the plain TAPTR output; without
// the support points the same occlusion flags and, the alignment alone
// (--no-recovery --no-hold --no-late-motion --no-reacquisition
// --no-visibility-check --no-correction-feedback), positions moved by at most the refinement's limit
// (5 px of the model input, which is clip-a's 128x128); with them the
// model's output changes, visibilities included; recorded in the metadata;
// not with the reference path, which is the model alone without any flag.
TAPTR_TEST(test_refine) {
  const std::string dir = taptr_test::scratch_dir("cli-refine");
  const std::string m = "--model '" + model_path() + "' --clip '" + taptr_test::fixture("clip-a.safetensors") + "' ";
  Run p = run(m + "--out '" + dir + "/plain.safetensors' --no-refine", dir);
  ck_assert_msg(p.status == 0, "--no-refine failed: %s", p.err.c_str());
  Run d = run(m + "--out '" + dir + "/default.safetensors'", dir);
  ck_assert_msg(d.status == 0, "no flag failed: %s", d.err.c_str());
  Run r = run(m + "--out '" + dir + "/refined.safetensors' --refine", dir);
  ck_assert_msg(r.status == 0, "--refine failed: %s", r.err.c_str());
  Run a = run(m + "--out '" + dir + "/aligned.safetensors' --no-recovery --no-hold --no-late-motion --no-reacquisition --no-visibility-check "
                  "--no-correction-feedback --support-points 0", dir);
  ck_assert_msg(a.status == 0, "--no-recovery --no-hold failed: %s", a.err.c_str());
  auto plain = read_safetensors(dir + "/plain.safetensors");
  auto by_default = read_safetensors(dir + "/default.safetensors");
  auto refined = read_safetensors(dir + "/refined.safetensors");
  auto aligned = read_safetensors(dir + "/aligned.safetensors");
  ck_assert(refined.metadata.at("taptr.subpixel_refinement_recovery") == "1");
  ck_assert(refined.metadata.at("taptr.subpixel_refinement_still_hold") == "1");
  ck_assert(aligned.metadata.at("taptr.subpixel_refinement_recovery") == "0");
  ck_assert(aligned.metadata.at("taptr.subpixel_refinement_still_hold") == "0");
  ck_assert(refined.metadata.at("taptr.late_query_motion") == "1");
  ck_assert(aligned.metadata.at("taptr.late_query_motion") == "0");
  ck_assert(refined.metadata.at("taptr.visibility_check") == "1");
  ck_assert(aligned.metadata.at("taptr.visibility_check") == "0");
  ck_assert(refined.metadata.at("taptr.reacquisition") == "1");
  ck_assert(aligned.metadata.at("taptr.reacquisition") == "0");
  ck_assert(refined.metadata.at("taptr.correction_feedback") == "1");
  ck_assert(aligned.metadata.at("taptr.correction_feedback") == "0");
  ck_assert(torch::equal(plain.tensors.at("occluded"), aligned.tensors.at("occluded")));
  ck_assert_msg(torch::equal(by_default.tensors.at("tracks"), refined.tensors.at("tracks")),
                "the default differs from --refine");
  ck_assert_msg(!torch::equal(by_default.tensors.at("tracks"), plain.tensors.at("tracks")),
                "the default is the plain output: the refinement is not on by default");
  Run s = run(m + "--out '" + dir + "/unsupported.safetensors' --support-points 0 --no-visibility-check", dir);
  ck_assert_msg(s.status == 0, "--support-points 0 failed: %s", s.err.c_str());
  auto unsupported = read_safetensors(dir + "/unsupported.safetensors");
  ck_assert(torch::equal(plain.tensors.at("occluded"), unsupported.tensors.at("occluded")));
  ck_assert(torch::equal(plain.tensors.at("visibility"), unsupported.tensors.at("visibility")));
  ck_assert_msg(!torch::equal(plain.tensors.at("visibility"), refined.tensors.at("visibility")),
                "the support points change no visibility");
  ck_assert(refined.metadata.at("taptr.support_points") == "256");
  ck_assert(unsupported.metadata.at("taptr.support_points") == "0");
  // Without the late queries' neighbour motion: the points queried at frame 0
  // and every frame up to a point's query are as with it, visibilities too.
  Run l = run(m + "--out '" + dir + "/no-late.safetensors' --no-late-motion", dir);
  ck_assert_msg(l.status == 0, "--no-late-motion failed: %s", l.err.c_str());
  auto no_late = read_safetensors(dir + "/no-late.safetensors");
  {
    const auto q = read_safetensors(taptr_test::fixture("clip-a.safetensors")).tensors.at("queries");
    const int64_t T = refined.tensors.at("tracks").size(1);
    const auto upto = torch::arange(T).unsqueeze(0) <= q.select(1, 0).to(torch::kLong).unsqueeze(1);  // [N, T]
    const auto first = (q.select(1, 0) == 0).unsqueeze(1).expand_as(upto);
    const auto same = (no_late.tensors.at("tracks") == refined.tensors.at("tracks")).all(-1);
    ck_assert_msg(same.masked_select(upto | first).all().item<bool>(),
                  "the late-query motion changed a frame-0 point or a frame before a query");
    const auto same_visibility = no_late.tensors.at("visibility") == refined.tensors.at("visibility");
    ck_assert_msg(same_visibility.masked_select(upto | first).all().item<bool>(),
                  "the late-query motion changed a visibility of a frame-0 point or a frame before a query");
    ck_assert_msg(!same.all().item<bool>(), "the late-query motion is not on by default");
  }
  // Without the visibility check: the same positions; visibilities only
  // mirrored about 0.5 where they differ.
  Run v = run(m + "--out '" + dir + "/no-check.safetensors' --no-visibility-check", dir);
  ck_assert_msg(v.status == 0, "--no-visibility-check failed: %s", v.err.c_str());
  auto no_check = read_safetensors(dir + "/no-check.safetensors");
  ck_assert(no_check.metadata.at("taptr.visibility_check") == "0");
  ck_assert(torch::equal(no_check.tensors.at("tracks"), refined.tensors.at("tracks")));
  {
    const auto a0 = no_check.tensors.at("visibility"), a1 = refined.tensors.at("visibility");
    const auto changed = a0 != a1;
    ck_assert_msg(changed.any().item<bool>(), "the visibility check is not on by default (or changes nothing on clip-a)");
    ck_assert_msg(((a0 + a1 - 1).abs() < 1e-6).masked_select(changed).all().item<bool>(),
                  "a changed visibility is not the mirror of the model's");
  }
  const auto moved = (plain.tensors.at("tracks") - aligned.tensors.at("tracks")).abs().max().item<double>();
  ck_assert_msg(std::isfinite(moved) && moved <= 5.0 + 1e-3, "refinement moved a point by %g px", moved);
  ck_assert(refined.metadata.count("taptr.subpixel_refinement") == 1);
  ck_assert(by_default.metadata.count("taptr.subpixel_refinement") == 1);
  ck_assert(plain.metadata.count("taptr.subpixel_refinement") == 0);
  // --offline without a flag: the model alone (check_clip_a compares it with
  // the reference), and nothing recorded.
  Run o = run(m + "--out '" + dir + "/offline.safetensors' --offline", dir);
  ck_assert_msg(o.status == 0, "--offline failed: %s", o.err.c_str());
  auto offline = read_safetensors(dir + "/offline.safetensors");
  ck_assert(offline.metadata.count("taptr.subpixel_refinement") == 0);
  ck_assert_msg(torch::allclose(offline.tensors.at("tracks"), plain.tensors.at("tracks"), 0, 1e-2),
                "--offline differs from --no-refine");
  expect_failure(m + "--refine --offline", dir + "/x.safetensors", dir, "--refine applies to the online tracker");
  expect_failure(m + "--offline --refine-at input", dir + "/x.safetensors", dir, "not --offline");
  expect_failure(m + "--no-refine --refine-at frame", dir + "/x.safetensors", dir, "--refine-at applies to the refinement");
  expect_failure(m + "--refine --no-refine", dir + "/x.safetensors", dir, "cannot be combined");
  expect_failure(m + "--no-refine --no-hold", dir + "/x.safetensors", dir, "--no-refine and --offline leave out");
  expect_failure(m + "--offline --no-recovery", dir + "/x.safetensors", dir, "--no-refine and --offline leave out");
  expect_failure(m + "--no-refine --support-points 16", dir + "/x.safetensors", dir, "--no-refine and --offline leave out");
  expect_failure(m + "--offline --no-late-motion", dir + "/x.safetensors", dir, "--no-refine and --offline leave out");
  expect_failure(m + "--no-refine --no-visibility-check", dir + "/x.safetensors", dir, "--no-refine and --offline leave out");
  expect_failure(m + "--offline --no-reacquisition", dir + "/x.safetensors", dir, "--no-refine and --offline leave out");
  expect_failure(m + "--no-refine --no-correction-feedback", dir + "/x.safetensors", dir, "--no-refine and --offline leave out");
  expect_failure(m + "--support-points 5000", dir + "/x.safetensors", dir, "--support-points");
  expect_failure(m + "--refine --refine-at model", dir + "/x.safetensors", dir, "expected frame or input");
  expect_failure(m + "--refine-at model", dir + "/x.safetensors", dir, "expected frame or input");

  // Frames twice the model input: a second alignment at the frame's size
  // (the default), within the same limit from the model's position, now of
  // 10 frame pixels; --refine-at input leaves it out.
  const std::string half = m + "--input-size 64x64 --out '" + dir;
  ck_assert_int_eq(run(half + "/plain64.safetensors' --no-refine", dir).status, 0);
  ck_assert_int_eq(run(half + "/frame64.safetensors' --no-recovery --no-hold --no-late-motion --no-reacquisition --no-visibility-check --support-points 0", dir).status, 0);
  ck_assert_int_eq(
      run(half + "/input64.safetensors' --refine-at input --no-recovery --no-hold --no-late-motion --no-reacquisition --no-visibility-check --support-points 0", dir).status,
      0);
  auto plain64 = read_safetensors(dir + "/plain64.safetensors");
  auto frame64 = read_safetensors(dir + "/frame64.safetensors");
  auto input64 = read_safetensors(dir + "/input64.safetensors");
  ck_assert(torch::equal(plain64.tensors.at("occluded"), frame64.tensors.at("occluded")));
  ck_assert(torch::equal(plain64.tensors.at("occluded"), input64.tensors.at("occluded")));
  ck_assert_msg(!torch::equal(frame64.tensors.at("tracks"), input64.tensors.at("tracks")),
                "the alignment at the frame's size moved no point");
  const auto far = (plain64.tensors.at("tracks") - frame64.tensors.at("tracks")).norm(2, -1).max().item<double>();
  ck_assert_msg(std::isfinite(far) && far <= 10.0 + 1e-3, "refinement at the frame's size moved a point by %g px", far);
  ck_assert_str_eq(frame64.metadata.at("taptr.subpixel_refinement_at").c_str(), "frame");
  ck_assert_str_eq(input64.metadata.at("taptr.subpixel_refinement_at").c_str(), "input");
}
END_TEST

TAPTR_TEST(test_help) {
  const std::string dir = taptr_test::scratch_dir("cli-help");
  Run r = run("--help", dir);
  ck_assert_int_eq(r.status, 0);
  ck_assert_msg(r.out.find("--no-refine") != std::string::npos, "--help does not list --no-refine");
}
END_TEST

TAPTR_TEST(test_bad_arguments) {
  const std::string dir = taptr_test::scratch_dir("cli-args");
  const std::string out = dir + "/out.safetensors";
  const std::string m = "--model '" + model_path() + "'";
  const std::string c = "--clip '" + taptr_test::fixture("clip-a.safetensors") + "'";
  // Without --model the default model is used: TAPTR_DEFAULT_MODEL names it.
  setenv("TAPTR_DEFAULT_MODEL", (dir + "/no-such-model.safetensors").c_str(), 1);
  expect_failure(c, out, dir, "TAPTR_DEFAULT_MODEL");
  setenv("TAPTR_DEFAULT_MODEL", model_path().c_str(), 1);
  Run d = run(c + " --out '" + out + "'", dir);
  ck_assert_msg(d.status == 0, "default model run failed: %s", d.err.c_str());
  ck_assert(taptr_test::exists(out));
  std::remove(out.c_str());
  unsetenv("TAPTR_DEFAULT_MODEL");
  expect_failure(m, out, dir, "--clip is required");
  expect_failure(m + " " + c + " --frobnicate", out, dir, "unknown option");
  expect_failure(m + " " + c + " --threads zero", out, dir, "--threads");
  expect_failure(m + " " + c + " --threads -3", out, dir, "--threads");
  expect_failure(m + " " + c + " --device tpu", out, dir, "device");
  expect_failure(m + " " + c + " --device cuda:x", out, dir, "cuda");
  expect_failure(m + " " + c + " --input-size 12by7", out, dir, "--input-size");
  expect_failure(m + " " + c + " --input-size 8x8", out, dir, "--input-size");
}
END_TEST

TAPTR_TEST(test_bad_model_files) {
  const std::string dir = taptr_test::scratch_dir("cli-model");
  const std::string out = dir + "/out.safetensors";
  const std::string c = " --clip '" + taptr_test::fixture("clip-a.safetensors") + "'";
  expect_failure("--model '" + dir + "/none.safetensors'" + c, out, dir, "cannot open");
  expect_failure("--model '" + taptr_test::fixture("clip-a.safetensors") + "'" + c, out, dir, "taptr.config");
  // A truncated model file.
  {
    std::ifstream in(model_path(), std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::ofstream o(dir + "/truncated.safetensors", std::ios::binary);
    o.write(bytes.data(), static_cast<std::streamsize>(bytes.size() / 2));
  }
  expect_failure("--model '" + dir + "/truncated.safetensors'" + c, out, dir, "truncated");
}
END_TEST

TAPTR_TEST(test_bad_clips) {
  const std::string dir = taptr_test::scratch_dir("cli-clips");
  const std::string out = dir + "/out.safetensors";
  const std::string m = "--model '" + model_path() + "' --clip ";
  auto video = torch::zeros({9, 32, 40, 3}, torch::kUInt8);
  auto good_q = torch::tensor({{0.f, 1.f, 2.f}});
  auto nan = std::numeric_limits<float>::quiet_NaN();
  struct Case {
    const char* name;
    std::map<std::string, torch::Tensor> tensors;
    const char* needle;
  };
  std::vector<Case> cases = {
      {"novideo", {{"queries", good_q}}, "\"video\" is missing"},
      {"noqueries", {{"video", video}}, "\"queries\" is missing"},
      {"float-video", {{"video", video.to(torch::kFloat32)}, {"queries", good_q}}, "uint8"},
      {"gray-video", {{"video", torch::zeros({9, 32, 40}, torch::kUInt8)}, {"queries", good_q}}, "uint8 [T, H, W, 3]"},
      {"queries-2col", {{"video", video}, {"queries", torch::zeros({2, 2})}}, "[N, 3]"},
      {"no-points", {{"video", video}, {"queries", torch::zeros({0, 3})}}, "no points"},
      {"nan", {{"video", video}, {"queries", torch::tensor({{0.f, nan, 2.f}})}}, "finite"},
      {"frame-frac", {{"video", video}, {"queries", torch::tensor({{0.5f, 1.f, 2.f}})}}, "integer"},
      {"frame-late", {{"video", video}, {"queries", torch::tensor({{9.f, 1.f, 2.f}})}}, "query frame"},
      {"x-outside", {{"video", video}, {"queries", torch::tensor({{0.f, 1.f, 2.f}, {0.f, 39.5f, 2.f}})}}, "query 1"},
      {"y-negative", {{"video", video}, {"queries", torch::tensor({{0.f, 1.f, -0.1f}})}}, "outside"},
  };
  for (const auto& cs : cases) {
    const std::string p = write_clip(dir, std::string(cs.name) + ".safetensors", cs.tensors);
    expect_failure(m + "'" + p + "'", out, dir, cs.needle);
  }
  expect_failure(m + "'" + dir + "/missing.safetensors'", out, dir, "cannot open");
  // Output into a directory that does not exist.
  const std::string good = write_clip(dir, "good.safetensors", {{"video", video}, {"queries", good_q}});
  expect_failure(m + "'" + good + "'", dir + "/no/such/dir/out.safetensors", dir, "cannot write");
}
END_TEST

int main() {
  torch::set_num_threads(1);
  return taptr_test::run_cases("taptr-track", {{"cli", 600, false}});
}
