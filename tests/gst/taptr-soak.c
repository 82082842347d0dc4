/* A long run of `videotestsrc ! taptr ! taptroverlay ! fakesink` with a
 * point added and one removed every --every frames, printing the process's
 * resident memory as it goes: it stays flat when nothing accumulates per
 * frame or per edit (docs/hardening.md, "Soak").
 *
 *   GST_PLUGIN_PATH=build/gst-taptr LD_LIBRARY_PATH=build/gst-taptr/meta \
 *     build/tests/gst/taptr-soak [--frames N] [--every K] [--report R]
 *       [--model M] [--input-size S]
 */
#include <gst/gst.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gsttaptrmeta.h"

typedef struct {
  GstElement *taptr;
  guint every, report;
  guint64 frames;                     /* buffers into taptr */
  guint64 frames_out, points_out;     /* buffers with meta at the sink, and their points */
  gint added[64];                     /* ids added at run time, oldest first */
  guint n_added;
  guint edits;
  long rss_first, rss_max, rss_last;  /* kB: at the first report, the largest, the last */
  guint64 rss_first_frame;
} Soak;

static long
rss_kb (void)
{
  FILE *f = fopen ("/proc/self/status", "r");
  char line[256];
  long kb = -1;

  if (!f)
    return -1;
  while (fgets (line, sizeof line, f))
    if (strncmp (line, "VmRSS:", 6) == 0)
      kb = strtol (line + 6, NULL, 10);
  fclose (f);
  return kb;
}

/* On taptr's sink pad: the edits, and the memory reports. */
static GstPadProbeReturn
on_input (GstPad * pad, GstPadProbeInfo * info, gpointer data)
{
  Soak *s = data;

  s->frames++;
  if (s->frames % s->every == 0) {
    gint id = -1;
    gboolean removed = FALSE;
    /* Positions move over the 320x240 frame, so points are queried all over it. */
    gdouble x = (gdouble) ((s->frames * 37) % 300) + 10;
    gdouble y = (gdouble) ((s->frames * 23) % 220) + 10;

    g_signal_emit_by_name (s->taptr, "add-point", x, y, &id);
    if (id < 0) {
      g_printerr ("add-point refused at frame %" G_GUINT64_FORMAT "\n", s->frames);
      exit (1);
    }
    if (s->n_added == G_N_ELEMENTS (s->added) || s->n_added >= 8) {
      g_signal_emit_by_name (s->taptr, "remove-point", (guint) s->added[0], &removed);
      if (!removed) {
        g_printerr ("remove-point %d refused\n", s->added[0]);
        exit (1);
      }
      memmove (s->added, s->added + 1, (s->n_added - 1) * sizeof (gint));
      s->n_added--;
    }
    s->added[s->n_added++] = id;
    s->edits++;
  }
  if (s->frames % s->report == 0) {
    long kb = rss_kb ();
    if (s->rss_first < 0) {
      s->rss_first = kb;
      s->rss_first_frame = s->frames;
    }
    if (kb > s->rss_max)
      s->rss_max = kb;
    s->rss_last = kb;
    g_print ("frame %6" G_GUINT64_FORMAT "  rss %7.1f MB  points out %" G_GUINT64_FORMAT "\n", s->frames,
        kb / 1024.0, s->points_out);
  }
  return GST_PAD_PROBE_OK;
}

static GstPadProbeReturn
on_output (GstPad * pad, GstPadProbeInfo * info, gpointer data)
{
  Soak *s = data;
  GstTaptrPointsMeta *meta = gst_buffer_get_taptr_points_meta (GST_PAD_PROBE_INFO_BUFFER (info));

  if (meta) {
    s->frames_out++;
    s->points_out += gst_taptr_points_meta_get_n_points (meta);
  }
  return GST_PAD_PROBE_OK;
}

