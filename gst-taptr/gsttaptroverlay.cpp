/* taptroverlay: draws tracked points (GstTaptrPointsMeta) on raw video. */

/**
 * SECTION:element-taptroverlay
 * @title: taptroverlay
 * @short_description: draws the points tracked by taptr
 * @see_also: taptr, #GstTaptrPointsMeta
 *
 * taptroverlay draws, in place, the #GstTaptrPointsMeta attached to each
 * frame (by the taptr element, or by an application). A frame without the
 * meta passes unchanged (not even copied).
 *
 * In `points` mode (the default) every tracked point is a disc when visible
 * and a ring when occluded (hidden with #GstTaptrOverlay:show-occluded set to
 * %FALSE), with a trail of its last #GstTaptrOverlay:trail-length positions
 * that fades with age. A point's colour is fixed on the first frame it is
 * tracked (its query position): a rainbow over y, red at the top to magenta
 * at the bottom, as the CoTracker and TAPTR visualisers do. Points whose
 * query frame is not reached yet are not drawn.
 *
 * In `edit` mode the points are taken as the vertices of a region: on the
 * first frame where all of them are tracked they are triangulated (Delaunay),
 * and from then on every triangle whose three points are tracked is filled,
 * with #GstTaptrOverlay:fill-color (optionally changing over time, see
 * #GstTaptrOverlay:fill-period) or with #GstTaptrOverlay:fill-image, an image
 * that stands for that first frame and is warped triangle by triangle to
 * follow the points.
 *
 * If the meta refers to another frame size than the buffer's, the points
 * are rescaled to the buffer. The meta is left on the buffer.
 *
 * ## Example launch lines
 * |[
 * gst-launch-1.0 filesrc location=in.mp4 ! decodebin ! videoconvert ! \
 *     taptr grid-size=8 ! taptroverlay trail-length=32 ! videoconvert ! autovideosink
 * ]| Tracks an 8×8 grid and draws the points with 32-frame trails.
 * |[
 * gst-launch-1.0 filesrc location=in.mp4 ! decodebin ! videoconvert ! \
 *     taptr grid-size=6 grid-region="100,50,200,150" ! \
 *     taptroverlay mode=edit fill-color=0x8000ff00 fill-color-end=0x80ff00ff fill-period=60 ! \
 *     videoconvert ! autovideosink
 * ]| Fills a tracked region with a colour going from green to magenta and back every 60 frames.
 * |[
 * gst-launch-1.0 filesrc location=in.mp4 ! decodebin ! videoconvert ! \
 *     taptr grid-size=6 grid-region="100,50,200,150" ! \
 *     taptroverlay mode=edit fill-image=logo.png ! videoconvert ! x264enc ! mp4mux ! \
 *     filesink location=edited.mp4
 * ]| Sticks the part of logo.png under the region (logo.png stretched over the first frame) onto the moving region.
 *
 * Since: 0.1
 */

#include "gsttaptroverlay.h"

#include <exception>
#include <new>
#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "gsttaptrmeta.h"
#include "overlay_drawing.h"

GST_DEBUG_CATEGORY_STATIC(gst_taptr_overlay_debug);
#define GST_CAT_DEFAULT gst_taptr_overlay_debug

#define DEFAULT_MODE GST_TAPTR_OVERLAY_MODE_POINTS
#define DEFAULT_TRAIL_LENGTH 16
#define MAX_TRAIL_LENGTH 1000
#define DEFAULT_POINT_RADIUS 4
#define MAX_POINT_RADIUS 200
#define DEFAULT_LINE_WIDTH 2
#define MAX_LINE_WIDTH 50
#define DEFAULT_SHOW_OCCLUDED TRUE
#define DEFAULT_FILL_COLOR 0x80ff0000u
#define DEFAULT_FILL_COLOR_END 0x800000ffu
#define DEFAULT_FILL_PERIOD 0
#define MAX_FILL_PERIOD 1000000

enum {
  PROP_0,
  PROP_MODE,
  PROP_TRAIL_LENGTH,
  PROP_POINT_RADIUS,
  PROP_LINE_WIDTH,
  PROP_SHOW_OCCLUDED,
  PROP_FILL_COLOR,
  PROP_FILL_COLOR_END,
  PROP_FILL_PERIOD,
  PROP_FILL_IMAGE,
};

