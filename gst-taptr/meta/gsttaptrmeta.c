/* GstTaptrPointsMeta: registration, transforms and accessors. */

/**
 * SECTION:gsttaptrmeta
 * @title: GstTaptrPointsMeta
 * @short_description: Points tracked on a video frame
 *
 * The taptr element attaches one #GstTaptrPointsMeta to each frame it
 * pushes. The meta holds the frame index, the frame size the coordinates
 * refer to, and one #GstTaptrPoint per tracked point.
 *
 * The meta is tagged "video", "size" and "orientation": elements that only
 * convert colours or scale keep it (videoconvert, videoscale call its scale
 * transform, which rescales the points), elements that change the geometry
 * in any other way (flip, rotate, crop) drop it.
 *
 * From Python:
 * |[<!-- language="Python" -->
 * gi.require_version("GstTaptr", "1.0")
 * from gi.repository import GstTaptr
 * meta = GstTaptr.buffer_get_taptr_points_meta(buf)
 * for i in range(meta.get_n_points()):
 *     ok, pid, x, y, visible, visibility, status = meta.get_point_values(i)
 * ]|
 */

#include "gsttaptrmeta.h"

GType
gst_taptr_point_status_get_type (void)
{
  static GType type = 0;
  static const GEnumValue values[] = {
    {GST_TAPTR_POINT_STATUS_NOT_STARTED,
        "The query frame of the point is not reached yet", "not-started"},
    {GST_TAPTR_POINT_STATUS_TRACKING, "The point is tracked", "tracking"},
    {0, NULL, NULL}
  };

  if (g_once_init_enter (&type)) {
    GType t = g_enum_register_static ("GstTaptrPointStatus", values);
    g_once_init_leave (&type, t);
  }
  return type;
}

GType
gst_taptr_points_meta_api_get_type (void)
{
  static GType type = 0;
  static const gchar *tags[] = {
    GST_META_TAG_VIDEO_STR, GST_META_TAG_VIDEO_SIZE_STR,
    GST_META_TAG_VIDEO_ORIENTATION_STR, NULL
  };

  if (g_once_init_enter (&type)) {
    GType t = gst_meta_api_type_register ("GstTaptrPointsMetaAPI", tags);
    g_once_init_leave (&type, t);
  }
  return type;
}

static gboolean
gst_taptr_points_meta_init (GstMeta * meta, gpointer params, GstBuffer * buffer)
{
  GstTaptrPointsMeta *pmeta = (GstTaptrPointsMeta *) meta;

  pmeta->frame_index = 0;
  pmeta->width = 0;
  pmeta->height = 0;
  pmeta->points = g_array_new (FALSE, FALSE, sizeof (GstTaptrPoint));
  return TRUE;
}

static void
gst_taptr_points_meta_free (GstMeta * meta, GstBuffer * buffer)
{
  GstTaptrPointsMeta *pmeta = (GstTaptrPointsMeta *) meta;

  g_array_free (pmeta->points, TRUE);
  pmeta->points = NULL;
}

/* Scaling maps pixel edges onto pixel edges (x_edge = x + 0.5), which is
 * also what videoscale does, so a point stays on the same image content. */
static void
scale_points (GstTaptrPointsMeta * dmeta, const GstTaptrPointsMeta * smeta,
    gdouble sx, gdouble sy)
{
  guint i;

  dmeta->width = (guint) (smeta->width * sx + 0.5);
  dmeta->height = (guint) (smeta->height * sy + 0.5);
  for (i = 0; i < dmeta->points->len; i++) {
    GstTaptrPoint *p = &g_array_index (dmeta->points, GstTaptrPoint, i);

    p->x = (gfloat) ((p->x + 0.5) * sx - 0.5);
    p->y = (gfloat) ((p->y + 0.5) * sy - 0.5);
  }
}

