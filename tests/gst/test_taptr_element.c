/* Tests of the taptr element: buffers, metadata, latency, events, point
 * edits, properties, errors, state changes. The model is the small
 * random-weight reference model: these tests check the plumbing, not the
 * accuracy. */
#define _GNU_SOURCE              /* RTLD_NOLOAD */
#include <dlfcn.h>

#include <gst/check/gstcheck.h>
#include <gst/check/gstharness.h>
#include <gst/video/video.h>
#include <glib/gstdio.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "gsttaptrmeta.h"

#define FRAME_NS ((GstClockTime) 33333333) /* 30 fps, as gst_util_uint64_scale_int computes it */
#define PTS_OFFSET ((GstClockTime) 1000)
#define CAPS_64 "video/x-raw,format=RGB,width=64,height=64,framerate=30/1"

static gchar *model_path;
static gchar *scratch_dir;

static void
setup_paths (void)
{
  const gchar *data = g_getenv ("TAPTR_TEST_DATA");
  const gchar *scratch = g_getenv ("TAPTR_TEST_SCRATCH");
  model_path = g_build_filename (data ? data : "tests/data", "official-v1",
      "tiny-r18.weights.safetensors", NULL);
  scratch_dir = g_build_filename (scratch ? scratch : "/tmp", "element", NULL);
  g_mkdir_with_parents (scratch_dir, 0755);
  /* Load the plugin (and LibTorch) once, before the tests fork. */
  {
    GstElement *e = gst_element_factory_make ("taptr", NULL);
    if (e)
      gst_object_unref (e);
  }
}

/* A taptr element with the test model and the given properties. */
static GstElement *
make_taptr (const gchar * first_property, ...)
{
  GstElement *e = gst_element_factory_make ("taptr", NULL);
  va_list args;

  fail_unless (e != NULL, "no taptr element (GST_PLUGIN_PATH?)");
  g_object_set (e, "model", model_path, "device", "cpu", "input-size", 64, "threads", 1, NULL);
  if (first_property) {
    va_start (args, first_property);
    g_object_set_valist (G_OBJECT (e), first_property, args);
    va_end (args);
  }
  return e;
}

/* The element in a harness (PLAYING), optionally with a bus to read its
 * messages. */
static GstHarness *
harness_for (GstElement * e, GstBus ** bus)
{
  GstHarness *h;

  if (bus) {
    *bus = gst_bus_new ();
    gst_element_set_bus (e, *bus);
  }
  h = gst_harness_new_with_element (e, "sink", "src");
  gst_object_unref (e);
  gst_harness_set_src_caps_str (h, CAPS_64);
  return h;
}

/* Queued messages hold the element, which holds the bus: drop them first. */
static void
teardown_with_bus (GstHarness * h, GstBus * bus)
{
  gst_bus_set_flushing (bus, TRUE);
  gst_harness_teardown (h);
  gst_object_unref (bus);
}

static void
fill_frame (GstBuffer * buf, guint i)
{
  GstMapInfo map;
  gsize k;

  fail_unless (gst_buffer_map (buf, &map, GST_MAP_WRITE));
  for (k = 0; k < map.size; k++)
    map.data[k] = (guint8) ((k * 7 + i * 31) & 0xff);
  gst_buffer_unmap (buf, &map);
}

static GstClockTime
pts_of (guint i)
{
  return PTS_OFFSET + i * FRAME_NS;
}

/* Frame i: a data pattern of its own, PTS, DTS, duration and some flags. */
static GstBuffer *
make_frame_sized (guint i, gsize size)
{
  GstBuffer *buf = gst_buffer_new_allocate (NULL, size, NULL);

  fill_frame (buf, i);
  GST_BUFFER_PTS (buf) = pts_of (i);
  GST_BUFFER_DTS (buf) = pts_of (i) - 500;
  GST_BUFFER_DURATION (buf) = FRAME_NS;
  if (i == 0)
    GST_BUFFER_FLAG_SET (buf, GST_BUFFER_FLAG_DISCONT);
  if (i % 2)
    GST_BUFFER_FLAG_SET (buf, GST_BUFFER_FLAG_DELTA_UNIT);
  if (i % 3 == 0)
    GST_BUFFER_FLAG_SET (buf, GST_BUFFER_FLAG_MARKER);
  return buf;
}

static GstBuffer *
make_frame (guint i)
{
  return make_frame_sized (i, 64 * 64 * 3);
}

static GstBufferFlags
flags_of (guint i)
{
  guint f = 0;
  if (i == 0)
    f |= GST_BUFFER_FLAG_DISCONT;
  if (i % 2)
    f |= GST_BUFFER_FLAG_DELTA_UNIT;
  if (i % 3 == 0)
    f |= GST_BUFFER_FLAG_MARKER;
  return (GstBufferFlags) f;
}

static void
push_frames (GstHarness * h, guint first, guint count)
{
  guint i;
  for (i = first; i < first + count; i++)
    fail_unless_equals_int (gst_harness_push (h, make_frame (i)), GST_FLOW_OK);
}

/* Pushes frames first .. first + count - 1; then RECEIVED frames in all have
 * come out. */
static void
push_frames_expecting (GstHarness * h, guint first, guint count,
    guint received)
{
  push_frames (h, first, count);
  fail_unless_equals_int (gst_harness_buffers_received (h), received);
}

static gboolean
data_matches (GstBuffer * buf, guint i)
{
  GstBuffer *expected = gst_buffer_new_allocate (NULL, gst_buffer_get_size (buf), NULL);
  GstMapInfo map;
  gboolean same;

  fill_frame (expected, i);
  gst_buffer_map (expected, &map, GST_MAP_READ);
  same = gst_buffer_memcmp (buf, 0, map.data, map.size) == 0;
  gst_buffer_unmap (expected, &map);
  gst_buffer_unref (expected);
  return same;
}

/* Pulls one buffer and checks it is input frame i, unmodified, with a meta
 * of n_points points for a width x height frame. */
static GstBuffer *
pull_checked (GstHarness * h, guint i, guint64 frame_index, guint n_points, guint width, guint height)
{
  GstBuffer *buf = gst_harness_pull (h);
  GstTaptrPointsMeta *meta;

  fail_unless (buf != NULL);
  fail_unless_equals_uint64 (GST_BUFFER_PTS (buf), pts_of (i));
  fail_unless_equals_uint64 (GST_BUFFER_DTS (buf), pts_of (i) - 500);
  fail_unless_equals_uint64 (GST_BUFFER_DURATION (buf), FRAME_NS);
  fail_unless_equals_int (GST_BUFFER_FLAGS (buf) & (GST_BUFFER_FLAG_DISCONT | GST_BUFFER_FLAG_DELTA_UNIT |
          GST_BUFFER_FLAG_MARKER), flags_of (i));
  fail_unless (data_matches (buf, i), "data of frame %u changed", i);
  meta = gst_buffer_get_taptr_points_meta (buf);
  fail_unless (meta != NULL, "frame %u has no points meta", i);
  fail_unless_equals_uint64 (meta->frame_index, frame_index);
  fail_unless_equals_int (meta->width, width);
  fail_unless_equals_int (meta->height, height);
  fail_unless_equals_int (gst_taptr_points_meta_get_n_points (meta), n_points);
  return buf;
}

static void
pull_all_checked (GstHarness * h, guint count, guint n_points)
{
  guint i;
  for (i = 0; i < count; i++)
    gst_buffer_unref (pull_checked (h, i, i, n_points, 64, 64));
}

static gboolean
point_of (GstBuffer * buf, guint id, GstTaptrPoint * p)
{
  GstTaptrPointsMeta *meta = gst_buffer_get_taptr_points_meta (buf);
  return meta && gst_taptr_points_meta_find_point (meta, id, p);
}

/* Points 0..n_points-1 of frame i are finite and inside a width x height frame. */
static void
check_points_inside (GstBuffer * buf, guint i, guint n_points, guint width, guint height)
{
  guint id;
  for (id = 0; id < n_points; id++) {
    GstTaptrPoint p;
    fail_unless (point_of (buf, id, &p), "frame %u has no point %u", i, id);
    fail_unless (isfinite (p.x) && isfinite (p.y) && p.x >= 0 && p.x <= width - 1 && p.y >= 0 && p.y <= height - 1,
        "frame %u point %u at (%g, %g)", i, id, p.x, p.y);
  }
}

/* Records the order of buffers and events leaving the element. */
static GstPadProbeReturn
record_probe (GstPad * pad, GstPadProbeInfo * info, gpointer user_data)
{
  GString *log = user_data;
  if (info->type & GST_PAD_PROBE_TYPE_BUFFER) {
    g_string_append (log, "B");
  } else if (info->type & GST_PAD_PROBE_TYPE_EVENT_DOWNSTREAM) {
    GstEvent *ev = GST_PAD_PROBE_INFO_EVENT (info);
    switch (GST_EVENT_TYPE (ev)) {
      case GST_EVENT_STREAM_START:
      case GST_EVENT_SEGMENT:
        break;
      default:
        g_string_append_printf (log, "[%s]", GST_EVENT_TYPE_NAME (ev));
    }
  }
  return GST_PAD_PROBE_OK;
}

static GString *
record_output (GstHarness * h)
{
  GString *log = g_string_new ("");
  GstPad *src = gst_element_get_static_pad (h->element, "src");
  gst_pad_add_probe (src, GST_PAD_PROBE_TYPE_BUFFER | GST_PAD_PROBE_TYPE_EVENT_DOWNSTREAM, record_probe, log, NULL);
  gst_object_unref (src);
  return log;
}

/* ------------------------------------------------------------------------ */

GST_START_TEST (test_buffers_preserved)
{
  GstHarness *h = harness_for (make_taptr ("points", "10,10;32,32;50,20", NULL), NULL);

  push_frames (h, 0, 13);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  fail_unless_equals_int (gst_harness_buffers_received (h), 13);
  pull_all_checked (h, 13, 3);
  gst_harness_teardown (h);
}
GST_END_TEST;

GST_START_TEST (test_first_output_final)
{
  GstHarness *h = harness_for (make_taptr ("points", "20,20", NULL), NULL);
  gint window, stride, latency;

  g_object_get (h->element, "window-size", &window, "stride", &stride, "latency-frames", &latency, NULL);
  fail_unless_equals_int (window, 8);
  fail_unless_equals_int (stride, 4);
  fail_unless_equals_int (latency, 7);
  push_frames_expecting (h, 0, 7, 0);
  push_frames_expecting (h, 7, 1, 4);
  push_frames_expecting (h, 8, 3, 4);
  push_frames_expecting (h, 11, 1, 8);
  pull_all_checked (h, 8, 1);
  gst_harness_teardown (h);
}
GST_END_TEST;

GST_START_TEST (test_first_output_low_latency)
{
  GstHarness *h = harness_for (make_taptr ("points", "20,20", "latency-mode", 1, NULL), NULL);
  gint latency;

  g_object_get (h->element, "latency-frames", &latency, NULL);
  fail_unless_equals_int (latency, 3);
  push_frames_expecting (h, 0, 3, 0);
  push_frames_expecting (h, 3, 1, 4);
  push_frames_expecting (h, 4, 3, 4);
  push_frames_expecting (h, 7, 1, 8);
  pull_all_checked (h, 8, 1);
  gst_harness_teardown (h);
}
GST_END_TEST;

static GstMessage *
pop_message (GstBus * bus, GstMessageType type)
{
  return gst_bus_pop_filtered (bus, type);
}

GST_START_TEST (test_latency_query)
{
  GstBus *bus;
  GstHarness *h = harness_for (make_taptr ("points", "20,20", NULL), &bus);
  GstClockTime before, after;
  GstMessage *msg;
  GstQuery *q;
  gboolean live;
  GstClockTime min, max;

  gst_harness_set_upstream_latency (h, 10 * GST_MSECOND);
  /* Nothing processed yet: upstream + 7 frames. */
  before = gst_harness_query_latency (h);
  fail_unless_equals_uint64 (before, 10 * GST_MSECOND + 7 * FRAME_NS);
  while ((msg = pop_message (bus, GST_MESSAGE_LATENCY)))
    gst_message_unref (msg);

  push_frames (h, 0, 8);
  /* A window was decoded: its processing time is announced and added. */
  msg = pop_message (bus, GST_MESSAGE_LATENCY);
  fail_unless (msg != NULL, "no LATENCY message after the first window");
  gst_message_unref (msg);
  after = gst_harness_query_latency (h);
  fail_unless (after > before, "processing time not in the latency");

  /* Live stays live; an unbounded upstream maximum stays unbounded. */
  q = gst_query_new_latency ();
  fail_unless (gst_pad_peer_query (h->sinkpad, q));
  gst_query_parse_latency (q, &live, &min, &max);
  fail_unless (live);
  fail_unless_equals_uint64 (min, after);
  fail_unless (max == GST_CLOCK_TIME_NONE);
  gst_query_unref (q);

  teardown_with_bus (h, bus);
}
GST_END_TEST;

GST_START_TEST (test_latency_query_low_latency)
{
  GstHarness *h = harness_for (make_taptr ("points", "20,20", "latency-mode", 1, NULL), NULL);

  gst_harness_set_upstream_latency (h, 0);
  fail_unless_equals_uint64 (gst_harness_query_latency (h), 3 * FRAME_NS);
  gst_harness_teardown (h);
}
GST_END_TEST;

