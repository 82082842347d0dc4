// taptr-synth: synthetic TAP clips with exact ground truth (training and
// validation data).
//
//   taptr-synth --out DIR --clips N --seed S [--frames T] [--size S|HxW] [--points N] [--textures BANK] [--bench]
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "cli_common.h"
#include "taptr/io/safetensors.h"
#include "taptr/synthetic/video.h"

namespace {

const char* kUsage =
    "Usage: taptr-synth --out DIR [--clips N] [--seed S] [--frames T] [--size S|HxW] [--points N]\n"
    "                   [--textures BANK] [--late-start F] [--objects MIN-MAX] [--motion-scale F]\n"
    "                   [--no-photometric] [--texture-fraction F] [--real-effects]\n"
    "                   [--first-visible-queries F] [--ground-crossings F] [--moving-crossings F]\n"
    "                   [--start I] [--threads N] [--bench]\n"
    "\n"
    "Writes synthetic TAP clips DIR/clip-0000.safetensors, ... : a textured background under a\n"
    "smooth camera motion and textured objects moving in front of it, with exact ground truth\n"
    "(video uint8 [T,H,W,3], queries float32 [N,3] (t, x, y), gt.tracks float32 [N,T,2],\n"
    "gt.occluded uint8 [N,T]; metadata synthetic.*). Clip I is generated from the seed\n"
    "synthetic_clip_seed(S, I), so a set is the same whatever order or split made it.\n"
    "\n"
    "  --out DIR          output directory (created); optional with --bench\n"
    "  --clips N          number of clips (default 1)\n"
    "  --seed S           base seed (default 0)\n"
    "  --start I          index of the first clip (default 0), to split a set over processes\n"
    "  --frames T         frames per clip (default 24)\n"
    "  --size S|HxW       frame size (default 256)\n"
    "  --points N         tracked points per clip (default 256)\n"
    "  --textures BANK    texture bank (tools/make-texture-bank); half of the layers then use it\n"
    "  --late-start F     fraction of points whose query frame is after the first (default 0.25)\n"
    "  --objects MIN-MAX  objects per clip (default 2-6)\n"
    "  --motion-scale F   scales every camera and object speed (default 1)\n"
    "  --no-photometric   no lighting change, blur or noise\n"
    "  --texture-fraction F  share of the layers textured from the bank (default 0.5)\n"
    "  --real-effects     motion blur, JPEG artefacts, 30 % of the clips with a still camera\n"
    "                     and 1-3 objects crossing the view\n"
    "  --first-visible-queries F  share of points queried at their first visible frame\n"
    "                     (hidden or outside before; default 0)\n"
    "  --ground-crossings F  share of the crossing clips over a low-texture ground:\n"
    "                     asphalt, gravel, grass (default 0)\n"
    "  --moving-crossings F  share of the crossing clips whose camera moves after all, at\n"
    "                     0.2-1x the motion of the other clips (default 0)\n"
    "  --threads N        LibTorch threads (default 1)\n"
    "  --bench            without --out: generate only, write nothing\n"
    "  --help             this text\n"
    "\n"
    "The last line gives the generation time per clip (writing excluded), wall clock and the\n"
    "CPU time of this thread (the figure to quote on a busy machine, with --threads 1):\n"
    "  clips=<n> generate_ms_mean=<x> generate_ms_median=<x> generate_ms_max=<x> cpu_ms_mean=<x> cpu_ms_median=<x>\n";

struct Args {
  std::string out, textures;
  int64_t clips = 1, start = 0, threads = 1;
  uint64_t seed = 0;
  bool bench = false;
  taptr::SyntheticVideoOptions options;
};

Args parse_args(int argc, char** argv) {
  Args a;
  std::string size = "256";
  taptr_cli::parse_flags(argc, argv, kUsage, [&](const std::string& f, const taptr_cli::FlagValue& value) {
    if (f == "--out") a.out = value();
    else if (f == "--clips") a.clips = taptr_cli::parse_int(f, value(), 1, 100000000);
    else if (f == "--seed") a.seed = static_cast<uint64_t>(taptr_cli::parse_int(f, value(), 0, INT64_MAX));
    else if (f == "--start") a.start = taptr_cli::parse_int(f, value(), 0, 100000000);
    else if (f == "--frames") a.options.frames = taptr_cli::parse_int(f, value(), 1, 10000);
    else if (f == "--size") size = value();
    else if (f == "--points") a.options.points = taptr_cli::parse_int(f, value(), 1, 1000000);
    else if (f == "--textures") a.textures = value();
    else if (f == "--late-start") a.options.late_start_fraction = taptr_cli::parse_number(f, value(), 0, 1);
    else if (f == "--motion-scale") a.options.motion_scale = taptr_cli::parse_number(f, value(), 0, 10);
    else if (f == "--no-photometric") a.options.photometric = false;
    else if (f == "--texture-fraction") a.options.texture_bank_fraction = taptr_cli::parse_number(f, value(), 0, 1);
    else if (f == "--real-effects") taptr::enable_real_effects(a.options);
    else if (f == "--first-visible-queries")
      a.options.first_visible_query_fraction = taptr_cli::parse_number(f, value(), 0, 1);
    else if (f == "--ground-crossings")
      a.options.ground_crossing_fraction = taptr_cli::parse_number(f, value(), 0, 1);
    else if (f == "--moving-crossings")
      a.options.moving_crossing_fraction = taptr_cli::parse_number(f, value(), 0, 1);
    else if (f == "--threads") a.threads = taptr_cli::parse_int(f, value(), 1, 1024);
    else if (f == "--bench") a.bench = true;
    else if (f == "--objects") {
      const std::string v = value();
      const auto dash = v.find('-');
      if (dash == std::string::npos) {
        a.options.min_objects = a.options.max_objects = taptr_cli::parse_int(f, v, 0, 32);
      } else {
        a.options.min_objects = taptr_cli::parse_int(f, v.substr(0, dash), 0, 32);
        a.options.max_objects = taptr_cli::parse_int(f, v.substr(dash + 1), 0, 32);
      }
      if (a.options.max_objects < a.options.min_objects) throw taptr::Error("--objects expects MIN-MAX with MIN <= MAX, got \"" + v + "\"");
    } else return false;
    return true;
  });
  const auto frame = taptr_cli::parse_size("--size", size, 16, 4096, true);
  a.options.height = frame.height;
  a.options.width = frame.width;
  if (a.out.empty() && !a.bench) throw taptr::Error("--out is required (see --help)");
  return a;
}

// CPU time of the calling thread, ms.
double thread_cpu_ms() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

std::string clip_name(int64_t index) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "clip-%04lld.safetensors", static_cast<long long>(index));
  return buf;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    Args a = parse_args(argc, argv);
    taptr_cli::set_threads(a.threads);
    taptr::TextureBank bank;
    if (!a.textures.empty()) {
      bank = taptr::load_texture_bank(a.textures);
      a.options.textures = &bank;
    }
    taptr::validate_synthetic_options(a.options);
    if (!a.out.empty()) std::filesystem::create_directories(a.out);

    using Clock = std::chrono::steady_clock;
    const bool tty = isatty(STDERR_FILENO);
    const int64_t every = std::max<int64_t>(1, a.clips / 20);
    std::vector<double> ms, cpu;
    const auto t_start = Clock::now();
    for (int64_t i = 0; i < a.clips; ++i) {
      const int64_t index = a.start + i;
      const uint64_t seed = taptr::synthetic_clip_seed(a.seed, static_cast<uint64_t>(index));
      const auto t0 = Clock::now();
      const double c0 = thread_cpu_ms();
      taptr::SyntheticVideo v = taptr::generate_synthetic_video(a.options, seed);
      cpu.push_back(thread_cpu_ms() - c0);
      ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
      if (!a.out.empty()) {
        taptr::TapClip clip = taptr::to_tap_clip(v);
        std::map<std::string, torch::Tensor> tensors = clip.extra;
        tensors["video"] = clip.video;
        tensors["queries"] = clip.queries;
        clip.metadata["synthetic.base_seed"] = std::to_string(a.seed);
        clip.metadata["synthetic.index"] = std::to_string(index);
        taptr::write_safetensors(a.out + "/" + clip_name(index), tensors, clip.metadata);
      }
      if (tty) std::fprintf(stderr, "\rtaptr-synth: clip %lld/%lld", static_cast<long long>(i + 1), static_cast<long long>(a.clips));
      else if ((i + 1) % every == 0 || i + 1 == a.clips)
        std::fprintf(stderr, "taptr-synth: clip %lld/%lld\n", static_cast<long long>(i + 1), static_cast<long long>(a.clips));
    }
    if (tty) std::fprintf(stderr, "\n");
    const double total = std::chrono::duration<double>(Clock::now() - t_start).count();
    double sum = 0, cpu_sum = 0, hi = 0;
    for (double m : ms) sum += m, hi = std::max(hi, m);
    for (double c : cpu) cpu_sum += c;
    const auto& o = a.options;
    std::printf("taptr-synth: %lld clips of %lld frames %lldx%lld, %lld points, %s textures, %d threads, %.2f s",
                static_cast<long long>(a.clips), static_cast<long long>(o.frames), static_cast<long long>(o.height),
                static_cast<long long>(o.width), static_cast<long long>(o.points), a.textures.empty() ? "procedural" : "bank",
                torch::get_num_threads(), total);
    if (!a.out.empty()) std::printf(", written to %s", a.out.c_str());
    std::printf("\n");
    std::printf("clips=%lld generate_ms_mean=%.2f generate_ms_median=%.2f generate_ms_max=%.2f cpu_ms_mean=%.2f cpu_ms_median=%.2f\n",
                static_cast<long long>(a.clips), sum / ms.size(), median(ms), hi, cpu_sum / cpu.size(), median(cpu));
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "taptr-synth: %s\n", taptr_cli::one_line(e.what()).c_str());
    return 1;
  }
}