static gboolean
gst_taptr_points_meta_transform (GstBuffer * dest, GstMeta * meta,
    GstBuffer * buffer, GQuark type, gpointer data)
{
  GstTaptrPointsMeta *smeta = (GstTaptrPointsMeta *) meta;
  GstTaptrPointsMeta *dmeta;

  if (GST_META_TRANSFORM_IS_COPY (type)) {
    /* A region copy keeps the points too: they describe the frame, not
     * a byte range of it. */
    dmeta = gst_buffer_add_taptr_points_meta (dest, smeta->width,
        smeta->height, smeta->frame_index);
    if (!dmeta)
      return FALSE;
    g_array_append_vals (dmeta->points, smeta->points->data,
        smeta->points->len);
    return TRUE;
  }

  if (GST_VIDEO_META_TRANSFORM_IS_SCALE (type)) {
    GstVideoMetaTransform *trans = (GstVideoMetaTransform *) data;
    gint ow = GST_VIDEO_INFO_WIDTH (trans->in_info);
    gint oh = GST_VIDEO_INFO_HEIGHT (trans->in_info);
    gint nw = GST_VIDEO_INFO_WIDTH (trans->out_info);
    gint nh = GST_VIDEO_INFO_HEIGHT (trans->out_info);

    if (ow <= 0 || oh <= 0 || nw <= 0 || nh <= 0)
      return FALSE;

    dmeta = gst_buffer_add_taptr_points_meta (dest, smeta->width,
        smeta->height, smeta->frame_index);
    if (!dmeta)
      return FALSE;
    g_array_append_vals (dmeta->points, smeta->points->data,
        smeta->points->len);
    scale_points (dmeta, smeta, (gdouble) nw / ow, (gdouble) nh / oh);
    return TRUE;
  }

  /* Any other transform (e.g. a geometry change we do not know): drop. */
  return FALSE;
}

/**
 * gst_taptr_points_meta_get_info:
 *
 * Returns: (transfer none): the #GstMetaInfo of #GstTaptrPointsMeta
 */
const GstMetaInfo *
gst_taptr_points_meta_get_info (void)
{
  static const GstMetaInfo *info = NULL;

  if (g_once_init_enter ((GstMetaInfo **) & info)) {
    const GstMetaInfo *mi = gst_meta_register (GST_TAPTR_POINTS_META_API_TYPE,
        "GstTaptrPointsMeta", sizeof (GstTaptrPointsMeta),
        gst_taptr_points_meta_init, gst_taptr_points_meta_free,
        gst_taptr_points_meta_transform);
    g_once_init_leave ((GstMetaInfo **) & info, (GstMetaInfo *) mi);
  }
  return info;
}

/**
 * gst_buffer_add_taptr_points_meta:
 * @buffer: a writable #GstBuffer
 * @width: width in pixels of the frame the coordinates will refer to
 * @height: height in pixels of the frame the coordinates will refer to
 * @frame_index: index of the frame in its stream
 *
 * Attaches an empty #GstTaptrPointsMeta to @buffer; add the points with
 * gst_taptr_points_meta_add_point().
 *
 * Returns: (transfer none) (nullable): the new meta, owned by @buffer
 */
GstTaptrPointsMeta *
gst_buffer_add_taptr_points_meta (GstBuffer * buffer, guint width,
    guint height, guint64 frame_index)
{
  GstTaptrPointsMeta *meta;

  g_return_val_if_fail (GST_IS_BUFFER (buffer), NULL);
  g_return_val_if_fail (gst_buffer_is_writable (buffer), NULL);

  meta = (GstTaptrPointsMeta *) gst_buffer_add_meta (buffer,
      GST_TAPTR_POINTS_META_INFO, NULL);
  if (!meta)
    return NULL;
  meta->width = width;
  meta->height = height;
  meta->frame_index = frame_index;
  return meta;
}

/**
 * gst_buffer_get_taptr_points_meta:
 * @buffer: a #GstBuffer
 *
 * Returns: (transfer none) (nullable): the #GstTaptrPointsMeta of @buffer,
 *   or %NULL when it has none
 */
GstTaptrPointsMeta *
gst_buffer_get_taptr_points_meta (GstBuffer * buffer)
{
  g_return_val_if_fail (GST_IS_BUFFER (buffer), NULL);

  return (GstTaptrPointsMeta *) gst_buffer_get_meta (buffer,
      GST_TAPTR_POINTS_META_API_TYPE);
}

/**
 * gst_taptr_points_meta_add_point:
 * @meta: a #GstTaptrPointsMeta
 * @point: the point to append (copied)
 *
 * Appends a copy of @point.
 */
void
gst_taptr_points_meta_add_point (GstTaptrPointsMeta * meta,
    const GstTaptrPoint * point)
{
  g_return_if_fail (meta != NULL);
  g_return_if_fail (point != NULL);

  g_array_append_vals (meta->points, point, 1);
}

