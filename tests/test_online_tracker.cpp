// The online tracker: equality with the offline path (and so with the
// official fixtures), end-of-stream handling, emit modes and their latency,
// live point edits, bad inputs, and bounded memory.
#include <cmath>
#include <fstream>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "taptr/io/json.h"
#include "taptr/io/model_file.h"
#include "taptr/io/safetensors.h"
#include "taptr/runtime/cpu_kernels.h"
#include "taptr/runtime/error.h"
#include "taptr/runtime/threads.h"
#include "taptr/tracking/frame_preprocessing.h"
#include "taptr/tracking/offline_tracker.h"
#include "taptr/tracking/online_tracker.h"
#include "taptr/tracking/thread_count_tuner.h"
#include "test_common.h"

using namespace taptr;

namespace {

TaptrModel& fixture_model() {
  static TaptrModel model = load_model_file(taptr_test::fixture("tiny-r18.weights.safetensors"));
  return model;
}

struct Streamed {
  torch::Tensor tracks;      // [N, T, 2] pixels
  torch::Tensor visibility;  // [N, T]
  torch::Tensor status;      // [N, T] uint8 (255 = not reported)
  int64_t max_latency = 0;   // frames pushed after a frame before it came back
};

// Pushes a clip frame by frame, adding each query just before its query
// frame is pushed (at start when add_all_at_start).
Streamed stream_clip(TaptrModel& model, const torch::Tensor& video, const torch::Tensor& queries, OnlineOptions opts,
                     bool add_all_at_start = false) {
  const int64_t T = video.size(0), H = video.size(1), W = video.size(2), N = queries.size(0);
  OnlineTracker tracker(model, opts);
  std::map<int64_t, int64_t> row_of_id;
  Streamed s;
  s.tracks = torch::full({N, T, 2}, NAN);
  s.visibility = torch::full({N, T}, NAN);
  s.status = torch::full({N, T}, 255, torch::kUInt8);
  std::vector<bool> seen(T, false);
  int64_t expected_next = 0;
  auto collect = [&](const std::vector<FrameResult>& rs, int64_t pushed) {
    for (const auto& r : rs) {
      ck_assert_msg(r.index == expected_next, "frame %lld came back, expected %lld", (long long)r.index, (long long)expected_next);
      ++expected_next;
      s.max_latency = std::max(s.max_latency, pushed - 1 - r.index);
      ck_assert_int_eq(r.timestamp, r.index * 40);
      ck_assert_int_eq(r.width, W);
      for (const auto& p : r.points) {
        const int64_t n = row_of_id.at(p.id);
        s.tracks[n][r.index][0] = p.x;
        s.tracks[n][r.index][1] = p.y;
        s.visibility[n][r.index] = p.visibility;
        s.status[n][r.index] = static_cast<uint8_t>(p.status);
      }
    }
  };
  auto add = [&](int64_t n) {
    const int64_t t = static_cast<int64_t>(queries[n][0].item<float>());
    row_of_id[tracker.add_point(t, queries[n][1].item<double>(), queries[n][2].item<double>(), W, H)] = n;
  };
  if (add_all_at_start)
    for (int64_t n = 0; n < N; ++n) add(n);
  for (int64_t t = 0; t < T; ++t) {
    if (!add_all_at_start)
      for (int64_t n = 0; n < N; ++n)
        if (static_cast<int64_t>(queries[n][0].item<float>()) == t) add(n);
    collect(tracker.push(video[t], t * 40), t + 1);
  }
  collect(tracker.finish(), T);
  ck_assert_msg(expected_next == T, "%lld of %lld frames came back", (long long)expected_next, (long long)T);
  return s;
}

// Max error over frames at or after each point's query frame.
double max_err(const torch::Tensor& a, const torch::Tensor& b, const torch::Tensor& queries) {
  const int64_t T = a.size(1);
  auto counted = torch::arange(T).unsqueeze(0) >= queries.select(1, 0).to(torch::kLong).unsqueeze(1);
  auto d = (a.to(torch::kFloat64) - b.to(torch::kFloat64)).abs();
  if (d.dim() == 3) d = std::get<0>(d.max(-1));
  d = torch::where(counted, d, torch::zeros_like(d));
  ck_assert_msg(!torch::isnan(d).any().item<bool>(), "some counted frames were not reported");
  return d.max().item<double>();
}

void check_against_fixture(const std::string& file, bool swap_hw, bool add_all_at_start) {
  SafetensorsFile f = read_safetensors(taptr_test::fixture(file));
  const auto& video = f.tensors.at("video");
  const auto& queries = f.tensors.at("queries");
  OnlineOptions opts;
  opts.stream_length = video.size(0);
  opts.official_hw_swap = swap_hw;
  opts.input_height = video.size(1);
  opts.input_width = video.size(2);
  Streamed s = stream_clip(fixture_model(), video, queries, opts, add_all_at_start);
  const double te = max_err(s.tracks, f.tensors.at("ref.tracks"), queries);
  const double ve = max_err(s.visibility, f.tensors.at("ref.visibility"), queries);
  std::fprintf(stderr, "%s (points added %s): tracks %.3g px, visibility %.3g, max latency %lld\n", file.c_str(),
               add_all_at_start ? "at start" : "at their query frames", te, ve, (long long)s.max_latency);
  ck_assert_msg(te <= 1e-2, "%s: tracks differ from the official ones by %g px", file.c_str(), te);
  ck_assert_msg(ve <= 1e-3, "%s: visibility differs from the official one by %g", file.c_str(), ve);
  ck_assert_msg(s.max_latency <= 7, "%s: a frame waited %lld frames", file.c_str(), (long long)s.max_latency);
  // Status: tracking from the query frame on; before it, not started (or
  // not reported at all: a point joins once its query frame is pushed).
  auto qf = queries.select(1, 0).to(torch::kLong).unsqueeze(1);
  auto from_query = torch::arange(video.size(0)).unsqueeze(0) >= qf;
  auto tracking = s.status == static_cast<uint8_t>(PointStatus::Tracking);
  auto before_ok = (s.status == static_cast<uint8_t>(PointStatus::NotStarted)) | (s.status == 255);
  ck_assert_msg(torch::equal(tracking, from_query), "%s: points not reported as tracking from their query frame", file.c_str());
  ck_assert_msg(torch::where(from_query, torch::ones_like(before_ok), before_ok).all().item<bool>(),
                "%s: a point is reported as tracking before its query frame", file.c_str());
}

// Offline tracks of a clip padded by repeating its last frame up to `length`.
std::pair<torch::Tensor, torch::Tensor> offline_padded(const torch::Tensor& video, const torch::Tensor& queries, int64_t length) {
  const int64_t T = video.size(0);
  auto padded = video;
  if (length > T) padded = torch::cat({video, video.narrow(0, T - 1, 1).expand({length - T, -1, -1, -1})}, 0);
  ClipOptions o;
  o.input_height = o.input_width = -1;
  ClipTracks c = track_clip(fixture_model(), padded.contiguous(), queries, o);
  return {c.tracks.narrow(1, 0, T), c.visibility.narrow(1, 0, T)};
}

}  // namespace

