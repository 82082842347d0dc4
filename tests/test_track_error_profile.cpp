// TrackErrorProfile on hand-built tracks whose errors are known.
#include <cmath>
#include <string>

#include "taptr/evaluation/track_error_profile.h"
#include "taptr/runtime/error.h"
#include "test_common.h"

namespace {

// Ground truth of N points over T frames moving 2 px right per frame from
// (10 + 20 n, 40); queried at frame 0; all visible.
struct Clip {
  torch::Tensor queries, occluded, gt, pred;
};

Clip moving_clip(int64_t N, int64_t T) {
  Clip c;
  c.queries = torch::zeros({N}, torch::kFloat32);
  c.occluded = torch::zeros({N, T}, torch::kUInt8);
  c.gt = torch::zeros({N, T, 2}, torch::kFloat32);
  for (int64_t n = 0; n < N; ++n)
    for (int64_t t = 0; t < T; ++t) {
      c.gt[n][t][0] = 10.0 + 20.0 * n + 2.0 * t;
      c.gt[n][t][1] = 40.0;
    }
  c.pred = c.gt.clone();
  return c;
}

void near(double got, double want, const std::string& what) {
  ck_assert_msg(std::fabs(got - want) <= 1e-9, "%s: expected %.12g, got %.12g", what.c_str(), want, got);
}

}  // namespace

TAPTR_TEST(test_lag_and_jitter_are_told_apart) {
  // Point 0 lags 1 px behind its motion at every frame after the query;
  // point 1 jitters 0.5 px up and down across it.
  Clip c = moving_clip(2, 6);
  for (int64_t t = 1; t < 6; ++t) {
    c.pred[0][t][0] -= 1.0;
    c.pred[1][t][1] += (t % 2 ? 0.5 : -0.5);
  }
  taptr::TrackErrorProfile p(3);
  p.add_clip(c.queries, c.occluded, c.gt, c.pred);
  const auto ages = p.by_age();
  ck_assert_int_eq(ages.size(), 3);
  for (const auto& a : ages) {
    const std::string at = "frames " + std::to_string(a.frames_from_query);
    ck_assert_int_eq(a.entries, 2);
    ck_assert_int_eq(a.moving_entries, 2);
    near(a.median_error, 0.75, at + " median error");          // of 1 and 0.5
    near(a.median_along, -0.5, at + " median along");          // of -1 and 0
    near(a.median_abs_along, 0.5, at + " median |along|");     // of 1 and 0
    near(a.median_abs_across, 0.25, at + " median |across|");  // of 0 and 0.5
  }
  // Pairs (t-1, t) with t-1 after the query: frames 1..5, four per point.
  ck_assert_int_eq(p.correlation_pairs(), 8);

  // The jitter alone: its sign flips every frame.
  Clip j = moving_clip(1, 6);
  for (int64_t t = 1; t < 6; ++t) j.pred[0][t][1] += (t % 2 ? 0.5 : -0.5);
  taptr::TrackErrorProfile pj(1);
  pj.add_clip(j.queries, j.occluded, j.gt, j.pred);
  near(pj.lag1_correlation(), -1.0, "jitter lag-1 correlation");

  // Offsets that stay put: one point 1 px behind, another 1 px ahead.
  Clip o = moving_clip(2, 6);
  for (int64_t t = 1; t < 6; ++t) {
    o.pred[0][t][0] -= 1.0;
    o.pred[1][t][0] += 1.0;
  }
  taptr::TrackErrorProfile po(1);
  po.add_clip(o.queries, o.occluded, o.gt, o.pred);
  near(po.lag1_correlation(), 1.0, "steady offsets lag-1 correlation");
}
END_TEST

