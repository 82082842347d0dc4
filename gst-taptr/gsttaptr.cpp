/* taptr: track any point (TAPTR, ECCV 2024) in a GStreamer pipeline.
 *
 * Copyright (C) 2024 gst-taptr developers
 * LGPL-2.1-or-later
 */

/**
 * SECTION:element-taptr
 * @title: taptr
 * @short_description: tracks points through a video with TAPTR
 *
 * taptr tracks points (given as a list, a grid, a CSV file, or added at run
 * time with the #GstTaptr::add-point action signal) through raw video with
 * the TAPTR transformer tracker. Every buffer leaves unmodified (same data,
 * timestamps and flags, in the same order) with the points of its frame
 * attached as a #GstTaptrPointsMeta (see gsttaptrmeta.h; the GstTaptr-1.0
 * typelib reads it from Python). Optionally the tracks are written to a CSV
 * file (#GstTaptr:tracks-location) and posted as element messages
 * (#GstTaptr:post-messages).
 *
 * The tracker decodes sliding windows of #GstTaptr:window-size frames every
 * #GstTaptr:stride frames, so frames are held back:
 * #GstTaptr:latency-frames frames (7 in `final` mode, 3 in `low-latency`
 * mode with the official window 8 and stride 4). The element reports this in
 * LATENCY queries (held frames × frame duration + a measured processing
 * time). At EOS the partial window is decoded and every held buffer is pushed
 * before EOS. A flush drops the held buffers and restarts tracking. A caps
 * change decodes and pushes what is held, then tracking goes on in the new
 * geometry from the last known positions. Without points the element is a
 * pure passthrough (no inference, nothing held, no meta).
 *
 * Frames are converted (scaled and colour-converted in one pass) to RGB at
 * the model's input size, and with #GstTaptr:refine (the default) on frames
 * larger than that, also to gray at their own size; the points are reported
 * in pixels of each frame.
 *
 * ## Example launch lines
 * |[
 * gst-launch-1.0 filesrc location=in.mp4 ! decodebin ! videoconvert ! \
 *     taptr grid-size=8 tracks-location=tracks.csv ! fakesink
 * ]| Tracks an 8×8 grid of points and writes their tracks to tracks.csv
 * (refined to sub-pixel precision, #GstTaptr:refine, the default).
 * |[
 * gst-launch-1.0 filesrc location=in.mp4 ! decodebin ! videoconvert ! \
 *     taptr grid-size=8 refine=false tracks-location=tracks.csv ! fakesink
 * ]| The same with the plain TAPTR output: the model's own positions, as the
 * official code computes them (#GstTaptr:refine off).
 * |[
 * gst-launch-1.0 v4l2src ! videoconvert ! taptr points="320,240;100,80" \
 *     latency-mode=low-latency ! taptroverlay ! videoconvert ! autovideosink
 * ]| Tracks two points of a camera with the lowest latency and draws them.
 * |[
 * gst-launch-1.0 filesrc location=in.mp4 ! decodebin ! videoconvert ! \
 *     taptr grid-size=16 grid-region="100,50,200,150" ! taptroverlay mode=edit ! \
 *     videoconvert ! x264enc ! mp4mux ! filesink location=edit.mp4
 * ]| Tracks a region (the video-editing case) and fills its triangulation.
 */

#ifdef HAVE_CONFIG_H
#include "config.h"
#endif

#include "gsttaptr.h"

#include <gst/video/video.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "gsttaptrmeta.h"
#include "point_selection.h"
#include "taptr/cpu_kernels.h"
#include "taptr/model_file.h"
#include "taptr/offline_tracker.h"
#include "taptr/online_tracker.h"
#include "taptr/thread_count_tuner.h"
#include "taptr/threads.h"
#include "tracks_csv_writer.h"

GST_DEBUG_CATEGORY_STATIC(gst_taptr_debug);
#define GST_CAT_DEFAULT gst_taptr_debug

#define DEFAULT_MODEL "default"
#define DEFAULT_DEVICE "auto"
#define DEFAULT_THREADS 0
#define DEFAULT_INPUT_SIZE 0
#define DEFAULT_GRID_SIZE 0
#define MAX_GRID_SIZE 45 /* 45 x 45 = 2025 points: the tracker takes at most 2048 */
#define DEFAULT_LATENCY_MODE GST_TAPTR_LATENCY_MODE_FINAL
#define DEFAULT_VISIBILITY_THRESHOLD 0.5
#define DEFAULT_POST_MESSAGES FALSE
#define DEFAULT_REFINE TRUE

enum {
  PROP_0,
  PROP_MODEL,
  PROP_DEVICE,
  PROP_THREADS,
  PROP_INPUT_SIZE,
  PROP_POINTS,
  PROP_GRID_SIZE,
  PROP_GRID_REGION,
  PROP_QUERY_FILE,
  PROP_LATENCY_MODE,
  PROP_REFINE,
  PROP_VISIBILITY_THRESHOLD,
  PROP_TRACKS_LOCATION,
  PROP_POST_MESSAGES,
  PROP_WINDOW_SIZE,
  PROP_STRIDE,
  PROP_LATENCY_FRAMES,
};

enum { SIGNAL_ADD_POINT, SIGNAL_REMOVE_POINT, SIGNAL_CLEAR_POINTS, LAST_SIGNAL };
static guint gst_taptr_signals[LAST_SIGNAL];

/* Formats GstVideoConverter turns into RGB; widths and heights of at least 2
 * (a point's normalised coordinate is pixel / (size - 1)). */
#define TAPTR_FORMATS "{ RGB, BGR, RGBx, BGRx, xRGB, xBGR, RGBA, BGRA, ARGB, ABGR, I420, YV12, NV12, NV21, " \
  "Y42B, Y444, YUY2, UYVY, GRAY8 }"
#define TAPTR_CAPS "video/x-raw, format = (string) " TAPTR_FORMATS ", width = (int) [ 2, 32767 ], " \
  "height = (int) [ 2, 32767 ], framerate = (fraction) [ 0/1, 2147483647/1 ]"

static GstStaticPadTemplate sink_template =
    GST_STATIC_PAD_TEMPLATE("sink", GST_PAD_SINK, GST_PAD_ALWAYS, GST_STATIC_CAPS(TAPTR_CAPS));
static GstStaticPadTemplate src_template =
    GST_STATIC_PAD_TEMPLATE("src", GST_PAD_SRC, GST_PAD_ALWAYS, GST_STATIC_CAPS(TAPTR_CAPS));

namespace {

using Clock = std::chrono::steady_clock;

/* One point the element tracks. Positions are normalised, pixel / (size - 1),
 * so they map onto any frame size. */
struct Point {
  guint id = 0;
  int64_t query_frame = 0;  // stream frame it is queried at
  double qx = 0, qy = 0;    // query position, normalised
  bool has_last = false;    // last tracked position (to go on after a caps change)
  double last_x = 0, last_y = 0;
  int64_t tracker_id = -1;  // id in the current tracking session, -1 = none
};

/* A point given before its frame size is known: pixels of the first frame. */
struct InitialPoint {
  guint id;
  gsttaptr::QueryPoint query;
};

/* An edit from the application thread, applied by the streaming thread. */
struct Edit {
  enum Kind { Add, Remove, Clear } kind;
  guint id = 0;
  double x = 0, y = 0;
  bool normalised = false;  // false: pixels of the first frame
};

/* A held buffer (with the geometry and times it arrived with) or a
 * serialized event queued behind held buffers. */
struct Item {
  GstBuffer* buffer = nullptr;
  GstEvent* event = nullptr;
  int64_t session_index = -1;  // frame index in the tracking session
  guint64 frame = 0;           // frame index in the stream
  int width = 0, height = 0;
  GstClockTime running_time = GST_CLOCK_TIME_NONE, stream_time = GST_CLOCK_TIME_NONE;
  bool ready = false;  // has its meta
};

/* Configuration copied from the properties at start. */
struct Config {
  std::string model, device, points, grid_region, query_file, tracks_location;
  int threads = DEFAULT_THREADS;
  guint input_size = DEFAULT_INPUT_SIZE;
  guint grid_size = DEFAULT_GRID_SIZE;
  GstTaptrLatencyMode latency_mode = DEFAULT_LATENCY_MODE;
  bool refine = DEFAULT_REFINE;
};

}  // namespace

/* Everything that is not a property. Streaming-thread state unless marked
 * "object lock". */
struct GstTaptrState {
  std::unique_ptr<taptr::OnlineTracker> tracker;
  std::unique_ptr<taptr::ThreadCountTuner> thread_tuner;  // threads=0 on the CPU
  int model_w = 0, model_h = 0;  // the model input size frames are converted to
  int window = 0, stride = 0;

  GstVideoInfo in_info;
  bool have_info = false;
  GstVideoConverter* converter = nullptr;
  GstVideoInfo rgb_info;
  GstBuffer* rgb_buffer = nullptr;
  // refine=true on frames larger than the model input: each frame also in
  // gray at its own size, for the refinement's second alignment.
  bool refine = false;
  GstVideoConverter* gray_converter = nullptr;
  GstVideoInfo gray_info;
  GstBuffer* gray_buffer = nullptr;
  GstSegment segment;

