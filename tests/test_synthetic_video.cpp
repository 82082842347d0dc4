// The synthetic video generator: determinism, shapes, query visibility,
// ground truth checked against the rendered pixels, occlusion against the
// rendered layers, options, TAP clip output, texture banks, taptr-synth.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <string>
#include <vector>

#include "taptr/io/safetensors.h"
#include "taptr/io/tap_clip.h"
#include "taptr/runtime/error.h"
#include "taptr/synthetic/video.h"
#include "test_common.h"
#include "test_configs.h"

namespace {

using taptr_test::same;
using taptr_test::small_synthetic_options;

// Bilinear sample of channel c of video [T, H, W, 3] at (x, y), edges clamped.
double pixel(const torch::TensorAccessor<uint8_t, 4>& v, int64_t t, double x, double y, int c) {
  const int64_t H = v.size(1), W = v.size(2);
  x = std::clamp(x, 0.0, W - 1.0);
  y = std::clamp(y, 0.0, H - 1.0);
  const int64_t x0 = std::min<int64_t>(static_cast<int64_t>(x), W - 2), y0 = std::min<int64_t>(static_cast<int64_t>(y), H - 2);
  const double fx = x - x0, fy = y - y0;
  return (1 - fy) * ((1 - fx) * v[t][y0][x0][c] + fx * v[t][y0][x0 + 1][c]) +
         fy * ((1 - fx) * v[t][y0 + 1][x0][c] + fx * v[t][y0 + 1][x0 + 1][c]);
}

// Mean absolute difference of the 3x3 patches (1-pixel spacing, all
// channels) around (x1, y1) in frame t1 and (x2, y2) in frame t2; with
// `zero_mean`, of the patches less their mean per channel (insensitive to
// a change of brightness).
double patch_diff(const torch::TensorAccessor<uint8_t, 4>& v, int64_t t1, double x1, double y1, int64_t t2, double x2,
                  double y2, bool zero_mean) {
  double a[3][9], b[3][9], s = 0;
  for (int c = 0; c < 3; ++c) {
    double ma = 0, mb = 0;
    for (int k = 0; k < 9; ++k) {
      const int dx = k % 3 - 1, dy = k / 3 - 1;
      a[c][k] = pixel(v, t1, x1 + dx, y1 + dy, c);
      b[c][k] = pixel(v, t2, x2 + dx, y2 + dy, c);
      ma += a[c][k] / 9;
      mb += b[c][k] / 9;
    }
    for (int k = 0; k < 9; ++k) s += std::abs(zero_mean ? (a[c][k] - ma) - (b[c][k] - mb) : a[c][k] - b[c][k]);
  }
  return s / 27;
}

double median(std::vector<double> v) {
  ck_assert(!v.empty());
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

struct WarpCheck {
  double gt, baseline;  // median patch differences
  size_t pairs;
};

// For points visible at their query frame and at a later visible frame t'
// (and at least 2 px inside the image there), compares the video around
// the ground-truth positions with the video around a randomly displaced
// position at t' (3-8 px away).
WarpCheck warp_check(const taptr::SyntheticVideo& v, uint64_t seed, bool zero_mean) {
  auto video = v.video.accessor<uint8_t, 4>();
  auto tr = v.tracks.accessor<float, 3>();
  auto oc = v.occluded.accessor<bool, 2>();
  auto q = v.queries.accessor<float, 2>();
  const int64_t N = v.tracks.size(0), T = v.tracks.size(1), H = v.video.size(1), W = v.video.size(2);
  std::vector<double> gt, base;
  uint64_t r = seed;
  for (int64_t n = 0; n < N; ++n) {
    const int64_t t1 = static_cast<int64_t>(q[n][0]);
    for (int64_t t2 = 0; t2 < T; ++t2) {
      if (t2 == t1 || oc[n][t2]) continue;
      const double x2 = tr[n][t2][0], y2 = tr[n][t2][1];
      if (x2 < 2 || y2 < 2 || x2 > W - 3 || y2 > H - 3) continue;
      r = r * 6364136223846793005ull + 1442695040888963407ull;
      const double ang = (r >> 11) * 0x1.0p-53 * 6.283185307179586, rad = 3 + 5 * ((r >> 7) & 0xFF) / 255.0;
      gt.push_back(patch_diff(video, t1, q[n][1], q[n][2], t2, x2, y2, zero_mean));
      base.push_back(patch_diff(video, t1, q[n][1], q[n][2], t2, x2 + rad * std::cos(ang), y2 + rad * std::sin(ang), zero_mean));
    }
  }
  return {gt.empty() ? 0 : median(gt), base.empty() ? 0 : median(base), gt.size()};
}

}  // namespace

TAPTR_TEST(test_deterministic) {
  const auto o = small_synthetic_options();
  const auto a = taptr::generate_synthetic_video(o, 7), b = taptr::generate_synthetic_video(o, 7);
  ck_assert(same(a.video, b.video));
  ck_assert(same(a.queries, b.queries));
  ck_assert(same(a.tracks, b.tracks));
  ck_assert(same(a.occluded, b.occluded));
  ck_assert(same(a.point_layer, b.point_layer));
  const auto c = taptr::generate_synthetic_video(o, 8);
  ck_assert(!same(a.video, c.video));
  ck_assert(!same(a.queries, c.queries));
  ck_assert(!same(a.tracks, c.tracks));
  // LibTorch's global generator is not used: reseeding it changes nothing.
  torch::manual_seed(123);
  ck_assert(same(taptr::generate_synthetic_video(o, 7).video, a.video));
  ck_assert_uint_ne(taptr::synthetic_clip_seed(5, 0), taptr::synthetic_clip_seed(5, 1));
  ck_assert_uint_ne(taptr::synthetic_clip_seed(5, 0), taptr::synthetic_clip_seed(6, 0));
  ck_assert_uint_eq(taptr::synthetic_clip_seed(5, 3), taptr::synthetic_clip_seed(5, 3));
}
END_TEST

TAPTR_TEST(test_shapes_and_queries) {
  auto o = small_synthetic_options();
  o.frames = 10;
  o.height = 48;
  o.width = 80;
  o.points = 50;
  for (uint64_t seed = 0; seed < 4; ++seed) {
    const auto v = taptr::generate_synthetic_video(o, seed);
    ck_assert(v.video.scalar_type() == torch::kUInt8);
    ck_assert(v.video.sizes() == torch::IntArrayRef({10, 48, 80, 3}));
    ck_assert(v.queries.scalar_type() == torch::kFloat32 && v.queries.sizes() == torch::IntArrayRef({50, 3}));
    ck_assert(v.tracks.scalar_type() == torch::kFloat32 && v.tracks.sizes() == torch::IntArrayRef({50, 10, 2}));
    ck_assert(v.occluded.scalar_type() == torch::kBool && v.occluded.sizes() == torch::IntArrayRef({50, 10}));
    ck_assert(v.point_layer.scalar_type() == torch::kInt64 && v.point_layer.size(0) == 50);
    ck_assert(v.visible_layer.scalar_type() == torch::kUInt8 && v.visible_layer.sizes() == torch::IntArrayRef({10, 48, 80}));
    ck_assert(torch::isfinite(v.tracks).all().item<bool>());
    // The video is not flat: every frame has contrast.
    ck_assert(v.video.to(torch::kFloat32).flatten(1).std(1).min().item<double>() > 10.0);
    auto q = v.queries.accessor<float, 2>();
    auto tr = v.tracks.accessor<float, 3>();
    auto oc = v.occluded.accessor<bool, 2>();
    for (int64_t n = 0; n < 50; ++n) {
      const float t = q[n][0];
      ck_assert_msg(t == std::floor(t) && t >= 0 && t < 10, "query %lld frame %g", (long long)n, t);
      ck_assert(q[n][1] >= 0 && q[n][1] <= 79 && q[n][2] >= 0 && q[n][2] <= 47);
      const int64_t ti = static_cast<int64_t>(t);
      ck_assert_msg(!oc[n][ti], "query %lld is occluded at its query frame", (long long)n);
      ck_assert(tr[n][ti][0] == q[n][1] && tr[n][ti][1] == q[n][2]);
    }
    taptr::validate_queries(v.queries, 10, 48, 80, "synthetic");
  }
}
END_TEST

TAPTR_TEST(test_ground_truth_follows_the_pixels) {
  // Exact colours (no lighting, blur, noise): the patch at the ground truth
  // in another frame matches the query's patch, a displaced one does not.
  taptr::SyntheticVideoOptions o;
  o.frames = 24;
  o.height = o.width = 128;
  o.points = 256;
  o.photometric = false;
  size_t pairs = 0;
  for (uint64_t seed = 0; seed < 3; ++seed) {
    const auto v = taptr::generate_synthetic_video(o, 100 + seed);
    const WarpCheck w = warp_check(v, seed, false);
    pairs += w.pairs;
    ck_assert_msg(w.gt < 0.18 * w.baseline, "seed %llu: GT patch difference %.2f vs displaced %.2f",
                  (unsigned long long)seed, w.gt, w.baseline);
    ck_assert_msg(w.baseline > 8.0, "seed %llu: texture too flat (displaced difference %.2f)", (unsigned long long)seed, w.baseline);
  }
  ck_assert(pairs > 3000);
  // With lighting changes, blur and noise the match is looser but still
  // clear once each patch's brightness is removed.
  o.photometric = true;
  for (uint64_t seed = 0; seed < 3; ++seed) {
    const auto v = taptr::generate_synthetic_video(o, 200 + seed);
    const WarpCheck w = warp_check(v, seed, true);
    ck_assert_msg(w.gt < 0.4 * w.baseline, "photometric seed %llu: GT %.2f vs displaced %.2f", (unsigned long long)seed, w.gt,
                  w.baseline);
  }
}
END_TEST

TAPTR_TEST(test_occlusion_matches_the_rendered_layers) {
  taptr::SyntheticVideoOptions o;
  o.frames = 24;
  o.height = o.width = 96;
  o.points = 256;
  o.min_objects = 4;
  o.max_objects = 6;
  int64_t visible = 0, visible_agree = 0, hidden = 0, hidden_agree = 0, outside = 0, object_visible = 0;
  for (uint64_t seed = 0; seed < 6; ++seed) {
    const auto v = taptr::generate_synthetic_video(o, 300 + seed);
    auto tr = v.tracks.accessor<float, 3>();
    auto oc = v.occluded.accessor<bool, 2>();
    auto pl = v.point_layer.accessor<int64_t, 1>();
    auto vl = v.visible_layer.accessor<uint8_t, 3>();
    const int64_t H = o.height, W = o.width;
    for (int64_t n = 0; n < o.points; ++n)
      for (int64_t t = 0; t < o.frames; ++t) {
        const double x = tr[n][t][0], y = tr[n][t][1];
        if (x < 0 || y < 0 || x > W - 1 || y > H - 1) {
          ck_assert_msg(oc[n][t], "point %lld outside the image at frame %lld is not occluded", (long long)n, (long long)t);
          ++outside;
          continue;
        }
        // Compare with the rendered layer map only where the 3x3 pixels
        // around agree among themselves (away from layer edges).
        const int64_t xi = std::lround(x), yi = std::lround(y);
        bool uniform = true;
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            const int64_t xx = std::clamp<int64_t>(xi + dx, 0, W - 1), yy = std::clamp<int64_t>(yi + dy, 0, H - 1);
            uniform = uniform && vl[t][yy][xx] == vl[t][yi][xi];
          }
        if (!uniform) continue;
        const int64_t top = vl[t][yi][xi];
        if (!oc[n][t]) {
          ++visible;
          visible_agree += top == pl[n];
          object_visible += pl[n] > 0;
        } else {
          ++hidden;
          hidden_agree += top > pl[n];  // a nearer layer shows there
        }
      }
  }
  ck_assert_msg(visible > 10000 && hidden > 500 && outside > 100, "visible %lld hidden %lld outside %lld", (long long)visible,
                (long long)hidden, (long long)outside);
  ck_assert_msg(object_visible > 1000, "only %lld visible object samples", (long long)object_visible);
  ck_assert_msg(visible_agree >= 0.998 * visible, "visible points on the top layer: %lld of %lld", (long long)visible_agree,
                (long long)visible);
  ck_assert_msg(hidden_agree >= 0.998 * hidden, "occluded points under a nearer layer: %lld of %lld", (long long)hidden_agree,
                (long long)hidden);
}
END_TEST

