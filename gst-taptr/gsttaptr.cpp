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
 * time). A cut in the stream — EOS, a buffer marked DISCONT, a SEGMENT
 * without a flush, STREAM_START, or caps with another frame size — decodes
 * the partial window and pushes every held buffer first; tracking then goes
 * on with the same points from their last positions (other caps changes
 * cut nothing). A flush drops the held buffers, interrupts a window decode
 * in progress, and restarts tracking from the points' queries. Without
 * points the element is a pure passthrough (no inference, nothing held, no
 * meta). The element computes what the library's online tracker computes
 * on the same frames and queries (`taptr-track --live`).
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

#include <chrono>
#include <memory>
#include <new>
#include <optional>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "frame_converter.h"
#include "gsttaptrmeta.h"
#include "point_selection.h"
#include "taptr/io/model_file.h"
#include "taptr/runtime/error.h"
#include "taptr/tracking/offline_tracker.h"
#include "taptr/tracking/online_tracker.h"
#include "track_output.h"
#include "tracking_session.h"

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
#define DEFAULT_SUPPORT_POINTS 256
#define DEFAULT_LATE_QUERY_MOTION TRUE
#define DEFAULT_REACQUISITION TRUE
#define DEFAULT_CORRECTION_FEEDBACK TRUE
#define DEFAULT_VISIBILITY_CHECK TRUE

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
  PROP_SUPPORT_POINTS,
  PROP_LATE_QUERY_MOTION,
  PROP_REACQUISITION,
  PROP_CORRECTION_FEEDBACK,
  PROP_VISIBILITY_CHECK,
  PROP_VISIBILITY_THRESHOLD,
  PROP_TRACKS_LOCATION,
  PROP_POST_MESSAGES,
  PROP_WINDOW_SIZE,
  PROP_STRIDE,
  PROP_LATENCY_FRAMES,
};

enum { SIGNAL_ADD_POINT, SIGNAL_REMOVE_POINT, SIGNAL_CLEAR_POINTS, SIGNAL_TEST_HOOK, LAST_SIGNAL };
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

/* A held buffer with the times it arrived with (for the messages). */
struct HeldBuffer {
  GstBuffer* buffer;
  GstClockTime running_time, stream_time;
};

/* Configuration copied from the properties at start. */
struct Config {
  std::string model, device, points, grid_region, query_file, tracks_location;
  int threads = DEFAULT_THREADS;
  guint input_size = DEFAULT_INPUT_SIZE;
  guint grid_size = DEFAULT_GRID_SIZE;
  GstTaptrLatencyMode latency_mode = DEFAULT_LATENCY_MODE;
  bool refine = DEFAULT_REFINE;
  guint support_points = DEFAULT_SUPPORT_POINTS;
  bool late_query_motion = DEFAULT_LATE_QUERY_MOTION;
  bool reacquisition = DEFAULT_REACQUISITION;
  bool correction_feedback = DEFAULT_CORRECTION_FEEDBACK;
  bool visibility_check = DEFAULT_VISIBILITY_CHECK;
};

}  // namespace

/* Everything that is not a property. Streaming-thread state unless marked
 * "object lock". */