int
main (int argc, char **argv)
{
  guint frames = 10000, every = 100, report = 500, input_size = 128;
  double max_growth_mb = 20;    /* the bound on resident memory's growth from the first report on */
  const gchar *model = "default";
  Soak s = { 0 };
  GstElement *pipeline, *sink;
  GstBus *bus;
  GstMessage *msg;
  gchar *desc;
  GstPad *pad;
  int status = 0;
  int i;

  gst_init (&argc, &argv);
  for (i = 1; i + 1 < argc; i += 2) {
    if (!strcmp (argv[i], "--frames"))
      frames = (guint) atoi (argv[i + 1]);
    else if (!strcmp (argv[i], "--every"))
      every = (guint) atoi (argv[i + 1]);
    else if (!strcmp (argv[i], "--report"))
      report = (guint) atoi (argv[i + 1]);
    else if (!strcmp (argv[i], "--model"))
      model = argv[i + 1];
    else if (!strcmp (argv[i], "--input-size"))
      input_size = (guint) atoi (argv[i + 1]);
    else if (!strcmp (argv[i], "--max-growth-mb"))
      max_growth_mb = g_ascii_strtod (argv[i + 1], NULL);
    else {
      g_printerr ("unknown argument %s\n", argv[i]);
      return 2;
    }
  }
  if (i != argc || every == 0 || report == 0 || frames == 0) {
    g_printerr ("usage: %s [--frames N] [--every K] [--report R] [--model M] [--input-size S] [--max-growth-mb MB]\n", argv[0]);
    return 2;
  }
  s.every = every;
  s.report = report;
  s.rss_first = s.rss_max = s.rss_last = -1;

  desc = g_strdup_printf ("videotestsrc pattern=ball num-buffers=%u ! "
      "video/x-raw,format=BGRx,width=320,height=240,framerate=30/1 ! "
      "taptr name=t model=%s input-size=%u grid-size=3 ! taptroverlay ! fakesink name=sink sync=false",
      frames, model, input_size);
  pipeline = gst_parse_launch (desc, NULL);
  g_free (desc);
  if (!pipeline) {
    g_printerr ("cannot build the pipeline (GST_PLUGIN_PATH?)\n");
    return 1;
  }
  s.taptr = gst_bin_get_by_name (GST_BIN (pipeline), "t");
  sink = gst_bin_get_by_name (GST_BIN (pipeline), "sink");
  pad = gst_element_get_static_pad (s.taptr, "sink");
  gst_pad_add_probe (pad, GST_PAD_PROBE_TYPE_BUFFER, on_input, &s, NULL);
  gst_object_unref (pad);
  pad = gst_element_get_static_pad (sink, "sink");
  gst_pad_add_probe (pad, GST_PAD_PROBE_TYPE_BUFFER, on_output, &s, NULL);
  gst_object_unref (pad);

  gst_element_set_state (pipeline, GST_STATE_PLAYING);
  bus = gst_element_get_bus (pipeline);
  msg = gst_bus_timed_pop_filtered (bus, GST_CLOCK_TIME_NONE, GST_MESSAGE_EOS | GST_MESSAGE_ERROR);
  if (GST_MESSAGE_TYPE (msg) == GST_MESSAGE_ERROR) {
    GError *err = NULL;
    gst_message_parse_error (msg, &err, NULL);
    g_printerr ("error: %s\n", err->message);
    g_error_free (err);
    status = 1;
  }
  gst_message_unref (msg);
  gst_element_set_state (pipeline, GST_STATE_NULL);
  gst_object_unref (bus);
  gst_object_unref (sink);
  gst_object_unref (s.taptr);
  gst_object_unref (pipeline);

  g_print ("frames %" G_GUINT64_FORMAT " in, %" G_GUINT64_FORMAT " out with points (%" G_GUINT64_FORMAT
      " point entries), %u edits\n", s.frames, s.frames_out, s.points_out, s.edits);
  if (s.rss_first >= 0)
    g_print ("rss: %.1f MB at frame %" G_GUINT64_FORMAT ", %.1f MB at the end, at most %.1f MB: "
        "growth %+.1f MB\n", s.rss_first / 1024.0, s.rss_first_frame, s.rss_last / 1024.0, s.rss_max / 1024.0,
        (s.rss_last - s.rss_first) / 1024.0);
  if (s.frames_out != s.frames)
    status = 1;
  /* The largest resident memory after the first report, against it: the
   * caches that fill in the first frames are in the first report already. */
  if (s.rss_first >= 0 && (s.rss_max - s.rss_first) / 1024.0 > max_growth_mb) {
    g_printerr ("FAIL: resident memory grew by %.1f MB, more than %.1f MB (--max-growth-mb)\n",
        (s.rss_max - s.rss_first) / 1024.0, max_growth_mb);
    status = 1;
  }
  gst_deinit ();
  return status;
}