TAPTR_TEST(test_late_start_and_point_mix) {
  auto o = small_synthetic_options();
  o.points = 200;
  const auto v = taptr::generate_synthetic_video(o, 11);
  auto q = v.queries.select(1, 0);
  ck_assert_int_eq((q > 0).sum().item<int64_t>(), 50);  // 0.25 of 200
  ck_assert(q.max().item<float>() > 1);                 // spread over the clip, not all frame 1
  ck_assert((v.point_layer == 0).sum().item<int64_t>() > 20);
  ck_assert((v.point_layer > 0).sum().item<int64_t>() > 40);
  o.late_start_fraction = 0;
  ck_assert_int_eq((taptr::generate_synthetic_video(o, 11).queries.select(1, 0) > 0).sum().item<int64_t>(), 0);
  o.late_start_fraction = 1;
  ck_assert_int_eq((taptr::generate_synthetic_video(o, 11).queries.select(1, 0) > 0).sum().item<int64_t>(), 200);
  o.frames = 1;  // no later frame to start at
  const auto one = taptr::generate_synthetic_video(o, 11);
  ck_assert_int_eq((one.queries.select(1, 0) > 0).sum().item<int64_t>(), 0);
  ck_assert(!one.occluded.any().item<bool>());
  o = small_synthetic_options();
  o.min_objects = o.max_objects = 0;
  ck_assert(!taptr::generate_synthetic_video(o, 11).point_layer.any().item<bool>());
}
END_TEST

