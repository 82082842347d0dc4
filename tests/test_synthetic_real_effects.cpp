// The synthetic generator's effects of real footage (docs/synthetic-data.md):
// all off by default and then the clips of before; first-visible queries;
// motion blur with the truth at the frame time; JPEG artefacts; still-camera
// clips with crossing objects; the training options that turn them on.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include <torch/version.h>

#include "taptr/io/json.h"
#include "taptr/runtime/error.h"
#include "taptr/synthetic/render.h"
#include "taptr/synthetic/video.h"
#include "taptr/training/trainer.h"
#include "test_common.h"
#include "test_configs.h"

namespace {

using taptr_test::same;
using taptr_test::small_synthetic_options;

uint64_t fnv(uint64_t h, const torch::Tensor& t) {
  auto c = t.contiguous();
  const uint8_t* p = static_cast<const uint8_t*>(c.data_ptr());
  for (int64_t i = 0; i < static_cast<int64_t>(c.nbytes()); ++i) h = (h ^ p[i]) * 1099511628211ull;
  return h;
}

double mean_abs_diff(const torch::Tensor& a, const torch::Tensor& b) {
  return (a.to(torch::kFloat32) - b.to(torch::kFloat32)).abs().mean().item<double>();
}

double max_abs_diff(const torch::Tensor& a, const torch::Tensor& b) {
  return (a.to(torch::kFloat32) - b.to(torch::kFloat32)).abs().max().item<double>();
}

bool refused_naming(const taptr::SyntheticVideoOptions& o, const std::string& name) {
  try {
    taptr::validate_synthetic_options(o);
  } catch (const taptr::Error& e) {
    return std::string(e.what()).find(name) != std::string::npos;
  }
  return false;
}

}  // namespace

// With the new options at their defaults the clips are those of the
// generator before they existed: a hash of four clips (video and every
// truth tensor) made by that generator (commit f5da030, Debian's LibTorch 1.13).
TAPTR_TEST_IN("golden", test_defaults_give_the_old_clips) {
  uint64_t h = 1469598103934665603ull;
  for (uint64_t seed : {1, 2, 3, 4}) {
    auto o = small_synthetic_options();
    if (seed == 4) o.frames = 30, o.height = 96, o.width = 96, o.photometric = false;
    const auto v = taptr::generate_synthetic_video(o, seed);
    for (const auto* t : {&v.video, &v.queries, &v.tracks, &v.occluded, &v.point_layer, &v.visible_layer}) h = fnv(h, *t);
    for (const char* key : {"synthetic.motion_exposure", "synthetic.jpeg_quality", "synthetic.crossing",
                            "synthetic.first_visible_query_fraction", "synthetic.texture_bank_fraction"})
      ck_assert_msg(v.metadata.count(key) == 0, "%s in a default clip", key);
  }
#if defined(TORCH_VERSION_MAJOR) && TORCH_VERSION_MAJOR == 1 && TORCH_VERSION_MINOR == 13
  constexpr uint64_t kOldClipsHash = 0xc5bbfb1a3f8b9845ull;
  ck_assert_msg(h == kOldClipsHash, "clips with default options changed: hash 0x%016llx", (unsigned long long)h);
#else
  taptr_test::skip("test_defaults_give_the_old_clips: the golden hash is of Debian's LibTorch 1.13 (its random "
                   "generators); this is LibTorch " TORCH_VERSION ", hash 0x" + [&] {
                     char b[17];
                     std::snprintf(b, sizeof b, "%016llx", (unsigned long long)h);
                     return std::string(b);
                   }() + " not compared");
#endif
}
END_TEST

