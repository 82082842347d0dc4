#include "taptr/synthetic/procedural_texture.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include "taptr/synthetic/random.h"

namespace taptr {
namespace {

namespace F = torch::nn::functional;

// Uniform noise in [-1, 1), two values per 64-bit draw.
torch::Tensor uniform_noise(SynthRng& rng, int64_t c, int64_t h, int64_t w) {
  auto t = torch::empty({c, h, w}, torch::kFloat32);
  float* p = t.data_ptr<float>();
  const int64_t n = t.numel();
  int64_t i = 0;
  for (; i + 1 < n; i += 2) {
    const uint64_t r = rng.next();
    p[i] = static_cast<float>(static_cast<uint32_t>(r)) * 0x1.0p-31f - 1.0f;
    p[i + 1] = static_cast<float>(static_cast<uint32_t>(r >> 32)) * 0x1.0p-31f - 1.0f;
  }
  if (i < n) p[i] = static_cast<float>(rng.uniform(-1.0, 1.0));
  return t;
}

torch::Tensor resize(const torch::Tensor& t, int64_t h, int64_t w) {
  return F::interpolate(t.unsqueeze(0), F::InterpolateFuncOptions()
                                            .size(std::vector<int64_t>{h, w})
                                            .mode(torch::kBilinear)
                                            .align_corners(false))[0];
}

using Colour = std::array<float, 3>;

// Paints antialiased shapes into a [3, h, w] float buffer.
class Painter {
 public:
  explicit Painter(const torch::Tensor& tex) : p_(tex.data_ptr<float>()), h_(tex.size(1)), w_(tex.size(2)) {}

  enum Shape { kEllipse, kBox, kRing, kLine, kSpot, kStripes, kChecker, kShapeCount };

  // Shape of half extents (a, b) centred at (cx, cy), turned by `angle`;
  // `detail` is the thickness (ring, line) or the period (stripes, checker).
  void paint(Shape shape, double cx, double cy, double a, double b, double angle, double detail, const Colour& c1,
             const Colour& c2, float opacity) {
    const double reach = std::max(a, b) + detail + 2.0;
    const int64_t x0 = std::max<int64_t>(0, static_cast<int64_t>(std::floor(cx - reach)));
    const int64_t x1 = std::min<int64_t>(w_ - 1, static_cast<int64_t>(std::ceil(cx + reach)));
    const int64_t y0 = std::max<int64_t>(0, static_cast<int64_t>(std::floor(cy - reach)));
    const int64_t y1 = std::min<int64_t>(h_ - 1, static_cast<int64_t>(std::ceil(cy + reach)));
    const double cs = std::cos(angle), sn = std::sin(angle);
    const int64_t plane = h_ * w_;
    for (int64_t y = y0; y <= y1; ++y) {
      for (int64_t x = x0; x <= x1; ++x) {
        const double dx = x - cx, dy = y - cy;
        const double lx = cs * dx + sn * dy, ly = -sn * dx + cs * dy;
        double d = 0, mix = 0;  // signed distance to the edge (< 0 inside), weight of c2
        switch (shape) {
          case kEllipse: d = (std::sqrt((lx / a) * (lx / a) + (ly / b) * (ly / b)) - 1.0) * std::min(a, b); break;
          case kBox: d = std::max(std::abs(lx) - a, std::abs(ly) - b); break;
          case kRing: d = std::abs(std::sqrt(lx * lx + ly * ly) - a) - 0.5 * detail; break;
          case kLine: {
            const double px = std::clamp(lx, -a, a);
            d = std::sqrt((lx - px) * (lx - px) + ly * ly) - 0.5 * detail;
            break;
          }
          case kSpot: {
            const double r2 = (lx / a) * (lx / a) + (ly / b) * (ly / b);
            if (r2 > 9.0) continue;
            d = 0.5 - std::exp(-0.5 * r2);  // so that the cover below is exp(-r2 / 2)
            break;
          }
          case kStripes:
            d = std::max(std::abs(lx) - a, std::abs(ly) - b);
            mix = band(lx, detail);
            break;
          case kChecker: {
            d = std::max(std::abs(lx) - a, std::abs(ly) - b);
            const double u = band(lx, detail), v = band(ly, detail);
            mix = u * (1 - v) + (1 - u) * v;
            break;
          }
          default: break;
        }
        const float cover = opacity * static_cast<float>(std::clamp(0.5 - d, 0.0, 1.0));
        if (cover <= 0.0f) continue;
        const int64_t i = y * w_ + x;
        for (int c = 0; c < 3; ++c) {
          const float col = c1[c] + static_cast<float>(mix) * (c2[c] - c1[c]);
          p_[c * plane + i] += cover * (col - p_[c * plane + i]);
        }
      }
    }
  }

