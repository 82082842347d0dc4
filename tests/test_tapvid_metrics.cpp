// TAP-Vid metrics on hand-made clips whose expected values are worked out by
// hand in the comments (definitions: docs/evaluation.md).
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "taptr/evaluation/tapvid_metrics.h"
#include "taptr/runtime/error.h"
#include "test_common.h"

using taptr::EvalMode;
using taptr::TapVidMetrics;

namespace {

const double kNaN = std::numeric_limits<double>::quiet_NaN();

using taptr_test::gt_positions;

// Moves point n at frame t of `tracks` by (dx, dy), in place.
void shift(torch::Tensor& tracks, int64_t n, int64_t t, float dx, float dy) {
  tracks[n][t][0] += dx;
  tracks[n][t][1] += dy;
}

// Occlusion flags [N, T] from rows of 0/1 (1 = occluded), as uint8.
torch::Tensor flags(const std::vector<std::vector<int>>& rows) {
  const int64_t N = static_cast<int64_t>(rows.size()), T = static_cast<int64_t>(rows[0].size());
  auto t = torch::zeros({N, T}, torch::kUInt8);
  for (int64_t n = 0; n < N; ++n)
    for (int64_t f = 0; f < T; ++f) t[n][f] = rows[n][f];
  return t;
}

torch::Tensor frames(const std::vector<int64_t>& q) { return torch::tensor(q, torch::kInt64); }

void near(double got, double want, const std::string& what) {
  if (std::isnan(want)) {
    ck_assert_msg(std::isnan(got), "%s: expected NaN, got %.17g", what.c_str(), got);
    return;
  }
  ck_assert_msg(std::fabs(got - want) <= 1e-12, "%s: expected %.17g, got %.17g", what.c_str(), want, got);
}

// Checks all 13 metrics against per-threshold expectations.
void expect(const TapVidMetrics& m, double oa, const std::vector<double>& pts, const std::vector<double>& jac,
            const std::string& what) {
  near(m.occlusion_accuracy, oa, what + " occlusion_accuracy");
  double sp = 0, sj = 0;
  for (int k = 0; k < 5; ++k) {
    const std::string d = std::to_string(taptr::kTapVidThresholds[k]);
    near(m.pts_within[k], pts[k], what + " pts_within_" + d);
    near(m.at("pts_within_" + d), pts[k], what + " at(pts_within_" + d + ")");
    near(m.jaccard[k], jac[k], what + " jaccard_" + d);
    near(m.at("jaccard_" + d), jac[k], what + " at(jaccard_" + d + ")");
    sp += pts[k];
    sj += jac[k];
  }
  near(m.average_pts_within_thresh, sp / 5, what + " average_pts_within_thresh");
  near(m.average_jaccard, sj / 5, what + " average_jaccard");
}

const std::vector<double> kAllOne = {1, 1, 1, 1, 1};

}  // namespace

TAPTR_TEST(test_keys) {
  const std::vector<std::string> want = {"occlusion_accuracy", "pts_within_1", "pts_within_2", "pts_within_4",
                                         "pts_within_8",       "pts_within_16", "jaccard_1",   "jaccard_2",
                                         "jaccard_4",          "jaccard_8",     "jaccard_16",  "average_jaccard",
                                         "average_pts_within_thresh"};
  ck_assert(TapVidMetrics::keys() == want);
  TapVidMetrics m;
  m.jaccard[2] = 0.25;
  auto items = m.items();
  ck_assert_int_eq(items.size(), 13);
  for (size_t i = 0; i < 13; ++i) ck_assert_str_eq(items[i].first.c_str(), want[i].c_str());
  near(m.at("jaccard_4"), 0.25, "at(jaccard_4)");
  bool threw = false;
  try {
    m.at("jaccard_3");
  } catch (const taptr::Error&) {
    threw = true;
  }
  ck_assert(threw);
  ck_assert(taptr::parse_eval_mode("first") == EvalMode::First);
  ck_assert(taptr::parse_eval_mode("strided") == EvalMode::Strided);
  threw = false;
  try {
    taptr::parse_eval_mode("First");
  } catch (const taptr::Error&) {
    threw = true;
  }
  ck_assert(threw);
}
END_TEST

