// Training augmentation: every change keeps the clip consistent. Flips move
// the tracks with the pixels, erased and pasted boxes occlude exactly the
// points they cover (never at a query frame), blur leaves the tracks alone,
// the camera panning moves the tracks with its zoom and crop, restarts move
// queries to later visible frames, and a seed gives one result.

#include <cmath>
#include <string>

#include "taptr/runtime/cpu_kernels.h"
#include "taptr/runtime/threads.h"
#include "taptr/synthetic/video.h"
#include "taptr/training/training_augmentation.h"
#include "test_common.h"

#include <check.h>

namespace {

taptr::SyntheticVideo make_clip(uint64_t seed) {
  taptr::SyntheticVideoOptions o;
  o.frames = 10;
  o.height = 64;
  o.width = 80;  // not square, so that the two flips differ
  o.points = 48;
  auto v = taptr::generate_synthetic_video(o, seed);
  v.occluded = v.occluded.to(torch::kBool);
  return v;
}

// Nothing happens unless a test turns it on.
taptr::AugmentationOptions nothing() {
  taptr::AugmentationOptions o;
  o.erase_probability = 0;
  o.paste_probability = 0;
  o.color_jitter_probability = 0;
  o.blur_probability = 0;
  o.panning_probability = 0;
  o.flip_probability = 0;
  o.restart_fraction = 0;
  return o;
}

// Boxes large enough to cover some of the clip's points in every frame.
taptr::AugmentationOptions large_boxes() {
  auto o = nothing();
  o.erase_min_side = 0.2;
  o.erase_max_side = 0.4;
  return o;
}

taptr::SyntheticVideo augmented(const taptr::SyntheticVideo& clip, const taptr::AugmentationOptions& o, uint64_t seed) {
  taptr::SyntheticVideo v = clip;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  taptr::augment_training_clip(v, o, gen);
  return v;
}

// The colour at the pixel nearest to each point, [N, T, 3] (clamped inside the frame).
torch::Tensor colour_under_points(const taptr::SyntheticVideo& v) {
  const int64_t T = v.video.size(0), H = v.video.size(1), W = v.video.size(2), N = v.tracks.size(0);
  auto x = v.tracks.select(2, 0).round().clamp(0, W - 1).to(torch::kLong);
  auto y = v.tracks.select(2, 1).round().clamp(0, H - 1).to(torch::kLong);
  auto t = torch::arange(T).view({1, T}).expand({N, T});
  return v.video.index({t, y, x}).to(torch::kInt32);
}

bool inside(const taptr::SyntheticVideo& v, int64_t n, int64_t t) {
  const double x = v.tracks[n][t][0].item<double>(), y = v.tracks[n][t][1].item<double>();
  return x >= -0.5 && y >= -0.5 && x < v.video.size(2) - 0.5 && y < v.video.size(1) - 0.5;
}

// For boxes (erased or pasted): originally visible points that stay visible
// keep the colour under them, newly occluded ones are never at their query
// frame, and some points were covered. Returns the number newly occluded.
int64_t check_box_occlusion(const taptr::SyntheticVideo& before, const taptr::SyntheticVideo& after) {
  ck_assert(torch::equal(before.tracks, after.tracks));
  ck_assert(torch::equal(before.queries, after.queries));
  ck_assert_msg(!(before.occluded & ~after.occluded).any().item<bool>(), "a box made an occluded point visible");
  auto newly = after.occluded & ~before.occluded;
  auto qframes = before.queries.select(1, 0).round().to(torch::kLong);
  const int64_t N = before.tracks.size(0), T = before.video.size(0);
  auto c0 = colour_under_points(before), c1 = colour_under_points(after);
  for (int64_t n = 0; n < N; ++n) {
    const int64_t q = qframes[n].item<int64_t>();
    ck_assert_msg(!newly[n][q].item<bool>(), "point %lld occluded at its query frame", (long long)n);
    for (int64_t t = 0; t < T; ++t) {
      if (after.occluded[n][t].item<bool>() || !inside(before, n, t)) continue;
      ck_assert_msg(torch::equal(c0[n][t], c1[n][t]), "point %lld stays visible at frame %lld under a changed pixel",
                    (long long)n, (long long)t);
    }
  }
  // Frame 0 is never touched.
  ck_assert(torch::equal(before.video[0], after.video[0]));
  return newly.sum().item<int64_t>();
}

TAPTR_TEST(test_flips_move_tracks_with_pixels) {
  auto clip = make_clip(11);
  auto o = nothing();
  o.flip_probability = 1;  // both flips
  auto v = augmented(clip, o, 1);
  const int64_t H = clip.video.size(1), W = clip.video.size(2);
  ck_assert(torch::equal(v.video, clip.video.flip({1, 2})));
  auto expected_x = (W - 1) - clip.tracks.select(2, 0), expected_y = (H - 1) - clip.tracks.select(2, 1);
  ck_assert(torch::allclose(v.tracks.select(2, 0), expected_x));
  ck_assert(torch::allclose(v.tracks.select(2, 1), expected_y));
  ck_assert(torch::allclose(v.queries.select(1, 1), (W - 1) - clip.queries.select(1, 1)));
  ck_assert(torch::allclose(v.queries.select(1, 2), (H - 1) - clip.queries.select(1, 2)));
  ck_assert(torch::equal(v.occluded, clip.occluded));
  // And so the colour under every point is the same as before.
  ck_assert(torch::equal(colour_under_points(v), colour_under_points(clip)));
}
END_TEST

TAPTR_TEST(test_erased_boxes_occlude_what_they_cover) {
  auto clip = make_clip(12);
  auto o = large_boxes();
  o.erase_probability = 1;
  auto v = augmented(clip, o, 2);
  ck_assert(!torch::equal(v.video, clip.video));
  const int64_t newly = check_box_occlusion(clip, v);
  ck_assert_msg(newly > 0, "no point was covered by boxes of 20-40%% of the frame in 9 frames");
}
END_TEST

TAPTR_TEST(test_pasted_boxes_come_from_the_clip_and_occlude) {
  auto clip = make_clip(13);
  auto o = large_boxes();
  o.paste_probability = 1;
  auto v = augmented(clip, o, 3);
  ck_assert(!torch::equal(v.video, clip.video));
  const int64_t newly = check_box_occlusion(clip, v);
  ck_assert_msg(newly > 0, "no point was covered by pasted boxes");
  // A pasted box is not a flat fill: the changed pixels of a frame vary.
  for (int64_t t = 1; t < clip.video.size(0); ++t) {
    auto changed = (v.video[t] != clip.video[t]).any(-1);
    if (changed.sum().item<int64_t>() < 16) continue;
    auto pixels = v.video[t].index({changed}).to(torch::kFloat32);
    ck_assert_msg(pixels.std(0).max().item<double>() > 1.0, "frame %lld: pasted pixels are uniform", (long long)t);
  }
}
END_TEST

TAPTR_TEST(test_blur_changes_pixels_not_tracks) {
  auto clip = make_clip(14);
  auto o = nothing();
  o.blur_probability = 1;
  auto v = augmented(clip, o, 4);
  ck_assert(torch::equal(v.tracks, clip.tracks) && torch::equal(v.occluded, clip.occluded) &&
            torch::equal(v.queries, clip.queries));
  ck_assert(!torch::equal(v.video, clip.video));
  // A blur keeps the mean colour (reflected edges) and lowers the gradient energy.
  auto f0 = clip.video.to(torch::kFloat32), f1 = v.video.to(torch::kFloat32);
  ck_assert_double_lt(std::abs(f0.mean().item<double>() - f1.mean().item<double>()), 1.0);
  auto grad = [](const torch::Tensor& f) {
    return (f.narrow(2, 1, f.size(2) - 1) - f.narrow(2, 0, f.size(2) - 1)).abs().mean().item<double>();
  };
  ck_assert_double_lt(grad(f1), grad(f0));
}
END_TEST

// A ramp image (red = x, green = y) comes through bilinear resampling
// unchanged, so after the panning the colour under a visible point says
// where in the original frame it was read: at the point's original position.
TAPTR_TEST(test_panning_moves_tracks_with_pixels) {
  auto clip = make_clip(17);
  const int64_t T = clip.video.size(0), H = clip.video.size(1), W = clip.video.size(2), N = clip.tracks.size(0);
  auto ramp_x = torch::arange(W).view({1, 1, W}).expand({T, H, W});
  auto ramp_y = torch::arange(H).view({1, H, 1}).expand({T, H, W});
  clip.video = torch::stack({ramp_x, ramp_y, torch::full({T, H, W}, 128, torch::kLong)}, -1).to(torch::kUInt8).contiguous();
  auto o = nothing();
  o.panning_probability = 1;
  auto v = augmented(clip, o, 6);
  ck_assert(!torch::equal(v.video, clip.video));
  ck_assert_msg((v.tracks - clip.tracks).abs().max().item<double>() > 1.0, "the panning did not move the tracks");
  auto colour = colour_under_points(v);
  int64_t checked = 0, newly_occluded = 0;
  for (int64_t n = 0; n < N; ++n) {
    // A point that left the crop for good is replaced by a copy of another.
    bool copy = false;
    for (int64_t m = 0; m < N && !copy; ++m) copy = m != n && torch::equal(v.tracks[n], v.tracks[m]);
    const int64_t q = std::lround(v.queries[n][0].item<double>());
    ck_assert_msg(!v.occluded[n][q].item<bool>(), "point %lld is occluded at its query frame", (long long)n);
    ck_assert(torch::equal(v.queries[n].narrow(0, 1, 2), v.tracks[n][q]));
    if (copy) continue;
    const int64_t q0 = std::lround(clip.queries[n][0].item<double>());
    if (!v.occluded[n][q0].item<bool>()) ck_assert_int_eq(q, q0);
    for (int64_t t = 0; t < T; ++t) {
      const double x = v.tracks[n][t][0].item<double>(), y = v.tracks[n][t][1].item<double>();
      const bool outside = x < 0 || y < 0 || x > W - 1 || y > H - 1;
      ck_assert_msg(v.occluded[n][t].item<bool>() == (clip.occluded[n][t].item<bool>() || outside),
                    "point %lld, frame %lld: occlusion is not the original's or the crop's", (long long)n, (long long)t);
      newly_occluded += outside && !clip.occluded[n][t].item<bool>();
      const double x0 = clip.tracks[n][t][0].item<double>(), y0 = clip.tracks[n][t][1].item<double>();
      // Next to the frame's edge the ramp blends with the black padding.
      if (v.occluded[n][t].item<bool>() || x0 < 1.5 || y0 < 1.5 || x0 > W - 2.5 || y0 > H - 2.5) continue;
      // The nearest pixel is at most half a pixel away, and the zoom is near 1.
      ck_assert_msg(std::abs(colour[n][t][0].item<double>() - x0) <= 1.1 && std::abs(colour[n][t][1].item<double>() - y0) <= 1.1,
                    "point %lld, frame %lld: read at (%d, %d), tracked from (%.2f, %.2f)", (long long)n, (long long)t,
                    colour[n][t][0].item<int>(), colour[n][t][1].item<int>(), x0, y0);
      ++checked;
    }
  }
  ck_assert_int_gt(checked, N * T / 3);
  ck_assert_msg(newly_occluded > 0, "no point left the crop");
}
END_TEST

TAPTR_TEST(test_restarts_move_queries_to_later_visible_frames) {
  auto clip = make_clip(15);
  auto o = nothing();
  o.restart_fraction = 1;
  auto v = augmented(clip, o, 5);
  ck_assert(torch::equal(v.tracks, clip.tracks) && torch::equal(v.video, clip.video));
  int64_t moved = 0;
  for (int64_t n = 0; n < clip.tracks.size(0); ++n) {
    const int64_t q0 = std::lround(clip.queries[n][0].item<double>()), q1 = std::lround(v.queries[n][0].item<double>());
    ck_assert_int_ge(q1, q0);
    ck_assert(!v.occluded[n][q1].item<bool>());
    ck_assert(torch::equal(v.queries[n].narrow(0, 1, 2), clip.tracks[n][q1]));
    for (int64_t t = 0; t < q1; ++t) ck_assert(v.occluded[n][t].item<bool>());
    for (int64_t t = q1; t < clip.video.size(0); ++t)
      ck_assert(v.occluded[n][t].item<bool>() == clip.occluded[n][t].item<bool>());
    moved += q1 > q0;
  }
  ck_assert_int_gt(moved, 0);
}
END_TEST

TAPTR_TEST(test_a_seed_gives_one_result) {
  auto clip = make_clip(16);
  taptr::AugmentationOptions o;  // the defaults, with paste and blur on
  o.paste_probability = 0.5;
  o.blur_probability = 0.5;
  o.panning_probability = 0.5;
  auto a = augmented(clip, o, 7), b = augmented(clip, o, 7), c = augmented(clip, o, 8);
  ck_assert(torch::equal(a.video, b.video) && torch::equal(a.tracks, b.tracks));
  ck_assert(torch::equal(a.occluded, b.occluded) && torch::equal(a.queries, b.queries));
  ck_assert(!torch::equal(a.video, c.video) || !torch::equal(a.queries, c.queries));
  // The input clip is left as it was.
  ck_assert(torch::equal(clip.video, make_clip(16).video));
}
END_TEST

TAPTR_TEST(test_probabilities_are_recorded_and_default_to_off) {
  taptr::AugmentationOptions o;
  ck_assert(o.paste_probability == 0 && o.blur_probability == 0 && o.panning_probability == 0);
  o.paste_probability = 0.5;
  o.blur_probability = 0.25;
  o.panning_probability = 1;
  auto back = taptr::AugmentationOptions::from_json(taptr::Json::parse(o.to_json().dump()));
  ck_assert(back.paste_probability == 0.5 && back.blur_probability == 0.25 && back.panning_probability == 1);
  auto old = taptr::AugmentationOptions::from_json(taptr::Json::object());
  ck_assert(old.paste_probability == 0 && old.blur_probability == 0 && old.panning_probability == 0);
}
END_TEST

}  // namespace

int main() {
  taptr::prefer_avx512_kernels();  // as the tools and the element do
  taptr::set_cpu_threads(1);
  return taptr_test::run_cases("training-augmentation", {{"augmentation", 120, false}});
}
