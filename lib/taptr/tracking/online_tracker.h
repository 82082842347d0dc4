// The online tracker: frames come one at a time (of any size), points can be
// added and removed while it runs, and every frame comes back with its
// points as soon as they are known. Memory is bounded: a frame's features
// and buffers are released when it leaves the last window that needs it.
//
// Schedule (window S, stride K from the model; official 8 and 4): window h
// covers frames [h, h+S-1], h = 0, K, 2K, ...; it is decoded as soon as its
// last frame is pushed.
//
// Emit modes and their latency (in frames pushed after a frame, before it
// comes back):
//   final        the result of the last window containing the frame (the
//                official result); frames h..h+K-1 return when window h is
//                decoded: at most S-1 = 7 frames.
//   low-latency  the result of the first window containing the frame: at
//                most K-1 = 3 frames. At stream start, frames 0..S-K-1 are
//                returned from a provisional window (frames 0..S-K-1 padded
//                with copies of frame S-K-1) that changes no state.
//
// End of stream: finish() decodes what is held. With the stream length
// given in advance (OnlineOptions::stream_length) the schedule is the
// official one (the last window shifted to end at the last frame, the
// long-video content gap T//24) and final-mode results equal the offline
// path. Without it, the frames after the last decoded window are decoded
// in one more window padded by repeating the last frame, which equals the
// offline path on the clip padded that way.
//
// Not thread-safe: call it from one thread at a time.
#pragma once

#include <torch/torch.h>

#include <atomic>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "taptr/model/point_decoder.h"
#include "taptr/model/taptr_model.h"
#include "taptr/tracking/offline_tracker.h"
#include "taptr/tracking/late_query_motion.h"
#include "taptr/tracking/reacquisition.h"
#include "taptr/tracking/visibility_check.h"
#include "taptr/tracking/subpixel_refinement.h"

namespace taptr {

enum class EmitMode { Final, LowLatency };

// "final" | "low-latency"; throws taptr::Error otherwise.
EmitMode parse_emit_mode(const std::string& name);

// Why (x, y) is not a query position in a width x height frame, "" if it
// is one: finite, x in [0, width - 1], y in [0, height - 1] (pixel centres
// at integer coordinates).
std::string query_point_problem(double x, double y, int64_t width, int64_t height);

enum class PointStatus : uint8_t {
  NotStarted = 0,  // the frame is before the point's query frame (location = the query)
  Tracking = 1,    // at or after the query frame
};

struct OnlineOptions {
  EmitMode mode = EmitMode::Final;
  // Number of frames of the stream if known (a file): gives the official end
  // of schedule. -1 = unknown (live).
  int64_t stream_length = -1;
  // Live streams: content is copied forward to new frames only after every
  // gap-th window (the official rule uses T//24, unknown live). 1 = always.
  int64_t content_padding_gap = kLiveContentPaddingGap;
  bool official_hw_swap = false;
  torch::Device device = torch::kCPU;
  // Model input size frames are resized to; 0 = the model config's input_size.
  int64_t input_height = 0, input_width = 0;
  // Sub-pixel refinement of the emitted positions (taptr/tracking/subpixel_refinement.h),
  // on the frames resized to the model input. Off: the model's own output.
  bool subpixel_refinement = false;
  // Then, for frames larger than the model input (in either direction), a
  // second alignment at the frame's own size, starting from the first one's
  // result, with the same distance limit in the frame's pixels: the details
  // the resize loses are what locates a point to a fraction of a frame pixel.
  bool subpixel_refinement_at_frame_size = true;
  // The refinement's anchor recovery (SubpixelRefinementOptions::anchor_recovery):
  // a point the model has carried away from where its query patch is still
  // seen goes back there.
  bool subpixel_refinement_recovery = true;
  // Its still hold (SubpixelRefinementOptions::still_hold): under a still
  // camera, a point whose surface is seen unchanged stays where it is.
  bool subpixel_refinement_still_hold = true;
  // With the refinement: neighbour motion for late queries
  // (taptr/tracking/late_query_motion.h). A point queried after others were
  // tracked follows the motion of its nearest ones wherever that
  // hypothesis looks more consistent from frame to frame than the model's.
  bool late_query_motion = true;
  // With the refinement: re-acquisition (taptr/tracking/reacquisition.h). A
  // point whose query patch is seen where its neighbours' motion puts it,
  // more than a few pixels from where the model has it, and at least as
  // like it as there, is reported there.
  bool reacquisition = true;
  // With the late-query motion or the re-acquisition: the positions they
  // report become the model's own for the windows still to decode (location,
  // and the point's content set back to its query content), so that it tracks
  // on from there. Off, they correct the output only and the model goes on
  // from where it had carried the point.
  bool correction_feedback = true;
  // With the refinement: the visibility check by appearance
  // (taptr/tracking/visibility_check.h). Where the model's visibility is
  // uncertain, the point's query patch decides: seen where reported, it is
  // visible; nothing like it there, it is occluded.
  bool visibility_check = true;
  // Support points: when the stream's first frame arrives with fewer points
  // than this (at least one, queried at any frame), a grid of about as many
  // points queried there fills the rest (after a cut, a new grid at the first
  // frame after it). They are tracked with the others, so that the spatial
  // self-attention sees the scene's motion as in training (256 points per
  // clip), but they are never returned, refined or counted. 0 = none: the
  // caller's points alone, as the official code tracks them.
  int64_t support_points = 0;
};

struct PointResult {
  int64_t id;
  float x, y;        // pixels of the frame it belongs to
  float visibility;  // probability of being visible
  PointStatus status;
};

struct FrameResult {
  int64_t index;      // 0-based position in the stream
  int64_t timestamp;  // as given to push()
  int64_t width, height;
  std::vector<PointResult> points;  // every point known when the frame was decoded, in id order
};

// Wall-clock seconds per stage, accumulated since construction or reset().
struct OnlineTimings {
  double preprocess_s = 0, backbone_s = 0, input_proj_s = 0, encoder_s = 0, frame_features_s = 0;
  double decoder_s = 0, update_s = 0, refinement_s = 0;
  int64_t frames = 0, windows = 0;
};

class OnlineTracker {
 public:
  // At most this many points at once: spatial self-attention holds
  // S x heads x N^2 scores per layer (1 GiB for 8 frames, 8 heads, 2048 points).
  static constexpr int64_t kMaxPoints = 2048;
  // Ids from here on are the support points' (OnlineOptions::support_points).
  static constexpr int64_t kFirstSupportId = int64_t{1} << 62;