struct GstTaptrState {
  // Object lock for the pointer (the action signals use it); the session
  // is made at start and dropped at stop.
  std::unique_ptr<gsttaptr::TrackingSession> session;
  std::unique_ptr<gsttaptr::FrameConverter> converter;
  bool refine = false;
  GstSegment segment;
  gsttaptr::TrackOutput output;  // meta, tracks CSV, messages
  int tuner_switches = 0;
  // Flushes since the start: frame numbers start again at 0 after each, so
  // (segment, frame) names a frame in the CSV and the messages.
  guint64 segment_number = 0;
  // The streaming-thread callback running (for the test hook): "buffer", or
  // the name of the serialized event or query.
  const char* context = "none";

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
  guint support_points;
  gboolean late_query_motion;
  gboolean reacquisition;
  gboolean correction_feedback;
  gboolean visibility_check;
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
/* Test hook */

/* What a #GstTaptr::test-hook handler returns. */
enum { TEST_HOOK_CONTINUE = 0, TEST_HOOK_ERROR = 1, TEST_HOOK_INTERRUPTED = 2, TEST_HOOK_BAD_ALLOC = 3 };

/* For tests: emits test-hook with "CALLBACK" (at a callback's start) or
 * "CALLBACK:STAGE" (at a tracker stage boundary inside it) and throws what
 * the handler asks for, where the callback or the tracker would throw. */
static void gst_taptr_test_hook(GstTaptr* self, const char* callback, const char* stage = nullptr) {
  if (!g_signal_has_handler_pending(self, gst_taptr_signals[SIGNAL_TEST_HOOK], 0, FALSE)) return;
  const std::string where = stage ? std::string(callback) + ":" + stage : std::string(callback);
  gint action = TEST_HOOK_CONTINUE;
  g_signal_emit(self, gst_taptr_signals[SIGNAL_TEST_HOOK], 0, where.c_str(), &action);
  switch (action) {
    case TEST_HOOK_ERROR: throw taptr::Error("error injected by the test hook at " + where);
    case TEST_HOOK_INTERRUPTED: throw taptr::Interrupted("interrupt injected by the test hook at " + where);
    case TEST_HOOK_BAD_ALLOC: throw std::bad_alloc();
    default: break;
  }
}

/* Names the streaming-thread callback in progress for the test hook. */
struct HookContext {
  GstTaptrState& s;
  const char* saved;
  HookContext(GstTaptr* self, const char* name) : s(*self->state), saved(s.context) {
    gst_taptr_test_hook(self, name);
    s.context = name;
  }
  ~HookContext() { s.context = saved; }
};

/* ------------------------------------------------------------------------ */
/* Latency */

static GstClockTime gst_taptr_own_latency_locked(GstTaptr* self) {
  GstTaptrState& s = *self->state;
  return static_cast<GstClockTime>(self->latency_frames) * s.frame_duration + s.processing_reported;
}

/* The processing time of the pushes that emit frames (they decode a window)
 * is part of the latency: a rolling average with 25 % headroom, re-announced
 * when the average leaves [reported / 2, reported]. */
static void gst_taptr_update_processing_estimate(GstTaptr* self, double seconds) {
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
static void gst_taptr_set_frame_duration(GstTaptr* self, GstClockTime duration, bool approximate) {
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

/* The frame's points as its meta, CSV rows and a message (track_output.h).
 * Throws on CSV write errors. */
static void gst_taptr_attach_points(GstTaptr* self, const gsttaptr::HeldItem& it, HeldBuffer& held,
                                    double threshold, bool post) {
  GstTaptrState& s = *self->state;
  gsttaptr::FrameTimes times;
  times.stream_time = held.stream_time;
  times.running_time = held.running_time;
  s.output.attach(GST_ELEMENT(self), it, &held.buffer, times, s.segment_number, threshold, post);
}

/* Releases what an item holds (dropped, not pushed). */
static void gst_taptr_release(gsttaptr::HeldItem& it) {
  if (it.is_frame) {
    auto* held = static_cast<HeldBuffer*>(it.payload);
    gst_buffer_unref(held->buffer);
    delete held;
  } else {
    gst_event_unref(static_cast<GstEvent*>(it.payload));
  }
  it.payload = nullptr;
}

/* Pushes the items that are ready, in order. After a refused buffer the
 * remaining buffers are dropped (downstream refused the stream) and events
 * still go. */
static GstFlowReturn gst_taptr_push_ready(GstTaptr* self) {
  GstTaptrState& s = *self->state;
  std::vector<gsttaptr::HeldItem> items = s.session->take_ready();
  if (items.empty()) return GST_FLOW_OK;
  GST_OBJECT_LOCK(self);
  const double threshold = self->visibility_threshold;
  const bool post = self->post_messages;
  GST_OBJECT_UNLOCK(self);
  GstFlowReturn ret = GST_FLOW_OK;
  std::string csv_error;
  bool wrote = false;
  for (gsttaptr::HeldItem& it : items) {
    if (!it.is_frame) {
      gst_pad_push_event(self->srcpad, static_cast<GstEvent*>(it.payload));
      continue;
    }
    auto* held = static_cast<HeldBuffer*>(it.payload);
    if (ret != GST_FLOW_OK) {
      gst_taptr_release(it);
      continue;
    }
    if (it.tracked) {
      try {
        gst_taptr_attach_points(self, it, *held, threshold, post);
        wrote = true;
      } catch (const std::exception& e) {
        if (csv_error.empty()) csv_error = e.what();
      }
    }
    GstBuffer* buffer = held->buffer;
    delete held;
    ret = gst_pad_push(self->srcpad, buffer);
    if (ret != GST_FLOW_OK) GST_DEBUG_OBJECT(self, "push returned %s", gst_flow_get_name(ret));
  }
  if (wrote && csv_error.empty()) {
    try {
      s.output.flush();
    } catch (const std::exception& e) {
      csv_error = e.what();
    }
  }
  if (!csv_error.empty()) {
    GST_ELEMENT_ERROR(self, RESOURCE, WRITE, ("%s", csv_error.c_str()), (nullptr));
    return GST_FLOW_ERROR;
  }
  return ret;
}

static void gst_taptr_post_warnings(GstTaptr* self) {
  for (const std::string& w : self->state->session->take_warnings())
    GST_ELEMENT_WARNING(self, RESOURCE, SETTINGS, ("%s", w.c_str()), (nullptr));
}

/* C++ exceptions must not unwind into GStreamer: every callback catches
 * them and calls one of these from its catch block. */

/* An exception that ends the stream: an interrupt (a flush is under way) is
 * FLUSHING and nothing more; anything else (a tracker error, no memory) is
 * an element error naming the callback, and what was processed still
 * leaves. */
static GstFlowReturn gst_taptr_failed(GstTaptr* self, const char* callback) {
  try {
    throw;
  } catch (const taptr::Interrupted& e) {
    GST_DEBUG_OBJECT(self, "%s: %s (a flush is under way)", callback, e.what());
    return GST_FLOW_FLUSHING;
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, STREAM, FAILED, ("Tracking failed: %s", e.what()), ("in the %s handler", callback));
  } catch (...) {
    GST_ELEMENT_ERROR(self, STREAM, FAILED, ("Tracking failed: an unknown exception"), ("in the %s handler", callback));
  }
  if (self->state->session) {
    try {
      gst_taptr_push_ready(self);
    } catch (...) {
      GST_WARNING_OBJECT(self, "could not push the finished frames after the error");
    }
  }
  return GST_FLOW_ERROR;
}

/* An exception after which the stream goes on (an edit, a query): a
 * warning naming the callback. */
static void gst_taptr_failed_warning(GstTaptr* self, const char* callback) {
  try {
    throw;
  } catch (const std::exception& e) {
    GST_ELEMENT_WARNING(self, STREAM, FAILED, ("%s failed: %s", callback, e.what()), (nullptr));
  } catch (...) {
    GST_ELEMENT_WARNING(self, STREAM, FAILED, ("%s failed: an unknown exception", callback), (nullptr));
  }
}

/* The object lock for a scope (released when an exception leaves it). */
struct ObjectLock {
  GstObject* object;
  explicit ObjectLock(gpointer o) : object(GST_OBJECT(o)) { GST_OBJECT_LOCK(object); }
  ~ObjectLock() { GST_OBJECT_UNLOCK(object); }
  ObjectLock(const ObjectLock&) = delete;
  ObjectLock& operator=(const ObjectLock&) = delete;
};

/* A cut in the stream (end, gap, new segment, new size): decodes what is
 * held and pushes it; tracking goes on from the last positions. */
static GstFlowReturn gst_taptr_cut(GstTaptr* self) {
  GstTaptrState& s = *self->state;
  try {
    c10::InferenceMode guard;
    const auto t0 = Clock::now();
    const bool was_tracking = s.session->tracking() && s.session->held() > 0;
    s.session->cut();
    if (was_tracking)
      gst_taptr_update_processing_estimate(self, std::chrono::duration<double>(Clock::now() - t0).count());
  } catch (...) {
    return gst_taptr_failed(self, s.context);
  }
  return gst_taptr_push_ready(self);
}

/* ------------------------------------------------------------------------ */
/* Frames */

static GstFlowReturn gst_taptr_process(GstTaptr* self, GstBuffer* buffer) {
  GstTaptrState& s = *self->state;
  gsttaptr::TrackingSession& session = *s.session;
  const bool tracked = session.prepare_frame();
  gst_taptr_post_warnings(self);
  if (!tracked) {
    session.pass_frame(new HeldBuffer{buffer, GST_CLOCK_TIME_NONE, GST_CLOCK_TIME_NONE});
    return gst_taptr_push_ready(self);
  }
  torch::Tensor rgb, detail;
  try {
    rgb = s.converter->rgb(buffer);
    if (s.converter->has_gray()) detail = s.converter->gray(buffer);
  } catch (...) {
    gst_buffer_unref(buffer);
    throw;
  }
  auto* held = new HeldBuffer{buffer, GST_CLOCK_TIME_NONE, GST_CLOCK_TIME_NONE};
  const GstClockTime pts = GST_BUFFER_PTS(buffer);
  if (s.segment.format == GST_FORMAT_TIME && GST_CLOCK_TIME_IS_VALID(pts)) {
    held->running_time = gst_segment_to_running_time(&s.segment, GST_FORMAT_TIME, pts);
    held->stream_time = gst_segment_to_stream_time(&s.segment, GST_FORMAT_TIME, pts);
  }
  if (GST_VIDEO_INFO_FPS_N(&s.converter->input()) <= 0 && GST_BUFFER_DURATION_IS_VALID(buffer))
    gst_taptr_set_frame_duration(self, GST_BUFFER_DURATION(buffer), true);

  const auto t0 = Clock::now();
  const size_t finished = session.push_frame(held, rgb, detail, GST_CLOCK_TIME_IS_VALID(pts) ? static_cast<int64_t>(pts) : -1);
  if (finished > 0) gst_taptr_update_processing_estimate(self, std::chrono::duration<double>(Clock::now() - t0).count());
  if (const taptr::ThreadCountTuner* tuner = session.thread_tuner()) {
    if (tuner->switches() != s.tuner_switches) {
      s.tuner_switches = tuner->switches();
      GST_INFO_OBJECT(self, "threads: now %d, measured faster", tuner->threads());
    }
  }
  return gst_taptr_push_ready(self);
}

static GstFlowReturn gst_taptr_chain(GstPad* pad, GstObject* parent, GstBuffer* buffer) {
  GstTaptr* self = GST_TAPTR(parent);
  GstTaptrState& s = *self->state;
  try {
    HookContext context(self, "buffer");
    if (!s.session || !s.converter->configured()) {
      gst_buffer_unref(buffer);
      GST_ELEMENT_ERROR(self, CORE, NEGOTIATION, ("Received a buffer before the caps"), (nullptr));
      return GST_FLOW_NOT_NEGOTIATED;
    }
    if (GST_BUFFER_IS_DISCONT(buffer)) {
      GST_DEBUG_OBJECT(self, "discontinuity: %zu items held", s.session->held());
      const GstFlowReturn ret = gst_taptr_cut(self);
      if (ret != GST_FLOW_OK) {
        gst_buffer_unref(buffer);
        return ret;
      }
    }
    c10::InferenceMode guard;
    // Takes the buffer: held (also when the tracker throws), or unreffed.
    GstBuffer* taken = std::exchange(buffer, nullptr);
    return gst_taptr_process(self, taken);
  } catch (...) {
    if (buffer) gst_buffer_unref(buffer);
    return gst_taptr_failed(self, "buffer");
  }
}

/* ------------------------------------------------------------------------ */
/* Events and queries */

/* Serialized events keep their place behind held buffers. Takes the event
 * (event is set to nullptr once it is held or pushed). */
static gboolean gst_taptr_queue_event(GstTaptr* self, GstEvent*& event) {
  GstTaptrState& s = *self->state;
  if (!s.session || s.session->held() == 0) return gst_pad_push_event(self->srcpad, std::exchange(event, nullptr));
  s.session->push_event(event);
  event = nullptr;
  return gst_taptr_push_ready(self) != GST_FLOW_ERROR;
}

static gboolean gst_taptr_set_caps(GstTaptr* self, GstCaps* caps) {
  GstTaptrState& s = *self->state;
  GstVideoInfo info;
  if (!gst_video_info_from_caps(&info, caps)) {
    GST_ELEMENT_ERROR(self, CORE, NEGOTIATION, ("Invalid video caps"), ("%" GST_PTR_FORMAT, caps));
    return FALSE;
  }
  if (s.converter->configured() && gst_video_info_is_equal(&info, &s.converter->input())) return TRUE;
  // Another size is a cut: the held frames leave with the caps they came with.
  try {
    c10::InferenceMode guard;
    s.session->set_frame_size(GST_VIDEO_INFO_WIDTH(&info), GST_VIDEO_INFO_HEIGHT(&info));
  } catch (const taptr::Interrupted& e) {
    // A flush is under way and takes the held frames; the new size holds.
    GST_DEBUG_OBJECT(self, "the cut at the new caps was interrupted: %s", e.what());
  } catch (...) {
    gst_taptr_failed(self, "caps");
    return FALSE;
  }
  gst_taptr_push_ready(self);
  try {
    s.converter->configure(info, s.refine);
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, CORE, NEGOTIATION, ("%s", e.what()), ("%" GST_PTR_FORMAT, caps));
    return FALSE;
  }
  if (s.converter->wants_gray() && !s.converter->has_gray())
    GST_WARNING_OBJECT(self, "cannot convert %s to GRAY8: the refinement works at the model input only",
                       GST_VIDEO_INFO_NAME(&info));
  if (GST_VIDEO_INFO_FPS_N(&info) > 0)
    gst_taptr_set_frame_duration(
        self, gst_util_uint64_scale_int(GST_SECOND, GST_VIDEO_INFO_FPS_D(&info), GST_VIDEO_INFO_FPS_N(&info)), false);
  GST_DEBUG_OBJECT(self, "caps %" GST_PTR_FORMAT, caps);
  return TRUE;
}

/* FLUSH_STOP: the held frames and events are dropped and the tracker starts
 * again, but the sticky events among them (CAPS, TAG, STREAM_START, ...;
 * not EOS or SEGMENT, which a flush ends) still describe the stream that
 * follows: the sink pad has taken them, so upstream will not send them
 * again. They are stored on the src pad as not yet sent, and GstPad pushes
 * them, in their order, before the next buffer or serialized event. */
static gboolean gst_taptr_flush_stop(GstTaptr* self, GstEvent*& event) {
  GstTaptrState& s = *self->state;
  std::vector<gsttaptr::HeldItem> dropped = s.session->flush();
  std::vector<GstEvent*> sticky;
  sticky.reserve(dropped.size());
  for (gsttaptr::HeldItem& it : dropped) {
    auto* ev = it.is_frame ? nullptr : static_cast<GstEvent*>(it.payload);
    if (ev && GST_EVENT_IS_STICKY(ev) && GST_EVENT_TYPE(ev) != GST_EVENT_EOS && GST_EVENT_TYPE(ev) != GST_EVENT_SEGMENT) {
      sticky.push_back(ev);
      it.payload = nullptr;
    } else {
      gst_taptr_release(it);
    }
  }
  gst_segment_init(&s.segment, GST_FORMAT_UNDEFINED);
  ++s.segment_number;
  const gboolean ret = gst_pad_push_event(self->srcpad, std::exchange(event, nullptr));
  for (GstEvent* ev : sticky) {
    GST_DEBUG_OBJECT(self, "keeping %" GST_PTR_FORMAT " across the flush", ev);
    const GstFlowReturn stored = gst_pad_store_sticky_event(self->srcpad, ev);
    if (stored != GST_FLOW_OK)
      GST_WARNING_OBJECT(self, "could not keep a %s event across the flush: %s", GST_EVENT_TYPE_NAME(ev),
                         gst_flow_get_name(stored));
    gst_event_unref(ev);
  }
  return ret;
}

/* The sink pad's event handler; takes the event (sets it to nullptr once
 * it is passed on, held or dropped). */
static gboolean gst_taptr_handle_sink_event(GstTaptr* self, GstPad* pad, GstEvent*& event) {
  GstTaptrState& s = *self->state;
  if (!s.session) return gst_pad_event_default(pad, GST_OBJECT(self), std::exchange(event, nullptr));
  switch (GST_EVENT_TYPE(event)) {
    case GST_EVENT_CAPS: {
      GstCaps* caps;
      gst_event_parse_caps(event, &caps);
      if (!gst_taptr_set_caps(self, caps)) {
        gst_event_unref(std::exchange(event, nullptr));
        return FALSE;
      }
      return gst_taptr_queue_event(self, event);
    }
    case GST_EVENT_EOS:
    case GST_EVENT_STREAM_START:
      if (gst_taptr_cut(self) == GST_FLOW_ERROR) {
        gst_event_unref(std::exchange(event, nullptr));
        return FALSE;
      }
      return gst_taptr_queue_event(self, event);
    case GST_EVENT_SEGMENT:
      // A new segment without a flush is a cut too (an edit, a gap).
      if (gst_taptr_cut(self) == GST_FLOW_ERROR) {
        gst_event_unref(std::exchange(event, nullptr));
        return FALSE;
      }
      gst_event_copy_segment(event, &s.segment);
      return gst_taptr_queue_event(self, event);
    case GST_EVENT_FLUSH_START:
      // The window decode in progress stops at its next stage.
      s.session->interrupt();
      return gst_pad_push_event(self->srcpad, std::exchange(event, nullptr));
    case GST_EVENT_FLUSH_STOP:
      return gst_taptr_flush_stop(self, event);
    default:
      if (GST_EVENT_IS_SERIALIZED(event)) return gst_taptr_queue_event(self, event);
      return gst_pad_event_default(pad, GST_OBJECT(self), std::exchange(event, nullptr));
  }
}

static gboolean gst_taptr_sink_event(GstPad* pad, GstObject* parent, GstEvent* event) {
  GstTaptr* self = GST_TAPTR(parent);
  const char* name = GST_EVENT_TYPE_NAME(event);
  GST_LOG_OBJECT(self, "event %" GST_PTR_FORMAT, event);
  try {
    std::optional<HookContext> context;
    if (GST_EVENT_IS_SERIALIZED(event))
      context.emplace(self, name);
    else
      gst_taptr_test_hook(self, name);  // maybe another thread: no context
    return gst_taptr_handle_sink_event(self, pad, event);
  } catch (...) {
    if (event) gst_event_unref(event);
    gst_taptr_failed(self, name);
    return FALSE;
  }
}

/* Held buffers do not go back to upstream's pool for up to a window: each
 * pool proposal asks for that many more, and a proposal whose maximum cannot
 * hold them is dropped (its pool would run dry) rather than changed. */
static gboolean gst_taptr_propose_allocation(GstTaptr* self, GstQuery* query) {
  GstTaptrState& s = *self->state;
  // A serialized query: downstream answers it for the stream as it has it,
  // so the events held before it (a new CAPS above all) must reach it
  // first. Held buffers alone do not change the answer and stay held.
  if (s.session && s.session->held_events() > 0) {
    GST_DEBUG_OBJECT(self, "ALLOCATION query behind %zu held events: a cut first", s.session->held_events());
    const GstFlowReturn ret = gst_taptr_cut(self);
    if (ret != GST_FLOW_OK) return FALSE;
  }
  const gboolean answered = gst_pad_peer_query(self->srcpad, query);
  const guint extra = static_cast<guint>(s.session ? s.session->config().sliding_window_size : 8) + 1;
  for (guint i = gst_query_get_n_allocation_pools(query); i > 0; --i) {
    GstBufferPool* pool = nullptr;
    guint size, min, max;
    gst_query_parse_nth_allocation_pool(query, i - 1, &pool, &size, &min, &max);
    if (max != 0 && max < min + extra) {
      GST_DEBUG_OBJECT(self, "dropping a pool proposal of at most %u buffers", max);
      gst_query_remove_nth_allocation_pool(query, i - 1);
    } else {
      gst_query_set_nth_allocation_pool(query, i - 1, pool, size, min + extra, max);
    }
    if (pool) gst_object_unref(pool);
  }
  if (gst_query_get_n_allocation_pools(query) == 0) {
    GstCaps* caps = nullptr;
    gst_query_parse_allocation(query, &caps, nullptr);
    GstVideoInfo info;
    if (!caps || !gst_video_info_from_caps(&info, caps)) return answered;
    gst_query_add_allocation_pool(query, nullptr, GST_VIDEO_INFO_SIZE(&info), extra, 0);
  }
  return TRUE;
}

static gboolean gst_taptr_sink_query(GstPad* pad, GstObject* parent, GstQuery* query) {
  GstTaptr* self = GST_TAPTR(parent);
  const char* name = GST_QUERY_TYPE_NAME(query);
  try {
    std::optional<HookContext> context;
    if (GST_QUERY_IS_SERIALIZED(query))
      context.emplace(self, name);
    else
      gst_taptr_test_hook(self, name);
    switch (GST_QUERY_TYPE(query)) {
      case GST_QUERY_ALLOCATION:
        return gst_taptr_propose_allocation(self, query);
      case GST_QUERY_DRAIN:
        // Upstream wants its buffers back (e.g. to reconfigure its pool).
        if (self->state->session && gst_taptr_cut(self) == GST_FLOW_ERROR) return FALSE;
        return gst_pad_query_default(pad, parent, query);
      default:
        return gst_pad_query_default(pad, parent, query);
    }
  } catch (...) {
    // A drain that fails leaves frames undecoded: the stream cannot go on.
    if (GST_QUERY_TYPE(query) == GST_QUERY_DRAIN)
      gst_taptr_failed(self, name);
    else
      gst_taptr_failed_warning(self, name);
    return FALSE;
  }
}

static gboolean gst_taptr_handle_src_query(GstTaptr* self, GstPad* pad, GstQuery* query) {
  gst_taptr_test_hook(self, GST_QUERY_TYPE_NAME(query));
  if (GST_QUERY_TYPE(query) == GST_QUERY_LATENCY) {
    if (!gst_pad_peer_query(self->sinkpad, query)) return FALSE;
    gboolean live;
    GstClockTime min, max;
    gst_query_parse_latency(query, &live, &min, &max);
    GST_OBJECT_LOCK(self);
    const GstClockTime own = gst_taptr_own_latency_locked(self);
    GST_OBJECT_UNLOCK(self);
    min += own;
    if (GST_CLOCK_TIME_IS_VALID(max)) max += own;
    GST_DEBUG_OBJECT(self, "latency: own %" GST_TIME_FORMAT ", total min %" GST_TIME_FORMAT " max %" GST_TIME_FORMAT,
                     GST_TIME_ARGS(own), GST_TIME_ARGS(min), GST_TIME_ARGS(max));
    gst_query_set_latency(query, live, min, max);
    return TRUE;
  }
  return gst_pad_query_default(pad, GST_OBJECT(self), query);
}

static gboolean gst_taptr_src_query(GstPad* pad, GstObject* parent, GstQuery* query) {
  GstTaptr* self = GST_TAPTR(parent);
  try {
    return gst_taptr_handle_src_query(self, pad, query);
  } catch (...) {
    gst_taptr_failed_warning(self, GST_QUERY_TYPE_NAME(query));
    return FALSE;
  }
}

/* ------------------------------------------------------------------------ */
/* Start and stop */

static Config gst_taptr_read_config(GstTaptr* self) {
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
  c.support_points = self->support_points;
  c.late_query_motion = self->late_query_motion;
  c.reacquisition = self->reacquisition;
  c.correction_feedback = self->correction_feedback;
  c.visibility_check = self->visibility_check;
  c.tracks_location = self->tracks_location ? self->tracks_location : "";
  GST_OBJECT_UNLOCK(self);
  return c;
}

static bool gst_taptr_start_unguarded(GstTaptr* self) {
  GstTaptrState& s = *self->state;
  const Config c = gst_taptr_read_config(self);

  taptr::OnlineOptions options;
  if (c.input_size > 0) options.input_height = options.input_width = c.input_size;
  options.mode = c.latency_mode == GST_TAPTR_LATENCY_MODE_LOW_LATENCY ? taptr::EmitMode::LowLatency : taptr::EmitMode::Final;
  options.subpixel_refinement = c.refine;
  options.support_points = c.refine ? c.support_points : 0;  // refine=false: the model alone
  options.late_query_motion = c.late_query_motion;           // applies with the refinement only
  options.reacquisition = c.reacquisition;                   // the same
  options.correction_feedback = c.correction_feedback;       // the same
  options.visibility_check = c.visibility_check;             // the same
  try {
    options.device = taptr::parse_device(c.device);
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, RESOURCE, SETTINGS, ("Cannot use device \"%s\": %s", c.device.c_str(), e.what()), (nullptr));
    return false;
  }
  gsttaptr::ConfiguredPoints points;
  try {
    points.listed = gsttaptr::parse_points(c.points);
    points.grid_size = c.grid_size;
    points.grid_region_set = gsttaptr::parse_region(c.grid_region, &points.grid_region);
    if (!c.query_file.empty()) points.from_file = gsttaptr::read_query_file(c.query_file);
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, RESOURCE, SETTINGS, ("Bad point selection: %s", e.what()), (nullptr));
    return false;
  }
  std::unique_ptr<taptr::OnlineTracker> tracker;
  try {
    auto t0 = Clock::now();
    tracker = std::make_unique<taptr::OnlineTracker>(taptr::load_model_spec(c.model), options);
    GST_INFO_OBJECT(self, "model \"%s\" loaded in %.2f s", c.model.c_str(),
                    std::chrono::duration<double>(Clock::now() - t0).count());
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, RESOURCE, OPEN_READ, ("Cannot load the model \"%s\": %s", c.model.c_str(), e.what()),
                      (nullptr));
    return false;
  }
  const taptr::ModelConfig& mc = tracker->config();
  const int model_w = c.input_size > 0 ? static_cast<int>(c.input_size) : mc.input_width;
  const int model_h = c.input_size > 0 ? static_cast<int>(c.input_size) : mc.input_height;
  const int window = mc.sliding_window_size, stride = mc.sliding_window_stride;
  const int latency = static_cast<int>(tracker->latency_frames());
  if (!c.tracks_location.empty()) {
    try {
      s.output.open_csv(c.tracks_location);
    } catch (const std::exception& e) {
      GST_ELEMENT_ERROR(self, RESOURCE, OPEN_WRITE, ("%s", e.what()), (nullptr));
      return false;
    }
  }
  s.converter = std::make_unique<gsttaptr::FrameConverter>(model_w, model_h);
  s.refine = c.refine;
  s.tuner_switches = 0;
  s.segment_number = 0;
  gst_segment_init(&s.segment, GST_FORMAT_UNDEFINED);
  auto session = std::make_unique<gsttaptr::TrackingSession>(std::move(tracker), model_w, model_h, points, c.threads,
                                                              options.device.is_cpu());
  session->set_stage_hook([self](const char* stage) { gst_taptr_test_hook(self, self->state->context, stage); });
  GST_OBJECT_LOCK(self);
  s.session = std::move(session);
  self->window_size = window;
  self->stride = stride;
  self->latency_frames = latency;
  GST_OBJECT_UNLOCK(self);
  GST_INFO_OBJECT(self, "window %d, stride %d, latency %d frames, input %dx%d, %zu listed points, %u grid points, %zu from file",
                  window, stride, latency, model_w, model_h, points.listed.size(), c.grid_size * c.grid_size,
                  points.from_file.size());
  return true;
}

