#include "taptr/synthetic/render.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include "taptr/synthetic/random.h"

namespace taptr {
namespace {

namespace F = torch::nn::functional;

torch::Tensor sample(const torch::Tensor& texture, const torch::Tensor& grid, bool border) {
  auto opts = F::GridSampleFuncOptions().mode(torch::kBilinear).align_corners(true);
  if (border) opts.padding_mode(torch::kBorder);
  else opts.padding_mode(torch::kZeros);
  return F::grid_sample(texture.unsqueeze(0), grid, opts);
}

// Where an object is drawn: per frame, the image pixels of the bounding box
// of its outline's disc, clipped to the image; all frames' boxes go into
// one grid_sample as one list of sample points.
struct Crops {
  std::vector<int64_t> frame, x0, y0, h, w, offset;  // frames where the object touches the image
  int64_t total = 0;                                 // sample points in all
};

Crops object_crops(const SceneLayer& layer, int64_t T, int64_t H, int64_t W) {
  const double uc = 0.5 * (layer.texture.size(2) - 1), vc = 0.5 * (layer.texture.size(1) - 1);
  Crops c;
  for (int64_t t = 0; t < T; ++t) {
    const Mat3& f = layer.forward[static_cast<size_t>(t)];
    double cx, cy;
    f.apply(uc, vc, cx, cy);
    // Half extents of the image of a disc under the affine map.
    const double hx = layer.extent * std::hypot(f.m[0], f.m[1]) + 1, hy = layer.extent * std::hypot(f.m[3], f.m[4]) + 1;
    const int64_t ix0 = std::max<int64_t>(0, static_cast<int64_t>(std::floor(cx - hx)));
    const int64_t iy0 = std::max<int64_t>(0, static_cast<int64_t>(std::floor(cy - hy)));
    const int64_t ix1 = std::min<int64_t>(W - 1, static_cast<int64_t>(std::ceil(cx + hx)));
    const int64_t iy1 = std::min<int64_t>(H - 1, static_cast<int64_t>(std::ceil(cy + hy)));
    if (ix0 > ix1 || iy0 > iy1) continue;
    c.frame.push_back(t);
    c.x0.push_back(ix0);
    c.y0.push_back(iy0);
    c.w.push_back(ix1 - ix0 + 1);
    c.h.push_back(iy1 - iy0 + 1);
    c.offset.push_back(c.total);
    c.total += c.w.back() * c.h.back();
  }
  return c;
}

// grid_sample coordinates (align_corners) of image pixels (x0 + j, y0 + i),
// i < h, j < w, under `inv`, appended at `g`.
float* fill_grid(float* g, const Mat3& inv, int64_t x0, int64_t y0, int64_t h, int64_t w, int64_t tex_h, int64_t tex_w) {
  const double sx = 2.0 / (tex_w - 1), sy = 2.0 / (tex_h - 1);
  for (int64_t i = 0; i < h; ++i)
    for (int64_t j = 0; j < w; ++j) {
      double u, v;
      inv.apply(static_cast<double>(x0 + j), static_cast<double>(y0 + i), u, v);
      *g++ = static_cast<float>(u * sx - 1.0);
      *g++ = static_cast<float>(v * sy - 1.0);
    }
  return g;
}

// Separable Gaussian blur of each [H, W] plane of `planes` (edges
// replicated), in place.
void blur(float* planes, int64_t count, int64_t H, int64_t W, double sigma) {
  const int64_t r = std::max<int64_t>(1, static_cast<int64_t>(std::ceil(2 * sigma)));
  std::vector<float> k(static_cast<size_t>(2 * r + 1));
  double sum = 0;
  for (int64_t i = -r; i <= r; ++i) sum += std::exp(-0.5 * i * i / (sigma * sigma));
  for (int64_t i = -r; i <= r; ++i) k[static_cast<size_t>(i + r)] = static_cast<float>(std::exp(-0.5 * i * i / (sigma * sigma)) / sum);
  std::vector<float> row(static_cast<size_t>(W + 2 * r)), tmp(static_cast<size_t>(H * W));
  for (int64_t p = 0; p < count; ++p) {
    float* img = planes + p * H * W;
    for (int64_t y = 0; y < H; ++y) {  // horizontal, into tmp
      const float* src = img + y * W;
      for (int64_t x = -r; x < W + r; ++x) row[static_cast<size_t>(x + r)] = src[std::clamp<int64_t>(x, 0, W - 1)];
      float* dst = tmp.data() + y * W;
      for (int64_t x = 0; x < W; ++x) {
        float acc = 0;
        for (int64_t i = 0; i <= 2 * r; ++i) acc += k[static_cast<size_t>(i)] * row[static_cast<size_t>(x + i)];
        dst[x] = acc;
      }
    }
    for (int64_t y = 0; y < H; ++y) {  // vertical, back into img
      float* dst = img + y * W;
      std::fill(dst, dst + W, 0.0f);
      for (int64_t i = -r; i <= r; ++i) {
        const float* src = tmp.data() + std::clamp<int64_t>(y + i, 0, H - 1) * W;
        const float w = k[static_cast<size_t>(i + r)];
        for (int64_t x = 0; x < W; ++x) dst[x] += w * src[x];
      }
    }
  }
}

// The layers composited from back to front: float32 [3, T, H, W]; the
// nearest layer covering each pixel by more than half goes into `vis`
// (uint8 [T, H, W]) when given.
torch::Tensor composite(const Scene& scene, uint8_t* vis) {
  const int64_t T = scene.frames, H = scene.height, W = scene.width, HW = H * W;
  const SceneLayer& bg = scene.layers[0];

  // Background: all frames in one grid_sample.
  auto grid = torch::empty({1, T * H, W, 2}, torch::kFloat32);
  float* g = grid.data_ptr<float>();
  for (int64_t t = 0; t < T; ++t) g = fill_grid(g, bg.inverse[static_cast<size_t>(t)], 0, 0, H, W, bg.texture.size(1), bg.texture.size(2));
  auto frames = sample(bg.texture, grid, true).view({3, T, H, W}).contiguous();
  float* out = frames.data_ptr<float>();
  for (int c = 0; c < 3; ++c)
    for (int64_t t = 0; t < T; ++t) {
      float* p = out + (c * T + t) * HW;
      const float gain = bg.gain[static_cast<size_t>(t)][c], bias = bg.bias[static_cast<size_t>(t)];
      for (int64_t i = 0; i < HW; ++i) p[i] = p[i] * gain + bias;
    }

  // Objects, back to front, each drawn in its per-frame crop.
  for (size_t k = 1; k < scene.layers.size(); ++k) {
    const SceneLayer& obj = scene.layers[k];
    const Crops c = object_crops(obj, T, H, W);
    const int64_t n = static_cast<int64_t>(c.frame.size());
    if (n == 0) continue;
    auto og = torch::empty({1, 1, c.total, 2}, torch::kFloat32);
    float* p = og.data_ptr<float>();
    for (int64_t f = 0; f < n; ++f)
      p = fill_grid(p, obj.inverse[static_cast<size_t>(c.frame[f])], c.x0[f], c.y0[f], c.h[f], c.w[f], obj.texture.size(1),
                    obj.texture.size(2));
    auto s = sample(obj.texture, og, false).contiguous();  // [1, 4, 1, total]
    const float* sp = s.data_ptr<float>();
    const int64_t plane = c.total;
    for (int64_t f = 0; f < n; ++f) {
      const int64_t t = c.frame[f];
      const auto& gain = obj.gain[static_cast<size_t>(t)];
      const float bias = obj.bias[static_cast<size_t>(t)];
      for (int64_t i = 0; i < c.h[f]; ++i)
        for (int64_t j = 0; j < c.w[f]; ++j) {
          const int64_t si = c.offset[f] + i * c.w[f] + j;
          const float a = sp[3 * plane + si];
          if (a <= 0.0f) continue;
          const int64_t di = (c.y0[f] + i) * W + c.x0[f] + j;
          for (int ch = 0; ch < 3; ++ch) {
            float& d = out[(ch * T + t) * HW + di];
            d += a * (sp[ch * plane + si] * gain[ch] + bias - d);
          }
          if (vis && a > 0.5f) vis[t * HW + di] = static_cast<uint8_t>(k);
        }
    }
  }
  return frames;
}

// The scene at sub-frame offset `s` (in frames, |s| <= 0.5): every layer's
// transform interpolated linearly between neighbouring frames (extrapolated
// at the ends of the clip).
Scene shifted_scene(const Scene& scene, double s) {
  Scene out = scene;
  const int64_t T = scene.frames;
  for (size_t k = 0; k < out.layers.size(); ++k) {
    SceneLayer& l = out.layers[k];
    for (int64_t t = 0; t < T; ++t) {
      // M(t + s) ~ M(t) + |s| (M(u) - M(t)) with u the neighbour on the side of s,
      // or - |s| (M(u) - M(t)) with the other neighbour at the ends.
      const int64_t u = s < 0 ? (t > 0 ? t - 1 : t + 1) : (t + 1 < T ? t + 1 : t - 1);
      const double w = (u < t) == (s < 0) ? std::abs(s) : -std::abs(s);
      const Mat3& a = scene.layers[k].forward[static_cast<size_t>(t)];
      const Mat3& b = scene.layers[k].forward[static_cast<size_t>(u)];
      Mat3 m;
      for (int i = 0; i < 9; ++i) m.m[i] = a.m[i] + w * (b.m[i] - a.m[i]);
      l.forward[static_cast<size_t>(t)] = m;
      l.inverse[static_cast<size_t>(t)] = m.inverse();
    }
  }
  return out;
}

}  // namespace

RenderedScene render_scene(const Scene& scene, SynthRng& rng) {
  const int64_t T = scene.frames, H = scene.height, W = scene.width, HW = H * W;
  auto visible = torch::zeros({T, H, W}, torch::kUInt8);
  auto frames = composite(scene, visible.data_ptr<uint8_t>());
  if (scene.motion_exposure > 0 && T > 1) {
    // Motion blur: the mean of the frame time and two sub-frame times, the
    // shutter open for motion_exposure of the frame interval, centred on the
    // frame time (where the ground truth is).
    const double e = 0.5 * scene.motion_exposure;
    frames = (frames + composite(shifted_scene(scene, -e), nullptr) + composite(shifted_scene(scene, e), nullptr)) / 3.0;
    frames = frames.contiguous();
  }
  float* out = frames.data_ptr<float>();

  if (scene.blur_sigma > 0) blur(out, 3 * T, H, W, scene.blur_sigma);

  // To uint8 [T, H, W, 3], with noise: a sum of two uniforms per value (a
  // triangular distribution of the given standard deviation).
  auto video = torch::empty({T, H, W, 3}, torch::kUInt8);
  uint8_t* v = video.data_ptr<uint8_t>();
  const float amp = static_cast<float>(scene.noise_sigma * std::sqrt(6.0) / 65536.0);
  for (int64_t t = 0; t < T; ++t)
    for (int64_t i = 0; i < HW; ++i) {
      float noise[3] = {0, 0, 0};
      if (amp > 0) {
        const uint64_t r1 = rng.next(), r2 = rng.next();
        noise[0] = amp * (static_cast<float>((r1 & 0xFFFF) + ((r1 >> 16) & 0xFFFF)) - 65535.0f);
        noise[1] = amp * (static_cast<float>(((r1 >> 32) & 0xFFFF) + (r1 >> 48)) - 65535.0f);
        noise[2] = amp * (static_cast<float>((r2 & 0xFFFF) + ((r2 >> 16) & 0xFFFF)) - 65535.0f);
      }
      uint8_t* px = v + (t * HW + i) * 3;
      for (int ch = 0; ch < 3; ++ch) {
        const float x = out[(ch * T + t) * HW + i] * 255.0f + noise[ch];
        px[ch] = static_cast<uint8_t>(std::clamp(x + 0.5f, 0.0f, 255.0f));
      }
    }
  if (scene.jpeg_quality > 0) video = jpeg_artefacts(video, scene.jpeg_quality);
  return {video, visible};
}

namespace {

// Replicates the last rows and columns of x [N, C, h, w] up to multiples of m.
torch::Tensor pad_to(const torch::Tensor& x, int64_t m) {
  const int64_t h = x.size(2), w = x.size(3), ph = (m - h % m) % m, pw = (m - w % m) % m;
  if (ph == 0 && pw == 0) return x;
  return F::pad(x, F::PadFuncOptions({0, pw, 0, ph}).mode(torch::kReplicate));
}

// Each 8x8 block of x [N, C, h, w] (level-shifted) through the DCT, its
// coefficients rounded to multiples of `table` [8, 8], and back.
torch::Tensor dct_quantise(const torch::Tensor& x, const torch::Tensor& table, const torch::Tensor& dct) {
  const int64_t h = x.size(2), w = x.size(3);
  auto p = pad_to(x, 8) - 128.0;
  const int64_t N = p.size(0), C = p.size(1), bh = p.size(2) / 8, bw = p.size(3) / 8;
  auto blocks = p.reshape({N, C, bh, 8, bw, 8}).permute({0, 1, 2, 4, 3, 5});
  auto coef = torch::matmul(torch::matmul(dct, blocks), dct.t());
  coef = torch::round(coef / table) * table;
  auto back = torch::matmul(torch::matmul(dct.t(), coef), dct);
  back = back.permute({0, 1, 2, 4, 3, 5}).reshape({N, C, bh * 8, bw * 8});
  return back.slice(2, 0, h).slice(3, 0, w) + 128.0;
}

torch::Tensor quant_table(const int (&base)[64], double quality) {
  // The IJG scaling of the standard tables.
  const double q = std::clamp(quality, 1.0, 100.0);
  const double scale = q < 50 ? 5000.0 / q : 200.0 - 2.0 * q;
  auto t = torch::empty({8, 8}, torch::kFloat64);
  double* d = t.data_ptr<double>();
  for (int i = 0; i < 64; ++i) d[i] = std::clamp(std::floor((base[i] * scale + 50.0) / 100.0), 1.0, 255.0);
  return t;
}

}  // namespace

torch::Tensor jpeg_artefacts(const torch::Tensor& video, double quality) {
  static const int kLuma[64] = {16, 11, 10, 16, 24,  40,  51,  61,  12, 12, 14, 19, 26,  58,  60,  55,
                                14, 13, 16, 24, 40,  57,  69,  56,  14, 17, 22, 29, 51,  87,  80,  62,
                                18, 22, 37, 56, 68,  109, 103, 77,  24, 35, 55, 64, 81,  104, 113, 92,
                                49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99};
  static const int kChroma[64] = {17, 18, 24, 47, 99, 99, 99, 99, 18, 21, 26, 66, 99, 99, 99, 99, 24, 26, 56, 99, 99, 99,
                                  99, 99, 47, 66, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99,
                                  99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99};
  torch::NoGradGuard no_grad;
  const int64_t H = video.size(1), W = video.size(2);
  auto dct = torch::empty({8, 8}, torch::kFloat64);
  double* d = dct.data_ptr<double>();
  for (int k = 0; k < 8; ++k)
    for (int n = 0; n < 8; ++n)
      d[k * 8 + n] = (k == 0 ? std::sqrt(0.125) : 0.5) * std::cos((2 * n + 1) * k * 3.14159265358979323846 / 16);
  auto x = video.to(torch::kFloat64).permute({0, 3, 1, 2});  // [T, 3, H, W]
  auto r = x.select(1, 0), g = x.select(1, 1), b = x.select(1, 2);
  auto y = (0.299 * r + 0.587 * g + 0.114 * b).unsqueeze(1);
  auto c = torch::stack({-0.168736 * r - 0.331264 * g + 0.5 * b + 128.0, 0.5 * r - 0.418688 * g - 0.081312 * b + 128.0}, 1);
  // 4:2:0: chroma at half resolution (2x2 means), quantised, upsampled back.
  c = F::avg_pool2d(pad_to(c, 2), F::AvgPool2dFuncOptions(2));
  y = dct_quantise(y, quant_table(kLuma, quality), dct);
  c = dct_quantise(c, quant_table(kChroma, quality), dct);
  c = F::interpolate(c, F::InterpolateFuncOptions()
                            .size(std::vector<int64_t>{c.size(2) * 2, c.size(3) * 2})
                            .mode(torch::kBilinear)
                            .align_corners(false))
          .slice(2, 0, H)
          .slice(3, 0, W);
  auto Y = y.select(1, 0), cb = c.select(1, 0) - 128.0, cr = c.select(1, 1) - 128.0;
  auto rgb = torch::stack({Y + 1.402 * cr, Y - 0.344136 * cb - 0.714136 * cr, Y + 1.772 * cb}, 3);
  return torch::round(rgb).clamp_(0, 255).to(torch::kUInt8).contiguous();
}

}  // namespace taptr
