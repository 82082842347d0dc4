#include "taptr/training/training_augmentation.h"

#include <algorithm>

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
  return j;
}

AugmentationOptions AugmentationOptions::from_json(const Json& j) {
  AugmentationOptions o;
  o.paste_probability = j.contains("paste_probability") ? j.at("paste_probability").as_number() : 0.0;
  o.blur_probability = j.contains("blur_probability") ? j.at("blur_probability").as_number() : 0.0;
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
  if (uniform(gen, 0, 1) < o.flip_probability) flip(v, true);
  if (uniform(gen, 0, 1) < o.flip_probability) flip(v, false);
  restart_trajectories(v, o.restart_fraction, gen);
}

}  // namespace taptr