TAPTR_TEST(test_fixtures_final_mode) {
  check_against_fixture("clip-a.safetensors", false, false);
  check_against_fixture("clip-b.safetensors", false, false);
  check_against_fixture("clip-c-nonsquare-fixed.safetensors", false, false);
  check_against_fixture("clip-c-nonsquare-official-quirk.safetensors", true, false);
  check_against_fixture("clip-d.safetensors", false, false);
}
END_TEST

TAPTR_TEST(test_points_given_at_start) {
  // Future query frames given before the first frame: the same result.
  check_against_fixture("clip-d.safetensors", false, true);
  check_against_fixture("clip-a.safetensors", false, true);
}
END_TEST

TAPTR_TEST(test_unknown_length_finish) {
  // Without a known length, the last frames are decoded in a window padded
  // with the last frame: equal to the offline path on the padded clip.
  SafetensorsFile f = read_safetensors(taptr_test::fixture("clip-a.safetensors"));
  const auto& video = f.tensors.at("video");
  const auto& all_queries = f.tensors.at("queries");
  for (int64_t n : {0, 1, 5, 8, 13}) {
    OnlineOptions opts;
    opts.input_height = opts.input_width = 128;
    opts.content_padding_gap = 1;  // the official rule for a padded clip this short
    if (n == 0) {
      OnlineTracker tracker(fixture_model(), opts);
      ck_assert(tracker.finish().empty());
      continue;
    }
    auto clip = video.narrow(0, 0, n).contiguous();
    auto keep = (all_queries.select(1, 0) < n).nonzero().squeeze(1);
    auto queries = all_queries.index_select(0, keep);
    // Padded length: one window for short clips, else up to the next window end.
    int64_t padded = 8;
    if (n >= 8) {
      const int64_t next_head = 4 * ((n - 8) / 4 + 1);
      const int64_t last_tail = 4 * ((n - 8) / 4) + 7;
      padded = last_tail == n - 1 ? n : next_head + 8;
    }
    Streamed s = stream_clip(fixture_model(), clip, queries, opts);
    auto ref = offline_padded(clip, queries, padded);
    const double te = max_err(s.tracks, ref.first, queries);
    const double ve = max_err(s.visibility, ref.second, queries);
    std::fprintf(stderr, "finish after %lld frames (padded to %lld): tracks %.3g px, visibility %.3g\n", (long long)n,
                 (long long)padded, te, ve);
    ck_assert_msg(te <= 1e-3 && ve <= 1e-4, "finish after %lld frames differs from the padded offline clip (%g px, %g)",
                  (long long)n, te, ve);
  }
}
END_TEST