  std::deque<Item> queue;
  guint64 frame = 0;  // stream index of the next input frame
  bool session = false;
  int64_t session_base = 0;  // stream index of the session's frame 0
  std::map<guint, Point> points;
  std::map<int64_t, guint> id_of_tracker_id;
  std::vector<InitialPoint> initial_points;
  std::vector<guint> grid_ids;
  gsttaptr::Region grid_region;
  bool grid_region_set = false;
  bool initial_resolved = false;
  gsttaptr::TracksCsvWriter csv;

  // Object lock: edits and ids from any thread, the current frame size.
  std::vector<Edit> pending;
  std::set<guint> known_ids;
  guint next_id = 0;
  int cur_w = 0, cur_h = 0;

  // Object lock: latency.
  GstClockTime frame_duration = 0;
  double processing_ema_s = -1;
  GstClockTime processing_reported = 0;
};

struct _GstTaptr {
  GstElement parent;
  GstPad* sinkpad;
  GstPad* srcpad;

  /* Properties, under the object lock. */
  gchar* model;
  gchar* device;
  gint threads;
  guint input_size;
  gchar* points;
  guint grid_size;
  gchar* grid_region;
  gchar* query_file;
  GstTaptrLatencyMode latency_mode;
  gboolean refine;
  gdouble visibility_threshold;
  gchar* tracks_location;
  gboolean post_messages;
  gint window_size, stride, latency_frames; /* read-only, known once started */

  GstTaptrState* state;
};

GType gst_taptr_latency_mode_get_type(void) {
  static gsize type = 0;
  static const GEnumValue values[] = {
      {GST_TAPTR_LATENCY_MODE_FINAL, "Result of the last window containing a frame (official; latency window-size - 1 frames)", "final"},
      {GST_TAPTR_LATENCY_MODE_LOW_LATENCY, "Result of the first window containing a frame (latency stride - 1 frames)", "low-latency"},
      {0, nullptr, nullptr},
  };
  if (g_once_init_enter(&type)) g_once_init_leave(&type, g_enum_register_static("GstTaptrLatencyMode", values));
  return type;
}

#define gst_taptr_parent_class parent_class
G_DEFINE_TYPE(GstTaptr, gst_taptr, GST_TYPE_ELEMENT);
GST_ELEMENT_REGISTER_DEFINE(taptr, "taptr", GST_RANK_NONE, GST_TYPE_TAPTR);

/* ------------------------------------------------------------------------ */
/* Latency */

static GstClockTime own_latency_locked(GstTaptr* self) {
  GstTaptrState& s = *self->state;
  return static_cast<GstClockTime>(self->latency_frames) * s.frame_duration + s.processing_reported;
}

/* The processing time of the pushes that emit frames (they decode a window)
 * is part of the latency: a rolling average with 25 % headroom, re-announced
 * when the average leaves [reported / 2, reported]. */
static void update_processing_estimate(GstTaptr* self, double seconds) {
  GstTaptrState& s = *self->state;
  bool changed = false;
  GST_OBJECT_LOCK(self);
  s.processing_ema_s = s.processing_ema_s < 0 ? seconds : 0.75 * s.processing_ema_s + 0.25 * seconds;
  const auto ema = static_cast<GstClockTime>(s.processing_ema_s * GST_SECOND);
  if (ema > s.processing_reported || ema < s.processing_reported / 2) {
    s.processing_reported = gst_util_uint64_scale_int(ema, 5, 4);
    changed = true;
  }
  GST_OBJECT_UNLOCK(self);
  if (changed) {
    GST_DEBUG_OBJECT(self, "processing latency now %" GST_TIME_FORMAT, GST_TIME_ARGS(s.processing_reported));
    gst_element_post_message(GST_ELEMENT(self), gst_message_new_latency(GST_OBJECT(self)));
  }
}

/* From the caps' frame rate, or (approximate: changes under 10 % are
 * ignored) from buffer durations when the rate is variable. */
static void set_frame_duration(GstTaptr* self, GstClockTime duration, bool approximate) {
  GstTaptrState& s = *self->state;
  GST_OBJECT_LOCK(self);
  const GstClockTime old = s.frame_duration;
  const GstClockTime diff = duration > old ? duration - old : old - duration;
  const bool changed = approximate ? diff > old / 10 : diff != 0;
  if (changed) s.frame_duration = duration;
  GST_OBJECT_UNLOCK(self);
  if (changed) gst_element_post_message(GST_ELEMENT(self), gst_message_new_latency(GST_OBJECT(self)));
}

/* ------------------------------------------------------------------------ */
/* Output */

static GstFlowReturn push_ready(GstTaptr* self) {
  GstTaptrState& s = *self->state;
  while (!s.queue.empty() && (s.queue.front().event || s.queue.front().ready)) {
    Item it = s.queue.front();
    s.queue.pop_front();
    if (it.event) {
      gst_pad_push_event(self->srcpad, it.event);
      continue;
    }
    const GstFlowReturn ret = gst_pad_push(self->srcpad, it.buffer);
    if (ret != GST_FLOW_OK) {
      GST_DEBUG_OBJECT(self, "push returned %s", gst_flow_get_name(ret));
      return ret;
    }
  }
  return GST_FLOW_OK;
}

static void drop_queue(GstTaptrState& s) {
  for (Item& it : s.queue) {
    if (it.buffer) gst_buffer_unref(it.buffer);
    if (it.event) gst_event_unref(it.event);
  }
  s.queue.clear();
}

/* Writable buffer with a fresh points meta (replacing one from upstream). */
static GstTaptrPointsMeta* attach_meta(Item& it) {
  it.buffer = gst_buffer_make_writable(it.buffer);
  while (GstTaptrPointsMeta* old = gst_buffer_get_taptr_points_meta(it.buffer))
    gst_buffer_remove_meta(it.buffer, reinterpret_cast<GstMeta*>(old));
  return gst_buffer_add_taptr_points_meta(it.buffer, it.width, it.height, it.frame);
}

static void post_points_message(GstTaptr* self, const Item& it, const std::vector<GstTaptrPoint>& points) {
  GValue array = G_VALUE_INIT;
  gst_value_array_init(&array, points.size());
  for (const GstTaptrPoint& p : points) {
    GValue v = G_VALUE_INIT;
    g_value_init(&v, GST_TYPE_STRUCTURE);
    GstStructure* ps = gst_structure_new("point", "id", G_TYPE_UINT, p.id, "x", G_TYPE_DOUBLE, (gdouble)p.x, "y",
                                         G_TYPE_DOUBLE, (gdouble)p.y, "visible", G_TYPE_BOOLEAN, p.visible,
                                         "visibility", G_TYPE_DOUBLE, (gdouble)p.visibility, "status", G_TYPE_STRING,
                                         p.status == GST_TAPTR_POINT_STATUS_TRACKING ? "tracking" : "not-started",
                                         nullptr);
    g_value_take_boxed(&v, ps);
    gst_value_array_append_and_take_value(&array, &v);
  }
  GstStructure* st = gst_structure_new(
      "taptr-points", "frame", G_TYPE_UINT64, it.frame, "timestamp", G_TYPE_UINT64, GST_BUFFER_PTS(it.buffer),
      "stream-time", G_TYPE_UINT64, it.stream_time, "running-time", G_TYPE_UINT64, it.running_time, "duration",
      G_TYPE_UINT64, GST_BUFFER_DURATION(it.buffer), "width", G_TYPE_INT, it.width, "height", G_TYPE_INT, it.height,
      nullptr);
  gst_structure_take_value(st, "points", &array);
  gst_element_post_message(GST_ELEMENT(self), gst_message_new_element(GST_OBJECT(self), st));
}

/* Attaches the points of each result to its held buffer, writes the CSV rows
 * and posts the messages. Throws on CSV write errors. */
static void handle_results(GstTaptr* self, const std::vector<taptr::FrameResult>& results) {
  GstTaptrState& s = *self->state;
  if (results.empty()) return;
  GST_OBJECT_LOCK(self);
  const double threshold = self->visibility_threshold;
  const bool post = self->post_messages;
  GST_OBJECT_UNLOCK(self);
  const double mw = s.model_w - 1, mh = s.model_h - 1;
  auto it = s.queue.begin();
  for (const taptr::FrameResult& r : results) {
    while (it != s.queue.end() && (it->event || it->session_index != r.index)) ++it;
    if (it == s.queue.end()) {
      GST_ERROR_OBJECT(self, "no held buffer for tracker frame %" G_GINT64_FORMAT, r.index);
      it = s.queue.begin();
      continue;
    }
    GstTaptrPointsMeta* meta = attach_meta(*it);
    std::vector<GstTaptrPoint> out;
    for (const taptr::PointResult& pr : r.points) {
      auto id = s.id_of_tracker_id.find(pr.id);
      if (id == s.id_of_tracker_id.end()) continue;
      const double xn = pr.x / mw, yn = pr.y / mh;
      GstTaptrPoint p;
      p.id = id->second;
      p.x = static_cast<gfloat>(xn * (it->width - 1));
      p.y = static_cast<gfloat>(yn * (it->height - 1));
      p.visibility = pr.visibility;
      p.visible = pr.visibility > threshold;
      p.status = pr.status == taptr::PointStatus::Tracking ? GST_TAPTR_POINT_STATUS_TRACKING
                                                           : GST_TAPTR_POINT_STATUS_NOT_STARTED;
      gst_taptr_points_meta_add_point(meta, &p);
      out.push_back(p);
      auto point = s.points.find(p.id);
      if (point != s.points.end() && p.status == GST_TAPTR_POINT_STATUS_TRACKING) {
        point->second.has_last = true;
        point->second.last_x = std::clamp(xn, 0.0, 1.0);
        point->second.last_y = std::clamp(yn, 0.0, 1.0);
      }
      if (s.csv.is_open() && p.status == GST_TAPTR_POINT_STATUS_TRACKING) {
        const GstClockTime pts = GST_BUFFER_PTS(it->buffer);
        s.csv.write_row(it->frame, GST_CLOCK_TIME_IS_VALID(pts) ? static_cast<int64_t>(pts) : -1, p.id, p.x, p.y,
                        p.visible, p.visibility);
      }
    }
    it->ready = true;
    if (post) post_points_message(self, *it, out);
  }
  s.csv.flush();
}

