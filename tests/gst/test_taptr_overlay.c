/* Tests of taptroverlay with GstHarness: pixels of drawn points, rings,
 * trails and edit fills on known frames, channel orders, passthrough of
 * frames without points, and property validation. */

#include <math.h>
#include <stdio.h>
#include <string.h>

#include <glib/gstdio.h>
#include <gst/check/gstcheck.h>
#include <gst/check/gstharness.h>
#include <gst/video/video.h>

#include "gsttaptrmeta.h"

#define W 32
#define H 32
#define BG 0x40

typedef struct {
  guint8 r, g, b;
} Rgb;

/* The overlay's colour of a point first tracked at row y: hue 0..288
 * degrees over y / (height - 1). Written independently of the element. */
static Rgb
expected_colour (double y)
{
  double v = y / (H - 1), h = v * 288.0, r, g, b;

  if (h < 60) {
    r = 1; g = h / 60; b = 0;
  } else if (h < 120) {
    r = (120 - h) / 60; g = 1; b = 0;
  } else if (h < 180) {
    r = 0; g = 1; b = (h - 120) / 60;
  } else if (h < 240) {
    r = 0; g = (240 - h) / 60; b = 1;
  } else {
    r = (h - 240) / 60; g = 0; b = 1;
  }
  return (Rgb) { (guint8) lround (r * 255), (guint8) lround (g * 255),
      (guint8) lround (b * 255)};
}

static gchar *
caps_for (const gchar * format)
{
  return g_strdup_printf ("video/x-raw,format=%s,width=%d,height=%d,"
      "framerate=30/1,pixel-aspect-ratio=1/1", format, W, H);
}

static GstHarness *
harness_for (GstElement * element, const gchar * format)
{
  GstHarness *h = element ? gst_harness_new_with_element (element, "sink",
      "src") : gst_harness_new ("taptroverlay");
  gchar *caps = caps_for (format);

  gst_harness_set_src_caps_str (h, caps);
  gst_harness_set_sink_caps_str (h, caps);
  g_free (caps);
  return h;
}

static GstBuffer *
blank_frame (const gchar * format)
{
  GstVideoInfo info;
  GstBuffer *buf;

  gst_video_info_set_format (&info, gst_video_format_from_string (format), W,
      H);
  buf = gst_buffer_new_allocate (NULL, GST_VIDEO_INFO_SIZE (&info), NULL);
  gst_buffer_memset (buf, 0, BG, GST_VIDEO_INFO_SIZE (&info));
  return buf;
}

static void
add_point (GstTaptrPointsMeta * meta, guint id, gfloat x, gfloat y,
    gboolean visible, GstTaptrPointStatus status)
{
  gst_taptr_points_meta_add_point_values (meta, id, x, y, visible,
      visible ? 0.9f : 0.1f, status);
}

typedef struct {
  guint8 *data;
  GstMapInfo map;
  GstBuffer *buf;
  GstVideoInfo info;
} Pixels;

static void
pixels_map (Pixels * p, GstBuffer * buf, const gchar * format)
{
  gst_video_info_set_format (&p->info, gst_video_format_from_string (format),
      W, H);
  p->buf = buf;
  fail_unless (gst_buffer_map (buf, &p->map, GST_MAP_READ));
  p->data = p->map.data;
}

static void
pixels_unmap (Pixels * p)
{
  gst_buffer_unmap (p->buf, &p->map);
}

/* Pushes IN through the harness and maps the frame that comes out. */
static void
pull_pixels (Pixels * p, GstHarness * h, GstBuffer * in,
    const gchar * format)
{
  GstBuffer *out = gst_harness_push_and_pull (h, in);

  fail_unless (out != NULL, "no frame came out");
  pixels_map (p, out, format);
}

/* Unmaps and frees a frame of pull_pixels(). */
static void
release_pixels (Pixels * p)
{
  pixels_unmap (p);
  gst_buffer_unref (p->buf);
}

static Rgb
pixel_at (const Pixels * p, int x, int y)
{
  const GstVideoFormatInfo *f = p->info.finfo;
  const guint8 *px = p->data + y * GST_VIDEO_INFO_PLANE_STRIDE (&p->info, 0) +
      x * GST_VIDEO_FORMAT_INFO_PSTRIDE (f, 0);
  Rgb c;

  c.r = px[GST_VIDEO_FORMAT_INFO_POFFSET (f, GST_VIDEO_COMP_R)];
  c.g = px[GST_VIDEO_FORMAT_INFO_POFFSET (f, GST_VIDEO_COMP_G)];
  c.b = px[GST_VIDEO_FORMAT_INFO_POFFSET (f, GST_VIDEO_COMP_B)];
  return c;
}

static gboolean
is_bg (Rgb c)
{
  return c.r == BG && c.g == BG && c.b == BG;
}