TAPTR_TEST(test_low_latency_mode) {
  SafetensorsFile f = read_safetensors(taptr_test::fixture("clip-b.safetensors"));
  const auto& video = f.tensors.at("video");
  const auto& queries = f.tensors.at("queries");
  OnlineOptions opts;
  opts.mode = EmitMode::LowLatency;
  opts.input_height = opts.input_width = 64;
  OnlineTracker probe(fixture_model(), opts);
  ck_assert_int_eq(probe.latency_frames(), 3);
  Streamed s = stream_clip(fixture_model(), video, queries, opts);
  ck_assert_msg(s.max_latency <= 3, "a frame waited %lld frames in low-latency mode", (long long)s.max_latency);
  auto counted = torch::arange(video.size(0)).unsqueeze(0) >= queries.select(1, 0).to(torch::kLong).unsqueeze(1);
  ck_assert(torch::isfinite(s.tracks.select(-1, 0)).masked_select(counted).all().item<bool>());
  // At its query frame a point is where it was asked for.
  for (int64_t n = 0; n < queries.size(0); ++n) {
    const int64_t t = static_cast<int64_t>(queries[n][0].item<float>());
    auto err = (s.tracks[n][t] - queries[n].narrow(0, 1, 2)).abs().max().item<double>();
    ck_assert_msg(err < 0.1, "query %lld moved by %g px at its query frame", (long long)n, err);
  }
  // Final mode on the same stream reports latency 7.
  OnlineOptions fopts = opts;
  fopts.mode = EmitMode::Final;
  OnlineTracker final_tracker(fixture_model(), fopts);
  ck_assert_int_eq(final_tracker.latency_frames(), 7);
}
END_TEST

TAPTR_TEST(test_point_edits) {
  SafetensorsFile f = read_safetensors(taptr_test::fixture("clip-b.safetensors"));
  const auto& video = f.tensors.at("video");
  OnlineOptions opts;
  opts.input_height = opts.input_width = 64;
  OnlineTracker tracker(fixture_model(), opts);
  const int64_t a = tracker.add_point(0, 10, 10, 64, 64);
  const int64_t b = tracker.add_point(0, 40, 20, 64, 64);
  ck_assert_int_ne(a, b);
  ck_assert_int_eq(tracker.num_points(), 2);
  std::vector<FrameResult> results;
  int64_t c = -1;
  for (int64_t t = 0; t < 30; ++t) {
    if (t == 10) tracker.remove_point(a);
    if (t == 14) c = tracker.add_point(14, 30, 50, 64, 64);  // the next frame: its size is needed
    if (t == 20) {
      // A frame still held: 19 was just pushed.
      tracker.add_point(19, 5, 5);
    }
    auto r = tracker.push(video[t], t);
    results.insert(results.end(), r.begin(), r.end());
  }
  auto r = tracker.finish();
  results.insert(results.end(), r.begin(), r.end());
  ck_assert_int_eq(results.size(), 30);
  ck_assert_int_ne(c, -1);
  bool a_seen_late = false, c_seen = false;
  for (const auto& fr : results) {
    for (const auto& p : fr.points) {
      if (p.id == a && fr.index >= 20) a_seen_late = true;
      if (p.id == c) {
        c_seen = true;
        ck_assert(p.status == (fr.index >= 14 ? PointStatus::Tracking : PointStatus::NotStarted));
        ck_assert(std::isfinite(p.x) && std::isfinite(p.y));
      }
    }
  }
  ck_assert_msg(!a_seen_late, "a removed point is still reported");
  ck_assert_msg(c_seen, "an added point is never reported");
  // Ids are stable and never reused.
  OnlineTracker t2(fixture_model(), opts);
  const int64_t x = t2.add_point(0, 1, 1, 64, 64);
  t2.remove_point(x);
  const int64_t y = t2.add_point(0, 1, 1, 64, 64);
  ck_assert_int_ne(x, y);
  t2.clear_points();
  ck_assert_int_eq(t2.num_points(), 0);
}
END_TEST

TAPTR_TEST(test_point_added_mid_stream_equals_given_at_start) {
  // clip-a's query frames up to 12: add them late (just before their frame)
  // or all at the start: the same tracks.
  SafetensorsFile f = read_safetensors(taptr_test::fixture("clip-a.safetensors"));
  const auto& video = f.tensors.at("video");
  const auto& queries = f.tensors.at("queries");
  OnlineOptions opts;
  opts.input_height = opts.input_width = 128;
  Streamed late = stream_clip(fixture_model(), video, queries, opts, false);
  Streamed early = stream_clip(fixture_model(), video, queries, opts, true);
  const double te = max_err(late.tracks, early.tracks, queries);
  ck_assert_msg(te <= 1e-3, "adding points mid-stream changes tracks by %g px", te);
}
END_TEST