static const guint eos_counts[] = { 0, 1, 5, 8, 13 };

GST_START_TEST (test_eos_drains)
{
  const guint n = eos_counts[__i__];
  GstHarness *h = harness_for (make_taptr ("points", "10,10;40,30", NULL), NULL);
  GString *log = record_output (h);
  GString *expected = g_string_new ("");
  guint i;

  push_frames (h, 0, n);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  fail_unless_equals_int (gst_harness_buffers_received (h), n);
  pull_all_checked (h, n, 2);
  /* EOS leaves after every buffer. */
  for (i = 0; i < n; i++)
    g_string_append (expected, "B");
  g_string_append (expected, "[eos]");
  fail_unless (g_str_has_suffix (log->str, expected->str), "output order %s, expected ...%s", log->str, expected->str);
  g_string_free (expected, TRUE);
  g_string_free (log, TRUE);
  gst_harness_teardown (h);
}
GST_END_TEST;

GST_START_TEST (test_serialized_events_in_order)
{
  GstHarness *h = harness_for (make_taptr ("points", "20,20", NULL), NULL);
  GString *log = record_output (h);
  GstTagList *tags = gst_tag_list_new (GST_TAG_TITLE, "x", NULL);

  push_frames (h, 0, 3);
  fail_unless (gst_harness_push_event (h, gst_event_new_custom (GST_EVENT_CUSTOM_DOWNSTREAM,
              gst_structure_new_empty ("test-marker"))));
  push_frames (h, 3, 2);
  fail_unless (gst_harness_push_event (h, gst_event_new_tag (tags)));
  push_frames (h, 5, 5);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  fail_unless (g_str_has_suffix (log->str, "BBB[custom-downstream]BB[tag]BBBBB[eos]"), "output order %s", log->str);
  fail_unless_equals_int (gst_harness_buffers_received (h), 10);
  pull_all_checked (h, 10, 1);
  g_string_free (log, TRUE);
  gst_harness_teardown (h);
}
GST_END_TEST;

/* refine is on by default, with 256 support points: an element left at its
 * defaults gives the same points as refine=TRUE support-points=256. Against
 * refine=FALSE (the plain TAPTR output) the alignment alone (support-points=0)
 * leaves every buffer, its meta and the visibilities as they are; only
 * positions move, and they stay finite and close. The support points change
 * the model's output itself, visibilities included. */
GST_START_TEST (test_refine)
{
  GstBuffer *plain[12], *refined[12], *by_default[12], *supported[12];
  gboolean def;
  guint i, run, k;
  /* At the model input, then frames twice its size: a second alignment on a
   * gray copy of each frame at its own size, within the same limit from the
   * model's position (5 pixels of the model input). */
  const gint input_sizes[2] = { 64, 32 };

  {
    GstElement *e = gst_element_factory_make ("taptr", NULL);
    GParamSpec *spec;

    fail_unless (e != NULL);
    def = FALSE;
    g_object_get (e, "refine", &def, NULL);
    fail_unless (def, "refine is off by default");
    spec = g_object_class_find_property (G_OBJECT_GET_CLASS (e), "refine");
    fail_unless (spec != NULL && G_PARAM_SPEC_BOOLEAN (spec)->default_value, "refine's default value is FALSE");
    spec = g_object_class_find_property (G_OBJECT_GET_CLASS (e), "support-points");
    fail_unless (spec != NULL && G_PARAM_SPEC_UINT (spec)->default_value == 256);
    gst_object_unref (e);
  }
  for (k = 0; k < 2; k++) {
    const double limit = 5.0 * 64 / input_sizes[k];
    gboolean moved = FALSE, supported_moved = FALSE;
    /* run 0: refine=FALSE, 1: refine=TRUE support-points=0, 2: the defaults,
     * 3: refine=TRUE support-points=256 */
    for (run = 0; run < 4; run++) {
      GstElement *e = make_taptr ("points", "20,20;40,30", "input-size", input_sizes[k], NULL);
      GstHarness *h;

      if (run != 2)
        g_object_set (e, "refine", run != 0, NULL);
      if (run == 1 || run == 3)
        g_object_set (e, "support-points", run == 1 ? 0 : 256, NULL);
      h = harness_for (e, NULL);
      push_frames (h, 0, 12);
      fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
      for (i = 0; i < 12; i++)
        (run == 0 ? plain : run == 1 ? refined : run == 2 ? by_default : supported)[i] = pull_checked (h, i, i, 2, 64, 64);
      gst_harness_teardown (h);
    }
    for (i = 0; i < 12; i++) {
      guint id;
      for (id = 0; id < 2; id++) {
        GstTaptrPoint a, b, d, g;
        fail_unless (point_of (plain[i], id, &a) && point_of (refined[i], id, &b) && point_of (by_default[i], id, &d)
            && point_of (supported[i], id, &g));
        fail_unless (d.x == g.x && d.y == g.y && d.visibility == g.visibility,
            "input %d, frame %u point %u: the default gives (%g, %g), refine=TRUE support-points=256 (%g, %g)",
            input_sizes[k], i, id, d.x, d.y, g.x, g.y);
        supported_moved |= g.visibility != b.visibility;
        fail_unless (a.visibility == b.visibility && a.visible == b.visible && a.status == b.status,
            "input %d, frame %u point %u: visibility changed by refine", input_sizes[k], i, id);
        fail_unless (isfinite (b.x) && isfinite (b.y) && hypot (b.x - a.x, b.y - a.y) <= limit + 1e-3,
            "input %d, frame %u point %u: refined to (%g, %g) from (%g, %g)", input_sizes[k], i, id, b.x, b.y, a.x,
            a.y);
        moved |= a.x != b.x || a.y != b.y;
      }
      gst_buffer_unref (plain[i]);
      gst_buffer_unref (refined[i]);
      gst_buffer_unref (by_default[i]);
      gst_buffer_unref (supported[i]);
    }
    fail_unless (moved, "input %d: refine moved no point (the default equals refine=FALSE)", input_sizes[k]);
    fail_unless (supported_moved, "input %d: the support points change no visibility", input_sizes[k]);
  }

  /* A caps change mid-stream with refine on (the default): the gray copy
   * follows the new size. */
  {
    GstHarness *h = harness_for (make_taptr ("points", "20,20;40,30", "input-size", 32, NULL), NULL);
    push_frames (h, 0, 6);
    gst_harness_set_src_caps_str (h, "video/x-raw,format=RGB,width=96,height=48,framerate=30/1");
    for (i = 6; i < 12; i++)
      fail_unless_equals_int (gst_harness_push (h, make_frame_sized (i, 96 * 48 * 3)), GST_FLOW_OK);
    fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
    fail_unless_equals_int (gst_harness_buffers_received (h), 12);
    for (i = 0; i < 12; i++) {
      const gboolean old = i < 6;
      GstBuffer *b = pull_checked (h, i, i, 2, old ? 64 : 96, old ? 64 : 48);
      check_points_inside (b, i, 2, old ? 64 : 96, old ? 64 : 48);
      gst_buffer_unref (b);
    }
    gst_harness_teardown (h);
  }
}
GST_END_TEST;

GST_START_TEST (test_flush_mid_window)
{
  GstHarness *h = harness_for (make_taptr ("points", "20,20", NULL), NULL);
  GstSegment segment;
  guint i;

  push_frames_expecting (h, 100, 5, 0);
  fail_unless (gst_harness_push_event (h, gst_event_new_flush_start ()));
  fail_unless (gst_harness_push_event (h, gst_event_new_flush_stop (TRUE)));
  gst_segment_init (&segment, GST_FORMAT_TIME);
  fail_unless (gst_harness_push_event (h, gst_event_new_segment (&segment)));
  /* The held frames are gone; tracking starts again at frame 0. */
  push_frames (h, 0, 8);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  fail_unless_equals_int (gst_harness_buffers_received (h), 8);
  for (i = 0; i < 8; i++) {
    GstBuffer *b = pull_checked (h, i, i, 1, 64, 64);
    GstTaptrPoint p;
    fail_unless (point_of (b, 0, &p));
    if (i == 0) {               /* the query frame: the query position itself */
      fail_unless_equals_int (p.status, GST_TAPTR_POINT_STATUS_TRACKING);
      fail_unless (fabs (p.x - 20) < 1e-3 && fabs (p.y - 20) < 1e-3, "(%f, %f)", p.x, p.y);
    }
    gst_buffer_unref (b);
  }
  gst_harness_teardown (h);
}
GST_END_TEST;

GST_START_TEST (test_caps_change_mid_window)
{
  GstHarness *h = harness_for (make_taptr ("points", "60,3;20,40", NULL), NULL);
  GString *log = record_output (h);
  GstTaptrPoint last[2];
  guint i;

  push_frames_expecting (h, 0, 5, 0);
  /* New geometry: the held frames are decoded and leave before the caps. */
  gst_harness_set_src_caps_str (h, "video/x-raw,format=RGB,width=96,height=48,framerate=30/1");
  fail_unless_equals_int (gst_harness_buffers_received (h), 5);
  for (i = 5; i < 10; i++)
    fail_unless_equals_int (gst_harness_push (h, make_frame_sized (i, 96 * 48 * 3)), GST_FLOW_OK);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  fail_unless (g_str_has_suffix (log->str, "BBBBB[caps]BBBBB[eos]"), "output order %s", log->str);
  fail_unless_equals_int (gst_harness_buffers_received (h), 10);
  for (i = 0; i < 10; i++) {
    const gboolean old = i < 5;
    GstBuffer *b = pull_checked (h, i, i, 2, old ? 64 : 96, old ? 64 : 48);
    guint id;
    check_points_inside (b, i, 2, old ? 64 : 96, old ? 64 : 48);
    for (id = 0; id < 2; id++) {
      GstTaptrPoint p;
      fail_unless (point_of (b, id, &p));
      if (i == 0 && id == 0)
        fail_unless (fabs (p.x - 60) < 1e-3 && fabs (p.y - 3) < 1e-3, "(%f, %f)", p.x, p.y);
      if (i == 5) {
        /* Tracking goes on from the last position, mapped to the new size. */
        fail_unless_equals_int (p.status, GST_TAPTR_POINT_STATUS_TRACKING);
        fail_unless (fabs (p.x - last[id].x / 63 * 95) < 1e-2, "x %f after %f", p.x, last[id].x);
        fail_unless (fabs (p.y - last[id].y / 63 * 47) < 1e-2, "y %f after %f", p.y, last[id].y);
      }
      if (i == 4)
        last[id] = p;
    }
    gst_buffer_unref (b);
  }
  g_string_free (log, TRUE);
  gst_harness_teardown (h);
}
GST_END_TEST;

GST_START_TEST (test_formats)
{
  static const gchar *formats[] = { "RGB", "BGR", "RGBx", "BGRx", "RGBA", "BGRA", "I420", "NV12" };
  GstHarness *h = harness_for (make_taptr ("points", "30,30", NULL), NULL);
  guint f, i = 0;

  for (f = 0; f < G_N_ELEMENTS (formats); f++) {
    gchar *caps = g_strdup_printf ("video/x-raw,format=%s,width=64,height=48,framerate=30/1", formats[f]);
    GstCaps *c = gst_caps_from_string (caps);
    GstVideoInfo info;
    guint k;
    gst_harness_set_src_caps_str (h, caps);
    fail_unless (gst_video_info_from_caps (&info, c));
    gst_caps_unref (c);
    for (k = 0; k < 2; k++, i++)
      fail_unless_equals_int (gst_harness_push (h, make_frame_sized (i, GST_VIDEO_INFO_SIZE (&info))), GST_FLOW_OK);
    g_free (caps);
  }
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  fail_unless_equals_int (gst_harness_buffers_received (h), 2 * G_N_ELEMENTS (formats));
  for (i = 0; i < 2 * G_N_ELEMENTS (formats); i++)
    gst_buffer_unref (pull_checked (h, i, i, 1, 64, 48));
  gst_harness_teardown (h);
}
GST_END_TEST;

GST_START_TEST (test_no_points_passthrough)
{
  GstHarness *h = harness_for (make_taptr (NULL), NULL);
  guint i;

  for (i = 0; i < 3; i++) {
    GstBuffer *in = make_frame (i);
    GstBuffer *out;
    fail_unless_equals_int (gst_harness_push (h, gst_buffer_ref (in)), GST_FLOW_OK);
    /* Out at once, the very same buffer, no meta. */
    fail_unless_equals_int (gst_harness_buffers_received (h), i + 1);
    out = gst_harness_pull (h);
    fail_unless (out == in);
    fail_unless (gst_buffer_get_taptr_points_meta (out) == NULL);
    gst_buffer_unref (out);
    gst_buffer_unref (in);
  }
  gst_harness_teardown (h);
}
GST_END_TEST;

static void
expect_point (GstBuffer * b, guint id, gdouble x, gdouble y, GstTaptrPointStatus status)
{
  GstTaptrPoint p;
  fail_unless (point_of (b, id, &p), "no point %u", id);
  fail_unless_equals_int (p.status, status);
  if (x >= 0)
    fail_unless (fabs (p.x - x) < 1e-3 && fabs (p.y - y) < 1e-3, "point %u at (%f, %f), expected (%f, %f)", id, p.x,
        p.y, x, y);
}

