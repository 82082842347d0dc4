// The taptr element's frame output on its own (no pipeline): the points meta
// (replacing upstream's), the visibility threshold, the tracks CSV rows and
// their write errors, and the "taptr-points" message.
#include <gst/gst.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>

#include "gsttaptrmeta.h"
#include "track_output.h"
#include "../test_common.h"

#include <check.h>

using gsttaptr::FramePoint;
using gsttaptr::FrameTimes;
using gsttaptr::HeldItem;
using gsttaptr::TrackOutput;

namespace {

// Frame 7 of 64x48: two tracked points, one not started yet.
HeldItem frame_item() {
  HeldItem it;
  it.is_frame = it.tracked = true;
  it.frame = 7;
  it.width = 64;
  it.height = 48;
  FramePoint a;
  a.id = 0;
  a.x = 10.5f;
  a.y = 20.25f;
  a.visibility = 0.9f;
  a.tracking = true;
  FramePoint b = a;
  b.id = 3;
  b.x = 30;
  b.visibility = 0.3f;
  FramePoint c = a;
  c.id = 4;
  c.tracking = false;
  it.points = {a, b, c};
  return it;
}

GstBuffer* frame_buffer() {
  GstBuffer* b = gst_buffer_new_allocate(nullptr, 16, nullptr);
  GST_BUFFER_PTS(b) = 280 * GST_MSECOND;
  GST_BUFFER_DURATION(b) = 40 * GST_MSECOND;
  return b;
}

std::string scratch(const char* name) {
  const char* d = std::getenv("TAPTR_TEST_SCRATCH");
  std::string dir = d ? d : "/tmp";
  g_mkdir_with_parents(dir.c_str(), 0755);
  return dir + "/" + name;
}

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

}  // namespace

TAPTR_TEST(test_meta_replaces_upstreams_and_applies_the_threshold) {
  TrackOutput out;
  GstElement* element = gst_bin_new("taptr");
  GstBuffer* buffer = frame_buffer();
  gst_buffer_add_taptr_points_meta(buffer, 1, 1, 99);  // from upstream
  const HeldItem it = frame_item();
  out.attach(element, it, &buffer, FrameTimes{}, 0, 0.5, false);
  int metas = 0;
  gpointer state = nullptr;
  while (GstMeta* m = gst_buffer_iterate_meta_filtered(buffer, &state, GST_TAPTR_POINTS_META_API_TYPE)) {
    (void)m;
    ++metas;
  }
  ck_assert_int_eq(metas, 1);
  GstTaptrPointsMeta* meta = gst_buffer_get_taptr_points_meta(buffer);
  ck_assert_uint_eq(meta->width, 64);
  ck_assert_uint_eq(meta->height, 48);
  ck_assert_uint_eq(meta->frame_index, 7);
  ck_assert_uint_eq(gst_taptr_points_meta_get_n_points(meta), 3);
  GstTaptrPoint p0, p1, p2;
  ck_assert(gst_taptr_points_meta_get_point(meta, 0, &p0) && gst_taptr_points_meta_get_point(meta, 1, &p1) &&
            gst_taptr_points_meta_get_point(meta, 2, &p2));
  ck_assert(p0.id == 0 && p0.visible && p0.x == 10.5f && p0.y == 20.25f);
  ck_assert(p1.id == 3 && !p1.visible);  // 0.3 is below the threshold
  ck_assert(p2.id == 4 && p2.status == GST_TAPTR_POINT_STATUS_NOT_STARTED);
  ck_assert(p0.status == GST_TAPTR_POINT_STATUS_TRACKING);
  // A second attach (the same buffer through again) still leaves one meta.
  out.attach(element, it, &buffer, FrameTimes{}, 0, 0.2, false);
  ck_assert(gst_taptr_points_meta_get_point(gst_buffer_get_taptr_points_meta(buffer), 1, &p1) && p1.visible);
  gst_buffer_unref(buffer);
  gst_object_unref(element);
}
END_TEST