static int
distance (Rgb a, Rgb b)
{
  return MAX (ABS (a.r - b.r), MAX (ABS (a.g - b.g), ABS (a.b - b.b)));
}

#define assert_rgb_near(c, e, tol) \
  fail_unless (distance ((c), (e)) <= (tol), \
      "pixel (%d,%d,%d) is not (%d,%d,%d)", (c).r, (c).g, (c).b, \
      (e).r, (e).g, (e).b)

static const gchar *all_formats[] = { "RGB", "BGR", "RGBx", "BGRx", "xRGB",
  "xBGR", "RGBA", "BGRA", "ARGB", "ABGR"
};

/* One visible point at (8, 8) and one occluded at (24, 24). */
static GstBuffer *
push_two_points (GstHarness * h, const gchar * format)
{
  GstBuffer *in = blank_frame (format);
  GstTaptrPointsMeta *meta = gst_buffer_add_taptr_points_meta (in, W, H, 0);

  add_point (meta, 1, 8, 8, TRUE, GST_TAPTR_POINT_STATUS_TRACKING);
  add_point (meta, 2, 24, 24, FALSE, GST_TAPTR_POINT_STATUS_TRACKING);
  return gst_harness_push_and_pull (h, in);
}

GST_START_TEST (test_points_all_formats)
{
  guint i;

  for (i = 0; i < G_N_ELEMENTS (all_formats); i++) {
    const gchar *format = all_formats[i];
    GstHarness *h = harness_for (NULL, format);
    GstBuffer *out = push_two_points (h, format);
    Pixels p;

    fail_unless (out != NULL);
    fail_unless (gst_buffer_get_taptr_points_meta (out) != NULL,
        "the meta must stay on the buffer");
    pixels_map (&p, out, format);
    /* Visible: a filled disc in the point's colour (channel order!). */
    assert_rgb_near (pixel_at (&p, 8, 8), expected_colour (8), 1);
    assert_rgb_near (pixel_at (&p, 10, 8), expected_colour (8), 1);
    /* Occluded: a ring; its centre is untouched, the ring is coloured. */
    fail_unless (is_bg (pixel_at (&p, 24, 24)), "%s: ring centre drawn",
        format);
    assert_rgb_near (pixel_at (&p, 28, 24), expected_colour (24), 8);
    assert_rgb_near (pixel_at (&p, 24, 20), expected_colour (24), 8);
    /* Elsewhere: untouched. */
    fail_unless (is_bg (pixel_at (&p, 0, 31)));
    fail_unless (is_bg (pixel_at (&p, 16, 16)));
    fail_unless (is_bg (pixel_at (&p, 31, 0)));
    pixels_unmap (&p);
    gst_buffer_unref (out);
    gst_harness_teardown (h);
  }
}

GST_END_TEST;

GST_START_TEST (test_hide_occluded)
{
  GstHarness *h = harness_for (NULL, "RGB");
  GstBuffer *out;
  Pixels p;

  g_object_set (h->element, "show-occluded", FALSE, NULL);
  out = push_two_points (h, "RGB");
  pixels_map (&p, out, "RGB");
  assert_rgb_near (pixel_at (&p, 8, 8), expected_colour (8), 1);
  fail_unless (is_bg (pixel_at (&p, 28, 24)), "hidden point drawn");
  fail_unless (is_bg (pixel_at (&p, 24, 20)), "hidden point drawn");
  pixels_unmap (&p);
  gst_buffer_unref (out);
  gst_harness_teardown (h);
}

GST_END_TEST;

GST_START_TEST (test_not_started_not_drawn)
{
  GstHarness *h = harness_for (NULL, "RGB");
  GstBuffer *in = blank_frame ("RGB");
  GstTaptrPointsMeta *meta = gst_buffer_add_taptr_points_meta (in, W, H, 0);
  Pixels p;

  add_point (meta, 1, 8, 8, TRUE, GST_TAPTR_POINT_STATUS_NOT_STARTED);
  pull_pixels (&p, h, in, "RGB");
  fail_unless (is_bg (pixel_at (&p, 8, 8)));
  release_pixels (&p);
  gst_harness_teardown (h);
}

GST_END_TEST;

GST_START_TEST (test_meta_of_other_size)
{
  GstHarness *h = harness_for (NULL, "BGRx");
  GstBuffer *in = blank_frame ("BGRx");
  /* Half the frame size: (3.75, 3.75) there is (8, 8) here. */
  GstTaptrPointsMeta *meta = gst_buffer_add_taptr_points_meta (in, W / 2,
      H / 2, 0);
  Pixels p;

  add_point (meta, 1, 3.75f, 3.75f, TRUE, GST_TAPTR_POINT_STATUS_TRACKING);
  pull_pixels (&p, h, in, "BGRx");
  assert_rgb_near (pixel_at (&p, 8, 8), expected_colour (8), 1);
  fail_unless (is_bg (pixel_at (&p, 3, 3)));
  release_pixels (&p);
  gst_harness_teardown (h);
}

