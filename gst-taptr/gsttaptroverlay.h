/* taptroverlay: draws the GstTaptrPointsMeta of each frame (points, fading
 * trails, or the edit-mode fill of the points' triangulation). */
#pragma once

#include <gst/gst.h>
#include <gst/video/video.h>
#include <gst/video/gstvideofilter.h>

G_BEGIN_DECLS

/**
 * GstTaptrOverlayMode:
 * @GST_TAPTR_OVERLAY_MODE_POINTS: draw each tracked point and its trail
 * @GST_TAPTR_OVERLAY_MODE_EDIT: fill the Delaunay triangulation of the points
 *   with a colour or an image that follows them (video editing)
 */
typedef enum {
  GST_TAPTR_OVERLAY_MODE_POINTS = 0,
  GST_TAPTR_OVERLAY_MODE_EDIT = 1,
} GstTaptrOverlayMode;

#define GST_TYPE_TAPTR_OVERLAY_MODE (gst_taptr_overlay_mode_get_type())
GType gst_taptr_overlay_mode_get_type(void);

#define GST_TYPE_TAPTR_OVERLAY (gst_taptr_overlay_get_type())
G_DECLARE_FINAL_TYPE(GstTaptrOverlay, gst_taptr_overlay, GST, TAPTR_OVERLAY, GstVideoFilter)

GST_ELEMENT_REGISTER_DECLARE(taptroverlay);

G_END_DECLS
