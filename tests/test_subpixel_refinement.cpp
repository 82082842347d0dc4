// SubpixelRefinement on images whose motion is known exactly: a smooth
// pattern translated by a fixed sub-pixel step per frame.
#include <cmath>
#include <string>
#include <vector>

#include "taptr/runtime/error.h"
#include "taptr/tracking/subpixel_refinement.h"
#include "test_common.h"

namespace {

const float kStepX = 1.3f, kStepY = -0.7f;  // pixels per frame
const float kQueryX = 30.0f, kQueryY = 34.0f;

// A pattern of a few sinusoids (periods 9 to 23 pixels), so that bilinear
// sampling of the image follows it to a few hundredths of a pixel.
double pattern(double x, double y) {
  return 128 + 40 * std::sin(0.31 * x + 0.11 * y) + 35 * std::cos(0.07 * x - 0.45 * y + 1.0) +
         25 * std::sin(0.52 * x + 0.38 * y + 2.0) + 20 * std::cos(0.27 * x + 0.6 * y);
}

// Frame t: the pattern moved by t steps, intensities shifted by `offset`.
torch::Tensor frame(int64_t t, float offset = 0, int64_t h = 64, int64_t w = 72) {
  auto g = torch::zeros({h, w}, torch::kFloat32);
  auto a = g.accessor<float, 2>();
  for (int64_t y = 0; y < h; ++y)
    for (int64_t x = 0; x < w; ++x)
      a[y][x] = static_cast<float>(pattern(x - kStepX * t, y - kStepY * t) + offset);
  return g;
}

float true_x(int64_t t) { return kQueryX + kStepX * t; }
float true_y(int64_t t) { return kQueryY + kStepY * t; }

// The point (id 7) at frame t as the model would give it: the truth plus an offset.
taptr::RefinementPoint model_point(int64_t t, float dx, float dy, bool visible = true) {
  taptr::RefinementPoint p;
  p.id = 7;
  p.x = true_x(t) + dx;
  p.y = true_y(t) + dy;
  p.visible = visible;
  p.frames_since_query = t;
  p.query_x = kQueryX;
  p.query_y = kQueryY;
  return p;
}

float error_of(const taptr::RefinementPoint& p, int64_t t) { return std::hypot(p.x - true_x(t), p.y - true_y(t)); }

// The alignment alone, without the anchor recovery and the still hold.
taptr::SubpixelRefinementOptions alignment_only() {
  taptr::SubpixelRefinementOptions o;
  o.anchor_recovery = false;
  o.still_hold = false;
  return o;
}

template <typename F>
bool throws(F f) {
  try {
    f();
  } catch (const taptr::Error&) {
    return true;
  }
  return false;
}

}  // namespace

TAPTR_TEST(test_offset_is_removed) {
  // The model's offset of a pixel (the size it has) is aligned away, frame
  // after frame, under a brightness change too.
  taptr::SubpixelRefinement r;
  for (int64_t t = 0; t <= 6; ++t) {
    std::vector<taptr::RefinementPoint> pts{model_point(t, 0.8f, -0.6f)};
    r.refine_frame(t, frame(t, t >= 4 ? 25.0f : 0.0f), pts);
    if (t == 0) {
      ck_assert_msg(!pts[0].refined, "the query frame is left as the model gave it");
      ck_assert_float_eq(pts[0].x, true_x(0) + 0.8f);
      continue;
    }
    ck_assert_msg(pts[0].refined, "frame %lld: not refined", (long long)t);
    ck_assert_msg(error_of(pts[0], t) < 0.05f, "frame %lld: %.3f px from the truth (the model: 1.0)", (long long)t,
                  error_of(pts[0], t));
  }
}
END_TEST