// first_visible_query_fraction = 1: every query is at its track's first
// visible frame; most are after frame 0, both emerging from behind a nearer
// layer and entering the view.
TAPTR_TEST_IN("core", test_first_visible_queries) {
  int64_t later = 0, total = 0, emerging = 0, entering = 0;
  for (uint64_t seed = 1; seed <= 6; ++seed) {
    auto o = small_synthetic_options();
    o.frames = 16;
    o.first_visible_query_fraction = 1;
    const auto v = taptr::generate_synthetic_video(o, seed);
    const int64_t N = o.points;
    auto q = v.queries.accessor<float, 2>();
    auto oc = v.occluded.accessor<bool, 2>();
    auto tr = v.tracks.accessor<float, 3>();
    for (int64_t n = 0; n < N; ++n) {
      const int64_t t = static_cast<int64_t>(q[n][0]);
      ck_assert_msg(!oc[n][t], "seed %llu point %lld: occluded at its query frame", (unsigned long long)seed, (long long)n);
      for (int64_t b = 0; b < t; ++b)
        ck_assert_msg(oc[n][b], "seed %llu point %lld: visible at %lld, before its query frame %lld", (unsigned long long)seed,
                      (long long)n, (long long)b, (long long)t);
      ++total;
      if (t > 0) {
        ++later;
        const double x = tr[n][t - 1][0], y = tr[n][t - 1][1];
        const bool outside = x < 0 || y < 0 || x > o.width - 1 || y > o.height - 1;
        ++(outside ? entering : emerging);
      }
    }
    // ck_assert_str_eq keeps the pointers past the statement: no temporaries.
    const std::string later_count = std::to_string(
        [&] { int64_t c = 0; for (int64_t n = 0; n < N; ++n) c += q[n][0] > 0; return c; }());
    ck_assert_str_eq(v.metadata.at("synthetic.first_visible_later").c_str(), later_count.c_str());
  }
  ck_assert_msg(later * 2 > total, "only %lld of %lld first-visible queries after frame 0", (long long)later, (long long)total);
  ck_assert_msg(emerging > 20 && entering > 20, "emerging %lld, entering %lld", (long long)emerging, (long long)entering);

  // A share: the others keep the usual procedure (most at frame 0, visible there).
  auto o = small_synthetic_options();
  o.frames = 16;
  o.late_start_fraction = 0;
  o.first_visible_query_fraction = 0.5;
  const auto v = taptr::generate_synthetic_video(o, 3);
  const int64_t n_later = (v.queries.select(1, 0) > 0).sum().item<int64_t>();
  ck_assert_msg(n_later > 0 && n_later <= o.points / 2, "%lld later queries", (long long)n_later);
  // Deterministic.
  ck_assert(same(v.queries, taptr::generate_synthetic_video(o, 3).queries));
}
END_TEST

// Motion blur changes the pixels of a moving scene, not its truth; on a
// still camera without objects it changes nothing (up to float rounding).
TAPTR_TEST_IN("core", test_motion_blur) {
  auto o = small_synthetic_options();
  o.still_camera_fraction = 0;
  auto blurred = o;
  blurred.motion_blur = true;
  for (uint64_t seed : {1, 2}) {
    const auto a = taptr::generate_synthetic_video(o, seed), b = taptr::generate_synthetic_video(blurred, seed);
    ck_assert(same(a.queries, b.queries) && same(a.tracks, b.tracks) && same(a.occluded, b.occluded));
    ck_assert(same(a.visible_layer, b.visible_layer) && same(a.point_layer, b.point_layer));
    ck_assert(b.metadata.count("synthetic.motion_exposure") == 1);
    ck_assert_msg(mean_abs_diff(a.video, b.video) > 0.5, "seed %llu: blur changed the video by %g", (unsigned long long)seed,
                  mean_abs_diff(a.video, b.video));
  }
  o.still_camera_fraction = 1;
  o.min_objects = o.max_objects = 0;
  blurred = o;
  blurred.motion_blur = true;
  const auto a = taptr::generate_synthetic_video(o, 5), b = taptr::generate_synthetic_video(blurred, 5);
  ck_assert(same(a.tracks, b.tracks));
  ck_assert_msg(max_abs_diff(a.video, b.video) <= 1.0, "still scene changed by %g", max_abs_diff(a.video, b.video));
  // Still camera: a background point stays where it is.
  ck_assert_msg((b.tracks - b.tracks.narrow(1, 0, 1)).abs().max().item<double>() < 1e-3, "the still camera moved");
}
END_TEST