 private:
  // Antialiased square wave of the given period along s: 0 or 1.
  static double band(double s, double period) {
    const double f = s / period - std::floor(s / period);
    return std::clamp(0.5 + (std::abs(f - 0.5) - 0.25) * period, 0.0, 1.0);
  }

  float* p_;
  int64_t h_, w_;
};

Colour jitter(SynthRng& rng, const Colour& c, double amount) {
  Colour out;
  for (int i = 0; i < 3; ++i) out[i] = static_cast<float>(std::clamp(c[i] + amount * rng.normal(), 0.0, 1.0));
  return out;
}

}  // namespace

torch::Tensor octave_noise(SynthRng& rng, int64_t channels, int64_t h, int64_t w, int64_t coarsest,
                           int64_t finest_level, double persistence) {
  std::vector<std::pair<int64_t, int64_t>> sizes;  // level 0 = full resolution
  for (int64_t l = 0;; ++l) {
    const int64_t hl = std::max<int64_t>(1, (h + (1ll << l) - 1) >> l), wl = std::max<int64_t>(1, (w + (1ll << l) - 1) >> l);
    sizes.emplace_back(hl, wl);
    if (std::max(hl, wl) <= std::max<int64_t>(coarsest, 1) || (hl == 1 && wl == 1)) break;
  }
  const int64_t coarse = static_cast<int64_t>(sizes.size()) - 1;
  const int64_t finest = std::min(finest_level, coarse);
  auto acc = uniform_noise(rng, channels, sizes[coarse].first, sizes[coarse].second);
  double amp = 1.0, total = 1.0;
  for (int64_t l = coarse - 1; l >= finest; --l) {
    amp *= persistence;
    total += amp * amp;
    acc = resize(acc, sizes[l].first, sizes[l].second);
    acc.add_(uniform_noise(rng, channels, sizes[l].first, sizes[l].second), amp);
  }
  if (finest > 0) acc = resize(acc, h, w);
  // Uniform noise in [-1, 1) has variance 1/3.
  return acc.mul_(static_cast<float>(1.0 / std::sqrt(total / 3.0))).contiguous();
}

torch::Tensor procedural_texture(SynthRng& rng, int64_t h, int64_t w) {
  // 1. Colour clouds: three noise channels mixed by a random colour matrix.
  const double persistence = rng.uniform(0.5, 0.8);
  const int64_t coarsest = rng.integer(2, 6);
  auto z = octave_noise(rng, 3, h, w, coarsest, 0, persistence);
  auto mean = torch::empty({3, 1}, torch::kFloat32), mixm = torch::empty({3, 3}, torch::kFloat32);
  const double contrast = rng.uniform(0.1, 0.28);
  for (int i = 0; i < 3; ++i) {
    mean[i][0] = static_cast<float>(rng.uniform(0.25, 0.75));
    for (int j = 0; j < 3; ++j) mixm[i][j] = static_cast<float>(contrast * rng.normal());
  }
  auto tex = torch::addmm(mean, mixm, z.view({3, -1})).view({3, h, w}).contiguous();

  // 2. Shapes from a palette of a few colours, large ones first so that
  // the small ones (the fine detail) stay visible.
  std::vector<Colour> palette(static_cast<size_t>(rng.integer(3, 7)));
  for (auto& c : palette) c = {static_cast<float>(rng.uniform()), static_cast<float>(rng.uniform()), static_cast<float>(rng.uniform())};
  Painter painter(tex);
  const double big = std::max<double>(4.0, std::max(h, w) / 6.0);
  const int64_t shapes = std::llround(static_cast<double>(h * w) / 400.0 * rng.uniform(0.4, 1.5));
  std::vector<std::pair<double, Painter::Shape>> sized(static_cast<size_t>(shapes));
  for (auto& s : sized) {
    s.second = static_cast<Painter::Shape>(rng.integer(0, Painter::kShapeCount - 1));
    const bool patterned = s.second == Painter::kStripes || s.second == Painter::kChecker;
    s.first = patterned ? rng.log_uniform(4.0, std::max(5.0, big)) : rng.log_uniform(1.0, big);
  }
  std::sort(sized.begin(), sized.end(), [](const auto& x, const auto& y) { return x.first > y.first; });
  for (const auto& [a, shape] : sized) {
    const double cx = rng.uniform(-2.0, w + 1.0), cy = rng.uniform(-2.0, h + 1.0);
    const bool patterned = shape == Painter::kStripes || shape == Painter::kChecker;
    const double b = a * rng.uniform(0.3, 1.0);
    double detail = 0;
    if (shape == Painter::kRing || shape == Painter::kLine) detail = rng.uniform(1.0, std::max(1.5, 0.4 * a));
    if (patterned) detail = rng.uniform(2.5, std::max(3.0, std::min(9.0, a)));
    const Colour c1 = jitter(rng, palette[static_cast<size_t>(rng.integer(0, palette.size() - 1))], 0.08);
    const Colour c2 = jitter(rng, palette[static_cast<size_t>(rng.integer(0, palette.size() - 1))], 0.15);
    painter.paint(shape, cx, cy, a, b, rng.uniform(0.0, 3.14159265), detail, c1, c2,
                  static_cast<float>(rng.uniform(0.5, 1.0)));
  }

  // 3. Fine grain (brightness only), so flat shapes still have detail.
  auto grain = octave_noise(rng, 1, h, w, std::max<int64_t>(2, std::max(h, w) / 8), 0, 0.8);
  tex.add_(grain, rng.uniform(0.03, 0.08));
  return tex.clamp_(0.0f, 1.0f);
}

torch::Tensor ground_texture(SynthRng& rng, int64_t h, int64_t w) {
  // 1. One ground colour (grey asphalt, brown gravel, green grass) with a
  // faint, large-scale variation: most of the surface is alike.
  static const Colour kGrounds[] = {{0.45f, 0.45f, 0.46f}, {0.55f, 0.50f, 0.42f}, {0.33f, 0.45f, 0.25f}, {0.62f, 0.60f, 0.56f}};
  const Colour base = jitter(rng, kGrounds[rng.integer(0, 3)], 0.05);
  auto tex = torch::empty({3, h, w}, torch::kFloat32);
  for (int c = 0; c < 3; ++c) tex[c].fill_(base[c]);
  tex.add_(octave_noise(rng, 1, h, w, 4, 3, 0.5), rng.uniform(0.01, 0.03));
  // 2. The grain that makes it gravel or asphalt: pixel-sized, low contrast,
  // a little colour in it.
  const double grain = rng.uniform(0.015, 0.06);
  tex.add_(octave_noise(rng, 1, h, w, std::max<int64_t>(2, std::max(h, w) / 4), 0, 0.9), grain);
  tex.add_(octave_noise(rng, 3, h, w, std::max<int64_t>(2, std::max(h, w) / 4), 0, 0.9), 0.3 * grain);
  // 3. A few scattered stones or marks, the only distinctive spots.
  Painter painter(tex);
  const int64_t marks = std::llround(static_cast<double>(h * w) / 4000.0 * rng.uniform(0.0, 1.0));
  for (int64_t i = 0; i < marks; ++i) {
    const double a = rng.log_uniform(1.0, 4.0);
    const Colour c = jitter(rng, base, 0.12);
    painter.paint(Painter::kEllipse, rng.uniform(0.0, w - 1.0), rng.uniform(0.0, h - 1.0), a, a * rng.uniform(0.5, 1.0),
                  rng.uniform(0.0, 3.14159265), 0, c, c, static_cast<float>(rng.uniform(0.5, 1.0)));
  }
  return tex.clamp_(0.0f, 1.0f);
}

}  // namespace taptr