TAPTR_TEST(test_motion) {
  auto o = small_synthetic_options();
  o.motion_scale = 0;
  o.photometric = false;
  const auto still = taptr::generate_synthetic_video(o, 21);
  ck_assert(torch::equal(still.tracks, still.tracks.select(1, 0).unsqueeze(1).expand_as(still.tracks)));
  ck_assert(torch::equal(still.video, still.video[0].unsqueeze(0).expand_as(still.video)));
  // With motion, points move by several pixels over the clip on average.
  o.motion_scale = 1;
  double mean = 0;
  for (uint64_t seed = 0; seed < 4; ++seed) {
    const auto v = taptr::generate_synthetic_video(o, 30 + seed);
    mean += (v.tracks.select(1, o.frames - 1) - v.tracks.select(1, 0)).norm(2, 1).mean().item<double>() / 4;
  }
  ck_assert_msg(mean > 3.0, "mean displacement over the clip %.2f px", mean);
}
END_TEST

TAPTR_TEST(test_bad_options) {
  struct Case {
    const char* what;
    void (*edit)(taptr::SyntheticVideoOptions&);
  };
  const Case cases[] = {
      {"frames", [](taptr::SyntheticVideoOptions& o) { o.frames = 0; }},
      {"points", [](taptr::SyntheticVideoOptions& o) { o.points = 0; }},
      {"height", [](taptr::SyntheticVideoOptions& o) { o.height = 8; }},
      {"width", [](taptr::SyntheticVideoOptions& o) { o.width = 4; }},
      {"late_start_fraction", [](taptr::SyntheticVideoOptions& o) { o.late_start_fraction = std::nan(""); }},
      {"late_start_fraction", [](taptr::SyntheticVideoOptions& o) { o.late_start_fraction = 1.5; }},
      {"min_objects", [](taptr::SyntheticVideoOptions& o) { o.min_objects = -1; }},
      {"max_objects", [](taptr::SyntheticVideoOptions& o) { o.min_objects = 5, o.max_objects = 3; }},
      {"motion_scale", [](taptr::SyntheticVideoOptions& o) { o.motion_scale = -1; }},
      {"frames x height x width", [](taptr::SyntheticVideoOptions& o) { o.frames = 10000, o.height = o.width = 4096; }},
      {"points x frames", [](taptr::SyntheticVideoOptions& o) { o.frames = 10000, o.points = 1000000; }},
  };
  for (const auto& c : cases) {
    auto o = small_synthetic_options();
    c.edit(o);
    bool thrown = false;
    try {
      taptr::generate_synthetic_video(o, 1);
    } catch (const taptr::Error& e) {
      thrown = true;
      ck_assert_msg(std::string(e.what()).find(c.what) != std::string::npos, "message \"%s\" does not name %s", e.what(), c.what);
    }
    ck_assert_msg(thrown, "no error for bad %s", c.what);
  }
}
END_TEST