// JPEG artefacts: deterministic, bounded (libjpeg itself changes these clips of
// pixel-fine colour detail by about 20 levels on average at quality 30, 12 at
// 90, mostly chroma), stronger at lower quality; at
// quality 100 a smooth image passes almost unchanged.
TAPTR_TEST_IN("core", test_jpeg_artefacts) {
  auto o = small_synthetic_options();
  const auto clip = taptr::generate_synthetic_video(o, 4);
  const auto q30 = taptr::jpeg_artefacts(clip.video, 30), q90 = taptr::jpeg_artefacts(clip.video, 90);
  ck_assert(q30.sizes() == clip.video.sizes() && q30.scalar_type() == torch::kUInt8);
  ck_assert(same(q30, taptr::jpeg_artefacts(clip.video, 30)));
  const double d30 = mean_abs_diff(q30, clip.video), d90 = mean_abs_diff(q90, clip.video);
  ck_assert_msg(d30 > 1.0 && d30 < 30.0, "quality 30 changed the frames by %g on average", d30);
  ck_assert_msg(d90 > 0.2 && d90 < d30, "quality 90: %g, quality 30: %g", d90, d30);
  // The 8x8 block grid shows: differences across block borders grow more than inside blocks.
  auto col = [](const torch::Tensor& v, int64_t x) { return v.select(2, x).to(torch::kFloat32); };
  double across = 0, inside = 0;
  for (int64_t x = 7; x + 1 < o.width; x += 8) {
    across += (col(q30, x + 1) - col(q30, x)).abs().mean().item<double>() - (col(clip.video, x + 1) - col(clip.video, x)).abs().mean().item<double>();
    inside += (col(q30, x - 3) - col(q30, x - 4)).abs().mean().item<double>() - (col(clip.video, x - 3) - col(clip.video, x - 4)).abs().mean().item<double>();
  }
  ck_assert_msg(across > inside, "block borders %g, inside %g", across, inside);
  // A smooth gradient (odd size) at quality 100.
  auto ramp = torch::arange(0, 45, torch::kFloat32).mul(4).view({1, 1, 45, 1}).expand({2, 37, 45, 3}).clone();
  ramp.select(3, 1).add_(torch::arange(0, 37, torch::kFloat32).mul(3).view({1, 37, 1}));
  const auto smooth = ramp.clamp(0, 255).to(torch::kUInt8);
  ck_assert_msg(max_abs_diff(taptr::jpeg_artefacts(smooth, 100), smooth) <= 4, "quality 100: %g",
                max_abs_diff(taptr::jpeg_artefacts(smooth, 100), smooth));
  // Through the options: the video changes, the truth does not.
  auto oj = o;
  oj.jpeg_artefacts = true;
  const auto j = taptr::generate_synthetic_video(oj, 4);
  ck_assert(same(j.tracks, clip.tracks) && same(j.occluded, clip.occluded) && same(j.queries, clip.queries));
  ck_assert(mean_abs_diff(j.video, clip.video) > 0.2);
  const double quality = std::stod(j.metadata.at("synthetic.jpeg_quality"));
  ck_assert(quality >= 30 && quality <= 95);
}
END_TEST

namespace {

// Crossing clips of 16 frames with at most two objects.
taptr::SyntheticVideoOptions crossing_options() {
  auto o = small_synthetic_options();
  o.frames = 16;
  o.crossing_clip_fraction = 1;
  o.min_objects = 0, o.max_objects = 2;
  return o;
}

// How far points travel from the first frame to the last: the farthest
// background point, and the nearest object's least travelled point
// (infinite without objects).
struct Travel {
  double background = 0, nearest_object = INFINITY;
};

Travel travel(const taptr::SyntheticVideo& v) {
  const int64_t objects = std::stoll(v.metadata.at("synthetic.objects")), T = v.tracks.size(1);
  auto pl = v.point_layer.accessor<int64_t, 1>();
  auto tr = v.tracks.accessor<float, 3>();
  Travel t;
  for (int64_t n = 0; n < v.tracks.size(0); ++n) {
    const double d = std::hypot(tr[n][T - 1][0] - tr[n][0][0], tr[n][T - 1][1] - tr[n][0][1]);
    if (pl[n] == 0) t.background = std::max(t.background, d);
    if (objects > 0 && pl[n] == objects) t.nearest_object = std::min(t.nearest_object, d);
  }
  return t;
}

// Of 20 clips, how many have metadata `key` "1".
int clips_with(const taptr::SyntheticVideoOptions& o, const char* key) {
  int n = 0;
  for (uint64_t seed = 1; seed <= 20; ++seed) n += taptr::generate_synthetic_video(o, seed).metadata.at(key) == "1";
  return n;
}

}  // namespace