GST_END_TEST;

/* A point moving right along y = 16, 4 px per frame, frames 0..4. */
static GstBuffer *
push_moving_point (GstHarness * h)
{
  GstBuffer *out = NULL;
  guint i;

  for (i = 0; i < 5; i++) {
    GstBuffer *in = blank_frame ("RGB");
    GstTaptrPointsMeta *meta = gst_buffer_add_taptr_points_meta (in, W, H, i);

    add_point (meta, 5, 4 + 4 * i, 16, TRUE, GST_TAPTR_POINT_STATUS_TRACKING);
    if (out)
      gst_buffer_unref (out);
    out = gst_harness_push_and_pull (h, in);
  }
  return out;
}

GST_START_TEST (test_trails)
{
  GstHarness *h = harness_for (NULL, "RGB");
  GstBuffer *out;
  Pixels p;
  Rgb colour = expected_colour (16);
  int near_old, near_new;

  g_object_set (h->element, "trail-length", 4, "point-radius", 2, NULL);
  out = push_moving_point (h);
  pixels_map (&p, out, "RGB");
  /* The current position: the disc. */
  assert_rgb_near (pixel_at (&p, 20, 16), colour, 1);
  /* The trail back to x = 4: drawn, fading with age (the segment 12-16 is
   * newer than 4-8). */
  fail_if (is_bg (pixel_at (&p, 6, 16)), "old trail segment missing");
  fail_if (is_bg (pixel_at (&p, 14, 16)), "recent trail segment missing");
  near_old = distance (pixel_at (&p, 6, 16), colour);
  near_new = distance (pixel_at (&p, 14, 16), colour);
  fail_unless (near_new < near_old, "trail does not fade (%d vs %d)", near_new,
      near_old);
  /* Nothing before the trail start or off the line. */
  fail_unless (is_bg (pixel_at (&p, 1, 16)));
  fail_unless (is_bg (pixel_at (&p, 10, 24)));
  pixels_unmap (&p);
  gst_buffer_unref (out);
  gst_harness_teardown (h);

  /* No trails with trail-length=0. */
  h = harness_for (NULL, "RGB");
  g_object_set (h->element, "trail-length", 0, "point-radius", 2, NULL);
  out = push_moving_point (h);
  pixels_map (&p, out, "RGB");
  assert_rgb_near (pixel_at (&p, 20, 16), colour, 1);
  fail_unless (is_bg (pixel_at (&p, 6, 16)));
  fail_unless (is_bg (pixel_at (&p, 14, 16)));
  pixels_unmap (&p);
  gst_buffer_unref (out);
  gst_harness_teardown (h);
}

GST_END_TEST;

GST_START_TEST (test_colour_fixed_at_query_position)
{
  GstHarness *h = harness_for (NULL, "RGB");
  GstBuffer *in;
  GstTaptrPointsMeta *meta;
  Pixels p;

  g_object_set (h->element, "trail-length", 0, NULL);
  /* First tracked at y = 4, then at y = 28: keeps the colour of y = 4. */
  in = blank_frame ("RGB");
  meta = gst_buffer_add_taptr_points_meta (in, W, H, 0);
  add_point (meta, 1, 16, 4, TRUE, GST_TAPTR_POINT_STATUS_TRACKING);
  gst_buffer_unref (gst_harness_push_and_pull (h, in));
  in = blank_frame ("RGB");
  meta = gst_buffer_add_taptr_points_meta (in, W, H, 1);
  add_point (meta, 1, 16, 28, TRUE, GST_TAPTR_POINT_STATUS_TRACKING);
  pull_pixels (&p, h, in, "RGB");
  assert_rgb_near (pixel_at (&p, 16, 28), expected_colour (4), 1);
  fail_if (distance (expected_colour (4), expected_colour (28)) < 64);
  release_pixels (&p);
  gst_harness_teardown (h);
}

GST_END_TEST;

GST_START_TEST (test_no_meta_passthrough)
{
  GstHarness *h = harness_for (NULL, "RGB");
  GstBuffer *in = blank_frame ("RGB"), *out;
  guint8 pattern[W * 3];
  guint i;

  for (i = 0; i < sizeof (pattern); i++)
    pattern[i] = i * 7;
  gst_buffer_fill (in, 0, pattern, sizeof (pattern));
  /* Keep a ref: the buffer is not writable, and must not need to be. */
  gst_buffer_ref (in);
  out = gst_harness_push_and_pull (h, in);
  fail_unless (out == in, "a frame without points was copied");
  fail_unless (gst_buffer_memcmp (out, 0, pattern, sizeof (pattern)) == 0);
  {
    Pixels p;
    pixels_map (&p, out, "RGB");
    fail_unless (is_bg (pixel_at (&p, 16, 16)));
    pixels_unmap (&p);
  }
  gst_buffer_unref (out);
  gst_buffer_unref (in);
  gst_harness_teardown (h);
}