GST_START_TEST (test_point_selection)
{
  gchar *qfile = g_build_filename (scratch_dir, "queries.csv", NULL);
  GstHarness *h;
  GstBuffer *b;
  guint i;
  const gdouble c3[3] = { -0.5 + 64.0 / 6, -0.5 + 64.0 / 2, -0.5 + 64.0 * 5 / 6 };

  fail_unless (g_file_set_contents (qfile, "t,x,y\n# a comment\n0,5,6\n3,40,41\n", -1, NULL));
  /* ids: listed points (0, 1), grid (2..10), query file (11, 12). */
  h = harness_for (make_taptr ("points", "1,2; 2:60,61", "grid-size", 3, "query-file", qfile, NULL), NULL);
  push_frames (h, 0, 5);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  b = pull_checked (h, 0, 0, 13, 64, 64);
  expect_point (b, 0, 1, 2, GST_TAPTR_POINT_STATUS_TRACKING);
  expect_point (b, 1, 60, 61, GST_TAPTR_POINT_STATUS_NOT_STARTED);
  for (i = 0; i < 9; i++)
    expect_point (b, 2 + i, c3[i % 3], c3[i / 3], GST_TAPTR_POINT_STATUS_TRACKING);
  expect_point (b, 11, 5, 6, GST_TAPTR_POINT_STATUS_TRACKING);
  expect_point (b, 12, 40, 41, GST_TAPTR_POINT_STATUS_NOT_STARTED);
  gst_buffer_unref (b);
  for (i = 1; i < 5; i++) {
    b = pull_checked (h, i, i, 13, 64, 64);
    if (i == 2)
      expect_point (b, 1, 60, 61, GST_TAPTR_POINT_STATUS_TRACKING);
    if (i == 3)
      expect_point (b, 12, 40, 41, GST_TAPTR_POINT_STATUS_TRACKING);
    gst_buffer_unref (b);
  }
  gst_harness_teardown (h);

  /* A grid over a region. */
  h = harness_for (make_taptr ("grid-size", 2, "grid-region", "16,16,32,32", NULL), NULL);
  push_frames (h, 0, 1);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  b = pull_checked (h, 0, 0, 4, 64, 64);
  expect_point (b, 0, 23.5, 23.5, GST_TAPTR_POINT_STATUS_TRACKING);
  expect_point (b, 3, 39.5, 39.5, GST_TAPTR_POINT_STATUS_TRACKING);
  gst_buffer_unref (b);
  gst_harness_teardown (h);
  g_free (qfile);
}
GST_END_TEST;

GST_START_TEST (test_point_outside_frame)
{
  GstBus *bus;
  GstHarness *h = harness_for (make_taptr ("points", "100,10;5,5", NULL), &bus);
  GstMessage *msg;
  GstBuffer *b;
  GError *err = NULL;

  push_frames (h, 0, 1);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  msg = pop_message (bus, GST_MESSAGE_WARNING);
  fail_unless (msg != NULL, "no warning for a point outside the frame");
  gst_message_parse_warning (msg, &err, NULL);
  fail_unless (strstr (err->message, "outside") != NULL, "%s", err->message);
  g_error_free (err);
  gst_message_unref (msg);
  b = pull_checked (h, 0, 0, 1, 64, 64);
  expect_point (b, 1, 5, 5, GST_TAPTR_POINT_STATUS_TRACKING);
  gst_buffer_unref (b);
  teardown_with_bus (h, bus);
}
GST_END_TEST;

static gboolean
has_point (GstBuffer * b, guint id)
{
  GstTaptrPoint p;
  return point_of (b, id, &p);
}

GST_START_TEST (test_edit_points_playing)
{
  GstHarness *h = harness_for (make_taptr ("points", "10,10", NULL), NULL);
  GstBuffer *b;
  gint id;
  gboolean ok;
  guint i;

  push_frames (h, 0, 8);        /* frames 0..3 out */
  pull_all_checked (h, 4, 1);

  /* Queried on the next frame (8); in the frames output after the next window. */
  g_signal_emit_by_name (h->element, "add-point", 20.0, 21.0, &id);
  fail_unless_equals_int (id, 1);
  push_frames (h, 8, 4);        /* frames 4..7 out */
  fail_unless_equals_int (gst_harness_buffers_received (h), 8);
  for (i = 4; i < 8; i++) {
    b = pull_checked (h, i, i, 2, 64, 64);
    expect_point (b, 1, 20, 21, GST_TAPTR_POINT_STATUS_NOT_STARTED);
    gst_buffer_unref (b);
  }

  g_signal_emit_by_name (h->element, "remove-point", 0, &ok);
  fail_unless (ok);
  g_signal_emit_by_name (h->element, "remove-point", 0, &ok);
  fail_if (ok, "removed twice");
  g_signal_emit_by_name (h->element, "remove-point", 999, &ok);
  fail_if (ok, "unknown id removed");
  g_signal_emit_by_name (h->element, "add-point", -1.0, 5.0, &id);
  fail_unless_equals_int (id, -1);
  g_signal_emit_by_name (h->element, "add-point", 64.0, 5.0, &id);
  fail_unless_equals_int (id, -1);
  push_frames (h, 12, 4);       /* frames 8..11 out, without point 0 */
  for (i = 8; i < 12; i++) {
    b = pull_checked (h, i, i, 1, 64, 64);
    fail_if (has_point (b, 0));
    expect_point (b, 1, i == 8 ? 20 : -1, 21, GST_TAPTR_POINT_STATUS_TRACKING);
    gst_buffer_unref (b);
  }

  /* No points left: the held frames leave at once, then passthrough. */
  g_signal_emit_by_name (h->element, "clear-points");
  push_frames_expecting (h, 16, 2, 18);
  for (i = 12; i < 16; i++)
    gst_buffer_unref (pull_checked (h, i, i, 0, 64, 64));
  for (i = 16; i < 18; i++) {
    b = gst_harness_pull (h);
    fail_unless_equals_uint64 (GST_BUFFER_PTS (b), pts_of (i));
    fail_unless (gst_buffer_get_taptr_points_meta (b) == NULL);
    gst_buffer_unref (b);
  }

  /* A new point starts a new session on the next frame. */
  g_signal_emit_by_name (h->element, "add-point", 30.0, 31.0, &id);
  fail_unless_equals_int (id, 2);
  push_frames_expecting (h, 18, 8, 22);
  for (i = 18; i < 22; i++) {
    b = pull_checked (h, i, i, 1, 64, 64);
    expect_point (b, 2, i == 18 ? 30 : -1, 31, GST_TAPTR_POINT_STATUS_TRACKING);
    gst_buffer_unref (b);
  }
  gst_harness_teardown (h);
}
GST_END_TEST;

typedef struct
{
  GstElement *element;
  volatile gint stop;
  gint edits;
} EditThread;

static gpointer
edit_thread (gpointer data)
{
  EditThread *t = data;
  while (!g_atomic_int_get (&t->stop)) {
    gint id;
    gboolean ok;
    g_signal_emit_by_name (t->element, "add-point", 12.0, 13.0, &id);
    fail_unless (id >= 0);
    g_signal_emit_by_name (t->element, "remove-point", (guint) id, &ok);
    fail_unless (ok);
    if (t->edits < 3)           /* a few that stay */
      g_signal_emit_by_name (t->element, "add-point", 40.0, 41.0, &id);
    t->edits++;
    g_usleep (5000);
  }
  return NULL;
}

GST_START_TEST (test_edit_points_from_another_thread)
{
  GstHarness *h = harness_for (make_taptr ("points", "10,10", NULL), NULL);
  EditThread t = { h->element, 0, 0 };
  GThread *thread = g_thread_new ("edits", edit_thread, &t);
  guint i;

  push_frames (h, 0, 16);
  g_atomic_int_set (&t.stop, 1);
  g_thread_join (thread);
  fail_unless (t.edits > 0);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  fail_unless_equals_int (gst_harness_buffers_received (h), 16);
  for (i = 0; i < 16; i++) {
    GstBuffer *b = gst_harness_pull (h);
    fail_unless_equals_uint64 (GST_BUFFER_PTS (b), pts_of (i));
    fail_unless (has_point (b, 0));
    gst_buffer_unref (b);
  }
  gst_harness_teardown (h);
}
GST_END_TEST;

static gchar *
read_text (const gchar * path)
{
  gchar *text = NULL;
  fail_unless (g_file_get_contents (path, &text, NULL, NULL), "cannot read %s", path);
  return text;
}

static guint
count_lines (const gchar * text)
{
  guint n = 0;
  for (; *text; text++)
    n += *text == '\n';
  return n;
}

GST_START_TEST (test_tracks_csv)
{
  gchar *path = g_build_filename (scratch_dir, "tracks.csv", NULL);
  GstHarness *h = harness_for (make_taptr ("points", "10,10;6:30,30", "tracks-location", path, NULL), NULL);
  gchar *text, **lines;
  guint i, rows = 0;

  push_frames (h, 0, 8);
  /* Written and flushed as soon as the first window is decoded. */
  text = read_text (path);
  fail_unless (g_str_has_prefix (text, "frame,pts_ns,id,x,y,visible,visibility,segment,stream_time_ns\n"), "%s", text);
  fail_unless_equals_int (count_lines (text), 1 + 4);
  g_free (text);

  push_frames (h, 8, 5);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  text = read_text (path);
  /* Point 0 on frames 0..12, point 1 from its query frame 6 on. */
  fail_unless_equals_int (count_lines (text), 1 + 13 + 7);
  lines = g_strsplit (text, "\n", -1);
  for (i = 1; lines[i] && *lines[i]; i++, rows++) {
    gchar **f = g_strsplit (lines[i], ",", -1);
    guint64 frame;
    gdouble vis;
    fail_unless_equals_int (g_strv_length (f), 9);
    frame = g_ascii_strtoull (f[0], NULL, 10);
    fail_unless_equals_uint64 (g_ascii_strtoull (f[1], NULL, 10), pts_of (frame));
    fail_unless_equals_string (f[7], "0");      /* no flush */
    /* The harness's segment starts at 0: stream time = PTS. */
    fail_unless_equals_uint64 (g_ascii_strtoull (f[8], NULL, 10), pts_of (frame));
    fail_unless (strcmp (f[2], "0") == 0 || (strcmp (f[2], "1") == 0 && frame >= 6), "%s", lines[i]);
    vis = g_ascii_strtod (f[6], NULL);
    fail_unless (vis >= 0 && vis <= 1);
    fail_unless_equals_int (atoi (f[5]), vis > 0.5);
    g_strfreev (f);
  }
  fail_unless_equals_int (rows, 20);
  g_strfreev (lines);
  g_free (text);
  gst_harness_teardown (h);
  g_free (path);
}
GST_END_TEST;

/* Across a flushing seek the frame numbers start again at 0 (as the meta's
 * frame_index), so the CSV tells the frames apart by its segment column
 * (flushes since the start): (segment, frame, id) is unique in the file,
 * and stream_time_ns gives each row's place in the stream (here the seek
 * goes 1 s on: segment time 1 s). The messages carry the same segment.
 * Catches the old behaviour: after the flush the file held frames 0..3
 * twice under the same keys, with other timestamps. */
GST_START_TEST (test_tracks_csv_across_flush)
{
  gchar *path = g_build_filename (scratch_dir, "tracks-flush.csv", NULL);
  GstBus *bus;
  GstHarness *h = harness_for (make_taptr ("points", "10,10;30,30", "tracks-location", path, "post-messages", TRUE,
          NULL), &bus);
  GHashTable *keys = g_hash_table_new_full (g_str_hash, g_str_equal, g_free, NULL);
  GstSegment segment;
  GstMessage *msg;
  gchar *text, **lines;
  guint i, rows = 0, seg1 = 0, msgs1 = 0;

  push_frames (h, 0, 8);        /* frames 0..3 written */
  fail_unless (gst_harness_push_event (h, gst_event_new_flush_start ()));
  fail_unless (gst_harness_push_event (h, gst_event_new_flush_stop (TRUE)));
  gst_segment_init (&segment, GST_FORMAT_TIME);
  segment.time = GST_SECOND;
  fail_unless (gst_harness_push_event (h, gst_event_new_segment (&segment)));
  push_frames (h, 0, 8);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  text = read_text (path);
  lines = g_strsplit (text, "\n", -1);
  for (i = 1; lines[i] && *lines[i]; i++, rows++) {
    gchar **f = g_strsplit (lines[i], ",", -1);
    gchar *key;
    guint64 frame;
    fail_unless_equals_int (g_strv_length (f), 9);
    key = g_strdup_printf ("%s/%s/%s", f[7], f[0], f[2]);
    fail_unless (g_hash_table_add (keys, key), "row %u: (segment, frame, id) %s twice", i, key);
    frame = g_ascii_strtoull (f[0], NULL, 10);
    if (strcmp (f[7], "1") == 0) {
      seg1++;
      fail_unless_equals_uint64 (g_ascii_strtoull (f[8], NULL, 10), GST_SECOND + pts_of (frame));
    } else {
      fail_unless_equals_string (f[7], "0");
      fail_unless (frame < 4);
    }
    g_strfreev (f);
  }
  fail_unless_equals_int (rows, 2 * (4 + 8));
  fail_unless_equals_int (seg1, 2 * 8);
  while ((msg = pop_message (bus, GST_MESSAGE_ELEMENT))) {
    guint64 seg = 99;
    fail_unless (gst_structure_get_uint64 (gst_message_get_structure (msg), "segment", &seg));
    msgs1 += seg == 1;
    gst_message_unref (msg);
  }
  fail_unless_equals_int (msgs1, 8);
  g_strfreev (lines);
  g_free (text);
  g_hash_table_unref (keys);
  teardown_with_bus (h, bus);
  g_free (path);
}
GST_END_TEST;