TAPTR_TEST(test_csv_rows_for_tracked_points) {
  const std::string path = scratch("track-output.csv");
  TrackOutput out;
  out.open_csv(path);
  GstElement* element = gst_bin_new("taptr");
  GstBuffer* buffer = frame_buffer();
  FrameTimes times;
  times.stream_time = 1280 * GST_MSECOND;
  out.attach(element, frame_item(), &buffer, times, 2, 0.5, false);
  out.flush();
  const std::string text = slurp(path);
  // Header and the two tracked points (point 4 has not started: no row).
  std::istringstream lines(text);
  std::string header, r0, r1, extra;
  std::getline(lines, header);
  std::getline(lines, r0);
  std::getline(lines, r1);
  ck_assert_str_eq(header.c_str(), "frame,pts_ns,id,x,y,visible,visibility,segment,stream_time_ns");
  ck_assert_msg(r0.rfind("7,280000000,0,10.5", 0) == 0 && r0.find(",1,0.9") != std::string::npos &&
                    r0.find(",2,1280000000") != std::string::npos,
                "row %s", r0.c_str());
  ck_assert_msg(r1.rfind("7,280000000,3,30", 0) == 0 && r1.find(",0,0.3") != std::string::npos, "row %s",
                r1.c_str());
  ck_assert(!std::getline(lines, extra));
  out.close_csv();
  gst_buffer_unref(buffer);
  gst_object_unref(element);
  std::remove(path.c_str());
}
END_TEST

TAPTR_TEST(test_csv_write_error_throws) {
  if (!g_file_test("/dev/full", G_FILE_TEST_EXISTS)) {
    taptr_test::skip("test_csv_write_error_throws: no /dev/full here, the write error is not checked");
    return;
  }
  TrackOutput out;
  out.open_csv("/dev/full");
  GstElement* element = gst_bin_new("taptr");
  GstBuffer* buffer = frame_buffer();
  bool threw = false;
  try {
    for (int i = 0; i < 2000 && !threw; ++i) {  // past any stdio buffer
      out.attach(element, frame_item(), &buffer, FrameTimes{}, 0, 0.5, false);
      out.flush();
    }
  } catch (const std::exception& e) {
    threw = std::string(e.what()).find("/dev/full") != std::string::npos;
  }
  ck_assert_msg(threw, "no error naming /dev/full");
  gst_buffer_unref(buffer);
  gst_object_unref(element);
}
END_TEST

TAPTR_TEST(test_message_carries_the_frame) {
  TrackOutput out;
  GstElement* element = gst_bin_new("taptr");
  GstBus* bus = gst_bus_new();
  gst_element_set_bus(element, bus);
  GstBuffer* buffer = frame_buffer();
  FrameTimes times;
  times.stream_time = 1280 * GST_MSECOND;
  times.running_time = 80 * GST_MSECOND;
  out.attach(element, frame_item(), &buffer, times, 5, 0.5, true);
  GstMessage* msg = gst_bus_pop_filtered(bus, GST_MESSAGE_ELEMENT);
  ck_assert(msg != nullptr);
  const GstStructure* st = gst_message_get_structure(msg);
  ck_assert(gst_structure_has_name(st, "taptr-points"));
  guint64 frame = 0, ts = 0, stream = 0, running = 0, segment = 0;
  ck_assert(gst_structure_get_uint64(st, "frame", &frame) && frame == 7);
  ck_assert(gst_structure_get_uint64(st, "timestamp", &ts) && ts == 280 * GST_MSECOND);
  ck_assert(gst_structure_get_uint64(st, "stream-time", &stream) && stream == 1280 * GST_MSECOND);
  ck_assert(gst_structure_get_uint64(st, "running-time", &running) && running == 80 * GST_MSECOND);
  ck_assert(gst_structure_get_uint64(st, "segment", &segment) && segment == 5);
  const GValue* points = gst_structure_get_value(st, "points");
  ck_assert_uint_eq(gst_value_array_get_size(points), 3);
  const GstStructure* p1 = gst_value_get_structure(gst_value_array_get_value(points, 1));
  guint id = 0;
  gboolean visible = TRUE;
  ck_assert(gst_structure_get_uint(p1, "id", &id) && id == 3);
  ck_assert(gst_structure_get_boolean(p1, "visible", &visible) && !visible);
  ck_assert_str_eq(gst_structure_get_string(gst_value_get_structure(gst_value_array_get_value(points, 2)), "status"),
                   "not-started");
  gst_message_unref(msg);
  // Without `post`, no message.
  out.attach(element, frame_item(), &buffer, times, 5, 0.5, false);
  ck_assert(gst_bus_pop_filtered(bus, GST_MESSAGE_ELEMENT) == nullptr);
  gst_element_set_bus(element, nullptr);
  gst_object_unref(bus);
  gst_buffer_unref(buffer);
  gst_object_unref(element);
}
END_TEST

int main(int argc, char** argv) {
  gst_init(&argc, &argv);
  return taptr_test::run_cases("track-output", {{"output", 0, false}});
}
