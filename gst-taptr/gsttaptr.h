/* taptr: tracks points through a video with TAPTR (libtaptr's online
 * tracker) and attaches them to every buffer as a GstTaptrPointsMeta. */
#pragma once

#include <gst/gst.h>
#include <gst/video/video.h>

G_BEGIN_DECLS

/**
 * GstTaptrLatencyMode:
 * @GST_TAPTR_LATENCY_MODE_FINAL: a frame leaves with the result of the last
 *   sliding window that contains it (the official result); latency
 *   window-size - 1 frames.
 * @GST_TAPTR_LATENCY_MODE_LOW_LATENCY: a frame leaves with the result of the
 *   first window that contains it; latency stride - 1 frames.
 */
typedef enum {
  GST_TAPTR_LATENCY_MODE_FINAL = 0,
  GST_TAPTR_LATENCY_MODE_LOW_LATENCY = 1,
} GstTaptrLatencyMode;

#define GST_TYPE_TAPTR_LATENCY_MODE (gst_taptr_latency_mode_get_type())
GType gst_taptr_latency_mode_get_type(void);

#define GST_TYPE_TAPTR (gst_taptr_get_type())
G_DECLARE_FINAL_TYPE(GstTaptr, gst_taptr, GST, TAPTR, GstElement)

GST_ELEMENT_REGISTER_DECLARE(taptr);

G_END_DECLS