GST_START_TEST (test_post_messages)
{
  GstBus *bus;
  GstHarness *h = harness_for (make_taptr ("points", "10,10;20,30", "post-messages", TRUE, NULL), &bus);
  GstMessage *msg;
  guint n = 0;

  push_frames (h, 0, 6);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  while ((msg = pop_message (bus, GST_MESSAGE_ELEMENT))) {
    const GstStructure *s = gst_message_get_structure (msg);
    if (gst_structure_has_name (s, "taptr-points")) {
      guint64 frame, ts;
      const GValue *points;
      GstBuffer *b = gst_harness_pull (h);
      GstTaptrPointsMeta *meta = gst_buffer_get_taptr_points_meta (b);
      guint k;
      fail_unless (gst_structure_get_uint64 (s, "frame", &frame));
      fail_unless_equals_uint64 (frame, n);
      fail_unless (gst_structure_get_uint64 (s, "timestamp", &ts));
      fail_unless_equals_uint64 (ts, pts_of (n));
      points = gst_structure_get_value (s, "points");
      fail_unless (GST_VALUE_HOLDS_ARRAY (points));
      fail_unless_equals_int (gst_value_array_get_size (points), 2);
      for (k = 0; k < 2; k++) {
        const GstStructure *p = gst_value_get_structure (gst_value_array_get_value (points, k));
        GstTaptrPoint mp;
        guint id;
        gdouble x, y;
        fail_unless (gst_structure_get_uint (p, "id", &id));
        fail_unless (gst_structure_get_double (p, "x", &x));
        fail_unless (gst_structure_get_double (p, "y", &y));
        fail_unless (gst_taptr_points_meta_get_point (meta, k, &mp));
        fail_unless_equals_int (id, mp.id);
        fail_unless (fabs (x - mp.x) < 1e-4 && fabs (y - mp.y) < 1e-4);
        fail_unless (g_strcmp0 (gst_structure_get_string (p, "status"), "tracking") == 0);
      }
      gst_buffer_unref (b);
      n++;
    }
    gst_message_unref (msg);
  }
  fail_unless_equals_int (n, 6);
  teardown_with_bus (h, bus);
}
GST_END_TEST;

GST_START_TEST (test_allocation_query)
{
  GstHarness *h = harness_for (make_taptr ("points", "10,10", NULL), NULL);
  GstCaps *caps = gst_caps_from_string (CAPS_64);
  GstQuery *q = gst_query_new_allocation (caps, TRUE);
  guint size, min, max;

  /* Upstream is asked for enough buffers to cover a held window. */
  fail_unless (gst_pad_peer_query (h->srcpad, q));
  fail_unless (gst_query_get_n_allocation_pools (q) >= 1);
  gst_query_parse_nth_allocation_pool (q, 0, NULL, &size, &min, &max);
  fail_unless (min >= 8, "min buffers %u", min);
  gst_query_unref (q);
  gst_caps_unref (caps);
  gst_harness_teardown (h);
}
GST_END_TEST;

GST_START_TEST (test_invalid_properties)
{
  GstElement *e = make_taptr ("points", "5,5", "grid-region", "1,2,3,4", NULL);
  gchar *s;
  gdouble threshold;
  guint grid;
  gint threads, mode;

  ASSERT_WARNING (g_object_set (e, "device", "gpu", NULL));
  ASSERT_WARNING (g_object_set (e, "device", "cuda:x", NULL));
  g_object_get (e, "device", &s, NULL);
  fail_unless_equals_string (s, "cpu");
  g_free (s);

  ASSERT_WARNING (g_object_set (e, "points", "1,2,3", NULL));
  ASSERT_WARNING (g_object_set (e, "points", "abc", NULL));
  ASSERT_WARNING (g_object_set (e, "points", "-1,4", NULL));
  ASSERT_WARNING (g_object_set (e, "points", "x:1,4", NULL));
  g_object_get (e, "points", &s, NULL);
  fail_unless_equals_string (s, "5,5");
  g_free (s);

  ASSERT_WARNING (g_object_set (e, "grid-region", "1,2,3", NULL));
  ASSERT_WARNING (g_object_set (e, "grid-region", "0,0,0,5", NULL));
  g_object_get (e, "grid-region", &s, NULL);
  fail_unless_equals_string (s, "1,2,3,4");
  g_free (s);

  ASSERT_WARNING (g_object_set (e, "model", "", NULL));
  g_object_get (e, "model", &s, NULL);
  fail_unless_equals_string (s, model_path);
  g_free (s);

  ASSERT_WARNING (g_object_set (e, "visibility-threshold", 1.5, NULL));
  ASSERT_WARNING (g_object_set (e, "grid-size", 46, NULL));
  ASSERT_WARNING (g_object_set (e, "threads", -1, NULL));
  gst_util_set_object_arg (G_OBJECT (e), "latency-mode", "fastest");
  g_object_get (e, "visibility-threshold", &threshold, "grid-size", &grid, "threads", &threads, "latency-mode", &mode,
      NULL);
  fail_unless (threshold == 0.5);
  fail_unless_equals_int (grid, 0);
  fail_unless_equals_int (threads, 1);
  fail_unless_equals_int (mode, 0);

  /* Valid values are taken. */
  g_object_set (e, "points", "1:2.5,3; 4,5;", "grid-region", "", "device", "cuda:1", NULL);
  gst_util_set_object_arg (G_OBJECT (e), "latency-mode", "low-latency");
  g_object_get (e, "points", &s, "latency-mode", &mode, NULL);
  fail_unless_equals_string (s, "1:2.5,3; 4,5;");
  fail_unless_equals_int (mode, 1);
  g_free (s);
  gst_object_unref (e);
}
GST_END_TEST;

/* A pipeline with a taptr whose start must fail; the error names the cause. */
static void
expect_start_error (GstElement * taptr, const gchar * expected)
{
  GstElement *pipeline = gst_pipeline_new (NULL);
  GstElement *src = gst_element_factory_make ("videotestsrc", NULL);
  GstElement *sink = gst_element_factory_make ("fakesink", NULL);
  GstBus *bus = gst_element_get_bus (pipeline);
  GstMessage *msg;
  GError *err = NULL;
  gchar *debug = NULL;

  g_object_set (src, "num-buffers", 3, NULL);
  gst_bin_add_many (GST_BIN (pipeline), src, taptr, sink, NULL);
  fail_unless (gst_element_link_many (src, taptr, sink, NULL));
  /* A model that does not load must not fail NULL to READY. */
  fail_unless_equals_int (gst_element_set_state (pipeline, GST_STATE_READY), GST_STATE_CHANGE_SUCCESS);
  fail_unless_equals_int (gst_element_set_state (pipeline, GST_STATE_PLAYING), GST_STATE_CHANGE_FAILURE);
  msg = gst_bus_pop_filtered (bus, GST_MESSAGE_ERROR);
  fail_unless (msg != NULL, "no error message");
  fail_unless (GST_MESSAGE_SRC (msg) == GST_OBJECT (taptr));
  gst_message_parse_error (msg, &err, &debug);
  fail_unless (strstr (err->message, expected) != NULL, "error \"%s\" does not name \"%s\"", err->message, expected);
  g_error_free (err);
  g_free (debug);
  gst_message_unref (msg);
  fail_unless_equals_int (gst_element_set_state (pipeline, GST_STATE_NULL), GST_STATE_CHANGE_SUCCESS);
  gst_object_unref (bus);
  gst_object_unref (pipeline);
}

GST_START_TEST (test_model_errors)
{
  gchar *corrupt = g_build_filename (scratch_dir, "corrupt.safetensors", NULL);
  gchar *truncated = g_build_filename (scratch_dir, "truncated.safetensors", NULL);
  gchar *data = NULL;
  gsize len = 0;

  expect_start_error (make_taptr ("model", "/nonexistent/model.safetensors", "points", "1,1", NULL),
      "/nonexistent/model.safetensors");

  fail_unless (g_file_set_contents (corrupt, "this is not a model", -1, NULL));
  expect_start_error (make_taptr ("model", corrupt, "points", "1,1", NULL), "Cannot load the model");

  fail_unless (g_file_get_contents (model_path, &data, &len, NULL));
  fail_unless (g_file_set_contents (truncated, data, len / 2, NULL));
  expect_start_error (make_taptr ("model", truncated, "points", "1,1", NULL), truncated);
  g_free (data);

  /* The default model, when it is not where it should be. */
  g_setenv ("TAPTR_DEFAULT_MODEL", "/nonexistent/default.safetensors", TRUE);
  expect_start_error (make_taptr ("model", "default", NULL), "TAPTR_DEFAULT_MODEL");
  g_unsetenv ("TAPTR_DEFAULT_MODEL");

  expect_start_error (make_taptr ("device", "cuda:99", NULL), "cuda:99");
  expect_start_error (make_taptr ("query-file", "/nonexistent/queries.csv", NULL), "/nonexistent/queries.csv");
  expect_start_error (make_taptr ("tracks-location", "/nonexistent/dir/tracks.csv", NULL), "/nonexistent/dir/tracks.csv");
  g_free (corrupt);
  g_free (truncated);
}
GST_END_TEST;

GST_START_TEST (test_state_cycling)
{
  GstElement *pipeline = gst_parse_launch ("videotestsrc pattern=ball num-buffers=12 ! "
      "video/x-raw,format=I420,width=64,height=64,framerate=30/1 ! taptr name=t device=cpu input-size=64 threads=1 points=20,20 ! "
      "fakesink sync=false", NULL);
  GstElement *t = gst_bin_get_by_name (GST_BIN (pipeline), "t");
  GstBus *bus = gst_element_get_bus (pipeline);
  guint i;

  g_object_set (t, "model", model_path, NULL);
  for (i = 0; i < 20; i++) {
    GstStateChangeReturn ret = gst_element_set_state (pipeline, GST_STATE_PLAYING);
    fail_if (ret == GST_STATE_CHANGE_FAILURE, "cycle %u", i);
    if (i % 2 == 0) {           /* every other cycle: wait for the preroll (8 frames in) */
      ret = gst_element_get_state (pipeline, NULL, NULL, 120 * GST_SECOND);
      fail_unless_equals_int (ret, GST_STATE_CHANGE_SUCCESS);
    }
    fail_unless_equals_int (gst_element_set_state (pipeline, GST_STATE_NULL), GST_STATE_CHANGE_SUCCESS);
    fail_if (gst_bus_have_pending (bus) && gst_bus_pop_filtered (bus, GST_MESSAGE_ERROR) != NULL, "error in cycle %u",
        i);
  }
  gst_object_unref (t);
  gst_object_unref (bus);
  gst_object_unref (pipeline);
}
GST_END_TEST;

GST_START_TEST (test_pipeline_to_eos)
{
  GstElement *pipeline = gst_parse_launch ("videotestsrc pattern=ball num-buffers=10 ! "
      "video/x-raw,format=NV12,width=64,height=64,framerate=30/1 ! taptr name=t device=cpu input-size=64 threads=1 grid-size=2 ! "
      "fakesink name=sink sync=false signal-handoffs=true", NULL);
  GstElement *t = gst_bin_get_by_name (GST_BIN (pipeline), "t");
  GstBus *bus = gst_element_get_bus (pipeline);
  GstMessage *msg;

  g_object_set (t, "model", model_path, NULL);
  fail_unless (gst_element_set_state (pipeline, GST_STATE_PLAYING) != GST_STATE_CHANGE_FAILURE);
  msg = gst_bus_timed_pop_filtered (bus, 120 * GST_SECOND, GST_MESSAGE_EOS | GST_MESSAGE_ERROR);
  fail_unless (msg != NULL && GST_MESSAGE_TYPE (msg) == GST_MESSAGE_EOS);
  gst_message_unref (msg);
  fail_unless_equals_int (gst_element_set_state (pipeline, GST_STATE_NULL), GST_STATE_CHANGE_SUCCESS);
  gst_object_unref (t);
  gst_object_unref (bus);
  gst_object_unref (pipeline);
}
GST_END_TEST;

/* threads=0 (the default) chooses the thread count while streaming: a
 * stream long enough for its first trial (2 warm-up cycles, 4 at all cores,
 * 2 at one core, of a stride each) keeps every frame and its meta. */
static void
count_meta (GstElement * sink, GstBuffer * buf, GstPad * pad, gpointer user_data)
{
  if (gst_buffer_get_taptr_points_meta (buf) != NULL)
    (*(guint *) user_data)++;
}

