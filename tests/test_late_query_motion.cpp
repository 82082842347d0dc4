// LateQueryMotion on scenes whose motion is known exactly: a still textured
// background and a textured box moving across it at 2 pixels per frame; the
// background under a pan and under a zoom.
#include <cmath>
#include <vector>

#include "taptr/runtime/error.h"
#include "taptr/tracking/late_query_motion.h"
#include "test_common.h"
#include "test_scenes.h"

namespace {

const int64_t kH = 64, kW = 112;
const int64_t kQueryFrame = 5, kLastFrame = 24;
const float kBoxSpeed = 2.0f;  // pixels per frame, to the right
float box_left(int64_t t) { return 10.0f + kBoxSpeed * static_cast<float>(t); }
const float kBoxWidth = 20, kBoxTop = 16, kBoxBottom = 48;

constexpr auto background = taptr_test::textured_background;
double box_texture(double u, double y) { return 90 + 60 * std::sin(0.9 * u + 0.2 * y) + 40 * std::cos(0.35 * u - 0.7 * y); }

torch::Tensor frame(int64_t t) {
  auto g = torch::zeros({kH, kW}, torch::kFloat32);
  auto a = g.accessor<float, 2>();
  const float left = box_left(t);
  for (int64_t y = 0; y < kH; ++y)
    for (int64_t x = 0; x < kW; ++x) {
      const bool in_box = x >= left && x < left + kBoxWidth && y >= kBoxTop && y < kBoxBottom;
      a[y][x] = static_cast<float>(in_box ? box_texture(x - left, y) : background(x, y));
    }
  return g;
}

// Background points queried at frame 0, above and below the box's rows, where the
// tracker has them (still, visible). Ids 100 on.
std::vector<taptr::MotionPoint> background_points(bool changeable) {
  std::vector<taptr::MotionPoint> v;
  int64_t id = changeable ? 100 : 200;
  for (float y : {6.0f, 58.0f})
    for (float x = 8; x < kW - 4; x += 12) {
      taptr::MotionPoint p;
      p.id = id++;
      p.x = p.query_x = x;
      p.y = p.query_y = y;
      p.visible = true;
      p.query_frame = 0;
      p.changeable = changeable;
      v.push_back(p);
    }
  return v;
}

// A point queried at kQueryFrame at (qx, qy) that the model moves with the box from then on.
taptr::MotionPoint with_the_box(int64_t id, float qx, float qy, int64_t t) {
  taptr::MotionPoint p;
  p.id = id;
  p.query_frame = kQueryFrame;
  p.query_x = qx;
  p.query_y = qy;
  p.x = qx + kBoxSpeed * static_cast<float>(std::max<int64_t>(0, t - kQueryFrame));
  p.y = qy;
  p.visible = true;
  return p;
}

const taptr::MotionPoint& by_id(const std::vector<taptr::MotionPoint>& v, int64_t id) {
  for (const auto& p : v)
    if (p.id == id) return p;
  ck_abort_msg("point %lld missing", (long long)id);
  return v.front();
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

// Emerging: just left of the box's trailing edge at the query frame, covered a frame before.
const float kEmergingX = 18, kEmergingY = 32;
// On the box, at its middle: it does move with the box.
const float kOnBoxX = 30, kOnBoxY = 32;

}  // namespace

TAPTR_TEST(test_emerging_point_stays_and_object_point_moves) {
  ck_assert(box_left(kQueryFrame - 1) <= kEmergingX && box_left(kQueryFrame) > kEmergingX);
  taptr::LateQueryMotion motion;
  int64_t first_replaced = -1, object_replaced = 0;
  for (int64_t t = 0; t <= kLastFrame; ++t) {
    std::vector<taptr::MotionPoint> pts = background_points(true);
    for (const auto& p : background_points(false)) pts.push_back(p);
    if (t >= kQueryFrame) {
      pts.push_back(with_the_box(1, kEmergingX, kEmergingY, t));
      pts.push_back(with_the_box(2, kOnBoxX, kOnBoxY, t));
    }
    motion.track_frame(t, frame(t), pts);
    for (const auto& p : pts)
      if (p.id >= 100) ck_assert_msg(!p.replaced, "frame %lld: point %lld queried at frame 0 was changed", (long long)t, (long long)p.id);
    if (t <= kQueryFrame) {
      for (const auto& p : pts) ck_assert(!p.replaced);
      continue;
    }
    const auto& emerging = by_id(pts, 1);
    if (emerging.replaced && first_replaced < 0) first_replaced = t;
    if (t >= kQueryFrame + 8) {
      // The background is still: the neighbours' hypothesis is the query position.
      ck_assert_msg(emerging.replaced, "frame %lld: the emerging point still goes with the box", (long long)t);
      ck_assert_float_eq_tol(emerging.x, kEmergingX, 1e-4);
      ck_assert_float_eq_tol(emerging.y, kEmergingY, 1e-4);
    }
    const auto& on_box = by_id(pts, 2);
    if (on_box.replaced) ++object_replaced;
    else ck_assert_float_eq_tol(on_box.x, kOnBoxX + kBoxSpeed * static_cast<float>(t - kQueryFrame), 1e-4);
  }
  ck_assert_int_gt(first_replaced, kQueryFrame);
  ck_assert_msg(object_replaced == 0, "the point on the box lost the box at %lld frames", (long long)object_replaced);
}
END_TEST

TAPTR_TEST(test_median_motion_under_a_pan) {
  // The camera pans: the whole background moves (1.0, 0.5) px per frame. Of the
  // late point's neighbours the nearest three are carried off elsewhere (as a
  // tracker can): the median of the sixteen follows the pan. The model drags the
  // late point 1.5 px per frame off the pan.
  const float vx = 1.0f, vy = 0.5f;
  auto pan = [&](int64_t t) {
    auto g = torch::zeros({kH, kW}, torch::kFloat32);
    auto a = g.accessor<float, 2>();
    for (int64_t y = 0; y < kH; ++y)
      for (int64_t x = 0; x < kW; ++x) a[y][x] = static_cast<float>(background(x - vx * t, y - vy * t));
    return g;
  };
  const float qx = 50, qy = 30;
  taptr::LateQueryMotion motion;
  for (int64_t t = 0; t <= kLastFrame; ++t) {
    std::vector<taptr::MotionPoint> pts;
    for (int64_t k = 0; k < 16; ++k) {
      taptr::MotionPoint p;
      p.id = 10 + k;
      p.query_x = qx + (k < 3 ? 1.0f + k : 8.0f + 2.0f * k) * (k % 2 ? 1.0f : -1.0f);
      p.query_y = qy + (k < 3 ? 1.0f : 6.0f);
      const float off = k < 3 ? 3.0f * static_cast<float>(std::max<int64_t>(0, t - kQueryFrame)) : 0.0f;  // carried off
      p.x = p.query_x + vx * static_cast<float>(t) + off;
      p.y = p.query_y + vy * static_cast<float>(t) - off;
      p.visible = true;
      p.changeable = false;
      pts.push_back(p);
    }
    if (t >= kQueryFrame) {
      taptr::MotionPoint p;
      p.id = 1;
      p.query_frame = kQueryFrame;
      p.query_x = qx + vx * kQueryFrame;
      p.query_y = qy + vy * kQueryFrame;
      p.x = p.query_x + (vx + 1.5f) * static_cast<float>(t - kQueryFrame);
      p.y = p.query_y + vy * static_cast<float>(t - kQueryFrame);
      p.visible = true;
      pts.push_back(p);
    }
    motion.track_frame(t, pan(t), pts);
    if (t >= kQueryFrame + 8) {
      const auto& p = by_id(pts, 1);
      ck_assert_msg(p.replaced, "frame %lld: the late point keeps the model's drift", (long long)t);
      ck_assert_float_eq_tol(p.x, qx + vx * t, 1e-3);
      ck_assert_float_eq_tol(p.y, qy + vy * t, 1e-3);
    }
  }
}
END_TEST

TAPTR_TEST(test_scene_fit_under_a_zoom) {
  // The camera zooms in about the frame's centre, 1 % a frame; the late
  // point's sixteen neighbours are all on its right, 12 to 42 px away. The
  // model drags the point 3 px a frame to the right. The neighbours' fit puts
  // it where it is; their median shift falls short by the zoom times their
  // distance.
  const float qx = 30, qy = 32, cx = 56, cy = 32;
  auto scale = [](int64_t t) { return 1.0f + 0.01f * static_cast<float>(t); };
  auto zoomed = [&](int64_t t) { return taptr_test::zoomed_background(kH, kW, cx, cy, scale(t)); };
  auto at = [&](float x0, float y0, int64_t t, float* x, float* y) {
    *x = cx + scale(t) * (x0 - cx);
    *y = cy + scale(t) * (y0 - cy);
  };
  for (bool fit : {true, false}) {
    taptr::LateQueryMotionOptions o;
    o.scene_fit = fit;
    taptr::LateQueryMotion motion(o);
    for (int64_t t = 0; t <= kLastFrame; ++t) {
      std::vector<taptr::MotionPoint> pts;
      for (int64_t k = 0; k < 16; ++k) {
        taptr::MotionPoint p;
        p.id = 10 + k;
        p.query_x = qx + 12 + 2 * k;
        p.query_y = qy + (k % 2 ? 1.0f : -1.0f) * (4 + k);
        at(p.query_x, p.query_y, t, &p.x, &p.y);
        p.visible = true;
        p.changeable = false;
        pts.push_back(p);
      }
      float tx = 0, ty = 0;
      at(qx, qy, t, &tx, &ty);
      if (t >= kQueryFrame) {
        taptr::MotionPoint p;
        p.id = 1;
        p.query_frame = kQueryFrame;
        at(qx, qy, kQueryFrame, &p.query_x, &p.query_y);
        p.x = tx + 3.0f * static_cast<float>(t - kQueryFrame);
        p.y = ty;
        p.visible = true;
        pts.push_back(p);
      }
      motion.track_frame(t, zoomed(t), pts);
      if (t < kQueryFrame + 8) continue;
      const auto& p = by_id(pts, 1);
      if (fit) {
        ck_assert_msg(p.replaced, "frame %lld: the late point keeps the model's drag", (long long)t);
        ck_assert_float_eq_tol(p.x, tx, 1e-2);
        ck_assert_float_eq_tol(p.y, ty, 1e-2);
      } else {
        ck_assert_msg(std::hypot(p.x - tx, p.y - ty) > 1.0f,
                      "frame %lld: the median shift is as good: the case tests nothing", (long long)t);
      }
    }
  }
}
END_TEST

TAPTR_TEST(test_what_is_left_alone) {
  // No earlier point visible at the query frame: no neighbours, the model's position stands.
  {
    taptr::LateQueryMotion motion;
    for (int64_t t = kQueryFrame; t <= kLastFrame; ++t) {
      std::vector<taptr::MotionPoint> pts{with_the_box(1, kEmergingX, kEmergingY, t)};
      motion.track_frame(t, frame(t), pts);
      ck_assert(!pts[0].replaced);
    }
  }
  // Neighbours that are not visible at the query frame are not taken.
  {
    taptr::LateQueryMotion motion;
    for (int64_t t = 0; t <= kLastFrame; ++t) {
      std::vector<taptr::MotionPoint> pts = background_points(false);
      for (auto& p : pts) p.visible = t != kQueryFrame;
      if (t >= kQueryFrame) pts.push_back(with_the_box(1, kEmergingX, kEmergingY, t));
      motion.track_frame(t, frame(t), pts);
      for (const auto& p : pts) ck_assert(!p.replaced);
    }
  }
  // A gap in the frames starts over: the point, past its query frame, is left alone.
  {
    taptr::LateQueryMotion motion;
    int64_t replaced = 0;
    for (int64_t t = 0; t <= kLastFrame; ++t) {
      if (t == kQueryFrame + 3) continue;
      std::vector<taptr::MotionPoint> pts = background_points(false);
      if (t >= kQueryFrame) pts.push_back(with_the_box(1, kEmergingX, kEmergingY, t));
      motion.track_frame(t, frame(t), pts);
      if (t > kQueryFrame + 3) replaced += by_id(pts, 1).replaced;
    }
    ck_assert_int_eq(replaced, 0);
  }
  // Queried again (a new query frame): a new start, from the new query, emerging again.
  {
    const int64_t again = 15;
    const float x2 = box_left(again) - 2;
    ck_assert(box_left(again - 1) <= x2);
    taptr::LateQueryMotion motion;
    for (int64_t t = 0; t <= kLastFrame + 8; ++t) {
      std::vector<taptr::MotionPoint> pts = background_points(false);
      if (t >= kQueryFrame) {
        auto p = with_the_box(1, kEmergingX, kEmergingY, t);
        if (t >= again) {
          p.query_frame = again;
          p.query_x = x2;
          p.x = x2 + kBoxSpeed * static_cast<float>(t - again);
        }
        pts.push_back(p);
      }
      motion.track_frame(t, frame(t), pts);
      if (t < kQueryFrame) continue;
      const auto& p = by_id(pts, 1);
      if (t == again) ck_assert(!p.replaced);
      if (t >= again + 8) {
        ck_assert_msg(p.replaced, "frame %lld: the point queried again goes with the box", (long long)t);
        ck_assert_float_eq_tol(p.x, x2, 1e-4);
      }
    }
  }
}
END_TEST

TAPTR_TEST(test_bad_input) {
  taptr::LateQueryMotionOptions o;
  o.neighbours = 0;
  ck_assert(throws([&] { taptr::LateQueryMotion bad(o); }));
  o = {};
  o.half_window = 0;
  ck_assert(throws([&] { taptr::LateQueryMotion bad(o); }));
  o = {};
  o.margin = std::nanf("");
  ck_assert(throws([&] { taptr::LateQueryMotion bad(o); }));
  taptr::LateQueryMotion motion;
  std::vector<taptr::MotionPoint> pts = background_points(true);
  ck_assert(throws([&] { motion.track_frame(0, torch::zeros({kH, kW}, torch::kUInt8), pts); }));
  ck_assert(throws([&] { motion.track_frame(0, torch::zeros({1, kH, kW}), pts); }));
  ck_assert(throws([&] { motion.track_frame(0, torch::zeros({1, kW}), pts); }));
  // Non-finite positions of the neighbours or of the point change nothing and break nothing.
  for (int64_t t = 0; t <= 12; ++t) {
    std::vector<taptr::MotionPoint> v = background_points(false);
    if (t % 3 == 0) v[0].x = std::nanf("");
    if (t >= kQueryFrame) {
      v.push_back(with_the_box(1, kEmergingX, kEmergingY, t));
      if (t == 8) v.back().x = std::nanf("");
    }
    motion.track_frame(t, frame(t), v);
    for (const auto& p : v)
      if (p.replaced) ck_assert(std::isfinite(p.x) && std::isfinite(p.y));
  }
}
END_TEST

int main() {
  torch::set_num_threads(1);
  return taptr_test::run_cases("late-query-motion", {{"late-query-motion", 0, false}});
}
