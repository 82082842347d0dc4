// The taptr element's tracking session on its own (no pipeline): ids, held
// items, edits, cuts, flushes, and its tracks against the online tracker's.
// LibTorch before check.h, whose fail() macro breaks the standard headers.
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "taptr/io/model_file.h"
#include "taptr/runtime/error.h"
#include "taptr/tracking/online_tracker.h"
#include "tracking_session.h"
#include "../test_common.h"

#include <check.h>

using gsttaptr::ConfiguredPoints;
using gsttaptr::HeldItem;
using gsttaptr::QueryPoint;
using gsttaptr::TrackingSession;

namespace {

constexpr int kSize = 64;  // model input and frame size

taptr::TaptrModel& model() {
  static taptr::TaptrModel m = [] {
    const char* d = std::getenv("TAPTR_TEST_DATA");
    return taptr::load_model_file(std::string(d ? d : "tests/data") + "/official-v1/tiny-r18.weights.safetensors");
  }();
  return m;
}

std::unique_ptr<taptr::OnlineTracker> make_tracker() {
  taptr::OnlineOptions o;
  o.input_height = o.input_width = kSize;
  return std::make_unique<taptr::OnlineTracker>(model(), o);
}

std::unique_ptr<TrackingSession> make_session(const ConfiguredPoints& points) {
  return std::make_unique<TrackingSession>(make_tracker(), kSize, kSize, points, 1, true);
}

// Frame t of a smooth pattern moving right and down, uint8 [size, size, 3].
torch::Tensor frame(int64_t t, int64_t h = kSize, int64_t w = kSize) {
  torch::manual_seed(7);
  auto base = torch::rand({1, 3, 12, 12});
  auto big = torch::upsample_bilinear2d(base, {h + 40, w + 40}, false);
  auto crop = big.narrow(2, t % 40, h).narrow(3, (2 * t) % 40, w)[0].permute({1, 2, 0});
  return (crop * 255).round().to(torch::kUInt8).contiguous();
}

// Payloads are numbers.
void* payload(intptr_t n) { return reinterpret_cast<void*>(n); }
intptr_t number(const HeldItem& it) { return reinterpret_cast<intptr_t>(it.payload); }

// Gives frame t to the session (tracked or passed) and collects what is ready.
void feed(TrackingSession& s, int64_t t, std::vector<HeldItem>& out, intptr_t tag) {
  if (s.prepare_frame())
    s.push_frame(payload(tag), frame(t), torch::Tensor(), t);
  else
    s.pass_frame(payload(tag));
  for (auto& it : s.take_ready()) out.push_back(std::move(it));
}

// A cut, and what became ready.
void cut_and_collect(TrackingSession& s, std::vector<HeldItem>& out) {
  s.cut();
  for (auto& it : s.take_ready()) out.push_back(std::move(it));
}

// A session with these configured points, its frame size known.
std::unique_ptr<TrackingSession> started_session(const std::vector<QueryPoint>& listed) {
  ConfiguredPoints c;
  c.listed = listed;
  auto s = make_session(c);
  s->set_frame_size(kSize, kSize);
  return s;
}

const gsttaptr::FramePoint* find_point(const HeldItem& it, uint32_t id) {
  for (const auto& p : it.points)
    if (p.id == id) return &p;
  return nullptr;
}

}  // namespace

TAPTR_TEST(test_configured_points_take_the_first_ids) {
  ConfiguredPoints c;
  c.listed = {{0, 10, 12}, {0, 30, 40}};
  c.grid_size = 2;
  c.from_file = {{3, 5, 6}};
  auto s = make_session(c);
  // Added before any frame: pixels of the first frame, after the configured ids.
  std::string why;
  ck_assert_int_eq(s->add_point(20, 20, &why), 7);
  ck_assert_int_eq(s->add_point(-1, 20, &why), -1);
  ck_assert_msg(why.find("not a position") != std::string::npos, "%s", why.c_str());
  ck_assert(s->remove_point(3));
  ck_assert(!s->remove_point(3));
  ck_assert(!s->remove_point(99));
  s->set_frame_size(kSize, kSize);
  std::vector<HeldItem> out;
  for (int t = 0; t < 8; ++t) feed(*s, t, out, 2 * t);
  ck_assert_int_eq(static_cast<int>(out.size()), 4);  // final mode: frames 0..3 after window 0
  std::vector<uint32_t> ids;
  for (const auto& p : out[0].points) ids.push_back(p.id);
  const std::vector<uint32_t> expected = {0, 1, 2, 4, 5, 6, 7};
  ck_assert_msg(ids == expected, "ids of frame 0 are not 0 1 2 4 5 6 7 (%zu points)", ids.size());
  // The point of the file is queried at frame 3: its query before, tracked from there.
  const auto* p6 = find_point(out[0], 6);
  ck_assert(p6 && !p6->tracking && std::fabs(p6->x - 5) < 1e-3 && std::fabs(p6->y - 6) < 1e-3);
  ck_assert(find_point(out[3], 6)->tracking);
  // Out of the first frame: refused with a warning naming the point.
  ConfiguredPoints outside;
  outside.listed = {{0, 10, 10}, {0, 70, 10}};
  auto s2 = make_session(outside);
  s2->set_frame_size(kSize, kSize);
  std::vector<HeldItem> out2;
  feed(*s2, 0, out2, 0);
  const auto warnings = s2->take_warnings();
  ck_assert_int_eq(static_cast<int>(warnings.size()), 1);
  ck_assert_msg(warnings[0].find("Point 1") != std::string::npos, "%s", warnings[0].c_str());
  ck_assert(!s2->remove_point(1));
}
END_TEST

