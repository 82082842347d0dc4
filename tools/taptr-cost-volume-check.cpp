// taptr-cost-volume-check: how well a model's cost volume alone locates
// points on synthetic clips (a training diagnostic, docs/training.md).
//
//   taptr-cost-volume-check --model FILE|default|<config> [--clips N] [--frames T] [--points N] [--seed S]
#include <cstdio>
#include <string>
#include <vector>

#include "cli_common.h"
#include "taptr/io/config.h"
#include "taptr/io/model_file.h"
#include "taptr/synthetic/video.h"
#include "taptr/training/cost_volume_check.h"
#include "taptr/training/model_init.h"

namespace {

const char* kUsage =
    "Usage: taptr-cost-volume-check --model FILE|default|CONFIG [--clips N] [--frames T] [--points N]\n"
    "                               [--seed S] [--textures BANK] [--threads N]\n"
    "\n"
    "For each feature level, prints the share of (point, frame) entries after the query frame, with\n"
    "the point visible, where the correlation of the point's query feature with the frame peaks\n"
    "(over the whole frame) within one cell of the true position, in x and in y. Clips are\n"
    "synthetic, at the model's input size. A config name (small, tiny-r18, full) measures the\n"
    "training initialisation (initialize_for_training, seed 0).\n"
    "\n"
    "  --model SPEC     model file, \"default\", or a config name (required)\n"
    "  --clips N        synthetic clips (default 8)\n"
    "  --frames T       frames per clip (default 16)\n"
    "  --points N       points per clip (default 64)\n"
    "  --seed S         base seed of the clips (default 5000)\n"
    "  --textures BANK  texture bank for the clips (tools/make-texture-bank)\n"
    "  --threads N      LibTorch threads (default 1)\n"
    "\n"
    "The last line is: peak_within_cell=<level 0 share> entries=<entries per level>\n";

}  // namespace

int main(int argc, char** argv) {
  try {
    std::string spec, textures;
    int64_t clips = 8, threads = 1;
    uint64_t seed = 5000;
    taptr::SyntheticVideoOptions vo;
    vo.frames = 16;
    vo.points = 64;
    taptr_cli::parse_flags(argc, argv, kUsage, [&](const std::string& f, const taptr_cli::FlagValue& value) {
      if (f == "--model") spec = value();
      else if (f == "--clips") clips = taptr_cli::parse_int(f, value(), 1, 10000);
      else if (f == "--frames") vo.frames = taptr_cli::parse_int(f, value(), 1, 10000);
      else if (f == "--points") vo.points = taptr_cli::parse_int(f, value(), 1, 100000);
      else if (f == "--seed") seed = static_cast<uint64_t>(taptr_cli::parse_int(f, value(), 0, 1LL << 40));
      else if (f == "--textures") textures = value();
      else if (f == "--threads") threads = taptr_cli::parse_int(f, value(), 1, 1024);
      else return false;
      return true;
    });
    if (spec.empty()) throw taptr::Error("--model is required (see --help)");
    taptr_cli::set_threads(threads);
    taptr::TaptrModel model{nullptr};
    bool is_config = false;
    for (const auto& n : taptr::ModelConfig::names()) is_config = is_config || n == spec;
    if (is_config) {
      model = taptr::TaptrModel(taptr::ModelConfig::named(spec));
      taptr::initialize_for_training(model, 0);
    } else {
      model = taptr::load_model_spec(spec);
    }
    const auto& cfg = model->config();
    vo.height = cfg.input_height;
    vo.width = cfg.input_width;
    taptr::TextureBank bank;
    if (!textures.empty()) {
      bank = taptr::load_texture_bank(textures);
      vo.textures = &bank;
    }
    taptr::validate_synthetic_options(vo);
    if (vo.frames < cfg.sliding_window_size)
      throw taptr::Error("--frames must be at least the window size (" + std::to_string(cfg.sliding_window_size) + ")");
    std::vector<taptr::SyntheticVideo> set;
    for (int64_t i = 0; i < clips; ++i)
      set.push_back(taptr::generate_synthetic_video(vo, taptr::synthetic_clip_seed(seed, static_cast<uint64_t>(i))));
    auto check = taptr::check_cost_volume(model, set);
    for (size_t l = 0; l < check.levels.size(); ++l)
      std::printf("level %zu (%lldx%lld cells): peak within one cell %.3f\n", l, (long long)check.levels[l].height,
                  (long long)check.levels[l].width, check.levels[l].peak_within_cell);
    std::printf("peak_within_cell=%.4f entries=%lld\n", check.levels.at(0).peak_within_cell, (long long)check.entries);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "taptr-cost-volume-check: %s\n", taptr_cli::one_line(e.what()).c_str());
    return 1;
  }
}