  OnlineTracker(TaptrModel model, OnlineOptions options = {});
  ~OnlineTracker();

  // frame: uint8 [H, W, 3] RGB, any size (resized to the model input).
  // Returns the frames that became ready, in order.
  // detail (optional): the same picture in gray, uint8 or float32 [H', W']
  // (0..255), larger than `frame`, for the refinement's alignment at the
  // frame's size (subpixel_refinement_at_frame_size) when `frame` has already
  // been scaled down, as the taptr element does; positions stay in `frame`'s
  // pixels. Without it a frame larger than the model input is its own.
  std::vector<FrameResult> push(const torch::Tensor& frame, int64_t timestamp,
                                const torch::Tensor& detail = torch::Tensor());
  // Decodes and returns everything still held. The stream is then over:
  // frames and points are forgotten and frame numbering restarts at 0.
  std::vector<FrameResult> finish();
  // Forgets frames and points.
  void reset();

  // Adds a point queried at `frame_index` at (x, y) in pixels of that frame.
  // The frame may be one still held (its size is known) or any future frame
  // (give the size it will have, width x height). Applied before the next
  // window is decoded. The point is tracked exactly as if it had been given
  // at the start when its query frame is newer than the last decoded
  // window's last frame (always true for future frames); a query frame
  // inside an already decoded window joins from the next window on.
  // Returns its id: one more than the largest id used so far. Ids are below
  // kFirstSupportId.
  int64_t add_point(int64_t frame_index, double x, double y, int64_t width = 0, int64_t height = 0);
  // The same with an id the caller chooses (>= 0, not the id of a point
  // known now, active or pending). Points are kept in id order inside the
  // tracker, so the numbers depend on the points and their ids, not on
  // when or in which order they were added.
  void add_point_with_id(int64_t id, int64_t frame_index, double x, double y, int64_t width = 0,
                         int64_t height = 0);
  void remove_point(int64_t id);  // applied at the next window; unknown ids throw
  void clear_points();
  int64_t num_points() const;  // points after the pending edits
  int64_t num_support_points() const;  // support points laid (tracked or to be), not counted by num_points()
  bool has_point(int64_t id) const;  // active or pending, after the pending edits

  // A cut in the stream (an edit, a gap, a new frame size): decodes and
  // returns what is held, as finish() does for a stream of unknown length,
  // then goes on with the same points, ids and frame numbering. Every point
  // past its query frame starts again on the next frame from its last
  // emitted position (as a fraction of the frame, so the next frames may
  // have another size) with its query appearance kept; points not yet at
  // their query frame keep their query. Not for streams of declared length.
  std::vector<FrameResult> continue_after_cut();

  // While *flag is true, push(), finish() and continue_after_cut() throw
  // taptr::Interrupted at the next stage boundary (before a frame's
  // encoding, before and after a window's decoding): a flush does not wait
  // for the decode in progress. The tracker must then be reset() before it
  // is used again. nullptr: never interrupted.
  void set_interrupt_flag(const std::atomic<bool>* flag) { interrupt_ = flag; }
  // Called at each of those stage boundaries, before the flag is checked,
  // with the stage's name: "frame-encode" (before a frame's encoding),
  // "frame-encoded" (after it), "window-decode" (before a window's decoder
  // pass), "window-decoded" (after it). For tests: a hook may raise the
  // interrupt flag (a flush arriving at a known stage) or throw (a tracker
  // error there). Empty: none.
  using StageHook = std::function<void(const char* stage)>;
  void set_stage_hook(StageHook hook) { stage_hook_ = std::move(hook); }