/* ------------------------------------------------------------------------ */
/* Tracking sessions: the tracker runs while there are points. */

static double model_x(const GstTaptrState& s, double xn) { return std::clamp(xn, 0.0, 1.0) * (s.model_w - 1); }
static double model_y(const GstTaptrState& s, double yn) { return std::clamp(yn, 0.0, 1.0) * (s.model_h - 1); }

/* Adds a point to the tracker; false (and a warning) if the tracker refuses. */
static bool track_point(GstTaptr* self, Point& p) {
  GstTaptrState& s = *self->state;
  const auto base = static_cast<int64_t>(s.session_base);
  int64_t frame = p.query_frame - base;
  double x = p.qx, y = p.qy;
  if (frame < 0) {  // queried before this session: go on from where it was
    frame = 0;
    if (p.has_last) {
      x = p.last_x;
      y = p.last_y;
    }
  }
  try {
    p.tracker_id = s.tracker->add_point(frame, model_x(s, x), model_y(s, y), s.model_w, s.model_h);
    s.id_of_tracker_id[p.tracker_id] = p.id;
    return true;
  } catch (const std::exception& e) {
    GST_ELEMENT_WARNING(self, STREAM, FAILED, ("Point %u is not tracked: %s", p.id, e.what()), (nullptr));
    return false;
  }
}

static void forget_point(GstTaptr* self, guint id) {
  GST_OBJECT_LOCK(self);
  self->state->known_ids.erase(id);
  GST_OBJECT_UNLOCK(self);
  self->state->points.erase(id);
}

static void start_session(GstTaptr* self) {
  GstTaptrState& s = *self->state;
  s.session = true;
  s.session_base = static_cast<int64_t>(s.frame);
  s.id_of_tracker_id.clear();
  std::vector<guint> refused;
  for (auto& [id, p] : s.points)
    if (!track_point(self, p)) refused.push_back(id);
  for (guint id : refused) forget_point(self, id);
  GST_DEBUG_OBJECT(self, "tracking %zu points from frame %" G_GUINT64_FORMAT, s.points.size(), s.frame);
}

/* Ends the session. drain: decode what the tracker holds (EOS, caps
 * change); otherwise (no points left) the held buffers leave with no points. */
static void end_session(GstTaptr* self, bool drain) {
  GstTaptrState& s = *self->state;
  if (!s.session) return;
  s.session = false;
  std::vector<taptr::FrameResult> results;
  if (drain) {
    const auto t0 = Clock::now();
    results = s.tracker->finish();
    if (!results.empty()) update_processing_estimate(self, std::chrono::duration<double>(Clock::now() - t0).count());
  } else {
    s.tracker->reset();
  }
  try {
    handle_results(self, results);
  } catch (...) {
    s.id_of_tracker_id.clear();
    throw;
  }
  GST_OBJECT_LOCK(self);
  const bool post = self->post_messages;
  GST_OBJECT_UNLOCK(self);
  for (Item& it : s.queue) {
    if (it.buffer && !it.ready) {
      attach_meta(it);
      it.ready = true;
      if (post) post_points_message(self, it, {});
    }
  }
  for (auto& [id, p] : s.points) p.tracker_id = -1;
  s.id_of_tracker_id.clear();
}

/* Decodes and pushes everything held. */
static GstFlowReturn drain(GstTaptr* self) {
  GstTaptrState& s = *self->state;
  GstFlowReturn ret = GST_FLOW_OK;
  try {
    c10::InferenceMode guard;
    end_session(self, true);
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, STREAM, FAILED, ("Tracking failed: %s", e.what()), (nullptr));
    ret = GST_FLOW_ERROR;
    // Nothing may be left behind: the rest leaves without points.
    for (Item& it : s.queue)
      if (it.buffer && !it.ready) it.ready = true;
  }
  const GstFlowReturn pushed = push_ready(self);
  return ret != GST_FLOW_OK ? ret : pushed;
}

/* Points from the properties, once the first frame's size is known. */
static void resolve_initial_points(GstTaptr* self) {
  GstTaptrState& s = *self->state;
  if (s.initial_resolved) return;
  s.initial_resolved = true;
  const int w = GST_VIDEO_INFO_WIDTH(&s.in_info), h = GST_VIDEO_INFO_HEIGHT(&s.in_info);
  auto add = [&](guint id, const gsttaptr::QueryPoint& q) {
    if (q.x > w - 1 || q.y > h - 1) {
      GST_ELEMENT_WARNING(self, RESOURCE, SETTINGS, ("Point %u (%g, %g) is outside the %dx%d frame; ignored", id, q.x, q.y, w, h),
                          ("x must be in [0, %d], y in [0, %d]", w - 1, h - 1));
      forget_point(self, id);
      return;
    }
    Point p;
    p.id = id;
    p.query_frame = q.frame;
    p.qx = q.x / (w - 1);
    p.qy = q.y / (h - 1);
    s.points[id] = p;
  };
  for (const InitialPoint& ip : s.initial_points) add(ip.id, ip.query);
  if (!s.grid_ids.empty()) {
    gsttaptr::Region region{0, 0, static_cast<double>(w), static_cast<double>(h)};
    if (s.grid_region_set && !gsttaptr::clip_region(s.grid_region, w, h, &region)) {
      GST_ELEMENT_WARNING(self, RESOURCE, SETTINGS, ("The grid region is outside the %dx%d frame; no grid", w, h), (nullptr));
      for (guint id : s.grid_ids) forget_point(self, id);
    } else {
      const auto grid = gsttaptr::grid_points(static_cast<int>(std::lround(std::sqrt(s.grid_ids.size()))), region);
      for (size_t i = 0; i < grid.size() && i < s.grid_ids.size(); ++i) add(s.grid_ids[i], grid[i]);
    }
  }
  s.initial_points.clear();
  s.grid_ids.clear();
}

static void apply_edits(GstTaptr* self) {
  GstTaptrState& s = *self->state;
  GST_OBJECT_LOCK(self);
  std::vector<Edit> edits;
  edits.swap(s.pending);
  GST_OBJECT_UNLOCK(self);
  const int w = GST_VIDEO_INFO_WIDTH(&s.in_info), h = GST_VIDEO_INFO_HEIGHT(&s.in_info);
  for (const Edit& e : edits) {
    switch (e.kind) {
      case Edit::Add: {
        Point p;
        p.id = e.id;
        p.query_frame = static_cast<int64_t>(s.frame);
        if (e.normalised) {
          p.qx = e.x;
          p.qy = e.y;
        } else if (e.x > w - 1 || e.y > h - 1) {
          GST_ELEMENT_WARNING(self, RESOURCE, SETTINGS,
                              ("Point %u (%g, %g) is outside the %dx%d frame; ignored", e.id, e.x, e.y, w, h), (nullptr));
          forget_point(self, e.id);
          break;
        } else {
          p.qx = e.x / (w - 1);
          p.qy = e.y / (h - 1);
        }
        auto& stored = s.points[p.id] = p;
        if (s.session && !track_point(self, stored)) forget_point(self, p.id);
        GST_DEBUG_OBJECT(self, "point %u added at frame %" G_GUINT64_FORMAT, e.id, s.frame);
        break;
      }
      case Edit::Remove: {
        auto p = s.points.find(e.id);
        if (p == s.points.end()) break;
        if (s.session && p->second.tracker_id >= 0) {
          s.tracker->remove_point(p->second.tracker_id);
          s.id_of_tracker_id.erase(p->second.tracker_id);
        }
        s.points.erase(p);
        GST_DEBUG_OBJECT(self, "point %u removed", e.id);
        break;
      }
      case Edit::Clear:
        if (s.session) s.tracker->clear_points();
        s.points.clear();
        s.id_of_tracker_id.clear();
        GST_DEBUG_OBJECT(self, "points cleared");
        break;
    }
  }
}

/* A buffer through `converter` into `out_buffer` (described by out_info), as
 * uint8 [height, width, channels]. */