TAPTR_TEST(test_untrusted_alignments_leave_the_model) {
  // Too far from the model's position, an occluded point, a flat image, a
  // NaN position: the model's position stands.
  taptr::SubpixelRefinement r(alignment_only());
  std::vector<taptr::RefinementPoint> q{model_point(0, 0, 0)};
  r.refine_frame(0, frame(0), q);
  std::vector<taptr::RefinementPoint> far{model_point(1, 7.5f, 0)};
  r.refine_frame(1, frame(1), far);
  ck_assert_msg(!far[0].refined && far[0].x == true_x(1) + 7.5f, "a position 7.5 px off was moved to %.2f",
                far[0].x);
  std::vector<taptr::RefinementPoint> hidden{model_point(2, 0.8f, 0, false)};
  r.refine_frame(2, frame(2), hidden);
  ck_assert(!hidden[0].refined && hidden[0].x == true_x(2) + 0.8f);
  std::vector<taptr::RefinementPoint> lost{model_point(3, 0, 0)};
  lost[0].x = std::nanf("");
  r.refine_frame(3, frame(3), lost);
  ck_assert(!lost[0].refined && std::isnan(lost[0].x));
  // Visible again after all that: refined from its templates.
  std::vector<taptr::RefinementPoint> back{model_point(4, -0.7f, 0.5f)};
  r.refine_frame(4, frame(4), back);
  ck_assert_msg(back[0].refined && error_of(back[0], 4) < 0.05f, "after occlusion: %.3f px", error_of(back[0], 4));

  taptr::SubpixelRefinement flat(alignment_only());
  const auto blank = torch::full({64, 72}, 90.0f);
  std::vector<taptr::RefinementPoint> f0{model_point(0, 0, 0)};
  flat.refine_frame(0, blank, f0);
  std::vector<taptr::RefinementPoint> f1{model_point(1, 0.8f, 0)};
  flat.refine_frame(1, blank, f1);
  ck_assert_msg(!f1[0].refined && f1[0].x == true_x(1) + 0.8f, "a flat image moved the point");

  // Given limit_x/limit_y, the limit is measured from there: a start near the
  // truth whose limit centre is 7.5 px away is not moved, one 4 px away is.
  taptr::SubpixelRefinement limited(alignment_only());
  std::vector<taptr::RefinementPoint> l0{model_point(0, 0, 0)};
  limited.refine_frame(0, frame(0), l0);
  std::vector<taptr::RefinementPoint> l1{model_point(1, 0.8f, 0)};
  l1[0].limit_x = true_x(1) + 7.5f;
  l1[0].limit_y = true_y(1);
  limited.refine_frame(1, frame(1), l1);
  ck_assert_msg(!l1[0].refined && l1[0].x == true_x(1) + 0.8f, "moved to %.2f against a limit 7.5 px away", l1[0].x);
  std::vector<taptr::RefinementPoint> l2{model_point(2, 0.8f, 0)};
  l2[0].limit_x = true_x(2) - 4.0f;
  l2[0].limit_y = true_y(2);
  limited.refine_frame(2, frame(2), l2);
  ck_assert_msg(l2[0].refined && error_of(l2[0], 2) < 0.05f, "limit 4 px away: %.3f px", error_of(l2[0], 2));
}
END_TEST

TAPTR_TEST(test_points_start_and_are_forgotten) {
  // A point given first after its query frame (it joined late) starts there
  // without being moved, and is refined from the next frame on; a point left
  // out of a frame is forgotten; going back in the stream starts over.
  taptr::SubpixelRefinement r;
  std::vector<taptr::RefinementPoint> late{model_point(2, 0, 0)};
  r.refine_frame(2, frame(2), late);
  ck_assert(!late[0].refined);
  std::vector<taptr::RefinementPoint> next{model_point(3, 0.6f, 0.6f)};
  r.refine_frame(3, frame(3), next);
  ck_assert_msg(next[0].refined && error_of(next[0], 3) < 0.05f, "late point: %.3f px", error_of(next[0], 3));
  std::vector<taptr::RefinementPoint> none;
  r.refine_frame(4, frame(4), none);
  std::vector<taptr::RefinementPoint> again{model_point(5, 0.6f, 0)};
  r.refine_frame(5, frame(5), again);
  ck_assert_msg(!again[0].refined, "a forgotten point was refined from its old templates");
  std::vector<taptr::RefinementPoint> rewound{model_point(3, 0.6f, 0)};
  r.refine_frame(3, frame(3), rewound);
  ck_assert_msg(!rewound[0].refined, "an earlier frame index did not start over");
  // Before its query frame a point is not touched.
  std::vector<taptr::RefinementPoint> before{model_point(4, 0.6f, 0)};
  before[0].frames_since_query = -1;
  r.refine_frame(4, frame(4), before);
  ck_assert(!before[0].refined && before[0].x == true_x(4) + 0.6f);
}
END_TEST