#define OVERLAY_CAPS GST_VIDEO_CAPS_MAKE("{ RGB, BGR, RGBx, BGRx, xRGB, xBGR, RGBA, BGRA, ARGB, ABGR }")

static GstStaticPadTemplate sink_template =
    GST_STATIC_PAD_TEMPLATE("sink", GST_PAD_SINK, GST_PAD_ALWAYS, GST_STATIC_CAPS(OVERLAY_CAPS));
static GstStaticPadTemplate src_template =
    GST_STATIC_PAD_TEMPLATE("src", GST_PAD_SRC, GST_PAD_ALWAYS, GST_STATIC_CAPS(OVERLAY_CAPS));

enum { SIGNAL_TEST_HOOK, LAST_SIGNAL };
static guint gst_taptr_overlay_signals[LAST_SIGNAL];

struct _GstTaptrOverlay {
  GstVideoFilter parent;

  /* Properties, under the object lock. */
  GstTaptrOverlayMode mode;
  guint trail_length;
  gint point_radius;
  gint line_width;
  gboolean show_occluded;
  guint fill_color;
  guint fill_color_end;
  guint fill_period;
  gchar* fill_image;
  gboolean started;
  /* An image loaded by set_property while running, for the streaming thread
   * to take (object lock). */
  cv::Mat* pending_texture;

  /* Streaming state. */
  taptr_overlay::Renderer* renderer;
  gint width, height;
  gboolean have_frame_index;
  guint64 last_frame_index;
};

G_DEFINE_TYPE(GstTaptrOverlay, gst_taptr_overlay, GST_TYPE_VIDEO_FILTER);
GST_ELEMENT_REGISTER_DEFINE(taptroverlay, "taptroverlay", GST_RANK_NONE, GST_TYPE_TAPTR_OVERLAY);

GType gst_taptr_overlay_mode_get_type(void) {
  static gsize type = 0;
  static const GEnumValue values[] = {
      {GST_TAPTR_OVERLAY_MODE_POINTS, "Draw the points and their trails", "points"},
      {GST_TAPTR_OVERLAY_MODE_EDIT, "Fill the triangulation of the points (video editing)", "edit"},
      {0, nullptr, nullptr},
  };
  if (g_once_init_enter(&type)) {
    GType t = g_enum_register_static("GstTaptrOverlayMode", values);
    g_once_init_leave(&type, t);
  }
  return type;
}

/* For tests (the test-hook signal, as taptr's): "frame", "set-info" (new caps),
 * "start", "stop", the event type name, "set-property"; throws what the
 * handler asks for (1 an error, 3 std::bad_alloc). */
static void gst_taptr_overlay_test_hook(GstTaptrOverlay* self, const char* where) {
  if (!g_signal_has_handler_pending(self, gst_taptr_overlay_signals[SIGNAL_TEST_HOOK], 0, FALSE)) return;
  gint action = 0;
  g_signal_emit(self, gst_taptr_overlay_signals[SIGNAL_TEST_HOOK], 0, where, &action);
  if (action == 1) throw std::runtime_error(std::string("error injected by the test hook at ") + where);
  if (action == 3) throw std::bad_alloc();
}

/* C++ exceptions must not unwind into GStreamer: each callback catches
 * them and reports them from its catch block with one of these. */
static void gst_taptr_overlay_failed(GstTaptrOverlay* self, const char* callback) {
  try {
    throw;
  } catch (const std::exception& e) {
    GST_ELEMENT_ERROR(self, STREAM, FAILED, ("Overlay failed: %s", e.what()), ("in the %s handler", callback));
  } catch (...) {
    GST_ELEMENT_ERROR(self, STREAM, FAILED, ("Overlay failed: an unknown exception"), ("in the %s handler", callback));
  }
}