static bool gst_taptr_start(GstTaptr* self) {
  try {
    return gst_taptr_start_unguarded(self);
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, RESOURCE, FAILED, ("Cannot start: %s", e.what()), (nullptr));
  } catch (...) {
    GST_ELEMENT_ERROR(self, RESOURCE, FAILED, ("Cannot start: an unknown exception"), (nullptr));
  }
  return false;
}

/* Drops everything the element holds; never throws. */
static void gst_taptr_stop(GstTaptr* self) {
  GstTaptrState& s = *self->state;
  GST_OBJECT_LOCK(self);
  std::unique_ptr<gsttaptr::TrackingSession> session = std::move(s.session);
  GST_OBJECT_UNLOCK(self);
  try {
    if (session)
      for (gsttaptr::HeldItem& it : session->take_all()) gst_taptr_release(it);
    session.reset();
    s.converter.reset();
  } catch (...) {
    gst_taptr_failed_warning(self, "stop");
  }
  try {
    s.output.close_csv();
  } catch (const std::exception& e) {
    GST_ELEMENT_WARNING(self, RESOURCE, WRITE, ("%s", e.what()), (nullptr));
  }
  GST_OBJECT_LOCK(self);
  s.frame_duration = 0;
  s.processing_ema_s = -1;
  s.processing_reported = 0;
  GST_OBJECT_UNLOCK(self);
}

