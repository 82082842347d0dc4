/* The tracking session of the taptr element, free of GStreamer: the one
 * registry of its points (stable ids, edits from any thread), the frames and
 * other items it holds in stream order until their points are known, and
 * what the stream does to tracking (cuts, flushes, frame sizes).
 *
 * Ids: the configured points first (listed, then the grid, then the query
 * file: 0, 1, ...), then the points added at run time, in the order of their
 * add_point() calls. Ids are never reused, and they are the online tracker's
 * ids too, so the tracks equal those of an OnlineTracker fed the same frames
 * and points with the same ids (taptr-track --live on a clip whose query
 * rows are in id order).
 *
 * Points are kept as fractions of the frame, pixel / (size - 1), so they map
 * onto any frame size; the tracker sees frames at the model input size.
 *
 * Threads: add_point(), remove_point(), clear_points() and interrupt() from
 * any thread; everything else from the streaming thread. */
#pragma once

#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "point_selection.h"
#include "taptr/tracking/online_tracker.h"
#include "taptr/tracking/thread_count_tuner.h"

namespace gsttaptr {

/* Points from the element's configuration, in pixels of the first frame. */
struct ConfiguredPoints {
  std::vector<QueryPoint> listed;
  unsigned grid_size = 0;  // grid_size x grid_size points over the frame or the region
  bool grid_region_set = false;
  Region grid_region;
  std::vector<QueryPoint> from_file;

  unsigned count() const {
    return static_cast<unsigned>(listed.size() + grid_size * grid_size + from_file.size());
  }
};

/* A point as it leaves with a frame, in pixels of that frame. */
struct FramePoint {
  uint32_t id = 0;
  float x = 0, y = 0;
  float visibility = 0;
  bool tracking = false;  // at or after its query frame (else x, y is the query)
};

/* Something held in stream order: a frame, or an item that keeps its place
 * behind the frames (a serialized event). The payload is the caller's. */
struct HeldItem {
  void* payload = nullptr;
  bool is_frame = false;
  uint64_t frame = 0;  // the frame's index in the stream, from 0 at the start or the last flush
  int width = 0, height = 0;
  bool tracked = false;  // went through the tracker: leaves with `points` (which may be empty)
  std::vector<FramePoint> points;
  int64_t tracker_index = -1;
  bool ready = false;
};

class TrackingSession {
 public:
  /* The tracker's input size is the model_width x model_height that frames
   * are given at. threads: 0 = automatic (ThreadCountTuner, CPU only), n > 0
   * = n CPU threads, applied on the streaming thread before each frame. */
  TrackingSession(std::unique_ptr<taptr::OnlineTracker> tracker, int model_width, int model_height,
                  const ConfiguredPoints& points, int threads, bool cpu);
  ~TrackingSession();
  TrackingSession(const TrackingSession&) = delete;
  TrackingSession& operator=(const TrackingSession&) = delete;

  /* --- any thread --- */

  /* A point queried on the next frame the session receives, at (x, y) in
   * pixels of the current frame size (of the first frame while none has
   * come). Returns its id, or -1 with the reason in *why. */
  int64_t add_point(double x, double y, std::string* why);
  bool remove_point(uint32_t id);  // false: no such point
  void clear_points();             // the configured points too
  /* Makes the tracking in progress stop at its next stage (a flush is
   * coming): push_frame() and cut() throw taptr::Interrupted until flush(). */
  void interrupt();

  /* --- streaming thread --- */

  /* The size of the frames that follow. A new size is a cut (see cut()); the
   * size is taken first, so it holds even when the cut throws (an interrupt:
   * the held frames go with the flush, which keep their own size). */
  void set_frame_size(int width, int height);
  /* Applies the pending edits; true when the next frame is tracked (there
   * are points): give it to push_frame(), else to pass_frame(). */
  bool prepare_frame();
  /* rgb: uint8 [model_height, model_width, 3]; detail: optional gray at the
   * frame's size (the refinement's second alignment). Returns how many
   * frames became ready. Throws taptr::Error on tracker errors (the frame
   * stays held). */
  size_t push_frame(void* payload, const torch::Tensor& rgb, const torch::Tensor& detail, int64_t timestamp);
  /* A frame without points (prepare_frame() said false): leaves as it is. */
  void pass_frame(void* payload);
  void push_event(void* payload);
  /* A cut in the stream (a DISCONT, a new segment, a new frame size, the
   * end): what is held is decoded and becomes ready; tracking goes on with
   * the same points from their last positions. */
  void cut();
  /* After a flush: the held items (to be released by the caller) and a new
   * start: frame 0, every point from its query again (points added at run
   * time on the next frame, at their position). */
  std::vector<HeldItem> flush();

  /* The items ready to leave, in stream order. */
  std::vector<HeldItem> take_ready();
  /* Everything held, ready or not (stop; an error that ends the stream). */
  std::vector<HeldItem> take_all();
  /* Points refused since the last call, one message each. */
  std::vector<std::string> take_warnings();

  /* For tests: called on the streaming thread at each stage boundary of the
   * tracker (taptr::OnlineTracker::set_stage_hook). */
  void set_stage_hook(taptr::OnlineTracker::StageHook hook) { tracker_->set_stage_hook(std::move(hook)); }

  bool tracking() const { return running_; }
  size_t held() const { return items_.size(); }
  size_t held_events() const;  // of held(): the items that are not frames
  int64_t latency_frames() const { return tracker_->latency_frames(); }
  const taptr::ModelConfig& config() const { return tracker_->config(); }
  /* Thread count switches of the automatic setting, for the log. */
  const taptr::ThreadCountTuner* thread_tuner() const { return tuner_.get(); }

 private:
  struct Point {
    uint32_t id = 0;
    uint64_t query_frame = 0;  // stream frame
    double qx = 0, qy = 0;     // fractions of the frame
    bool added_at_run_time = false;
  };
  struct Edit {
    enum Kind { Add, Remove, Clear } kind;
    uint32_t id = 0;
    double x = 0, y = 0;
    bool fractions = false;  // false: pixels of the first frame (added before any frame came)
  };

  void resolve_configured_points();
  void apply_edits();
  void start_tracking();
  void stop_tracking();
  bool track(const Point& p);
  size_t take_results(const std::vector<taptr::FrameResult>& results);
  void apply_threads();
  HeldItem next_frame_item(void* payload);
  void warn(const std::string& message);

  std::unique_ptr<taptr::OnlineTracker> tracker_;
  std::unique_ptr<taptr::ThreadCountTuner> tuner_;
  const int model_w_, model_h_, threads_;
  std::atomic<bool> interrupted_{false};

  // Streaming thread.
  ConfiguredPoints configured_;
  bool configured_resolved_ = false;
  std::map<uint32_t, Point> points_;
  std::vector<HeldItem> items_;  // in stream order (a deque would do; few items are held)
  uint64_t next_frame_ = 0;      // stream index of the next frame
  bool running_ = false;
  uint64_t tracking_base_ = 0;   // stream index of the tracker's frame 0
  int width_ = 0, height_ = 0;   // of the frames that come

  // Under mutex_: edits from any thread, ids, the current frame size, warnings.
  mutable std::mutex mutex_;
  std::vector<Edit> pending_;
  std::vector<uint32_t> known_ids_;  // sorted
  uint32_t next_id_ = 0;
  int known_w_ = 0, known_h_ = 0;
  std::vector<std::string> warnings_;
};

}  // namespace gsttaptr