static torch::Tensor convert_with(GstTaptr* self, GstBuffer* buffer, GstVideoConverter* converter,
                                  const GstVideoInfo& out_info, GstBuffer* out_buffer, int64_t channels) {
  GstTaptrState& s = *self->state;
  GstVideoFrame in, out;
  if (!gst_video_frame_map(&in, &s.in_info, buffer, GST_MAP_READ))
    throw std::runtime_error("cannot map a buffer of " + std::to_string(gst_buffer_get_size(buffer)) +
                             " bytes as a " + std::to_string(GST_VIDEO_INFO_WIDTH(&s.in_info)) + "x" +
                             std::to_string(GST_VIDEO_INFO_HEIGHT(&s.in_info)) + " " +
                             GST_VIDEO_INFO_NAME(&s.in_info) + " frame (" + std::to_string(GST_VIDEO_INFO_SIZE(&s.in_info)) +
                             " bytes)");
  GstVideoInfo info = out_info;
  if (!gst_video_frame_map(&out, &info, out_buffer, GST_MAP_WRITE)) {
    gst_video_frame_unmap(&in);
    throw std::runtime_error("cannot map the conversion buffer");
  }
  gst_video_converter_frame(converter, &in, &out);
  auto* data = static_cast<uint8_t*>(GST_VIDEO_FRAME_PLANE_DATA(&out, 0));
  const int64_t stride = GST_VIDEO_FRAME_PLANE_STRIDE(&out, 0);
  const int64_t h = GST_VIDEO_INFO_HEIGHT(&info), w = GST_VIDEO_INFO_WIDTH(&info);
  torch::Tensor t = torch::from_blob(data, {h, w, channels}, {stride, channels, 1}, torch::kUInt8).clone();
  gst_video_frame_unmap(&out);
  gst_video_frame_unmap(&in);
  return t;
}

/* The frame as the tracker wants it: RGB at the model input size. */
static torch::Tensor convert_frame(GstTaptr* self, GstBuffer* buffer) {
  GstTaptrState& s = *self->state;
  return convert_with(self, buffer, s.converter, s.rgb_info, s.rgb_buffer, 3);
}

/* The refinement's detail image: gray at the frame's own size. */
static torch::Tensor convert_gray(GstTaptr* self, GstBuffer* buffer) {
  GstTaptrState& s = *self->state;
  return convert_with(self, buffer, s.gray_converter, s.gray_info, s.gray_buffer, 1).squeeze(2);
}

static void free_gray_conversion(GstTaptrState& s) {
  if (s.gray_converter) gst_video_converter_free(s.gray_converter);
  s.gray_converter = nullptr;
  if (s.gray_buffer) gst_buffer_unref(s.gray_buffer);
  s.gray_buffer = nullptr;
}

static GstFlowReturn process(GstTaptr* self, GstBuffer* buffer) {
  GstTaptrState& s = *self->state;
  resolve_initial_points(self);
  apply_edits(self);

  if (s.points.empty()) {
    if (s.session) end_session(self, false);
    GstFlowReturn ret = push_ready(self);
    if (ret != GST_FLOW_OK) {
      gst_buffer_unref(buffer);
      return ret;
    }
    s.frame++;
    return gst_pad_push(self->srcpad, buffer);
  }
  if (!s.session) start_session(self);

  torch::Tensor rgb, detail;
  try {
    rgb = convert_frame(self, buffer);
    if (s.gray_converter) detail = convert_gray(self, buffer);
  } catch (...) {
    gst_buffer_unref(buffer);
    throw;
  }
  Item it;
  it.buffer = buffer;
  it.frame = s.frame;
  it.session_index = static_cast<int64_t>(s.frame) - s.session_base;
  it.width = GST_VIDEO_INFO_WIDTH(&s.in_info);
  it.height = GST_VIDEO_INFO_HEIGHT(&s.in_info);
  const GstClockTime pts = GST_BUFFER_PTS(buffer);
  if (s.segment.format == GST_FORMAT_TIME && GST_CLOCK_TIME_IS_VALID(pts)) {
    it.running_time = gst_segment_to_running_time(&s.segment, GST_FORMAT_TIME, pts);
    it.stream_time = gst_segment_to_stream_time(&s.segment, GST_FORMAT_TIME, pts);
  }
  s.queue.push_back(it);
  s.frame++;
  if (GST_VIDEO_INFO_FPS_N(&s.in_info) <= 0 && GST_BUFFER_DURATION_IS_VALID(buffer))
    set_frame_duration(self, GST_BUFFER_DURATION(buffer), true);

  if (s.thread_tuner) s.thread_tuner->before_frame();
  const auto t0 = Clock::now();
  const auto results = s.tracker->push(rgb, GST_CLOCK_TIME_IS_VALID(pts) ? static_cast<int64_t>(pts) : -1, detail);
  const double took_s = std::chrono::duration<double>(Clock::now() - t0).count();
  if (s.thread_tuner) {
    const int switches = s.thread_tuner->switches();
    s.thread_tuner->after_frame(took_s);
    const int now = s.thread_tuner->threads();
    if (s.thread_tuner->switches() != switches)
      GST_INFO_OBJECT(self, "threads: %d -> %d, measured faster", now == 1 ? s.thread_tuner->max_threads() : 1, now);
  }
  if (!results.empty()) update_processing_estimate(self, took_s);
  handle_results(self, results);
  return push_ready(self);
}

static GstFlowReturn gst_taptr_chain(GstPad* pad, GstObject* parent, GstBuffer* buffer) {
  GstTaptr* self = GST_TAPTR(parent);
  GstTaptrState& s = *self->state;
  if (!s.have_info || !s.tracker) {
    gst_buffer_unref(buffer);
    GST_ELEMENT_ERROR(self, CORE, NEGOTIATION, ("Received a buffer before the caps"), (nullptr));
    return GST_FLOW_NOT_NEGOTIATED;
  }
  try {
    c10::InferenceMode guard;
    return process(self, buffer);
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, STREAM, FAILED, ("Tracking failed: %s", e.what()), (nullptr));
    // What was already processed still leaves, in order.
    push_ready(self);
    return GST_FLOW_ERROR;
  }
}

/* ------------------------------------------------------------------------ */
/* Events and queries */

/* Serialized events keep their place behind held buffers. */
static gboolean queue_or_push_event(GstTaptr* self, GstEvent* event) {
  GstTaptrState& s = *self->state;
  if (s.queue.empty()) return gst_pad_push_event(self->srcpad, event);
  Item it;
  it.event = event;
  s.queue.push_back(it);
  return TRUE;
}

static gboolean set_caps(GstTaptr* self, GstCaps* caps) {
  GstTaptrState& s = *self->state;
  GstVideoInfo info;
  if (!gst_video_info_from_caps(&info, caps)) {
    GST_ELEMENT_ERROR(self, CORE, NEGOTIATION, ("Invalid video caps"), ("%" GST_PTR_FORMAT, caps));
    return FALSE;
  }
  if (s.have_info && gst_video_info_is_equal(&info, &s.in_info)) return TRUE;
  GstStructure* config = gst_structure_new(
      "GstVideoConverter", GST_VIDEO_CONVERTER_OPT_RESAMPLER_METHOD, GST_TYPE_VIDEO_RESAMPLER_METHOD,
      GST_VIDEO_RESAMPLER_METHOD_LINEAR, GST_VIDEO_CONVERTER_OPT_DITHER_METHOD, GST_TYPE_VIDEO_DITHER_METHOD,
      GST_VIDEO_DITHER_NONE, nullptr);
  // The converter only scales and converts: frame rate and interlacing pass as they are.
  GST_VIDEO_INFO_FPS_N(&s.rgb_info) = GST_VIDEO_INFO_FPS_N(&info);
  GST_VIDEO_INFO_FPS_D(&s.rgb_info) = GST_VIDEO_INFO_FPS_D(&info);
  GST_VIDEO_INFO_INTERLACE_MODE(&s.rgb_info) = GST_VIDEO_INFO_INTERLACE_MODE(&info);
  GstStructure* gray_config = gst_structure_copy(config);
  GstVideoConverter* converter = gst_video_converter_new(&info, &s.rgb_info, config);
  if (!converter) {
    gst_structure_free(gray_config);
    GST_ELEMENT_ERROR(self, CORE, NEGOTIATION, ("Cannot convert %s to RGB", GST_VIDEO_INFO_NAME(&info)),
                      ("%" GST_PTR_FORMAT, caps));
    return FALSE;
  }
  if (s.converter) gst_video_converter_free(s.converter);
  s.converter = converter;
  free_gray_conversion(s);
  if (s.refine && (GST_VIDEO_INFO_WIDTH(&info) > s.model_w || GST_VIDEO_INFO_HEIGHT(&info) > s.model_h)) {
    gst_video_info_set_format(&s.gray_info, GST_VIDEO_FORMAT_GRAY8, GST_VIDEO_INFO_WIDTH(&info),
                              GST_VIDEO_INFO_HEIGHT(&info));
    GST_VIDEO_INFO_FPS_N(&s.gray_info) = GST_VIDEO_INFO_FPS_N(&info);
    GST_VIDEO_INFO_FPS_D(&s.gray_info) = GST_VIDEO_INFO_FPS_D(&info);
    GST_VIDEO_INFO_INTERLACE_MODE(&s.gray_info) = GST_VIDEO_INFO_INTERLACE_MODE(&info);
    s.gray_converter = gst_video_converter_new(&info, &s.gray_info, gray_config);
    gray_config = nullptr;
    if (s.gray_converter)
      s.gray_buffer = gst_buffer_new_allocate(nullptr, GST_VIDEO_INFO_SIZE(&s.gray_info), nullptr);
    else
      GST_WARNING_OBJECT(self, "cannot convert %s to GRAY8: the refinement works at the model input only",
                         GST_VIDEO_INFO_NAME(&info));
  }
  if (gray_config) gst_structure_free(gray_config);
  s.in_info = info;
  s.have_info = true;
  GST_OBJECT_LOCK(self);
  s.cur_w = GST_VIDEO_INFO_WIDTH(&info);
  s.cur_h = GST_VIDEO_INFO_HEIGHT(&info);
  GST_OBJECT_UNLOCK(self);
  if (GST_VIDEO_INFO_FPS_N(&info) > 0)
    set_frame_duration(self, gst_util_uint64_scale_int(GST_SECOND, GST_VIDEO_INFO_FPS_D(&info), GST_VIDEO_INFO_FPS_N(&info)),
                       false);
  GST_DEBUG_OBJECT(self, "caps %" GST_PTR_FORMAT, caps);
  return TRUE;
}

