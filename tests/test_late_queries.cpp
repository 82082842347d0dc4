// The default model on points queried when they first appear. A camera pans
// over a still textured scene, so texture columns enter the view at the left
// border one after another; each entering point is queried at its first
// visible frame, right at the border, as the TAP-Vid 'first' protocol does.
// Its truth afterwards is exact (the pan is a whole number of pixels a
// frame). The shipped model must carry such points into the view and call
// them visible: the weakness of docs/evaluation.md, "Late queries", where
// entering points were held at the border for their first frames and
// called occluded.
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include <check.h>

#include "taptr/io/model_file.h"
#include "taptr/synthetic/procedural_texture.h"
#include "taptr/synthetic/random.h"
#include "taptr/tracking/online_tracker.h"
#include "test_common.h"

namespace {

constexpr int64_t kSize = 256, kFrames = 40, kSpeed = 2;  // pixels a frame, content moving right

struct PanClip {
  torch::Tensor video;    // uint8 [T, H, W, 3]
  torch::Tensor queries;  // float32 [N, 3] (t, x, y)
  std::vector<bool> entering;
};

// Frame t shows texture columns [X0 - kSpeed t, X0 - kSpeed t + kSize).
PanClip make_pan_clip(uint64_t seed) {
  taptr::SynthRng rng(seed);
  const int64_t x0 = kSpeed * kFrames;
  auto texture = taptr::procedural_texture(rng, kSize, kSize + x0);  // [3, H, W + x0]
  PanClip c;
  std::vector<torch::Tensor> frames;
  for (int64_t t = 0; t < kFrames; ++t) frames.push_back(texture.narrow(2, x0 - kSpeed * t, kSize));
  c.video = (torch::stack(frames).permute({0, 2, 3, 1}) * 255).round().clamp(0, 255).to(torch::kUInt8).contiguous();
  std::vector<float> q;
  // Entering: queried at its first visible frame, within the first kSpeed
  // columns; frames 1..23, so every point has 16+ frames after its query.
  for (int64_t i = 0; i < 48; ++i) {
    const int64_t t = 1 + i % 23;
    q.insert(q.end(), {static_cast<float>(t), static_cast<float>((i * 7) % kSpeed) + 0.25f,
                       static_cast<float>(12 + (i * 37) % (kSize - 24))});
    c.entering.push_back(true);
  }
  // Control: in the open at frame 0, far enough from the right border to
  // stay in view.
  for (int64_t i = 0; i < 32; ++i) {
    q.insert(q.end(), {0.f, static_cast<float>(24 + (i * 29) % 120), static_cast<float>(12 + (i * 53) % (kSize - 24))});
    c.entering.push_back(false);
  }
  c.queries = torch::tensor(q).view({-1, 3});
  return c;
}

struct GroupScore {
  double tracked = 0;  // share of the frames after the query: called visible and within 4 px
  double visible = 0;  // share called visible
  int64_t entries = 0;
  std::vector<std::vector<float>> errors_by_age = std::vector<std::vector<float>>(kFrames);
};

float median(std::vector<float> v) {
  if (v.empty()) return NAN;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

void score(const PanClip& c, const taptr::ClipTracks& r, GroupScore& entering, GroupScore& open) {
  auto tracks = r.tracks.to(torch::kFloat32).contiguous();
  auto occluded = r.occluded.to(torch::kBool).contiguous();
  for (int64_t n = 0; n < c.queries.size(0); ++n) {
    const int64_t tq = static_cast<int64_t>(c.queries[n][0].item<float>());
    const float xq = c.queries[n][1].item<float>(), yq = c.queries[n][2].item<float>();
    GroupScore& g = c.entering[n] ? entering : open;
    for (int64_t t = tq + 1; t < kFrames; ++t) {
      const float x = xq + static_cast<float>(kSpeed * (t - tq));
      if (x > kSize - 1) break;
      const float dx = tracks[n][t][0].item<float>() - x, dy = tracks[n][t][1].item<float>() - yq;
      const bool vis = !occluded[n][t].item<bool>();
      g.visible += vis;
      g.tracked += vis && std::sqrt(dx * dx + dy * dy) < 4.0f;
      g.errors_by_age[t - tq].push_back(std::sqrt(dx * dx + dy * dy));
      ++g.entries;
    }
  }
}

}  // namespace

TAPTR_TEST(test_points_entering_the_view_are_tracked_in) {
  // TAPTR_LATE_QUERY_MODEL measures another model file the same way.
  const char* other = std::getenv("TAPTR_LATE_QUERY_MODEL");
  auto model = taptr::load_model_file(other != nullptr && *other ? other : taptr::default_model_path());
  GroupScore entering, open;
  for (uint64_t seed : {11u, 12u}) {
    const PanClip c = make_pan_clip(seed);
    taptr::ClipOptions o;  // the model alone: no refinement
    o.subpixel_refinement = false;
    score(c, taptr::track_clip_online(model, c.video, c.queries, o), entering, open);
  }
  const double e_tracked = entering.tracked / entering.entries, e_visible = entering.visible / entering.entries;
  const double o_tracked = open.tracked / open.entries;
  std::printf("median error of the entering points (px) by frames since the query:");
  for (int64_t age : {1, 2, 4, 8, 16, 24}) std::printf(" %lld: %.2f", (long long)age, median(entering.errors_by_age[age]));
  std::printf("\n");
  std::printf("entering points: %.3f tracked, %.3f called visible (%lld entries); frame-0 points in the open: %.3f tracked\n",
              e_tracked, e_visible, (long long)entering.entries, o_tracked);
  ck_assert_msg(o_tracked > 0.9, "the pan itself is not tracked (%.3f of the open points' entries)", o_tracked);
  // The 21,200-step model of the previous release: 0.820 called visible,
  // 0.576 tracked. The floors pin what training with first-visible queries
  // gained (0.965 and 0.680 for the shipped model); the aim, tracked as well
  // as the open points, is not reached.
  ck_assert_msg(e_visible > 0.93, "entering points called occluded in %.1f %% of their visible frames",
                100 * (1 - e_visible));
  ck_assert_msg(e_tracked > 0.65, "only %.1f %% of the entering points' frames tracked (open points: %.1f %%)",
                100 * e_tracked, 100 * o_tracked);
}
END_TEST

int main() {
  torch::set_num_threads(1);
  return taptr_test::run_cases("late-queries", {{"core", 600, false}});
}
