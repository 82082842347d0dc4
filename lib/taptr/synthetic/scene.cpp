#include "taptr/synthetic/scene.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "taptr/runtime/error.h"
#include "taptr/synthetic/procedural_texture.h"
#include "taptr/synthetic/random.h"
#include "taptr/synthetic/texture_bank.h"

namespace taptr {

Mat3 Mat3::operator*(const Mat3& o) const {
  Mat3 r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      r.m[i * 3 + j] = m[i * 3] * o.m[j] + m[i * 3 + 1] * o.m[3 + j] + m[i * 3 + 2] * o.m[6 + j];
  return r;
}

Mat3 Mat3::inverse() const {
  const auto& a = m;
  const double c00 = a[4] * a[8] - a[5] * a[7], c01 = a[5] * a[6] - a[3] * a[8], c02 = a[3] * a[7] - a[4] * a[6];
  const double det = a[0] * c00 + a[1] * c01 + a[2] * c02;
  if (!std::isfinite(det) || std::abs(det) < 1e-12) throw Error("synthetic video: singular layer transform");
  const double s = 1.0 / det;
  Mat3 r;
  r.m = {c00 * s, (a[2] * a[7] - a[1] * a[8]) * s, (a[1] * a[5] - a[2] * a[4]) * s,
         c01 * s, (a[0] * a[8] - a[2] * a[6]) * s, (a[2] * a[3] - a[0] * a[5]) * s,
         c02 * s, (a[1] * a[6] - a[0] * a[7]) * s, (a[0] * a[4] - a[1] * a[3]) * s};
  return r;
}

double SceneLayer::texture_alpha(double u, double v) const {
  if (opaque()) return 1.0;
  const int64_t h = texture.size(1), w = texture.size(2);
  if (!(u > -1.0 && v > -1.0 && u < w && v < h)) return 0.0;  // also rejects NaN
  const float* a = texture.data_ptr<float>() + 3 * h * w;
  const double fx = std::floor(u), fy = std::floor(v);
  const int64_t x0 = static_cast<int64_t>(fx), y0 = static_cast<int64_t>(fy);
  const double tx = u - fx, ty = v - fy;
  auto at = [&](int64_t x, int64_t y) -> double { return (x < 0 || y < 0 || x >= w || y >= h) ? 0.0 : a[y * w + x]; };
  return (1 - ty) * ((1 - tx) * at(x0, y0) + tx * at(x0 + 1, y0)) + ty * ((1 - tx) * at(x0, y0 + 1) + tx * at(x0 + 1, y0 + 1));
}

std::vector<double> smooth_wobble(SynthRng& rng, int64_t frames, double spacing, double amplitude) {
  const int64_t keys = static_cast<int64_t>(std::ceil((frames - 1) / spacing)) + 4;  // one before, two after
  std::vector<double> k(static_cast<size_t>(keys));
  for (auto& v : k) v = amplitude * rng.normal();
  std::vector<double> out(static_cast<size_t>(frames));
  for (int64_t t = 0; t < frames; ++t) {
    const double s = t / spacing;
    const int64_t i = static_cast<int64_t>(std::floor(s));
    const double f = s - i;
    const double p0 = k[i], p1 = k[i + 1], p2 = k[i + 2], p3 = k[i + 3];  // keys i-1 .. i+2, shifted by one
    out[static_cast<size_t>(t)] =
        0.5 * (2 * p1 + (-p0 + p2) * f + (2 * p0 - 5 * p1 + 4 * p2 - p3) * f * f + (-p0 + 3 * p1 - 3 * p2 + p3) * f * f * f);
  }
  return out;
}

namespace {

constexpr double kPi = 3.14159265358979323846;

// Texture of a layer: from the bank (when drawn) or procedural.
torch::Tensor layer_texture(const SyntheticVideoOptions& o, SynthRng& rng, int64_t h, int64_t w, bool& from_bank) {
  from_bank = o.textures != nullptr && rng.chance(o.texture_bank_fraction);
  SynthRng own = rng.split();
  return from_bank ? bank_texture(*o.textures, own, h, w) : procedural_texture(own, h, w);
}

// No lighting change: colour * 1 + 0.
void flat_lighting(SceneLayer& layer, int64_t T) {
  layer.gain.assign(static_cast<size_t>(T), {1.0f, 1.0f, 1.0f});
  layer.bias.assign(static_cast<size_t>(T), 0.0f);
}

// The scene's lighting, carried by the background: a white balance per
// clip, a smooth change of brightness and a small smooth offset.
void scene_lighting(SceneLayer& bg, int64_t T, SynthRng& rng) {
  flat_lighting(bg, T);
  std::array<double, 3> white;
  for (auto& w : white) w = std::exp(0.05 * rng.normal());
  const auto bright = smooth_wobble(rng, T, rng.uniform(6, 16), 0.04);
  const auto bias = smooth_wobble(rng, T, rng.uniform(6, 16), 0.01);
  for (size_t i = 0; i < static_cast<size_t>(T); ++i) {
    for (int c = 0; c < 3; ++c) bg.gain[i][c] = static_cast<float>(white[c] * std::exp(bright[i]));
    bg.bias[i] = static_cast<float>(bias[i]);
  }
}

// An object's lighting: the scene's times a smooth brightness change of its
// own (as it turns towards or away from the light).
void object_lighting(SceneLayer& obj, const SceneLayer& bg, int64_t T, SynthRng& rng) {
  obj.gain = bg.gain;
  obj.bias = bg.bias;
  const auto bright = smooth_wobble(rng, T, rng.uniform(6, 16), 0.03);
  for (size_t i = 0; i < static_cast<size_t>(T); ++i)
    for (int c = 0; c < 3; ++c) obj.gain[i][c] *= static_cast<float>(std::exp(bright[i]));
}

// The background: a plane seen by a camera whose homography (plane ->
// image) varies smoothly: drift plus wobble in translation, rotation, zoom
// and a mild perspective tilt. A crossing clip's camera is still, or, for
// moving_crossing_fraction of them, moves at 0.2-1x the usual motion.
SceneLayer make_background(const SyntheticVideoOptions& o, SynthRng& rng, bool crossing, bool& ground, bool& moving_crossing) {
  const int64_t T = o.frames, H = o.height, W = o.width;
  const double size = static_cast<double>(std::min(H, W)), ms = o.motion_scale;
  const bool still = rng.chance(o.still_camera_fraction) || crossing;
  // Drawn only when asked for, so that the other clips stay as they were.
  moving_crossing = crossing && o.moving_crossing_fraction > 0 && rng.chance(o.moving_crossing_fraction);
  const double m = moving_crossing ? ms * rng.uniform(0.2, 1.0) : still ? 0.0 : ms;
  const double vx = 0.008 * size * m * rng.normal(), vy = 0.008 * size * m * rng.normal();
  const double omega = 0.004 * m * rng.normal(), zeta = 0.004 * m * rng.normal();
  const double spacing = rng.uniform(6, 14);
  const auto wx = smooth_wobble(rng, T, spacing, 0.02 * size * m), wy = smooth_wobble(rng, T, spacing, 0.02 * size * m);
  const auto wr = smooth_wobble(rng, T, spacing, 0.03 * m), wz = smooth_wobble(rng, T, spacing, 0.03 * m);
  const double tilt = 0.15 / (0.5 * std::max(H, W)) * std::min(m, 2.0);
  const auto px = smooth_wobble(rng, T, spacing * 1.5, tilt), py = smooth_wobble(rng, T, spacing * 1.5, tilt);
  const double tilt_max = 0.25 / (0.5 * std::hypot(H, W));
  const double theta0 = rng.uniform(-0.2, 0.2) * std::min(m, 1.0);

  const Mat3 centre = Mat3::translation(0.5 * (W - 1), 0.5 * (H - 1));
  std::vector<Mat3> view(static_cast<size_t>(T));  // plane -> image
  for (int64_t t = 0; t < T; ++t) {
    const size_t i = static_cast<size_t>(t);
    const double s = std::exp(std::clamp(zeta * t + wz[i], -0.6, 0.6));
    const double th = theta0 + omega * t + wr[i];
    double p1 = px[i], p2 = py[i];
    const double pn = std::hypot(p1, p2);
    if (pn > tilt_max) p1 *= tilt_max / pn, p2 *= tilt_max / pn;
    const Mat3 h{{s * std::cos(th), -s * std::sin(th), vx * t + wx[i], s * std::sin(th), s * std::cos(th), vy * t + wy[i], p1, p2, 1}};
    view[i] = centre * h;
  }
  // The plane region seen in any frame (a margin beyond the image corners).
  double x0 = std::numeric_limits<double>::max(), y0 = x0, x1 = -x0, y1 = -x0;
  for (const auto& v : view) {
    const Mat3 inv = v.inverse();
    for (double cx : {-2.0, W + 1.0})
      for (double cy : {-2.0, H + 1.0}) {
        double qx, qy;
        inv.apply(cx, cy, qx, qy);
        x0 = std::min(x0, qx), x1 = std::max(x1, qx), y0 = std::min(y0, qy), y1 = std::max(y1, qy);
      }
  }
  // One texture pixel per plane pixel (the size of an image pixel at zoom 1),
  // fewer when the camera travels far.
  const double cap = std::max<double>(1024, 3 * std::max(H, W));
  const double k = std::min(1.0, (cap - 3) / std::max(x1 - x0, y1 - y0));
  const int64_t tw = static_cast<int64_t>(std::ceil((x1 - x0) * k)) + 3, th = static_cast<int64_t>(std::ceil((y1 - y0) * k)) + 3;
  // Texture -> plane: q = (u - 1) / k + (x0, y0).
  const Mat3 tex_to_plane{{1 / k, 0, x0 - 1 / k, 0, 1 / k, y0 - 1 / k, 0, 0, 1}};

  SceneLayer layer;
  // Drawn only when asked for, so that the other clips stay as they were.
  ground = crossing && o.ground_crossing_fraction > 0 && rng.chance(o.ground_crossing_fraction);
  if (ground) {
    SynthRng own = rng.split();
    layer.texture = ground_texture(own, th, tw);
  } else {
    layer.texture = layer_texture(o, rng, th, tw, layer.from_bank);
  }
  for (const auto& v : view) {
    layer.forward.push_back(v * tex_to_plane);
    layer.inverse.push_back(layer.forward.back().inverse());
  }
  return layer;
}

// Radius of a star-shaped outline (at most 1) in direction phi.
class Outline {
 public:
  explicit Outline(SynthRng& rng) {
    kind_ = static_cast<int>(rng.integer(0, 2));
    if (kind_ == 0) {  // ellipse
      b_ = rng.uniform(0.4, 1.0);
      psi_ = rng.uniform(0, kPi);
    } else if (kind_ == 1) {  // polygon, vertex gaps below pi so the centre stays inside
      const int64_t n = rng.integer(3, 8);
      for (int64_t i = 0; i < n; ++i) {
        const double a = 2 * kPi * (i + rng.uniform(-0.2, 0.2)) / n;
        const double r = rng.uniform(0.55, 1.0);
        vx_.push_back(r * std::cos(a));
        vy_.push_back(r * std::sin(a));
        va_.push_back(a);
      }
    } else {  // blob: a few Fourier harmonics of the radius
      for (int k = 2; k <= 5; ++k) {
        amp_.push_back(rng.uniform(0.0, 0.3 / k * 2));
        phase_.push_back(rng.uniform(0, 2 * kPi));
      }
      double mx = 0;
      for (int i = 0; i < 360; ++i) mx = std::max(mx, raw(2 * kPi * i / 360));
      norm_ = 1.0 / mx;
    }
  }

