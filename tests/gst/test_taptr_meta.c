/* Tests of GstTaptrPointsMeta: accessors, copy, the scale transform (direct
 * and through videoscale), survival through videoconvert, and the elements
 * that change geometry dropping it. */

#include <gst/check/gstcheck.h>
#include <gst/video/video.h>

#include "gsttaptrmeta.h"

#define EPS 1e-5

static GstTaptrPoint
make_point (guint id, gfloat x, gfloat y, gboolean visible, gfloat visibility,
    GstTaptrPointStatus status)
{
  GstTaptrPoint p;

  p.id = id;
  p.x = x;
  p.y = y;
  p.visible = visible;
  p.visibility = visibility;
  p.status = status;
  return p;
}

static void
assert_point_eq (const GstTaptrPoint * a, const GstTaptrPoint * b)
{
  fail_unless_equals_int (a->id, b->id);
  fail_unless_equals_float (a->x, b->x);
  fail_unless_equals_float (a->y, b->y);
  fail_unless_equals_int (a->visible, b->visible);
  fail_unless_equals_float (a->visibility, b->visibility);
  fail_unless_equals_int (a->status, b->status);
}

/* A frame of @width x @height @format with a meta of two points. */
static GstBuffer *
make_frame_with_meta (GstVideoFormat format, guint width, guint height)
{
  GstVideoInfo info;
  GstBuffer *buf;
  GstTaptrPointsMeta *meta;
  GstTaptrPoint p;

  fail_unless (gst_video_info_set_format (&info, format, width, height));
  buf = gst_buffer_new_allocate (NULL, GST_VIDEO_INFO_SIZE (&info), NULL);
  gst_buffer_memset (buf, 0, 0x80, GST_VIDEO_INFO_SIZE (&info));
  GST_BUFFER_PTS (buf) = 0;
  GST_BUFFER_DURATION (buf) = GST_SECOND / 30;

  meta = gst_buffer_add_taptr_points_meta (buf, width, height, 42);
  fail_unless (meta != NULL);
  p = make_point (7, 1.0f, 2.0f, TRUE, 0.75f, GST_TAPTR_POINT_STATUS_TRACKING);
  gst_taptr_points_meta_add_point (meta, &p);
  p = make_point (9, 3.5f, -0.5f, FALSE, 0.25f,
      GST_TAPTR_POINT_STATUS_NOT_STARTED);
  gst_taptr_points_meta_add_point (meta, &p);
  return buf;
}

GST_START_TEST (test_add_get)
{
  GstBuffer *buf = gst_buffer_new ();
  GstTaptrPointsMeta *meta;
  GstTaptrPoint a, b, got;
  guint id;
  gfloat x, y, vis;
  gboolean visible;
  GstTaptrPointStatus status;

  fail_unless (gst_buffer_get_taptr_points_meta (buf) == NULL);

  meta = gst_buffer_add_taptr_points_meta (buf, 640, 480, 12);
  fail_unless (meta != NULL);
  fail_unless (gst_buffer_get_taptr_points_meta (buf) == meta);
  fail_unless (meta->meta.info == gst_taptr_points_meta_get_info ());
  fail_unless_equals_int (meta->width, 640);
  fail_unless_equals_int (meta->height, 480);
  fail_unless_equals_uint64 (meta->frame_index, 12);
  fail_unless_equals_int (gst_taptr_points_meta_get_n_points (meta), 0);

  a = make_point (3, 10.25f, 20.5f, TRUE, 0.9f, GST_TAPTR_POINT_STATUS_TRACKING);
  b = make_point (8, -1.0f, 479.0f, FALSE, 0.1f,
      GST_TAPTR_POINT_STATUS_NOT_STARTED);
  gst_taptr_points_meta_add_point (meta, &a);
  gst_taptr_points_meta_add_point_values (meta, b.id, b.x, b.y, b.visible,
      b.visibility, b.status);
  fail_unless_equals_int (gst_taptr_points_meta_get_n_points (meta), 2);

  fail_unless (gst_taptr_points_meta_get_point (meta, 0, &got));
  assert_point_eq (&got, &a);
  fail_unless (gst_taptr_points_meta_get_point (meta, 1, &got));
  assert_point_eq (&got, &b);

  fail_unless (gst_taptr_points_meta_get_point_values (meta, 0, &id, &x, &y,
          &visible, &vis, &status));
  fail_unless_equals_int (id, 3);
  fail_unless_equals_float (x, 10.25f);
  fail_unless_equals_float (y, 20.5f);
  fail_unless_equals_int (visible, TRUE);
  fail_unless_equals_float (vis, 0.9f);
  fail_unless_equals_int (status, GST_TAPTR_POINT_STATUS_TRACKING);
  /* Every out parameter is optional. */
  fail_unless (gst_taptr_points_meta_get_point_values (meta, 1, NULL, NULL,
          &y, NULL, NULL, NULL));
  fail_unless_equals_float (y, 479.0f);

  fail_unless (gst_taptr_points_meta_find_point (meta, 8, &got));
  assert_point_eq (&got, &b);
  fail_if (gst_taptr_points_meta_find_point (meta, 5, &got));

  gst_buffer_unref (buf);
}

