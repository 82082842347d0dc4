#!/usr/bin/python3
"""Prints the points taptr tracks, from Python (PyGObject).

Two ways to get them:
  * default: a pad probe on taptr's src pad reads the GstTaptrPointsMeta of
    every buffer (GstTaptr-1.0 typelib, from libgsttaptrmeta);
  * --messages: the "taptr-points" element messages taptr posts on the bus
    with post-messages=true (no typelib needed).

  print_points.py [--model FILE] [--points "x,y;..."] [--grid N] [--frames N]
                  [--input-size N] [--threads N] [--source "LAUNCH FRAGMENT"] [--messages]

Output, one line per point and frame:
  frame 12 pts 400000000 id 3 x 120.51 y 64.02 visible 1 visibility 0.912 tracking
(pts in nanoseconds, -1 when the buffer has none)
"""
import argparse
import sys

import gi

gi.require_version("Gst", "1.0")
from gi.repository import Gst  # noqa: E402


def print_point(frame, pts, pid, x, y, visible, visibility, status):
    if pts == Gst.CLOCK_TIME_NONE:
        pts = -1
    print(f"frame {frame} pts {pts} id {pid} x {x:.2f} y {y:.2f} visible {int(visible)} "
          f"visibility {visibility:.3f} {status}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", help="model file (default: the installed default model)")
    ap.add_argument("--points", help='points to track, "x,y;x,y" in pixels of the first frame')
    ap.add_argument("--grid", type=int, default=0, help="track an N x N grid (default 3 without --points)")
    ap.add_argument("--frames", type=int, default=30, help="frames of the test source (default 30)")
    ap.add_argument("--input-size", type=int, default=0, help="model input size (0 = the model's)")
    ap.add_argument("--threads", type=int, default=0, help="CPU threads (0 = all cores)")
    ap.add_argument("--source", help="source part of the pipeline, up to raw video")
    ap.add_argument("--messages", action="store_true", help="read the bus messages instead of the buffer meta")
    args = ap.parse_args()

    Gst.init(None)
    source = args.source or f"videotestsrc pattern=ball num-buffers={args.frames} ! video/x-raw,width=160,height=120"
    pipeline = Gst.parse_launch(f"{source} ! videoconvert ! taptr name=tracker ! fakesink sync=false")
    tracker = pipeline.get_by_name("tracker")
    if args.model:
        tracker.set_property("model", args.model)
    if args.points:
        tracker.set_property("points", args.points)
    grid = args.grid if args.grid > 0 or args.points else 3
    tracker.set_property("grid-size", grid)
    tracker.set_property("input-size", args.input_size)
    tracker.set_property("threads", args.threads)
    counts = {"frames": 0, "without": 0}

    if args.messages:
        tracker.set_property("post-messages", True)
    else:
        gi.require_version("GstTaptr", "1.0")
        from gi.repository import GstTaptr

        def on_buffer(pad, info):
            buf = info.get_buffer()
            counts["frames"] += 1
            meta = GstTaptr.buffer_get_taptr_points_meta(buf)
            if meta is None:  # no points: taptr passes buffers on as they are
                counts["without"] += 1
                return Gst.PadProbeReturn.OK
            for i in range(meta.get_n_points()):
                ok, p = meta.get_point(i)
                if ok:
                    status = "tracking" if p.status == GstTaptr.PointStatus.TRACKING else "not-started"
                    print_point(meta.frame_index, buf.pts, p.id, p.x, p.y, p.visible, p.visibility, status)
            return Gst.PadProbeReturn.OK

        tracker.get_static_pad("src").add_probe(Gst.PadProbeType.BUFFER, on_buffer)

    bus = pipeline.get_bus()
    status = 0
    msg = None
    if pipeline.set_state(Gst.State.PLAYING) == Gst.StateChangeReturn.FAILURE:
        status = 1
    while status == 0:
        msg = bus.timed_pop_filtered(Gst.CLOCK_TIME_NONE,
                                     Gst.MessageType.EOS | Gst.MessageType.ERROR | Gst.MessageType.ELEMENT)
        if msg.type == Gst.MessageType.EOS:
            break
        if msg.type == Gst.MessageType.ERROR:
            status = 1
            break
        s = msg.get_structure()
        if s is None or s.get_name() != "taptr-points":
            continue
        counts["frames"] += 1
        for p in s.get_value("points"):
            print_point(s.get_value("frame"), s.get_value("timestamp"), p.get_value("id"), p.get_value("x"),
                        p.get_value("y"), p.get_value("visible"), p.get_value("visibility"), p.get_string("status"))
    if status:
        msg = msg or bus.pop_filtered(Gst.MessageType.ERROR)
        if msg:
            err, debug = msg.parse_error()
            print(f"error from {msg.src.get_name()}: {err.message}\n{debug or ''}", file=sys.stderr)
    print(f"{counts['frames']} frames, {counts['without']} without points", file=sys.stderr)
    pipeline.set_state(Gst.State.NULL)
    return status


if __name__ == "__main__":
    sys.exit(main())