static GstStateChangeReturn gst_taptr_change_state(GstElement* element, GstStateChange transition) {
  GstTaptr* self = GST_TAPTR(element);
  const char* name = gst_state_change_get_name(transition);
  try {
    gst_taptr_test_hook(self, name);
    if (transition == GST_STATE_CHANGE_READY_TO_PAUSED && !gst_taptr_start(self)) {
      gst_taptr_stop(self);
      return GST_STATE_CHANGE_FAILURE;
    }
  } catch (...) {
    gst_taptr_failed(self, name);
    if (transition == GST_STATE_CHANGE_READY_TO_PAUSED) gst_taptr_stop(self);
    return GST_STATE_CHANGE_FAILURE;
  }
  const GstStateChangeReturn ret = GST_ELEMENT_CLASS(parent_class)->change_state(element, transition);
  if (transition == GST_STATE_CHANGE_PAUSED_TO_READY) gst_taptr_stop(self);
  return ret;
}

/* ------------------------------------------------------------------------ */
/* Action signals */

static gint gst_taptr_add_point(GstTaptr* self, gdouble x, gdouble y) {
  std::string why = "the element is not started (PAUSED or PLAYING): use the points property before";
  gint64 id = -1;
  try {
    gst_taptr_test_hook(self, "add-point");
    ObjectLock lock(self);
    if (self->state->session) id = self->state->session->add_point(x, y, &why);
  } catch (...) {
    gst_taptr_failed_warning(self, "add-point");
    return -1;
  }
  if (id < 0 || id > G_MAXINT) {
    GST_WARNING_OBJECT(self, "add-point (%g, %g): %s", x, y, id < 0 ? why.c_str() : "no ids left");
    return -1;
  }
  GST_DEBUG_OBJECT(self, "add-point (%g, %g) -> %" G_GINT64_FORMAT, x, y, id);
  return static_cast<gint>(id);
}