TAPTR_TEST(test_tap_clip) {
  auto o = small_synthetic_options();
  const auto v = taptr::generate_synthetic_video(o, 5);
  const taptr::TapClip clip = taptr::to_tap_clip(v);
  ck_assert(clip.extra.at("gt.occluded").scalar_type() == torch::kUInt8);
  std::map<std::string, torch::Tensor> tensors = clip.extra;
  tensors["video"] = clip.video;
  tensors["queries"] = clip.queries;
  const std::string path = taptr_test::scratch_dir("synthetic-video") + "/clip.safetensors";
  taptr::write_safetensors(path, tensors, clip.metadata);
  const taptr::TapClip back = taptr::read_tap_clip(path);
  ck_assert(same(back.video, v.video));
  ck_assert(same(back.queries, v.queries));
  ck_assert(same(back.extra.at("gt.tracks"), v.tracks));
  ck_assert(same(back.extra.at("gt.occluded"), v.occluded.to(torch::kUInt8)));
  ck_assert_str_eq(back.metadata.at("synthetic.seed").c_str(), "5");
  ck_assert_str_eq(back.metadata.at("synthetic.textures").c_str(), "procedural");
}
END_TEST

TAPTR_TEST(test_texture_bank) {
  const std::string dir = taptr_test::scratch_dir("synthetic-bank");
  // A bank of smooth random colour fields.
  torch::manual_seed(0);
  auto tex = torch::nn::functional::interpolate(torch::rand({3, 3, 8, 8}), torch::nn::functional::InterpolateFuncOptions()
                                                                               .size(std::vector<int64_t>{64, 64})
                                                                               .mode(torch::kBilinear)
                                                                               .align_corners(false));
  tex = (tex * 255).to(torch::kUInt8).permute({0, 2, 3, 1}).contiguous();
  taptr::write_safetensors(dir + "/bank.safetensors", {{"textures", tex}});
  const taptr::TextureBank bank = taptr::load_texture_bank(dir + "/bank.safetensors");
  ck_assert(same(bank.textures, tex));
  auto o = small_synthetic_options();
  o.textures = &bank;
  o.texture_bank_fraction = 1;
  const auto v = taptr::generate_synthetic_video(o, 3);
  ck_assert(v.metadata.at("synthetic.layers_from_bank") == std::to_string(std::stoll(v.metadata.at("synthetic.objects")) + 1));
  ck_assert(v.metadata.at("synthetic.textures").find("bank.safetensors") != std::string::npos);
  o.texture_bank_fraction = 0;
  ck_assert(taptr::generate_synthetic_video(o, 3).metadata.at("synthetic.layers_from_bank") == "0");
  o.texture_bank_fraction = 0.5;
  int64_t mixed = 0, layers = 0;
  for (uint64_t seed = 0; seed < 8; ++seed) {
    const auto m = taptr::generate_synthetic_video(o, seed).metadata;
    mixed += std::stoll(m.at("synthetic.layers_from_bank"));
    layers += std::stoll(m.at("synthetic.objects")) + 1;
  }
  ck_assert_msg(mixed > layers / 5 && mixed < layers * 4 / 5, "%lld of %lld layers from the bank", (long long)mixed, (long long)layers);
  // Bad banks.
  taptr::write_safetensors(dir + "/float.safetensors", {{"textures", torch::zeros({2, 32, 32, 3})}});
  taptr::write_safetensors(dir + "/other.safetensors", {{"images", tex}});
  taptr::write_safetensors(dir + "/tiny.safetensors", {{"textures", torch::zeros({2, 8, 8, 3}, torch::kUInt8)}});
  for (const char* f : {"float", "other", "tiny", "missing"}) {
    bool thrown = false;
    try {
      taptr::load_texture_bank(dir + "/" + f + ".safetensors");
    } catch (const taptr::Error& e) {
      thrown = std::string(e.what()).find(f) != std::string::npos;
    }
    ck_assert_msg(thrown, "bank %s: no error naming the file", f);
  }
}
END_TEST