GST_END_TEST;

GST_START_TEST (test_shared_buffer_not_scribbled)
{
  GstHarness *h = harness_for (NULL, "RGB");
  GstBuffer *in = blank_frame ("RGB"), *out;
  GstTaptrPointsMeta *meta = gst_buffer_add_taptr_points_meta (in, W, H, 0);
  Pixels p;

  add_point (meta, 1, 8, 8, TRUE, GST_TAPTR_POINT_STATUS_TRACKING);
  gst_buffer_ref (in);
  out = gst_harness_push_and_pull (h, in);
  fail_if (out == in);
  pixels_map (&p, in, "RGB");
  fail_unless (is_bg (pixel_at (&p, 8, 8)), "drew on a shared buffer");
  pixels_unmap (&p);
  pixels_map (&p, out, "RGB");
  assert_rgb_near (pixel_at (&p, 8, 8), expected_colour (8), 1);
  pixels_unmap (&p);
  gst_buffer_unref (out);
  gst_buffer_unref (in);
  gst_harness_teardown (h);
}

GST_END_TEST;

/* The triangle (4,4) (28,4) (16,28), moved by dx; point 3 tracked or not. */
static GstBuffer *
triangle_frame (const gchar * format, guint64 index, float dx,
    GstTaptrPointStatus third)
{
  GstBuffer *in = blank_frame (format);
  GstTaptrPointsMeta *meta = gst_buffer_add_taptr_points_meta (in, W, H,
      index);

  add_point (meta, 1, 4 + dx, 4, TRUE, GST_TAPTR_POINT_STATUS_TRACKING);
  add_point (meta, 2, 28 + dx, 4, TRUE, GST_TAPTR_POINT_STATUS_TRACKING);
  add_point (meta, 3, 16 + dx, 28, TRUE, third);
  return in;
}

GST_START_TEST (test_edit_colour)
{
  const gchar *formats[] = { "RGB", "BGRx" };
  guint i;

  for (i = 0; i < G_N_ELEMENTS (formats); i++) {
    GstHarness *h = harness_for (NULL, formats[i]);
    Pixels p;
    Rgb green = { 0, 255, 0 }, half = { BG / 2, (BG + 255 + 1) / 2, BG / 2 };

    gst_util_set_object_arg (G_OBJECT (h->element), "mode", "edit");
    g_object_set (h->element, "fill-color", 0xff00ff00, NULL);
    pull_pixels (&p, h, triangle_frame (formats[i], 0, 0,
            GST_TAPTR_POINT_STATUS_TRACKING), formats[i]);
    assert_rgb_near (pixel_at (&p, 16, 12), green, 0);
    assert_rgb_near (pixel_at (&p, 10, 6), green, 0);
    fail_unless (is_bg (pixel_at (&p, 2, 30)), "outside filled");
    fail_unless (is_bg (pixel_at (&p, 30, 30)), "outside filled");
    fail_unless (is_bg (pixel_at (&p, 6, 20)), "outside filled");
    /* No point markers in edit mode. */
    fail_unless (is_bg (pixel_at (&p, 2, 2)));
    release_pixels (&p);

    /* Semi-transparent. */
    g_object_set (h->element, "fill-color", 0x8000ff00, NULL);
    pull_pixels (&p, h, triangle_frame (formats[i], 1, 0,
            GST_TAPTR_POINT_STATUS_TRACKING), formats[i]);
    assert_rgb_near (pixel_at (&p, 16, 12), half, 1);
    release_pixels (&p);

    /* A vertex not tracked: that triangle is not filled. */
    pull_pixels (&p, h, triangle_frame (formats[i], 2, 0,
            GST_TAPTR_POINT_STATUS_NOT_STARTED), formats[i]);
    fail_unless (is_bg (pixel_at (&p, 16, 12)));
    release_pixels (&p);
    gst_harness_teardown (h);
  }
}

GST_END_TEST;

GST_START_TEST (test_edit_colour_cycle)
{
  GstHarness *h = harness_for (NULL, "RGB");
  Pixels p;
  Rgb red = { 255, 0, 0 }, blue = { 0, 0, 255 }, mid = { 128, 0, 128 };

  g_object_set (h->element, "mode", 1, "fill-color", 0xffff0000,
      "fill-color-end", 0xff0000ff, "fill-period", 4, NULL);
  /* Frame 0: fill-color; 2: fill-color-end; 1: half way; 4: back. */
  pull_pixels (&p, h, triangle_frame ("RGB", 0, 0,
          GST_TAPTR_POINT_STATUS_TRACKING), "RGB");
  assert_rgb_near (pixel_at (&p, 16, 12), red, 0);
  release_pixels (&p);
  pull_pixels (&p, h, triangle_frame ("RGB", 1, 0,
          GST_TAPTR_POINT_STATUS_TRACKING), "RGB");
  assert_rgb_near (pixel_at (&p, 16, 12), mid, 1);
  release_pixels (&p);
  pull_pixels (&p, h, triangle_frame ("RGB", 2, 0,
          GST_TAPTR_POINT_STATUS_TRACKING), "RGB");
  assert_rgb_near (pixel_at (&p, 16, 12), blue, 0);
  release_pixels (&p);
  pull_pixels (&p, h, triangle_frame ("RGB", 4, 0,
          GST_TAPTR_POINT_STATUS_TRACKING), "RGB");
  assert_rgb_near (pixel_at (&p, 16, 12), red, 0);
  release_pixels (&p);
  gst_harness_teardown (h);
}

