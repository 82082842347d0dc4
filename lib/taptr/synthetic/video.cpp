#include "taptr/synthetic/video.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include "taptr/runtime/error.h"
#include "taptr/synthetic/random.h"
#include "taptr/synthetic/render.h"
#include "taptr/synthetic/scene.h"

namespace taptr {
namespace {

// A point is placed only where its surface shows clearly: its own coverage
// at least kSolid and that of the nearer layers together below kClear.
// It counts as occluded where the nearer layers cover it by half or more.
constexpr double kSolid = 0.99, kClear = 0.01, kHidden = 0.5;

void check_range(const char* name, double v, double lo, double hi) {
  if (!std::isfinite(v) || v < lo || v > hi) {
    char buf[200];
    std::snprintf(buf, sizeof buf, "synthetic video: %s must be in [%g, %g], got %g", name, lo, hi, v);
    throw Error(buf);
  }
}

// Coverage of (x, y) at frame t by the layers nearer than `layer`.
double nearer_coverage(const Scene& s, size_t layer, int64_t t, double x, double y) {
  double keep = 1.0;
  for (size_t k = layer + 1; k < s.layers.size() && keep > 0; ++k) keep *= 1.0 - s.layers[k].alpha_at(t, x, y);
  return 1.0 - keep;
}

// The layer clearly visible at (x, y) of frame t, or -1 on an edge.
int64_t visible_surface(const Scene& s, int64_t t, double x, double y) {
  double keep = 1.0;
  for (size_t k = s.layers.size() - 1; k > 0; --k) {
    if (1.0 - keep >= kClear) return -1;
    const double a = s.layers[k].alpha_at(t, x, y);
    if (a >= kSolid) return static_cast<int64_t>(k);
    keep *= 1.0 - a;
  }
  return 1.0 - keep < kClear ? 0 : -1;
}

bool inside(const Scene& s, double x, double y) { return x >= 0 && y >= 0 && x <= s.width - 1 && y <= s.height - 1; }

// Objects that may show at frame t (their texture square meets the image).
std::vector<size_t> objects_in_view(const Scene& s, int64_t t) {
  std::vector<size_t> out;
  for (size_t k = 1; k < s.layers.size(); ++k) {
    const auto& l = s.layers[k];
    const double w = l.texture.size(2) - 1, h = l.texture.size(1) - 1;
    double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
    for (double u : {0.0, w})
      for (double v : {0.0, h}) {
        double x, y;
        l.forward[static_cast<size_t>(t)].apply(u, v, x, y);
        x0 = std::min(x0, x), x1 = std::max(x1, x), y0 = std::min(y0, y), y1 = std::max(y1, y);
      }
    if (x1 >= 0 && y1 >= 0 && x0 <= s.width - 1 && y0 <= s.height - 1) out.push_back(k);
  }
  return out;
}

struct Placed {
  size_t layer;
  double u, v;  // texture point
};

// One draw of a point on a random object in view at t (uniformly over its
// surface), kept when it is clearly visible there.
bool try_object_point(const Scene& s, int64_t t, const std::vector<size_t>& candidates, SynthRng& rng, Placed& out) {
  const size_t k = candidates[static_cast<size_t>(rng.integer(0, static_cast<int64_t>(candidates.size()) - 1))];
  const auto& l = s.layers[k];
  const double u = rng.uniform(0, l.texture.size(2) - 1), v = rng.uniform(0, l.texture.size(1) - 1);
  if (l.texture_alpha(u, v) < kSolid) return false;
  double x, y;
  l.forward[static_cast<size_t>(t)].apply(u, v, x, y);
  if (!inside(s, x, y) || nearer_coverage(s, k, t, x, y) >= kClear) return false;
  out = {k, u, v};
  return true;
}

// One draw of an image position at t, kept when a surface is visible there.
bool try_image_point(const Scene& s, int64_t t, SynthRng& rng, Placed& out) {
  const double x = rng.uniform(0, s.width - 1), y = rng.uniform(0, s.height - 1);
  const int64_t k = visible_surface(s, t, x, y);
  if (k < 0) return false;
  double u, v;
  s.layers[static_cast<size_t>(k)].inverse[static_cast<size_t>(t)].apply(x, y, u, v);
  out = {static_cast<size_t>(k), u, v};
  return true;
}

// A surface point clearly visible at frame t: on an object (drawn uniformly
// over its surface) when `on_object`, else uniformly over the image.
Placed place_point(const Scene& s, int64_t t, bool on_object, SynthRng& rng) {
  Placed p{0, 0, 0};
  if (on_object) {
    const auto candidates = objects_in_view(s, t);
    for (int attempt = 0; attempt < 64 && !candidates.empty(); ++attempt)
      if (try_object_point(s, t, candidates, rng, p)) return p;
  }
  for (int attempt = 0; attempt < 10000; ++attempt)
    if (try_image_point(s, t, rng, p)) return p;
  throw Error("synthetic video: found no visible surface point in frame " + std::to_string(t));
}

// Occluded as the ground truth says: outside the image, or covered by the
// nearer layers by half or more.
bool occluded_at(const Scene& s, const Placed& p, int64_t t) {
  double x, y;
  s.layers[p.layer].forward[static_cast<size_t>(t)].apply(p.u, p.v, x, y);
  return !inside(s, x, y) || nearer_coverage(s, p.layer, t, x, y) >= kHidden;
}

// A point whose first visible frame is t > 0: clearly visible at t, hidden
// or outside at every frame before. Searched by drawing a frame and a point
// visible there (on an object with probability `object_fraction`), cheapest
// test first; false when `budget` draws found none.
bool place_first_visible(const Scene& s, double object_fraction, SynthRng& rng, int64_t& budget, Placed& out, int64_t& tq) {
  const int64_t T = s.frames;
  while (budget > 0) {
    --budget;
    const int64_t t = rng.integer(1, T - 1);
    const bool on_object = s.layers.size() > 1 && rng.chance(object_fraction);
    // One try of the placement (not its 10000-try search for a visible point).
    Placed p{0, 0, 0};
    bool found = false;
    if (on_object) {
      const auto candidates = objects_in_view(s, t);
      found = !candidates.empty() && try_object_point(s, t, candidates, rng, p);
    } else {
      found = try_image_point(s, t, rng, p);
    }
    if (!found || !occluded_at(s, p, t - 1)) continue;
    bool hidden_before = true;
    for (int64_t b = t - 2; b >= 0 && hidden_before; --b) hidden_before = occluded_at(s, p, b);
    if (!hidden_before) continue;
    out = p;
    tq = t;
    return true;
  }
  return false;
}

std::string number(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

}  // namespace

void validate_synthetic_options(const SyntheticVideoOptions& o) {
  check_range("frames", static_cast<double>(o.frames), 1, 10000);
  check_range("height", static_cast<double>(o.height), 16, 4096);
  check_range("width", static_cast<double>(o.width), 16, 4096);
  check_range("points", static_cast<double>(o.points), 1, 1000000);
  if (o.frames * o.height * o.width > (int64_t{1} << 30))
    throw Error("synthetic video: frames x height x width must be at most 2^30 pixels, got " + std::to_string(o.frames) + " x " +
                std::to_string(o.height) + " x " + std::to_string(o.width));
  if (o.points * o.frames > (int64_t{1} << 28))
    throw Error("synthetic video: points x frames must be at most 2^28, got " + std::to_string(o.points) + " x " +
                std::to_string(o.frames));
  check_range("late_start_fraction", o.late_start_fraction, 0, 1);
  check_range("min_objects", static_cast<double>(o.min_objects), 0, 32);
  check_range("max_objects", static_cast<double>(o.max_objects), 0, 32);
  if (o.max_objects < o.min_objects)
    throw Error("synthetic video: max_objects (" + std::to_string(o.max_objects) + ") is below min_objects (" +
                std::to_string(o.min_objects) + ")");
  check_range("motion_scale", o.motion_scale, 0, 10);
  check_range("texture_bank_fraction", o.texture_bank_fraction, 0, 1);
  check_range("object_point_fraction", o.object_point_fraction, 0, 1);
  check_range("still_camera_fraction", o.still_camera_fraction, 0, 1);
  check_range("crossing_clip_fraction", o.crossing_clip_fraction, 0, 1);
  check_range("ground_crossing_fraction", o.ground_crossing_fraction, 0, 1);
  check_range("moving_crossing_fraction", o.moving_crossing_fraction, 0, 1);
  check_range("first_visible_query_fraction", o.first_visible_query_fraction, 0, 1);
  if (o.textures) validate_texture_bank(*o.textures, o.textures->source.empty() ? "texture bank" : o.textures->source);
}

void enable_real_effects(SyntheticVideoOptions& o) {
  o.motion_blur = true;
  o.jpeg_artefacts = true;
  o.crossing_clip_fraction = 0.3;
}

uint64_t synthetic_clip_seed(uint64_t base_seed, uint64_t index) {
  uint64_t s = base_seed ^ (index * 0xD1B54A32D192ED03ull);
  splitmix64(s);
  return splitmix64(s);
}

SyntheticVideo generate_synthetic_video(const SyntheticVideoOptions& options, uint64_t seed) {
  validate_synthetic_options(options);
  torch::NoGradGuard no_grad;
  SynthRng rng(seed);
  SynthRng scene_rng = rng.split(), point_rng = rng.split(), noise_rng = rng.split();
  const Scene scene = make_scene(options, scene_rng);
  RenderedScene rendered = render_scene(scene, noise_rng);

  const int64_t T = options.frames, N = options.points;
  // Query frames: the late-start share gets a frame after the first, in random order.
  std::vector<int64_t> qframe(static_cast<size_t>(N), 0);
  const int64_t late = T > 1 ? std::llround(N * options.late_start_fraction) : 0;
  for (int64_t n = 0; n < late; ++n) qframe[static_cast<size_t>(n)] = point_rng.integer(1, T - 1);
  for (int64_t n = N - 1; n > 0; --n) std::swap(qframe[static_cast<size_t>(n)], qframe[static_cast<size_t>(point_rng.integer(0, n))]);
  // The first-visible share (random points, from a stream of their own,
  // drawn only when asked for so that the other clips stay as they were):
  // each queried at its first visible frame, after 0 where the clip allows.
  std::vector<char> first_visible(static_cast<size_t>(N), 0);
  SynthRng first_rng(0);
  int64_t first_budget = 0, first_later = 0;
  if (options.first_visible_query_fraction > 0) {
    first_rng = point_rng.split();
    const int64_t nf = std::llround(N * options.first_visible_query_fraction);
    for (int64_t n = 0; n < nf; ++n) first_visible[static_cast<size_t>(n)] = 1;
    for (int64_t n = N - 1; n > 0; --n)
      std::swap(first_visible[static_cast<size_t>(n)], first_visible[static_cast<size_t>(first_rng.integer(0, n))]);
    first_budget = T > 1 ? 400 * nf : 0;  // draws in all; the rest at frame 0 when spent
  }

  SyntheticVideo out;
  out.queries = torch::empty({N, 3}, torch::kFloat32);
  out.tracks = torch::empty({N, T, 2}, torch::kFloat32);
  out.occluded = torch::empty({N, T}, torch::kBool);
  out.point_layer = torch::empty({N}, torch::kInt64);
  float* q = out.queries.data_ptr<float>();
  float* tr = out.tracks.data_ptr<float>();
  bool* oc = out.occluded.data_ptr<bool>();
  int64_t* pl = out.point_layer.data_ptr<int64_t>();
  for (int64_t n = 0; n < N; ++n) {
    int64_t tq = qframe[static_cast<size_t>(n)];
    Placed p{0, 0, 0};
    if (first_visible[static_cast<size_t>(n)]) {
      if (place_first_visible(scene, options.object_point_fraction, first_rng, first_budget, p, tq)) {
        ++first_later;
      } else {  // frame 0 is the first visible frame of any point visible there
        tq = 0;
        const bool on_object = scene.layers.size() > 1 && first_rng.chance(options.object_point_fraction);
        p = place_point(scene, 0, on_object, first_rng);
      }
    } else {
      const bool on_object = scene.layers.size() > 1 && point_rng.chance(options.object_point_fraction);
      p = place_point(scene, tq, on_object, point_rng);
    }
    const SceneLayer& layer = scene.layers[p.layer];
    for (int64_t t = 0; t < T; ++t) {
      double x, y;
      layer.forward[static_cast<size_t>(t)].apply(p.u, p.v, x, y);
      tr[(n * T + t) * 2] = static_cast<float>(x);
      tr[(n * T + t) * 2 + 1] = static_cast<float>(y);
      oc[n * T + t] = !inside(scene, x, y) || nearer_coverage(scene, p.layer, t, x, y) >= kHidden;
    }
    q[n * 3] = static_cast<float>(tq);
    q[n * 3 + 1] = tr[(n * T + tq) * 2];
    q[n * 3 + 2] = tr[(n * T + tq) * 2 + 1];
    // Mapping forth and back moves a point by ~1e-13 px; keep the query inside.
    q[n * 3 + 1] = std::clamp(q[n * 3 + 1], 0.0f, static_cast<float>(options.width - 1));
    q[n * 3 + 2] = std::clamp(q[n * 3 + 2], 0.0f, static_cast<float>(options.height - 1));
    tr[(n * T + tq) * 2] = q[n * 3 + 1];
    tr[(n * T + tq) * 2 + 1] = q[n * 3 + 2];
    oc[n * T + tq] = false;
    pl[n] = static_cast<int64_t>(p.layer);
  }
  out.video = rendered.video;
  out.visible_layer = rendered.visible_layer;

  int64_t from_bank = 0;
  for (const auto& l : scene.layers) from_bank += l.from_bank;
  auto& m = out.metadata;
  m["synthetic.generator"] = "taptr synthetic video 1";
  m["synthetic.seed"] = std::to_string(seed);
  m["synthetic.frames"] = std::to_string(T);
  m["synthetic.height"] = std::to_string(options.height);
  m["synthetic.width"] = std::to_string(options.width);
  m["synthetic.points"] = std::to_string(N);
  m["synthetic.objects"] = std::to_string(scene.layers.size() - 1);
  m["synthetic.late_start_fraction"] = number(options.late_start_fraction);
  m["synthetic.motion_scale"] = number(options.motion_scale);
  m["synthetic.photometric"] = options.photometric ? "1" : "0";
  m["synthetic.textures"] = options.textures ? "bank " + options.textures->source : "procedural";
  m["synthetic.layers_from_bank"] = std::to_string(from_bank);
  // The real-footage options, only where used (older clips have none of these keys).
  if (options.texture_bank_fraction != 0.5) m["synthetic.texture_bank_fraction"] = number(options.texture_bank_fraction);
  if (options.still_camera_fraction != 0.15) m["synthetic.still_camera_fraction"] = number(options.still_camera_fraction);
  if (scene.motion_exposure > 0) m["synthetic.motion_exposure"] = number(scene.motion_exposure);
  if (scene.jpeg_quality > 0) m["synthetic.jpeg_quality"] = number(scene.jpeg_quality);
  if (options.crossing_clip_fraction > 0) m["synthetic.crossing"] = scene.crossing ? "1" : "0";
  if (options.ground_crossing_fraction > 0) m["synthetic.ground"] = scene.ground ? "1" : "0";
  if (options.moving_crossing_fraction > 0) m["synthetic.moving_crossing"] = scene.moving_crossing ? "1" : "0";
  if (options.first_visible_query_fraction > 0) {
    m["synthetic.first_visible_query_fraction"] = number(options.first_visible_query_fraction);
    m["synthetic.first_visible_later"] = std::to_string(first_later);
  }
  return out;
}

TapClip to_tap_clip(const SyntheticVideo& v) {
  TapClip clip;
  clip.video = v.video;
  clip.queries = v.queries;
  clip.extra["gt.tracks"] = v.tracks;
  clip.extra["gt.occluded"] = v.occluded.to(torch::kUInt8);
  clip.metadata = v.metadata;
  return clip;
}

}  // namespace taptr