GST_START_TEST (test_automatic_threads)
{
  GstElement *pipeline = gst_parse_launch ("videotestsrc pattern=ball num-buffers=48 ! "
      "video/x-raw,format=I420,width=64,height=64,framerate=30/1 ! taptr name=t device=cpu input-size=64 points=20,20 ! "
      "fakesink name=sink sync=false signal-handoffs=true", NULL);
  GstElement *t = gst_bin_get_by_name (GST_BIN (pipeline), "t");
  GstElement *sink = gst_bin_get_by_name (GST_BIN (pipeline), "sink");
  GstBus *bus = gst_element_get_bus (pipeline);
  GstMessage *msg;
  guint with_meta = 0;
  gint threads = -1;

  g_object_get (t, "threads", &threads, NULL);
  fail_unless_equals_int (threads, 0);
  g_object_set (t, "model", model_path, NULL);
  g_signal_connect (sink, "handoff", G_CALLBACK (count_meta), &with_meta);
  fail_unless (gst_element_set_state (pipeline, GST_STATE_PLAYING) != GST_STATE_CHANGE_FAILURE);
  msg = gst_bus_timed_pop_filtered (bus, 300 * GST_SECOND, GST_MESSAGE_EOS | GST_MESSAGE_ERROR);
  fail_unless (msg != NULL && GST_MESSAGE_TYPE (msg) == GST_MESSAGE_EOS);
  gst_message_unref (msg);
  fail_unless_equals_int (with_meta, 48);
  fail_unless_equals_int (gst_element_set_state (pipeline, GST_STATE_NULL), GST_STATE_CHANGE_SUCCESS);
  gst_object_unref (sink);
  gst_object_unref (t);
  gst_object_unref (bus);
  gst_object_unref (pipeline);
}
GST_END_TEST;

/* ------------------------------------------------------------------------ */
/* Stream semantics: flushes, cuts, interrupts, caps, allocation, ids, threads */

/* The points of two frames' metas are the same, bit for bit. */
static void
check_same_points (GstBuffer * a, GstBuffer * b, const gchar * what, guint i)
{
  GstTaptrPointsMeta *ma = gst_buffer_get_taptr_points_meta (a);
  GstTaptrPointsMeta *mb = gst_buffer_get_taptr_points_meta (b);
  guint n, k;

  fail_unless (ma != NULL && mb != NULL, "%s: frame %u has no meta", what, i);
  fail_unless_equals_uint64 (ma->frame_index, mb->frame_index);
  fail_unless_equals_int (ma->width, mb->width);
  fail_unless_equals_int (ma->height, mb->height);
  n = gst_taptr_points_meta_get_n_points (ma);
  fail_unless_equals_int (gst_taptr_points_meta_get_n_points (mb), n);
  for (k = 0; k < n; k++) {
    GstTaptrPoint p, q;
    fail_unless (gst_taptr_points_meta_get_point (ma, k, &p) && gst_taptr_points_meta_get_point (mb, k, &q));
    fail_unless (p.id == q.id && p.x == q.x && p.y == q.y && p.visibility == q.visibility && p.visible == q.visible
        && p.status == q.status, "%s: frame %u point %u at (%.9g, %.9g) visibility %.9g status %d, expected "
        "point %u at (%.9g, %.9g) visibility %.9g status %d", what, i, p.id, p.x, p.y, p.visibility, p.status, q.id,
        q.x, q.y, q.visibility, q.status);
  }
}

/* Pushes frames 0..n-1 and EOS into a new harness of e and pulls the n
 * buffers into out. */
static void
track_alone (GstElement * e, guint n, GstBuffer ** out)
{
  GstHarness *h = harness_for (e, NULL);
  guint i;

  push_frames (h, 0, n);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  fail_unless_equals_int (gst_harness_buffers_received (h), n);
  for (i = 0; i < n; i++)
    out[i] = gst_harness_pull (h);
  gst_harness_teardown (h);
}

static void
unref_buffers (GstBuffer ** b, guint n)
{
  guint i;
  for (i = 0; i < n; i++)
    gst_buffer_unref (b[i]);
}

/* After a flushing seek, a point added with add-point is queried on frame 0
 * (the first frame after the flush) at the position it was added at, and a
 * configured "t:x,y" point on its frame t counted from the flush: the
 * frames after the flush track exactly (bit for bit) as a new element given
 * both points from the start, with the same ids. Catches the old
 * behaviour: the added point kept the stream frame it had been added on
 * (8 here), so after the flush it was queried on frame 8 again and was
 * missing from the metadata of the first frames. */
GST_START_TEST (test_flush_requeries_added_points)
{
  GstHarness *h = harness_for (make_taptr ("points", "2:30,30", NULL), NULL);
  GstBuffer *expected[10];
  GstSegment segment;
  gint id;
  guint i;

  push_frames (h, 0, 8);        /* frames 0..3 out */
  g_signal_emit_by_name (h->element, "add-point", 20.0, 21.0, &id);
  fail_unless_equals_int (id, 1);
  push_frames (h, 8, 4);        /* frames 4..7 out; point 1 is queried on frame 8 */
  fail_unless_equals_int (gst_harness_buffers_received (h), 8);
  for (i = 0; i < 8; i++) {
    GstBuffer *b = pull_checked (h, i, i, i < 4 ? 1 : 2, 64, 64);
    if (i >= 4)
      expect_point (b, 1, 20, 21, GST_TAPTR_POINT_STATUS_NOT_STARTED);
    gst_buffer_unref (b);
  }

  fail_unless (gst_harness_push_event (h, gst_event_new_flush_start ()));
  fail_unless (gst_harness_push_event (h, gst_event_new_flush_stop (TRUE)));
  gst_segment_init (&segment, GST_FORMAT_TIME);
  fail_unless (gst_harness_push_event (h, gst_event_new_segment (&segment)));
  push_frames (h, 0, 10);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  fail_unless_equals_int (gst_harness_buffers_received (h), 8 + 10);

  track_alone (make_taptr ("points", "2:30,30;20,21", NULL), 10, expected);
  for (i = 0; i < 10; i++) {
    GstBuffer *b = pull_checked (h, i, i, 2, 64, 64);
    if (i == 0)
      expect_point (b, 1, 20, 21, GST_TAPTR_POINT_STATUS_TRACKING);
    if (i < 2)
      expect_point (b, 0, 30, 30, GST_TAPTR_POINT_STATUS_NOT_STARTED);
    if (i == 2)
      expect_point (b, 0, 30, 30, GST_TAPTR_POINT_STATUS_TRACKING);
    check_same_points (b, expected[i], "after the flush", i);
    gst_buffer_unref (b);
  }
  unref_buffers (expected, 10);
  gst_harness_teardown (h);
}
GST_END_TEST;

/* Records buffers and every event leaving the element, in order. */
static GstPadProbeReturn
record_all_probe (GstPad * pad, GstPadProbeInfo * info, gpointer user_data)
{
  GString *log = user_data;
  if (info->type & GST_PAD_PROBE_TYPE_BUFFER)
    g_string_append (log, "B");
  else if (info->type & GST_PAD_PROBE_TYPE_EVENT_DOWNSTREAM)
    g_string_append_printf (log, "[%s]", GST_EVENT_TYPE_NAME (GST_PAD_PROBE_INFO_EVENT (info)));
  return GST_PAD_PROBE_OK;
}

static GString *
record_all_output (GstHarness * h)
{
  GString *log = g_string_new ("");
  GstPad *src = gst_element_get_static_pad (h->element, "src");
  gst_pad_add_probe (src, GST_PAD_PROBE_TYPE_BUFFER | GST_PAD_PROBE_TYPE_EVENT_DOWNSTREAM, record_all_probe, log,
      NULL);
  gst_object_unref (src);
  return log;
}

/* A DISCONT buffer in mid-stream, a SEGMENT without a flush and a new
 * STREAM_START are cuts, as EOS is: the held buffers are decoded and leave
 * at once (before the DISCONT buffer is processed, before the event), and
 * tracking goes on with the same ids from the last positions; frame
 * numbers keep counting, and a point whose query frame comes after the
 * cuts keeps it. Catches the old behaviour: only EOS (and caps changes)
 * drained; a DISCONT buffer was tracked on as any other and a segment or
 * stream-start waited behind the held buffers until the next window. */
GST_START_TEST (test_cuts_continue_tracking)
{
  GstHarness *h = harness_for (make_taptr ("points", "20,20;40,30;14:10,50", NULL), NULL);
  GString *log = record_all_output (h);
  GstBuffer *out[18];
  GstSegment segment;
  GstBuffer *b;
  const guint cuts[3] = { 5, 9, 11 };
  guint i, k;

  gst_segment_init (&segment, GST_FORMAT_TIME);
  push_frames_expecting (h, 0, 5, 0);
  /* A DISCONT buffer: the 5 held frames leave before it is processed. */
  b = make_frame (5);
  GST_BUFFER_FLAG_SET (b, GST_BUFFER_FLAG_DISCONT);
  fail_unless_equals_int (gst_harness_push (h, b), GST_FLOW_OK);
  fail_unless_equals_int (gst_harness_buffers_received (h), 5);
  push_frames_expecting (h, 6, 3, 5);
  /* A segment without a flush (an edit): frames 5..8 leave before it. */
  fail_unless (gst_harness_push_event (h, gst_event_new_segment (&segment)));
  fail_unless_equals_int (gst_harness_buffers_received (h), 9);
  push_frames (h, 9, 2);
  /* A new stream (a playlist's next item): frames 9, 10 leave before it. */
  fail_unless (gst_harness_push_event (h, gst_event_new_stream_start ("taptr-test-second-stream")));
  fail_unless_equals_int (gst_harness_buffers_received (h), 11);
  fail_unless (gst_harness_push_event (h, gst_event_new_segment (&segment)));
  push_frames_expecting (h, 11, 7, 11);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  fail_unless_equals_int (gst_harness_buffers_received (h), 18);
  fail_unless (g_str_equal (log->str, "BBBBBBBBB[segment]BB[stream-start][segment]BBBBBBB[eos]"), "output order %s",
      log->str);

  for (i = 0; i < 18; i++) {
    GstBuffer *o = gst_harness_pull (h);
    GstTaptrPointsMeta *meta = gst_buffer_get_taptr_points_meta (o);
    GstTaptrPoint p;
    fail_unless_equals_uint64 (GST_BUFFER_PTS (o), pts_of (i));
    fail_unless (data_matches (o, i));
    fail_unless (meta != NULL);
    fail_unless_equals_uint64 (meta->frame_index, i);
    check_points_inside (o, i, 2, 64, 64);
    /* Point 2 keeps its query frame 14 through the cuts (it is in the
     * frames decoded once its query frame is held: from 11 on here). */
    fail_unless_equals_int (gst_taptr_points_meta_get_n_points (meta), i < 11 ? 2 : 3);
    if (i >= 11) {
      fail_unless (point_of (o, 2, &p));
      fail_unless_equals_int (p.status, i < 14 ? GST_TAPTR_POINT_STATUS_NOT_STARTED : GST_TAPTR_POINT_STATUS_TRACKING);
      if (i <= 14)
        fail_unless (fabs (p.x - 10) < 1e-3 && fabs (p.y - 50) < 1e-3, "frame %u: point 2 at (%f, %f)", i, p.x, p.y);
    }
    out[i] = o;
  }
  /* Points 0 and 1 go on from where they were on the frame before the cut. */
  for (k = 0; k < 3; k++) {
    guint id;
    for (id = 0; id < 2; id++) {
      GstTaptrPoint before, after;
      fail_unless (point_of (out[cuts[k] - 1], id, &before) && point_of (out[cuts[k]], id, &after));
      fail_unless_equals_int (after.status, GST_TAPTR_POINT_STATUS_TRACKING);
      fail_unless (fabs (after.x - before.x) < 1e-3 && fabs (after.y - before.y) < 1e-3,
          "cut before frame %u: point %u at (%f, %f) after (%f, %f)", cuts[k], id, after.x, after.y, before.x,
          before.y);
    }
  }
  unref_buffers (out, 18);
  g_string_free (log, TRUE);
  gst_harness_teardown (h);
}
GST_END_TEST;

static guint
count_point_messages (GstBus * bus)
{
  GstMessage *msg;
  guint n = 0;
  while ((msg = pop_message (bus, GST_MESSAGE_ELEMENT))) {
    n += gst_structure_has_name (gst_message_get_structure (msg), "taptr-points");
    gst_message_unref (msg);
  }
  return n;
}

/* The tracker stages at which a FLUSH_START is sent (test-hook), during the
 * push of frame 7, which completes the first window. */
static const gchar *flush_stages[] = {
  "buffer:frame-encode", "buffer:frame-encoded", "buffer:window-decode", "buffer:window-decoded"
};

typedef struct
{
  const gchar *at;
  GstHarness *h;
  guint sent;
} FlushAt;

static gint
flush_at_stage (GstElement * e, const gchar * where, gpointer user_data)
{
  FlushAt *f = user_data;
  if (g_str_equal (where, f->at) && f->sent++ == 0)
    fail_unless (gst_harness_push_event (f->h, gst_event_new_flush_start ()));
  return 0;
}