// A still scene: a few points on the pattern, and an occluder (a patch of
// another texture) that passes over point 1 in frames 11-13 while the model
// drags point 1 along with it, and keeps it there after the occluder is gone.
torch::Tensor still_frame(int64_t t) {
  auto g = frame(0);
  if (t >= 11 && t <= 13) {
    auto a = g.accessor<float, 2>();
    const int64_t x0 = 22 + 4 * (t - 11);
    for (int64_t y = 26; y < 44; ++y)
      for (int64_t x = x0; x < x0 + 16; ++x) a[y][x] = static_cast<float>(200 + 40 * std::sin(0.9 * x) * std::cos(0.8 * y));
  }
  return g;
}

std::vector<taptr::RefinementPoint> still_points(int64_t t, float drag) {
  std::vector<taptr::RefinementPoint> pts;
  const float xs[] = {12, kQueryX, 50, 12, 50}, ys[] = {12, kQueryY, 12, 52, 52};
  for (int64_t i = 0; i < 5; ++i) {
    taptr::RefinementPoint p;
    p.id = i;
    p.query_x = xs[i], p.query_y = ys[i];
    p.x = xs[i] + 0.02f * static_cast<float>(i % 2), p.y = ys[i];  // the model's offset
    if (i == 1) p.x += drag;
    p.visible = true;
    p.frames_since_query = t;
    pts.push_back(p);
  }
  return pts;
}

TAPTR_TEST(test_still_hold) {
  const int64_t still_frames = taptr::SubpixelRefinementOptions().hold_still_frames;
  for (bool on : {true, false}) {
    auto o = alignment_only();
    o.still_hold = on;
    taptr::SubpixelRefinement r(o);
    for (int64_t t = 0; t <= 18; ++t) {
      const float drag = t < 11 ? 0.0f : 12.0f;  // carried off with the occluder, and left there
      auto pts = still_points(t, drag);
      r.refine_frame(t, still_frame(t), pts);
      if (t == 0) continue;
      for (const auto& p : pts) {
        const float err = std::hypot(p.x - p.query_x, p.y - p.query_y);
        if (!on) {
          ck_assert(!p.held);
          if (p.id == 1 && t >= 15) ck_assert_msg(err > 10, "without the hold, point 1 at frame %lld: %.2f px", (long long)t, err);
          continue;
        }
        // Not before the camera has been still long enough; point 1 not while
        // covered, nor at 14, whose patch differs from frame 13's.
        if (t < still_frames || (p.id == 1 && t >= 11 && t <= 14)) {
          ck_assert_msg(!p.held, "frame %lld, point %lld held", (long long)t, (long long)p.id);
        } else {
          ck_assert_msg(p.held && err < 1e-4f, "frame %lld, point %lld: %.3f px from home (held %d)", (long long)t,
                        (long long)p.id, err, p.held);
        }
      }
    }
  }
  // An occluded point (by the model's word) is held too, where it is seen.
  taptr::SubpixelRefinement r;
  for (int64_t t = 0; t <= still_frames + 2; ++t) {
    auto pts = still_points(t, t > still_frames ? 9.0f : 0.0f);
    pts[1].visible = t <= still_frames;
    r.refine_frame(t, frame(0), pts);
    if (t > still_frames) ck_assert_msg(pts[1].held && pts[1].x == kQueryX, "an occluded point not held: %.2f", pts[1].x);
  }
}
END_TEST

