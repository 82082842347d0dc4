/* GstTaptrPointsMeta: the points tracked on a video frame, attached to the
 * frame's buffer by the taptr element and read by the overlay and by
 * applications (C, or any language through the GstTaptr-1.0 typelib). */

#ifndef __GST_TAPTR_META_H__
#define __GST_TAPTR_META_H__

#include <gst/gst.h>
#include <gst/video/video.h>

G_BEGIN_DECLS

/**
 * GstTaptrPointStatus:
 * @GST_TAPTR_POINT_STATUS_NOT_STARTED: the point's query frame has not been
 *   reached yet: it is not tracked on this frame (consumers should not
 *   draw it; its position is a placeholder)
 * @GST_TAPTR_POINT_STATUS_TRACKING: the point is being tracked on this frame
 *
 * Where a point is in its life.
 */
typedef enum {
  GST_TAPTR_POINT_STATUS_NOT_STARTED = 0,
  GST_TAPTR_POINT_STATUS_TRACKING = 1
} GstTaptrPointStatus;

GType gst_taptr_point_status_get_type (void);
#define GST_TYPE_TAPTR_POINT_STATUS (gst_taptr_point_status_get_type ())

/**
 * GstTaptrPoint:
 * @id: stable id of the tracked point
 * @x: horizontal position, in pixels of the frame the meta refers to
 *   (pixel centres at integer coordinates)
 * @y: vertical position, in pixels, same convention as @x
 * @visible: whether @visibility is above the producer's threshold
 * @visibility: probability that the point is visible, 0 to 1
 * @status: a #GstTaptrPointStatus
 *
 * One tracked point on one frame.
 */
typedef struct {
  guint id;
  gfloat x;
  gfloat y;
  gboolean visible;
  gfloat visibility;
  GstTaptrPointStatus status;
} GstTaptrPoint;

/**
 * GstTaptrPointsMeta:
 * @meta: parent #GstMeta
 * @frame_index: index of the frame in its stream, counted from 0 by the
 *   producer
 * @width: width in pixels of the frame the point coordinates refer to
 * @height: height in pixels of the frame the point coordinates refer to
 *
 * The tracked points of one video frame. Read the points with
 * gst_taptr_points_meta_get_n_points() and gst_taptr_points_meta_get_point().
 */
typedef struct _GstTaptrPointsMeta GstTaptrPointsMeta;

struct _GstTaptrPointsMeta {
  GstMeta meta;

  guint64 frame_index;
  guint width;
  guint height;

  /*< private >*/
  GArray *points;
  gpointer _gst_reserved[GST_PADDING];
};

GType gst_taptr_points_meta_api_get_type (void);
#define GST_TAPTR_POINTS_META_API_TYPE (gst_taptr_points_meta_api_get_type ())

const GstMetaInfo *gst_taptr_points_meta_get_info (void);
#define GST_TAPTR_POINTS_META_INFO (gst_taptr_points_meta_get_info ())

GstTaptrPointsMeta *gst_buffer_add_taptr_points_meta (GstBuffer * buffer,
    guint width, guint height, guint64 frame_index);

GstTaptrPointsMeta *gst_buffer_get_taptr_points_meta (GstBuffer * buffer);

void gst_taptr_points_meta_add_point (GstTaptrPointsMeta * meta,
    const GstTaptrPoint * point);

void gst_taptr_points_meta_add_point_values (GstTaptrPointsMeta * meta,
    guint id, gfloat x, gfloat y, gboolean visible, gfloat visibility,
    GstTaptrPointStatus status);

guint gst_taptr_points_meta_get_n_points (const GstTaptrPointsMeta * meta);

gboolean gst_taptr_points_meta_get_point (const GstTaptrPointsMeta * meta,
    guint index, GstTaptrPoint * point);

gboolean gst_taptr_points_meta_get_point_values (const GstTaptrPointsMeta * meta,
    guint index, guint * id, gfloat * x, gfloat * y, gboolean * visible,
    gfloat * visibility, GstTaptrPointStatus * status);

gboolean gst_taptr_points_meta_find_point (const GstTaptrPointsMeta * meta,
    guint id, GstTaptrPoint * point);

G_END_DECLS

#endif /* __GST_TAPTR_META_H__ */