/* FLUSH_START stops the tracker's work at its next stage: a FLUSH_START
 * sent from the test hook at each stage boundary of the push that decodes
 * the first window (before and after frame 7's encoding, before and after
 * the window's decoder pass) makes that push return GST_FLOW_FLUSHING, and
 * none of its frames is finished: no "taptr-points" message is posted (the
 * element posts one per finished frame before it pushes it, whatever the
 * src pad then answers; the flushing return alone would not tell, as the
 * src pad is flushing too). After the flush the element tracks again from
 * frame 0. The flush comes at a known stage, not after a sleep, so the test
 * does not depend on the machine's speed. Catches the old behaviour:
 * FLUSH_START was only forwarded, the decode ran to its end and the window's
 * first frames were posted. */
GST_START_TEST (test_flush_start_interrupts_decode)
{
  GstBus *bus;
  GstHarness *h = harness_for (make_taptr ("points", "20,20;40,30", "post-messages", TRUE, NULL), &bus);
  FlushAt f = { flush_stages[__i__], h, 0 };
  GstSegment segment;
  guint i;

  push_frames (h, 0, 7);
  fail_unless_equals_int (count_point_messages (bus), 0);
  g_signal_connect (h->element, "test-hook", G_CALLBACK (flush_at_stage), &f);
  /* Frame 7 completes the first window: its push decodes it. */
  fail_unless_equals_int (gst_harness_push (h, make_frame (7)), GST_FLOW_FLUSHING);
  fail_unless_equals_int (f.sent, 1);
  fail_unless_equals_int (count_point_messages (bus), 0);
  fail_unless_equals_int (gst_harness_buffers_received (h), 0);

  fail_unless (gst_harness_push_event (h, gst_event_new_flush_stop (TRUE)));
  gst_segment_init (&segment, GST_FORMAT_TIME);
  fail_unless (gst_harness_push_event (h, gst_event_new_segment (&segment)));
  push_frames (h, 0, 2);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  fail_unless_equals_int (gst_harness_buffers_received (h), 2);
  for (i = 0; i < 2; i++) {
    GstBuffer *b = pull_checked (h, i, i, 2, 64, 64);
    expect_point (b, 0, -1, -1, GST_TAPTR_POINT_STATUS_TRACKING);
    gst_buffer_unref (b);
  }
  fail_unless_equals_int (count_point_messages (bus), 2);
  teardown_with_bus (h, bus);
}
GST_END_TEST;

/* Frame i as BGR: the same picture as make_frame (i) in RGB. */
static GstBuffer *
make_frame_bgr (guint i)
{
  GstBuffer *buf = make_frame (i);
  GstMapInfo map;
  gsize k;

  fail_unless (gst_buffer_map (buf, &map, GST_MAP_WRITE));
  for (k = 0; k + 2 < map.size; k += 3) {
    const guint8 r = map.data[k];
    map.data[k] = map.data[k + 2];
    map.data[k + 2] = r;
  }
  gst_buffer_unmap (buf, &map);
  return buf;
}

static void
push_caps_str (GstHarness * h, const gchar * caps)
{
  /* Only the caps: gst_harness_set_src_caps_str () sends a segment too,
   * which is a cut of its own. */
  fail_unless (gst_harness_push_event (h, gst_event_new_caps (gst_caps_from_string (caps))));
}

/* Caps that keep the frame size (another frame rate, another format of the
 * same size, another colorimetry) are no cut: the held buffers stay held,
 * each caps event leaves in its place behind them, and the tracks are bit
 * for bit those of the same frames without the caps changes (the BGR frames
 * carry the same picture). Catches the old behaviour: any change of the
 * video info drained the held buffers (5 would leave at the first caps
 * event) and restarted tracking from the last positions. A new size is a
 * cut: test_caps_change_mid_window. */
GST_START_TEST (test_caps_change_same_size)
{
  GstBuffer *expected[12];
  GstHarness *h;
  GString *log;
  guint i;

  track_alone (make_taptr ("points", "20,20;40,30;50,10", NULL), 12, expected);

  h = harness_for (make_taptr ("points", "20,20;40,30;50,10", NULL), NULL);
  log = record_output (h);
  push_frames (h, 0, 5);
  push_caps_str (h, "video/x-raw,format=RGB,width=64,height=64,framerate=25/1");
  fail_unless_equals_int (gst_harness_buffers_received (h), 0);
  push_frames (h, 5, 2);
  push_caps_str (h, "video/x-raw,format=BGR,width=64,height=64,framerate=25/1");
  fail_unless_equals_int (gst_harness_buffers_received (h), 0);
  fail_unless_equals_int (gst_harness_push (h, make_frame_bgr (7)), GST_FLOW_OK);
  /* The first window, as without the caps changes. */
  fail_unless_equals_int (gst_harness_buffers_received (h), 4);
  for (i = 8; i < 10; i++)
    fail_unless_equals_int (gst_harness_push (h, make_frame_bgr (i)), GST_FLOW_OK);
  push_caps_str (h, "video/x-raw,format=RGB,width=64,height=64,framerate=25/1,colorimetry=bt709");
  fail_unless_equals_int (gst_harness_buffers_received (h), 4);
  push_frames_expecting (h, 10, 2, 8);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  fail_unless (g_str_equal (log->str, "BBBBB[caps]BB[caps]BBB[caps]BB[eos]"), "output order %s", log->str);
  fail_unless_equals_int (gst_harness_buffers_received (h), 12);
  for (i = 0; i < 12; i++) {
    GstBuffer *b = gst_harness_pull (h);
    fail_unless_equals_uint64 (GST_BUFFER_PTS (b), pts_of (i));
    check_same_points (b, expected[i], "with caps changes", i);
    gst_buffer_unref (b);
  }
  unref_buffers (expected, 12);
  g_string_free (log, TRUE);
  gst_harness_teardown (h);
}
GST_END_TEST;

/* What a stand-in downstream pad answers to the ALLOCATION query. */
typedef struct
{
  gboolean answer;
  guint n_pools;
  GstBufferPool *pools[2];
  guint min[2], max[2];
} Downstream;

static gboolean
downstream_query (GstPad * pad, GstObject * parent, GstQuery * query)
{
  Downstream *d = g_object_get_data (G_OBJECT (pad), "downstream");
  guint i;

  if (GST_QUERY_TYPE (query) != GST_QUERY_ALLOCATION)
    return gst_pad_query_default (pad, parent, query);
  if (!d->answer)
    return FALSE;
  for (i = 0; i < d->n_pools; i++)
    gst_query_add_allocation_pool (query, d->pools[i], 64 * 64 * 3, d->min[i], d->max[i]);
  gst_query_add_allocation_meta (query, GST_VIDEO_META_API_TYPE, NULL);
  return TRUE;
}

/* Sends an ALLOCATION query for CAPS_64 frames into the element; downstream
 * is d (NULL: the src pad is not linked). Returns the query's answer. */
static gboolean
query_allocation (Downstream * d, GstQuery ** query)
{
  GstHarness *h = gst_harness_new_with_element (make_taptr ("points", "10,10", NULL), "sink", NULL);
  GstCaps *caps = gst_caps_from_string (CAPS_64);
  GstPad *peer = NULL;
  gboolean answered;

  gst_object_unref (h->element);        /* the harness holds it */
  if (d) {
    GstPad *src = gst_element_get_static_pad (h->element, "src");
    peer = gst_pad_new ("downstream", GST_PAD_SINK);
    g_object_set_data (G_OBJECT (peer), "downstream", d);
    gst_pad_set_query_function (peer, downstream_query);
    gst_pad_set_active (peer, TRUE);
    fail_unless_equals_int (gst_pad_link (src, peer), GST_PAD_LINK_OK);
    gst_object_unref (src);
  }
  *query = gst_query_new_allocation (caps, TRUE);
  answered = gst_pad_peer_query (h->srcpad, *query);
  gst_caps_unref (caps);
  gst_harness_teardown (h);
  if (peer) {
    gst_pad_set_active (peer, FALSE);
    gst_object_unref (peer);
  }
  return answered;
}

static void
expect_pool (GstQuery * q, guint index, GstBufferPool * pool, guint min, guint max)
{
  GstBufferPool *got = NULL;
  guint size, got_min, got_max;

  gst_query_parse_nth_allocation_pool (q, index, &got, &size, &got_min, &got_max);
  fail_unless (got == pool, "pool %u is %p, expected %p", index, got, pool);
  fail_unless_equals_int (size, 64 * 64 * 3);
  fail_unless_equals_int (got_min, min);
  fail_unless_equals_int (got_max, max);
  if (got)
    gst_object_unref (got);
}

/* The ALLOCATION query: held buffers do not go back to upstream's pool for
 * up to a window, so upstream is asked for window-size + 1 = 9 more.
 * Without an answer from downstream (src pad unlinked, or downstream says
 * FALSE) the element answers with its own proposal: no pool object, a
 * frame's size, min 9, max 0. A downstream pool gets min + 9; one whose
 * (nonzero) max is below that is removed, not changed, and the element's
 * own proposal is added if no pool is left. Catches the old behaviour: a
 * pool too small was kept with its max raised to the new min (a pool
 * changed behind downstream's back); the cases without an answer pin what
 * the old element did too. */
GST_START_TEST (test_allocation_query_pools)
{
  GstBufferPool *a = gst_buffer_pool_new (), *b = gst_buffer_pool_new ();
  Downstream d;
  GstQuery *q;

  /* No downstream. */
  fail_unless (query_allocation (NULL, &q));
  fail_unless_equals_int (gst_query_get_n_allocation_pools (q), 1);
  expect_pool (q, 0, NULL, 9, 0);
  gst_query_unref (q);

  /* Downstream does not answer. */
  memset (&d, 0, sizeof (d));
  fail_unless (query_allocation (&d, &q));
  fail_unless_equals_int (gst_query_get_n_allocation_pools (q), 1);
  expect_pool (q, 0, NULL, 9, 0);
  gst_query_unref (q);

  /* A pool without a maximum, and one whose maximum holds min + 9 (just). */
  d.answer = TRUE;
  d.n_pools = 2;
  d.pools[0] = a;
  d.min[0] = 2;
  d.max[0] = 0;
  d.pools[1] = b;
  d.min[1] = 3;
  d.max[1] = 12;
  fail_unless (query_allocation (&d, &q));
  fail_unless_equals_int (gst_query_get_n_allocation_pools (q), 2);
  expect_pool (q, 0, a, 11, 0);
  expect_pool (q, 1, b, 12, 12);
  fail_unless (gst_query_find_allocation_meta (q, GST_VIDEO_META_API_TYPE, NULL));
  gst_query_unref (q);

  /* A pool too small for min + 9 is removed; the other one stays. */
  d.max[1] = 11;
  fail_unless (query_allocation (&d, &q));
  fail_unless_equals_int (gst_query_get_n_allocation_pools (q), 1);
  expect_pool (q, 0, a, 11, 0);
  gst_query_unref (q);

  /* Only a pool too small: the element's own proposal replaces it. */
  d.n_pools = 1;
  d.pools[0] = b;
  d.min[0] = 2;
  d.max[0] = 10;
  fail_unless (query_allocation (&d, &q));
  fail_unless_equals_int (gst_query_get_n_allocation_pools (q), 1);
  expect_pool (q, 0, NULL, 9, 0);
  fail_unless (gst_query_find_allocation_meta (q, GST_VIDEO_META_API_TYPE, NULL));
  gst_query_unref (q);

  gst_object_unref (a);
  gst_object_unref (b);
}
GST_END_TEST;

/* Collects the element's debug-log warnings about add-point. */
static void
collect_warnings (GstDebugCategory * category, GstDebugLevel level, const gchar * file, const gchar * function,
    gint line, GObject * object, GstDebugMessage * message, gpointer user_data)
{
  if (level == GST_LEVEL_WARNING && g_str_has_prefix (gst_debug_message_get (message), "add-point"))
    g_ptr_array_add (user_data, g_strdup (gst_debug_message_get (message)));
}

/* add-point before the element is started (NULL, READY) is refused: -1 and
 * a warning, and the point is never tracked. Once started, even before the
 * first frame, the configured points hold ids 0, 1, ... (points, then the
 * grid, then the query file) and add-point ids follow them; after a stop
 * and a new start ids begin at 0 again. Catches the old behaviour:
 * add-point before start was queued and took id 0, and the configured
 * points were numbered after it. */