// Crossing clips: a still camera, and the nearest object crosses the view.
TAPTR_TEST_IN("core", test_crossing_clips) {
  auto o = crossing_options();
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    const auto v = taptr::generate_synthetic_video(o, seed);
    ck_assert_str_eq(v.metadata.at("synthetic.crossing").c_str(), "1");
    const int64_t objects = std::stoll(v.metadata.at("synthetic.objects"));
    ck_assert(objects >= 1 && objects <= 2);
    const Travel t = travel(v);
    ck_assert_msg(t.background < 1e-3, "seed %llu: the camera moved", (unsigned long long)seed);
    // The nearest object travels a good part of the view.
    ck_assert_msg(t.nearest_object > 0.25 * o.width, "seed %llu: a crossing object moved %g px", (unsigned long long)seed,
                  t.nearest_object);
  }
  o.crossing_clip_fraction = 0.5;
  const int crossing = clips_with(o, "synthetic.crossing");
  ck_assert_msg(crossing > 3 && crossing < 17, "%d of 20 clips crossing", crossing);
}
END_TEST

// Ground clips: crossing clips over a low-texture background, far less
// textured than the usual ones; other clips unchanged by the option.
TAPTR_TEST_IN("core", test_ground_crossings) {
  auto o = small_synthetic_options();
  o.frames = 8;
  o.crossing_clip_fraction = 1;
  o.min_objects = 0, o.max_objects = 1;
  auto g = o;
  g.ground_crossing_fraction = 1;
  double ground_grad = 0, usual_grad = 0;
  for (uint64_t seed = 1; seed <= 6; ++seed) {
    const auto v = taptr::generate_synthetic_video(g, seed);
    ck_assert_str_eq(v.metadata.at("synthetic.ground").c_str(), "1");
    const auto u = taptr::generate_synthetic_video(o, seed);
    ck_assert(u.metadata.count("synthetic.ground") == 0);
    // Mean absolute horizontal gradient of the background pixels of frame 0.
    auto grad = [](const taptr::SyntheticVideo& c) {
      auto f = c.video[0].to(torch::kFloat32).mean(-1);
      auto bg = (c.visible_layer[0] == 0).to(torch::kFloat32);
      auto d = (f.narrow(1, 1, f.size(1) - 1) - f.narrow(1, 0, f.size(1) - 1)).abs();
      auto m = bg.narrow(1, 1, f.size(1) - 1) * bg.narrow(1, 0, f.size(1) - 1);
      return (d * m).sum().item<double>() / std::max(1.0, m.sum().item<double>());
    };
    ground_grad += grad(v), usual_grad += grad(u);
  }
  ck_assert_msg(ground_grad < 0.5 * usual_grad, "ground %g against usual %g grey levels per pixel", ground_grad / 6, usual_grad / 6);
  g.ground_crossing_fraction = 0.5;
  const int ground = clips_with(g, "synthetic.ground");
  ck_assert_msg(ground > 3 && ground < 17, "%d of 20 clips over ground", ground);
  g.ground_crossing_fraction = 1.5;
  ck_assert(refused_naming(g, "ground_crossing_fraction"));
}
END_TEST

