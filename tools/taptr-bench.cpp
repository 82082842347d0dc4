// taptr-bench: per-stage time and peak memory of offline inference on a
// synthetic clip.
//
//   taptr-bench --model FILE|full|tiny-r18 --size S|HxW --frames T --points N [--threads N] [--device D]
#include <chrono>
#include <cstdio>
#include <iostream>
#include <string>

#include "cli_common.h"
#include "taptr/model_file.h"
#include "taptr/offline_tracker.h"

namespace {

const char* kUsage =
    "Usage: taptr-bench --model FILE|full|tiny-r18 [--size S|HxW] [--frames T] [--points N]\n"
    "                   [--threads N] [--device cpu|cuda|cuda:N] [--seed N]\n"
    "\n"
    "Runs offline inference of a synthetic clip (random smooth video, points queried at frame 0)\n"
    "and prints the time of every stage (backbone, input projection, encoder, query preparation,\n"
    "each window's decoder) and the peak resident memory. A named config runs with random weights.\n"
    "Defaults: --size 256 --frames 24 --points 64, all cores. The last line is\n"
    "  fps=<x> points_per_s=<x> peak_rss_mb=<x>\n"
    "(points_per_s = points tracked through the whole clip per second of wall time).\n";

torch::Tensor synthetic_video(int64_t T, int64_t H, int64_t W) {
  // Smooth moving colour waves: cheap, deterministic and not constant.
  auto t = torch::arange(T, torch::kFloat32).view({T, 1, 1, 1});
  auto y = torch::arange(H, torch::kFloat32).view({1, H, 1, 1});
  auto x = torch::arange(W, torch::kFloat32).view({1, 1, W, 1});
  auto c = torch::tensor({0.0f, 2.1f, 4.2f}).view({1, 1, 1, 3});
  auto v = 127.5 + 100 * torch::sin(0.07 * x + 0.05 * y + 0.3 * t + c) + 27 * torch::cos(0.11 * y - 0.2 * t);
  return v.clamp(0, 255).to(torch::kUInt8).contiguous();
}

}  // namespace

int main(int argc, char** argv) {
  try {
    std::string model_spec, device = "cpu", size = "256";
    int64_t T = 24, N = 64, threads = 0, seed = 0;
    for (int i = 1; i < argc; ++i) {
      std::string f = argv[i];
      auto value = [&]() -> std::string {
        if (i + 1 >= argc) throw taptr::Error(f + " needs a value (see --help)");
        return argv[++i];
      };
      if (f == "--help" || f == "-h") {
        std::cout << kUsage;
        return 0;
      } else if (f == "--model") model_spec = value();
      else if (f == "--size") size = value();
      else if (f == "--frames") T = taptr_cli::parse_int(f, value(), 1, 100000);
      else if (f == "--points") N = taptr_cli::parse_int(f, value(), 1, 100000);
      else if (f == "--threads") threads = taptr_cli::parse_int(f, value(), 1, 1024);
      else if (f == "--device") device = value();
      else if (f == "--seed") seed = taptr_cli::parse_int(f, value(), 0, 1 << 30);
      else throw taptr::Error("unknown option \"" + f + "\" (see --help)");
    }
    if (model_spec.empty()) throw taptr::Error("--model is required (see --help)");
    int64_t H = 0, W = 0;
    auto x = size.find('x');
    if (x == std::string::npos) {
      H = W = taptr_cli::parse_int("--size", size, 32, 4096);
    } else {
      H = taptr_cli::parse_int("--size", size.substr(0, x), 32, 4096);
      W = taptr_cli::parse_int("--size", size.substr(x + 1), 32, 4096);
    }
    taptr_cli::set_threads(threads);
    auto dev = taptr::parse_device(device);

    taptr::TaptrModel model = taptr::load_model_spec(model_spec);
    model->to(dev);
    const auto& cfg = model->config();

    torch::manual_seed(seed);
    auto video = synthetic_video(T, H, W);
    auto queries = torch::zeros({N, 3});
    queries.select(1, 1).uniform_(0, static_cast<double>(W - 1));
    queries.select(1, 2).uniform_(0, static_cast<double>(H - 1));

    taptr::ClipOptions opts;
    opts.input_height = H;
    opts.input_width = W;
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
    std::printf("fps=%.3f points_per_s=%.3f peak_rss_mb=%.0f\n", T / total, N / total, rss);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "taptr-bench: error: %s\n", taptr_cli::one_line(e.what()).c_str());
    return 1;
  }
}