TAPTR_TEST(test_perfect_prediction) {
  // 3 points, 6 frames, some GT-occluded frames predicted occluded too: every
  // metric is 1 in both modes.
  auto gt = gt_positions(3, 6);
  auto occ = flags({{0, 0, 1, 1, 0, 0}, {1, 0, 0, 0, 0, 1}, {0, 0, 0, 0, 0, 0}});
  for (EvalMode mode : {EvalMode::First, EvalMode::Strided}) {
    auto m = taptr::compute_tapvid_metrics(frames({0, 1, 3}), occ, gt, occ.clone(), gt.clone(), mode);
    expect(m, 1, kAllOne, kAllOne, std::string("perfect ") + taptr::eval_mode_name(mode));
  }
  // bool flags and float64 positions give the same.
  auto m = taptr::compute_tapvid_metrics(torch::tensor({0.f, 1.f, 3.f}), occ.to(torch::kBool), gt.to(torch::kFloat64),
                                         occ.to(torch::kBool), gt, EvalMode::First);
  expect(m, 1, kAllOne, kAllOne, "perfect, other dtypes");
}
END_TEST

TAPTR_TEST(test_thresholds_are_strict) {
  // One point, query at frame 0, visible and predicted visible at frames 0 and
  // 1; only frame 1 is evaluated, and the prediction there is off by the given
  // vector.
  auto gt = gt_positions(1, 2);
  auto vis = flags({{0, 0}});
  auto run = [&](float dx, float dy) {
    auto pred = gt.clone();
    shift(pred, 0, 1, dx, dy);
    return taptr::compute_tapvid_metrics(frames({0}), vis, gt, vis, pred, EvalMode::First);
  };
  // Off by exactly 1 px: d2 = 1 is not < 1, so the 1-px threshold fails; a
  // predicted-visible miss is also a false positive: jaccard_1 = 0 / (1 + 1).
  expect(run(1.f, 0.f), 1, {0, 1, 1, 1, 1}, {0, 1, 1, 1, 1}, "off by (1, 0)");
  expect(run(0.f, -1.f), 1, {0, 1, 1, 1, 1}, {0, 1, 1, 1, 1}, "off by (0, -1)");
  // Off by 0.99 px: within 1 px.
  expect(run(0.99f, 0.f), 1, kAllOne, kAllOne, "off by 0.99");
  // Exactly 2 px fails 2 but passes 4; (3, 4) = exactly 5 px fails 4, passes 8;
  // exactly 16 px fails everything.
  expect(run(-2.f, 0.f), 1, {0, 0, 1, 1, 1}, {0, 0, 1, 1, 1}, "off by 2");
  expect(run(3.f, 4.f), 1, {0, 0, 0, 1, 1}, {0, 0, 0, 1, 1}, "off by (3, 4)");
  expect(run(0.f, 16.f), 1, {0, 0, 0, 0, 0}, {0, 0, 0, 0, 0}, "off by 16");
  expect(run(0.f, 15.99f), 1, {0, 0, 0, 0, 1}, {0, 0, 0, 0, 1}, "off by 15.99");
  // A NaN prediction is never within a threshold.
  expect(run(std::numeric_limits<float>::quiet_NaN(), 0.f), 1, {0, 0, 0, 0, 0}, {0, 0, 0, 0, 0}, "NaN");
}
END_TEST

TAPTR_TEST(test_query_frame_is_excluded) {
  // One point queried at frame 1 of 3, all visible. At the query frame the
  // prediction is 100 px off and its flag is wrong; everything else is
  // perfect. If the query frame counted, pts_within would be 1/2 or 2/3.
  auto gt = gt_positions(1, 3);
  auto occ = flags({{0, 0, 0}});
  auto pred = gt.clone();
  shift(pred, 0, 1, 100.f, 0.f);
  auto pocc = flags({{0, 1, 0}});
  for (EvalMode mode : {EvalMode::First, EvalMode::Strided}) {
    auto m = taptr::compute_tapvid_metrics(frames({1}), occ, gt, pocc, pred, mode);
    expect(m, 1, kAllOne, kAllOne, std::string("query frame ") + taptr::eval_mode_name(mode));
  }
  // Queried at the last frame, 'first' evaluates nothing: 0/0 everywhere.
  auto m = taptr::compute_tapvid_metrics(frames({2}), occ, gt, occ, gt, EvalMode::First);
  const std::vector<double> nan5(5, kNaN);
  expect(m, kNaN, nan5, nan5, "query at the last frame");
}
END_TEST

