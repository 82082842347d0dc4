#!/usr/bin/python3
"""GstTaptrPointsMeta from Python through the GstTaptr-1.0 typelib: points
added and read from Python, and read back after appsrc ! videoscale ! appsink."""

import sys
import unittest

import gi

gi.require_version("Gst", "1.0")
gi.require_version("GstTaptr", "1.0")
from gi.repository import Gst, GstTaptr  # noqa: E402


def frame_with_points(width, height):
    buf = Gst.Buffer.new_allocate(None, width * height * 3, None)
    buf.pts = 0
    buf.duration = Gst.SECOND // 30
    meta = GstTaptr.buffer_add_taptr_points_meta(buf, width, height, 17)
    p = GstTaptr.Point()
    p.id, p.x, p.y = 4, 1.0, 2.0
    p.visible, p.visibility, p.status = True, 0.75, GstTaptr.PointStatus.TRACKING
    meta.add_point(p)
    meta.add_point_values(11, 3.5, 0.0, False, 0.25, GstTaptr.PointStatus.NOT_STARTED)
    return buf


class TaptrMetaPython(unittest.TestCase):
    def test_read_back(self):
        buf = frame_with_points(4, 4)
        meta = GstTaptr.buffer_get_taptr_points_meta(buf)
        self.assertIsNotNone(meta)
        self.assertEqual((meta.width, meta.height, meta.frame_index), (4, 4, 17))
        self.assertEqual(meta.get_n_points(), 2)

        ok, pid, x, y, visible, visibility, status = meta.get_point_values(0)
        self.assertTrue(ok)
        self.assertEqual((pid, x, y, visible), (4, 1.0, 2.0, True))
        self.assertAlmostEqual(visibility, 0.75, places=6)
        self.assertEqual(status, GstTaptr.PointStatus.TRACKING)

        ok, point = meta.get_point(1)
        self.assertTrue(ok)
        self.assertEqual((point.id, point.x, point.y, point.visible), (11, 3.5, 0.0, False))
        self.assertAlmostEqual(point.visibility, 0.25, places=6)
        self.assertEqual(point.status, GstTaptr.PointStatus.NOT_STARTED)

        ok, point = meta.find_point(11)
        self.assertTrue(ok)
        self.assertEqual(point.x, 3.5)
        self.assertFalse(meta.find_point(99)[0])

        # Bad index: FALSE.
        self.assertFalse(meta.get_point_values(2)[0])
        self.assertFalse(meta.get_point(2)[0])

    def test_no_meta(self):
        self.assertIsNone(GstTaptr.buffer_get_taptr_points_meta(Gst.Buffer.new()))

    def test_status_enum_is_a_gtype(self):
        self.assertTrue(GstTaptr.PointStatus.__gtype__.is_a(gi.repository.GObject.TYPE_ENUM))
        self.assertEqual(int(GstTaptr.PointStatus.NOT_STARTED), 0)
        self.assertEqual(int(GstTaptr.PointStatus.TRACKING), 1)

    def test_through_videoscale(self):
        caps = "video/x-raw,format=RGB,width={},height={},framerate=30/1,pixel-aspect-ratio=1/1"
        pipeline = Gst.parse_launch(
            'appsrc name=src format=time caps="{}" ! videoscale ! capsfilter caps="{}" ! '
            "appsink name=sink sync=false".format(caps.format(4, 4), caps.format(8, 8)))
        src = pipeline.get_by_name("src")
        sink = pipeline.get_by_name("sink")
        pipeline.set_state(Gst.State.PLAYING)
        self.assertEqual(src.emit("push-buffer", frame_with_points(4, 4)), Gst.FlowReturn.OK)
        src.emit("end-of-stream")
        sample = sink.emit("try-pull-sample", 10 * Gst.SECOND)
        pipeline.set_state(Gst.State.NULL)
        self.assertIsNotNone(sample)

        meta = GstTaptr.buffer_get_taptr_points_meta(sample.get_buffer())
        self.assertIsNotNone(meta)
        self.assertEqual((meta.width, meta.height, meta.frame_index), (8, 8, 17))
        # Pixel edges map onto pixel edges: x' = (x + 0.5) * 2 - 0.5.
        ok, pid, x, y, visible, _, _ = meta.get_point_values(0)
        self.assertEqual((ok, pid, x, y, visible), (True, 4, 2.5, 4.5, True))
        ok, pid, x, y, visible, _, _ = meta.get_point_values(1)
        self.assertEqual((ok, pid, x, y, visible), (True, 11, 7.5, 0.5, False))


if __name__ == "__main__":
    Gst.init(None)
    sys.exit(0 if unittest.main(exit=False, verbosity=2).result.wasSuccessful() else 1)