// The same points with the same ids give the same tracks, to the bit,
// whatever order they are added in (points are kept in id order inside).
TAPTR_TEST(test_add_order_does_not_change_tracks) {
  SafetensorsFile f = read_safetensors(taptr_test::fixture("clip-a.safetensors"));
  const auto video = f.tensors.at("video");
  const auto q = f.tensors.at("queries").to(torch::kFloat32);
  const int64_t N = std::min<int64_t>(q.size(0), 12), W = video.size(2), H = video.size(1);
  OnlineOptions opts;
  opts.input_height = opts.input_width = 128;
  auto run = [&](bool reversed) {
    OnlineTracker tracker(fixture_model(), opts);
    for (int64_t k = 0; k < N; ++k) {
      const int64_t n = reversed ? N - 1 - k : k;
      tracker.add_point_with_id(100 + n, 0, q[n][1].item<double>(), q[n][2].item<double>(), W, H);
    }
    std::vector<FrameResult> all;
    for (int64_t t = 0; t < video.size(0); ++t)
      for (auto& r : tracker.push(video[t], t)) all.push_back(r);
    for (auto& r : tracker.finish()) all.push_back(r);
    return all;
  };
  const auto a = run(false), b = run(true);
  ck_assert_int_eq(static_cast<int>(a.size()), static_cast<int>(b.size()));
  for (size_t i = 0; i < a.size(); ++i) {
    ck_assert_int_eq(static_cast<int>(a[i].points.size()), static_cast<int>(N));
    for (size_t k = 0; k < a[i].points.size(); ++k) {
      ck_assert_int_eq(a[i].points[k].id, b[i].points[k].id);
      ck_assert_msg(a[i].points[k].x == b[i].points[k].x && a[i].points[k].y == b[i].points[k].y &&
                        a[i].points[k].visibility == b[i].points[k].visibility,
                    "frame %zu point %lld: (%.7g, %.7g) added in order, (%.7g, %.7g) in reverse", i,
                    (long long)a[i].points[k].id, a[i].points[k].x, a[i].points[k].y, b[i].points[k].x,
                    b[i].points[k].y);
    }
  }
  // Ids in use are refused; a negative one too.
  OnlineTracker t(fixture_model(), opts);
  t.add_point_with_id(5, 0, 10, 10, W, H);
  bool refused = false;
  try {
    t.add_point_with_id(5, 0, 20, 20, W, H);
  } catch (const Error&) {
    refused = true;
  }
  ck_assert(refused);
  ck_assert_int_eq(t.add_point(0, 1, 1, W, H), 6);  // one more than the largest id
}
END_TEST

// A cut: what is held comes back, numbering goes on, and the points start
// again from their last positions (a future query keeps its frame).
TAPTR_TEST(test_continue_after_cut) {
  SafetensorsFile f = read_safetensors(taptr_test::fixture("clip-a.safetensors"));
  const auto video = f.tensors.at("video");  // 13 frames
  const int64_t T = video.size(0), W = video.size(2), H = video.size(1);
  OnlineOptions opts;
  opts.input_height = opts.input_width = 128;
  OnlineTracker tracker(fixture_model(), opts);
  tracker.add_point_with_id(0, 0, 30, 40, W, H);
  tracker.add_point_with_id(1, 0, 100, 60, W, H);
  tracker.add_point_with_id(2, 9, 50, 50, W, H);
  std::vector<FrameResult> out;
  for (int64_t t = 0; t < 6; ++t)
    for (auto& r : tracker.push(video[t], t)) out.push_back(r);
  for (auto& r : tracker.continue_after_cut()) out.push_back(r);
  ck_assert_int_eq(static_cast<int>(out.size()), 6);
  ck_assert_int_eq(tracker.frames_held(), 0);
  const FrameResult before = out.back();
  for (int64_t t = 6; t < T; ++t)
    for (auto& r : tracker.push(video[t], t)) out.push_back(r);
  for (auto& r : tracker.finish()) out.push_back(r);
  ck_assert_int_eq(static_cast<int>(out.size()), static_cast<int>(T));
  for (int64_t t = 0; t < T; ++t) ck_assert_int_eq(out[t].index, t);
  const FrameResult& after = out[6];
  for (int k = 0; k < 2; ++k) {
    ck_assert(after.points[k].status == PointStatus::Tracking);
    ck_assert_msg(std::fabs(after.points[k].x - before.points[k].x) < 1e-3 &&
                      std::fabs(after.points[k].y - before.points[k].y) < 1e-3,
                  "point %d starts at (%g, %g) after the cut, was at (%g, %g)", k, after.points[k].x,
                  after.points[k].y, before.points[k].x, before.points[k].y);
  }
  ck_assert(out[8].points[2].status == PointStatus::NotStarted);
  ck_assert(out[9].points[2].status == PointStatus::Tracking);
  ck_assert(std::fabs(out[9].points[2].x - 50) < 1e-3);
  // A stream of declared length cannot be cut.
  OnlineOptions known = opts;
  known.stream_length = T;
  OnlineTracker file(fixture_model(), known);
  bool refused = false;
  try {
    file.continue_after_cut();
  } catch (const Error&) {
    refused = true;
  }
  ck_assert(refused);
}
END_TEST