TAPTR_TEST(test_first_ignores_earlier_frames_strided_counts_them) {
  // One point, 4 frames, query at frame 2, GT visible everywhere.
  //   frame 0: 100 px off, predicted occluded (wrong flag)
  //   frame 1: 100 px off, predicted visible
  //   frame 3: exact, predicted visible
  // 'first' evaluates frame 3 only: everything 1.
  // 'strided' evaluates frames 0, 1, 3: V = 3, within = 1 (frame 3) for every
  // threshold, so pts_within = 1/3; TP = 1 (frame 3), FP = 1 (frame 1;
  // frame 0 is predicted occluded), jaccard = 1 / (3 + 1) = 1/4;
  // flags agree at frames 1 and 3: OA = 2/3.
  auto gt = gt_positions(1, 4);
  auto occ = flags({{0, 0, 0, 0}});
  auto pred = gt.clone();
  shift(pred, 0, 0, 100.f, 0.f);
  shift(pred, 0, 1, 0.f, -100.f);
  auto pocc = flags({{1, 0, 0, 0}});
  expect(taptr::compute_tapvid_metrics(frames({2}), occ, gt, pocc, pred, EvalMode::First), 1, kAllOne, kAllOne, "first");
  const double third = 1.0 / 3;
  expect(taptr::compute_tapvid_metrics(frames({2}), occ, gt, pocc, pred, EvalMode::Strided), 2.0 / 3,
         {third, third, third, third, third}, {0.25, 0.25, 0.25, 0.25, 0.25}, "strided");
}
END_TEST

TAPTR_TEST(test_occlusion_accuracy) {
  // 2 points, 5 frames, 'first', queries at frames 0 and 2; positions exact.
  //   point 0 gt   0 0 1 1 0   evaluated t = 1..4
  //           pred 0 1 1 0 0   t1 wrong, t2 right, t3 wrong, t4 right -> 2 of 4
  //   point 1 gt   0 0 0 1 0   evaluated t = 3, 4
  //           pred 1 1 1 1 0   t3 right, t4 right (t0..t2 not evaluated) -> 2 of 2
  // OA = (2 + 2) / (4 + 2) = 2/3.
  // The positions are exact, so pts_within = 1 everywhere (V: point 0 t1, t4;
  // point 1 t4 -> 3 of 3). Jaccard: TP = V*P = point 0 t4, point 1 t4 = 2
  // (point 0 t1 is predicted occluded); FP = P*!V = point 0 t3 = 1;
  // jaccard = 2 / (3 + 1) = 1/2.
  auto gt = gt_positions(2, 5);
  auto gocc = flags({{0, 0, 1, 1, 0}, {0, 0, 0, 1, 0}});
  auto pocc = flags({{0, 1, 1, 0, 0}, {1, 1, 1, 1, 0}});
  expect(taptr::compute_tapvid_metrics(frames({0, 2}), gocc, gt, pocc, gt, EvalMode::First), 2.0 / 3, kAllOne,
         {0.5, 0.5, 0.5, 0.5, 0.5}, "occlusion accuracy");
}
END_TEST

TAPTR_TEST(test_visible_prediction_at_occluded_frame) {
  // One point, 3 frames, query at 0; GT occluded at frame 2, the prediction
  // says visible there (position exact). Evaluated: frames 1, 2.
  // pts_within ignores the prediction's flag and frame 2 (not GT-visible): 1/1.
  // jaccard: TP = 1 (frame 1), FP = 1 (frame 2: predicted visible, GT not):
  // 1 / (1 + 1) = 1/2. OA = 1/2.
  auto gt = gt_positions(1, 3);
  auto gocc = flags({{0, 0, 1}});
  auto pocc = flags({{0, 0, 0}});
  expect(taptr::compute_tapvid_metrics(frames({0}), gocc, gt, pocc, gt, EvalMode::First), 0.5, kAllOne,
         {0.5, 0.5, 0.5, 0.5, 0.5}, "FP at occluded frame");
  // A far-off position at the GT-occluded frame changes nothing.
  auto pred = gt.clone();
  shift(pred, 0, 2, 500.f, 500.f);
  expect(taptr::compute_tapvid_metrics(frames({0}), gocc, gt, pocc, pred, EvalMode::First), 0.5, kAllOne,
         {0.5, 0.5, 0.5, 0.5, 0.5}, "FP at occluded frame, far off");
}
END_TEST