/* After a flush: tracking starts again as at the start of the stream. */
static void reset_stream(GstTaptr* self) {
  GstTaptrState& s = *self->state;
  drop_queue(s);
  if (s.tracker) s.tracker->reset();
  s.session = false;
  s.id_of_tracker_id.clear();
  for (auto& [id, p] : s.points) {
    p.tracker_id = -1;
    p.has_last = false;
  }
  s.frame = 0;
  gst_segment_init(&s.segment, GST_FORMAT_UNDEFINED);
}

static gboolean gst_taptr_sink_event(GstPad* pad, GstObject* parent, GstEvent* event) {
  GstTaptr* self = GST_TAPTR(parent);
  GstTaptrState& s = *self->state;
  GST_LOG_OBJECT(self, "event %" GST_PTR_FORMAT, event);
  switch (GST_EVENT_TYPE(event)) {
    case GST_EVENT_CAPS: {
      GstCaps* caps;
      gst_event_parse_caps(event, &caps);
      GstVideoInfo info;
      if (s.have_info && gst_video_info_from_caps(&info, caps) && !gst_video_info_is_equal(&info, &s.in_info)) {
        GST_DEBUG_OBJECT(self, "caps change: draining %zu held items", s.queue.size());
        drain(self);  // held buffers leave with the caps they came with
      }
      if (!set_caps(self, caps)) {
        gst_event_unref(event);
        return FALSE;
      }
      return queue_or_push_event(self, event);
    }
    case GST_EVENT_EOS:
      drain(self);
      return gst_pad_push_event(self->srcpad, event);
    case GST_EVENT_FLUSH_STOP:
      reset_stream(self);
      return gst_pad_push_event(self->srcpad, event);
    case GST_EVENT_SEGMENT:
      gst_event_copy_segment(event, &s.segment);
      return queue_or_push_event(self, event);
    default:
      if (GST_EVENT_IS_SERIALIZED(event)) return queue_or_push_event(self, event);
      return gst_pad_event_default(pad, parent, event);
  }
}

static gboolean gst_taptr_sink_query(GstPad* pad, GstObject* parent, GstQuery* query) {
  GstTaptr* self = GST_TAPTR(parent);
  GstTaptrState& s = *self->state;
  switch (GST_QUERY_TYPE(query)) {
    case GST_QUERY_ALLOCATION: {
      // Held buffers are not returned to upstream's pool for up to a window:
      // ask for that many more.
      gst_pad_peer_query(self->srcpad, query);
      const guint extra = static_cast<guint>(s.window > 0 ? s.window : 8) + 1;
      const guint n = gst_query_get_n_allocation_pools(query);
      for (guint i = 0; i < n; ++i) {
        GstBufferPool* pool = nullptr;
        guint size, min, max;
        gst_query_parse_nth_allocation_pool(query, i, &pool, &size, &min, &max);
        min += extra;
        if (max != 0 && max < min) max = min;
        gst_query_set_nth_allocation_pool(query, i, pool, size, min, max);
        if (pool) gst_object_unref(pool);
      }
      if (n == 0) {
        GstCaps* caps = nullptr;
        gst_query_parse_allocation(query, &caps, nullptr);
        GstVideoInfo info;
        if (caps && gst_video_info_from_caps(&info, caps))
          gst_query_add_allocation_pool(query, nullptr, GST_VIDEO_INFO_SIZE(&info), extra, 0);
      }
      return TRUE;
    }
    case GST_QUERY_DRAIN:
      // Upstream wants its buffers back (e.g. to reconfigure its pool).
      drain(self);
      return gst_pad_query_default(pad, parent, query);
    default:
      return gst_pad_query_default(pad, parent, query);
  }
}

static gboolean gst_taptr_src_query(GstPad* pad, GstObject* parent, GstQuery* query) {
  GstTaptr* self = GST_TAPTR(parent);
  if (GST_QUERY_TYPE(query) == GST_QUERY_LATENCY) {
    if (!gst_pad_peer_query(self->sinkpad, query)) return FALSE;
    gboolean live;
    GstClockTime min, max;
    gst_query_parse_latency(query, &live, &min, &max);
    GST_OBJECT_LOCK(self);
    const GstClockTime own = own_latency_locked(self);
    GST_OBJECT_UNLOCK(self);
    min += own;
    if (GST_CLOCK_TIME_IS_VALID(max)) max += own;
    GST_DEBUG_OBJECT(self, "latency: own %" GST_TIME_FORMAT ", total min %" GST_TIME_FORMAT " max %" GST_TIME_FORMAT,
                     GST_TIME_ARGS(own), GST_TIME_ARGS(min), GST_TIME_ARGS(max));
    gst_query_set_latency(query, live, min, max);
    return TRUE;
  }
  return gst_pad_query_default(pad, parent, query);
}

/* ------------------------------------------------------------------------ */
/* Start and stop */

static bool start(GstTaptr* self) {
  GstTaptrState& s = *self->state;
  Config c;
  GST_OBJECT_LOCK(self);
  c.model = self->model;
  c.device = self->device;
  c.threads = self->threads;
  c.input_size = self->input_size;
  c.points = self->points ? self->points : "";
  c.grid_size = self->grid_size;
  c.grid_region = self->grid_region ? self->grid_region : "";
  c.query_file = self->query_file ? self->query_file : "";
  c.latency_mode = self->latency_mode;
  c.refine = self->refine;
  c.tracks_location = self->tracks_location ? self->tracks_location : "";
  GST_OBJECT_UNLOCK(self);

  taptr::OnlineOptions options;
  if (c.input_size > 0) options.input_height = options.input_width = c.input_size;
  options.mode = c.latency_mode == GST_TAPTR_LATENCY_MODE_LOW_LATENCY ? taptr::EmitMode::LowLatency : taptr::EmitMode::Final;
  options.subpixel_refinement = c.refine;
  s.refine = c.refine;
  try {
    const std::string device = c.device == "auto" ? (torch::cuda::is_available() ? "cuda" : "cpu") : c.device;
    options.device = taptr::parse_device(device);
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, RESOURCE, SETTINGS, ("Cannot use device \"%s\": %s", c.device.c_str(), e.what()), (nullptr));
    return false;
  }
  // Before the first tensor work in the process (see taptr/cpu_kernels.h).
  taptr::prefer_avx512_kernels();
  taptr::set_cpu_threads(c.threads);
  try {
    auto t0 = Clock::now();
    s.tracker = std::make_unique<taptr::OnlineTracker>(taptr::load_model_spec(c.model), options);
    GST_INFO_OBJECT(self, "model \"%s\" loaded in %.2f s", c.model.c_str(),
                    std::chrono::duration<double>(Clock::now() - t0).count());
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, RESOURCE, OPEN_READ, ("Cannot load the model \"%s\": %s", c.model.c_str(), e.what()),
                      (nullptr));
    return false;
  }
  const taptr::ModelConfig& mc = s.tracker->config();
  s.thread_tuner.reset();
  if (c.threads == 0 && options.device.is_cpu())
    s.thread_tuner = std::make_unique<taptr::ThreadCountTuner>(0, mc.sliding_window_stride);
  s.model_w = c.input_size > 0 ? static_cast<int>(c.input_size) : mc.input_width;
  s.model_h = c.input_size > 0 ? static_cast<int>(c.input_size) : mc.input_height;
  s.window = mc.sliding_window_size;
  s.stride = mc.sliding_window_stride;
  gst_video_info_set_format(&s.rgb_info, GST_VIDEO_FORMAT_RGB, s.model_w, s.model_h);
  s.rgb_buffer = gst_buffer_new_allocate(nullptr, GST_VIDEO_INFO_SIZE(&s.rgb_info), nullptr);

  // Points from the properties; the grid is laid out on the first frame.
  std::vector<gsttaptr::QueryPoint> listed, from_file;
  try {
    listed = gsttaptr::parse_points(c.points);
    s.grid_region_set = gsttaptr::parse_region(c.grid_region, &s.grid_region);
    if (!c.query_file.empty()) from_file = gsttaptr::read_query_file(c.query_file);
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, RESOURCE, SETTINGS, ("Bad point selection: %s", e.what()), (nullptr));
    s.tracker.reset();
    return false;
  }
  if (!c.tracks_location.empty()) {
    try {
      s.csv.open(c.tracks_location);
    } catch (const std::exception& e) {
      GST_ELEMENT_ERROR(self, RESOURCE, OPEN_WRITE, ("%s", e.what()), (nullptr));
      s.tracker.reset();
      return false;
    }
  }
  GST_OBJECT_LOCK(self);
  for (const auto& q : listed) {
    s.initial_points.push_back({s.next_id, q});
    s.known_ids.insert(s.next_id++);
  }
  for (guint i = 0; i < c.grid_size * c.grid_size; ++i) {
    s.grid_ids.push_back(s.next_id);
    s.known_ids.insert(s.next_id++);
  }
  for (const auto& q : from_file) {
    s.initial_points.push_back({s.next_id, q});
    s.known_ids.insert(s.next_id++);
  }
  self->window_size = s.window;
  self->stride = s.stride;
  self->latency_frames = static_cast<gint>(s.tracker->latency_frames());
  GST_OBJECT_UNLOCK(self);
  s.initial_resolved = false;
  s.frame = 0;
  s.session = false;
  gst_segment_init(&s.segment, GST_FORMAT_UNDEFINED);
  GST_INFO_OBJECT(self, "window %d, stride %d, latency %d frames, input %dx%d, %zu listed points, %u grid points, %zu from file",
                  s.window, s.stride, self->latency_frames, s.model_w, s.model_h, listed.size(),
                  c.grid_size * c.grid_size, from_file.size());
  return true;
}