/* Where the video can go on (a frame left undrawn). */
static void gst_taptr_overlay_failed_warning(GstTaptrOverlay* self, const char* callback) {
  try {
    throw;
  } catch (const std::exception& e) {
    GST_ELEMENT_WARNING(self, STREAM, FAILED, ("Overlay: %s failed: %s", callback, e.what()), (nullptr));
  } catch (...) {
    GST_ELEMENT_WARNING(self, STREAM, FAILED, ("Overlay: %s failed: an unknown exception", callback), (nullptr));
  }
}

/* Reads an image as 8-bit BGRA. Returns an empty Mat when it cannot. */
static cv::Mat load_texture(const char* path) {
  cv::Mat img;
  if (!g_file_test(path, G_FILE_TEST_IS_REGULAR)) return img;
  try {
    img = cv::imread(path, cv::IMREAD_UNCHANGED);
    if (img.empty()) return img;
    if (img.depth() == CV_16U)
      img.convertTo(img, CV_8U, 1.0 / 257);
    else if (img.depth() != CV_8U)
      img.convertTo(img, CV_8U);
    cv::Mat bgra;
    switch (img.channels()) {
      case 1: cv::cvtColor(img, bgra, cv::COLOR_GRAY2BGRA); break;
      case 3: cv::cvtColor(img, bgra, cv::COLOR_BGR2BGRA); break;
      case 4: bgra = img; break;
      default: return cv::Mat();
    }
    return bgra;
  } catch (const cv::Exception&) {
    return cv::Mat();
  }
}

static void gst_taptr_overlay_set_property_impl(GstTaptrOverlay* self, guint prop_id, const GValue* value,
                                                GParamSpec* pspec) {
  GObject* object = G_OBJECT(self);
  gst_taptr_overlay_test_hook(self, "set-property");

  switch (prop_id) {
    case PROP_MODE:
      GST_OBJECT_LOCK(self);
      self->mode = static_cast<GstTaptrOverlayMode>(g_value_get_enum(value));
      GST_OBJECT_UNLOCK(self);
      break;
    case PROP_TRAIL_LENGTH:
      GST_OBJECT_LOCK(self);
      self->trail_length = g_value_get_uint(value);
      GST_OBJECT_UNLOCK(self);
      break;
    case PROP_POINT_RADIUS:
      GST_OBJECT_LOCK(self);
      self->point_radius = g_value_get_int(value);
      GST_OBJECT_UNLOCK(self);
      break;
    case PROP_LINE_WIDTH:
      GST_OBJECT_LOCK(self);
      self->line_width = g_value_get_int(value);
      GST_OBJECT_UNLOCK(self);
      break;
    case PROP_SHOW_OCCLUDED:
      GST_OBJECT_LOCK(self);
      self->show_occluded = g_value_get_boolean(value);
      GST_OBJECT_UNLOCK(self);
      break;
    case PROP_FILL_COLOR:
      GST_OBJECT_LOCK(self);
      self->fill_color = g_value_get_uint(value);
      GST_OBJECT_UNLOCK(self);
      break;
    case PROP_FILL_COLOR_END:
      GST_OBJECT_LOCK(self);
      self->fill_color_end = g_value_get_uint(value);
      GST_OBJECT_UNLOCK(self);
      break;
    case PROP_FILL_PERIOD:
      GST_OBJECT_LOCK(self);
      self->fill_period = g_value_get_uint(value);
      GST_OBJECT_UNLOCK(self);
      break;
    case PROP_FILL_IMAGE: {
      const gchar* v = g_value_get_string(value);
      if (v && !*v) v = nullptr;
      /* Stopped: stored in the same locked section as the check, so that a
       * start() in progress sees it (it loads until it has the property's
       * image). Running: loaded now, and a file that does not load is
       * refused. */
      GST_OBJECT_LOCK(self);
      if (!self->started) {
        g_free(self->fill_image);
        self->fill_image = g_strdup(v);
        GST_OBJECT_UNLOCK(self);
        break;
      }
      GST_OBJECT_UNLOCK(self);
      cv::Mat* texture = new cv::Mat(v ? load_texture(v) : cv::Mat());
      if (v && texture->empty()) {
        GST_OBJECT_LOCK(self);
        g_warning("taptroverlay: cannot read the fill image \"%s\"; keeping \"%s\"", v,
                  self->fill_image ? self->fill_image : "");
        GST_OBJECT_UNLOCK(self);
        delete texture;
        break;
      }
      GST_OBJECT_LOCK(self);
      g_free(self->fill_image);
      self->fill_image = g_strdup(v);
      delete self->pending_texture;
      self->pending_texture = texture;
      GST_OBJECT_UNLOCK(self);
      break;
    }
    default:
      G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec);
      break;
  }
}