GST_END_TEST;

GST_START_TEST (test_bad_index)
{
  GstBuffer *buf = gst_buffer_new ();
  GstTaptrPointsMeta *meta = gst_buffer_add_taptr_points_meta (buf, 4, 4, 0);
  GstTaptrPoint got, sentinel;
  guint id = 1234;

  fail_if (gst_taptr_points_meta_get_point (meta, 0, &got));
  gst_taptr_points_meta_add_point_values (meta, 1, 1, 1, TRUE, 1.0f,
      GST_TAPTR_POINT_STATUS_TRACKING);

  sentinel = make_point (99, 9, 9, FALSE, 0.5f,
      GST_TAPTR_POINT_STATUS_NOT_STARTED);
  got = sentinel;
  fail_if (gst_taptr_points_meta_get_point (meta, 1, &got));
  fail_if (gst_taptr_points_meta_get_point (meta, G_MAXUINT, &got));
  assert_point_eq (&got, &sentinel);
  fail_if (gst_taptr_points_meta_get_point_values (meta, 1, &id, NULL, NULL,
          NULL, NULL, NULL));
  fail_unless_equals_int (id, 1234);
  fail_unless (gst_taptr_points_meta_get_point_values (meta, 0, &id, NULL,
          NULL, NULL, NULL, NULL));
  fail_unless_equals_int (id, 1);

  gst_buffer_unref (buf);
}

GST_END_TEST;

GST_START_TEST (test_many_points)
{
  const guint n = 20000;
  GstBuffer *buf = gst_buffer_new (), *copy;
  GstTaptrPointsMeta *meta = gst_buffer_add_taptr_points_meta (buf, 1920,
      1080, 5);
  GstTaptrPoint got;
  guint i;

  for (i = 0; i < n; i++)
    gst_taptr_points_meta_add_point_values (meta, 1000 + i, i * 0.5f,
        i * 0.25f, i % 3 == 0, (i % 100) / 100.0f,
        i % 2 ? GST_TAPTR_POINT_STATUS_TRACKING :
        GST_TAPTR_POINT_STATUS_NOT_STARTED);

  copy = gst_buffer_copy (buf);
  meta = gst_buffer_get_taptr_points_meta (copy);
  fail_unless (meta != NULL);
  fail_unless_equals_int (gst_taptr_points_meta_get_n_points (meta), n);
  for (i = 0; i < n; i++) {
    fail_unless (gst_taptr_points_meta_get_point (meta, i, &got));
    fail_unless_equals_int (got.id, 1000 + i);
    fail_unless_equals_float (got.x, i * 0.5f);
    fail_unless_equals_float (got.y, i * 0.25f);
    fail_unless_equals_int (got.visible, i % 3 == 0);
    fail_unless_equals_float (got.visibility, (i % 100) / 100.0f);
    fail_unless_equals_int (got.status, i % 2 ?
        GST_TAPTR_POINT_STATUS_TRACKING : GST_TAPTR_POINT_STATUS_NOT_STARTED);
  }
  fail_unless (gst_taptr_points_meta_find_point (meta, 1000 + n - 1, &got));
  fail_unless_equals_float (got.x, (n - 1) * 0.5f);
  fail_if (gst_taptr_points_meta_get_point (meta, n, &got));

  gst_buffer_unref (copy);
  gst_buffer_unref (buf);
}