TAPTR_TEST(test_taptr_synth) {
  const char* tool = std::getenv("TAPTR_SYNTH");
  ck_assert_msg(tool != nullptr, "TAPTR_SYNTH is not set");
  const std::string dir = taptr_test::scratch_dir("taptr-synth");
  const std::string args = "--clips 3 --seed 9 --frames 6 --size 32x48 --points 20";
  auto r = taptr_test::run_tool(tool, "--out '" + dir + "/a' " + args, dir);
  ck_assert_msg(r.status == 0, "taptr-synth failed: %s", r.err.c_str());
  ck_assert(r.out.find("clips=3 generate_ms_mean=") != std::string::npos);
  r = taptr_test::run_tool(tool, "--out '" + dir + "/b' --start 1 --clips 2 --seed 9 --frames 6 --size 32x48 --points 20", dir);
  ck_assert_msg(r.status == 0, "taptr-synth failed: %s", r.err.c_str());
  for (int i = 0; i < 3; ++i) {
    const std::string name = "/clip-000" + std::to_string(i) + ".safetensors";
    const taptr::TapClip c = taptr::read_tap_clip(dir + "/a" + name);
    ck_assert(c.video.sizes() == torch::IntArrayRef({6, 32, 48, 3}));
    ck_assert(c.extra.at("gt.tracks").sizes() == torch::IntArrayRef({20, 6, 2}));
    ck_assert(c.metadata.at("synthetic.index") == std::to_string(i));
    // The same clip from a run that starts at another index.
    if (i > 0) ck_assert(taptr_test::slurp(dir + "/a" + name) == taptr_test::slurp(dir + "/b" + name));
  }
  ck_assert(taptr_test::slurp(dir + "/a/clip-0000.safetensors") != taptr_test::slurp(dir + "/a/clip-0001.safetensors"));
  ck_assert(!taptr_test::exists(dir + "/b/clip-0000.safetensors"));
  for (const char* bad : {"--clips 0", "--frames 0", "--size 8", "--points x", "--objects 4-2", "--textures /nonexistent.safetensors",
                          "--bogus"}) {
    r = taptr_test::run_tool(tool, "--out '" + dir + "/c' " + bad, dir);
    ck_assert_msg(r.status == 1 && r.err.rfind("taptr-synth: ", 0) == 0 && taptr_test::count_lines(r.err) == 1,
                  "%s: status %d, stderr \"%s\"", bad, r.status, r.err.c_str());
  }
  r = taptr_test::run_tool(tool, "--bench --clips 2 --frames 4 --size 32 --points 8", dir);
  ck_assert_msg(r.status == 0 && r.out.find("clips=2 ") != std::string::npos, "--bench: %s", r.err.c_str());
}
END_TEST