/* Locks are taken only around plain stores there: an exception (from
 * reading an image) leaves none held. */
static void gst_taptr_overlay_set_property(GObject* object, guint prop_id, const GValue* value,
                                           GParamSpec* pspec) {
  GstTaptrOverlay* self = GST_TAPTR_OVERLAY(object);
  try {
    gst_taptr_overlay_set_property_impl(self, prop_id, value, pspec);
  } catch (const std::exception& e) {
    g_warning("taptroverlay: setting %s failed: %s", pspec->name, e.what());
  } catch (...) {
    g_warning("taptroverlay: setting %s failed", pspec->name);
  }
}

static void gst_taptr_overlay_get_property(GObject* object, guint prop_id, GValue* value, GParamSpec* pspec) {
  GstTaptrOverlay* self = GST_TAPTR_OVERLAY(object);

  GST_OBJECT_LOCK(self);
  switch (prop_id) {
    case PROP_MODE: g_value_set_enum(value, self->mode); break;
    case PROP_TRAIL_LENGTH: g_value_set_uint(value, self->trail_length); break;
    case PROP_POINT_RADIUS: g_value_set_int(value, self->point_radius); break;
    case PROP_LINE_WIDTH: g_value_set_int(value, self->line_width); break;
    case PROP_SHOW_OCCLUDED: g_value_set_boolean(value, self->show_occluded); break;
    case PROP_FILL_COLOR: g_value_set_uint(value, self->fill_color); break;
    case PROP_FILL_COLOR_END: g_value_set_uint(value, self->fill_color_end); break;
    case PROP_FILL_PERIOD: g_value_set_uint(value, self->fill_period); break;
    case PROP_FILL_IMAGE: g_value_set_string(value, self->fill_image); break;
    default: G_OBJECT_WARN_INVALID_PROPERTY_ID(object, prop_id, pspec); break;
  }
  GST_OBJECT_UNLOCK(self);
}

static gboolean gst_taptr_overlay_start_impl(GstTaptrOverlay* self) {
  gst_taptr_overlay_test_hook(self, "start");

  /* set_property() loads the image only once started: one set while this
   * loads is loaded next, until the loaded one is the property's. */
  cv::Mat texture;
  for (;;) {
    GST_OBJECT_LOCK(self);
    gchar* path = g_strdup(self->fill_image);
    GST_OBJECT_UNLOCK(self);
    texture = cv::Mat();
    if (path) {
      texture = load_texture(path);
      if (texture.empty()) {
        const gboolean exists = g_file_test(path, G_FILE_TEST_IS_REGULAR);
        GST_ELEMENT_ERROR(self, RESOURCE, OPEN_READ, ("Could not read the fill image \"%s\".", path),
                          ("%s (fill-image)", exists ? "OpenCV could not decode the file" : "no such file"));
        g_free(path);
        return FALSE;
      }
      GST_INFO_OBJECT(self, "fill image %s: %dx%d", path, texture.cols, texture.rows);
    }
    GST_OBJECT_LOCK(self);
    const gboolean current = g_strcmp0(path, self->fill_image) == 0;
    if (current) {
      self->renderer->reset();
      self->renderer->set_texture(texture);
      self->width = self->height = 0;
      self->have_frame_index = FALSE;
      delete self->pending_texture;
      self->pending_texture = nullptr;
      self->started = TRUE;
    }
    GST_OBJECT_UNLOCK(self);
    g_free(path);
    if (current) return TRUE;
  }
}

static gboolean gst_taptr_overlay_start(GstBaseTransform* trans) {
  GstTaptrOverlay* self = GST_TAPTR_OVERLAY(trans);
  try {
    return gst_taptr_overlay_start_impl(self);
  } catch (...) {
    gst_taptr_overlay_failed(self, "start");
    return FALSE;
  }
}

