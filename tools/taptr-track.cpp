// taptr-track: track the query points of a TAP clip through its video.
//
//   taptr-track --model MODEL.safetensors --clip IN.safetensors --out OUT.safetensors
//               [--device cpu|cuda|cuda:N] [--threads N] [--input-size HxW|native] [--official-hw-swap]
//               [--offline | --bidirectional] [--mode final|low-latency] [--live]
//               [--refine | --no-refine] [--refine-at frame|input] (see --help)
//
// The online tracker refines the model's positions to sub-pixel precision by
// default (docs/online-tracker.md#sub-pixel-refinement); --no-refine gives the
// plain TAPTR output. --offline, the reference path, is the model alone.
#include <chrono>
#include <cstdio>
#include <iostream>
#include <map>
#include <string>

#include "cli_common.h"
#include "taptr/io/model_file.h"
#include "taptr/io/safetensors.h"
#include "taptr/io/tap_clip.h"
#include "taptr/tracking/offline_tracker.h"
#include "taptr/tracking/online_tracker.h"

namespace {

const char* kUsage =
    "Usage: taptr-track [--model MODEL.safetensors|default] --clip IN.safetensors --out OUT.safetensors\n"
    "                   [--device cpu|cuda|cuda:N] [--threads N] [--input-size HxW|native]\n"
    "                   [--official-hw-swap] [--offline | --bidirectional]\n"
    "                   [--mode final|low-latency] [--live [--content-gap N]]\n"
    "                   [--refine | --no-refine] [--refine-at frame|input]\n"
    "\n"
    "Tracks every query point of a TAP clip through the clip's video with a TAPTR model.\n"
    "\n"
    "  --model FILE        model file (safetensors with taptr.config metadata); 'default' or\n"
    "                      omitted: the shipped default model (docs/training.md)\n"
    "  --clip FILE         TAP clip: video uint8 [T,H,W,3] RGB, queries float32 [N,3] rows (t, x, y)\n"
    "                      in pixels, pixel centres at integer coordinates\n"
    "  --out FILE          written atomically: tracks float32 [N,T,2] (x, y) pixels, visibility\n"
    "                      float32 [N,T] (probability visible), occluded uint8 [N,T] (1 = occluded;\n"
    "                      frames before a point's query frame are occluded)\n"
    "  --device D          cpu (default), cuda or cuda:N\n"
    "  --threads N         CPU threads (default: all cores)\n"
    "  --input-size S      model input HxW (default: the model's input_size); 'native' runs at the\n"
    "                      video's own size. Frames are resized bilinearly, coordinates mapped both ways.\n"
    "  --official-hw-swap  reproduce the official code's H/W mix-up for non-square inputs\n"
    "  --offline           the reference path: the official forward on the whole clip, features\n"
    "                      recomputed per window (default: the online tracker with the clip's\n"
    "                      length known, which gives the same numbers faster)\n"
    "  --bidirectional     also track backwards from each query frame (over the reversed clip), so\n"
    "                      frames before a query frame get tracks too ('strided' evaluation); those\n"
    "                      frames are then not marked occluded\n"
    "  --mode M            online emit mode: final (default; the official result) or low-latency\n"
    "                      (each frame from the first window containing it; docs/online-tracker.md)\n"
    "  --live              treat the clip as a live stream of unknown length (the last window is\n"
    "                      padded; content copied forward after every --content-gap-th window, default 10)\n"
    "  --refine            sub-pixel refinement of the model's positions, the default of the online\n"
    "                      tracker: a Lucas-Kanade alignment of a small patch from the model's position,\n"
    "                      kept where it is trustworthy (docs/online-tracker.md); the flag is accepted\n"
    "                      and changes nothing. Not with --offline, which is the model alone\n"
    "  --no-refine         the plain TAPTR output: the model alone on the clip's points, as the official\n"
    "                      code computes it (no support points; with --support-points 0 the refined\n"
    "                      output has the same visibilities)\n"
    "  --refine-at S       where the refinement aligns: frame (default: at the model input, then again\n"
    "                      at the clip's own size when its frames are larger) or input (the model input\n"
    "                      only); not with --no-refine or --offline\n"
    "  --no-recovery       the refinement without its anchor recovery (a point the model carried\n"
    "                      away from where its query patch is still seen is not sent back there)\n"
    "  --no-hold           the refinement without its still hold (under a still camera, a point\n"
    "                      whose surface is seen unchanged is not held where it is)\n"
    "  --no-late-motion    the refinement without the late queries' neighbour motion (a point queried\n"
    "                      after others were tracked is not moved with its nearest earlier points where\n"
    "                      that looks more consistent than the model's track; docs/online-tracker.md)\n"
    "  --no-reacquisition  the refinement without re-acquisition (a point whose query patch is seen\n"
    "                      where its neighbours' motion puts it, more than 4 px from where the model\n"
    "                      has it and at least as like it as there, is not reported there;\n"
    "                      docs/online-tracker.md)\n"
    "  --no-correction-feedback  the late-query motion's and the re-acquisition's positions correct\n"
    "                      the output only: the model is not given them and tracks on from where it\n"
    "                      had carried the point (default: it tracks on from the corrected position;\n"
    "                      docs/online-tracker.md)\n"
    "  --no-visibility-check  the refinement without the visibility check by appearance (where the\n"
    "                      model's visibility is uncertain, a point whose query patch is seen where\n"
    "                      it is reported is not called visible, nor one with nothing like it there\n"
    "                      occluded; docs/online-tracker.md)\n"
    "  --support-points N  with the refinement: when the clip's first frame has fewer points than\n"
    "                      N, a grid queried there fills the rest, tracked with them but not written\n"
    "                      (the model was trained on 256 points a clip and tracks few points worse;\n"
    "                      default 256, 0 = none); --no-refine and --offline track the clip's points alone\n"
    "  --help              this text\n"
    "\n"
    "A summary (frames, points, time, points/s) goes to stderr. On bad input the exit status is 1\n"
    "with a one-line reason, and nothing is written at OUT.\n";

// Points the refined tracker fills a clip up to (--support-points).
constexpr int64_t kDefaultSupportPoints = 256;

struct Args {
  std::string model, clip, out, device = "cpu", input_size;
  int64_t threads = 0;
  bool hw_swap = false;
  bool offline = false;
  bool bidirectional = false;
  bool low_latency = false;
  bool live = false;
  bool refine = false;     // --refine given
  bool no_refine = false;  // --no-refine given
  std::string refine_at;
  bool no_recovery = false, no_hold = false, no_late_motion = false, no_reacquisition = false, no_visibility_check = false,
       no_feedback = false;
  int64_t support_points = -1;  // -1: not given
  int64_t content_gap = taptr::kLiveContentPaddingGap;
};

Args parse_args(int argc, char** argv) {
  Args a;
  taptr_cli::parse_flags(argc, argv, kUsage, [&](const std::string& f, const taptr_cli::FlagValue& value) {
    if (f == "--model") a.model = value();
    else if (f == "--clip") a.clip = value();
    else if (f == "--out") a.out = value();
    else if (f == "--device") a.device = value();
    else if (f == "--threads") a.threads = taptr_cli::parse_int(f, value(), 1, 1024);
    else if (f == "--input-size") a.input_size = value();
    else if (f == "--official-hw-swap") a.hw_swap = true;
    else if (f == "--offline") a.offline = true;
    else if (f == "--bidirectional") a.bidirectional = true;
    else if (f == "--mode") a.low_latency = taptr::parse_emit_mode(value()) == taptr::EmitMode::LowLatency;
    else if (f == "--live") a.live = true;
    else if (f == "--refine") a.refine = true;
    else if (f == "--no-refine") a.no_refine = true;
    else if (f == "--refine-at") a.refine_at = value();
    else if (f == "--no-recovery") a.no_recovery = true;
    else if (f == "--no-hold") a.no_hold = true;
    else if (f == "--no-late-motion") a.no_late_motion = true;
    else if (f == "--no-reacquisition") a.no_reacquisition = true;
    else if (f == "--no-correction-feedback") a.no_feedback = true;
    else if (f == "--no-visibility-check") a.no_visibility_check = true;
    else if (f == "--support-points") a.support_points = taptr_cli::parse_int(f, value(), 0, taptr::OnlineTracker::kMaxPoints);
    else if (f == "--content-gap") a.content_gap = taptr_cli::parse_int(f, value(), 1, 1000000);
    else return false;
    return true;
  });
  if (a.model.empty()) a.model = "default";
  if (a.clip.empty()) throw taptr::Error("--clip is required (see --help)");
  if (a.out.empty()) throw taptr::Error("--out is required (see --help)");
  if (a.offline && a.bidirectional) throw taptr::Error("--offline and --bidirectional cannot be combined");
  if (a.offline && (a.low_latency || a.live)) throw taptr::Error("--mode and --live apply to the online tracker, not --offline");
  if (a.refine && a.no_refine) throw taptr::Error("--refine and --no-refine cannot be combined");
  if (a.offline && a.refine) throw taptr::Error("--refine applies to the online tracker, not --offline (the reference path)");
  if (!a.refine_at.empty() && a.no_refine) throw taptr::Error("--refine-at applies to the refinement, which --no-refine turns off");
  if (!a.refine_at.empty() && a.offline)
    throw taptr::Error("--refine-at applies to the online tracker's refinement, not --offline (the reference path)");
  if (!a.refine_at.empty() && a.refine_at != "frame" && a.refine_at != "input")
    throw taptr::Error("--refine-at \"" + a.refine_at + "\": expected frame or input");
  // The refinement is the online tracker's default; --offline is the model alone.
  if ((a.no_recovery || a.no_hold || a.no_late_motion || a.no_reacquisition || a.no_visibility_check || a.no_feedback) &&
      (a.no_refine || a.offline))
    throw taptr::Error("--no-recovery, --no-hold, --no-late-motion, --no-reacquisition, --no-correction-feedback and "
                       "--no-visibility-check apply to the refinement, which --no-refine and --offline leave out");
  if (a.support_points >= 0 && (a.no_refine || a.offline))
    throw taptr::Error("--support-points applies with the refinement, which --no-refine and --offline leave out");
  a.refine = !a.no_refine && !a.offline;
  if (a.support_points < 0) a.support_points = a.refine ? kDefaultSupportPoints : 0;
  return a;
}

void parse_input_size(const std::string& s, taptr::ClipOptions& o) {
  if (s.empty()) return;
  if (s == "native") {
    o.input_height = o.input_width = -1;
    return;
  }
  const auto in = taptr_cli::parse_size("--input-size", s, 32, 4096, false, "HxW or native");
  o.input_height = in.height;
  o.input_width = in.width;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    Args args = parse_args(argc, argv);
    taptr_cli::set_threads(args.threads);
    taptr::ClipOptions opts;
    parse_input_size(args.input_size, opts);
    opts.device = taptr::parse_device(args.device);
    opts.offline.official_hw_swap = args.hw_swap;
    opts.low_latency = args.low_latency;
    opts.live = args.live;
    opts.live_content_padding_gap = args.content_gap;
    opts.subpixel_refinement = args.refine;
    opts.subpixel_refinement_at_frame_size = args.refine_at != "input";
    opts.subpixel_refinement_recovery = !args.no_recovery;
    opts.subpixel_refinement_still_hold = !args.no_hold;
    opts.late_query_motion = !args.no_late_motion;
    opts.reacquisition = !args.no_reacquisition;
    opts.correction_feedback = !args.no_feedback;
    opts.visibility_check = !args.no_visibility_check;
    opts.support_points = args.support_points;

    if (args.model == "default") args.model = taptr::default_model_path();
    taptr::TaptrModel model = taptr::load_model_file(args.model);
    model->to(opts.device);
    taptr::TapClip clip = taptr::read_tap_clip(args.clip);

    auto t0 = std::chrono::steady_clock::now();
    taptr::ClipTracks tracks = args.offline         ? taptr::track_clip(model, clip.video, clip.queries, opts)
                               : args.bidirectional ? taptr::track_clip_bidirectional(model, clip.video, clip.queries, opts)
                                                    : taptr::track_clip_online(model, clip.video, clip.queries, opts);
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

    std::map<std::string, std::string> meta;
    meta["taptr.model"] = args.model;
    meta["taptr.clip"] = args.clip;
    if (args.refine) {
      meta["taptr.subpixel_refinement"] = "1";
      meta["taptr.subpixel_refinement_at"] = args.refine_at == "input" ? "input" : "frame";
      meta["taptr.subpixel_refinement_recovery"] = args.no_recovery ? "0" : "1";
      meta["taptr.subpixel_refinement_still_hold"] = args.no_hold ? "0" : "1";
      meta["taptr.late_query_motion"] = args.no_late_motion ? "0" : "1";
      meta["taptr.reacquisition"] = args.no_reacquisition ? "0" : "1";
      meta["taptr.correction_feedback"] = args.no_feedback ? "0" : "1";
      meta["taptr.visibility_check"] = args.no_visibility_check ? "0" : "1";
      meta["taptr.support_points"] = std::to_string(args.support_points);
    }
    taptr::write_safetensors(args.out,
                             {{"tracks", tracks.tracks}, {"visibility", tracks.visibility}, {"occluded", tracks.occluded}},
                             meta);
    const int64_t T = clip.video.size(0), N = clip.queries.size(0);
    std::fprintf(stderr, "taptr-track: %lld frames, %lld points, %.2f s, %.2f points/s (%.1f point-frames/s) -> %s\n",
                 static_cast<long long>(T), static_cast<long long>(N), secs, N / secs, N * T / secs, args.out.c_str());
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "taptr-track: error: %s\n", taptr_cli::one_line(e.what()).c_str());
    return 1;
  }
}