// Support points: tracked with the caller's points (the tracks change) but
// never reported, counted or given ids the caller could use; with as many
// points of the caller's own, or none at the first frame, nothing changes.
TAPTR_TEST(test_support_points) {
  SafetensorsFile f = read_safetensors(taptr_test::fixture("clip-a.safetensors"));
  const auto video = f.tensors.at("video");  // 13 frames
  const int64_t T = video.size(0), W = video.size(2), H = video.size(1);
  struct Run {
    std::vector<FrameResult> frames;
    int64_t late_id = -1;
    std::vector<int64_t> support;  // num_support_points() after each push
    int64_t support_before_cut = -1, support_after_cut = -1, support_before_clear = -1, support_after_clear = -1;
  };
  // Points 0-2 queried at frame first_at, given before the first frame (none
  // when first_at < 0); one more added at frame 7.
  auto run = [&](int64_t support, EmitMode mode, int64_t cut_at, int64_t first_at, bool clear_at_8) {
    OnlineOptions opts;
    opts.input_height = opts.input_width = 128;
    opts.support_points = support;
    opts.mode = mode;
    OnlineTracker tracker(fixture_model(), opts);
    for (int64_t k = 0; k < 3 && first_at >= 0; ++k)
      tracker.add_point_with_id(k, first_at, 20.0 + 30 * k, 40.0 + 10 * k, W, H);
    Run r;
    for (int64_t t = 0; t < T; ++t) {
      if (t == 7) {
        r.late_id = tracker.add_point(7, 60, 60, W, H);
        ck_assert_int_eq(tracker.num_points(), first_at >= 0 ? 4 : 1);
        ck_assert(!tracker.has_point(OnlineTracker::kFirstSupportId));
      }
      if (t == 8 && clear_at_8) {
        r.support_before_clear = tracker.num_support_points();
        tracker.clear_points();
        r.support_after_clear = tracker.num_support_points();
        tracker.add_point_with_id(9, 8, 30, 30, W, H);
      }
      if (t == cut_at) {
        r.support_before_cut = tracker.num_support_points();
        for (auto& x : tracker.continue_after_cut()) r.frames.push_back(x);
        r.support_after_cut = tracker.num_support_points();
      }
      for (auto& x : tracker.push(video[t], t)) r.frames.push_back(x);
      r.support.push_back(tracker.num_support_points());
    }
    for (auto& x : tracker.finish()) r.frames.push_back(x);
    ck_assert_int_eq(static_cast<int>(r.frames.size()), static_cast<int>(T));
    return r;
  };
  auto ids_are = [](const FrameResult& fr, std::vector<int64_t> ids) {
    if (fr.points.size() != ids.size()) return false;
    for (size_t k = 0; k < ids.size(); ++k)
      if (fr.points[k].id != ids[k]) return false;
    return true;
  };
  auto max_diff = [](const Run& a, const Run& b) {
    double d = 0;
    for (size_t i = 0; i < a.frames.size(); ++i)
      for (size_t k = 0; k < a.frames[i].points.size(); ++k) {
        ck_assert_int_eq(a.frames[i].points.size(), b.frames[i].points.size());
        d = std::max<double>(d, std::fabs(a.frames[i].points[k].x - b.frames[i].points[k].x));
        d = std::max<double>(d, std::fabs(a.frames[i].points[k].y - b.frames[i].points[k].y));
        d = std::max<double>(d, std::fabs(a.frames[i].points[k].visibility - b.frames[i].points[k].visibility));
      }
    return d;
  };
  for (EmitMode mode : {EmitMode::Final, EmitMode::LowLatency}) {
    const Run plain = run(0, mode, -1, 0, false), supported = run(64, mode, -1, 0, false);
    ck_assert_int_eq(supported.late_id, 3);  // the support points took no id of the caller's
    for (const FrameResult& fr : supported.frames)
      ck_assert_msg(ids_are(fr, {0, 1, 2, 3}) || (fr.index <= 7 && ids_are(fr, {0, 1, 2})),
                    "frame %lld reports %zu points", (long long)fr.index, fr.points.size());
    const double d = max_diff(plain, supported);
    std::fprintf(stderr, "support points move the tracks by up to %.3g\n", d);
    ck_assert_msg(d > 1e-3, "the support points change nothing (%g)", d);
    // As many points of the caller's own as asked for: no support points.
    ck_assert(max_diff(plain, run(3, mode, -1, 0, false)) == 0);
    // Points queried later but given before the first frame count; with
    // none at all at the first frame there is no grid.
    ck_assert(max_diff(run(0, mode, -1, 5, false), run(64, mode, -1, 5, false)) > 1e-3);
    ck_assert(max_diff(run(0, mode, -1, -1, false), run(64, mode, -1, -1, false)) == 0);
  }
  // A cut drops the grid and lays a new one at the next frame; a clear
  // removes the caller's points and keeps the grid.
  const Run cut = run(64, EmitMode::Final, 5, 0, false);
  for (const FrameResult& fr : cut.frames)
    ck_assert(ids_are(fr, {0, 1, 2}) || ids_are(fr, {0, 1, 2, 3}));
  ck_assert(max_diff(run(0, EmitMode::Final, 5, 0, false), cut) > 1e-3);
  const int64_t grid = cut.support.front();
  ck_assert_msg(grid >= 61 - 8 && grid <= 61 + 8, "a grid of %lld points for 61 missing", (long long)grid);
  ck_assert_int_eq(cut.support_before_cut, grid);
  ck_assert_int_eq(cut.support_after_cut, 0);  // dropped at the cut
  ck_assert_int_eq(cut.support[5], grid);      // a new grid with the next frame
  for (int64_t n : run(0, EmitMode::Final, 5, 0, false).support) ck_assert_int_eq(n, 0);
  const Run cleared = run(64, EmitMode::Final, -1, 0, true);
  for (const FrameResult& fr : cleared.frames)
    if (fr.index >= 12) ck_assert_msg(ids_are(fr, {9}), "frame %lld after a clear", (long long)fr.index);
  ck_assert_int_eq(cleared.support_before_clear, grid);
  ck_assert_int_eq(cleared.support_after_clear, grid);  // the grid stays
  for (int64_t n : cleared.support) ck_assert_int_eq(n, grid);
  // The reserved ids are refused.
  OnlineTracker t(fixture_model(), {});
  bool refused = false;
  try {
    t.add_point_with_id(OnlineTracker::kFirstSupportId, 0, 1, 1, W, H);
  } catch (const Error& e) {
    refused = std::string(e.what()).find("reserved") != std::string::npos;
  }
  ck_assert(refused);
}
END_TEST