GST_END_TEST;

/* A W x H binary PPM: left half red, right half blue. */
static gchar *
write_texture (void)
{
  const gchar *dir = g_getenv ("TAPTR_TEST_SCRATCH");
  gchar *path;
  FILE *f;
  int x, y;

  if (!dir)
    dir = g_get_tmp_dir ();
  g_mkdir_with_parents (dir, 0755);
  path = g_build_filename (dir, "taptroverlay-texture.ppm", NULL);
  f = fopen (path, "wb");
  fail_unless (f != NULL, "cannot write %s", path);
  fprintf (f, "P6\n%d %d\n255\n", W, H);
  for (y = 0; y < H; y++)
    for (x = 0; x < W; x++) {
      const guint8 red[3] = { 255, 0, 0 }, blue[3] = { 0, 0, 255 };
      fwrite (x < W / 2 ? red : blue, 1, 3, f);
    }
  fclose (f);
  return path;
}

GST_START_TEST (test_edit_image)
{
  const gchar *formats[] = { "RGB", "BGRx" };
  gchar *path = write_texture ();
  guint i;

  for (i = 0; i < G_N_ELEMENTS (formats); i++) {
    GstElement *e =
        gst_object_ref_sink (gst_element_factory_make ("taptroverlay", NULL));
    GstHarness *h;
    Pixels p;
    Rgb red = { 255, 0, 0 }, blue = { 0, 0, 255 };

    g_object_set (e, "mode", 1, "fill-image", path, NULL);
    h = harness_for (e, formats[i]);

    /* First frame: the image as it lies under the triangle. */
    pull_pixels (&p, h, triangle_frame (formats[i], 0, 0,
            GST_TAPTR_POINT_STATUS_TRACKING), formats[i]);
    assert_rgb_near (pixel_at (&p, 12, 14), red, 2);
    assert_rgb_near (pixel_at (&p, 20, 14), blue, 2);
    fail_unless (is_bg (pixel_at (&p, 2, 30)), "outside filled");
    fail_unless (is_bg (pixel_at (&p, 6, 20)), "outside filled");
    release_pixels (&p);

    /* The triangle moved 8 px right: the image moves with it. */
    pull_pixels (&p, h, triangle_frame (formats[i], 1, 8,
            GST_TAPTR_POINT_STATUS_TRACKING), formats[i]);
    assert_rgb_near (pixel_at (&p, 20, 14), red, 2);
    assert_rgb_near (pixel_at (&p, 26, 14), blue, 2);
    fail_unless (is_bg (pixel_at (&p, 12, 10)), "old place still filled");
    release_pixels (&p);
    gst_harness_teardown (h);
    gst_object_unref (e);
  }
  g_unlink (path);
  g_free (path);
}

GST_END_TEST;

/* A W x H binary PPM in the scratch directory: left half `left`, right
 * half `right`. */
static gchar *
write_two_colour_texture (const gchar * name, Rgb left, Rgb right)
{
  const gchar *dir = g_getenv ("TAPTR_TEST_SCRATCH");
  gchar *path;
  FILE *f;
  int x, y;

  if (!dir)
    dir = g_get_tmp_dir ();
  g_mkdir_with_parents (dir, 0755);
  path = g_build_filename (dir, name, NULL);
  f = fopen (path, "wb");
  fail_unless (f != NULL, "cannot write %s", path);
  fprintf (f, "P6\n%d %d\n255\n", W, H);
  for (y = 0; y < H; y++)
    for (x = 0; x < W; x++) {
      const Rgb c = x < W / 2 ? left : right;
      const guint8 px[3] = { c.r, c.g, c.b };
      fwrite (px, 1, 3, f);
    }
  fclose (f);
  return path;
}

/* Sets fill-image from another thread (and waits for it). */
typedef struct {
  GstElement *element;
  const gchar *path;
} SetImage;

static gpointer
set_image_thread (gpointer data)
{
  SetImage *s = data;
  g_object_set (s->element, "fill-image", s->path, NULL);
  return NULL;
}

/* When the overlay has loaded a fill image while it starts (the INFO line
 * "fill image PATH: WxH" of start(), logged after the load and before the
 * element takes the image), sets the next path of `sets` from another
 * thread: a setting made while the element starts, after it read the
 * property. */