// Moving crossings: crossing clips whose camera moves after all; the
// crossing objects still cross the view, and the option draws nothing
// from the other clips.
TAPTR_TEST_IN("core", test_moving_crossings) {
  const auto o = crossing_options();
  auto m = o;
  m.moving_crossing_fraction = 1;
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    const auto v = taptr::generate_synthetic_video(m, seed);
    ck_assert_str_eq(v.metadata.at("synthetic.crossing").c_str(), "1");
    ck_assert_str_eq(v.metadata.at("synthetic.moving_crossing").c_str(), "1");
    const Travel t = travel(v);
    ck_assert_msg(t.background > 1, "seed %llu: the background moved at most %g px", (unsigned long long)seed,
                  t.background);
    ck_assert_msg(t.nearest_object > 0.25 * m.width, "seed %llu: a crossing object moved %g px", (unsigned long long)seed,
                  t.nearest_object);
    ck_assert(taptr::generate_synthetic_video(o, seed).metadata.count("synthetic.moving_crossing") == 0);
  }
  // Clips that are not crossing clips are the same with and without the option.
  auto n = small_synthetic_options();
  n.frames = 8;
  auto nm = n;
  nm.moving_crossing_fraction = 1;
  for (uint64_t seed = 1; seed <= 3; ++seed)
    ck_assert(torch::equal(taptr::generate_synthetic_video(n, seed).video, taptr::generate_synthetic_video(nm, seed).video));
  m.moving_crossing_fraction = 0.5;
  const int moving = clips_with(m, "synthetic.moving_crossing");
  ck_assert_msg(moving > 3 && moving < 17, "%d of 20 crossing clips moving", moving);
  m.moving_crossing_fraction = -0.5;
  ck_assert(refused_naming(m, "moving_crossing_fraction"));
}
END_TEST

TAPTR_TEST_IN("core", test_options) {
  auto o = small_synthetic_options();
  o.first_visible_query_fraction = 1.5;
  ck_assert(refused_naming(o, "first_visible_query_fraction"));
  o = small_synthetic_options();
  o.crossing_clip_fraction = -0.1;
  ck_assert(refused_naming(o, "crossing_clip_fraction"));
  o = small_synthetic_options();
  taptr::enable_real_effects(o);
  ck_assert(o.motion_blur && o.jpeg_artefacts && o.crossing_clip_fraction > 0);
  o.first_visible_query_fraction = 0.3;
  o.frames = 1;  // no frame after the first: every query at 0
  const auto v = taptr::generate_synthetic_video(o, 1);
  ck_assert((v.queries.select(1, 0) == 0).all().item<bool>());
  // The training options carry them through trainer.json.
  taptr::TrainOptions t;
  t.texture_fraction = 0.85;
  t.real_effects = true;
  t.first_visible_queries = 0.4;
  t.ground_crossings = 0.6;
  t.crossing_clips = 0.15;
  t.still_camera_clips = 0.05;
  t.moving_crossings = 0.45;
  const auto back = taptr::TrainOptions::from_json(taptr::Json::parse(t.to_json().dump()));
  ck_assert(back.texture_fraction == 0.85 && back.real_effects && back.first_visible_queries == 0.4 &&
            back.ground_crossings == 0.6 && back.crossing_clips == 0.15 && back.still_camera_clips == 0.05 &&
            back.moving_crossings == 0.45);
  // Older trainer.json files (without the keys) read as the defaults.
  taptr::Json j = taptr::Json::object();
  const taptr::Json full = t.to_json();
  for (const auto& [key, value] : full.as_object())
    if (key != "texture_fraction" && key != "real_effects" && key != "first_visible_queries" && key != "ground_crossings" &&
        key != "crossing_clips" && key != "still_camera_clips" && key != "moving_crossings")
      j[key] = value;
  const auto old = taptr::TrainOptions::from_json(j);
  ck_assert(old.texture_fraction == 0.5 && !old.real_effects && old.first_visible_queries == 0 && old.ground_crossings == 0 &&
            old.crossing_clips == 0.3 && old.still_camera_clips == 0.15 && old.moving_crossings == 0);
}
END_TEST

int main() {
  torch::set_num_threads(1);
  return taptr_test::run_cases("synthetic-real-effects", {
    // Its own case (meson test synthetic-real-effects-golden): SKIP on
    // another LibTorch than the hash's.
    {"golden", 120, false, "golden"},
    {"core", 120, false},
  });
}