  double radius(double phi) const {
    if (kind_ == 0) {
      const double c = std::cos(phi - psi_), s = std::sin(phi - psi_);
      return b_ / std::sqrt(b_ * b_ * c * c + s * s);
    }
    if (kind_ == 1) {
      const size_t n = vx_.size();
      double a = phi;
      while (a < va_[0]) a += 2 * kPi;
      size_t i = 0;
      while (i + 1 < n && a >= va_[i + 1]) ++i;
      const size_t j = (i + 1) % n;
      // Ray (cos phi, sin phi) against the edge from vertex i to vertex j.
      const double dx = std::cos(phi), dy = std::sin(phi);
      const double ex = vx_[j] - vx_[i], ey = vy_[j] - vy_[i];
      const double den = dx * ey - dy * ex;
      return std::abs(den) < 1e-12 ? 1.0 : (vx_[i] * ey - vy_[i] * ex) / den;
    }
    return raw(phi) * norm_;
  }

 private:
  double raw(double phi) const {
    double r = 1.0;
    for (size_t k = 0; k < amp_.size(); ++k) r += amp_[k] * std::cos((k + 2) * phi + phase_[k]);
    return r;
  }
  int kind_ = 0;
  double b_ = 1, psi_ = 0, norm_ = 1;
  std::vector<double> vx_, vy_, va_, amp_, phase_;
};

// An object: a shape cut from a texture, moved by a smooth affine motion
// (drift plus wobble in position, rotation, scale and squash).
SceneLayer make_object(const SyntheticVideoOptions& o, SynthRng& rng, const SceneLayer& bg, bool crossing) {
  const int64_t T = o.frames, H = o.height, W = o.width;
  const double size = static_cast<double>(std::min(H, W)), ms = o.motion_scale;
  const double radius = rng.log_uniform(0.08, 0.28) * size;  // image pixels at scale 1
  const double kt = 1.25;                                    // texture pixels per image pixel at scale 1
  const double rt = radius * kt;
  const int64_t S = 2 * static_cast<int64_t>(std::ceil(rt)) + 5;
  const double uc = 0.5 * (S - 1);

  SceneLayer layer;
  auto rgb = layer_texture(o, rng, S, S, layer.from_bank);
  Outline outline(rng);
  auto alpha = torch::empty({1, S, S}, torch::kFloat32);
  float* a = alpha.data_ptr<float>();
  for (int64_t y = 0; y < S; ++y)
    for (int64_t x = 0; x < S; ++x) {
      const double dx = x - uc, dy = y - uc;
      const double edge = rt * outline.radius(std::atan2(dy, dx));
      a[y * S + x] = static_cast<float>(std::clamp(edge - std::hypot(dx, dy) + 0.5, 0.0, 1.0));
    }
  layer.texture = torch::cat({rgb, alpha}, 0).contiguous();
  layer.extent = rt + 2.0;  // coverage reaches rt + 0.5, bilinear samples one pixel further

  // Path of the centre: inside the view, or crossing its border (entering or leaving).
  double ax, ay, bx, by;  // centre at the first and the last frame, before wobble
  const double cap = 0.04 * size * ms * std::max<int64_t>(T - 1, 1);
  if (crossing) {
    // From beyond one border, across the view, to beyond the opposite one
    // (fully outside at both ends of the clip, the crossing reversed at random).
    const bool horizontal = rng.chance(0.5);
    const double out = radius * 1.6 + 2;
    const double a0 = rng.uniform(0.15, 0.85), a1 = std::clamp(a0 + rng.uniform(-0.3, 0.3), 0.1, 0.9);
    if (horizontal) ax = -out, bx = W - 1 + out, ay = a0 * (H - 1), by = a1 * (H - 1);
    else ay = -out, by = H - 1 + out, ax = a0 * (W - 1), bx = a1 * (W - 1);
    if (rng.chance(0.5)) std::swap(ax, bx), std::swap(ay, by);
    // The whole crossing takes 1-2.5 clip lengths; the clip sees a part of it.
    const double span = rng.uniform(1.0, 2.5), f0 = rng.uniform(0.0, 1.0 - 1.0 / span), f1 = f0 + 1.0 / span;
    const double sx = ax, sy = ay;
    ax = sx + (bx - sx) * f0, ay = sy + (by - sy) * f0;
    bx = sx + (bx - sx) * f1, by = sy + (by - sy) * f1;
  } else if (rng.chance(0.35) && ms > 0) {
    const int side = static_cast<int>(rng.integer(0, 3));
    const double out = radius * rng.uniform(0.3, 1.1);
    const double along = rng.uniform(0.1, 0.9);
    ax = side == 0 ? -out : side == 1 ? W - 1 + out : along * (W - 1);
    ay = side == 2 ? -out : side == 3 ? H - 1 + out : along * (H - 1);
    bx = rng.uniform(0.2, 0.8) * (W - 1);
    by = rng.uniform(0.2, 0.8) * (H - 1);
    const double d = std::hypot(bx - ax, by - ay);
    if (d > cap) ax = bx + (ax - bx) * cap / d, ay = by + (ay - by) * cap / d;
    if (rng.chance(0.5)) std::swap(ax, bx), std::swap(ay, by);  // leaving
  } else {
    ax = rng.uniform(0.1, 0.9) * (W - 1);
    ay = rng.uniform(0.1, 0.9) * (H - 1);
    const double vx = 0.01 * size * ms * rng.normal(), vy = 0.01 * size * ms * rng.normal();
    bx = ax + vx * (T - 1);
    by = ay + vy * (T - 1);
  }
  const double spacing = rng.uniform(5, 12);
  const auto wx = smooth_wobble(rng, T, spacing, 0.02 * size * ms), wy = smooth_wobble(rng, T, spacing, 0.02 * size * ms);
  const double theta0 = rng.uniform(0, 2 * kPi), omega = 0.02 * ms * rng.normal();
  const auto wr = smooth_wobble(rng, T, spacing, 0.1 * ms);
  const double zeta = 0.01 * ms * rng.normal(), s0 = 0.15 * rng.normal();
  const auto wz = smooth_wobble(rng, T, spacing, 0.08 * ms);
  const double squash0 = 0.1 * rng.normal(), phi = rng.uniform(0, kPi);
  const auto wq = smooth_wobble(rng, T, spacing, 0.1 * ms);
  const double cp = std::cos(phi), sp = std::sin(phi);
  for (int64_t t = 0; t < T; ++t) {
    const size_t i = static_cast<size_t>(t);
    const double f = T > 1 ? static_cast<double>(t) / (T - 1) : 0.0;
    const double cx = ax + (bx - ax) * f + wx[i], cy = ay + (by - ay) * f + wy[i];
    const double s = std::exp(std::clamp(s0 + zeta * t + wz[i], -0.5, 0.5)) / kt;
    const double q = std::exp(std::clamp(squash0 + wq[i], -0.4, 0.4));
    const double th = theta0 + omega * t + wr[i];
    // A = s R(th) R(phi) diag(q, 1/q) R(-phi)
    const double d00 = cp * cp * q + sp * sp / q, d01 = cp * sp * (q - 1 / q), d11 = sp * sp * q + cp * cp / q;
    const double c = std::cos(th) * s, sn = std::sin(th) * s;
    const double a00 = c * d00 - sn * d01, a01 = c * d01 - sn * d11, a10 = sn * d00 + c * d01, a11 = sn * d01 + c * d11;
    layer.forward.push_back(Mat3{{a00, a01, cx - a00 * uc - a01 * uc, a10, a11, cy - a10 * uc - a11 * uc, 0, 0, 1}});
    layer.inverse.push_back(layer.forward.back().inverse());
  }
  if (o.photometric) object_lighting(layer, bg, T, rng);
  else flat_lighting(layer, T);
  return layer;
}

}  // namespace

Scene make_scene(const SyntheticVideoOptions& o, SynthRng& rng) {
  Scene scene;
  scene.frames = o.frames;
  scene.height = o.height;
  scene.width = o.width;
  // Drawn only when asked for, so that the other clips stay as they were.
  scene.crossing = o.crossing_clip_fraction > 0 && o.frames > 1 && rng.chance(o.crossing_clip_fraction);
  SynthRng bg_rng = rng.split();
  SceneLayer bg = make_background(o, bg_rng, scene.crossing, scene.ground, scene.moving_crossing);
  if (o.photometric) scene_lighting(bg, o.frames, bg_rng);
  else flat_lighting(bg, o.frames);
  int64_t objects = rng.integer(o.min_objects, o.max_objects);
  // Crossing clips: 1-3 objects that cross the view over the background
  // (the others as usual, so at most max_objects in all).
  const int64_t crossers = scene.crossing ? std::min<int64_t>(rng.integer(1, 3), o.max_objects) : 0;
  if (scene.crossing) objects = std::max(objects, crossers);
  scene.layers.reserve(static_cast<size_t>(objects + 1));
  scene.layers.push_back(std::move(bg));
  for (int64_t j = 0; j < objects; ++j) {
    SynthRng obj_rng = rng.split();
    // The crossing objects are the nearest ones, so they pass over everything.
    scene.layers.push_back(make_object(o, obj_rng, scene.layers[0], j >= objects - crossers));
  }
  if (o.photometric) {
    scene.blur_sigma = rng.chance(0.3) ? rng.uniform(0.3, 1.0) : 0.0;
    scene.noise_sigma = rng.chance(0.8) ? rng.uniform(0.5, 3.0) : 0.0;
  }
  if (o.motion_blur && o.frames > 1) scene.motion_exposure = rng.uniform(0.2, 1.0);
  if (o.jpeg_artefacts) scene.jpeg_quality = rng.uniform(30, 95);
  return scene;
}

}  // namespace taptr