// A detail image (the picture at the frame's size, for the second
// alignment) may come as uint8, as the element's GRAY8 does, or as float32:
// the same values give the same tracks, and it is what the alignment reads.
TAPTR_TEST(test_detail_image_types) {
  SafetensorsFile f = read_safetensors(taptr_test::fixture("clip-a.safetensors"));
  const auto& video = f.tensors.at("video");  // 128x128 frames
  const auto& queries = f.tensors.at("queries");
  const int64_t T = video.size(0), N = queries.size(0);
  OnlineOptions opts;
  opts.stream_length = T;
  opts.input_height = opts.input_width = 64;
  opts.subpixel_refinement = true;
  // kind 0: no detail (the tracker's own gray), 1: uint8, 2: float32.
  auto run = [&](int kind) {
    OnlineTracker tracker(fixture_model(), opts);
    std::map<int64_t, int64_t> row_of_id;
    for (int64_t n = 0; n < N; ++n)
      row_of_id[tracker.add_point(static_cast<int64_t>(queries[n][0].item<float>()), queries[n][1].item<double>(),
                                  queries[n][2].item<double>(), 128, 128)] = n;
    auto tracks = torch::full({N, T, 2}, NAN);
    auto collect = [&](const std::vector<FrameResult>& rs) {
      for (const auto& r : rs)
        for (const auto& p : r.points) {
          tracks[row_of_id.at(p.id)][r.index][0] = p.x;
          tracks[row_of_id.at(p.id)][r.index][1] = p.y;
        }
    };
    for (int64_t t = 0; t < T; ++t) {
      // A gray that differs from the tracker's own (the mean of R, G, B) by its rounding and a brighter range.
      auto gray = (video[t].to(torch::kFloat32).mean(-1) * 0.9 + 20).round().to(torch::kUInt8);
      torch::Tensor detail;
      if (kind == 1) detail = gray;
      if (kind == 2) detail = gray.to(torch::kFloat32);
      collect(tracker.push(video[t], t * 40, detail));
    }
    collect(tracker.finish());
    return tracks;
  };
  // Frames before a point's query frame stay NaN in all three.
  const auto own = run(0).nan_to_num(-1), as_uint8 = run(1).nan_to_num(-1), as_float = run(2).nan_to_num(-1);
  ck_assert_msg(torch::equal(as_uint8, as_float), "uint8 and float32 details of the same values differ by %g px",
                (as_uint8 - as_float).abs().max().item<double>());
  ck_assert_msg(!torch::equal(own, as_uint8), "the detail image was not used");
}
END_TEST