GST_END_TEST;

GST_START_TEST (test_copy)
{
  GstBuffer *buf = make_frame_with_meta (GST_VIDEO_FORMAT_RGB, 4, 4);
  GstBuffer *copy = gst_buffer_copy (buf);
  GstTaptrPointsMeta *orig = gst_buffer_get_taptr_points_meta (buf);
  GstTaptrPointsMeta *meta = gst_buffer_get_taptr_points_meta (copy);
  GstTaptrPoint a, b;
  guint i;

  fail_unless (meta != NULL);
  fail_unless (meta != orig);
  fail_unless_equals_int (meta->width, 4);
  fail_unless_equals_int (meta->height, 4);
  fail_unless_equals_uint64 (meta->frame_index, 42);
  fail_unless_equals_int (gst_taptr_points_meta_get_n_points (meta), 2);
  for (i = 0; i < 2; i++) {
    fail_unless (gst_taptr_points_meta_get_point (orig, i, &a));
    fail_unless (gst_taptr_points_meta_get_point (meta, i, &b));
    assert_point_eq (&a, &b);
  }

  /* The copy owns its points. */
  gst_taptr_points_meta_add_point (meta, &a);
  fail_unless_equals_int (gst_taptr_points_meta_get_n_points (meta), 3);
  fail_unless_equals_int (gst_taptr_points_meta_get_n_points (orig), 2);
  gst_buffer_unref (buf);
  fail_unless (gst_taptr_points_meta_get_point (meta, 1, &b));
  fail_unless_equals_int (b.id, 9);

  gst_buffer_unref (copy);
}

GST_END_TEST;

GST_START_TEST (test_tags)
{
  GType api = GST_TAPTR_POINTS_META_API_TYPE;

  fail_unless (gst_meta_api_type_has_tag (api,
          g_quark_from_string (GST_META_TAG_VIDEO_STR)));
  fail_unless (gst_meta_api_type_has_tag (api,
          g_quark_from_string (GST_META_TAG_VIDEO_SIZE_STR)));
  fail_unless (gst_meta_api_type_has_tag (api,
          g_quark_from_string (GST_META_TAG_VIDEO_ORIENTATION_STR)));
  fail_if (gst_meta_api_type_has_tag (api,
          g_quark_from_string (GST_META_TAG_VIDEO_COLORSPACE_STR)));
  fail_unless (g_type_is_a (GST_TYPE_TAPTR_POINT_STATUS, G_TYPE_ENUM));
}

GST_END_TEST;

/* Expected position after scaling by @s, pixel edges onto pixel edges. */
static gdouble
scaled (gdouble v, gdouble s)
{
  return (v + 0.5) * s - 0.5;
}