TAPTR_TEST(test_no_visible_point_gives_nan) {
  // One point, 3 frames, query at 0, GT occluded at both evaluated frames and
  // predicted occluded there: pts_within = 0/0, jaccard = 0 / (0 + 0), both
  // NaN and so are their averages; OA = 2/2 = 1.
  auto gt = gt_positions(1, 3);
  auto gocc = flags({{0, 1, 1}});
  const std::vector<double> nan5(5, kNaN);
  auto empty = taptr::compute_tapvid_metrics(frames({0}), gocc, gt, gocc, gt, EvalMode::First);
  expect(empty, 1, nan5, nan5, "no visible point");
  // Predicted visible instead: pts_within is still 0/0, but jaccard is
  // 0 / (0 + 2 false positives) = 0 (as in tapnet).
  auto fp = taptr::compute_tapvid_metrics(frames({0}), gocc, gt, flags({{0, 0, 0}}), gt, EvalMode::First);
  expect(fp, 0, nan5, {0, 0, 0, 0, 0}, "no visible point, predicted visible");
  // The mean over clips propagates NaN; occlusion accuracy stays a number.
  auto perfect = taptr::compute_tapvid_metrics(frames({0}), flags({{0, 0, 0}}), gt, flags({{0, 0, 0}}), gt, EvalMode::First);
  auto mean = taptr::mean_tapvid_metrics({perfect, empty});
  expect(mean, 1, nan5, nan5, "mean with a NaN clip");
  auto mean2 = taptr::mean_tapvid_metrics({perfect, fp});
  expect(mean2, 0.5, nan5, {0.5, 0.5, 0.5, 0.5, 0.5}, "mean with a NaN pts_within");
  // No clips at all: NaN.
  expect(taptr::mean_tapvid_metrics({}), kNaN, nan5, nan5, "mean of nothing");
}
END_TEST

TAPTR_TEST(test_hand_worked_multi_point) {
  // 3 points, 4 frames, queries at frames 0, 0, 1. Errors: d0 = exact,
  // d1.5 = 1.5 px (d2 2.25), d3 = 3 px (9), d5 = (3, 4) (25), d10 = (6, 8) (100),
  // d20 = (12, 16) (400: within no threshold, 400 >= 256).
  //   point 0  t1 V P d0 | t2 V P d3  | t3 GT-occluded, P (d0)
  //   point 1  t1 V, predicted occluded, d0 | t2 V P d5 | t3 V P d10
  //   point 2  t0 V P d20 (before its query) | t1 query | t2 V P d1.5 | t3 occluded, predicted occluded
  // 'first' (t > q): V = 2 + 3 + 1 = 6 evaluated visible entries.
  //   d  within&V                        TP                          FP (P and (!V or !W))         jaccard
  //   1  p0t1 p1t1            (2)        p0t1                (1)    p0t2 p0t3 p1t2 p1t3 p2t2 (5)  1/11
  //   2  + p2t2               (3)        p0t1 p2t2           (2)    p0t2 p0t3 p1t2 p1t3      (4)  2/10
  //   4  + p0t2               (4)        + p0t2              (3)    p0t3 p1t2 p1t3           (3)  3/9
  //   8  + p1t2               (5)        + p1t2              (4)    p0t3 p1t3                (2)  4/8
  //   16 + p1t3               (6)        + p1t3              (5)    p0t3                     (1)  5/7
  //   pts_within = 2/6, 3/6, 4/6, 5/6, 6/6.
  //   OA: 8 evaluated entries, wrong at p0t3 and p1t1: 6/8.
  // 'strided' (t != q) adds p2t0 (V, P, d20): V = 7, one more FP at every
  //   threshold, jaccard = 1/13, 2/12, 3/11, 4/10, 5/9, pts_within = k/7, OA = 7/9.
  auto gt = gt_positions(3, 4);
  auto pred = gt.clone();
  shift(pred, 0, 2, 3.f, 0.f);
  shift(pred, 1, 2, 3.f, 4.f);
  shift(pred, 1, 3, -6.f, 8.f);
  shift(pred, 2, 0, 12.f, -16.f);
  shift(pred, 2, 2, 0.f, 1.5f);
  auto gocc = flags({{0, 0, 0, 1}, {0, 0, 0, 0}, {0, 0, 0, 1}});
  auto pocc = flags({{0, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 0, 1}});
  expect(taptr::compute_tapvid_metrics(frames({0, 0, 1}), gocc, gt, pocc, pred, EvalMode::First), 6.0 / 8,
         {2.0 / 6, 3.0 / 6, 4.0 / 6, 5.0 / 6, 1}, {1.0 / 11, 2.0 / 10, 3.0 / 9, 4.0 / 8, 5.0 / 7}, "multi first");
  expect(taptr::compute_tapvid_metrics(frames({0, 0, 1}), gocc, gt, pocc, pred, EvalMode::Strided), 7.0 / 9,
         {2.0 / 7, 3.0 / 7, 4.0 / 7, 5.0 / 7, 6.0 / 7}, {1.0 / 13, 2.0 / 12, 3.0 / 11, 4.0 / 10, 5.0 / 9},
         "multi strided");
}
END_TEST

