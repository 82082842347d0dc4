// taptr-bench: per-stage time and peak memory of offline inference on a
// synthetic clip.
//
//   taptr-bench --model FILE|full|tiny-r18 --size S|HxW --frames T --points N [--threads N] [--device D]
#include <chrono>
#include <cstdio>
#include <iostream>
#include <memory>
#include <string>

#include "cli_common.h"
#include "taptr/io/model_file.h"
#include "taptr/model/kernels/fast_linear.h"
#include "taptr/tracking/offline_tracker.h"
#include "taptr/tracking/online_tracker.h"
#include "taptr/tracking/thread_count_tuner.h"

namespace {

const char* kUsage =
    "Usage: taptr-bench --model FILE|default|full|tiny-r18|small [--size S|HxW] [--input-size HxW|native|model]\n"
    "                   [--frames T] [--points N]\n"
    "                   [--stream [--mode final|low-latency] [--refine [--refine-at frame|input]]]\n"
    "                   [--threads N|auto] [--device cpu|cuda|cuda:N] [--seed N]\n"
    "\n"
    "Tracks N points (queried at frame 0 at random positions) through a synthetic video (smooth\n"
    "moving colour waves) and prints the time of every stage and the peak resident memory.\n"
    "A named config runs with random weights.\n"
    "  default    offline inference of the whole clip (the official computation): time of the\n"
    "             backbone, input projection, encoder, query preparation and each window's decoder\n"
    "  --stream   the online tracker, frame by frame: frames/s, points/s, ms/frame per stage,\n"
    "             latency in frames, peak RSS after 100 frames and at the end; --refine adds the\n"
    "             sub-pixel refinement (taptr-track --refine, --refine-at) and its time\n"
    "--size is the frame size; --input-size the model input frames are resized to: native =\n"
    "the frame size, model = the model file's input_size (default: model for a model file or\n"
    "default, native for a named config).\n"
    "--threads auto (with --stream): the taptr element's default, all cores or one, whichever\n"
    "the stream measures faster (taptr/tracking/thread_count_tuner.h).\n"
    "Defaults: --size 256 --frames 24 --points 64, all cores. The last line is\n"
    "  fps=<x> points_per_s=<x> peak_rss_mb=<x>\n"
    "with points_per_s = points x frames / wall time (point positions produced per second).\n";

torch::Tensor synthetic_video(int64_t T, int64_t H, int64_t W, int64_t first = 0) {
  // Smooth moving colour waves: cheap, deterministic and not constant.
  auto t = torch::arange(first, first + T, torch::kFloat32).view({T, 1, 1, 1});
  auto y = torch::arange(H, torch::kFloat32).view({1, H, 1, 1});
  auto x = torch::arange(W, torch::kFloat32).view({1, 1, W, 1});
  auto c = torch::tensor({0.0f, 2.1f, 4.2f}).view({1, 1, 1, 3});
  auto v = 127.5 + 100 * torch::sin(0.07 * x + 0.05 * y + 0.3 * t + c) + 27 * torch::cos(0.11 * y - 0.2 * t);
  return v.clamp(0, 255).to(torch::kUInt8).contiguous();
}

// The second line of the output: which CPU kernels compute the model.
void print_cpu_kernels() {
  std::printf("ATen CPU kernels: %s; BLAS: %s; linear layers: %s; libtaptr kernels on %d threads\n",
              taptr::cpu_kernels_requested().c_str(), taptr::blas_kernels().c_str(),
              taptr::linear_rows_kernel().c_str(), taptr::kernel_threads());
}

int run_stream(taptr::TaptrModel model, const std::string& spec, int64_t H, int64_t W, int64_t IH, int64_t IW,
               int64_t T, int64_t N, taptr::EmitMode mode, const torch::Device& dev, const std::string& device_name,
               bool auto_threads, bool refine, bool refine_at_frame_size) {
  using Clock = std::chrono::steady_clock;
  taptr::OnlineOptions opts;
  opts.mode = mode;
  opts.device = dev;
  opts.input_height = IH;
  opts.input_width = IW;
  opts.subpixel_refinement = refine;
  opts.subpixel_refinement_at_frame_size = refine_at_frame_size;
  const auto cfg = model->config();
  taptr::OnlineTracker tracker(model, opts);
  std::unique_ptr<taptr::ThreadCountTuner> tuner;
  if (auto_threads) tuner = std::make_unique<taptr::ThreadCountTuner>(0, cfg.sliding_window_stride);
  auto q = torch::rand({N, 2});
  for (int64_t n = 0; n < N; ++n)
    tracker.add_point(0, q[n][0].item<double>() * (W - 1), q[n][1].item<double>() * (H - 1), W, H);
  std::printf("taptr-bench --stream: model %s (%s, hidden %d, %d/%d enc/dec layers), frames %lldx%lld, model input %lldx%lld, %lld frames, %lld points, %s mode, %d threads, %s\n",
              spec.c_str(), cfg.backbone.c_str(), cfg.hidden_dim, cfg.enc_layers, cfg.dec_layers, (long long)H, (long long)W,
              (long long)IH, (long long)IW,
              (long long)T, (long long)N, mode == taptr::EmitMode::Final ? "final" : "low-latency",
              tuner ? tuner->max_threads() : torch::get_num_threads(),
              device_name.c_str());
  print_cpu_kernels();
  std::fflush(stdout);
  double rss_100 = -1;
  int64_t returned = 0, max_latency = 0;
  auto t0 = Clock::now();
  for (int64_t t = 0; t < T; ++t) {
    auto frame = synthetic_video(1, H, W, t)[0];
    if (tuner) tuner->before_frame();
    const auto f0 = Clock::now();
    auto out = tracker.push(frame, t);
    if (tuner) tuner->after_frame(std::chrono::duration<double>(Clock::now() - f0).count());
    for (const auto& r : out) max_latency = std::max(max_latency, t - r.index);
    returned += static_cast<int64_t>(out.size());
    if (t + 1 == 100) rss_100 = taptr_cli::peak_rss_mb();
    if ((t + 1) % 500 == 0) {
      std::fprintf(stderr, "  %lld frames, %.2f frames/s, peak RSS %.0f MB\n", (long long)(t + 1),
                   (t + 1) / std::chrono::duration<double>(Clock::now() - t0).count(), taptr_cli::peak_rss_mb());
    }
  }
  returned += static_cast<int64_t>(tracker.finish().size());
  const double total = std::chrono::duration<double>(Clock::now() - t0).count();
  const auto& tm = tracker.timings();
  std::printf("%-28s %12s\n", "stage", "ms/frame");
  auto row = [&](const char* name, double s) { std::printf("%-28s %12.2f\n", name, 1000 * s / T); };
  row("preprocessing", tm.preprocess_s);
  row("backbone", tm.backbone_s);
  row("input projection", tm.input_proj_s);
  row("encoder", tm.encoder_s);
  row("per-frame projections", tm.frame_features_s);
  row("decoder", tm.decoder_s);
  row("window update", tm.update_s);
  if (refine) row("sub-pixel refinement", tm.refinement_s);
  row("total (wall)", total);
  if (tuner)
    std::printf("threads auto: %d at the end, %d trials, %d switches\n", tuner->threads(), tuner->trials(),
                tuner->switches());
  std::printf("windows decoded %lld, frames returned %lld of %lld\n", (long long)tm.windows, (long long)returned, (long long)T);
  std::printf("latency: %lld frames (mode), %lld frames (measured max)\n", (long long)tracker.latency_frames(),
              (long long)max_latency);
  const double rss = taptr_cli::peak_rss_mb();
  if (rss_100 >= 0) std::printf("peak RSS after 100 frames %.0f MB\n", rss_100);
  std::printf("peak RSS after %lld frames %.0f MB\n", (long long)T, rss);
  std::printf("fps=%.3f points_per_s=%.3f peak_rss_mb=%.0f\n", T / total, N * T / total, rss);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    std::string model_spec, device = "cpu", size = "256", input_size;
    int64_t T = 24, N = 64, threads = 0, seed = 0;
    bool stream = false, auto_threads = false, refine = false;
    std::string refine_at;
    taptr::EmitMode mode = taptr::EmitMode::Final;
    taptr_cli::parse_flags(argc, argv, kUsage, [&](const std::string& f, const taptr_cli::FlagValue& value) {
      if (f == "--model") model_spec = value();
      else if (f == "--size") size = value();
      else if (f == "--input-size") input_size = value();
      else if (f == "--frames") T = taptr_cli::parse_int(f, value(), 1, 100000);
      else if (f == "--points") N = taptr_cli::parse_int(f, value(), 1, 100000);
      else if (f == "--threads") {
        const std::string v = value();
        if (v == "auto") auto_threads = true;
        else threads = taptr_cli::parse_int(f, v, 1, 1024);
      }
      else if (f == "--device") device = value();
      else if (f == "--seed") seed = taptr_cli::parse_int(f, value(), 0, 1 << 30);
      else if (f == "--stream") stream = true;
      else if (f == "--mode") mode = taptr::parse_emit_mode(value());
      else if (f == "--refine") refine = true;
      else if (f == "--refine-at") refine_at = value();
      else return false;
      return true;
    });
    if (model_spec.empty()) throw taptr::Error("--model is required (see --help)");
    if (auto_threads && !stream) throw taptr::Error("--threads auto needs --stream");
    if (refine && !stream) throw taptr::Error("--refine needs --stream");
    if (!refine_at.empty() && !refine) throw taptr::Error("--refine-at needs --refine");
    if (!refine_at.empty() && refine_at != "frame" && refine_at != "input")
      throw taptr::Error("--refine-at \"" + refine_at + "\": expected frame or input");
    const auto frame = taptr_cli::parse_size("--size", size, 32, 4096, true);
    const int64_t H = frame.height, W = frame.width;
    taptr_cli::set_threads(threads);
    auto dev = taptr::parse_device(device);

    taptr::TaptrModel model = taptr::load_model_spec(model_spec);
    model->to(dev);
    const auto& cfg = model->config();

    bool named = false;
    for (const auto& n : taptr::ModelConfig::names()) named = named || n == model_spec;
    if (input_size.empty()) input_size = named ? "native" : "model";
    int64_t IH = H, IW = W;
    if (input_size == "model") {
      IH = cfg.input_height;
      IW = cfg.input_width;
    } else if (input_size != "native") {
      const auto in = taptr_cli::parse_size("--input-size", input_size, 32, 4096, false, "HxW, native or model");
      IH = in.height;
      IW = in.width;
    }

    torch::manual_seed(seed);
    if (stream) return run_stream(model, model_spec, H, W, IH, IW, T, N, mode, dev, device, auto_threads, refine,
                                  refine_at != "input");
    auto video = synthetic_video(T, H, W);
    auto queries = torch::zeros({N, 3});
    queries.select(1, 1).uniform_(0, static_cast<double>(W - 1));
    queries.select(1, 2).uniform_(0, static_cast<double>(H - 1));

    taptr::ClipOptions opts;
    opts.input_height = IH;
    opts.input_width = IW;
    opts.device = dev;
    auto t0 = std::chrono::steady_clock::now();
    taptr::ClipTracks out = taptr::track_clip(model, video, queries, opts);
    const double total = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

    const auto& r = out.raw;
    const int64_t Tp = std::max<int64_t>(T, cfg.sliding_window_size);
    std::printf("taptr-bench: model %s (%s, hidden %d, %d/%d enc/dec layers), %lldx%lld, %lld frames, %lld points, %d threads, %s\n",
                model_spec.c_str(), cfg.backbone.c_str(), cfg.hidden_dim, cfg.enc_layers, cfg.dec_layers,
                static_cast<long long>(H), static_cast<long long>(W), static_cast<long long>(T),
                static_cast<long long>(N), torch::get_num_threads(), device.c_str());
    print_cpu_kernels();
    std::printf("%-28s %10s %12s\n", "stage", "total s", "ms/frame");
    auto row = [&](const char* name, double s) { std::printf("%-28s %10.3f %12.1f\n", name, s, 1000 * s / Tp); };
    row("backbone", r.encode_timing.backbone_s);
    row("input projection", r.encode_timing.input_proj_s);
    row("encoder", r.encode_timing.encoder_s);
    row("query preparation", r.query_init_s);
    double decoder_total = 0;
    for (const auto& w : r.windows) {
      char name[64];
      std::snprintf(name, sizeof name, "decoder window %lld [%lld-%lld]%s", static_cast<long long>(w.id),
                    static_cast<long long>(w.head), static_cast<long long>(w.tail), w.decoded ? "" : " skipped");
      row(name, w.decoder_s);
      decoder_total += w.decoder_s;
    }
    row("decoder (all windows)", decoder_total);
    row("total", total);
    const double rss = taptr_cli::peak_rss_mb();
    std::printf("peak RSS %.0f MB\n", rss);
    std::printf("fps=%.3f points_per_s=%.3f peak_rss_mb=%.0f\n", T / total, N * T / total, rss);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "taptr-bench: error: %s\n", taptr_cli::one_line(e.what()).c_str());
    return 1;
  }
}