GST_START_TEST (test_scale_transform_direct)
{
  GstBuffer *src = make_frame_with_meta (GST_VIDEO_FORMAT_RGB, 4, 4);
  GstBuffer *dest = gst_buffer_new ();
  GstTaptrPointsMeta *smeta = gst_buffer_get_taptr_points_meta (src);
  GstTaptrPointsMeta *dmeta;
  GstVideoInfo in_info, out_info;
  GstVideoMetaTransform trans = { &in_info, &out_info };
  GstTaptrPoint p;

  /* Anisotropic: 4x4 -> 8x2 doubles x and halves y. */
  gst_video_info_set_format (&in_info, GST_VIDEO_FORMAT_RGB, 4, 4);
  gst_video_info_set_format (&out_info, GST_VIDEO_FORMAT_RGB, 8, 2);
  fail_unless (smeta->meta.info->transform_func (dest, (GstMeta *) smeta, src,
          gst_video_meta_transform_scale_get_quark (), &trans));

  dmeta = gst_buffer_get_taptr_points_meta (dest);
  fail_unless (dmeta != NULL);
  fail_unless_equals_int (dmeta->width, 8);
  fail_unless_equals_int (dmeta->height, 2);
  fail_unless_equals_uint64 (dmeta->frame_index, 42);
  fail_unless_equals_int (gst_taptr_points_meta_get_n_points (dmeta), 2);

  fail_unless (gst_taptr_points_meta_get_point (dmeta, 0, &p));
  fail_unless_equals_int (p.id, 7);
  fail_unless_equals_float (p.x, scaled (1.0, 2.0));   /* 2.5 */
  fail_unless_equals_float (p.y, scaled (2.0, 0.5));   /* 0.75 */
  fail_unless_equals_int (p.visible, TRUE);
  fail_unless_equals_float (p.visibility, 0.75f);
  fail_unless_equals_int (p.status, GST_TAPTR_POINT_STATUS_TRACKING);

  /* The frame's edges stay its edges: 3.5 -> 7.5, -0.5 -> -0.5. */
  fail_unless (gst_taptr_points_meta_get_point (dmeta, 1, &p));
  fail_unless_equals_int (p.id, 9);
  fail_unless_equals_float (p.x, 7.5f);
  fail_unless_equals_float (p.y, -0.5f);
  fail_unless_equals_int (p.visible, FALSE);
  fail_unless_equals_int (p.status, GST_TAPTR_POINT_STATUS_NOT_STARTED);

  /* The source is left as it was. */
  fail_unless (gst_taptr_points_meta_get_point (smeta, 0, &p));
  fail_unless_equals_float (p.x, 1.0f);
  fail_unless_equals_int (smeta->width, 4);

  gst_buffer_unref (dest);
  gst_buffer_unref (src);
}

GST_END_TEST;

GST_START_TEST (test_unknown_transform_dropped)
{
  GstBuffer *src = make_frame_with_meta (GST_VIDEO_FORMAT_RGB, 4, 4);
  GstBuffer *dest = gst_buffer_new ();
  GstMeta *meta = (GstMeta *) gst_buffer_get_taptr_points_meta (src);

  fail_if (meta->info->transform_func (dest, meta, src,
          g_quark_from_static_string ("gst-taptr-test-unknown"), NULL));
  fail_unless (gst_buffer_get_taptr_points_meta (dest) == NULL);

  gst_buffer_unref (dest);
  gst_buffer_unref (src);
}

GST_END_TEST;

/* Pushes @in (taken) through "appsrc ! @chain ! appsink" and returns the
 * one output buffer. @prop, when not NULL, is "name:property=value", set on
 * the named element of @chain before it starts. */
static GstBuffer *
run_through_with (const gchar * chain, const gchar * prop,
    const gchar * in_caps, const gchar * out_caps, GstBuffer * in)
{
  gchar *desc;
  GstElement *pipeline, *src, *sink;
  GstSample *sample = NULL;
  GstBuffer *out;
  GstFlowReturn ret = GST_FLOW_ERROR;

  desc = g_strdup_printf ("appsrc name=src format=time caps=\"%s\" ! %s ! "
      "capsfilter caps=\"%s\" ! appsink name=sink sync=false", in_caps, chain,
      out_caps);
  pipeline = gst_parse_launch (desc, NULL);
  fail_unless (pipeline != NULL, "could not build %s", desc);
  g_free (desc);
  src = gst_bin_get_by_name (GST_BIN (pipeline), "src");
  sink = gst_bin_get_by_name (GST_BIN (pipeline), "sink");
  if (prop) {
    gchar **parts = g_strsplit_set (prop, ":=", 3);
    GstElement *e = gst_bin_get_by_name (GST_BIN (pipeline), parts[0]);

    fail_unless (e != NULL && parts[1] && parts[2]);
    gst_util_set_object_arg (G_OBJECT (e), parts[1], parts[2]);
    gst_object_unref (e);
    g_strfreev (parts);
  }

  fail_unless_equals_int (gst_element_set_state (pipeline, GST_STATE_PLAYING),
      GST_STATE_CHANGE_ASYNC);
  g_signal_emit_by_name (src, "push-buffer", in, &ret);
  fail_unless_equals_int (ret, GST_FLOW_OK);
  gst_buffer_unref (in);
  g_signal_emit_by_name (src, "end-of-stream", &ret);

  g_signal_emit_by_name (sink, "try-pull-sample", 10 * GST_SECOND, &sample);
  fail_unless (sample != NULL, "no output");
  out = gst_buffer_ref (gst_sample_get_buffer (sample));
  gst_sample_unref (sample);

  gst_element_set_state (pipeline, GST_STATE_NULL);
  gst_object_unref (src);
  gst_object_unref (sink);
  gst_object_unref (pipeline);
  return out;
}