static void stop(GstTaptr* self) {
  GstTaptrState& s = *self->state;
  drop_queue(s);
  s.tracker.reset();
  s.thread_tuner.reset();
  if (s.converter) gst_video_converter_free(s.converter);
  s.converter = nullptr;
  if (s.rgb_buffer) gst_buffer_unref(s.rgb_buffer);
  s.rgb_buffer = nullptr;
  free_gray_conversion(s);
  s.have_info = false;
  s.session = false;
  s.points.clear();
  s.id_of_tracker_id.clear();
  s.initial_points.clear();
  s.grid_ids.clear();
  try {
    s.csv.close();
  } catch (const std::exception& e) {
    GST_ELEMENT_WARNING(self, RESOURCE, WRITE, ("%s", e.what()), (nullptr));
  }
  GST_OBJECT_LOCK(self);
  s.pending.clear();
  s.known_ids.clear();
  s.next_id = 0;
  s.cur_w = s.cur_h = 0;
  s.frame_duration = 0;
  s.processing_ema_s = -1;
  s.processing_reported = 0;
  GST_OBJECT_UNLOCK(self);
}

static GstStateChangeReturn gst_taptr_change_state(GstElement* element, GstStateChange transition) {
  GstTaptr* self = GST_TAPTR(element);
  if (transition == GST_STATE_CHANGE_READY_TO_PAUSED && !start(self)) {
    stop(self);
    return GST_STATE_CHANGE_FAILURE;
  }
  const GstStateChangeReturn ret = GST_ELEMENT_CLASS(parent_class)->change_state(element, transition);
  if (transition == GST_STATE_CHANGE_PAUSED_TO_READY) stop(self);
  return ret;
}

/* ------------------------------------------------------------------------ */
/* Action signals */

static gint gst_taptr_add_point(GstTaptr* self, gdouble x, gdouble y) {
  GstTaptrState& s = *self->state;
  if (!std::isfinite(x) || !std::isfinite(y) || x < 0 || y < 0) {
    GST_WARNING_OBJECT(self, "add-point: (%g, %g) is not a position in the frame", x, y);
    return -1;
  }
  GST_OBJECT_LOCK(self);
  const int w = s.cur_w, h = s.cur_h;
  if (w > 0 && (x > w - 1 || y > h - 1)) {
    GST_OBJECT_UNLOCK(self);
    GST_WARNING_OBJECT(self, "add-point: (%g, %g) is outside the %dx%d frame", x, y, w, h);
    return -1;
  }
  if (s.next_id > static_cast<guint>(G_MAXINT)) {
    GST_OBJECT_UNLOCK(self);
    GST_WARNING_OBJECT(self, "add-point: no ids left");
    return -1;
  }
  Edit e{Edit::Add};
  e.id = s.next_id++;
  e.normalised = w > 0;
  e.x = w > 0 ? x / (w - 1) : x;
  e.y = w > 0 ? y / (h - 1) : y;
  s.pending.push_back(e);
  s.known_ids.insert(e.id);
  GST_OBJECT_UNLOCK(self);
  GST_DEBUG_OBJECT(self, "add-point (%g, %g) -> %u", x, y, e.id);
  return static_cast<gint>(e.id);
}

static gboolean gst_taptr_remove_point(GstTaptr* self, guint id) {
  GstTaptrState& s = *self->state;
  GST_OBJECT_LOCK(self);
  const bool known = s.known_ids.erase(id) > 0;
  if (known) {
    Edit e{Edit::Remove};
    e.id = id;
    s.pending.push_back(e);
  }
  GST_OBJECT_UNLOCK(self);
  if (!known) GST_WARNING_OBJECT(self, "remove-point: no point with id %u", id);
  return known;
}

static void gst_taptr_clear_points(GstTaptr* self) {
  GstTaptrState& s = *self->state;
  GST_OBJECT_LOCK(self);
  s.known_ids.clear();
  // Points from the properties not laid out yet go too.
  s.pending.push_back(Edit{Edit::Clear});
  GST_OBJECT_UNLOCK(self);
}

/* ------------------------------------------------------------------------ */
/* Properties */

static bool valid_device(const char* d) {
  if (!d) return false;
  const std::string s = d;
  if (s == "cpu" || s == "cuda" || s == "auto") return true;
  return s.rfind("cuda:", 0) == 0 && s.size() > 5 && s.find_first_not_of("0123456789", 5) == std::string::npos;
}

/* Configuration read at start: changes while running apply at the next start. */
static void note_if_running(GstTaptr* self, const char* name) {
  if (GST_STATE(self) > GST_STATE_READY)
    GST_INFO_OBJECT(self, "%s changed while running: it applies at the next start (READY to PAUSED)", name);
}

static void replace_string(gchar** field, const gchar* value) {
  g_free(*field);
  *field = g_strdup(value);
}

static void gst_taptr_set_property(GObject* object, guint prop_id, const GValue* value, GParamSpec* pspec) {
  GstTaptr* self = GST_TAPTR(object);
  GST_OBJECT_LOCK(self);
  switch (prop_id) {
    case PROP_MODEL: {
      const gchar* v = g_value_get_string(value);
      if (!v || !*v) {
        g_warning("taptr: model must be a file or \"default\"; keeping \"%s\"", self->model);
        break;
      }
      replace_string(&self->model, v);
      note_if_running(self, "model");
      break;
    }
    case PROP_DEVICE: {
      const gchar* v = g_value_get_string(value);
      if (!valid_device(v)) {
        g_warning("taptr: device \"%s\" is not cpu, cuda, cuda:N or auto; keeping \"%s\"", v ? v : "(null)", self->device);
        break;
      }
      replace_string(&self->device, v);
      note_if_running(self, "device");
      break;
    }
    case PROP_THREADS:
      self->threads = g_value_get_int(value);
      note_if_running(self, "threads");
      break;
    case PROP_INPUT_SIZE: {
      const guint v = g_value_get_uint(value);
      if (v != 0 && v < 32) {
        g_warning("taptr: input-size %u is below 32 (0 = the model's own); keeping %u", v, self->input_size);
        break;
      }
      self->input_size = v;
      note_if_running(self, "input-size");
      break;
    }
    case PROP_POINTS: {
      const gchar* v = g_value_get_string(value);
      try {
        gsttaptr::parse_points(v ? v : "");
        replace_string(&self->points, v);
        note_if_running(self, "points");
      } catch (const std::exception& e) {
        g_warning("taptr: points: %s; keeping \"%s\"", e.what(), self->points ? self->points : "");
      }
      break;
    }
    case PROP_GRID_SIZE:
      self->grid_size = g_value_get_uint(value);
      note_if_running(self, "grid-size");
      break;
    case PROP_GRID_REGION: {
      const gchar* v = g_value_get_string(value);
      gsttaptr::Region r;
      try {
        gsttaptr::parse_region(v ? v : "", &r);
        replace_string(&self->grid_region, v);
        note_if_running(self, "grid-region");
      } catch (const std::exception& e) {
        g_warning("taptr: grid-region: %s; keeping \"%s\"", e.what(), self->grid_region ? self->grid_region : "");
      }
      break;
    }
    case PROP_QUERY_FILE:
      replace_string(&self->query_file, g_value_get_string(value));
      note_if_running(self, "query-file");
      break;
    case PROP_LATENCY_MODE:
      self->latency_mode = static_cast<GstTaptrLatencyMode>(g_value_get_enum(value));
      note_if_running(self, "latency-mode");
      break;
    case PROP_REFINE:
      self->refine = g_value_get_boolean(value);
      note_if_running(self, "refine");
      break;
    case PROP_VISIBILITY_THRESHOLD:
      self->visibility_threshold = g_value_get_double(value);
      break;
    case PROP_TRACKS_LOCATION:
      replace_string(&self->tracks_location, g_value_get_string(value));
      note_if_running(self, "tracks-location");
      break;
    case PROP_POST_MESSAGES:
      self->post_messages = g_value_get_boolean(value);
      break;
    default:
      G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
      break;
  }
  GST_OBJECT_UNLOCK(self);
}