/**
 * gst_taptr_points_meta_add_point_values:
 * @meta: a #GstTaptrPointsMeta
 * @id: stable id of the point
 * @x: horizontal position in pixels
 * @y: vertical position in pixels
 * @visible: whether the point is visible
 * @visibility: probability of being visible, 0 to 1
 * @status: the #GstTaptrPointStatus of the point
 *
 * Appends a point given by its fields (for bindings).
 */
void
gst_taptr_points_meta_add_point_values (GstTaptrPointsMeta * meta, guint id,
    gfloat x, gfloat y, gboolean visible, gfloat visibility,
    GstTaptrPointStatus status)
{
  GstTaptrPoint p;

  g_return_if_fail (meta != NULL);

  p.id = id;
  p.x = x;
  p.y = y;
  p.visible = visible ? TRUE : FALSE;
  p.visibility = visibility;
  p.status = status;
  g_array_append_vals (meta->points, &p, 1);
}

/**
 * gst_taptr_points_meta_get_n_points:
 * @meta: a #GstTaptrPointsMeta
 *
 * Returns: the number of points in @meta
 */
guint
gst_taptr_points_meta_get_n_points (const GstTaptrPointsMeta * meta)
{
  g_return_val_if_fail (meta != NULL, 0);

  return meta->points->len;
}

/**
 * gst_taptr_points_meta_get_point:
 * @meta: a #GstTaptrPointsMeta
 * @index: index of the point, below gst_taptr_points_meta_get_n_points()
 * @point: (out caller-allocates): where to copy the point
 *
 * Returns: %TRUE and fills @point when @index is valid, %FALSE (and leaves
 *   @point untouched) otherwise
 */
gboolean
gst_taptr_points_meta_get_point (const GstTaptrPointsMeta * meta,
    guint index, GstTaptrPoint * point)
{
  g_return_val_if_fail (meta != NULL, FALSE);
  g_return_val_if_fail (point != NULL, FALSE);

  if (index >= meta->points->len)
    return FALSE;
  *point = g_array_index (meta->points, GstTaptrPoint, index);
  return TRUE;
}

/**
 * gst_taptr_points_meta_get_point_values:
 * @meta: a #GstTaptrPointsMeta
 * @index: index of the point, below gst_taptr_points_meta_get_n_points()
 * @id: (out) (optional): the point's id
 * @x: (out) (optional): horizontal position in pixels
 * @y: (out) (optional): vertical position in pixels
 * @visible: (out) (optional): whether the point is visible
 * @visibility: (out) (optional): probability of being visible, 0 to 1
 * @status: (out) (optional): the point's #GstTaptrPointStatus
 *
 * The fields of one point as out parameters (for bindings).
 *
 * Returns: %TRUE when @index is valid; %FALSE otherwise, and then the out
 *   parameters are left untouched
 */
gboolean
gst_taptr_points_meta_get_point_values (const GstTaptrPointsMeta * meta,
    guint index, guint * id, gfloat * x, gfloat * y, gboolean * visible,
    gfloat * visibility, GstTaptrPointStatus * status)
{
  const GstTaptrPoint *p;

  g_return_val_if_fail (meta != NULL, FALSE);

  if (index >= meta->points->len)
    return FALSE;
  p = &g_array_index (meta->points, GstTaptrPoint, index);
  if (id)
    *id = p->id;
  if (x)
    *x = p->x;
  if (y)
    *y = p->y;
  if (visible)
    *visible = p->visible;
  if (visibility)
    *visibility = p->visibility;
  if (status)
    *status = p->status;
  return TRUE;
}

/**
 * gst_taptr_points_meta_find_point:
 * @meta: a #GstTaptrPointsMeta
 * @id: the id to look for
 * @point: (out caller-allocates): where to copy the point
 *
 * Looks a point up by its id.
 *
 * Returns: %TRUE and fills @point when @meta has a point with @id
 */
gboolean
gst_taptr_points_meta_find_point (const GstTaptrPointsMeta * meta, guint id,
    GstTaptrPoint * point)
{
  guint i;

  g_return_val_if_fail (meta != NULL, FALSE);
  g_return_val_if_fail (point != NULL, FALSE);

  for (i = 0; i < meta->points->len; i++) {
    const GstTaptrPoint *p = &g_array_index (meta->points, GstTaptrPoint, i);

    if (p->id == id) {
      *point = *p;
      return TRUE;
    }
  }
  return FALSE;
}
