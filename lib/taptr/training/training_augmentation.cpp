#include "taptr/training/training_augmentation.h"

#include <algorithm>
#include <cmath>
#include <vector>

namespace taptr {

namespace {

double uniform(torch::Generator& gen, double lo, double hi) {
  return lo + (hi - lo) * torch::rand({1}, gen).item<double>();
}
int64_t randint(torch::Generator& gen, int64_t lo, int64_t hi_exclusive) {
  return torch::randint(lo, hi_exclusive, {1}, gen).item<int64_t>();
}

struct Box {
  int64_t x0, y0, w, h;
};

// A box of the official size law, scaled to the frame.
Box random_box(int64_t H, int64_t W, const AugmentationOptions& o, torch::Generator& gen) {
  Box b;
  b.w = std::max<int64_t>(2, static_cast<int64_t>(uniform(gen, o.erase_min_side, o.erase_max_side) * W));
  b.h = std::max<int64_t>(2, static_cast<int64_t>(uniform(gen, o.erase_min_side, o.erase_max_side) * H));
  b.x0 = randint(gen, 0, std::max<int64_t>(1, W - b.w));
  b.y0 = randint(gen, 0, std::max<int64_t>(1, H - b.h));
  return b;
}

torch::Tensor box_of(const torch::Tensor& frame, const Box& b) {
  return frame.narrow(0, b.y0, b.h).narrow(1, b.x0, b.w);
}

torch::Tensor covered_by(const SyntheticVideo& v, int64_t t, const Box& b) {
  auto xy = v.tracks.select(1, t);  // [N, 2]
  return (xy.select(1, 0) >= b.x0 - 0.5) & (xy.select(1, 0) < b.x0 + b.w - 0.5) & (xy.select(1, 1) >= b.y0 - 0.5) &
         (xy.select(1, 1) < b.y0 + b.h - 0.5);
}

// A box over a point at its own query frame would hide the query itself
// (the query feature is read there): such a box is left out, without
// changing the random numbers drawn.
bool covers_a_query(const SyntheticVideo& v, int64_t t, const Box& b, const torch::Tensor& qframes) {
  return (covered_by(v, t, b) & (qframes == t)).any().item<bool>();
}

void occlude_covered(SyntheticVideo& v, int64_t t, const Box& b) {
  v.occluded.select(1, t).logical_or_(covered_by(v, t, b));
}

torch::Tensor query_frames(const SyntheticVideo& v) { return v.queries.select(1, 0).round().to(torch::kLong); }

void erase_boxes(SyntheticVideo& v, const AugmentationOptions& o, torch::Generator& gen) {
  const int64_t T = v.video.size(0), H = v.video.size(1), W = v.video.size(2);
  auto qframes = query_frames(v);
  for (int64_t t = 1; t < T; ++t) {
    if (uniform(gen, 0, 1) >= o.erase_probability) continue;
    const int64_t boxes = randint(gen, 1, o.max_erase_boxes + 1);
    for (int64_t i = 0; i < boxes; ++i) {
      const Box b = random_box(H, W, o, gen);
      if (covers_a_query(v, t, b, qframes)) continue;
      auto box = box_of(v.video[t], b);
      auto mean = box.to(torch::kFloat32).mean(std::vector<int64_t>{0, 1}).round().to(torch::kUInt8);
      box.copy_(mean.view({1, 1, 3}).expand_as(box));
      occlude_covered(v, t, b);
    }
  }
}

// Brightness, contrast and saturation (0.8-1.2), drawn per frame.
torch::Tensor jitter_colors(const torch::Tensor& video, torch::Generator& gen) {
  const int64_t T = video.size(0);
  auto f = video.to(torch::kFloat32);
  for (int64_t t = 0; t < T; ++t) {
    auto frame = f[t];
    const double brightness = uniform(gen, 0.8, 1.2), contrast = uniform(gen, 0.8, 1.2),
                 saturation = uniform(gen, 0.8, 1.2);
    frame.mul_(brightness);
    auto gray = frame.mean(-1, true);
    frame.copy_(gray + (frame - gray) * saturation);
    auto mean = frame.mean();
    frame.copy_(mean + (frame - mean) * contrast);
  }
  return f.clamp(0, 255).round().to(torch::kUInt8);
}

// Boxes cut from a random frame of a (twice) colour-jittered copy of the
// clip, at the same place: a distractor that looks like the scene.
void paste_boxes(SyntheticVideo& v, const AugmentationOptions& o, torch::Generator& gen) {
  const int64_t T = v.video.size(0), H = v.video.size(1), W = v.video.size(2);
  auto qframes = query_frames(v);
  torch::Tensor source;  // made on first use
  for (int64_t t = 1; t < T; ++t) {
    if (uniform(gen, 0, 1) >= o.paste_probability) continue;
    if (!source.defined()) source = jitter_colors(jitter_colors(v.video, gen), gen);
    const int64_t boxes = randint(gen, 1, o.max_erase_boxes + 1);
    for (int64_t i = 0; i < boxes; ++i) {
      const Box b = random_box(H, W, o, gen);
      const int64_t s = randint(gen, 0, T);
      if (covers_a_query(v, t, b, qframes)) continue;
      box_of(v.video[t], b).copy_(box_of(source[s], b));
      occlude_covered(v, t, b);
    }
  }
}

// Separable Gaussian blur (11 taps, as the official), sigma drawn per frame.
void blur_frames(SyntheticVideo& v, torch::Generator& gen) {
  const int64_t T = v.video.size(0);
  auto f = v.video.to(torch::kFloat32).permute({0, 3, 1, 2}).contiguous();  // [T, 3, H, W]
  auto taps = torch::arange(-5, 6, torch::kFloat32);
  for (int64_t t = 0; t < T; ++t) {
    const double sigma = uniform(gen, 0.1, 2.0);
    auto k = torch::exp(-taps * taps / (2 * sigma * sigma));
    k = k / k.sum();
    namespace F = torch::nn::functional;
    auto x = F::pad(f.narrow(0, t, 1), F::PadFuncOptions({5, 5, 5, 5}).mode(torch::kReflect));
    const auto per_channel = F::Conv2dFuncOptions().groups(3);
    x = F::conv2d(x, k.view({1, 1, 1, 11}).expand({3, 1, 1, 11}).contiguous(), per_channel);
    x = F::conv2d(x, k.view({1, 1, 11, 1}).expand({3, 1, 11, 1}).contiguous(), per_channel);
    f.narrow(0, t, 1).copy_(x);
  }
  v.video = f.permute({0, 2, 3, 1}).clamp(0, 255).round().to(torch::kUInt8).contiguous();
}

// The per-frame map of the camera panning, in pixels of the frame:
// x_out = (x + pad_x) * scale_x[t] - x0[t], and the same in y.
struct PanningPath {
  double pad_x = 0, pad_y = 0;
  std::vector<double> scale_x, scale_y, x0, y0;
};

// The official laws, integers included, drawn on a 512x512 frame (the
// official clips' size) and scaled to this one, so that the pan and zoom are
// the same share of the view at any frame size.
PanningPath draw_panning_path(const SyntheticVideo& v, const AugmentationOptions& o, torch::Generator& gen) {
  const int64_t T = v.video.size(0), H = v.video.size(1), W = v.video.size(2);
  constexpr int64_t kSide = 512;
  const double unit_x = static_cast<double>(W) / kSide, unit_y = static_cast<double>(H) / kSide;
  const int64_t max_pad = o.panning_max_pad, margin = std::max<int64_t>(1, o.panning_margin),
                max_offset = o.panning_max_offset;
  auto pad = [&] { return max_pad > 0 ? randint(gen, 0, max_pad) : int64_t{0}; };
  const int64_t pad_x0 = pad(), pad_x1 = pad(), pad_y0 = pad(), pad_y1 = pad();
  const int64_t Wp = kSide + pad_x0 + pad_x1, Hp = kSide + pad_y0 + pad_y1;
  PanningPath p;
  p.pad_x = static_cast<double>(pad_x0) * unit_x;
  p.pad_y = static_cast<double>(pad_y0) * unit_y;

  // The zoom: one scale for the clip, then a smoothed drift per axis, the
  // two axes pulled halfway together each frame; the zoomed size is an
  // integer at least `margin` beyond the crop, and the scale follows it.
  double sx = uniform(gen, o.panning_min_scale, o.panning_max_scale), sy = sx, dx = 0, dy = 0;
  std::vector<int64_t> Wn, Hn;
  for (int64_t t = 0; t < T; ++t) {
    if (t >= 1) {
      const double ddx = uniform(gen, -o.panning_scale_drift, o.panning_scale_drift);
      const double ddy = uniform(gen, -o.panning_scale_drift, o.panning_scale_drift);
      dx = t == 1 ? ddx : dx * 0.8 + ddx * 0.2;
      dy = t == 1 ? ddy : dy * 0.8 + ddy * 0.2;
    }
    sx += dx;
    sy += dy;
    const double mean = (sx + sy) * 0.5;
    sx = std::clamp(sx * 0.5 + mean * 0.5, 0.2, 2.0);
    sy = std::clamp(sy * 0.5 + mean * 0.5, 0.2, 2.0);
    Wn.push_back(std::max(static_cast<int64_t>(static_cast<double>(Wp) * sx), kSide + margin));
    Hn.push_back(std::max(static_cast<int64_t>(static_cast<double>(Hp) * sy), kSide + margin));
    sx = static_cast<double>(Wn.back() - 1) / static_cast<double>(Wp - 1);
    sy = static_cast<double>(Hn.back() - 1) / static_cast<double>(Hp - 1);
    p.scale_x.push_back(sx);
    p.scale_y.push_back(sy);
  }

  // The crop: centred on the points visible in the first frame, then
  // moved by a smoothed per-frame shift that adds up.
  double mid_x = kSide, mid_y = kSide;  // the official fallback
  auto seen = ~v.occluded.select(1, 0);
  if (seen.any().item<bool>()) {
    auto xy = v.tracks.select(1, 0).index({seen});
    mid_x = (xy.select(1, 0).mean().item<double>() / unit_x + static_cast<double>(pad_x0)) * p.scale_x[0];
    mid_y = (xy.select(1, 1).mean().item<double>() / unit_y + static_cast<double>(pad_y0)) * p.scale_y[0];
  }
  auto x0 = static_cast<int64_t>(mid_x - kSide / 2), y0 = static_cast<int64_t>(mid_y - kSide / 2);
  int64_t off_x = 0, off_y = 0;
  auto shift = [&](int64_t hi_exclusive) {
    return max_offset > 0 ? randint(gen, -max_offset, hi_exclusive) : int64_t{0};
  };
  for (int64_t t = 0; t < T; ++t) {
    if (t == 1) {
      off_x = shift(max_offset);
      off_y = shift(max_offset);
    } else if (t > 1) {
      off_x = static_cast<int64_t>(static_cast<double>(off_x) * 0.8 + static_cast<double>(shift(max_offset + 1)) * 0.2);
      off_y = static_cast<int64_t>(static_cast<double>(off_y) * 0.8 + static_cast<double>(shift(max_offset + 1)) * 0.2);
    }
    const auto ts = static_cast<size_t>(t);
    x0 = std::clamp<int64_t>(x0 + off_x, 0, Wn[ts] - kSide - 1);
    y0 = std::clamp<int64_t>(y0 + off_y, 0, Hn[ts] - kSide - 1);
    p.x0.push_back(static_cast<double>(x0) * unit_x);
    p.y0.push_back(static_cast<double>(y0) * unit_y);
  }
  return p;
}

// A point must be visible at its query frame: one that left the crop there
// is queried at its nearest visible frame, later ones first; one never
// visible again takes the place of a copy of a kept point. Returns false
// when no point is left.
bool requery_after_panning(SyntheticVideo& v, torch::Generator& gen) {
  const int64_t N = v.tracks.size(0), T = v.tracks.size(1);
  auto occ = v.occluded.accessor<bool, 2>();
  std::vector<int64_t> kept, lost;
  for (int64_t n = 0; n < N; ++n) {
    const int64_t q = static_cast<int64_t>(std::lround(v.queries[n][0].item<double>()));
    int64_t t_new = -1;
    for (int64_t t = q; t < T && t_new < 0; ++t)
      if (!occ[n][t]) t_new = t;
    for (int64_t t = q - 1; t >= 0 && t_new < 0; --t)
      if (!occ[n][t]) t_new = t;
    if (t_new < 0) {
      lost.push_back(n);
      continue;
    }
    kept.push_back(n);
    v.queries[n][0] = static_cast<float>(t_new);
    v.queries[n][1] = v.tracks[n][t_new][0];
    v.queries[n][2] = v.tracks[n][t_new][1];
  }
  if (kept.empty()) return false;
  for (int64_t n : lost) {
    const int64_t from = kept[static_cast<size_t>(randint(gen, 0, static_cast<int64_t>(kept.size())))];
    v.tracks[n].copy_(v.tracks[from]);
    v.occluded[n].copy_(v.occluded[from]);
    v.queries[n].copy_(v.queries[from]);
    if (v.point_layer.defined()) v.point_layer[n] = v.point_layer[from];
  }
  return true;
}

void pan_camera(SyntheticVideo& v, const AugmentationOptions& o, torch::Generator& gen) {
  const int64_t T = v.video.size(0), H = v.video.size(1), W = v.video.size(2);
  const PanningPath p = draw_panning_path(v, o, gen);
  SyntheticVideo panned = v;
  auto sx = torch::tensor(p.scale_x, torch::kFloat64).view({T, 1}), sy = torch::tensor(p.scale_y, torch::kFloat64).view({T, 1});
  auto x0 = torch::tensor(p.x0, torch::kFloat64).view({T, 1}), y0 = torch::tensor(p.y0, torch::kFloat64).view({T, 1});
  const double px = p.pad_x, py = p.pad_y;

  // Pixels: each output pixel is read at the source position its map
  // inverts to, bilinearly, black outside the frame (the padding).
  auto u = torch::arange(W, torch::kFloat64).view({1, W}), w = torch::arange(H, torch::kFloat64).view({1, H});
  auto src_x = (u + x0) / sx - px, src_y = (w + y0) / sy - py;  // [T, W], [T, H]
  auto gx = (src_x / static_cast<double>(W - 1) * 2 - 1).view({T, 1, W}).expand({T, H, W});
  auto gy = (src_y / static_cast<double>(H - 1) * 2 - 1).view({T, H, 1}).expand({T, H, W});
  auto grid = torch::stack({gx, gy}, -1).to(torch::kFloat32);
  namespace F = torch::nn::functional;
  auto frames = v.video.permute({0, 3, 1, 2}).to(torch::kFloat32);
  auto sampled = F::grid_sample(frames, grid, F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(true));
  panned.video = sampled.permute({0, 2, 3, 1}).clamp(0, 255).round().to(torch::kUInt8).contiguous();
  if (v.visible_layer.defined()) {
    auto layers = v.visible_layer.unsqueeze(1).to(torch::kFloat32);
    auto near = F::grid_sample(layers, grid, F::GridSampleFuncOptions().mode(torch::kNearest).padding_mode(torch::kZeros).align_corners(true));
    panned.visible_layer = near.squeeze(1).round().to(torch::kUInt8).contiguous();
  }

  // Tracks: the same map forwards; points outside the crop are occluded.
  auto tx = v.tracks.select(2, 0).to(torch::kFloat64), ty = v.tracks.select(2, 1).to(torch::kFloat64);  // [N, T]
  auto nx = (tx + px) * sx.view({1, T}) - x0.view({1, T}), ny = (ty + py) * sy.view({1, T}) - y0.view({1, T});
  panned.tracks = torch::stack({nx, ny}, -1).to(torch::kFloat32).contiguous();
  auto outside = (nx < 0) | (nx > W - 1) | (ny < 0) | (ny > H - 1);
  panned.occluded = (v.occluded | outside).contiguous();
  panned.queries = v.queries.clone();
  if (v.point_layer.defined()) panned.point_layer = v.point_layer.clone();
  if (requery_after_panning(panned, gen)) v = std::move(panned);
}

void flip(SyntheticVideo& v, bool horizontal) {
  const int64_t H = v.video.size(1), W = v.video.size(2);
  v.video = v.video.flip({horizontal ? 2 : 1}).contiguous();
  const int64_t axis = horizontal ? 0 : 1;
  const double size = horizontal ? W : H;
  v.tracks.select(2, axis).mul_(-1).add_(size - 1);
  v.queries.select(1, 1 + axis).mul_(-1).add_(size - 1);
}

void restart_trajectories(SyntheticVideo& v, double fraction, torch::Generator& gen) {
  const int64_t N = v.tracks.size(0), T = v.tracks.size(1);
  auto occ = v.occluded.accessor<bool, 2>();
  for (int64_t n = 0; n < N; ++n) {
    if (uniform(gen, 0, 1) >= fraction) continue;
    const int64_t q = static_cast<int64_t>(std::lround(v.queries[n][0].item<double>()));
    std::vector<int64_t> later;
    for (int64_t t = q + 1; t < T; ++t)
      if (!occ[n][t]) later.push_back(t);
    if (later.empty()) continue;
    const int64_t t_new = later[randint(gen, 0, static_cast<int64_t>(later.size()))];
    for (int64_t t = 0; t < t_new; ++t) occ[n][t] = true;
    v.queries[n][0] = static_cast<float>(t_new);
    v.queries[n][1] = v.tracks[n][t_new][0];
    v.queries[n][2] = v.tracks[n][t_new][1];
  }
}

}  // namespace

Json AugmentationOptions::to_json() const {
  Json j = Json::object();
  j["paste_probability"] = paste_probability;
  j["blur_probability"] = blur_probability;
  j["panning_probability"] = panning_probability;
  return j;
}

AugmentationOptions AugmentationOptions::from_json(const Json& j) {
  AugmentationOptions o;
  o.paste_probability = j.contains("paste_probability") ? j.at("paste_probability").as_number() : 0.0;
  o.blur_probability = j.contains("blur_probability") ? j.at("blur_probability").as_number() : 0.0;
  o.panning_probability = j.contains("panning_probability") ? j.at("panning_probability").as_number() : 0.0;
  return o;
}

void augment_training_clip(SyntheticVideo& v, const AugmentationOptions& o, torch::Generator& gen) {
  v.video = v.video.contiguous().clone();
  v.tracks = v.tracks.contiguous().clone();
  v.occluded = v.occluded.to(torch::kBool).contiguous().clone();
  v.queries = v.queries.contiguous().clone();
  erase_boxes(v, o, gen);
  if (o.paste_probability > 0) paste_boxes(v, o, gen);
  if (uniform(gen, 0, 1) < o.color_jitter_probability) v.video = jitter_colors(v.video, gen);
  if (o.blur_probability > 0 && uniform(gen, 0, 1) < o.blur_probability) blur_frames(v, gen);
  if (o.panning_probability > 0 && uniform(gen, 0, 1) < o.panning_probability) pan_camera(v, o, gen);
  if (uniform(gen, 0, 1) < o.flip_probability) flip(v, true);
  if (uniform(gen, 0, 1) < o.flip_probability) flip(v, false);
  restart_trajectories(v, o.restart_fraction, gen);
}

}  // namespace taptr