TAPTR_TEST(test_make_texture_bank) {
  const char* tool = std::getenv("MAKE_TEXTURE_BANK");
  ck_assert_msg(tool != nullptr, "MAKE_TEXTURE_BANK is not set");
  const std::string dir = taptr_test::scratch_dir("make-texture-bank");
  // Two noise photographs, one in a folder that names opencv.
  const std::string make = "/usr/bin/python3 -c 'import numpy as np, os; from PIL import Image; r = np.random.default_rng(0); "
                           "os.makedirs(\"" + dir + "/photos\"); os.makedirs(\"" + dir + "/opencv\"); "
                           "[Image.fromarray(r.integers(0, 256, (200, 300, 3), dtype=np.uint8)).save(p) for p in "
                           "(\"" + dir + "/photos/a.png\", \"" + dir + "/photos/b.jpg\", \"" + dir + "/opencv/c.png\")]'";
  ck_assert_int_eq(std::system(make.c_str()), 0);
  auto r = taptr_test::run_tool(tool, "--out '" + dir + "/bank.safetensors' --count 6 --size 32 '" + dir + "/photos'", dir);
  ck_assert_msg(r.status == 0, "make-texture-bank failed: %s", r.err.c_str());
  const taptr::TextureBank bank = taptr::load_texture_bank(dir + "/bank.safetensors");
  ck_assert(bank.textures.sizes() == torch::IntArrayRef({6, 32, 32, 3}));
  ck_assert(bank.textures.to(torch::kFloat32).std().item<double>() > 20);
  r = taptr_test::run_tool(tool, "--out '" + dir + "/again.safetensors' --count 6 --size 32 '" + dir + "/photos'", dir);
  ck_assert(r.status == 0 && taptr_test::slurp(dir + "/bank.safetensors") == taptr_test::slurp(dir + "/again.safetensors"));
  r = taptr_test::run_tool(tool, "--out '" + dir + "/other.safetensors' --seed 1 --count 6 --size 32 '" + dir + "/photos'", dir);
  ck_assert(r.status == 0 && taptr_test::slurp(dir + "/bank.safetensors") != taptr_test::slurp(dir + "/other.safetensors"));
  // The generator takes it.
  auto o = small_synthetic_options();
  o.textures = &bank;
  ck_assert(taptr::generate_synthetic_video(o, 1).video.size(0) == o.frames);
  // Refused: opencv-doc's images, bad sizes, missing inputs; nothing is written.
  for (const std::string& bad : std::vector<std::string>{"'" + dir + "/opencv'", "--size 8 '" + dir + "/photos'", "'" + dir + "/none'"}) {
    r = taptr_test::run_tool(tool, "--out '" + dir + "/bad.safetensors' " + bad, dir);
    ck_assert_msg(r.status == 1 && r.err.rfind("make-texture-bank: ", 0) == 0, "%s: status %d, stderr %s", bad.c_str(), r.status,
                  r.err.c_str());
    ck_assert(!taptr_test::exists(dir + "/bad.safetensors"));
  }
  ck_assert(r.err.find("none") != std::string::npos);
}
END_TEST

int main() {
  torch::set_num_threads(1);
  return taptr_test::run_cases("synthetic-video", {{"core", 120, false}});
}
