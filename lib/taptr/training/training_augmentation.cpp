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

void erase_boxes(SyntheticVideo& v, const AugmentationOptions& o, torch::Generator& gen) {
  const int64_t T = v.video.size(0), H = v.video.size(1), W = v.video.size(2), N = v.tracks.size(0);
  auto qframes = v.queries.select(1, 0).round().to(torch::kLong);
  for (int64_t t = 1; t < T; ++t) {
    if (uniform(gen, 0, 1) >= o.erase_probability) continue;
    const int64_t boxes = randint(gen, 1, o.max_erase_boxes + 1);
    for (int64_t b = 0; b < boxes; ++b) {
      const int64_t bw = std::max<int64_t>(2, static_cast<int64_t>(uniform(gen, o.erase_min_side, o.erase_max_side) * W));
      const int64_t bh = std::max<int64_t>(2, static_cast<int64_t>(uniform(gen, o.erase_min_side, o.erase_max_side) * H));
      const int64_t x0 = randint(gen, 0, std::max<int64_t>(1, W - bw)), y0 = randint(gen, 0, std::max<int64_t>(1, H - bh));
      auto box = v.video[t].narrow(0, y0, bh).narrow(1, x0, bw);
      auto mean = box.to(torch::kFloat32).mean(std::vector<int64_t>{0, 1}).round().to(torch::kUInt8);
      box.copy_(mean.view({1, 1, 3}).expand_as(box));
      // Covered points are occluded, except at their own query frame (the
      // query must stay visible there).
      auto xy = v.tracks.select(1, t);  // [N, 2]
      auto covered = (xy.select(1, 0) >= x0 - 0.5) & (xy.select(1, 0) < x0 + bw - 0.5) &
                     (xy.select(1, 1) >= y0 - 0.5) & (xy.select(1, 1) < y0 + bh - 0.5) & (qframes != t);
      auto occ = v.occluded.select(1, t);
      occ.logical_or_(covered);
      (void)N;
    }
  }
}

void jitter_colors(SyntheticVideo& v, torch::Generator& gen) {
  const int64_t T = v.video.size(0);
  auto f = v.video.to(torch::kFloat32);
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
  v.video.copy_(f.clamp(0, 255).round().to(torch::kUInt8));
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

void augment_training_clip(SyntheticVideo& v, const AugmentationOptions& o, torch::Generator& gen) {
  v.video = v.video.contiguous().clone();
  v.tracks = v.tracks.contiguous().clone();
  v.occluded = v.occluded.to(torch::kBool).contiguous().clone();
  v.queries = v.queries.contiguous().clone();
  erase_boxes(v, o, gen);
  if (uniform(gen, 0, 1) < o.color_jitter_probability) jitter_colors(v, gen);
  if (uniform(gen, 0, 1) < o.flip_probability) flip(v, true);
  if (uniform(gen, 0, 1) < o.flip_probability) flip(v, false);
  restart_trajectories(v, o.restart_fraction, gen);
}

}  // namespace taptr