typedef struct {
  GstElement *element;
  gchar **paths;
  guint sets[2];                /* indices in paths */
  guint n_sets, done;
  guint last;                   /* the image set last */
} StartHook;

static void
start_hook (GstDebugCategory * category, GstDebugLevel level,
    const gchar * file, const gchar * function, gint line, GObject * object,
    GstDebugMessage * message, gpointer user_data)
{
  StartHook *hook = user_data;
  SetImage set;
  GThread *thread;

  if (object != G_OBJECT (hook->element) || level != GST_LEVEL_INFO
      || !g_str_has_prefix (gst_debug_message_get (message), "fill image ")
      || hook->done == hook->n_sets)
    return;
  set.element = hook->element;
  set.path = hook->paths[hook->sets[hook->done]];
  thread = g_thread_new ("set-fill-image", set_image_thread, &set);
  g_thread_join (thread);
  hook->last = hook->sets[hook->done++];
}

/* fill-image set while the element starts (READY to PAUSED, before it is
 * started) is the image drawn: start() loads again until the image it
 * loaded is the property's. Each start below changes the property once or
 * twice while start() is between its load and taking the image (a log hook
 * at that point, so the test does not depend on timing), the last change
 * back to the first image included; the filled triangle must show the
 * image set last. Catches the old start(), which loaded the path it read
 * once and dropped a later setting made before the element was started
 * (set_property only stores the path then): it drew the first image while
 * the property named another. */
GST_START_TEST (test_fill_image_set_while_starting)
{
  const Rgb red = { 255, 0, 0 }, blue = { 0, 0, 255 }, green = { 0, 255, 0 },
      magenta = { 255, 0, 255 }, yellow = { 255, 255, 0 }, cyan = { 0, 255, 255 };
  gchar *paths[3];
  Rgb left[3], right[3];
  GstElement *e =
      gst_object_ref_sink (gst_element_factory_make ("taptroverlay", NULL));
  /* Per start: the image before it, then the images set while it starts. */
  const guint cycles[4][3] = { {0, 1, 2}, {2, 0, 0}, {0, 1, 0}, {1, 2, 1} };
  const guint n_sets[4] = { 2, 1, 2, 2 };
  guint c, k;

  paths[0] = write_two_colour_texture ("taptroverlay-start-a.ppm", red, blue);
  left[0] = red;
  right[0] = blue;
  paths[1] = write_two_colour_texture ("taptroverlay-start-b.ppm", green,
      magenta);
  left[1] = green;
  right[1] = magenta;
  paths[2] = write_two_colour_texture ("taptroverlay-start-c.ppm", yellow,
      cyan);
  left[2] = yellow;
  right[2] = cyan;

  g_object_set (e, "mode", 1, NULL);
  gst_debug_set_threshold_for_name ("taptroverlay", GST_LEVEL_INFO);
  gst_debug_remove_log_function (gst_debug_log_default);
  for (c = 0; c < G_N_ELEMENTS (cycles); c++) {
    StartHook hook = { e, paths, {0, 0}, n_sets[c], 0, cycles[c][0] };
    GstHarness *h;
    Pixels p;
    gchar *image = NULL;
    guint last;

    g_object_set (e, "fill-image", paths[cycles[c][0]], NULL);
    for (k = 0; k < n_sets[c]; k++)
      hook.sets[k] = cycles[c][1 + k];
    gst_debug_add_log_function (start_hook, &hook, NULL);
    h = harness_for (e, "RGB");   /* NULL to PLAYING: start() runs here */
    gst_debug_remove_log_function (start_hook);
    last = hook.last;
    g_object_get (e, "fill-image", &image, NULL);
    fail_unless_equals_string (image, paths[last]);
    g_free (image);

    pull_pixels (&p, h, triangle_frame ("RGB", 0, 0,
            GST_TAPTR_POINT_STATUS_TRACKING), "RGB");
    fail_unless (distance (pixel_at (&p, 12, 14), left[last]) <= 2
        && distance (pixel_at (&p, 20, 14), right[last]) <= 2,
        "start %u: drew (%d,%d,%d) | (%d,%d,%d), not the image set last (%s)",
        c, pixel_at (&p, 12, 14).r, pixel_at (&p, 12, 14).g,
        pixel_at (&p, 12, 14).b, pixel_at (&p, 20, 14).r,
        pixel_at (&p, 20, 14).g, pixel_at (&p, 20, 14).b, paths[last]);
    release_pixels (&p);
    gst_harness_teardown (h);   /* back to NULL */
    /* Each image set while starting was loaded in turn. */
    fail_unless_equals_int (hook.done, n_sets[c]);
  }
  gst_debug_add_log_function (gst_debug_log_default, NULL, NULL);
  gst_object_unref (e);
  for (k = 0; k < 3; k++) {
    g_unlink (paths[k]);
    g_free (paths[k]);
  }
}