TAPTR_TEST(test_mean_over_clips) {
  // Clip a: perfect. Clip b: 1 px off at its only evaluated frame (pts_within
  // and jaccard 0 at 1 px, 1 above). Mean: 1/2 at 1 px, 1 above; OA 1.
  auto gt = gt_positions(1, 2);
  auto vis = flags({{0, 0}});
  auto pred = gt.clone();
  shift(pred, 0, 1, 1.f, 0.f);
  auto a = taptr::compute_tapvid_metrics(frames({0}), vis, gt, vis, gt, EvalMode::First);
  auto b = taptr::compute_tapvid_metrics(frames({0}), vis, gt, vis, pred, EvalMode::First);
  auto m = taptr::mean_tapvid_metrics({a, b});
  expect(m, 1, {0.5, 1, 1, 1, 1}, {0.5, 1, 1, 1, 1}, "mean");
  near(m.average_jaccard, 0.9, "mean AJ");
}
END_TEST

TAPTR_TEST(test_frames_from_query) {
  // 1 point, 6 frames, query at 2, visible; frames 0 and 5 are 100 px off,
  // frames 1, 3 and 4 exact. Distances from the query: 2, 1, -, 1, 2, 3.
  auto gt = gt_positions(1, 6);
  auto vis = flags({{0, 0, 0, 0, 0, 0}});
  auto pred = gt.clone();
  shift(pred, 0, 0, 100.f, 0.f);
  shift(pred, 0, 5, 100.f, 0.f);
  auto m = [&](EvalMode mode, int64_t first, int64_t last) {
    return taptr::compute_tapvid_metrics(frames({2}), vis, gt, vis, pred, mode, {first, last});
  };
  // 'first', 1-2 frames after: frames 3, 4, exact.
  expect(m(EvalMode::First, 1, 2), 1, kAllOne, kAllOne, "first 1-2");
  // 'first', 3 and on: frame 5, off: pts 0, jaccard 0 / (1 + 1).
  expect(m(EvalMode::First, 3, -1), 1, {0, 0, 0, 0, 0}, {0, 0, 0, 0, 0}, "first 3+");
  // 'strided', exactly 2 from the query: frames 0 (off) and 4 (exact): pts 1/2,
  // jaccard 1 / (2 + 1).
  const double third = 1.0 / 3;
  expect(m(EvalMode::Strided, 2, 2), 1, {0.5, 0.5, 0.5, 0.5, 0.5}, {third, third, third, third, third}, "strided 2");
  // No entry in range: NaN everywhere; the default range is every frame.
  auto none = m(EvalMode::First, 4, -1);
  ck_assert(std::isnan(none.occlusion_accuracy) && std::isnan(none.average_jaccard));
  auto all = taptr::compute_tapvid_metrics(frames({2}), vis, gt, vis, pred, EvalMode::First);
  near(m(EvalMode::First, 0, -1).average_jaccard, all.average_jaccard, "whole range");
  near(all.average_pts_within_thresh, 2.0 / 3, "all frames after the query");
  // The mean of defined values skips the clip without entries.
  auto mean = taptr::mean_of_defined_tapvid_metrics({m(EvalMode::First, 3, -1), none});
  expect(mean, 1, {0, 0, 0, 0, 0}, {0, 0, 0, 0, 0}, "mean of defined");
  ck_assert(std::isnan(taptr::mean_of_defined_tapvid_metrics({none}).average_jaccard));
  ck_assert(std::isnan(taptr::mean_tapvid_metrics({m(EvalMode::First, 3, -1), none}).average_jaccard));
}
END_TEST

