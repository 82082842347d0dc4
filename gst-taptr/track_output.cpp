#include "track_output.h"

#include <vector>

#include "gsttaptrmeta.h"

namespace gsttaptr {

namespace {

void post_points(GstElement* element, const HeldItem& item, GstBuffer* buffer, const FrameTimes& times,
                 uint64_t segment, const std::vector<GstTaptrPoint>& points) {
  GValue array = G_VALUE_INIT;
  gst_value_array_init(&array, points.size());
  for (const GstTaptrPoint& p : points) {
    GValue v = G_VALUE_INIT;
    g_value_init(&v, GST_TYPE_STRUCTURE);
    GstStructure* ps = gst_structure_new("point", "id", G_TYPE_UINT, p.id, "x", G_TYPE_DOUBLE, (gdouble)p.x, "y",
                                         G_TYPE_DOUBLE, (gdouble)p.y, "visible", G_TYPE_BOOLEAN, p.visible,
                                         "visibility", G_TYPE_DOUBLE, (gdouble)p.visibility, "status", G_TYPE_STRING,
                                         p.status == GST_TAPTR_POINT_STATUS_TRACKING ? "tracking" : "not-started",
                                         nullptr);
    g_value_take_boxed(&v, ps);
    gst_value_array_append_and_take_value(&array, &v);
  }
  GstStructure* st = gst_structure_new(
      "taptr-points", "frame", G_TYPE_UINT64, item.frame, "timestamp", G_TYPE_UINT64, GST_BUFFER_PTS(buffer),
      "stream-time", G_TYPE_UINT64, times.stream_time, "running-time", G_TYPE_UINT64, times.running_time,
      "duration", G_TYPE_UINT64, GST_BUFFER_DURATION(buffer), "width", G_TYPE_INT, item.width, "height",
      G_TYPE_INT, item.height, "segment", G_TYPE_UINT64, segment, nullptr);
  gst_structure_take_value(st, "points", &array);
  gst_element_post_message(element, gst_message_new_element(GST_OBJECT(element), st));
}

}  // namespace

void TrackOutput::attach(GstElement* element, const HeldItem& item, GstBuffer** buffer, const FrameTimes& times,
                         uint64_t segment, double threshold, bool post) {
  *buffer = gst_buffer_make_writable(*buffer);
  while (GstTaptrPointsMeta* old = gst_buffer_get_taptr_points_meta(*buffer))
    gst_buffer_remove_meta(*buffer, reinterpret_cast<GstMeta*>(old));
  GstTaptrPointsMeta* meta = gst_buffer_add_taptr_points_meta(*buffer, item.width, item.height, item.frame);
  std::vector<GstTaptrPoint> out;
  const GstClockTime pts = GST_BUFFER_PTS(*buffer);
  for (const FramePoint& fp : item.points) {
    GstTaptrPoint p;
    p.id = fp.id;
    p.x = fp.x;
    p.y = fp.y;
    p.visibility = fp.visibility;
    p.visible = fp.visibility > threshold;
    p.status = fp.tracking ? GST_TAPTR_POINT_STATUS_TRACKING : GST_TAPTR_POINT_STATUS_NOT_STARTED;
    gst_taptr_points_meta_add_point(meta, &p);
    out.push_back(p);
    if (csv_.is_open() && fp.tracking)
      csv_.write_row(item.frame, GST_CLOCK_TIME_IS_VALID(pts) ? static_cast<int64_t>(pts) : -1, p.id, p.x, p.y,
                     p.visible, p.visibility, segment,
                     GST_CLOCK_TIME_IS_VALID(times.stream_time) ? static_cast<int64_t>(times.stream_time) : -1);
  }
  if (post) post_points(element, item, *buffer, times, segment, out);
}

void TrackOutput::flush() {
  if (csv_.is_open()) csv_.flush();
}

}  // namespace gsttaptr