TAPTR_TEST(test_bad_inputs) {
  OnlineOptions opts;
  opts.input_height = opts.input_width = 64;
  OnlineTracker tracker(fixture_model(), opts);
  auto expect = [](const char* what, const std::function<void()>& fn, const char* needle) {
    std::string msg;
    try {
      fn();
    } catch (const taptr::Error& e) {
      msg = e.what();
    }
    ck_assert_msg(!msg.empty(), "%s: no error", what);
    ck_assert_msg(msg.find(needle) != std::string::npos, "%s: message \"%s\" lacks \"%s\"", what, msg.c_str(), needle);
  };
  expect("nan", [&] { tracker.add_point(0, NAN, 3, 64, 64); }, "finite");
  expect("outside", [&] { tracker.add_point(0, 64, 3, 64, 64); }, "outside");
  expect("negative", [&] { tracker.add_point(0, 3, -1, 64, 64); }, "outside");
  expect("no size", [&] { tracker.add_point(0, 3, 3); }, "width and height");
  expect("unknown id", [&] { tracker.remove_point(12345); }, "no point with id");
  expect("bad frame", [&] { tracker.push(torch::zeros({64, 64, 3}, torch::kFloat32), 0); }, "uint8");
  expect("gray frame", [&] { tracker.push(torch::zeros({64, 64}, torch::kUInt8), 0); }, "uint8 [H, W, 3]");
  const auto rgb64 = torch::zeros({64, 64, 3}, torch::kUInt8);
  expect("colour detail", [&] { tracker.push(rgb64, 0, torch::zeros({128, 128, 3}, torch::kUInt8)); }, "detail image");
  expect("int detail", [&] { tracker.push(rgb64, 0, torch::zeros({128, 128}, torch::kInt32)); }, "detail image");
  ck_assert_int_eq(tracker.frames_pushed(), 0);
  auto frame = torch::zeros({64, 64, 3}, torch::kUInt8);
  for (int t = 0; t < 12; ++t) tracker.push(frame, t);
  expect("released frame", [&] { tracker.add_point(0, 3, 3); }, "no longer held");
  for (int64_t i = 0; i < OnlineTracker::kMaxPoints; ++i) tracker.add_point(11, 1, 1);
  expect("too many", [&] { tracker.add_point(11, 1, 1); }, "too many points");
  OnlineOptions known = opts;
  known.stream_length = 2;
  OnlineTracker t2(fixture_model(), known);
  t2.push(frame, 0);
  t2.push(frame, 1);  // ends the stream: everything is returned
  ck_assert_int_eq(t2.frames_held(), 0);
}
END_TEST

TAPTR_TEST(test_frame_size_changes) {
  // Frames of any size are resized to the model input; results map back to
  // each frame's own size.
  OnlineOptions opts;
  opts.input_height = opts.input_width = 64;
  OnlineTracker tracker(fixture_model(), opts);
  auto video = read_safetensors(taptr_test::fixture("clip-b.safetensors")).tensors.at("video");
  namespace F = torch::nn::functional;
  tracker.add_point(0, 20, 30, 64, 64);
  std::vector<FrameResult> results;
  for (int64_t t = 0; t < 12; ++t) {
    torch::Tensor frame = video[t];
    if (t % 2 == 1) {  // every other frame at 128x96
      auto x = frame.permute({2, 0, 1}).unsqueeze(0).to(torch::kFloat32);
      x = F::interpolate(x, F::InterpolateFuncOptions().size(std::vector<int64_t>{96, 128}).mode(torch::kBilinear).align_corners(false));
      frame = x[0].permute({1, 2, 0}).round().clamp(0, 255).to(torch::kUInt8).contiguous();
    }
    auto r = tracker.push(frame, t);
    results.insert(results.end(), r.begin(), r.end());
  }
  auto r = tracker.finish();
  results.insert(results.end(), r.begin(), r.end());
  ck_assert_int_eq(results.size(), 12);
  for (const auto& fr : results) {
    ck_assert_int_eq(fr.width, fr.index % 2 == 1 ? 128 : 64);
    ck_assert(fr.points.size() == 1);
    ck_assert(fr.points[0].x >= 0 && fr.points[0].x <= fr.width - 1);
    ck_assert(fr.points[0].y >= 0 && fr.points[0].y <= fr.height - 1);
  }
  ck_assert(std::fabs(results[0].points[0].x - 20) < 1e-3 && std::fabs(results[0].points[0].y - 30) < 1e-3);
}
END_TEST

namespace {
double rss_mb() {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("VmRSS:", 0) == 0) return std::stod(line.substr(6)) / 1024.0;
  return -1;
}
}  // namespace