static gboolean gst_taptr_remove_point(GstTaptr* self, guint id) {
  bool known = false;
  try {
    gst_taptr_test_hook(self, "remove-point");
    ObjectLock lock(self);
    known = self->state->session && self->state->session->remove_point(id);
  } catch (...) {
    gst_taptr_failed_warning(self, "remove-point");
    return FALSE;
  }
  if (!known) GST_WARNING_OBJECT(self, "remove-point: no point with id %u", id);
  return known;
}

static void gst_taptr_clear_points(GstTaptr* self) {
  try {
    gst_taptr_test_hook(self, "clear-points");
    ObjectLock lock(self);
    if (self->state->session) self->state->session->clear_points();
  } catch (...) {
    gst_taptr_failed_warning(self, "clear-points");
  }
}

/* ------------------------------------------------------------------------ */
/* Properties */

/* Configuration read at start: changes while running apply at the next start. */
static void gst_taptr_note_if_running(GstTaptr* self, const char* name) {
  if (GST_STATE(self) > GST_STATE_READY)
    GST_INFO_OBJECT(self, "%s changed while running: it applies at the next start (READY to PAUSED)", name);
}

static void gst_taptr_replace_string(gchar** field, const gchar* value) {
  g_free(*field);
  *field = g_strdup(value);
}