TAPTR_TEST(test_query_frames_rounding_and_range) {
  // Float query frames are rounded half to even (numpy.round): 1.4 -> 1,
  // 0.5 -> 0, 1.5 -> 2. With one point of 4 frames, all visible, and a miss
  // at frame 2 only, 'first' sees frames after the rounded query.
  auto gt = gt_positions(1, 4);
  auto vis = flags({{0, 0, 0, 0}});
  auto pred = gt.clone();
  shift(pred, 0, 2, 50.f, 0.f);
  auto pts = [&](float q) {
    return taptr::compute_tapvid_metrics(torch::tensor({q}), vis, gt, vis, pred, EvalMode::First).pts_within[0];
  };
  near(pts(1.4f), 0.5, "q = 1.4 -> 1");   // frames 2, 3: 1 of 2
  near(pts(0.5f), 2.0 / 3, "q = 0.5 -> 0");  // frames 1, 2, 3: 2 of 3
  near(pts(1.5f), 1, "q = 1.5 -> 2");     // frame 3: 1 of 1
  auto throws = [&](const torch::Tensor& q) {
    try {
      taptr::compute_tapvid_metrics(q, vis, gt, vis, pred, EvalMode::First);
    } catch (const taptr::Error&) {
      return true;
    }
    return false;
  };
  ck_assert(throws(frames({4})));
  ck_assert(throws(frames({-1})));
  ck_assert(throws(torch::tensor({3.6f})));
  ck_assert(throws(torch::tensor({std::numeric_limits<float>::quiet_NaN()})));
}
END_TEST

TAPTR_TEST(test_bad_shapes_and_dtypes) {
  auto gt = gt_positions(2, 3);
  auto occ = flags({{0, 0, 0}, {0, 0, 0}});
  auto q = frames({0, 0});
  auto throws = [&](const torch::Tensor& qq, const torch::Tensor& go, const torch::Tensor& gt_, const torch::Tensor& po,
                    const torch::Tensor& pt) {
    try {
      taptr::compute_tapvid_metrics(qq, go, gt_, po, pt, EvalMode::First);
    } catch (const taptr::Error&) {
      return true;
    }
    return false;
  };
  ck_assert(!throws(q, occ, gt, occ, gt));
  ck_assert(throws(frames({0}), occ, gt, occ, gt));                       // N differs
  ck_assert(throws(q, occ, gt, occ, gt.narrow(1, 0, 2)));                 // T differs
  ck_assert(throws(q, occ, gt, occ.narrow(1, 0, 2), gt));                 // T differs
  ck_assert(throws(q, occ, gt.narrow(2, 0, 1), occ, gt));                 // not (x, y)
  ck_assert(throws(q, occ.to(torch::kFloat32), gt, occ, gt));             // float flags
  ck_assert(throws(q, occ, gt.to(torch::kInt32), occ, gt));               // integer positions
  ck_assert(throws(q.unsqueeze(0), occ, gt, occ, gt));                    // [1, N] frames
}
END_TEST

int main() {
  torch::set_num_threads(1);
  return taptr_test::run_cases("tapvid-metrics", {{"metrics", 0, false}});
}
