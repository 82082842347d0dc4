// Reacquisition on scenes whose motion is known exactly: a still textured
// background with a textured box crossing it, and the same background under a
// pan and under a zoom; the neighbours' similarity fit on exact motions.
#include <cmath>
#include <unordered_map>
#include <vector>

#include "taptr/runtime/error.h"
#include "taptr/tracking/reacquisition.h"
#include "test_common.h"
#include "test_scenes.h"

namespace {

const int64_t kH = 64, kW = 112, kLastFrame = 30;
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

// Still background points queried at frame 0, above and below the box's rows,
// where the tracker has them. Ids 100 on.
std::vector<taptr::ReacquisitionPoint> background_points() {
  std::vector<taptr::ReacquisitionPoint> v;
  int64_t id = 100;
  for (float y : {6.0f, 58.0f})
    for (float x = 8; x < kW - 4; x += 12) {
      taptr::ReacquisitionPoint p;
      p.id = id++;
      p.x = p.query_x = x;
      p.y = p.query_y = y;
      p.visible = true;
      p.changeable = false;
      v.push_back(p);
    }
  return v;
}

taptr::ReacquisitionPoint point(int64_t id, float qx, float qy, float x, float y, int64_t query_frame = 0) {
  taptr::ReacquisitionPoint p;
  p.id = id;
  p.query_frame = query_frame;
  p.query_x = qx;
  p.query_y = qy;
  p.x = x;
  p.y = y;
  p.visible = true;
  return p;
}

const taptr::ReacquisitionPoint& by_id(const std::vector<taptr::ReacquisitionPoint>& v, int64_t id) {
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

// On the background between the box's rows, covered from frame 6 to 15.
const float kDraggedX = 40, kDraggedY = 32;
// On the box, 10 px from its left edge at frame 0: it does move with the box.
const float kOnBoxX = 20, kOnBoxY = 32;

}  // namespace

TAPTR_TEST(test_dragged_point_comes_back_and_object_point_stays) {
  taptr::Reacquisition reacquisition;
  int64_t first_back = -1;
  for (int64_t t = 0; t <= kLastFrame; ++t) {
    std::vector<taptr::ReacquisitionPoint> pts = background_points();
    // The model carries the background point off with the box from frame 6 on,
    // and keeps it on the box; it tracks the box's own point correctly.
    const float dragged_x = kDraggedX + (t > 5 ? kBoxSpeed * static_cast<float>(t - 5) : 0.0f);
    pts.push_back(point(1, kDraggedX, kDraggedY, dragged_x, kDraggedY));
    const float on_box_x = kOnBoxX + kBoxSpeed * static_cast<float>(t);
    pts.push_back(point(2, kOnBoxX, kOnBoxY, on_box_x, kOnBoxY));
    reacquisition.track_frame(t, frame(t), pts);
    for (const auto& p : pts)
      if (p.id >= 100) ck_assert(!p.reacquired);
    const auto& on_box = by_id(pts, 2);
    ck_assert_msg(!on_box.reacquired, "frame %lld: the point on the box was taken off it", (long long)t);
    ck_assert_float_eq(on_box.x, on_box_x);
    const auto& dragged = by_id(pts, 1);
    if (t == 0 || std::fabs(dragged_x - kDraggedX) <= 4.0f) {
      // At the query frame, and within min_distance of the model's position, nothing changes.
      ck_assert_msg(!dragged.reacquired, "frame %lld: changed within 4 px of the model", (long long)t);
      continue;
    }
    if (dragged.reacquired && first_back < 0) first_back = t;
    // The box's left edge passes the patch's right edge (x + 5) at frame 18.
    if (box_left(t) > kDraggedX + 5) {
      ck_assert_msg(dragged.reacquired, "frame %lld: the point stays on the box, its place seen again", (long long)t);
      ck_assert_float_eq_tol(dragged.x, kDraggedX, 1e-4);
      ck_assert_float_eq_tol(dragged.y, kDraggedY, 1e-4);
    }
  }
  ck_assert_int_gt(first_back, 0);
  ck_assert_int_le(first_back, 18);
}
END_TEST

TAPTR_TEST(test_lost_point_found_under_a_pan) {
  // The camera pans (1.0, 0.5) px per frame. Of the point's sixteen neighbours
  // the nearest three are carried off (as a tracker can): the median follows
  // the pan. The model drifts 1.5 px per frame off the pan.
  const float vx = 1.0f, vy = 0.5f, qx = 50, qy = 30;
  auto pan = [&](int64_t t) {
    auto g = torch::zeros({kH, kW}, torch::kFloat32);
    auto a = g.accessor<float, 2>();
    for (int64_t y = 0; y < kH; ++y)
      for (int64_t x = 0; x < kW; ++x) a[y][x] = static_cast<float>(background(x - vx * t, y - vy * t));
    return g;
  };
  taptr::Reacquisition reacquisition;
  for (int64_t t = 0; t <= 20; ++t) {
    const float ft = static_cast<float>(t);
    std::vector<taptr::ReacquisitionPoint> pts;
    for (int64_t k = 0; k < 16; ++k) {
      const float x0 = qx + (k < 3 ? 1.0f + k : 8.0f + 2.0f * k) * (k % 2 ? 1.0f : -1.0f), y0 = qy + (k < 3 ? 1.0f : 6.0f);
      const float off = k < 3 ? 3.0f * ft : 0.0f;
      auto p = point(10 + k, x0, y0, x0 + vx * ft + off, y0 + vy * ft - off);
      p.changeable = false;
      pts.push_back(p);
    }
    pts.push_back(point(1, qx, qy, qx + (vx + 1.5f) * ft, qy + vy * ft));
    reacquisition.track_frame(t, pan(t), pts);
    const auto& p = by_id(pts, 1);
    if (1.5f * ft > 4.0f) {
      ck_assert_msg(p.reacquired, "frame %lld: the point keeps the model's drift", (long long)t);
      ck_assert_float_eq_tol(p.x, qx + vx * ft, 1e-3);
      ck_assert_float_eq_tol(p.y, qy + vy * ft, 1e-3);
    } else {
      ck_assert(!p.reacquired);
    }
  }
}
END_TEST

namespace {

// Where a zoom by `scale` and a roll by `roll` radians about (cx, cy), then a
// shift, take (x, y).
void similarity(float x, float y, float scale, float roll, float cx, float cy, float sx, float sy, float* ox, float* oy) {
  const float c = scale * std::cos(roll), s = scale * std::sin(roll);
  *ox = cx + c * (x - cx) - s * (y - cy) + sx;
  *oy = cy + s * (x - cx) + c * (y - cy) + sy;
}

}  // namespace

TAPTR_TEST(test_scene_fit_follows_zoom_and_roll) {
  // Sixteen neighbours on one side of the point (the other hidden, say), 12 to
  // 42 px away, under a zoom of 1.12, a roll of 0.05 rad and a shift; four of
  // them carried off by 15 px. The median shift is off by the zoom times
  // their distance; the fit is exact.
  const float qx = 30, qy = 32, scale = 1.12f, roll = 0.05f, cx = 56, cy = 32, sx = 3, sy = -2;
  std::vector<taptr::Neighbour> neighbours;
  std::unordered_map<int64_t, taptr::GivenPosition> now;
  for (int64_t k = 0; k < 16; ++k) {
    const float x0 = qx + 12 + 2 * k, y0 = qy + (k % 2 ? 1.0f : -1.0f) * (4 + k);
    neighbours.push_back({k, x0, y0});
    taptr::GivenPosition g;
    similarity(x0, y0, scale, roll, cx, cy, sx, sy, &g.x, &g.y);
    if (k % 4 == 1) g.x += 15;
    g.visible = true;
    now[k] = g;
  }
  float tx = 0, ty = 0;
  similarity(qx, qy, scale, roll, cx, cy, sx, sy, &tx, &ty);
  float dx = 0, dy = 0;
  ck_assert(taptr::scene_displacement(neighbours, now, qx, qy, &dx, &dy));
  ck_assert_float_eq_tol(qx + dx, tx, 1e-3);
  ck_assert_float_eq_tol(qy + dy, ty, 1e-3);
  float mx = 0, my = 0;
  ck_assert(taptr::median_displacement(neighbours, now, &mx, &my));
  ck_assert_msg(std::hypot(qx + mx - tx, qy + my - ty) > 2.0f, "the median shift is as good here: the case tests nothing");

  // The visible neighbours are the ones fitted: hiding the carried-off ones changes nothing.
  for (auto& [id, g] : now)
    if (id % 4 == 1) g.visible = false;
  ck_assert(taptr::scene_displacement(neighbours, now, qx, qy, &dx, &dy));
  ck_assert_float_eq_tol(qx + dx, tx, 1e-3);
  // Hiding all but five leaves too few to fit: the median shift of those five.
  for (auto& [id, g] : now) g.visible = id < 5;
  ck_assert(taptr::scene_displacement(neighbours, now, qx, qy, &dx, &dy));
  ck_assert(taptr::median_displacement(neighbours, now, &mx, &my));
  ck_assert_float_eq(dx, mx);
  ck_assert_float_eq(dy, my);
  // All on one spot: no scale or roll to fit, the median shift.
  std::vector<taptr::Neighbour> one_spot;
  for (int64_t k = 0; k < 16; ++k) one_spot.push_back({k, qx + 10, qy});
  for (auto& [id, g] : now) g.visible = true;
  ck_assert(taptr::scene_displacement(one_spot, now, qx, qy, &dx, &dy));
  ck_assert(taptr::median_displacement(one_spot, now, &mx, &my));
  ck_assert_float_eq(dx, mx);
  // A zoom by 3 between two frames is no camera's: the median shift.
  std::unordered_map<int64_t, taptr::GivenPosition> tripled;
  for (const auto& n : neighbours) {
    taptr::GivenPosition g;
    similarity(n.x0, n.y0, 3.0f, 0, qx, qy, 0, 0, &g.x, &g.y);
    g.visible = true;
    tripled[n.id] = g;
  }
  ck_assert(taptr::scene_displacement(neighbours, tripled, qx, qy, &dx, &dy));
  ck_assert(taptr::median_displacement(neighbours, tripled, &mx, &my));
  ck_assert_float_eq(dx, mx);
  ck_assert_float_eq(dy, my);
  ck_assert_msg(std::fabs(mx) > 1.0f, "the zoom about the point moves its median: the case tests nothing");
  // None given with a finite position: no hypothesis.
  for (auto& [id, g] : now) g.x = std::nanf("");
  ck_assert(!taptr::scene_displacement(neighbours, now, qx, qy, &dx, &dy));
  ck_assert(!taptr::scene_displacement(neighbours, {}, qx, qy, &dx, &dy));
}
END_TEST

TAPTR_TEST(test_lost_point_found_under_a_zoom) {
  // The camera zooms in about the frame's centre, 1 % a frame; the point's
  // neighbours are all on its right. The model drags the point 3 px a frame
  // to the right from frame 3. With the scene fit it is found where it is;
  // with the median shift, the hypothesis falls short by more than the search.
  const float qx = 30, qy = 32, cx = 56, cy = 32;
  auto scale = [](int64_t t) { return 1.0f + 0.01f * static_cast<float>(t); };
  auto zoomed = [&](int64_t t) { return taptr_test::zoomed_background(kH, kW, cx, cy, scale(t)); };
  for (bool fit : {true, false}) {
    taptr::ReacquisitionOptions o;
    o.scene_fit = fit;
    taptr::Reacquisition reacquisition(o);
    for (int64_t t = 0; t <= 15; ++t) {
      std::vector<taptr::ReacquisitionPoint> pts;
      for (int64_t k = 0; k < 16; ++k) {
        const float x0 = qx + 12 + 2 * k, y0 = qy + (k % 2 ? 1.0f : -1.0f) * (4 + k);
        float x = 0, y = 0;
        similarity(x0, y0, scale(t), 0, cx, cy, 0, 0, &x, &y);
        auto p = point(10 + k, x0, y0, x, y);
        p.changeable = false;
        pts.push_back(p);
      }
      float tx = 0, ty = 0;
      similarity(qx, qy, scale(t), 0, cx, cy, 0, 0, &tx, &ty);
      const float drag = t > 3 ? 3.0f * static_cast<float>(t - 3) : 0.0f;
      pts.push_back(point(1, qx, qy, tx + drag, ty));
      reacquisition.track_frame(t, zoomed(t), pts);
      const auto& p = by_id(pts, 1);
      // The median shift is off by 0.27 px a frame (the zoom times the 27 px
      // between the point and its neighbours' median): beyond the search and
      // 1 px more from frame 12.
      if (t < 10) continue;
      if (fit) {
        ck_assert_msg(p.reacquired, "frame %lld: not found under the zoom", (long long)t);
        ck_assert_float_eq_tol(p.x, tx, 1e-2);
        ck_assert_float_eq_tol(p.y, ty, 1e-2);
      } else if (t >= 12) {
        ck_assert_msg(std::hypot(p.x - tx, p.y - ty) > 1.0f,
                      "frame %lld: the median shift finds it too: the case tests nothing", (long long)t);
      }
    }
  }
}
END_TEST

TAPTR_TEST(test_what_is_left_alone) {
  // The same drag as above, each time with one thing missing.
  auto run = [&](auto&& change, const char* what) {
    taptr::Reacquisition reacquisition;
    for (int64_t t = 0; t <= kLastFrame; ++t) {
      std::vector<taptr::ReacquisitionPoint> pts = background_points();
      const float dragged_x = kDraggedX + (t > 5 ? kBoxSpeed * static_cast<float>(t - 5) : 0.0f);
      pts.push_back(point(1, kDraggedX, kDraggedY, dragged_x, kDraggedY));
      torch::Tensor image = frame(t);
      if (!change(t, pts, image)) continue;
      reacquisition.track_frame(t, image, pts);
      for (const auto& p : pts) ck_assert_msg(!p.reacquired, "frame %lld: %s, and it was changed", (long long)t, what);
    }
  };
  // No neighbours: no other point is given.
  run([](int64_t, std::vector<taptr::ReacquisitionPoint>& pts, torch::Tensor&) {
    pts.erase(pts.begin(), pts.end() - 1);
    return true;
  }, "no neighbours");
  // Neighbours queried after the point's query frame are not taken.
  run([](int64_t, std::vector<taptr::ReacquisitionPoint>& pts, torch::Tensor&) {
    for (auto& p : pts)
      if (p.id >= 100) p.query_frame = 1;
    return true;
  }, "neighbours queried later");
  // Neighbours occluded at the query frame are not taken.
  run([](int64_t t, std::vector<taptr::ReacquisitionPoint>& pts, torch::Tensor&) {
    for (auto& p : pts)
      if (p.id >= 100) {
        p.visible = t != 0;
        p.query_frame = -1;  // queried before, so that their visibility counts
      }
    return true;
  }, "neighbours occluded at the query frame");
  // The point joined after its query frame: it has no query patch.
  run([](int64_t t, std::vector<taptr::ReacquisitionPoint>&, torch::Tensor&) { return t > 0; }, "joined late");
  // A flat query patch says nothing.
  run([](int64_t t, std::vector<taptr::ReacquisitionPoint>&, torch::Tensor& image) {
    if (t == 0) image.slice(0, kDraggedY - 6, kDraggedY + 7).slice(1, kDraggedX - 6, kDraggedX + 7).fill_(100.0f);
    return true;
  }, "flat query patch");
  // A point the tracker keeps near its place: every place searched (within 2 px
  // of the scene's hypothesis in x and y, here the query position) is within 4 px of it.
  run([](int64_t, std::vector<taptr::ReacquisitionPoint>& pts, torch::Tensor&) {
    pts.back().x = std::min(pts.back().x, kDraggedX + 0.8f);
    return true;
  }, "within 4 px of every place searched");
  // Non-finite positions change nothing and break nothing.
  run([](int64_t t, std::vector<taptr::ReacquisitionPoint>& pts, torch::Tensor&) {
    if (t > 0) pts.back().x = std::nanf("");
    return true;
  }, "not finite");
}
END_TEST

TAPTR_TEST(test_bad_options_and_images) {
  for (auto set : std::vector<void (*)(taptr::ReacquisitionOptions&)>{
           [](taptr::ReacquisitionOptions& o) { o.neighbours = 0; },
           [](taptr::ReacquisitionOptions& o) { o.half_window = 0; },
           [](taptr::ReacquisitionOptions& o) { o.search_radius = -1; },
           [](taptr::ReacquisitionOptions& o) { o.min_similarity = 1.5f; },
           [](taptr::ReacquisitionOptions& o) { o.min_similarity = std::nanf(""); },
           [](taptr::ReacquisitionOptions& o) { o.min_distance = -1; },
           [](taptr::ReacquisitionOptions& o) { o.min_distance = INFINITY; }}) {
    taptr::ReacquisitionOptions o;
    set(o);
    ck_assert(throws([&] { taptr::Reacquisition bad(o); }));
  }
  taptr::Reacquisition reacquisition;
  std::vector<taptr::ReacquisitionPoint> pts = background_points();
  ck_assert(throws([&] { reacquisition.track_frame(0, torch::zeros({kH, kW}, torch::kUInt8), pts); }));
  ck_assert(throws([&] { reacquisition.track_frame(0, torch::zeros({1, kH, kW}), pts); }));
  ck_assert(throws([&] { reacquisition.track_frame(0, torch::zeros({1, kW}), pts); }));
}
END_TEST

int main() {
  torch::set_num_threads(1);
  return taptr_test::run_cases("reacquisition", {{"reacquisition", 0, false}});
}