static GstBuffer *
run_through (const gchar * chain, const gchar * in_caps, const gchar * out_caps,
    GstBuffer * in)
{
  return run_through_with (chain, NULL, in_caps, out_caps, in);
}

#define CAPS(fmt, w, h) \
  "video/x-raw,format=" fmt ",width=" #w ",height=" #h \
  ",framerate=30/1,pixel-aspect-ratio=1/1"

GST_START_TEST (test_videoscale_upscale)
{
  GstBuffer *out = run_through ("videoscale", CAPS ("RGB", 4, 4),
      CAPS ("RGB", 8, 8), make_frame_with_meta (GST_VIDEO_FORMAT_RGB, 4, 4));
  GstTaptrPointsMeta *meta = gst_buffer_get_taptr_points_meta (out);
  GstTaptrPoint p;

  fail_unless (meta != NULL, "videoscale dropped the meta");
  fail_unless_equals_int (meta->width, 8);
  fail_unless_equals_int (meta->height, 8);
  fail_unless_equals_uint64 (meta->frame_index, 42);
  fail_unless_equals_int (gst_taptr_points_meta_get_n_points (meta), 2);
  fail_unless (gst_taptr_points_meta_get_point (meta, 0, &p));
  fail_unless_equals_int (p.id, 7);
  fail_unless_equals_float (p.x, 2.5f);
  fail_unless_equals_float (p.y, 4.5f);
  fail_unless_equals_float (p.visibility, 0.75f);
  fail_unless (gst_taptr_points_meta_get_point (meta, 1, &p));
  fail_unless_equals_int (p.id, 9);
  fail_unless_equals_float (p.x, 7.5f);
  fail_unless_equals_float (p.y, -0.5f);
  fail_unless_equals_int (p.visible, FALSE);
  gst_buffer_unref (out);
}

GST_END_TEST;

GST_START_TEST (test_videoscale_downscale)
{
  GstBuffer *out = run_through ("videoscale", CAPS ("RGB", 4, 4),
      CAPS ("RGB", 2, 2), make_frame_with_meta (GST_VIDEO_FORMAT_RGB, 4, 4));
  GstTaptrPointsMeta *meta = gst_buffer_get_taptr_points_meta (out);
  GstTaptrPoint p;

  fail_unless (meta != NULL, "videoscale dropped the meta");
  fail_unless_equals_int (meta->width, 2);
  fail_unless_equals_int (meta->height, 2);
  fail_unless (gst_taptr_points_meta_get_point (meta, 0, &p));
  fail_unless_equals_float (p.x, scaled (1.0, 0.5));   /* 0.25 */
  fail_unless_equals_float (p.y, scaled (2.0, 0.5));   /* 0.75 */
  gst_buffer_unref (out);
}

GST_END_TEST;

GST_START_TEST (test_videoconvert_keeps_meta)
{
  GstBuffer *out = run_through ("videoconvert", CAPS ("RGB", 4, 4),
      CAPS ("BGRx", 4, 4), make_frame_with_meta (GST_VIDEO_FORMAT_RGB, 4, 4));
  GstTaptrPointsMeta *meta = gst_buffer_get_taptr_points_meta (out);
  GstTaptrPoint p;

  /* A real conversion happened, not a passthrough. */
  fail_unless_equals_int (gst_buffer_get_size (out), 4 * 4 * 4);
  fail_unless (meta != NULL, "videoconvert dropped the meta");
  fail_unless_equals_int (meta->width, 4);
  fail_unless_equals_int (meta->height, 4);
  fail_unless_equals_uint64 (meta->frame_index, 42);
  fail_unless_equals_int (gst_taptr_points_meta_get_n_points (meta), 2);
  fail_unless (gst_taptr_points_meta_get_point (meta, 0, &p));
  fail_unless_equals_int (p.id, 7);
  fail_unless_equals_float (p.x, 1.0f);
  fail_unless_equals_float (p.y, 2.0f);
  fail_unless (gst_taptr_points_meta_get_point (meta, 1, &p));
  fail_unless_equals_float (p.x, 3.5f);
  fail_unless_equals_float (p.y, -0.5f);
  gst_buffer_unref (out);
}