static gboolean gst_taptr_overlay_stop_impl(GstTaptrOverlay* self) {
  gst_taptr_overlay_test_hook(self, "stop");

  GST_OBJECT_LOCK(self);
  self->started = FALSE;
  delete self->pending_texture;
  self->pending_texture = nullptr;
  GST_OBJECT_UNLOCK(self);
  self->renderer->reset();
  self->renderer->set_texture(cv::Mat());
  return TRUE;
}

static gboolean gst_taptr_overlay_stop(GstBaseTransform* trans) {
  GstTaptrOverlay* self = GST_TAPTR_OVERLAY(trans);
  try {
    return gst_taptr_overlay_stop_impl(self);
  } catch (...) {
    gst_taptr_overlay_failed_warning(self, "stop");
    return TRUE;
  }
}

static gboolean gst_taptr_overlay_sink_event(GstBaseTransform* trans, GstEvent* event) {
  GstTaptrOverlay* self = GST_TAPTR_OVERLAY(trans);

  try {
    gst_taptr_overlay_test_hook(self, GST_EVENT_TYPE_NAME(event));
    /* After a flush (a seek) the trails and the triangulation are stale. */
    if (GST_EVENT_TYPE(event) == GST_EVENT_FLUSH_STOP) {
      self->have_frame_index = FALSE;
      self->renderer->reset();
    }
  } catch (...) {
    /* The event goes on; the drawing starts over at the next frame. */
    gst_taptr_overlay_failed_warning(self, GST_EVENT_TYPE_NAME(event));
  }
  return GST_BASE_TRANSFORM_CLASS(gst_taptr_overlay_parent_class)->sink_event(trans, event);
}

static gboolean gst_taptr_overlay_set_info(GstVideoFilter* filter, GstCaps* incaps, GstVideoInfo* in_info,
                                           GstCaps* outcaps, GstVideoInfo* out_info) {
  GstTaptrOverlay* self = GST_TAPTR_OVERLAY(filter);

  try {
    gst_taptr_overlay_test_hook(self, "set-info");
    /* Trails and triangles are in pixels of the old size. */
    if (GST_VIDEO_INFO_WIDTH(in_info) != self->width || GST_VIDEO_INFO_HEIGHT(in_info) != self->height) {
      self->renderer->reset();
      self->width = GST_VIDEO_INFO_WIDTH(in_info);
      self->height = GST_VIDEO_INFO_HEIGHT(in_info);
    }
  } catch (...) {
    gst_taptr_overlay_failed(self, "set-info");
    return FALSE;
  }
  return TRUE;
}

/* A buffer without points is passed on as it is: no writable copy. */
static GstFlowReturn gst_taptr_overlay_prepare_output_buffer(GstBaseTransform* trans, GstBuffer* input,
                                                             GstBuffer** outbuf) {
  if (!gst_buffer_get_taptr_points_meta(input)) {
    *outbuf = input;
    return GST_FLOW_OK;
  }
  return GST_BASE_TRANSFORM_CLASS(gst_taptr_overlay_parent_class)->prepare_output_buffer(trans, input, outbuf);
}

static GstFlowReturn gst_taptr_overlay_transform_ip(GstBaseTransform* trans, GstBuffer* buf) {
  if (!gst_buffer_get_taptr_points_meta(buf)) return GST_FLOW_OK;
  return GST_BASE_TRANSFORM_CLASS(gst_taptr_overlay_parent_class)->transform_ip(trans, buf);
}