TAPTR_TEST(test_what_is_left_out) {
  // Frames before or at the query, occluded frames, ages past the profile,
  // and (for along/across) entries whose previous frame is occluded or whose
  // true motion is under half a pixel.
  Clip c = moving_clip(2, 6);
  c.queries[1] = 2.0f;      // point 1: ages 1..3 are frames 3..5
  c.occluded[0][2] = 1;     // point 0: age 2 occluded, age 3 without a visible previous frame
  for (int64_t t = 0; t < 6; ++t) c.gt[1][t][0] = 50.0 + 0.25 * t;  // point 1 moves 0.25 px per frame
  c.pred = c.gt.clone();
  c.pred[0][0][0] += 100.0;  // at the query frame: not counted
  c.pred[0][1][0] += 3.0;
  c.pred[0][3][1] += 4.0;
  c.pred[1][1][0] += 100.0;  // before point 1's query frame: not counted
  c.pred[1][3][0] += 0.5;
  taptr::TrackErrorProfile p(3);
  p.add_clip(c.queries, c.occluded, c.gt, c.pred);
  const auto a = p.by_age();
  ck_assert_int_eq(a[0].entries, 2);
  near(a[0].median_error, 1.75, "age 1 median error");  // of 3 and 0.5
  ck_assert_int_eq(a[0].moving_entries, 1);              // point 1 moves too little
  near(a[0].median_along, 3.0, "age 1 along");
  ck_assert_int_eq(a[1].entries, 1);                     // point 0 occluded at age 2
  near(a[1].median_error, 0.0, "age 2 median error");
  ck_assert_int_eq(a[2].entries, 2);
  near(a[2].median_error, 2.0, "age 3 median error");    // of 4 and 0
  ck_assert_int_eq(a[2].moving_entries, 0);              // point 0's frame 2 is occluded
  ck_assert(std::isnan(a[2].median_along));
  // Pairs: point 0 only (4,5), as (3,4) has an error of 4 px (not under 4)
  // and frame 2 is occluded; point 1 (3,4) and (4,5).
  ck_assert_int_eq(p.correlation_pairs(), 3);
}
END_TEST

TAPTR_TEST(test_bad_shapes) {
  Clip c = moving_clip(2, 4);
  auto throws = [](auto f) {
    try {
      f();
    } catch (const taptr::Error&) {
      return true;
    }
    return false;
  };
  taptr::TrackErrorProfile p(2);
  ck_assert(!throws([&] { p.add_clip(c.queries, c.occluded, c.gt, c.pred); }));
  ck_assert(throws([&] { p.add_clip(c.queries, c.occluded, c.gt, c.pred.narrow(1, 0, 3)); }));
  ck_assert(throws([&] { p.add_clip(c.queries, c.occluded.narrow(1, 0, 3), c.gt, c.pred); }));
  ck_assert(throws([&] { p.add_clip(c.queries.narrow(0, 0, 1), c.occluded, c.gt, c.pred); }));
  ck_assert(throws([&] { p.add_clip(c.queries, c.occluded, c.gt.narrow(2, 0, 1), c.pred.narrow(2, 0, 1)); }));
  ck_assert(throws([] { taptr::TrackErrorProfile bad(0); }));
  // A NaN prediction is a lost point: it raises the median, and is left out
  // of the split and of the correlation.
  Clip n = moving_clip(3, 3);
  n.pred[0][1][0] = std::nanf("");
  n.pred[2][1][1] += 0.5f;
  taptr::TrackErrorProfile pn(1);
  pn.add_clip(n.queries, n.occluded, n.gt, n.pred);
  const auto an = pn.by_age();
  ck_assert_int_eq(an[0].entries, 3);
  near(an[0].median_error, 0.5, "median with a NaN prediction");  // of 0, 0.5 and infinity
  ck_assert_int_eq(an[0].moving_entries, 2);
  ck_assert_int_eq(pn.correlation_pairs(), 2);  // (1, 2) of points 1 and 2
  taptr::TrackErrorProfile empty(1);
  ck_assert(std::isnan(empty.by_age()[0].median_error));
  ck_assert(std::isnan(empty.lag1_correlation()));
}
END_TEST

int main() {
  torch::set_num_threads(1);
  return taptr_test::run_cases("track-error-profile", {{"profile", 0, false}});
}
