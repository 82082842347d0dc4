// Correction feedback (OnlineOptions::correction_feedback): the positions the
// late-query motion and the re-acquisition report become the model's own for
// the windows still to decode. Checked on clips from a still camera with
// objects crossing a low-texture ground, where both stages correct points:
//   - with both stages off, the option changes nothing (it feeds back their
//     corrections only);
//   - with them on, it changes the tracks (the model tracks on from the
//     corrected positions), and only after the first frame: a correction of
//     frame t reaches the model's frames after t;
//   - every position stays finite.
// Whether it tracks better is measured on real footage and rendered photos
// (docs/online-tracker.md, "Correction feedback"); on these rendered grounds
// it is about even, which the test prints.
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <check.h>

#include "taptr/io/model_file.h"
#include "taptr/synthetic/video.h"
#include "taptr/tracking/offline_tracker.h"
#include "taptr/tracking/online_tracker.h"
#include "test_common.h"

namespace {

// Share of the visible frames of background points within 2 px of the truth.
double within_2px(const taptr::SyntheticVideo& v, const taptr::ClipTracks& r) {
  auto err = (r.tracks - v.tracks).pow(2).sum(-1).sqrt();
  auto visible = (~v.occluded) & (v.point_layer == 0).unsqueeze(1);
  return (visible & (err <= 2)).sum().item<double>() / std::max(1.0, visible.sum().item<double>());
}

}  // namespace

TAPTR_TEST(test_feedback_of_the_corrections) {
  auto model = taptr::load_model_file(taptr::default_model_path());
  taptr::SyntheticVideoOptions vo;
  vo.frames = 24;
  vo.points = 128;
  vo.crossing_clip_fraction = 1;
  vo.ground_crossing_fraction = 1;
  double moved = 0;
  for (uint64_t seed : {3u, 5u}) {
    const auto v = taptr::generate_synthetic_video(vo, seed);
    taptr::ClipOptions o;
    o.subpixel_refinement = true;
    o.support_points = 256;
    const auto on = taptr::track_clip_online(model, v.video, v.queries, o);
    o.correction_feedback = false;
    const auto off = taptr::track_clip_online(model, v.video, v.queries, o);
    ck_assert(torch::isfinite(on.tracks).all().item<bool>());
    ck_assert_msg(torch::equal(on.tracks.select(1, 0), off.tracks.select(1, 0)), "seed %llu: frame 0 differs",
                  (unsigned long long)seed);
    moved = std::max(moved, (on.tracks - off.tracks).abs().max().item<double>());
    std::printf("seed %llu: background points' visible frames within 2 px: %.4f with the feedback, %.4f without\n",
                (unsigned long long)seed, within_2px(v, on), within_2px(v, off));

    // Without the two stages there is nothing to feed back.
    o.late_query_motion = false;
    o.reacquisition = false;
    const auto plain_off = taptr::track_clip_online(model, v.video, v.queries, o);
    o.correction_feedback = true;
    const auto plain_on = taptr::track_clip_online(model, v.video, v.queries, o);
    ck_assert_msg(torch::equal(plain_on.tracks, plain_off.tracks) && torch::equal(plain_on.occluded, plain_off.occluded),
                  "seed %llu: the feedback changes tracks without the stages it feeds back", (unsigned long long)seed);
  }
  ck_assert_msg(moved > 1, "the feedback changes no track by more than 1 px (%.3f)", moved);
}
END_TEST

int main() {
  torch::set_num_threads(1);
  return taptr_test::run_cases("correction-feedback", {{"core", 600, false}});
}