static GstFlowReturn gst_taptr_overlay_draw(GstTaptrOverlay* self, GstVideoFrame* frame) {
  gst_taptr_overlay_test_hook(self, "frame");
  const GstTaptrPointsMeta* meta = gst_buffer_get_taptr_points_meta(frame->buffer);
  if (!meta) return GST_FLOW_OK;

  taptr_overlay::Settings s;
  cv::Mat* texture = nullptr;
  GST_OBJECT_LOCK(self);
  s.mode = self->mode == GST_TAPTR_OVERLAY_MODE_EDIT ? taptr_overlay::Mode::Edit : taptr_overlay::Mode::Points;
  s.trail_length = self->trail_length;
  s.point_radius = self->point_radius;
  s.line_width = self->line_width;
  s.show_occluded = self->show_occluded;
  s.fill_argb = self->fill_color;
  s.fill_end_argb = self->fill_color_end;
  s.fill_period = self->fill_period;
  texture = self->pending_texture;
  self->pending_texture = nullptr;
  GST_OBJECT_UNLOCK(self);
  if (texture) {
    self->renderer->set_texture(*texture);
    delete texture;
  }

  /* Going back in the stream (a seek without flush, a loop): start over. */
  if (self->have_frame_index && meta->frame_index < self->last_frame_index) self->renderer->reset();
  self->have_frame_index = TRUE;
  self->last_frame_index = meta->frame_index;

  const GstVideoFormatInfo* finfo = frame->info.finfo;
  taptr_overlay::Frame f;
  f.data = static_cast<uint8_t*>(GST_VIDEO_FRAME_PLANE_DATA(frame, 0));
  f.width = GST_VIDEO_FRAME_WIDTH(frame);
  f.height = GST_VIDEO_FRAME_HEIGHT(frame);
  f.stride = GST_VIDEO_FRAME_PLANE_STRIDE(frame, 0);
  f.layout.r = GST_VIDEO_FORMAT_INFO_POFFSET(finfo, GST_VIDEO_COMP_R);
  f.layout.g = GST_VIDEO_FORMAT_INFO_POFFSET(finfo, GST_VIDEO_COMP_G);
  f.layout.b = GST_VIDEO_FORMAT_INFO_POFFSET(finfo, GST_VIDEO_COMP_B);
  f.layout.a = GST_VIDEO_FORMAT_INFO_HAS_ALPHA(finfo) ? GST_VIDEO_FORMAT_INFO_POFFSET(finfo, GST_VIDEO_COMP_A) : -1;
  f.layout.pixel_stride = GST_VIDEO_FORMAT_INFO_PSTRIDE(finfo, 0);

  /* Points of a meta made for another frame size, mapped edge to edge. */
  const double sx = meta->width > 0 ? static_cast<double>(f.width) / meta->width : 1.0;
  const double sy = meta->height > 0 ? static_cast<double>(f.height) / meta->height : 1.0;
  const guint n = gst_taptr_points_meta_get_n_points(meta);
  std::vector<taptr_overlay::Point> points;
  points.reserve(n);
  for (guint i = 0; i < n; i++) {
    GstTaptrPoint p;
    if (!gst_taptr_points_meta_get_point(meta, i, &p)) continue;
    taptr_overlay::Point q;
    q.id = p.id;
    q.x = static_cast<float>((p.x + 0.5) * sx - 0.5);
    q.y = static_cast<float>((p.y + 0.5) * sy - 0.5);
    q.visible = p.visible;
    q.tracking = p.status == GST_TAPTR_POINT_STATUS_TRACKING;
    points.push_back(q);
  }

  self->renderer->render(f, points, meta->frame_index, s);
  return GST_FLOW_OK;
}

static GstFlowReturn gst_taptr_overlay_transform_frame_ip(GstVideoFilter* filter, GstVideoFrame* frame) {
  GstTaptrOverlay* self = GST_TAPTR_OVERLAY(filter);
  try {
    return gst_taptr_overlay_draw(self, frame);
  } catch (...) {
    /* A drawing failure must not stop the video: the frame leaves undrawn
     * (or drawn in part), with a warning. */
    gst_taptr_overlay_failed_warning(self, "frame");
    return GST_FLOW_OK;
  }
}

static void gst_taptr_overlay_finalize(GObject* object) {
  GstTaptrOverlay* self = GST_TAPTR_OVERLAY(object);

  g_free(self->fill_image);
  delete self->pending_texture;
  delete self->renderer;
  G_OBJECT_CLASS(gst_taptr_overlay_parent_class)->finalize(object);
}