static void gst_taptr_get_property(GObject* object, guint prop_id, GValue* value, GParamSpec* pspec) {
  GstTaptr* self = GST_TAPTR(object);
  GST_OBJECT_LOCK(self);
  switch (prop_id) {
    case PROP_MODEL: g_value_set_string(value, self->model); break;
    case PROP_DEVICE: g_value_set_string(value, self->device); break;
    case PROP_THREADS: g_value_set_int(value, self->threads); break;
    case PROP_INPUT_SIZE: g_value_set_uint(value, self->input_size); break;
    case PROP_POINTS: g_value_set_string(value, self->points); break;
    case PROP_GRID_SIZE: g_value_set_uint(value, self->grid_size); break;
    case PROP_GRID_REGION: g_value_set_string(value, self->grid_region); break;
    case PROP_QUERY_FILE: g_value_set_string(value, self->query_file); break;
    case PROP_LATENCY_MODE: g_value_set_enum(value, self->latency_mode); break;
    case PROP_REFINE: g_value_set_boolean(value, self->refine); break;
    case PROP_VISIBILITY_THRESHOLD: g_value_set_double(value, self->visibility_threshold); break;
    case PROP_TRACKS_LOCATION: g_value_set_string(value, self->tracks_location); break;
    case PROP_POST_MESSAGES: g_value_set_boolean(value, self->post_messages); break;
    case PROP_WINDOW_SIZE: g_value_set_int(value, self->window_size); break;
    case PROP_STRIDE: g_value_set_int(value, self->stride); break;
    case PROP_LATENCY_FRAMES: g_value_set_int(value, self->latency_frames); break;
    default: G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec); break;
  }
  GST_OBJECT_UNLOCK(self);
}

/* ------------------------------------------------------------------------ */
/* GObject */

static void gst_taptr_finalize(GObject* object) {
  GstTaptr* self = GST_TAPTR(object);
  stop(self);
  delete self->state;
  g_free(self->model);
  g_free(self->device);
  g_free(self->points);
  g_free(self->grid_region);
  g_free(self->query_file);
  g_free(self->tracks_location);
  G_OBJECT_CLASS(parent_class)->finalize(object);
}

static void gst_taptr_init(GstTaptr* self) {
  self->state = new GstTaptrState();
  gst_video_info_init(&self->state->in_info);
  gst_video_info_init(&self->state->rgb_info);
  gst_video_info_init(&self->state->gray_info);
  gst_segment_init(&self->state->segment, GST_FORMAT_UNDEFINED);

  self->sinkpad = gst_pad_new_from_static_template(&sink_template, "sink");
  gst_pad_set_chain_function(self->sinkpad, GST_DEBUG_FUNCPTR(gst_taptr_chain));
  gst_pad_set_event_function(self->sinkpad, GST_DEBUG_FUNCPTR(gst_taptr_sink_event));
  gst_pad_set_query_function(self->sinkpad, GST_DEBUG_FUNCPTR(gst_taptr_sink_query));
  GST_PAD_SET_PROXY_CAPS(self->sinkpad);
  gst_element_add_pad(GST_ELEMENT(self), self->sinkpad);

  self->srcpad = gst_pad_new_from_static_template(&src_template, "src");
  gst_pad_set_query_function(self->srcpad, GST_DEBUG_FUNCPTR(gst_taptr_src_query));
  GST_PAD_SET_PROXY_CAPS(self->srcpad);
  gst_element_add_pad(GST_ELEMENT(self), self->srcpad);

  self->model = g_strdup(DEFAULT_MODEL);
  self->device = g_strdup(DEFAULT_DEVICE);
  self->threads = DEFAULT_THREADS;
  self->input_size = DEFAULT_INPUT_SIZE;
  self->points = nullptr;
  self->grid_size = DEFAULT_GRID_SIZE;
  self->grid_region = nullptr;
  self->query_file = nullptr;
  self->latency_mode = DEFAULT_LATENCY_MODE;
  self->refine = DEFAULT_REFINE;
  self->visibility_threshold = DEFAULT_VISIBILITY_THRESHOLD;
  self->tracks_location = nullptr;
  self->post_messages = DEFAULT_POST_MESSAGES;
  self->window_size = self->stride = self->latency_frames = 0;
}

