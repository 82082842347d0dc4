// taptr-train: trains a TAPTR model on synthetic clips (docs/training.md).
//
//   taptr-train --out DIR [--config NAME|FILE.json] [--steps N] [--export MODEL]
//
// DIR holds the checkpoint; running the same command again resumes it.
// Data parallel: --nproc N on one machine, or one command per rank with the
// torchrun environment (RANK, WORLD_SIZE, MASTER_ADDR, MASTER_PORT).
#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <iterator>
#include <sstream>
#include <string>
#include <vector>

#include <signal.h>

#include "cli_common.h"
#include "rank_launcher.h"
#include "taptr/io/model_file.h"
#include "taptr/runtime/error.h"
#include "taptr/runtime/training_kernels.h"
#include "taptr/tracking/offline_tracker.h"
#include "taptr/training/trainer.h"

namespace {

const char* kUsage =
    "Usage: taptr-train --out DIR [options]\n"
    "Trains a TAPTR model on synthetic clips generated on the fly. DIR holds the\n"
    "checkpoint (written every --checkpoint-every steps and at the end) and the log\n"
    "train-log.csv; if DIR already holds a checkpoint the run resumes from it.\n"
    "  --config NAME|FILE   architecture of a new run: a named config (small, tiny-r18,\n"
    "                       full) or a JSON file in the taptr.config format (default small)\n"
    "  --init MODEL         a new run starts from this model file's (or \"default\") weights and\n"
    "                       architecture instead of --config and a random initialisation\n"
    "  --dec-layers N       decoder layers of a new run (default the config's); with\n"
    "                       --init, more than the model's deepens its decoder, each new\n"
    "                       layer starting as a copy of its last\n"
    "  --steps N            optimizer steps in all (default 10000)\n"
    "  --accumulate K       clips per optimizer step (default 2)\n"
    "  --input-size HxW     model input size (default the config's); given when resuming,\n"
    "                       a later stage at this resolution (clips, validation, export)\n"
    "  --frames T           training clip length (default 24)\n"
    "  --points N           points per training clip (default 128); --frames and --points\n"
    "                       given when resuming change the run's clips from then on\n"
    "  --alternate-frames T the odd steps train on T-frame clips instead, so that half of\n"
    "                       the steps are each length (default 0: every step --frames);\n"
    "                       given when resuming, applies from then on\n"
    "  --motion-scale F     scale of the synthetic motion (default 1)\n"
    "  --matching-loss W    weight of the matching loss on the query correlation, which\n"
    "                       teaches a from-scratch backbone to match (default 0: the\n"
    "                       official criterion only; docs/training.md); given when\n"
    "                       resuming, the weight from then on\n"
    "  --paste-probability P  per frame, paste boxes from a colour-jittered copy of the\n"
    "                       clip (default 0; official 0.5)\n"
    "  --blur-probability P per clip, blur every frame (sigma 0.1-2 px; default 0; official\n"
    "                       0.25)\n"
    "  --panning-probability P  per clip, the camera panning: a zoom and a crop that drift\n"
    "                       from frame to frame (default 0; official 1); the three given\n"
    "                       when resuming apply from then on\n"
    "  --official-augmentation  paste 0.5, blur 0.25, panning 1 (the official values)\n"
    "  --lr X               learning rate (default 2e-4); --backbone-lr X (default 1e-4);\n"
    "                       either given when resuming applies from the next step on\n"
    "  --warmup-steps N     the rates rise linearly over the first N steps of a new run\n"
    "                       (default 0; for a run from --init with its fresh optimizer)\n"
    "  --lr-drops A,B,...   steps where the rates drop x0.1 (default 80% and 95% of --steps;\n"
    "                       given when resuming, it replaces the run's schedule)\n"
    "  --ema-decay X        (default 0.999)\n"
    "  --clip-norm X        max gradient norm (default 0.1)\n"
    "  --seed S             (default 0)\n"
    "  --validate-every N   steps between validations (default 500, 0 = never)\n"
    "  --val-clips N        fixed validation clips (default 6: 256x256, 24 frames, 64 points)\n"
    "  --val-long-clips N   fixed long validation clips as well (default 0 = none), of\n"
    "  --val-long-frames T  frames each (default 240); both given when resuming apply\n"
    "                       from then on\n"
    "  --checkpoint-every N (default 100)\n"
    "  --textures BANK      real-photo texture bank (tools/make-texture-bank); when resuming,\n"
    "                       where the run's bank is now\n"
    "  --texture-fraction F share of the clip layers textured from the bank (default 0.5)\n"
    "  --real-effects       clips with the effects of real footage: motion blur, JPEG\n"
    "                       artefacts, and still-camera clips with objects crossing the view\n"
    "  --crossing-clips F   share of those crossing clips (--real-effects; default 0.3)\n"
    "  --still-camera-clips F  share of the other clips whose camera does not move (default 0.15)\n"
    "  --first-visible-queries F  share of points queried at their first visible frame\n"
    "                       (emerging from behind an occluder or entering the view; default 0)\n"
    "  --ground-crossings F share of the crossing clips (--real-effects) whose background is\n"
    "                       a low-texture ground: asphalt, gravel, grass (default 0)\n"
    "  --moving-crossings F share of the crossing clips whose camera moves after all, at\n"
    "                       0.2-1x the motion of the other clips (default 0); the five\n"
    "                       shares given when resuming apply from then on\n"
    "  --threads N          CPU threads (default all cores), per rank\n"
    "  --nproc N            run N data-parallel ranks on this machine (default 1); each\n"
    "                       trains on its own --accumulate clips of every step\n"
    "  --dist-timeout S     seconds a rank waits for the others (rendezvous, every\n"
    "                       exchange; default 900); a rank that dies is noticed at once\n"
    "  Several machines: one command per rank, with RANK, WORLD_SIZE, MASTER_ADDR,\n"
    "  MASTER_PORT (and LOCAL_RANK) set as torchrun sets them; rank 0 writes DIR.\n"
    "  --device D           cpu | cuda | cuda:N (default cpu)\n"
    "  --max-minutes M      stop (with a checkpoint) after M minutes of training\n"
    "  --reference-kernels  compute the gradients with LibTorch's operators instead of\n"
    "                       libtaptr's training kernels (the same up to float rounding,\n"
    "                       slower; for comparisons and to rule the kernels out)\n"
    "  --step-profile FILE  write the seconds of each step's phases (clip generation,\n"
    "                       backbone, encoder, query, windows, loss, backward, all-reduce,\n"
    "                       update; rank 0's) to FILE as CSV, one line per step (appended\n"
    "                       to an existing FILE)\n"
    "  --export MODEL       write the EMA weights as a model file when done\n"
    "  --validate-only      score the checkpoint's EMA weights on the validation sets\n"
    "                       (with --val-long-clips/--val-long-frames if given) and exit\n";

std::string read_file(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw taptr::Error("cannot read " + path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::string format_duration(double s) {
  char buf[32];
  const long t = std::lround(std::max(0.0, s));
  std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", t / 3600, (t / 60) % 60, t % 60);
  return buf;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    std::string out_dir, config_spec = "small", export_path, step_profile_path, device_name = "cpu", drops;
    bool config_given = false;
    int dec_layers = 0;
    taptr::TrainOptions o;
    int64_t threads = 0;
    double max_minutes = 0;
    bool validate_only = false;
    int input_h = 0, input_w = 0;
    bool lr_given = false, backbone_lr_given = false;
    bool drops_given = false, frames_given = false, points_given = false, alternate_given = false, paste_given = false, blur_given = false,
         panning_given = false,
         matching_given = false, long_clips_given = false, long_frames_given = false,
         first_visible_given = false, crossing_given = false, ground_given = false, still_given = false,
         moving_given = false;
    int nproc = 1;
    double dist_timeout = 900;
    std::vector<std::string> launch_args{argv[0]};  // the command line of each local rank
    std::vector<std::string> kept_on_resume;  // options a checkpoint's own values override
    for (int i = 1; i < argc; ++i) {
      const std::string f = argv[i];
      auto value = [&] {
        std::string v = taptr_cli::flag_value(argc, argv, i);
        if (f != "--nproc") launch_args.push_back(v);
        return v;
      };
      static const char* kResumable[] = {"--out",      "--steps",       "--lr-drops",          "--frames",  "--alternate-frames",
                                         "--points",   "--input-size",  "--matching-loss",     "--textures",
                                         "--threads",  "--device",      "--max-minutes",       "--export",  "--step-profile",
                                         "--val-long-clips",            "--val-long-frames",           "--validate-only",
                                         "--paste-probability",         "--blur-probability",
                                         "--panning-probability",       "--official-augmentation", "--nproc",
                                         "--dist-timeout",              "--first-visible-queries",
                                         "--crossing-clips",            "--ground-crossings",  "--still-camera-clips",
                                         "--moving-crossings",
                                         "--reference-kernels",         "--lr",                "--backbone-lr",
                                         "--help", "-h"};
      if (f.rfind("--", 0) == 0 && std::find(std::begin(kResumable), std::end(kResumable), f) == std::end(kResumable))
        kept_on_resume.push_back(f);
      if (f == "--nproc") {
        nproc = static_cast<int>(taptr_cli::parse_int(f, value(), 1, 256));
        continue;
      }
      launch_args.push_back(f);
      if (f == "--help" || f == "-h") {
        std::cout << kUsage;
        return 0;
      } else if (f == "--out") out_dir = value();
      else if (f == "--config") config_spec = value(), config_given = true;
      else if (f == "--init") {
        o.init_weights = value();
        if (o.init_weights == "default") o.init_weights = taptr::default_model_path();
      }
      else if (f == "--dec-layers") dec_layers = static_cast<int>(taptr_cli::parse_int(f, value(), 1, 64));
      else if (f == "--input-size") {
        const auto in = taptr_cli::parse_size(f, value(), 32, 4096, false);
        input_h = static_cast<int>(in.height);
        input_w = static_cast<int>(in.width);
      } else if (f == "--steps") o.steps = taptr_cli::parse_int(f, value(), 0, 100000000);
      else if (f == "--accumulate") o.accumulate = taptr_cli::parse_int(f, value(), 1, 1024);
      else if (f == "--frames") o.frames = taptr_cli::parse_int(f, value(), 1, 1000), frames_given = true;
      else if (f == "--alternate-frames")
        o.alternate_frames = taptr_cli::parse_int(f, value(), 0, 1000), alternate_given = true;
      else if (f == "--points") o.points = taptr_cli::parse_int(f, value(), 1, 4096), points_given = true;
      else if (f == "--motion-scale") o.motion_scale = taptr_cli::parse_number(f, value(), 0, 10);
      else if (f == "--matching-loss") o.matching_loss = taptr_cli::parse_number(f, value(), 0, 1e6), matching_given = true;
      else if (f == "--paste-probability")
        o.augmentation.paste_probability = taptr_cli::parse_number(f, value(), 0, 1), paste_given = true;
      else if (f == "--blur-probability")
        o.augmentation.blur_probability = taptr_cli::parse_number(f, value(), 0, 1), blur_given = true;
      else if (f == "--panning-probability")
        o.augmentation.panning_probability = taptr_cli::parse_number(f, value(), 0, 1), panning_given = true;
      else if (f == "--official-augmentation") {
        o.augmentation.paste_probability = 0.5, paste_given = true;
        o.augmentation.blur_probability = 0.25, blur_given = true;
        o.augmentation.panning_probability = 1, panning_given = true;
      }
      else if (f == "--lr") o.lr = taptr_cli::parse_number(f, value(), 0, 10), lr_given = true;
      else if (f == "--backbone-lr") o.backbone_lr = taptr_cli::parse_number(f, value(), 0, 10), backbone_lr_given = true;
      else if (f == "--ema-decay") o.ema_decay = taptr_cli::parse_number(f, value(), 0, 1);
      else if (f == "--clip-norm") o.clip_norm = taptr_cli::parse_number(f, value(), 0, 1e6);
      else if (f == "--lr-drops") drops = value(), drops_given = true;
      else if (f == "--warmup-steps") o.warmup_steps = taptr_cli::parse_int(f, value(), 0, 100000000);
      else if (f == "--seed") o.seed = taptr_cli::parse_int(f, value(), 0, 1LL << 40);
      else if (f == "--validate-every") o.validate_every = taptr_cli::parse_int(f, value(), 0, 100000000);
      else if (f == "--val-clips") o.val_clips = taptr_cli::parse_int(f, value(), 0, 1000);
      else if (f == "--val-long-clips")
        o.val_long_clips = taptr_cli::parse_int(f, value(), 0, 1000), long_clips_given = true;
      else if (f == "--val-long-frames")
        o.val_long_frames = taptr_cli::parse_int(f, value(), 8, 10000), long_frames_given = true;
      else if (f == "--checkpoint-every") o.checkpoint_every = taptr_cli::parse_int(f, value(), 1, 100000000);
      else if (f == "--textures") o.texture_bank = value();
      else if (f == "--texture-fraction") o.texture_fraction = taptr_cli::parse_number(f, value(), 0, 1);
      else if (f == "--real-effects") o.real_effects = true;
      else if (f == "--first-visible-queries")
        o.first_visible_queries = taptr_cli::parse_number(f, value(), 0, 1), first_visible_given = true;
      else if (f == "--crossing-clips") o.crossing_clips = taptr_cli::parse_number(f, value(), 0, 1), crossing_given = true;
      else if (f == "--ground-crossings") o.ground_crossings = taptr_cli::parse_number(f, value(), 0, 1), ground_given = true;
      else if (f == "--still-camera-clips")
        o.still_camera_clips = taptr_cli::parse_number(f, value(), 0, 1), still_given = true;
      else if (f == "--moving-crossings")
        o.moving_crossings = taptr_cli::parse_number(f, value(), 0, 1), moving_given = true;
      else if (f == "--threads") threads = taptr_cli::parse_int(f, value(), 1, 1024);
      else if (f == "--device") device_name = value();
      else if (f == "--max-minutes") max_minutes = taptr_cli::parse_number(f, value(), 0, 1e6);
      else if (f == "--export") export_path = value();
      else if (f == "--step-profile") step_profile_path = value();
      else if (f == "--validate-only") validate_only = true;
      else if (f == "--reference-kernels") taptr::set_training_kernels(false);
      else if (f == "--dist-timeout") dist_timeout = taptr_cli::parse_number(f, value(), 1, 1e6);
      else throw taptr::Error("unknown option \"" + f + "\" (see --help)");
    }
    if (out_dir.empty()) throw taptr::Error("--out DIR is required (see --help)");
    if (o.ema_decay < 0 || o.ema_decay >= 1) throw taptr::Error("--ema-decay must be in [0, 1)");
    if (!(o.lr > 0) || !(o.backbone_lr >= 0)) throw taptr::Error("--lr must be > 0 and --backbone-lr >= 0");
    if (!(o.clip_norm > 0)) throw taptr::Error("--clip-norm must be > 0");
    if (!o.init_weights.empty() && config_given)
      throw taptr::Error("--init takes the architecture from the model file: give --config or --init, not both");
    if (!o.init_weights.empty()) {
      const bool resuming = std::ifstream(out_dir + "/trainer.json").good();
      if (!resuming) o.config = taptr::load_model_file(o.init_weights)->config();
    } else if (config_spec.size() > 5 && config_spec.compare(config_spec.size() - 5, 5, ".json") == 0) {
      o.config = taptr::ModelConfig::from_json_text(read_file(config_spec), config_spec);
    } else {
      o.config = taptr::ModelConfig::named(config_spec);
    }
    if (dec_layers > 0) o.config.dec_layers = dec_layers;
    if (input_h > 0) {
      o.config.input_height = input_h;
      o.config.input_width = input_w;
    }
    if (drops_given) {
      std::stringstream ss(drops);
      std::string item;
      while (std::getline(ss, item, ',')) o.lr_drop_steps.push_back(taptr_cli::parse_int("--lr-drops", item, 0, 100000000));
    } else {
      o.lr_drop_steps = {o.steps * 8 / 10, o.steps * 95 / 100};
    }
    if (nproc > 1) {
      if (std::getenv("RANK") != nullptr || std::getenv("WORLD_SIZE") != nullptr)
        throw taptr::Error("--nproc launches its own ranks: unset RANK and WORLD_SIZE, or drop --nproc");
      if (validate_only) throw taptr::Error("--validate-only runs in one process: drop --nproc");
      if (!taptr::data_parallel_available())
        throw taptr::Error("--nproc: this build has no data-parallel training (install libgloo-dev and reconfigure)");
      return taptr_cli::run_local_ranks(nproc, launch_args, dist_timeout + 10, "taptr-train");
    }
    const auto env = taptr::DistributedEnvironment::from_environment();
    const bool root = env.rank == 0;
    if (env.distributed() && validate_only) throw taptr::Error("--validate-only runs in one process (unset WORLD_SIZE)");
    taptr_cli::set_threads(threads);
    auto device = taptr::parse_device(device_name);
    // One GPU per rank of a machine, as torchrun does it.
    if (env.distributed() && device.is_cuda() && device_name.find(':') == std::string::npos)
      device = torch::Device(torch::kCUDA, static_cast<c10::DeviceIndex>(env.local_rank));
    std::shared_ptr<taptr::DataParallelGroup> group;
    if (env.distributed())
      group = std::make_shared<taptr::DataParallelGroup>(
          env, device, std::chrono::milliseconds(static_cast<int64_t>(1000 * dist_timeout)));

    if (validate_only && !std::ifstream(out_dir + "/trainer.json").good())
      throw taptr::Error("--validate-only needs a checkpoint in " + out_dir);
    taptr::Trainer trainer(o, out_dir, device, group);
    // A resumed run keeps its options, except the length and, when given,
    // the schedule, the clip size, the input size, the matching-loss weight,
    // the augmentation and the clip shares.
    if (trainer.resumed() && input_h > 0) trainer.set_input_size(input_h, input_w);
    if (trainer.resumed() && matching_given) trainer.set_matching_loss(o.matching_loss);
    if (trainer.resumed() && drops_given) trainer.set_lr_drop_steps(o.lr_drop_steps);
    if (trainer.resumed() && (lr_given || backbone_lr_given))
      trainer.set_learning_rates(lr_given ? o.lr : trainer.options().lr,
                                 backbone_lr_given ? o.backbone_lr : trainer.options().backbone_lr);
    if (trainer.resumed() && (frames_given || points_given || alternate_given))
      trainer.set_clip_size(frames_given ? o.frames : trainer.options().frames,
                            points_given ? o.points : trainer.options().points,
                            alternate_given ? o.alternate_frames : trainer.options().alternate_frames);
    if (trainer.resumed() && (paste_given || blur_given || panning_given)) {
      const auto& kept = trainer.options().augmentation;
      trainer.set_augmentation_probabilities(paste_given ? o.augmentation.paste_probability : kept.paste_probability,
                                             blur_given ? o.augmentation.blur_probability : kept.blur_probability,
                                             panning_given ? o.augmentation.panning_probability
                                                           : kept.panning_probability);
    }
    if (trainer.resumed() && (first_visible_given || crossing_given || ground_given || still_given || moving_given)) {
      const auto& kept = trainer.options();
      trainer.set_clip_shares(first_visible_given ? o.first_visible_queries : kept.first_visible_queries,
                              crossing_given ? o.crossing_clips : kept.crossing_clips,
                              ground_given ? o.ground_crossings : kept.ground_crossings,
                              still_given ? o.still_camera_clips : kept.still_camera_clips,
                              moving_given ? o.moving_crossings : kept.moving_crossings);
    }
    if (trainer.resumed() && (long_clips_given || long_frames_given)) {
      const auto& kept = trainer.options();
      trainer.set_long_validation(long_clips_given ? o.val_long_clips : kept.val_long_clips,
                                  long_frames_given ? o.val_long_frames : kept.val_long_frames);
    }
    if (root && trainer.resumed() && trainer.checkpoint_world_size() != env.world_size)
      std::fprintf(stderr, "taptr-train: note: the checkpoint was written by %lld ranks, this run has %d: the clips of "
                   "the steps from here on differ from those of a run that kept %lld\n",
                   (long long)trainer.checkpoint_world_size(), env.world_size, (long long)trainer.checkpoint_world_size());
    if (root && trainer.resumed() && !kept_on_resume.empty()) {
      std::string list;
      for (const auto& f : kept_on_resume) list += (list.empty() ? "" : ", ") + f;
      std::fprintf(stderr, "taptr-train: note: resuming keeps the checkpoint's values of %s\n", list.c_str());
    }
    const auto& opt = trainer.options();
    if (validate_only) {
      auto v = trainer.validate();
      std::printf("step %lld: validation (%lld x 24 frames) AJ %.2f  delta_avg %.2f  OA %.2f\n", (long long)trainer.step(),
                  (long long)opt.val_clips, v.aj, v.davg, v.oa);
      if (trainer.has_long_validation()) {
        auto l = trainer.validate_long();
        std::printf("step %lld: long validation (%lld x %lld frames) AJ %.2f  delta_avg %.2f  OA %.2f\n",
                    (long long)trainer.step(), (long long)opt.val_long_clips, (long long)opt.val_long_frames, l.aj,
                    l.davg, l.oa);
      }
      return 0;
    }
    if (root)
    std::fprintf(stderr, "taptr-train: %s %s at step %lld of %lld, %s (hidden %d, %d/%d enc/dec layers), input %dx%d, "
                 "%lld%s frames x %lld points x %lld clips per step, matching loss %g, paste %g, blur %g, panning %g, %d threads, %s%s\n",
                 trainer.resumed() ? "resuming" : "new run in", out_dir.c_str(), (long long)trainer.step(),
                 (long long)opt.steps, opt.config.backbone.c_str(), opt.config.hidden_dim, opt.config.enc_layers,
                 opt.config.dec_layers, opt.config.input_height, opt.config.input_width, (long long)opt.frames,
                 opt.alternate_frames > 0 ? ("/" + std::to_string(opt.alternate_frames)).c_str() : "",
                 (long long)opt.points, (long long)opt.accumulate, opt.matching_loss, opt.augmentation.paste_probability,
                 opt.augmentation.blur_probability, opt.augmentation.panning_probability, torch::get_num_threads(), device_name.c_str(),
                 env.distributed() ? (", " + std::to_string(env.world_size) + " ranks (x" + std::to_string(opt.accumulate) +
                                      " clips each)").c_str() : "");

    const std::string log_path = out_dir + "/train-log.csv";
    if (root && trainer.resumed()) {
      const int64_t dropped = taptr::trim_training_log(log_path, trainer.step());
      if (taptr::extend_training_log_header(log_path))
        std::fprintf(stderr, "taptr-train: added the long-validation columns to %s\n", log_path.c_str());
      if (dropped > 0)
        std::fprintf(stderr, "taptr-train: dropped %lld log lines after the checkpoint's step %lld\n",
                     (long long)dropped, (long long)trainer.step());
    }
    const bool new_log = root && !std::ifstream(log_path).good();
    auto t_start = std::chrono::steady_clock::now();
    const int64_t first = trainer.step();
    double smoothed = -1;
    std::ofstream log;
    auto open_log = [&] {
      if (log.is_open()) return;
      log.open(log_path, std::ios::app);
      if (!log) throw taptr::Error("cannot write the training log " + log_path);
      if (new_log) log << taptr::kTrainingLogHeader << '\n';
    };
    // For tests: TAPTR_TRAIN_TEST_KILL=R:S makes rank R kill itself with
    // SIGKILL once step S is done (before the exchange of step S + 1), a
    // rank lost at a known step.
    int kill_rank = -1;
    int64_t kill_step = -1;
    if (const char* k = std::getenv("TAPTR_TRAIN_TEST_KILL"); k && *k) {
      long long r = -1, st = -1;
      if (std::sscanf(k, "%lld:%lld", &r, &st) != 2 || r < 0 || st < 0)
        throw taptr::Error(std::string("TAPTR_TRAIN_TEST_KILL=\"") + k + "\": expected RANK:STEP");
      kill_rank = static_cast<int>(r);
      kill_step = st;
    }
    std::ofstream step_profile;
    if (root && !step_profile_path.empty()) {
      const bool fresh = !std::ifstream(step_profile_path).good();
      step_profile.open(step_profile_path, std::ios::app);  // a resumed run goes on in the same file
      if (!step_profile) throw taptr::Error("cannot write the step profile " + step_profile_path);
      if (fresh) step_profile << "step,seconds,data,backbone,encoder,query,windows,loss,backward,allreduce,update\n";
    }
    while (trainer.step() < opt.steps) {
      if (env.rank == kill_rank && trainer.step() == kill_step) ::raise(SIGKILL);
      taptr::StepStats s;
      bool stop_for_time = false;
      try {
        s = trainer.train_step();
        // Inside the guarded region too: a rank lost during this exchange
        // is named as in the step's.
        const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
        stop_for_time = max_minutes > 0 && elapsed > 60 * max_minutes;
        if (group) stop_for_time = group->broadcast_flag(stop_for_time);  // rank 0's clock decides
      } catch (const taptr::Error&) {
        throw;
      } catch (const std::exception& e) {
        if (!group) throw;
        // A lost rank or a timed-out exchange: the weights are still those
        // of the last completed step, so rank 0 keeps them.
        const std::string lost = group->describe_lost_ranks(trainer.step() + 1);
        group->report_abort();
        std::string saved;
        if (root) {
          std::fprintf(stderr, "\n");  // after the progress line
          trainer.save_checkpoint();
          saved = "; checkpoint of step " + std::to_string(trainer.step()) + " saved, rerun the command to resume";
        }
        throw taptr::Error("rank " + std::to_string(env.rank) + ": the exchange of step " +
                           std::to_string(trainer.step() + 1) + " failed: " + lost + saved + " (" +
                           taptr_cli::one_line(e.what()) + ")");
      }
      const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
      if (!root) {
        if (stop_for_time) break;
        continue;
      }
      open_log();
      if (s.skipped)
        std::fprintf(stderr, "\nstep %lld: %s, weights not updated\n", (long long)s.step, s.skip_reason.c_str());
      else
        smoothed = smoothed < 0 ? s.loss : 0.98 * smoothed + 0.02 * s.loss;
      const double per_step = elapsed / static_cast<double>(s.step - first);
      const double eta = per_step * static_cast<double>(opt.steps - s.step);
      std::string val;
      char vbuf[96] = "";
      if (opt.validate_every > 0 && (s.step % opt.validate_every == 0 || s.step == opt.steps)) {
        auto v = trainer.validate();
        std::snprintf(vbuf, sizeof vbuf, "%.2f,%.2f,%.2f", v.aj, v.davg, v.oa);
        std::fprintf(stderr, "\nstep %lld: validation AJ %.2f  delta_avg %.2f  OA %.2f\n", (long long)s.step, v.aj,
                     v.davg, v.oa);
      } else {
        std::snprintf(vbuf, sizeof vbuf, ",,");
      }
      char lbuf[96] = ",,";
      if (trainer.has_long_validation() && opt.validate_every > 0 &&
          (s.step % opt.validate_every == 0 || s.step == opt.steps)) {
        auto v = trainer.validate_long();
        std::snprintf(lbuf, sizeof lbuf, "%.2f,%.2f,%.2f", v.aj, v.davg, v.oa);
        std::fprintf(stderr, "step %lld: long validation (%lld x %lld frames) AJ %.2f  delta_avg %.2f  OA %.2f\n",
                     (long long)s.step, (long long)opt.val_long_clips, (long long)opt.val_long_frames, v.aj, v.davg,
                     v.oa);
      }
      if (step_profile) {
        const auto& p = s.phases;
        step_profile << s.step << ',' << s.seconds << ',' << p.data_s << ',' << p.backbone_s << ',' << p.encoder_s << ','
                     << p.query_s << ',' << p.windows_s << ',' << p.loss_s << ',' << p.backward_s << ','
                     << p.allreduce_s << ',' << p.update_s << std::endl;
      }
      log << s.step << ',' << s.loss << ',' << s.location << ',' << s.visibility << ',' << s.lr << ',' << s.seconds
          << ',' << vbuf << ',' << s.matching << ',' << lbuf << '\n';
      const int width = 30;
      const int filled = static_cast<int>(width * static_cast<double>(s.step) / std::max<int64_t>(1, opt.steps));
      std::fprintf(stderr, "\r[%.*s%*s] %lld/%lld loss %.4f (avg %.4f) %.2f s/step ETA %s   ", filled,
                   "##############################", width - filled, "", (long long)s.step, (long long)opt.steps,
                   s.loss, smoothed, per_step, format_duration(eta).c_str());
      if (s.step % opt.checkpoint_every == 0 || s.step == opt.steps || stop_for_time) {
        log.flush();
        trainer.save_checkpoint();
      }
      if (stop_for_time) {
        std::fprintf(stderr, "\nstopping after %.1f minutes at step %lld (resume with the same command)\n",
                     elapsed / 60, (long long)s.step);
        break;
      }
    }
    const double train_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
    const int64_t steps_done = trainer.step() - first;
    if (!root) return 0;
    std::fprintf(stderr, "\n");
    if (trainer.step() == first) trainer.save_checkpoint();
    if (!export_path.empty()) {
      trainer.export_model(export_path);
      std::printf("wrote %s (EMA weights at step %lld)\n", export_path.c_str(), (long long)trainer.step());
    }
    // The throughput of the run, as the last line (tools/train-throughput).
    std::printf("steps=%lld steps_per_s=%.4f world_size=%d threads=%d\n", (long long)steps_done,
                train_seconds > 0 ? static_cast<double>(steps_done) / train_seconds : 0.0, env.world_size,
                torch::get_num_threads());
    return 0;
  } catch (const std::exception& e) {
    // Ranks other than 0 say who they are (a local run shows all of them).
    const char* rank = std::getenv("RANK");
    std::string who = rank != nullptr && std::string(rank) != "0" && std::getenv("WORLD_SIZE") != nullptr
                                ? std::string("rank ") + rank + ": "
                                : "";
    std::string msg = taptr_cli::one_line(e.what());
    // A message that starts by naming this rank needs no prefix.
    const std::string self = who.substr(0, who.size() > 2 ? who.size() - 2 : 0);  // "rank N"
    if (!who.empty() && msg.compare(0, self.size(), self) == 0 &&
        (msg.size() == self.size() || !std::isdigit(static_cast<unsigned char>(msg[self.size()]))))
      who.clear();
    std::fprintf(stderr, "taptr-train: %s%s\n", who.c_str(), msg.c_str());
    return 1;
  }
}