static void gst_taptr_overlay_class_init(GstTaptrOverlayClass* klass) {
  GObjectClass* gobject_class = G_OBJECT_CLASS(klass);
  GstElementClass* element_class = GST_ELEMENT_CLASS(klass);
  GstBaseTransformClass* trans_class = GST_BASE_TRANSFORM_CLASS(klass);
  GstVideoFilterClass* filter_class = GST_VIDEO_FILTER_CLASS(klass);

  GST_DEBUG_CATEGORY_INIT(gst_taptr_overlay_debug, "taptroverlay", 0, "TAPTR point overlay");

  gobject_class->set_property = gst_taptr_overlay_set_property;
  gobject_class->get_property = gst_taptr_overlay_get_property;
  gobject_class->finalize = gst_taptr_overlay_finalize;

  const auto flags = static_cast<GParamFlags>(G_PARAM_READWRITE | G_PARAM_STATIC_STRINGS | GST_PARAM_MUTABLE_PLAYING);

  /**
   * GstTaptrOverlay:mode:
   *
   * What to draw: the points and their trails, or the edit-mode fill.
   */
  g_object_class_install_property(
      gobject_class, PROP_MODE,
      g_param_spec_enum("mode", "Mode", "What to draw: the points and their trails, or the edit fill of their "
                        "triangulation", GST_TYPE_TAPTR_OVERLAY_MODE, DEFAULT_MODE, flags));

  /**
   * GstTaptrOverlay:trail-length:
   *
   * Number of past frames a point's trail covers; 0 draws no trails.
   */
  g_object_class_install_property(
      gobject_class, PROP_TRAIL_LENGTH,
      g_param_spec_uint("trail-length", "Trail length",
                        "Number of past frames a point's trail covers, fading with age (0 = no trails)", 0,
                        MAX_TRAIL_LENGTH, DEFAULT_TRAIL_LENGTH, flags));

  /**
   * GstTaptrOverlay:point-radius:
   *
   * Radius of a point's disc or ring, in pixels.
   */
  g_object_class_install_property(
      gobject_class, PROP_POINT_RADIUS,
      g_param_spec_int("point-radius", "Point radius", "Radius of a point's disc or ring, in pixels", 1,
                       MAX_POINT_RADIUS, DEFAULT_POINT_RADIUS, flags));

  /**
   * GstTaptrOverlay:line-width:
   *
   * Width of the trails and of the rings of occluded points, in pixels.
   */
  g_object_class_install_property(
      gobject_class, PROP_LINE_WIDTH,
      g_param_spec_int("line-width", "Line width", "Width of the trails and of the rings of occluded points, in pixels",
                       1, MAX_LINE_WIDTH, DEFAULT_LINE_WIDTH, flags));

  /**
   * GstTaptrOverlay:show-occluded:
   *
   * Whether occluded points are drawn (as rings, with their trail segments).
   */
  g_object_class_install_property(
      gobject_class, PROP_SHOW_OCCLUDED,
      g_param_spec_boolean("show-occluded", "Show occluded",
                           "Draw occluded points as rings (TRUE) or hide them and their trail segments (FALSE)",
                           DEFAULT_SHOW_OCCLUDED, flags));

  /**
   * GstTaptrOverlay:fill-color:
   *
   * Colour of the edit fill, big-endian ARGB (alpha = opacity).
   */
  g_object_class_install_property(
      gobject_class, PROP_FILL_COLOR,
      g_param_spec_uint("fill-color", "Fill colour",
                        "Colour of the edit fill, big-endian ARGB, alpha = opacity (default 50 % red)", 0, G_MAXUINT32,
                        DEFAULT_FILL_COLOR, flags));

  /**
   * GstTaptrOverlay:fill-color-end:
   *
   * Second colour of the edit fill when #GstTaptrOverlay:fill-period is not
   * 0, big-endian ARGB.
   */
  g_object_class_install_property(
      gobject_class, PROP_FILL_COLOR_END,
      g_param_spec_uint("fill-color-end", "Fill end colour",
                        "With fill-period > 0: the edit fill goes from fill-color to this colour and back, "
                        "big-endian ARGB (default 50 % blue)",
                        0, G_MAXUINT32, DEFAULT_FILL_COLOR_END, flags));

  /**
   * GstTaptrOverlay:fill-period:
   *
   * Period, in frames (of the meta's frame index), of the edit fill's
   * fill-color → fill-color-end → fill-color cycle; 0 keeps fill-color.
   */
  g_object_class_install_property(
      gobject_class, PROP_FILL_PERIOD,
      g_param_spec_uint("fill-period", "Fill period",
                        "Frames for the edit fill to go from fill-color to fill-color-end and back, linearly "
                        "(0 = constant fill-color)",
                        0, MAX_FILL_PERIOD, DEFAULT_FILL_PERIOD, flags));

  /**
   * GstTaptrOverlay:fill-image:
   *
   * Image (any format OpenCV reads) for the edit fill instead of a colour.
   * Read when the element starts (an unreadable file is an error then);
   * set while running, it is read at once and refused if unreadable.
   */
  g_object_class_install_property(
      gobject_class, PROP_FILL_IMAGE,
      g_param_spec_string("fill-image", "Fill image",
                          "Image file for the edit fill instead of fill-color, stretched over the frame where "
                          "the points are triangulated and warped with them (NULL = colour fill)",
                          nullptr, flags));

  gst_element_class_set_static_metadata(element_class, "TAPTR point overlay", "Filter/Effect/Video",
                                        "Draws tracked points (GstTaptrPointsMeta), their trails, or an edit fill "
                                        "of their triangulation",
                                        "gst-taptr developers");
  gst_element_class_add_static_pad_template(element_class, &sink_template);
  gst_element_class_add_static_pad_template(element_class, &src_template);

  trans_class->start = GST_DEBUG_FUNCPTR(gst_taptr_overlay_start);
  trans_class->stop = GST_DEBUG_FUNCPTR(gst_taptr_overlay_stop);
  trans_class->sink_event = GST_DEBUG_FUNCPTR(gst_taptr_overlay_sink_event);
  trans_class->prepare_output_buffer = GST_DEBUG_FUNCPTR(gst_taptr_overlay_prepare_output_buffer);
  trans_class->transform_ip = GST_DEBUG_FUNCPTR(gst_taptr_overlay_transform_ip);
  filter_class->set_info = GST_DEBUG_FUNCPTR(gst_taptr_overlay_set_info);
  filter_class->transform_frame_ip = GST_DEBUG_FUNCPTR(gst_taptr_overlay_transform_frame_ip);

  /**
   * GstTaptrOverlay::test-hook:
   * @overlay: the element
   * @where: "frame", "set-info" (new caps), "start", "stop", an event type name
   *   ("flush-stop", ...) or "set-property"
   *
   * For tests only, not a stable interface: returns 0 to go on, 1 to make
   * the element throw an error there, 3 std::bad_alloc.
   */
  gst_taptr_overlay_signals[SIGNAL_TEST_HOOK] =
      g_signal_new("test-hook", G_TYPE_FROM_CLASS(klass), G_SIGNAL_RUN_LAST, 0, nullptr, nullptr, nullptr, G_TYPE_INT,
                   1, G_TYPE_STRING);

  gst_type_mark_as_plugin_api(GST_TYPE_TAPTR_OVERLAY_MODE, static_cast<GstPluginAPIFlags>(0));
}

static void gst_taptr_overlay_init(GstTaptrOverlay* self) {
  self->mode = DEFAULT_MODE;
  self->trail_length = DEFAULT_TRAIL_LENGTH;
  self->point_radius = DEFAULT_POINT_RADIUS;
  self->line_width = DEFAULT_LINE_WIDTH;
  self->show_occluded = DEFAULT_SHOW_OCCLUDED;
  self->fill_color = DEFAULT_FILL_COLOR;
  self->fill_color_end = DEFAULT_FILL_COLOR_END;
  self->fill_period = DEFAULT_FILL_PERIOD;
  self->fill_image = nullptr;
  self->started = FALSE;
  self->pending_texture = nullptr;
  self->renderer = new taptr_overlay::Renderer();
  self->width = self->height = 0;
  self->have_frame_index = FALSE;
  self->last_frame_index = 0;

  /* Dropping frames would break the trails; drawing is cheap anyway. */
  gst_base_transform_set_qos_enabled(GST_BASE_TRANSFORM(self), FALSE);
}