// A stream on a simulated machine: seconds per frame at each count, given
// by `cost` for each frame index. Returns the count each frame ran at.
static std::vector<int> run_tuned_stream(ThreadCountTuner& tuner, int frames,
                                         const std::function<double(int frame, int threads)>& cost) {
  std::vector<int> ran;
  for (int f = 0; f < frames; ++f) {
    tuner.before_frame();
    ran.push_back(tuner.threads());
    tuner.after_frame(cost(f, tuner.threads()));
  }
  return ran;
}

TAPTR_TEST(test_thread_count_tuner) {
  // Frames per cycle 4, a trial every 16 cycles; the applied counts are recorded.
  std::vector<int> applied;
  auto record = [&](int n) { applied.push_back(n); };
  const int stride = 4, every = 16;
  auto count = [](const std::vector<int>& v, int from, int to, int n) {
    int c = 0;
    for (int i = from; i < to; ++i) c += v[i] == n;
    return c;
  };

  // Idle: two threads are faster; it stays there, trying one thread in
  // short trials only.
  {
    ThreadCountTuner tuner(2, stride, every, record);
    auto ran = run_tuned_stream(tuner, 800, [](int, int n) { return n == 2 ? 0.030 : 0.050; });
    ck_assert_int_eq(ran[0], 2);
    ck_assert_int_eq(applied.front(), 2);
    ck_assert_int_eq(tuner.switches(), 0);
    ck_assert_int_ge(tuner.trials(), 10);
    ck_assert_int_eq(tuner.threads(), 2);
    // Trials: 2 cycles of 4 frames each, about one per 18 cycles.
    ck_assert_int_le(count(ran, 0, 800, 1), 8 * (800 / (4 * 16) + 1));
  }
  // A busy core: one thread is faster; the first trial (after the warm-up
  // and 4 cycles) switches to it; when the load ends, a later trial
  // switches back.
  {
    applied.clear();
    ThreadCountTuner tuner(2, stride, every, record);
    auto loaded = [](int f, int n) {
      if (f < 400) return n == 2 ? 0.120 : 0.060;
      return n == 2 ? 0.030 : 0.050;
    };
    auto ran = run_tuned_stream(tuner, 800, loaded);
    ck_assert_int_eq(tuner.switches(), 2);
    ck_assert_int_eq(ran[(2 + 4 + 2) * stride], 1);  // right after the first trial
    ck_assert_int_ge(count(ran, 40, 400, 1), 360 - 8 * 6);
    ck_assert_int_eq(tuner.threads(), 2);
    ck_assert_int_ge(count(ran, 400 + 4 * (16 + 2), 800, 2), 800 - 400 - 4 * 18 - 8 * 6);
    ck_assert_int_eq(applied.front(), 2);
    ck_assert_int_eq(applied[1], 1);
  }
  // Within 10 %: no switch.
  {
    ThreadCountTuner tuner(2, stride, every, record);
    run_tuned_stream(tuner, 800, [](int, int n) { return n == 2 ? 0.030 : 0.0285; });
    ck_assert_int_eq(tuner.switches(), 0);
    ck_assert_int_eq(tuner.threads(), 2);
  }
  // One core: nothing to choose.
  {
    applied.clear();
    ThreadCountTuner tuner(1, stride, every, record);
    auto ran = run_tuned_stream(tuner, 200, [](int, int) { return 0.03; });
    ck_assert_int_eq(tuner.trials(), 0);
    ck_assert_int_eq(static_cast<int>(applied.size()), 1);
    ck_assert_int_eq(count(ran, 0, 200, 1), 200);
  }
}
END_TEST

TAPTR_TEST(test_memory_stays_flat) {
  ModelConfig c = ModelConfig::named("tiny-r18");
  c.input_height = c.input_width = 64;
  OnlineTracker tracker(random_model(c, 1), OnlineOptions{});
  for (int i = 0; i < 16; ++i) tracker.add_point(0, 4.0 * i, 63 - 3.0 * i, 64, 64);
  auto frame = torch::zeros({64, 64, 3}, torch::kUInt8);
  double after_warmup = 0;
  for (int64_t t = 0; t < 400; ++t) {
    frame.fill_(static_cast<uint8_t>((t * 7) % 255));
    tracker.push(frame, t);
    if (t == 99) after_warmup = rss_mb();
    ck_assert_int_le(tracker.frames_held(), 8);
  }
  const double end = rss_mb();
  std::fprintf(stderr, "RSS after 100 frames %.1f MB, after 400 frames %.1f MB\n", after_warmup, end);
  ck_assert_msg(end - after_warmup < 64, "RSS grew from %.1f to %.1f MB over 300 frames", after_warmup, end);
}
END_TEST

int main() {
  taptr::prefer_avx512_kernels();  // as the tools and the element do
  taptr::set_cpu_threads(2);
  return taptr_test::run_cases("online-tracker", {{"online", 900, false}});
}