GST_START_TEST (test_add_point_ids_and_before_start)
{
  gchar *qfile = g_build_filename (scratch_dir, "ids-queries.csv", NULL);
  GPtrArray *warnings = g_ptr_array_new_with_free_func (g_free);
  GstElement *e;
  GstHarness *h;
  GstBuffer *b;
  gint id;
  guint i;

  fail_unless (g_file_set_contents (qfile, "0,5,6\n1,40,41\n", -1, NULL));
  e = make_taptr ("points", "1,2;3,4", "grid-size", 2, "query-file", qfile, NULL);
  gst_debug_set_threshold_for_name ("taptr", GST_LEVEL_WARNING);
  gst_debug_add_log_function (collect_warnings, warnings, NULL);
  g_signal_emit_by_name (e, "add-point", 10.0, 10.0, &id);
  fail_unless_equals_int (id, -1);
  fail_unless_equals_int (gst_element_set_state (e, GST_STATE_READY), GST_STATE_CHANGE_SUCCESS);
  g_signal_emit_by_name (e, "add-point", 10.0, 10.0, &id);
  fail_unless_equals_int (id, -1);
  gst_debug_remove_log_function (collect_warnings);
  fail_unless_equals_int (warnings->len, 2);
  fail_unless (strstr (g_ptr_array_index (warnings, 0), "not started") != NULL, "%s",
      (gchar *) g_ptr_array_index (warnings, 0));

  /* Started (the harness plays it): 2 listed + 4 grid + 2 from the file. */
  h = harness_for (e, NULL);
  g_signal_emit_by_name (h->element, "add-point", 30.0, 31.0, &id);
  fail_unless_equals_int (id, 8);
  push_frames (h, 0, 2);
  g_signal_emit_by_name (h->element, "add-point", 33.0, 34.0, &id);
  fail_unless_equals_int (id, 9);
  push_frames (h, 2, 2);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  b = pull_checked (h, 0, 0, 10, 64, 64);
  expect_point (b, 0, 1, 2, GST_TAPTR_POINT_STATUS_TRACKING);
  expect_point (b, 1, 3, 4, GST_TAPTR_POINT_STATUS_TRACKING);
  for (i = 2; i < 6; i++)
    expect_point (b, i, -1, -1, GST_TAPTR_POINT_STATUS_TRACKING);
  expect_point (b, 6, 5, 6, GST_TAPTR_POINT_STATUS_TRACKING);
  expect_point (b, 7, 40, 41, GST_TAPTR_POINT_STATUS_NOT_STARTED);
  expect_point (b, 8, 30, 31, GST_TAPTR_POINT_STATUS_TRACKING);
  expect_point (b, 9, 33, 34, GST_TAPTR_POINT_STATUS_NOT_STARTED);
  fail_if (has_point (b, 10));
  gst_buffer_unref (b);
  for (i = 1; i < 4; i++)
    gst_buffer_unref (pull_checked (h, i, i, 10, 64, 64));

  /* Stopped again: refused; started again: ids from 0, after the configured points. */
  fail_unless_equals_int (gst_element_set_state (h->element, GST_STATE_READY), GST_STATE_CHANGE_SUCCESS);
  g_signal_emit_by_name (h->element, "add-point", 10.0, 10.0, &id);
  fail_unless_equals_int (id, -1);
  fail_unless_equals_int (gst_element_set_state (h->element, GST_STATE_PLAYING), GST_STATE_CHANGE_SUCCESS);
  g_signal_emit_by_name (h->element, "add-point", 10.0, 10.0, &id);
  fail_unless_equals_int (id, 8);
  gst_harness_teardown (h);
  g_ptr_array_unref (warnings);
  g_free (qfile);
}
GST_END_TEST;

/* LibTorch's OpenMP thread count of the calling thread (libgomp's setting
 * is per thread): the library LibTorch loaded. */
typedef int (*OmpGetMaxThreads) (void);

static OmpGetMaxThreads
omp_get_max_threads_of_libtorch (void)
{
  void *lib = dlopen ("libgomp.so.1", RTLD_NOW | RTLD_NOLOAD);
  return lib ? (OmpGetMaxThreads) dlsym (lib, "omp_get_max_threads") : NULL;
}

typedef struct
{
  GstHarness *h;
  guint frames;
  OmpGetMaxThreads omp_get_max_threads;
  gint threads_seen_min, threads_seen_max;      /* on the streaming thread, as the frames leave */
  GstBuffer *out[12];
} ThreadsRun;

static GstPadProbeReturn
threads_probe (GstPad * pad, GstPadProbeInfo * info, gpointer user_data)
{
  ThreadsRun *r = user_data;
  const gint n = r->omp_get_max_threads ();
  r->threads_seen_min = MIN (r->threads_seen_min, n);
  r->threads_seen_max = MAX (r->threads_seen_max, n);
  return GST_PAD_PROBE_OK;
}

static void
threads_run_init (ThreadsRun * r, gint threads, OmpGetMaxThreads omp_get_max_threads)
{
  GstPad *src;

  r->h = harness_for (make_taptr ("points", "20,20;40,30", "threads", threads, NULL), NULL);
  r->frames = 12;
  r->omp_get_max_threads = omp_get_max_threads;
  r->threads_seen_min = G_MAXINT;
  r->threads_seen_max = 0;
  src = gst_element_get_static_pad (r->h->element, "src");
  gst_pad_add_probe (src, GST_PAD_PROBE_TYPE_BUFFER, threads_probe, r, NULL);
  gst_object_unref (src);
}

static gpointer
threads_run_stream (gpointer data)
{
  ThreadsRun *r = data;
  guint i;

  for (i = 0; i < r->frames; i++)
    fail_unless_equals_int (gst_harness_push (r->h, make_frame (i)), GST_FLOW_OK);
  fail_unless (gst_harness_push_event (r->h, gst_event_new_eos ()));
  return NULL;
}

static void
threads_run_finish (ThreadsRun * r)
{
  guint i;

  fail_unless_equals_int (gst_harness_buffers_received (r->h), r->frames);
  for (i = 0; i < r->frames; i++)
    r->out[i] = gst_harness_pull (r->h);
  gst_harness_teardown (r->h);
}

/* threads=N is applied on the streaming thread: two taptr elements in one
 * process, threads=1 and threads=2, streaming at the same time from two
 * threads, each run at their own count (LibTorch's OpenMP setting, read on
 * the streaming thread as the frames leave) and give exactly the tracks
 * (bit for bit) that the same element gives alone. Catches the old
 * behaviour: the count was set once, at start, on the thread that started
 * the element; LibTorch's setting is per thread and a new thread takes the
 * last value set in the process, so both streams ran at the count of the
 * element started last. */
GST_START_TEST (test_threads_per_element)
{
  OmpGetMaxThreads omp_get_max_threads = omp_get_max_threads_of_libtorch ();
  ThreadsRun alone[2], together[2];
  GThread *threads[2];
  guint k, i;

  fail_unless (omp_get_max_threads != NULL, "LibTorch's libgomp is not loaded");
  for (k = 0; k < 2; k++) {
    threads_run_init (&alone[k], k + 1, omp_get_max_threads);
    threads_run_stream (&alone[k]);
    threads_run_finish (&alone[k]);
  }
  for (k = 0; k < 2; k++)
    threads_run_init (&together[k], k + 1, omp_get_max_threads);
  for (k = 0; k < 2; k++)
    threads[k] = g_thread_new ("stream", threads_run_stream, &together[k]);
  for (k = 0; k < 2; k++) {
    g_thread_join (threads[k]);
    threads_run_finish (&together[k]);
  }
  for (k = 0; k < 2; k++) {
    const gint n = k + 1;
    fail_unless (alone[k].threads_seen_min == n && alone[k].threads_seen_max == n,
        "threads=%d alone ran at %d..%d threads", n, alone[k].threads_seen_min, alone[k].threads_seen_max);
    fail_unless (together[k].threads_seen_min == n && together[k].threads_seen_max == n,
        "threads=%d beside another element ran at %d..%d threads", n, together[k].threads_seen_min,
        together[k].threads_seen_max);
    for (i = 0; i < 12; i++)
      check_same_points (together[k].out[i], alone[k].out[i], n == 1 ? "threads=1 beside threads=2" :
          "threads=2 beside threads=1", i);
    unref_buffers (alone[k].out, 12);
    unref_buffers (together[k].out, 12);
  }
}
GST_END_TEST;



/* ------------------------------------------------------------------------ */
/* Sticky events across a flush; serialized queries behind held items */

/* As record_probe, and the serialized queries going downstream
 * ("[q:allocation]", "[q:drain]"). */
static GstPadProbeReturn
record_with_queries_probe (GstPad * pad, GstPadProbeInfo * info, gpointer user_data)
{
  if (info->type & GST_PAD_PROBE_TYPE_QUERY_DOWNSTREAM) {
    GstQuery *q = GST_PAD_PROBE_INFO_QUERY (info);
    if (GST_QUERY_TYPE (q) == GST_QUERY_ALLOCATION || GST_QUERY_TYPE (q) == GST_QUERY_DRAIN)
      g_string_append_printf ((GString *) user_data, "[q:%s]", GST_QUERY_TYPE_NAME (q));
    return GST_PAD_PROBE_OK;
  }
  return record_probe (pad, info, user_data);
}

static GString *
record_output_with_queries (GstHarness * h)
{
  GString *log = g_string_new ("");
  GstPad *src = gst_element_get_static_pad (h->element, "src");
  gst_pad_add_probe (src, GST_PAD_PROBE_TYPE_BUFFER | GST_PAD_PROBE_TYPE_EVENT_DOWNSTREAM |
      GST_PAD_PROBE_TYPE_QUERY_DOWNSTREAM | GST_PAD_PROBE_TYPE_PUSH, record_with_queries_probe, log, NULL);
  gst_object_unref (src);
  return log;
}

/* A same-size CAPS (held by design) and a TAG held behind buffers when a
 * flush comes: the buffers go, the sticky events stay and leave after
 * FLUSH_STOP, before the next buffer, so downstream has the format the
 * buffers are in. Catches the old behaviour: FLUSH_STOP dropped every held
 * item, and downstream kept RGB caps while BGR buffers came. */
GST_START_TEST (test_flush_keeps_sticky_events)
{
  GstHarness *h = harness_for (make_taptr ("points", "20,20", NULL), NULL);
  GString *log = record_output (h);
  GstSegment segment;
  GstCaps *caps;
  GstTagList *tags = NULL;
  GstEvent *tag;
  gchar *title = NULL;
  guint i;

  push_frames (h, 0, 5);
  push_caps_str (h, "video/x-raw,format=BGR,width=64,height=64,framerate=30/1");
  fail_unless (gst_harness_push_event (h, gst_event_new_tag (gst_tag_list_new (GST_TAG_TITLE, "kept", NULL))));
  fail_unless_equals_int (gst_harness_buffers_received (h), 0);
  fail_unless (gst_harness_push_event (h, gst_event_new_flush_start ()));
  fail_unless (gst_harness_push_event (h, gst_event_new_flush_stop (TRUE)));
  gst_segment_init (&segment, GST_FORMAT_TIME);
  fail_unless (gst_harness_push_event (h, gst_event_new_segment (&segment)));
  for (i = 0; i < 8; i++)
    fail_unless_equals_int (gst_harness_push (h, make_frame_bgr (i)), GST_FLOW_OK);
  fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
  fail_unless (g_str_equal (log->str, "[caps][tag]BBBBBBBB[eos]"), "output order %s",
      log->str);
  caps = gst_pad_get_current_caps (h->sinkpad);
  fail_unless (caps != NULL);
  fail_unless_equals_string (gst_structure_get_string (gst_caps_get_structure (caps, 0), "format"), "BGR");
  gst_caps_unref (caps);
  tag = gst_pad_get_sticky_event (h->sinkpad, GST_EVENT_TAG, 0);
  fail_unless (tag != NULL);
  gst_event_parse_tag (tag, &tags);
  fail_unless (gst_tag_list_get_string (tags, GST_TAG_TITLE, &title));
  fail_unless_equals_string (title, "kept");
  g_free (title);
  gst_event_unref (tag);
  fail_unless_equals_int (gst_harness_buffers_received (h), 8);
  for (i = 0; i < 8; i++) {
    GstBuffer *b = gst_harness_pull (h);
    GstTaptrPointsMeta *meta = gst_buffer_get_taptr_points_meta (b);
    fail_unless_equals_uint64 (GST_BUFFER_PTS (b), pts_of (i));
    fail_unless (meta != NULL && meta->frame_index == i && gst_taptr_points_meta_get_n_points (meta) == 1);
    gst_buffer_unref (b);
  }
  g_string_free (log, TRUE);
  gst_harness_teardown (h);
}
GST_END_TEST;

/* An ALLOCATION query behind a held CAPS waits for it: the held buffers are
 * decoded (a cut) and pushed, the caps go, then the query; with buffers
 * alone held it goes at once and they stay held. A DRAIN query drains
 * (a cut) before it goes on. Catches the old behaviour: the ALLOCATION
 * query was answered at once, ahead of the held buffers and CAPS. */
GST_START_TEST (test_serialized_queries_wait)
{
  GstHarness *h = harness_for (make_taptr ("points", "20,20", NULL), NULL);
  GString *log = record_output_with_queries (h);
  GstCaps *bgr = gst_caps_from_string ("video/x-raw,format=BGR,width=64,height=64,framerate=30/1");
  GstQuery *q;

  push_frames (h, 0, 3);
  q = gst_query_new_allocation (bgr, TRUE);
  fail_unless (gst_pad_peer_query (h->srcpad, q));
  gst_query_unref (q);
  fail_unless (g_str_equal (log->str, "[q:allocation]"), "buffers only held: %s", log->str);
  fail_unless_equals_int (gst_harness_buffers_received (h), 0);

  push_frames (h, 3, 2);
  fail_unless (gst_harness_push_event (h, gst_event_new_caps (gst_caps_ref (bgr))));
  q = gst_query_new_allocation (bgr, TRUE);
  fail_unless (gst_pad_peer_query (h->srcpad, q));
  gst_query_unref (q);
  fail_unless (g_str_equal (log->str, "[q:allocation]BBBBB[caps][q:allocation]"), "behind a caps: %s", log->str);
  fail_unless_equals_int (gst_harness_buffers_received (h), 5);

  g_string_truncate (log, 0);
  fail_unless_equals_int (gst_harness_push (h, make_frame_bgr (5)), GST_FLOW_OK);
  fail_unless_equals_int (gst_harness_push (h, make_frame_bgr (6)), GST_FLOW_OK);
  q = gst_query_new_drain ();
  gst_pad_peer_query (h->srcpad, q);
  gst_query_unref (q);
  fail_unless (g_str_equal (log->str, "BB[q:drain]"), "drain: %s", log->str);
  fail_unless_equals_int (gst_harness_buffers_received (h), 7);
  gst_caps_unref (bgr);
  g_string_free (log, TRUE);
  gst_harness_teardown (h);
}
GST_END_TEST;