static void gst_taptr_class_init(GstTaptrClass* klass) {
  GObjectClass* gobject_class = G_OBJECT_CLASS(klass);
  GstElementClass* element_class = GST_ELEMENT_CLASS(klass);

  GST_DEBUG_CATEGORY_INIT(gst_taptr_debug, "taptr", 0, "TAPTR point tracker");

  gobject_class->set_property = gst_taptr_set_property;
  gobject_class->get_property = gst_taptr_get_property;
  gobject_class->finalize = gst_taptr_finalize;

  const auto conf = static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS | GST_PARAM_MUTABLE_READY);
  const auto live = static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS | GST_PARAM_MUTABLE_PLAYING);
  const auto ro = static_cast<GParamFlags>(G_PARAM_READABLE | G_PARAM_STATIC_STRINGS);

  /**
   * GstTaptr:model:
   *
   * The TAPTR model: a model file (.safetensors, see docs/model-format.md),
   * "default" for the model shipped with gst-taptr, or a config name
   * (tiny-r18, full) for random weights (tests, benchmarks). Loaded at
   * READY→PAUSED; a model that cannot be loaded is an element error.
   */
  g_object_class_install_property(
      gobject_class, PROP_MODEL,
      g_param_spec_string("model", "Model",
                          "TAPTR model: a .safetensors model file, \"default\" (the model installed with gst-taptr; "
                          "$TAPTR_DEFAULT_MODEL overrides its path), or a config name (tiny-r18, full) for random "
                          "weights. Loaded when the element starts (READY to PAUSED)",
                          DEFAULT_MODEL, conf));
  /**
   * GstTaptr:device:
   *
   * Where inference runs: "cpu", "cuda" (the first CUDA device), "cuda:N",
   * or "auto" (CUDA when this LibTorch has it and a device is present, else
   * the CPU). Asking for CUDA without CUDA is an element error at start.
   */
  g_object_class_install_property(
      gobject_class, PROP_DEVICE,
      g_param_spec_string("device", "Device",
                          "Inference device: cpu, cuda, cuda:N (CUDA device N), or auto (CUDA if available, else cpu)",
                          DEFAULT_DEVICE, conf));
  /**
   * GstTaptr:threads:
   *
   * CPU threads of LibTorch, a process-wide setting applied at start. The
   * default 0 chooses while streaming: all cores, or one core whenever a
   * short trial every 64 strides measures one faster (as it is while
   * another process keeps a core busy). Switches are logged at INFO level.
   */
  g_object_class_install_property(
      gobject_class, PROP_THREADS,
      g_param_spec_int("threads", "Threads",
                       "CPU threads for inference; 0 = automatic: all cores, or one while that measures faster "
                       "(process-wide LibTorch setting, applied at start)",
                       0, 1024, DEFAULT_THREADS, conf));
  /**
   * GstTaptr:input-size:
   *
   * Frames are scaled to input-size × input-size pixels for the model; 0
   * uses the size the model file declares (512 for the official model).
   * Smaller is faster and coarser. Points are always reported in pixels of
   * each frame.
   */
  g_object_class_install_property(
      gobject_class, PROP_INPUT_SIZE,
      g_param_spec_uint("input-size", "Input size",
                        "Model input resolution in pixels (frames are scaled to input-size x input-size); 0 = the "
                        "model's own (512 for the official model); 32 to 4096 otherwise. Smaller is faster and coarser",
                        0, 4096, DEFAULT_INPUT_SIZE, conf));
  /**
   * GstTaptr:points:
   *
   * Points to track: "x,y;x,y;..." in pixels of the first frame (pixel
   * centres at integer coordinates), queried on frame 0, or "t:x,y" to
   * query a point on frame t (frames counted from 0 since the start or the
   * last flush). A point outside the first frame is ignored with a warning.
   * Ids: listed points first (0, 1, ...), then the grid, then the query file.
   */
  g_object_class_install_property(
      gobject_class, PROP_POINTS,
      g_param_spec_string("points", "Points",
                          "Points to track, \"x,y;x,y;...\" in pixels of the first frame (queried on frame 0), or "
                          "\"t:x,y;...\" to query a point on frame t. Empty = none",
                          nullptr, conf));
  /**
   * GstTaptr:grid-size:
   *
   * Tracks an N×N grid of points (cell centres) over the first frame, or
   * over #GstTaptr:grid-region.
   */
  g_object_class_install_property(
      gobject_class, PROP_GRID_SIZE,
      g_param_spec_uint("grid-size", "Grid size",
                        "Track an N x N grid of points over the first frame (or grid-region), queried on frame 0; "
                        "0 = no grid",
                        0, MAX_GRID_SIZE, DEFAULT_GRID_SIZE, conf));
  /**
   * GstTaptr:grid-region:
   *
   * "x,y,w,h": the rectangle (pixels of the first frame) the grid covers;
   * clipped to the frame. Empty: the whole frame.
   */
  g_object_class_install_property(
      gobject_class, PROP_GRID_REGION,
      g_param_spec_string("grid-region", "Grid region",
                          "Rectangle the grid covers, \"x,y,w,h\" in pixels of the first frame (left, top, width, "
                          "height); empty = the whole frame",
                          nullptr, conf));
  /**
   * GstTaptr:query-file:
   *
   * A CSV file of "t,x,y" rows (frame, pixels of the first frame), read at
   * start; an optional header line and '#' comment lines are skipped.
   */
  g_object_class_install_property(
      gobject_class, PROP_QUERY_FILE,
      g_param_spec_string("query-file", "Query file",
                          "CSV file of points to track, one \"t,x,y\" row each (frame, pixels of the first frame); "
                          "read at start",
                          nullptr, conf));
  /**
   * GstTaptr:latency-mode:
   *
   * Which window's result a frame leaves with; sets #GstTaptr:latency-frames.
   */
  g_object_class_install_property(
      gobject_class, PROP_LATENCY_MODE,
      g_param_spec_enum("latency-mode", "Latency mode",
                        "final: frames leave with their final (official) result, window-size - 1 frames late; "
                        "low-latency: with the first window's result, stride - 1 frames late",
                        GST_TYPE_TAPTR_LATENCY_MODE, DEFAULT_LATENCY_MODE, conf));
  /**
   * GstTaptr:refine:
   *
   * Sub-pixel refinement of the model's positions: a Lucas-Kanade alignment
   * of an 11×11 patch at the model's input size, then, for frames larger
   * than the input, again at the frame's own size; started at the model's
   * position and kept only where it ends within 5 pixels of it (of the model
   * input) and matches its template (docs/online-tracker.md). The model
   * keeps tracks through occlusion and fast motion; the alignment adds
   * precision. On by default, because it is measurably more accurate: on
   * the independent evaluation set the shipped model scores AJ 46.2 refined
   * against 41.2 plain (48 frames) and 38.3 against 33.9 (240 frames), and
   * on real footage (a still camera) the background points' median spread
   * is 0.14 px refined against 1.35 px plain (docs/online-tracker.md). The
   * refinement is an addition to TAPTR: refine=false gives the plain TAPTR
   * output, the model's own positions as the official code computes them.
   * Visibilities are the model's either way.
   */
  g_object_class_install_property(
      gobject_class, PROP_REFINE,
      g_param_spec_boolean("refine", "Sub-pixel refinement",
                           "Refine each visible point's position by aligning a small patch (Lucas-Kanade) from "
                           "the model's position; kept where trustworthy. On by default; off: the plain TAPTR output "
                           "(the model's own positions, as the official code computes them)",
                           DEFAULT_REFINE, conf));
  /**
   * GstTaptr:visibility-threshold:
   *
   * A point is marked visible when its visibility probability is above this.
   * May be changed while playing (applies to frames output after).
   */
  g_object_class_install_property(
      gobject_class, PROP_VISIBILITY_THRESHOLD,
      g_param_spec_double("visibility-threshold", "Visibility threshold",
                          "A point is visible when its visibility probability is above this (0 to 1)", 0.0, 1.0,
                          DEFAULT_VISIBILITY_THRESHOLD, live));
  /**
   * GstTaptr:tracks-location:
   *
   * CSV file the tracks are written to as frames are output, with the header
   * "frame,pts_ns,id,x,y,visible,visibility": one row per point and frame
   * from the point's query frame on (x, y in pixels of that frame; pts_ns -1
   * when the buffer has no timestamp). Flushed after every decoded window.
   */
  g_object_class_install_property(
      gobject_class, PROP_TRACKS_LOCATION,
      g_param_spec_string("tracks-location", "Tracks location",
                          "Write the tracks to this CSV file (frame,pts_ns,id,x,y,visible,visibility), flushed after "
                          "every window; empty = none",
                          nullptr, conf));
  /**
   * GstTaptr:post-messages:
   *
   * Posts a "taptr-points" element message for every output frame that has
   * metadata (see docs/taptr-element.md for its fields).
   */
  g_object_class_install_property(
      gobject_class, PROP_POST_MESSAGES,
      g_param_spec_boolean("post-messages", "Post messages",
                           "Post a \"taptr-points\" element message per output frame: fields frame (guint64), "
                           "timestamp, stream-time, running-time, duration (guint64 ns), width, height (gint), points "
                           "(array of \"point\" structures: id (guint), x, y (gdouble, pixels), visible (gboolean), "
                           "visibility (gdouble), status (\"tracking\" or \"not-started\"))",
                           DEFAULT_POST_MESSAGES, live));
  g_object_class_install_property(
      gobject_class, PROP_WINDOW_SIZE,
      g_param_spec_int("window-size", "Window size", "Frames per sliding window, from the model (0 until started)", 0,
                       G_MAXINT, 0, ro));
  g_object_class_install_property(
      gobject_class, PROP_STRIDE,
      g_param_spec_int("stride", "Stride", "Frames between sliding windows, from the model (0 until started)", 0,
                       G_MAXINT, 0, ro));
  g_object_class_install_property(
      gobject_class, PROP_LATENCY_FRAMES,
      g_param_spec_int("latency-frames", "Latency frames",
                       "Frames a frame is held for, at most, in the latency mode (0 until started)", 0, G_MAXINT, 0,
                       ro));

  /**
   * GstTaptr::add-point:
   * @taptr: the element
   * @x: horizontal position, pixels of the current frame size
   * @y: vertical position, pixels of the current frame size
   *
   * Adds a point, queried on the next frame the element receives. It is
   * applied before the next window is decoded and is in the metadata of the
   * frames output after that (status not-started before its query frame).
   *
   * Returns: the point's id, or -1 if the position is not in the frame.
   */
  gst_taptr_signals[SIGNAL_ADD_POINT] = g_signal_new_class_handler(
      "add-point", G_TYPE_FROM_CLASS(klass), static_cast<GSignalFlags>(G_SIGNAL_RUN_LAST | G_SIGNAL_ACTION),
      G_CALLBACK(gst_taptr_add_point), nullptr, nullptr, nullptr, G_TYPE_INT, 2, G_TYPE_DOUBLE, G_TYPE_DOUBLE);
  /**
   * GstTaptr::remove-point:
   * @taptr: the element
   * @id: id of the point
   *
   * Removes a point; applied before the next window is decoded: the point is
   * in no frame output after that.
   *
   * Returns: %FALSE if there is no point with that id.
   */
  gst_taptr_signals[SIGNAL_REMOVE_POINT] = g_signal_new_class_handler(
      "remove-point", G_TYPE_FROM_CLASS(klass), static_cast<GSignalFlags>(G_SIGNAL_RUN_LAST | G_SIGNAL_ACTION),
      G_CALLBACK(gst_taptr_remove_point), nullptr, nullptr, nullptr, G_TYPE_BOOLEAN, 1, G_TYPE_UINT);
  /**
   * GstTaptr::clear-points:
   * @taptr: the element
   *
   * Removes every point (those of the properties too); the element then
   * passes buffers through untouched until a point is added.
   */
  gst_taptr_signals[SIGNAL_CLEAR_POINTS] = g_signal_new_class_handler(
      "clear-points", G_TYPE_FROM_CLASS(klass), static_cast<GSignalFlags>(G_SIGNAL_RUN_LAST | G_SIGNAL_ACTION),
      G_CALLBACK(gst_taptr_clear_points), nullptr, nullptr, nullptr, G_TYPE_NONE, 0);

  element_class->change_state = GST_DEBUG_FUNCPTR(gst_taptr_change_state);
  gst_element_class_add_static_pad_template(element_class, &sink_template);
  gst_element_class_add_static_pad_template(element_class, &src_template);
  gst_element_class_set_static_metadata(
      element_class, "TAPTR point tracker", "Filter/Analyzer/Video",
      "Tracks points through video with TAPTR; each buffer leaves unmodified, in order, with its frame's points as "
      "GstTaptrPointsMeta. Actions: add-point (x, y in pixels of the current frame size; returns the id, -1 if "
      "refused), remove-point (id), clear-points; applied before the next window is decoded",
      "gst-taptr developers");
  gst_element_class_add_static_metadata(element_class, GST_ELEMENT_METADATA_DOC_URI,
                                        "https://github.com/gst-taptr/gst-taptr/blob/main/docs/taptr-element.md");
  gst_type_mark_as_plugin_api(GST_TYPE_TAPTR_LATENCY_MODE, static_cast<GstPluginAPIFlags>(0));
}