GST_END_TEST;

GST_START_TEST (test_missing_image_error)
{
  const gchar *path = "/nonexistent/taptr-no-such-image.png";
  GstElement *e = gst_element_factory_make ("taptroverlay", NULL);
  GstBus *bus = gst_bus_new ();
  GstMessage *msg;
  GError *err = NULL;
  gchar *debug = NULL;

  g_object_set (e, "mode", 1, "fill-image", path, NULL);
  gst_element_set_bus (e, bus);
  fail_unless_equals_int (gst_element_set_state (e, GST_STATE_READY),
      GST_STATE_CHANGE_SUCCESS);
  fail_unless_equals_int (gst_element_set_state (e, GST_STATE_PAUSED),
      GST_STATE_CHANGE_FAILURE);
  msg = gst_bus_pop_filtered (bus, GST_MESSAGE_ERROR);
  fail_unless (msg != NULL, "no error message");
  gst_message_parse_error (msg, &err, &debug);
  fail_unless (g_error_matches (err, GST_RESOURCE_ERROR,
          GST_RESOURCE_ERROR_OPEN_READ));
  fail_unless (strstr (err->message, path) != NULL,
      "the error does not name the file: %s", err->message);
  g_clear_error (&err);
  g_free (debug);
  gst_message_unref (msg);

  gst_element_set_state (e, GST_STATE_NULL);
  gst_element_set_bus (e, NULL);
  gst_object_unref (bus);
  gst_object_unref (e);
}

GST_END_TEST;

GST_START_TEST (test_invalid_properties)
{
  GstElement *e = gst_object_ref_sink (gst_element_factory_make ("taptroverlay",
          NULL));
  guint trail;
  gint radius, width;
  gint mode;
  gchar *image = NULL;
  gchar *path = write_texture ();
  GstHarness *h;

  fail_unless (e != NULL);
  ASSERT_WARNING (g_object_set (e, "trail-length", 100000, NULL));
  ASSERT_WARNING (g_object_set (e, "point-radius", 0, NULL));
  ASSERT_WARNING (g_object_set (e, "line-width", -3, NULL));
  ASSERT_WARNING (g_object_set (e, "mode", 7, NULL));
  gst_util_set_object_arg (G_OBJECT (e), "mode", "sideways");
  g_object_get (e, "trail-length", &trail, "point-radius", &radius,
      "line-width", &width, "mode", &mode, NULL);
  fail_unless_equals_int (trail, 16);
  fail_unless_equals_int (radius, 4);
  fail_unless_equals_int (width, 2);
  fail_unless_equals_int (mode, 0);

  /* Valid values are taken. */
  gst_util_set_object_arg (G_OBJECT (e), "mode", "edit");
  g_object_set (e, "trail-length", 0, "point-radius", 9, NULL);
  g_object_get (e, "trail-length", &trail, "point-radius", &radius, "mode",
      &mode, NULL);
  fail_unless_equals_int (trail, 0);
  fail_unless_equals_int (radius, 9);
  fail_unless_equals_int (mode, 1);

  /* While running, an unreadable image is refused and the old one kept. */
  g_object_set (e, "fill-image", path, NULL);
  h = harness_for (e, "RGB");
  ASSERT_WARNING (g_object_set (e, "fill-image", "/nonexistent/x.png", NULL));
  g_object_get (e, "fill-image", &image, NULL);
  fail_unless_equals_string (image, path);
  g_free (image);
  gst_harness_teardown (h);
  gst_object_unref (e);
  g_unlink (path);
  g_free (path);
}

GST_END_TEST;

GST_START_TEST (test_qos_disabled)
{
  GstHarness *h = harness_for (NULL, "RGB");
  gboolean qos = TRUE;

  g_object_get (h->element, "qos", &qos, NULL);
  fail_if (qos);
  gst_harness_teardown (h);
}

GST_END_TEST;


/* The test-hook signal makes the overlay throw at a callback: a C++
 * exception never unwinds into GStreamer. A drawing failure is a warning and
 * the frame goes on; a failure at the caps or at start is an element error.
 * Catches the old behaviour: only the drawing itself was in a try block. */
typedef struct
{
  const gchar *at;
  gint action;
  GstMessageType expect;
} OverlayFault;

static const OverlayFault overlay_faults[] = {
  {"frame", 1, GST_MESSAGE_WARNING},
  {"frame", 3, GST_MESSAGE_WARNING},
  {"flush-stop", 3, GST_MESSAGE_WARNING},
  {"set-info", 1, GST_MESSAGE_ERROR},
  {"start", 3, GST_MESSAGE_ERROR},
};

static gint
overlay_fault_hook (GstElement * e, const gchar * where, gpointer user_data)
{
  const OverlayFault *c = user_data;
  return g_str_equal (where, c->at) ? c->action : 0;
}

