// Parity with the official TAPTR v1 implementation on the reference
// fixtures: final tracks/visibility/occlusion and every exported
// intermediate, so that a mismatch names the block that is wrong.
// TAPTR_TEST_DEVICE=cuda (or cuda:N) runs the same comparisons on that
// device (tools/device-session.sh), with TF32 off so that float32 means
// float32 there too.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>

#include "taptr/io/json.h"
#include "taptr/io/model_file.h"
#include "taptr/io/safetensors.h"
#include "taptr/runtime/cpu_kernels.h"
#include "taptr/runtime/threads.h"
#include "taptr/tracking/offline_tracker.h"
#include "test_common.h"

using namespace taptr;

namespace {

torch::Device test_device() {
  const char* d = std::getenv("TAPTR_TEST_DEVICE");
  return parse_device(d != nullptr && *d != '\0' ? d : "cpu");
}

TaptrModel& fixture_model() {
  static TaptrModel model = [] {
    TaptrModel m = load_model_file(taptr_test::fixture("tiny-r18.weights.safetensors"));
    m->to(test_device());
    return m;
  }();
  return model;
}

struct Comparison {
  int compared = 0;
  int failed = 0;
};

// Relative tolerance (times max|ref|) for per-frame features, absolute for logits.
double tolerance_for(const std::string& name, const torch::Tensor& ref) {
  const double scale = ref.abs().max().item<double>();
  if (name.find("loc_logit") != std::string::npos || name.find(".cls.") != std::string::npos ||
      name.find("vis_logits") != std::string::npos)
    return 1e-3;
  return 1e-4 * std::max(scale, 1.0);
}

void compare(const std::string& clip, const std::string& name, const torch::Tensor& ours, const torch::Tensor& ref,
             double tol, Comparison& c) {
  ++c.compared;
  if (ours.sizes() != ref.sizes()) {
    ++c.failed;
    std::fprintf(stderr, "%s %s: shape %s, reference %s\n", clip.c_str(), name.c_str(), c10::str(ours.sizes()).c_str(),
                 c10::str(ref.sizes()).c_str());
    return;
  }
  const double err = (ours.to(torch::kCPU).to(torch::kFloat64) - ref.to(torch::kFloat64)).abs().max().item<double>();
  const bool ok = err <= tol;
  if (!ok) ++c.failed;
  if (!ok || std::getenv("TAPTR_TEST_VERBOSE"))
    std::fprintf(stderr, "%s %-34s max err %.3g (tol %.3g)%s\n", clip.c_str(), name.c_str(), err, tol, ok ? "" : "  FAIL");
}

void check_clip(const std::string& file, bool swap_hw) {
  const std::string path = taptr_test::fixture(file);
  SafetensorsFile f = read_safetensors(path);
  Json meta = Json::parse(f.metadata.at("taptr.clip"));
  const int64_t debug_frame = meta.at("debug_frame").as_int();
  const auto& video = f.tensors.at("video");
  const auto& queries = f.tensors.at("queries");
  const int64_t T = video.size(0), H = video.size(1), W = video.size(2), N = queries.size(0);

  std::map<std::string, torch::Tensor> debug;
  ClipOptions opts;
  opts.input_height = opts.input_width = -1;  // the fixtures are at model resolution
  opts.offline.official_hw_swap = swap_hw;
  opts.offline.debug_frame = debug_frame;
  opts.offline.sink = [&](const std::string& name, const torch::Tensor& t) { debug[name] = t.to(torch::kCPU).clone(); };
  opts.device = test_device();
  ClipTracks out = track_clip(fixture_model(), video, queries, opts);
  out.tracks = out.tracks.to(torch::kCPU), out.visibility = out.visibility.to(torch::kCPU);
  out.occluded = out.occluded.to(torch::kCPU);
  for (auto& l : out.raw.loc_logits) l = l.to(torch::kCPU);
  for (auto& l : out.raw.vis_logits) l = l.to(torch::kCPU);

  // Frames t >= query frame count; earlier ones hold constants the metrics ignore.
  auto counted = torch::arange(T).unsqueeze(0) >= queries.select(1, 0).to(torch::kLong).unsqueeze(1);  // [N, T]
  auto masked = [&](const torch::Tensor& x) {
    auto m = counted;
    while (m.dim() < x.dim()) m = m.unsqueeze(-1);
    return torch::where(m, x.to(torch::kFloat64), torch::zeros({1}, torch::kFloat64));
  };

  Comparison c;
  compare(file, "ref.tracks", masked(out.tracks), masked(f.tensors.at("ref.tracks")), 1e-2, c);
  compare(file, "ref.visibility", masked(out.visibility), masked(f.tensors.at("ref.visibility")), 1e-3, c);
  {
    ++c.compared;
    auto diff = (masked(out.occluded) != masked(f.tensors.at("ref.occluded"))).sum().item<int64_t>();
    if (diff != 0) {
      ++c.failed;
      std::fprintf(stderr, "%s ref.occluded: %lld flags differ\n", file.c_str(), static_cast<long long>(diff));
    }
  }
  const int64_t D = static_cast<int64_t>(out.raw.loc_logits.size());
  compare(file, "ref.loc_logit", masked(out.raw.loc_logits.back()), masked(f.tensors.at("ref.loc_logit")), 1e-3, c);
  compare(file, "ref.vis_logits", masked(out.raw.vis_logits.back()), masked(f.tensors.at("ref.vis_logits")), 1e-3, c);
  for (int64_t l = 0; l < D; ++l) {
    const std::string sl = "layer" + std::to_string(l);
    compare(file, "debug.final.loc_logit." + sl, masked(out.raw.loc_logits[l]),
            masked(f.tensors.at("debug.final.loc_logit." + sl)), 1e-3, c);
    compare(file, "debug.final.vis_logits." + sl, masked(out.raw.vis_logits[l]),
            masked(f.tensors.at("debug.final.vis_logits." + sl)), 1e-3, c);
  }

  // Window schedule and which windows were decoded.
  auto win = f.tensors.at("debug.windows");
  ++c.compared;
  bool windows_ok = win.size(0) == static_cast<int64_t>(out.raw.windows.size());
  for (int64_t i = 0; windows_ok && i < win.size(0); ++i) {
    const auto& w = out.raw.windows[i];
    windows_ok = win[i][0].item<int64_t>() == w.id && win[i][1].item<int64_t>() == w.head &&
                 win[i][2].item<int64_t>() == w.tail && win[i][3].item<int64_t>() == (w.decoded ? 1 : 0);
  }
  if (!windows_ok) {
    ++c.failed;
    std::fprintf(stderr, "%s debug.windows: schedule differs\n", file.c_str());
  }

  // Every exported intermediate.
  for (const auto& kv : f.tensors) {
    const std::string& name = kv.first;
    if (name.rfind("debug.", 0) != 0 || name == "debug.windows" || name.rfind("debug.final.", 0) == 0) continue;
    auto it = debug.find(name);
    if (it == debug.end()) {
      ++c.compared;
      ++c.failed;
      std::fprintf(stderr, "%s %s: not produced\n", file.c_str(), name.c_str());
      continue;
    }
    torch::Tensor ours = it->second, ref = kv.second;
    // Window tensors: only entries of tracked (frame, point) pairs have a
    // defined meaning for logits; compare everything else as is.
    compare(file, name, ours, ref, tolerance_for(name, ref), c);
  }
  std::fprintf(stderr, "%s: %d comparisons, %d failed (T=%lld N=%lld %lldx%lld)\n", file.c_str(), c.compared, c.failed,
               static_cast<long long>(T), static_cast<long long>(N), static_cast<long long>(H), static_cast<long long>(W));
  ck_assert_msg(c.failed == 0, "%s: %d of %d comparisons with the official outputs failed", file.c_str(), c.failed,
                c.compared);
}

}  // namespace

TAPTR_TEST(test_clip_a) { check_clip("clip-a.safetensors", false); }
END_TEST

TAPTR_TEST(test_clip_b_long_video) { check_clip("clip-b.safetensors", false); }
END_TEST

TAPTR_TEST(test_clip_c_nonsquare_fixed) { check_clip("clip-c-nonsquare-fixed.safetensors", false); }
END_TEST

TAPTR_TEST(test_clip_c_nonsquare_official_quirk) { check_clip("clip-c-nonsquare-official-quirk.safetensors", true); }
END_TEST

TAPTR_TEST(test_clip_d_skipped_window) { check_clip("clip-d.safetensors", false); }
END_TEST

int main() {
  taptr::prefer_avx512_kernels();  // as the tools and the element do
  taptr::set_cpu_threads(2);
  if (test_device().is_cuda()) {
    at::globalContext().setAllowTF32CuBLAS(false);
    at::globalContext().setAllowTF32CuDNN(false);
    std::fprintf(stderr, "parity on %s\n", test_device().str().c_str());
  }
  return taptr_test::run_cases("parity", {{"official-v1", 600, false}});
}