static void gst_taptr_set_property(GObject* object, guint prop_id, const GValue* value, GParamSpec* pspec) {
  GstTaptr* self = GST_TAPTR(object);
  try {
    ObjectLock lock(self);
    switch (prop_id) {
      case PROP_MODEL: {
        const gchar* v = g_value_get_string(value);
        if (!v || !*v) {
          g_warning("taptr: model must be a file or \"default\"; keeping \"%s\"", self->model);
          break;
        }
        gst_taptr_replace_string(&self->model, v);
        gst_taptr_note_if_running(self, "model");
        break;
      }
      case PROP_DEVICE: {
        const gchar* v = g_value_get_string(value);
        if (!v || !taptr::is_device_name(v)) {
          g_warning("taptr: device \"%s\" is not cpu, cuda, cuda:N or auto; keeping \"%s\"", v ? v : "(null)", self->device);
          break;
        }
        gst_taptr_replace_string(&self->device, v);
        gst_taptr_note_if_running(self, "device");
        break;
      }
      case PROP_THREADS:
        self->threads = g_value_get_int(value);
        gst_taptr_note_if_running(self, "threads");
        break;
      case PROP_INPUT_SIZE: {
        const guint v = g_value_get_uint(value);
        if (v != 0 && v < 32) {
          g_warning("taptr: input-size %u is below 32 (0 = the model's own); keeping %u", v, self->input_size);
          break;
        }
        self->input_size = v;
        gst_taptr_note_if_running(self, "input-size");
        break;
      }
      case PROP_POINTS: {
        const gchar* v = g_value_get_string(value);
        try {
          gsttaptr::parse_points(v ? v : "");
          gst_taptr_replace_string(&self->points, v);
          gst_taptr_note_if_running(self, "points");
        } catch (const std::exception& e) {
          g_warning("taptr: points: %s; keeping \"%s\"", e.what(), self->points ? self->points : "");
        }
        break;
      }
      case PROP_GRID_SIZE:
        self->grid_size = g_value_get_uint(value);
        gst_taptr_note_if_running(self, "grid-size");
        break;
      case PROP_GRID_REGION: {
        const gchar* v = g_value_get_string(value);
        gsttaptr::Region r;
        try {
          gsttaptr::parse_region(v ? v : "", &r);
          gst_taptr_replace_string(&self->grid_region, v);
          gst_taptr_note_if_running(self, "grid-region");
        } catch (const std::exception& e) {
          g_warning("taptr: grid-region: %s; keeping \"%s\"", e.what(), self->grid_region ? self->grid_region : "");
        }
        break;
      }
      case PROP_QUERY_FILE:
        gst_taptr_replace_string(&self->query_file, g_value_get_string(value));
        gst_taptr_note_if_running(self, "query-file");
        break;
      case PROP_LATENCY_MODE:
        self->latency_mode = static_cast<GstTaptrLatencyMode>(g_value_get_enum(value));
        gst_taptr_note_if_running(self, "latency-mode");
        break;
      case PROP_REFINE:
        self->refine = g_value_get_boolean(value);
        gst_taptr_note_if_running(self, "refine");
        break;
      case PROP_SUPPORT_POINTS:
        self->support_points = g_value_get_uint(value);
        gst_taptr_note_if_running(self, "support-points");
        break;
      case PROP_LATE_QUERY_MOTION:
        self->late_query_motion = g_value_get_boolean(value);
        gst_taptr_note_if_running(self, "late-query-motion");
        break;
      case PROP_REACQUISITION:
        self->reacquisition = g_value_get_boolean(value);
        gst_taptr_note_if_running(self, "reacquisition");
        break;
      case PROP_CORRECTION_FEEDBACK:
        self->correction_feedback = g_value_get_boolean(value);
        gst_taptr_note_if_running(self, "correction-feedback");
        break;
      case PROP_VISIBILITY_CHECK:
        self->visibility_check = g_value_get_boolean(value);
        gst_taptr_note_if_running(self, "visibility-check");
        break;
      case PROP_VISIBILITY_THRESHOLD:
        self->visibility_threshold = g_value_get_double(value);
        break;
      case PROP_TRACKS_LOCATION:
        gst_taptr_replace_string(&self->tracks_location, g_value_get_string(value));
        gst_taptr_note_if_running(self, "tracks-location");
        break;
      case PROP_POST_MESSAGES:
        self->post_messages = g_value_get_boolean(value);
        break;
      default:
        G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
        break;
    }
  } catch (const std::exception& e) {
    g_warning("taptr: setting %s failed: %s", pspec->name, e.what());
  }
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
    case PROP_SUPPORT_POINTS: g_value_set_uint(value, self->support_points); break;
    case PROP_LATE_QUERY_MOTION: g_value_set_boolean(value, self->late_query_motion); break;
    case PROP_REACQUISITION: g_value_set_boolean(value, self->reacquisition); break;
    case PROP_CORRECTION_FEEDBACK: g_value_set_boolean(value, self->correction_feedback); break;
    case PROP_VISIBILITY_CHECK: g_value_set_boolean(value, self->visibility_check); break;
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
  gst_taptr_stop(self);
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
  self->support_points = DEFAULT_SUPPORT_POINTS;
  self->late_query_motion = DEFAULT_LATE_QUERY_MOTION;
  self->reacquisition = DEFAULT_REACQUISITION;
  self->correction_feedback = DEFAULT_CORRECTION_FEEDBACK;
  self->visibility_check = DEFAULT_VISIBILITY_CHECK;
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
   * CPU threads of LibTorch's parallel loops on the element's streaming
   * thread, set there before each frame (LibTorch's OpenMP setting belongs
   * to the calling thread: two elements may use different counts). The
   * default 0 chooses while streaming: all cores, or one core whenever a
   * short trial every 64 strides measures one faster (as it is while
   * another process keeps a core busy). Switches are logged at INFO level.
   */
  g_object_class_install_property(
      gobject_class, PROP_THREADS,
      g_param_spec_int("threads", "Threads",
                       "CPU threads for inference; 0 = automatic: all cores, or one while that measures faster "
                       "(set on the element's streaming thread)",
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
   * refinement is an addition to TAPTR, as are the #GstTaptr:support-points
   * that come with it: refine=false gives the plain TAPTR output, the
   * model's own positions and visibilities for the points asked for, as the
   * official code computes them.
   */
  g_object_class_install_property(
      gobject_class, PROP_REFINE,
      g_param_spec_boolean("refine", "Sub-pixel refinement",
                           "Refine each visible point's position by aligning a small patch (Lucas-Kanade) from "
                           "the model's position; kept where trustworthy; with support-points. On by default; off: the "
                           "plain TAPTR output (the model alone on the points asked for, as the official code computes it)",
                           DEFAULT_REFINE, conf));
  /**
   * GstTaptr:support-points:
   *
   * With #GstTaptr:refine: when tracking starts with fewer points than this,
   * a grid over the first tracked frame fills the rest (about as many cells).
   * The grid's points are tracked with the others but never reported: the
   * model's spatial self-attention sees the scene's motion through them, as
   * in training, where every clip had 256 points. With the shipped model,
   * 256 instead of none raises AJ from 45.6 to 46.6 on the development split
   * of the independent set and from 51.2 to 52.6 on the second independent
   * set, 64 points a clip (docs/online-tracker.md). The cost is that of
   * tracking this many points (taptr-bench measures 256); a selection of this
   * many points or more adds none. 0: no support points.
   */
  g_object_class_install_property(
      gobject_class, PROP_SUPPORT_POINTS,
      g_param_spec_uint("support-points", "Support points",
                        "With refine: when tracking starts with fewer points than this, a grid over the first "
                        "frame fills the rest, tracked but not reported (context for the model's attention, as in "
                        "training); in points, default 256; 0 = none",
                        0, taptr::OnlineTracker::kMaxPoints, DEFAULT_SUPPORT_POINTS, conf));
  /**
   * GstTaptr:late-query-motion:
   *
   * With #GstTaptr:refine: a point queried after others were being tracked
   * (one that comes into view or out from behind something, added while
   * playing) also has a second hypothesis, its query position moved as its 16
   * nearest earlier points moved (support points included; the similarity
   * transform, shift, scale and roll, fitted to their motion);
   * where that hypothesis looks more alike from frame to frame than the
   * model's track, summed since the query, it is reported. The model tends to
   * carry such a point away with whatever just uncovered it. With the shipped
   * model it raises the AJ of the points queried after frame 0 from 26.3 to
   * 37.5 on real footage (vtest, points that come out from under people or
   * into a moving view) and from 24.5 to 27.6 on the development split of the
   * independent set, where a point on an object that moves by itself loses a
   * little (41.2 to 39.5; docs/online-tracker.md). Points queried at the
   * first frame are not changed.
   */
  g_object_class_install_property(
      gobject_class, PROP_LATE_QUERY_MOTION,
      g_param_spec_boolean("late-query-motion", "Late-query motion",
                           "With refine: a point queried after others were tracked follows the motion of its "
                           "nearest earlier points wherever that looks more consistent from frame to frame than the "
                           "model's track. On by default",
                           DEFAULT_LATE_QUERY_MOTION, conf));
  /**
   * GstTaptr:reacquisition:
   *
   * With #GstTaptr:refine: each point also keeps its patch at its query and
   * its 16 nearest points there (support points included). At every later
   * frame its query position moved as they moved (the similarity transform
   * fitted to their motion) is where the scene says it is; within 2 pixels
   * of that, the place that looks most like the query patch is found. When
   * it is more than 4 pixels from the model's
   * position, correlates with the query patch at least 0.4 and at least as
   * well as the model's position does, the point is reported there. A
   * background point a passer-by dragged along comes back as soon as it is
   * seen again, under a still or a moving camera. With the shipped model, on
   * vtest's still points the visible frames within 2 px go from 96.3 % to
   * 97.7 % (the worst decile of points from 65.6 % to 77.5 %), the AJ under
   * its virtual camera from 64.8 to 76.7 and of its points queried as they
   * appear from 42.5 to 48.6, and on the development split of the
   * independent set from 48.6 to 50.4; there the points on objects that move
   * by themselves lose a little (61.4 to 61.1), as some are put back where
   * their object was (docs/online-tracker.md).
   */
  g_object_class_install_property(
      gobject_class, PROP_REACQUISITION,
      g_param_spec_boolean("reacquisition", "Re-acquisition",
                           "With refine: a point whose query patch is seen where its neighbours' motion puts it, more "
                           "than 4 pixels from the model's position and at least as like it as there, is reported "
                           "there. On by default",
                           DEFAULT_REACQUISITION, conf));
  /**
   * GstTaptr:correction-feedback:
   *
   * With #GstTaptr:refine: the positions the late-query motion and the
   * re-acquisition report become the model's own for the windows it has
   * still to decode: the point's location there, and its content set back to
   * its query content. The model then tracks on from where the point is
   * instead of from where it had carried it, so a point found again stays
   * found. Off, the two correct the output only. With the shipped model:
   * under vtest's virtual camera the AJ goes from 76.7 to 81.2, vtest's
   * points queried as they appear from 48.6 to 56.2, the development split
   * of the independent set from 50.4 to 51.5; vtest's still points within 2
   * px go from 97.7 % to 97.5 % (the worst decile from 77.5 % to 75.3 %;
   * docs/online-tracker.md).
   */
  g_object_class_install_property(
      gobject_class, PROP_CORRECTION_FEEDBACK,
      g_param_spec_boolean("correction-feedback", "Correction feedback",
                           "With refine: the positions the late-query motion and the re-acquisition report become the "
                           "model's own for the frames still to decode, so that it tracks on from there. On by default",
                           DEFAULT_CORRECTION_FEEDBACK, conf));
  /**
   * GstTaptr:visibility-check:
   *
   * With #GstTaptr:refine: where the model's visibility probability is
   * uncertain (0.3 to 0.6), each point's own patch at its query decides. If it
   * is seen where the point is reported (zero-mean correlation at least 0.7),
   * the point is visible; if nothing there looks like it (below 0.2), it is
   * occluded. A changed decision mirrors the probability about 0.5. A
   * background point just uncovered by a passer-by is visible again sooner,
   * and a point the model has lost under camera motion is marked occluded
   * instead of being reported where it is not. With the shipped model it
   * raises the AJ on vtest's still points from 90.1 to 91.8 and under a
   * virtual camera from 63.3 to 64.8, and on the development split of the
   * independent set from 47.9 to 48.3; occlusion accuracy falls by up to
   * 2.5 points on some sets, where lost points that are in view are marked
   * occluded (docs/online-tracker.md).
   */
  g_object_class_install_property(
      gobject_class, PROP_VISIBILITY_CHECK,
      g_param_spec_boolean("visibility-check", "Visibility check",
                           "With refine: where the model's visibility is uncertain, a point whose query patch is seen "
                           "where it is reported is visible, one with nothing like it there occluded. On by default",
                           DEFAULT_VISIBILITY_CHECK, conf));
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
   * "frame,pts_ns,id,x,y,visible,visibility,segment,stream_time_ns": one
   * row per point and frame from the point's query frame on (x, y in pixels
   * of that frame; pts_ns -1 when the buffer has no timestamp; segment the
   * flushes since the start, so that (segment, frame, id) is unique in the
   * file; stream_time_ns the frame's stream time, -1 without one). Flushed
   * after every decoded window.
   */
  g_object_class_install_property(
      gobject_class, PROP_TRACKS_LOCATION,
      g_param_spec_string("tracks-location", "Tracks location",
                          "Write the tracks to this CSV file (frame,pts_ns,id,x,y,visible,visibility,segment,"
                          "stream_time_ns; segment = flushes since the start), flushed after every window; empty = none",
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
                           "timestamp, stream-time, running-time, duration (guint64 ns), width, height (gint), segment "
                           "(guint64, flushes since the start), points "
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
   * After a flushing seek it is queried again on the first frame, at this
   * position. Ids follow those of the configured points (#GstTaptr:points,
   * the grid, #GstTaptr:query-file), so the element must be started
   * (PAUSED or PLAYING): in NULL and READY the call is refused.
   *
   * Returns: the point's id, or -1 if the position is not in the frame or
   * the element is not started.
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
  /**
   * GstTaptr::test-hook:
   * @taptr: the element
   * @where: "CALLBACK" at the start of a callback (an event or query type
   *   name such as "caps", "segment", "eos", "flush-stop", "allocation",
   *   "drain", "latency"; "buffer" for the chain function; "add-point",
   *   "remove-point", "clear-points"; a state change such as
   *   "READY->PAUSED"), or "CALLBACK:STAGE" at a stage boundary of the
   *   tracker inside it ("frame-encode", "frame-encoded", "window-decode",
   *   "window-decoded"), on the thread that runs it
   *
   * For tests only, not a stable interface: lets a test act at a known
   * point (send FLUSH_START from "buffer:window-decode", say) or make the
   * element throw there. Returns: 0 to go on, 1 to throw a tracker error,
   * 2 a tracker interrupt (as after a flush), 3 std::bad_alloc.
   */
  gst_taptr_signals[SIGNAL_TEST_HOOK] =
      g_signal_new("test-hook", G_TYPE_FROM_CLASS(klass), G_SIGNAL_RUN_LAST, 0, nullptr, nullptr, nullptr, G_TYPE_INT,
                   1, G_TYPE_STRING);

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