// The session's tracks are those of the online tracker fed the same frames
// and points with the same ids, however the points came.
TAPTR_TEST(test_tracks_equal_the_online_tracker) {
  ConfiguredPoints c;
  c.listed = {{0, 10, 12}, {5, 30, 40}};
  c.from_file = {{2, 50, 20}};
  auto s = make_session(c);
  s->set_frame_size(kSize, kSize);
  auto tracker = make_tracker();
  tracker->add_point_with_id(2, 2, 50, 20, kSize, kSize);  // in another order: ids decide
  tracker->add_point_with_id(0, 0, 10, 12, kSize, kSize);
  tracker->add_point_with_id(1, 5, 30, 40, kSize, kSize);
  std::vector<HeldItem> out;
  std::map<int64_t, taptr::FrameResult> expected;
  const int T = 21;
  std::string why;
  for (int t = 0; t < T; ++t) {
    if (t == 9) {  // added at run time: queried on the next frame
      ck_assert_int_eq(s->add_point(33, 21, &why), 3);
      tracker->add_point_with_id(3, 9, 33, 21, kSize, kSize);
    }
    feed(*s, t, out, 2 * t);
    for (auto& r : tracker->push(frame(t), t)) expected[r.index] = r;
  }
  cut_and_collect(*s, out);
  for (auto& r : tracker->finish()) expected[r.index] = r;
  ck_assert_int_eq(static_cast<int>(out.size()), T);
  double worst = 0;
  for (const auto& it : out) {
    ck_assert_int_eq(number(it), 2 * static_cast<intptr_t>(it.frame));
    const auto& r = expected.at(static_cast<int64_t>(it.frame));
    ck_assert_int_eq(static_cast<int>(it.points.size()), static_cast<int>(r.points.size()));
    for (size_t k = 0; k < r.points.size(); ++k) {
      ck_assert_int_eq(it.points[k].id, static_cast<uint32_t>(r.points[k].id));
      worst = std::max({worst, std::fabs(double(it.points[k].x) - r.points[k].x),
                        std::fabs(double(it.points[k].y) - r.points[k].y),
                        std::fabs(double(it.points[k].visibility) - r.points[k].visibility)});
    }
  }
  ck_assert_msg(worst < 1e-4, "session and tracker differ by %g", worst);
}
END_TEST

// Every item comes back exactly once, in order, whatever happens between.
TAPTR_TEST(test_every_item_leaves_once_in_order) {
  auto s = started_session({{0, 10, 12}});
  std::mt19937 rng(3);
  std::vector<HeldItem> out;
  std::vector<intptr_t> dropped;
  intptr_t next = 0;
  int64_t t = 0;
  std::vector<uint32_t> ids = {0};
  std::string why;
  for (int step = 0; step < 60; ++step) {
    const int what = static_cast<int>(rng() % 12);
    if (what == 0) {
      s->push_event(payload(next++));
    } else if (what == 1) {
      s->cut();
    } else if (what == 2 && step % 5 == 0) {
      for (auto& it : s->flush()) dropped.push_back(number(it));
      t = 0;
    } else if (what == 3) {
      const int64_t id = s->add_point(static_cast<double>(rng() % 60), static_cast<double>(rng() % 60), &why);
      ck_assert_msg(id >= 0, "%s", why.c_str());
      ids.push_back(static_cast<uint32_t>(id));
    } else if (what == 4 && !ids.empty()) {
      ck_assert(s->remove_point(ids.back()));
      ids.pop_back();
    } else if (what == 5 && step % 7 == 0) {
      s->clear_points();
      ids.clear();
    }
    feed(*s, t++, out, next++);
  }
  cut_and_collect(*s, out);
  ck_assert_int_eq(static_cast<int>(s->held()), 0);
  std::vector<intptr_t> seen;
  for (const auto& it : out) seen.push_back(number(it));
  for (intptr_t d : dropped) seen.push_back(d);
  std::sort(seen.begin(), seen.end());
  ck_assert_int_eq(static_cast<int>(seen.size()), static_cast<int>(next));
  for (intptr_t k = 0; k < next; ++k) ck_assert_int_eq(seen[k], k);
  // What left, left in order.
  for (size_t k = 1; k < out.size(); ++k) ck_assert(number(out[k - 1]) < number(out[k]));
}
END_TEST

