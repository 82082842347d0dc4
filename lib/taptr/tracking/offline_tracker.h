// Offline inference of a whole clip, equal to the official forward: all
// frames encoded, then the sliding windows in order with the trajectory and
// content updates between them.
#pragma once

#include <torch/torch.h>

#include <string>
#include <vector>

#include "taptr/model/debug_sink.h"
#include "taptr/model/taptr_model.h"

namespace taptr {

struct OfflineOptions {
  bool official_hw_swap = false;  // reproduce the official H/W mix-up for non-square inputs
  int64_t encode_batch = 1;       // frames per backbone+encoder call (memory vs. speed)
  DebugSink sink = nullptr;       // receives "debug.*" intermediates (fixture names)
  int64_t debug_frame = -1;       // frame whose per-frame intermediates go to the sink
};

struct WindowRecord {
  int64_t id, head, tail;
  bool decoded;
  double decoder_s;  // wall-clock seconds of this window's decoding and update
};

struct OfflineResult {
  torch::Tensor xy;                       // [N, T, 2] normalised (x, y), pixel/(size-1)
  torch::Tensor visibility;               // [N, T] probability of being visible
  std::vector<torch::Tensor> loc_logits;  // per decoder layer [N, T, 4] (buffer E_l)
  std::vector<torch::Tensor> vis_logits;  // per decoder layer [N, T, 3] (buffer V_l)
  std::vector<WindowRecord> windows;
  EncodeTiming encode_timing;
  double query_init_s = 0;
};

// frames: normalised float [T, 3, H, W] on the model's device; queries
// [N, 3] rows (t, x, y) with x, y normalised to [0, 1]. Clips shorter than
// the window are padded by repeating the last frame (T frames of output).
OfflineResult track_offline(TaptrModel& model, const torch::Tensor& frames, const torch::Tensor& queries,
                            const OfflineOptions& options = {});

// Content-padding gap of live streams, whose length (and so the official
// rule's gap) is unknown: measured best on long synthetic clips
// (docs/online-tracker.md).
constexpr int64_t kLiveContentPaddingGap = 10;

// A clip in pixels: uint8 video [T, H, W, 3] RGB and queries [N, 3] (t, x, y)
// in pixels of that video.
struct ClipOptions {
  int64_t input_height = 0;  // model input size; 0 = the model config's input_size,
  int64_t input_width = 0;   // -1 = the video's own size
  torch::Device device = torch::kCPU;
  OfflineOptions offline;
  // Online tracking of a clip (track_clip_online): the result of the first
  // window containing each frame instead of the last (low-latency mode), and
  // the clip treated as a live stream of unknown length, with the given
  // content-padding gap.
  bool low_latency = false;
  bool live = false;
  int64_t live_content_padding_gap = kLiveContentPaddingGap;
  // Online tracking: sub-pixel refinement of the positions (OnlineOptions).
  bool subpixel_refinement = false;
  bool subpixel_refinement_at_frame_size = true;
  bool subpixel_refinement_recovery = true;  // its anchor recovery (OnlineOptions)
  bool subpixel_refinement_still_hold = true;  // its still hold (OnlineOptions)
  bool late_query_motion = true;  // with the refinement: neighbour motion for late queries (OnlineOptions)
  bool reacquisition = true;      // with the refinement: re-acquisition by the neighbours' motion (OnlineOptions)
  bool correction_feedback = true;  // the two stages' corrections become the model's own (OnlineOptions)
  bool visibility_check = true;   // with the refinement: the visibility check by appearance (OnlineOptions)
  int64_t support_points = 0;  // online tracking: a grid that fills up to this many points (OnlineOptions)
};

struct ClipTracks {
  torch::Tensor tracks;      // float32 [N, T, 2] (x, y) pixels of the input video
  torch::Tensor visibility;  // float32 [N, T]
  torch::Tensor occluded;    // uint8 [N, T], 1 = occluded; frames before the query frame are occluded
  OfflineResult raw;
};

ClipTracks track_clip(TaptrModel& model, const torch::Tensor& video, const torch::Tensor& queries,
                      const ClipOptions& options = {});

// "cpu", "cuda", "cuda:N", or "auto" (CUDA when this LibTorch has it and a
// device is present, else the CPU); throws taptr::Error for other names and
// when CUDA is asked for but absent.
torch::Device parse_device(const std::string& name);
// Whether parse_device() knows the name (without asking for the device).
bool is_device_name(const std::string& name);

}  // namespace taptr
