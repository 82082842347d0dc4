// VisibilityCheck on a scene whose visibility is known: a textured background
// that a textured box covers from frame 1 on, a flat band, and points whose
// model visibility is uncertain, sure, or at the query frame.
#include <cmath>
#include <functional>
#include <vector>

#include "taptr/runtime/error.h"
#include "taptr/tracking/visibility_check.h"
#include "test_common.h"

namespace {

const int64_t kH = 64, kW = 96;
const float kBoxLeft = 60, kFlatTop = 50;  // the box covers x >= kBoxLeft from frame 1; y >= kFlatTop is flat

double background(double x, double y) {
  return 128 + 40 * std::sin(0.31 * x + 0.11 * y) + 35 * std::cos(0.07 * x - 0.45 * y + 1.0) +
         25 * std::sin(0.52 * x + 0.38 * y + 2.0);
}
double box_texture(double x, double y) { return 90 + 60 * std::sin(1.3 * x - 0.2 * y) + 40 * std::cos(0.15 * x + 0.9 * y); }

torch::Tensor frame(int64_t t) {
  auto g = torch::zeros({kH, kW}, torch::kFloat32);
  auto a = g.accessor<float, 2>();
  for (int64_t y = 0; y < kH; ++y)
    for (int64_t x = 0; x < kW; ++x)
      a[y][x] = static_cast<float>(y >= kFlatTop ? 100.0 : t >= 1 && x >= kBoxLeft ? box_texture(x, y) : background(x, y));
  return g;
}

taptr::VisibilityPoint point(int64_t id, float x, float y, float visibility, int64_t frames_since_query) {
  taptr::VisibilityPoint p;
  p.id = id;
  p.x = p.query_x = x;
  p.y = p.query_y = y;
  p.visibility = visibility;
  p.frames_since_query = frames_since_query;
  return p;
}

// Frame 0 is every point's query frame; frame 1 gives them the visibilities of `v`.
std::vector<taptr::VisibilityPoint> check(const std::vector<taptr::VisibilityPoint>& at1) {
  taptr::VisibilityCheck c;
  std::vector<taptr::VisibilityPoint> at0;
  for (auto p : at1) {
    p.frames_since_query = 0;
    p.visibility = 1;
    at0.push_back(p);
  }
  c.check_frame(frame(0), at0);
  for (const auto& p : at0) ck_assert_msg(!p.changed && p.visibility == 1, "point %ld changed at its query frame", (long)p.id);
  auto v = at1;
  c.check_frame(frame(1), v);
  return v;
}

}  // namespace

// Uncertain points take the side their patch says, mirrored about 0.5; sure
// ones, flat patches and frames at the query stay as the model gave them.
TAPTR_TEST(test_uncertain_points_take_their_patch_side) {
  auto v = check({point(1, 20, 20, 0.4f, 1),     // seen, called occluded: revealed
                  point(2, 70, 20, 0.55f, 1),    // under the box, called visible: hidden
                  point(3, 20, 30, 0.2f, 1),     // seen, but the model is sure it is occluded
                  point(4, 75, 30, 0.9f, 1),     // under the box, but the model is sure it is visible
                  point(5, 30, 57, 0.45f, 1),    // flat: says nothing
                  point(6, 70, 40, 0.45f, 1),    // under the box, called occluded: stays
                  point(7, 30, 40, 0.58f, 1),    // seen, called visible: stays
                  point(8, 40, 20, 0.5f, 1)});   // exactly 0.5 and seen: just past it
  ck_assert(v[0].changed && std::fabs(v[0].visibility - 0.6f) < 1e-6);
  ck_assert(v[1].changed && std::fabs(v[1].visibility - 0.45f) < 1e-6);
  for (int i : {2, 3, 4, 5, 6}) ck_assert_msg(!v[i].changed, "point %ld changed", (long)v[i].id);
  ck_assert(v[2].visibility == 0.2f && v[3].visibility == 0.9f && v[4].visibility == 0.45f);
  ck_assert(v[7].changed && v[7].visibility > 0.5f && v[7].visibility < 0.5001f);
}
END_TEST

// A point is judged against its own query patch only: one not seen at its
// query frame, or forgotten (not given for a frame), is left alone; a point
// dragged off its place is hidden where its patch is not.
TAPTR_TEST(test_query_patches_are_the_points_own) {
  taptr::VisibilityCheck c;
  std::vector<taptr::VisibilityPoint> at0{point(1, 20, 20, 1, 0), point(2, 30, 20, 1, 0)};
  c.check_frame(frame(0), at0);
  // Point 1 missing at frame 1 is forgotten; point 3 joined without its query frame.
  std::vector<taptr::VisibilityPoint> at1{point(2, 30, 20, 0.55f, 1), point(3, 20, 20, 0.4f, 1)};
  c.check_frame(frame(1), at1);
  ck_assert(!at1[0].changed && !at1[1].changed);
  std::vector<taptr::VisibilityPoint> at2{point(1, 20, 20, 0.4f, 2), point(2, 30, 20, 0.55f, 2)};
  at2[1].x = 44;  // reported 14 px off its place, on other background
  at2[1].y = 8;
  c.check_frame(frame(2), at2);
  ck_assert_msg(!at2[0].changed, "a forgotten point was judged");
  ck_assert_msg(at2[1].changed && at2[1].visibility < 0.5f, "a point reported off its place stays visible");
}
END_TEST

TAPTR_TEST(test_bad_options_and_frames_are_refused) {
  auto refused = [](const std::function<void()>& f) {
    try {
      f();
    } catch (const taptr::Error&) {
      return true;
    }
    return false;
  };
  taptr::VisibilityCheckOptions o;
  o.uncertain_low = 0.6f;
  ck_assert(refused([&] { taptr::VisibilityCheck c(o); }));
  o = {};
  o.hide_similarity = 0.9f;
  o.reveal_similarity = 0.5f;
  ck_assert(refused([&] { taptr::VisibilityCheck c(o); }));
  o = {};
  o.half_window = 0;
  ck_assert(refused([&] { taptr::VisibilityCheck c(o); }));
  taptr::VisibilityCheck c;
  std::vector<taptr::VisibilityPoint> v{point(1, 20, 20, 1, 0)};
  ck_assert(refused([&] { c.check_frame(torch::zeros({kH, kW}, torch::kFloat64), v); }));
  ck_assert(refused([&] { c.check_frame(torch::zeros({1, kW}, torch::kFloat32), v); }));
}
END_TEST

int main() {
  torch::set_num_threads(1);
  return taptr_test::run_cases("visibility-check", {{"visibility-check", 0, false}});
}