  // Frames held back, at most, in the current mode (for latency queries).
  int64_t latency_frames() const;
  int64_t frames_pushed() const { return index_base_ + next_index_; }
  int64_t frames_held() const;
  const OnlineTimings& timings() const { return timings_; }
  const ModelConfig& config() const { return model_->config(); }

 private:
  struct Point;
  struct Frame;
  struct Edit;

  void decode_window(int64_t head, int64_t window_id, bool is_last, bool provisional,
                     std::vector<FrameResult>& out);
  void apply_edits();
  void emit_ready(std::vector<FrameResult>& out, bool everything);
  FrameResult result_of(Frame& f);
  void emit(Frame& f, FrameResult r, std::vector<FrameResult>& out);
  struct StagePixels;
  StagePixels stage_pixels(const Frame& f, const torch::Tensor& gray) const;
  template <typename StagePoint>
  void neighbour_stage_points(const StagePixels& px, FrameResult& r, const std::vector<PointResult>& support,
                              std::vector<StagePoint>& points, std::vector<PointResult*>& of) const;
  void refine(SubpixelRefinement& refinement, const Frame& f, const torch::Tensor& gray, FrameResult& r,
              const std::vector<PointResult>* limit_from = nullptr);
  void follow_neighbours(const Frame& f, FrameResult& r, const std::vector<PointResult>& support,
                         std::vector<int64_t>& corrected);
  void reacquire(const Frame& f, const torch::Tensor& gray, FrameResult& r, const std::vector<PointResult>& support,
                 std::vector<int64_t>& corrected);
  void feed_back(const Frame& f, const FrameResult& r, std::vector<int64_t> ids);
  void check_visibility(const Frame& f, const torch::Tensor& gray, FrameResult& r);
  void release_unneeded();
  Frame* held(int64_t index);
  void check_query(double x, double y, int64_t width, int64_t height) const;
  int64_t first_needed_frame() const;
  bool length_known() const { return options_.stream_length > 0; }
  torch::Tensor init_loc(const Point& p) const;
  void keep_points_in_id_order();
  void select_columns(const std::vector<int64_t>& columns);
  void add_edit(int64_t id, int64_t frame, double x, double y, int64_t width, int64_t height);
  void add_support_points(int64_t width, int64_t height);

  void check_interrupt(const char* stage) const;

  TaptrModel model_;
  OnlineOptions options_;
  const std::atomic<bool>* interrupt_ = nullptr;
  StageHook stage_hook_;
  FeatureLevels levels_;
  int64_t input_h_, input_w_;
  int64_t S_, K_, D_, C_;
  int64_t index_base_ = 0;         // stream index of frame 0 of the windows (moves at cuts)
  int64_t next_index_ = 0;         // index of the next frame to be pushed, from index_base_
  int64_t next_head_ = 0;          // head of the next regular window
  int64_t last_decoded_tail_ = -1;
  int64_t next_id_ = 0;
  bool provisional_done_ = false;
  std::deque<std::unique_ptr<Frame>> frames_;
  std::vector<std::unique_ptr<Point>> points_;  // active points, buffer column order
  std::vector<Edit> edits_;
  int64_t pending_points_ = 0;  // num_points() after edits
  // Last emitted position of each tracking point, as a fraction of its
  // frame: where continue_after_cut() queries it again.
  std::map<int64_t, std::pair<double, double>> last_position_;
  // What a newly pushed frame's buffers start from (the copy-forward of the
  // last decoded window's tail): per point [D, N, 4], [D, N, 3], [N, C].
  torch::Tensor carry_loc_, carry_vis_, carry_content_;
  SubpixelRefinement refinement_;             // at the model input
  SubpixelRefinement frame_size_refinement_;  // at the frame's size, when larger
  LateQueryMotion late_query_motion_;         // at the model input
  Reacquisition reacquisition_;               // where the refinement ended: at the frame's size, when larger
  VisibilityCheck visibility_check_;          // where the refinement ended: at the frame's size, when larger
  OnlineTimings timings_;
};

// Tracks a whole clip through the online tracker with its length known: the
// same numbers as track_clip() (the official schedule), with each frame's
// features computed once. `raw` of the result is left empty.
ClipTracks track_clip_online(TaptrModel& model, const torch::Tensor& video, const torch::Tensor& queries,
                             const ClipOptions& options = {});

// Tracks in both directions, for queries at any frame ('strided' TAP-Vid
// evaluation): forward from each query frame, and over the time-reversed
// clip for the frames before it; fused per point as the official evaluation
// does (forward result where t >= query frame, backward result elsewhere).
// No frame is marked occluded for being before the query frame.
ClipTracks track_clip_bidirectional(TaptrModel& model, const torch::Tensor& video, const torch::Tensor& queries,
                                    const ClipOptions& options = {});

}  // namespace taptr