GST_START_TEST (test_exceptions_do_not_escape)
{
  const OverlayFault *c = &overlay_faults[__i__];
  GstElement *e = gst_element_factory_make ("taptroverlay", NULL);
  GstBus *bus = gst_bus_new ();
  GstMessage *msg;
  GError *err = NULL;
  gchar *debug = NULL;

  gst_object_ref_sink (e);
  gst_element_set_bus (e, bus);
  if (g_str_equal (c->at, "start")) {
    g_signal_connect (e, "test-hook", G_CALLBACK (overlay_fault_hook), (gpointer) c);
    fail_unless_equals_int (gst_element_set_state (e, GST_STATE_PAUSED), GST_STATE_CHANGE_FAILURE);
    gst_element_set_state (e, GST_STATE_NULL);
  } else {
    GstHarness *h;
    GstBuffer *out;

    h = harness_for (e, "RGB");
    g_signal_connect (e, "test-hook", G_CALLBACK (overlay_fault_hook), (gpointer) c);
    if (g_str_equal (c->at, "set-info")) {
      gchar *caps = caps_for ("BGR");
      gst_harness_set_sink_caps_str (h, caps);
      gst_harness_set_src_caps_str (h, caps);
      g_free (caps);
      gst_harness_push (h, blank_frame ("BGR"));
    } else if (g_str_equal (c->at, "flush-stop")) {
      fail_unless (gst_harness_push_event (h, gst_event_new_flush_start ()));
      fail_unless (gst_harness_push_event (h, gst_event_new_flush_stop (TRUE)));
    } else {
      /* The frame leaves, undrawn; the next one is drawn. */
      Pixels px;
      out = push_two_points (h, "RGB");
      fail_unless (out != NULL);
      pixels_map (&px, out, "RGB");
      fail_unless (is_bg (pixel_at (&px, 8, 8)));
      pixels_unmap (&px);
      gst_buffer_unref (out);
      g_signal_handlers_disconnect_by_func (e, overlay_fault_hook, (gpointer) c);
      out = push_two_points (h, "RGB");
      pixels_map (&px, out, "RGB");
      fail_if (is_bg (pixel_at (&px, 8, 8)));
      pixels_unmap (&px);
      gst_buffer_unref (out);
    }
    gst_harness_teardown (h);
  }
  msg = gst_bus_pop_filtered (bus, GST_MESSAGE_ERROR | GST_MESSAGE_WARNING);
  fail_unless (msg != NULL, "%s: no message", c->at);
  fail_unless_equals_int (GST_MESSAGE_TYPE (msg), c->expect);
  if (c->expect == GST_MESSAGE_ERROR)
    gst_message_parse_error (msg, &err, &debug);
  else
    gst_message_parse_warning (msg, &err, &debug);
  fail_unless (strstr (err->message, c->action == 3 ? "bad_alloc" : "test hook") != NULL, "%s: %s", c->at,
      err->message);
  g_clear_error (&err);
  g_free (debug);
  gst_message_unref (msg);
  gst_bus_set_flushing (bus, TRUE);
  gst_element_set_bus (e, NULL);
  gst_object_unref (bus);
  gst_object_unref (e);
}

GST_END_TEST;

static Suite *
taptr_overlay_suite (void)
{
  Suite *s = suite_create ("taptr-overlay");
  TCase *tc = tcase_create ("general");
  GstPluginFeature *f = gst_registry_lookup_feature (gst_registry_get (),
      "taptroverlay");

  /* Load the plugin (and LibTorch with it) once, before the tests fork. */
  if (f) {
    GstPluginFeature *loaded = gst_plugin_feature_load (f);
    if (loaded)
      gst_object_unref (loaded);
    gst_object_unref (f);
  }

  suite_add_tcase (s, tc);
  tcase_add_test (tc, test_points_all_formats);
  tcase_add_test (tc, test_hide_occluded);
  tcase_add_test (tc, test_not_started_not_drawn);
  tcase_add_test (tc, test_meta_of_other_size);
  tcase_add_test (tc, test_trails);
  tcase_add_test (tc, test_colour_fixed_at_query_position);
  tcase_add_test (tc, test_no_meta_passthrough);
  tcase_add_test (tc, test_shared_buffer_not_scribbled);
  tcase_add_test (tc, test_edit_colour);
  tcase_add_test (tc, test_edit_colour_cycle);
  tcase_add_test (tc, test_edit_image);
  tcase_add_test (tc, test_fill_image_set_while_starting);
  tcase_add_test (tc, test_missing_image_error);
  tcase_add_test (tc, test_invalid_properties);
  tcase_add_test (tc, test_qos_disabled);
  tcase_add_loop_test (tc, test_exceptions_do_not_escape, 0, G_N_ELEMENTS (overlay_faults));
  return s;
}

GST_CHECK_MAIN (taptr_overlay);