/* ------------------------------------------------------------------------ */
/* C++ exceptions in the callbacks (the test-hook signal) */

#define HOOK_FLUSH (-1)         /* the hook sends FLUSH_START: the tracker throws its interrupt */

typedef struct
{
  const gchar *at;              /* the test-hook point */
  gint action;                  /* the hook's answer there, or HOOK_FLUSH */
  GstMessageType expect;        /* the message the element posts: ERROR, WARNING, or 0 for none */
} FaultCase;

/* Each callback with C++ inside, made to throw where the tracker or the
 * callback would: a tracker error (1), an interrupt (2), std::bad_alloc (3),
 * or a real FLUSH_START arriving during the window decode of a cut (a new
 * frame size, a segment, EOS), which makes the tracker throw
 * taptr::Interrupted. */
static const FaultCase fault_cases[] = {
  {"caps:window-decode", HOOK_FLUSH, 0},
  {"caps:window-decode", 1, GST_MESSAGE_ERROR},
  {"segment:window-decode", HOOK_FLUSH, 0},
  {"segment:window-decode", 1, GST_MESSAGE_ERROR},
  {"eos:window-decode", HOOK_FLUSH, 0},
  {"eos:window-decode", 3, GST_MESSAGE_ERROR},
  {"buffer:window-decode", 1, GST_MESSAGE_ERROR},
  {"buffer:frame-encode", 3, GST_MESSAGE_ERROR},
  {"caps", 3, GST_MESSAGE_ERROR},
  {"tag", 3, GST_MESSAGE_ERROR},
  {"flush-stop", 1, GST_MESSAGE_ERROR},
  {"drain", 1, GST_MESSAGE_ERROR},
  {"drain:window-decode", 2, 0},
  {"allocation", 3, GST_MESSAGE_WARNING},
  {"latency", 1, GST_MESSAGE_WARNING},
  {"add-point", 1, GST_MESSAGE_WARNING},
  {"remove-point", 3, GST_MESSAGE_WARNING},
  {"clear-points", 2, GST_MESSAGE_WARNING},
  {"PAUSED->PLAYING", 1, GST_MESSAGE_ERROR},
};

typedef struct
{
  const FaultCase *c;
  GstHarness *h;
  guint hits;
} FaultHook;

static gint
fault_hook (GstElement * e, const gchar * where, gpointer user_data)
{
  FaultHook *k = user_data;
  if (!g_str_equal (where, k->c->at) || k->hits++ > 0)
    return 0;
  if (k->c->action != HOOK_FLUSH)
    return k->c->action;
  /* On the streaming thread, inside the tracker's work: FLUSH_START only
   * raises the interrupt flag and goes downstream. */
  fail_unless (gst_harness_push_event (k->h, gst_event_new_flush_start ()));
  return 0;
}

/* Nothing aborts: the element turns each exception into the case's message
 * (an error, or a warning where the stream can go on), and after a flush
 * the element tracks again, in the new frame size where the caps changed.
 * Catches the old behaviour: taptr::Interrupted or a tracker error from the
 * cut of a new frame size (gst_taptr_set_caps) unwound into GStreamer and
 * the process aborted, as any exception outside the chain function's and
 * the cuts' try blocks did. */
GST_START_TEST (test_exceptions_do_not_escape)
{
  const FaultCase *c = &fault_cases[__i__];
  const gboolean new_size = g_str_has_prefix (c->at, "caps");
  const guint w = new_size ? 48 : 64;
  GstBus *bus;
  GstHarness *h = harness_for (make_taptr ("points", "20,20;40,30", NULL), &bus);
  FaultHook k = { c, h, 0 };
  GstMessage *msg;
  GstSegment segment;
  guint i;

  gst_segment_init (&segment, GST_FORMAT_TIME);
  push_frames (h, 0, 5);
  g_signal_connect (h->element, "test-hook", G_CALLBACK (fault_hook), &k);
  GST_INFO ("case %s, action %d", c->at, c->action);
  if (new_size) {
    gst_harness_push_event (h, gst_event_new_caps (gst_caps_from_string
            ("video/x-raw,format=RGB,width=48,height=48,framerate=30/1")));
  } else if (g_str_has_prefix (c->at, "segment")) {
    gst_harness_push_event (h, gst_event_new_segment (&segment));
  } else if (g_str_has_prefix (c->at, "eos")) {
    gst_harness_push_event (h, gst_event_new_eos ());
  } else if (g_str_has_prefix (c->at, "buffer")) {
    for (i = 5; i < 8; i++)
      gst_harness_push (h, make_frame (i));
  } else if (g_str_equal (c->at, "tag")) {
    gst_harness_push_event (h, gst_event_new_tag (gst_tag_list_new (GST_TAG_TITLE, "x", NULL)));
  } else if (g_str_equal (c->at, "flush-stop")) {
    gst_harness_push_event (h, gst_event_new_flush_start ());
    gst_harness_push_event (h, gst_event_new_flush_stop (TRUE));
  } else if (g_str_has_prefix (c->at, "drain")) {
    GstQuery *q = gst_query_new_drain ();
    gst_pad_peer_query (h->srcpad, q);
    gst_query_unref (q);
  } else if (g_str_equal (c->at, "allocation")) {
    GstCaps *caps = gst_caps_from_string (CAPS_64);
    GstQuery *q = gst_query_new_allocation (caps, TRUE);
    fail_if (gst_pad_peer_query (h->srcpad, q));
    gst_query_unref (q);
    gst_caps_unref (caps);
  } else if (g_str_equal (c->at, "latency")) {
    GstQuery *q = gst_query_new_latency ();
    fail_if (gst_pad_peer_query (h->sinkpad, q));
    gst_query_unref (q);
  } else if (g_str_equal (c->at, "add-point")) {
    gint id = 0;
    g_signal_emit_by_name (h->element, "add-point", 10.0, 10.0, &id);
    fail_unless_equals_int (id, -1);
  } else if (g_str_equal (c->at, "remove-point")) {
    gboolean ok = TRUE;
    g_signal_emit_by_name (h->element, "remove-point", (guint) 0, &ok);
    fail_if (ok);
  } else if (g_str_equal (c->at, "clear-points")) {
    g_signal_emit_by_name (h->element, "clear-points");
  } else if (g_str_equal (c->at, "PAUSED->PLAYING")) {
    gst_element_set_state (h->element, GST_STATE_PAUSED);
    fail_unless_equals_int (gst_element_set_state (h->element, GST_STATE_PLAYING), GST_STATE_CHANGE_FAILURE);
  }
  fail_unless (k.hits >= 1, "%s: the hook was not called there", c->at);

  msg = pop_message (bus, GST_MESSAGE_ERROR | GST_MESSAGE_WARNING);
  if (c->expect) {
    GError *err = NULL;
    gchar *debug = NULL;
    fail_unless (msg != NULL, "%s: no message", c->at);
    fail_unless_equals_int (GST_MESSAGE_TYPE (msg), c->expect);
    fail_unless (GST_MESSAGE_SRC (msg) == GST_OBJECT (h->element));
    if (c->expect == GST_MESSAGE_ERROR)
      gst_message_parse_error (msg, &err, &debug);
    else
      gst_message_parse_warning (msg, &err, &debug);
    GST_INFO ("%s: %s (%s)", c->at, err->message, debug);
    fail_unless (strstr (err->message, c->action == 3 ? "bad_alloc" : "test hook") != NULL, "%s: message %s",
        c->at, err->message);
    g_error_free (err);
    g_free (debug);
    gst_message_unref (msg);
  } else {
    fail_unless (msg == NULL, "%s: unexpected %" GST_PTR_FORMAT, c->at, msg);
  }
  if (c->expect == GST_MESSAGE_WARNING || c->expect == 0) {
    /* The stream goes on (after a flush: from frame 0, in the new size). */
    const gboolean flushed = c->action == HOOK_FLUSH || c->action == 2;
    guint first = 0, out, n_points = 2;     /* the edits threw before they were made */
    if (flushed) {
      gst_harness_push_event (h, gst_event_new_flush_start ());
      fail_unless (gst_harness_push_event (h, gst_event_new_flush_stop (TRUE)));
      fail_unless (gst_harness_push_event (h, gst_event_new_segment (&segment)));
      GstBuffer *stale;
      while ((stale = gst_harness_try_pull (h)))
        gst_buffer_unref (stale);
    } else {
      first = 5;
    }
    for (i = first; i < first + 8; i++)
      fail_unless_equals_int (gst_harness_push (h, make_frame_sized (i, w * w * 3)), GST_FLOW_OK);
    fail_unless (gst_harness_push_event (h, gst_event_new_eos ()));
    out = gst_harness_buffers_received (h);
    for (i = 0; i < out; i++) {
      GstBuffer *b = gst_harness_pull (h);
      GstTaptrPointsMeta *meta = gst_buffer_get_taptr_points_meta (b);
      fail_unless (meta != NULL, "%s: buffer %u has no meta", c->at, i);
      fail_unless_equals_int (gst_taptr_points_meta_get_n_points (meta), n_points);
      if (flushed)
        fail_unless_equals_int (meta->width, w);
      gst_buffer_unref (b);
    }
    fail_unless (out >= 8, "%s: %u buffers out", c->at, out);
    if (new_size) {
      GstCaps *caps = gst_pad_get_current_caps (h->sinkpad);
      GstVideoInfo info;
      fail_unless (caps && gst_video_info_from_caps (&info, caps));
      fail_unless_equals_int (GST_VIDEO_INFO_WIDTH (&info), 48);
      gst_caps_unref (caps);
    }
  }
  teardown_with_bus (h, bus);
}
GST_END_TEST;

static Suite *
taptr_element_suite (void)
{
  Suite *s = suite_create ("taptr-element");
  TCase *tc = tcase_create ("general");

  setup_paths ();
  suite_add_tcase (s, tc);
  tcase_set_timeout (tc, 600);
  tcase_add_test (tc, test_buffers_preserved);
  tcase_add_test (tc, test_first_output_final);
  tcase_add_test (tc, test_first_output_low_latency);
  tcase_add_test (tc, test_latency_query);
  tcase_add_test (tc, test_latency_query_low_latency);
  tcase_add_loop_test (tc, test_eos_drains, 0, G_N_ELEMENTS (eos_counts));
  tcase_add_test (tc, test_serialized_events_in_order);
  tcase_add_test (tc, test_refine);
  tcase_add_test (tc, test_flush_mid_window);
  tcase_add_test (tc, test_caps_change_mid_window);
  tcase_add_test (tc, test_formats);
  tcase_add_test (tc, test_no_points_passthrough);
  tcase_add_test (tc, test_point_selection);
  tcase_add_test (tc, test_point_outside_frame);
  tcase_add_test (tc, test_edit_points_playing);
  tcase_add_test (tc, test_edit_points_from_another_thread);
  tcase_add_test (tc, test_tracks_csv);
  tcase_add_test (tc, test_tracks_csv_across_flush);
  tcase_add_test (tc, test_post_messages);
  tcase_add_test (tc, test_allocation_query);
  tcase_add_test (tc, test_invalid_properties);
  tcase_add_test (tc, test_model_errors);
  tcase_add_test (tc, test_state_cycling);
  tcase_add_test (tc, test_pipeline_to_eos);
  tcase_add_test (tc, test_automatic_threads);
  tcase_add_test (tc, test_flush_requeries_added_points);
  tcase_add_test (tc, test_cuts_continue_tracking);
  tcase_add_test (tc, test_caps_change_same_size);
  tcase_add_test (tc, test_allocation_query_pools);
  tcase_add_test (tc, test_add_point_ids_and_before_start);
  tcase_add_test (tc, test_threads_per_element);
  tcase_add_test (tc, test_flush_keeps_sticky_events);
  tcase_add_test (tc, test_serialized_queries_wait);
  tcase_add_loop_test (tc, test_exceptions_do_not_escape, 0, G_N_ELEMENTS (fault_cases));
  /* A case of its own, to run alone (CK_RUN_CASE=flush-start) for the
   * repeated runs of docs/hardening.md. */
  tc = tcase_create ("flush-start");
  suite_add_tcase (s, tc);
  tcase_set_timeout (tc, 600);
  tcase_add_loop_test (tc, test_flush_start_interrupts_decode, 0, G_N_ELEMENTS (flush_stages));
  return s;
}

GST_CHECK_MAIN (taptr_element);