TAPTR_TEST(test_cut_goes_on_from_the_last_positions) {
  auto s = started_session({{0, 10, 12}, {0, 40, 30}});
  std::vector<HeldItem> out;
  for (int t = 0; t < 10; ++t) feed(*s, t, out, 2 * t);
  cut_and_collect(*s, out);
  ck_assert_int_eq(static_cast<int>(out.size()), 10);
  const HeldItem last = out.back();
  // A new size: the points go on, as fractions of the frame.
  s->set_frame_size(2 * kSize, kSize);
  for (int t = 10; t < 20; ++t) {
    ck_assert(s->prepare_frame());
    s->push_frame(payload(2 * t), frame(t), torch::Tensor(), t);
    for (auto& it : s->take_ready()) out.push_back(std::move(it));
  }
  cut_and_collect(*s, out);
  ck_assert_int_eq(static_cast<int>(out.size()), 20);
  const HeldItem& after = out[10];
  ck_assert_int_eq(static_cast<int>(after.frame), 10);  // the stream's numbering goes on
  ck_assert_int_eq(after.width, 2 * kSize);
  for (uint32_t id : {0u, 1u}) {
    const auto* before = find_point(last, id);
    const auto* now = find_point(after, id);
    ck_assert(before && now && now->tracking);
    // The query of the new tracking is the last position, in the new frame's pixels.
    ck_assert_msg(std::fabs(now->x - before->x * (2 * kSize - 1) / (kSize - 1)) < 1e-3 &&
                      std::fabs(now->y - before->y) < 1e-3,
                  "point %u: (%g, %g) after the cut, (%g, %g) before", id, now->x, now->y, before->x, before->y);
  }
}
END_TEST

TAPTR_TEST(test_flush_starts_every_point_from_its_query) {
  auto s = started_session({{0, 10, 12}, {4, 40, 30}});
  std::vector<HeldItem> out;
  std::string why;
  for (int t = 0; t < 12; ++t) {
    if (t == 6) ck_assert_int_eq(s->add_point(20, 50, &why), 2);
    feed(*s, t, out, 2 * t);
  }
  ck_assert_int_gt(static_cast<int>(s->flush().size()), 0);
  out.clear();
  for (int t = 0; t < 12; ++t) feed(*s, 30 + t, out, 100 + 2 * t);
  cut_and_collect(*s, out);
  ck_assert_int_eq(static_cast<int>(out[0].frame), 0);
  // Point 2 was added at run time: after the flush it is queried on frame 0
  // at its position, not at stream frame 6 of the old numbering.
  const auto* p2 = find_point(out[0], 2);
  ck_assert(p2 && p2->tracking && std::fabs(p2->x - 20) < 1e-3 && std::fabs(p2->y - 50) < 1e-3);
  // Point 1 keeps its configured frame 4.
  ck_assert(!find_point(out[3], 1)->tracking);
  ck_assert(find_point(out[4], 1)->tracking);
  ck_assert(std::fabs(find_point(out[4], 1)->x - 40) < 1e-3);
}
END_TEST

TAPTR_TEST(test_interrupt_stops_until_flush) {
  auto s = started_session({{0, 10, 12}});
  std::vector<HeldItem> out;
  for (int t = 0; t < 3; ++t) feed(*s, t, out, 2 * t);
  s->interrupt();
  ck_assert(s->prepare_frame());
  bool interrupted = false;
  try {
    s->push_frame(payload(6), frame(3), torch::Tensor(), 3);
  } catch (const taptr::Interrupted&) {
    interrupted = true;
  }
  ck_assert(interrupted);
  ck_assert_int_eq(static_cast<int>(s->flush().size()), 4);  // frames 0..3 were held
  for (int t = 0; t < 8; ++t) feed(*s, t, out, 10 + 2 * t);
  ck_assert_int_eq(static_cast<int>(out.size()), 4);
}
END_TEST

TAPTR_TEST(test_without_points_frames_pass) {
  auto s = make_session(ConfiguredPoints{});
  s->set_frame_size(kSize, kSize);
  std::vector<HeldItem> out;
  for (int t = 0; t < 3; ++t) feed(*s, t, out, 2 * t);
  ck_assert_int_eq(static_cast<int>(out.size()), 3);
  for (const auto& it : out) ck_assert(!it.tracked);
  ck_assert(!s->tracking());
  // Cleared while frames are held: they leave with no points.
  std::string why;
  ck_assert_int_ge(s->add_point(5, 5, &why), 0);
  for (int t = 3; t < 6; ++t) feed(*s, t, out, 2 * t);
  ck_assert_int_eq(static_cast<int>(s->held()), 3);
  s->clear_points();
  feed(*s, 6, out, 12);
  ck_assert_int_eq(static_cast<int>(s->held()), 0);
  ck_assert_int_eq(static_cast<int>(out.size()), 7);
  ck_assert(out[3].tracked && out[3].points.empty());
  ck_assert(!out[6].tracked);
}
END_TEST

int main() {
  torch::set_num_threads(1);
  return taptr_test::run_cases("tracking-session", {{"session", 300, false}});
}
