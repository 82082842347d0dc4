/* print-points: runs a pipeline with taptr and prints the tracked points of
 * every frame, read from the GstTaptrPointsMeta of the buffers that reach an
 * appsink.
 *
 *   print-points [--model FILE] [--points "x,y;..."] [--grid N] [--frames N]
 *                [--input-size N] [--threads N] [--source "LAUNCH FRAGMENT"]
 *
 * Output, one line per point and frame:
 *   frame 12 pts 400000000 id 3 x 120.51 y 64.02 visible 1 visibility 0.912 tracking
 * (pts in nanoseconds, -1 when the buffer has none)
 *
 * Built with the project (build/examples/print-points). Against an installed
 * gst-taptr:
 *   cc print-points.c $(pkg-config --cflags --libs gstreamer-app-1.0 gsttaptrmeta-1.0) \
 *      -I$(pkg-config --variable=includedir gsttaptrmeta-1.0)/gstreamer-1.0/gst/taptr
 */
#include <gst/app/gstappsink.h>
#include <gst/gst.h>

#include "gsttaptrmeta.h"

static gint64
pts_ns (GstBuffer * buf)
{
  return GST_BUFFER_PTS_IS_VALID (buf) ? (gint64) GST_BUFFER_PTS (buf) : -1;
}

static void
print_sample (GstSample * sample, guint64 * frames, guint64 * without_meta)
{
  GstBuffer *buf = gst_sample_get_buffer (sample);
  GstTaptrPointsMeta *meta = gst_buffer_get_taptr_points_meta (buf);
  guint i, n;

  (*frames)++;
  if (!meta) {                  /* taptr has no points: it passes buffers on as they are */
    (*without_meta)++;
    g_print ("pts %" G_GINT64_FORMAT " no points\n", pts_ns (buf));
    return;
  }
  n = gst_taptr_points_meta_get_n_points (meta);
  for (i = 0; i < n; i++) {
    GstTaptrPoint p;
    if (!gst_taptr_points_meta_get_point (meta, i, &p))
      continue;
    g_print ("frame %" G_GUINT64_FORMAT " pts %" G_GINT64_FORMAT " id %u x %.2f y %.2f visible %d visibility %.3f %s\n",
        meta->frame_index, pts_ns (buf), p.id, p.x, p.y, p.visible, p.visibility,
        p.status == GST_TAPTR_POINT_STATUS_TRACKING ? "tracking" : "not-started");
  }
}

int
main (int argc, char **argv)
{
  gchar *model = NULL, *points = NULL, *source = NULL;
  gint grid = 0, frames = 30, input_size = 0, threads = 0;
  GOptionEntry entries[] = {
    {"model", 'm', 0, G_OPTION_ARG_STRING, &model, "Model file (default: the installed default model)", "FILE"},
    {"points", 'p', 0, G_OPTION_ARG_STRING, &points, "Points to track, \"x,y;x,y\" (pixels of the first frame)", "LIST"},
    {"grid", 'g', 0, G_OPTION_ARG_INT, &grid, "Track an N x N grid (default 3 when no points are given)", "N"},
    {"frames", 'n', 0, G_OPTION_ARG_INT, &frames, "Frames of the test source (default 30)", "N"},
    {"input-size", 0, 0, G_OPTION_ARG_INT, &input_size, "Model input size (0 = the model's)", "N"},
    {"threads", 0, 0, G_OPTION_ARG_INT, &threads, "CPU threads (0 = all cores)", "N"},
    {"source", 's', 0, G_OPTION_ARG_STRING, &source,
        "Source part of the pipeline, up to raw video (default: videotestsrc pattern=ball, 160x120)", "LAUNCH"},
    {NULL}
  };
  GOptionContext *ctx = g_option_context_new ("- print the points taptr tracks");
  GError *err = NULL;
  GstElement *pipeline, *sink;
  GstBus *bus;
  GstSample *sample;
  gchar *desc;
  guint64 count = 0, without_meta = 0;
  gint status = 0;

  g_option_context_add_main_entries (ctx, entries, NULL);
  g_option_context_add_group (ctx, gst_init_get_option_group ());
  if (!g_option_context_parse (ctx, &argc, &argv, &err)) {
    g_printerr ("%s\n", err->message);
    return 2;
  }
  g_option_context_free (ctx);

  if (!source)
    source = g_strdup_printf ("videotestsrc pattern=ball num-buffers=%d ! video/x-raw,width=160,height=120", frames);
  if (!points && grid <= 0)
    grid = 3;
  desc = g_strdup_printf ("%s ! videoconvert ! taptr name=tracker ! appsink name=sink sync=false", source);
  pipeline = gst_parse_launch (desc, &err);
  g_free (desc);
  if (!pipeline) {
    g_printerr ("bad pipeline: %s\n", err->message);
    return 2;
  }
  {
    GstElement *tracker = gst_bin_get_by_name (GST_BIN (pipeline), "tracker");
    if (model)
      g_object_set (tracker, "model", model, NULL);
    if (points)
      g_object_set (tracker, "points", points, NULL);
    g_object_set (tracker, "grid-size", (guint) MAX (grid, 0), "input-size", (guint) MAX (input_size, 0),
        "threads", threads, NULL);
    gst_object_unref (tracker);
  }
  sink = gst_bin_get_by_name (GST_BIN (pipeline), "sink");

  if (gst_element_set_state (pipeline, GST_STATE_PLAYING) == GST_STATE_CHANGE_FAILURE) {
    status = 1;                 /* the error is on the bus */
  } else {
    while ((sample = gst_app_sink_pull_sample (GST_APP_SINK (sink)))) {
      print_sample (sample, &count, &without_meta);
      gst_sample_unref (sample);
    }
  }

  /* EOS, or an error: say which. */
  bus = gst_element_get_bus (pipeline);
  {
    GstMessage *msg = gst_bus_timed_pop_filtered (bus, 0, GST_MESSAGE_ERROR);
    if (msg) {
      GError *e = NULL;
      gchar *debug = NULL;
      gst_message_parse_error (msg, &e, &debug);
      g_printerr ("error from %s: %s\n%s\n", GST_OBJECT_NAME (GST_MESSAGE_SRC (msg)), e->message, debug ? debug : "");
      g_error_free (e);
      g_free (debug);
      gst_message_unref (msg);
      status = 1;
    }
  }
  g_printerr ("%" G_GUINT64_FORMAT " frames, %" G_GUINT64_FORMAT " without points\n", count, without_meta);
  gst_element_set_state (pipeline, GST_STATE_NULL);
  gst_object_unref (bus);
  gst_object_unref (sink);
  gst_object_unref (pipeline);
  g_free (model);
  g_free (points);
  g_free (source);
  return status;
}