GST_END_TEST;

GST_START_TEST (test_videoconvertscale_both)
{
  GstBuffer *out = run_through ("videoconvert ! videoscale",
      CAPS ("BGRx", 4, 4), CAPS ("I420", 8, 8),
      make_frame_with_meta (GST_VIDEO_FORMAT_BGRx, 4, 4));
  GstTaptrPointsMeta *meta = gst_buffer_get_taptr_points_meta (out);
  GstTaptrPoint p;

  fail_unless (meta != NULL);
  fail_unless_equals_int (meta->width, 8);
  fail_unless (gst_taptr_points_meta_get_point (meta, 0, &p));
  fail_unless_equals_float (p.x, 2.5f);
  fail_unless_equals_float (p.y, 4.5f);
  gst_buffer_unref (out);
}

GST_END_TEST;

/* Points in a flipped or rotated frame would be wrong: the meta must go. */
GST_START_TEST (test_flip_rotate_drop_meta)
{
  const gchar *methods[] = { "horizontal-flip", "clockwise" };
  guint i;

  /* The method is set after construction: videoflip 1.22.0 forgets a
   * method given at construction (as gst_parse_launch does) and runs in
   * passthrough. */
  for (i = 0; i < G_N_ELEMENTS (methods); i++) {
    gchar *prop = g_strdup_printf ("flip:method=%s", methods[i]);
    GstBuffer *in = make_frame_with_meta (GST_VIDEO_FORMAT_RGB, 4, 4);
    GstBuffer *out;
    guint8 first_in, first_out;

    gst_buffer_memset (in, 0, 0x10, 3);
    out = run_through_with ("videoflip name=flip", prop, CAPS ("RGB", 4, 4),
        CAPS ("RGB", 4, 4), in);
    /* The frame really was flipped or rotated: its first pixel moved. */
    gst_buffer_extract (out, 0, &first_out, 1);
    first_in = 0x10;
    fail_if (first_out == first_in, "%s did not change the frame", prop);
    fail_unless (gst_buffer_get_taptr_points_meta (out) == NULL,
        "%s kept the meta", prop);
    gst_buffer_unref (out);
    g_free (prop);
  }
}

GST_END_TEST;

GST_START_TEST (test_crop_drops_meta)
{
  GstBuffer *out = run_through ("videocrop left=1 top=1", CAPS ("RGB", 4, 4),
      CAPS ("RGB", 3, 3), make_frame_with_meta (GST_VIDEO_FORMAT_RGB, 4, 4));

  fail_unless_equals_int (gst_buffer_get_size (out), 3 * 12);
  fail_unless (gst_buffer_get_taptr_points_meta (out) == NULL);
  gst_buffer_unref (out);
}

GST_END_TEST;

static Suite *
taptr_meta_suite (void)
{
  Suite *s = suite_create ("taptr-meta");
  TCase *tc = tcase_create ("general");

  suite_add_tcase (s, tc);
  tcase_add_test (tc, test_add_get);
  tcase_add_test (tc, test_bad_index);
  tcase_add_test (tc, test_many_points);
  tcase_add_test (tc, test_copy);
  tcase_add_test (tc, test_tags);
  tcase_add_test (tc, test_scale_transform_direct);
  tcase_add_test (tc, test_unknown_transform_dropped);
  tcase_add_test (tc, test_videoscale_upscale);
  tcase_add_test (tc, test_videoscale_downscale);
  tcase_add_test (tc, test_videoconvert_keeps_meta);
  tcase_add_test (tc, test_videoconvertscale_both);
  tcase_add_test (tc, test_flip_rotate_drop_meta);
  tcase_add_test (tc, test_crop_drops_meta);
  return s;
}

GST_CHECK_MAIN (taptr_meta);