TAPTR_TEST(test_moving_camera_is_not_held) {
  // The pattern moves 1.5 px a frame: nothing is held, and the results are
  // those of the refinement without the hold.
  taptr::SubpixelRefinement with_hold, without(alignment_only());
  for (int64_t t = 0; t <= 6; ++t) {
    std::vector<taptr::RefinementPoint> a, b;
    for (int64_t i = 0; i < 5; ++i) {
      auto p = model_point(t, 0.3f, -0.2f);
      p.id = i;
      p.query_x += 4.0f * static_cast<float>(i - 2), p.x += 4.0f * static_cast<float>(i - 2);
      a.push_back(p);
    }
    b = a;
    with_hold.refine_frame(t, frame(t), a);
    without.refine_frame(t, frame(t), b);
    for (size_t i = 0; i < a.size(); ++i) {
      ck_assert_msg(!a[i].held, "frame %lld: a point held under a moving camera", (long long)t);
      ck_assert_msg(a[i].x == b[i].x && a[i].y == b[i].y, "frame %lld: the hold changed a position", (long long)t);
    }
  }
}
END_TEST

TAPTR_TEST(test_anchor_recovery) {
  // Moving pattern; at frame 3 the model jumps 8 px away (beyond max_shift):
  // the anchor is found again near where it was last found.
  for (bool on : {true, false}) {
    auto o = alignment_only();
    o.anchor_recovery = on;
    taptr::SubpixelRefinement r(o);
    for (int64_t t = 0; t <= 4; ++t) {
      std::vector<taptr::RefinementPoint> pts{model_point(t, t == 3 ? 8.0f : 0.4f, 0)};
      r.refine_frame(t, frame(t), pts);
      if (t == 3 && on)
        ck_assert_msg(pts[0].recovered && error_of(pts[0], t) < 0.05f, "not recovered: %.3f px", error_of(pts[0], t));
      if (t == 3 && !on) ck_assert_msg(!pts[0].refined && error_of(pts[0], t) > 7.9f, "moved without the recovery");
      if (t != 3) ck_assert_msg(!pts[0].recovered, "frame %lld: recovered near home", (long long)t);
    }
  }
}
END_TEST

TAPTR_TEST(test_bad_input) {
  taptr::SubpixelRefinement r;
  std::vector<taptr::RefinementPoint> pts{model_point(0, 0, 0)};
  ck_assert(throws([&] { r.refine_frame(0, torch::zeros({64, 72}, torch::kUInt8), pts); }));
  ck_assert(throws([&] { r.refine_frame(0, torch::zeros({3, 64, 72}), pts); }));
  ck_assert(throws([&] { r.refine_frame(0, torch::zeros({1, 72}), pts); }));
  taptr::SubpixelRefinementOptions o;
  o.half_window = 0;
  ck_assert(throws([&] { taptr::SubpixelRefinement bad(o); }));
  o = {};
  o.iterations = 0;
  ck_assert(throws([&] { taptr::SubpixelRefinement bad(o); }));
  o = {};
  o.max_shift = 0;
  ck_assert(throws([&] { taptr::SubpixelRefinement bad(o); }));
  o = {};
  o.min_similarity = std::nanf("");
  ck_assert(throws([&] { taptr::SubpixelRefinement bad(o); }));
  o = {};
  o.anchor_similarity = 1.5f;
  ck_assert(throws([&] { taptr::SubpixelRefinement bad(o); }));
  o = {};
  o.hold_frame_difference = -1;
  ck_assert(throws([&] { taptr::SubpixelRefinement bad(o); }));
  o = {};
  o.hold_stable_share = 2;
  ck_assert(throws([&] { taptr::SubpixelRefinement bad(o); }));
  o = {};
  o.recovery_distance = std::nanf("");
  ck_assert(throws([&] { taptr::SubpixelRefinement bad(o); }));
  // A non-finite query starts nothing: the point stays the model's.
  std::vector<taptr::RefinementPoint> q{model_point(0, 0, 0)};
  q[0].query_x = std::nanf("");
  r.refine_frame(0, frame(0), q);
  std::vector<taptr::RefinementPoint> next{model_point(1, 0.8f, 0)};
  r.refine_frame(1, frame(1), next);
  ck_assert(!next[0].refined);
}
END_TEST

int main() {
  torch::set_num_threads(1);
  return taptr_test::run_cases("subpixel-refinement", {{"refinement", 0, false}});
}
