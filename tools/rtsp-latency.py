#!/usr/bin/python3
"""Measures what taptr adds to a live RTSP pipeline: the frames it holds, the time a frame spends in
it, the frames/s it keeps up with, and the latency the pipeline reports (docs/pipelines.md).

    tools/rtsp-latency.py [options] [URL] [-- TAPTR_PROPERTY=VALUE ...]
    e.g. GST_PLUGIN_PATH=build/gst-taptr tools/rtsp-latency.py --frames 200 -- grid-size=8 latency-mode=low-latency

Without URL, pipelines/rtsp-server.py serves --serve FILE (default: the sample video vtest.avi,
H.264-coded live on this machine) on a free port of 127.0.0.1 and is stopped at the end. The client
is the pipeline of pipelines/rtsp-track.sh:

    rtspsrc location=URL latency=MS ! application/x-rtp,media=video ! decodebin ! [queue leaky] !
        videoconvert ! taptr PROPERTIES ! fakesink sync=false

with pad probes on taptr: for each frame that leaves it, "held" is the number of frames that came in
after it before it left, "in element" the wall time from its arrival to its departure. Stops after
--frames frames have left taptr (or at the end of the stream) and prints one line per measure.
--watch URL only decodes the stream (no taptr) and gives its frames/s: the rate an
rtsp-serve.sh stream is served at.
"""
import argparse
import os
import select
import signal
import statistics
import subprocess
import sys
import time

import gi

gi.require_version("Gst", "1.0")
from gi.repository import Gst  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLES = ["/usr/share/doc/opencv-doc/examples/data/vtest.avi", "/usr/share/opencv4/samples/data/vtest.avi"]


def start_server(path, key_int):
    argv = ["/usr/bin/python3", os.path.join(ROOT, "pipelines", "rtsp-server.py"), "--port", "0", "--mount", "/input",
            "--", "filesrc", f"location={path}", "!", "decodebin", "!", "videoconvert", "!", "x264enc",
            "tune=zerolatency", "speed-preset=ultrafast", f"key-int-max={key_int}", "!", "rtph264pay", "name=pay0",
            "pt=96", "config-interval=-1"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, start_new_session=True)
    if not select.select([proc.stdout], [], [], 30)[0]:
        os.killpg(proc.pid, signal.SIGKILL)
        sys.exit("rtsp-latency.py: the server printed no URL in 30 s")
    url = proc.stdout.readline().decode().strip()
    if not url.startswith("rtsp://"):
        sys.exit(f"rtsp-latency.py: the server failed (exit {proc.wait()})")
    return proc, url


def main():
    parser = argparse.ArgumentParser(description="taptr's added latency and frames/s in a live RTSP pipeline")
    parser.add_argument("url", nargs="?", help="rtsp://... (default: serve --serve FILE on this machine)")
    parser.add_argument("--serve", help="file to serve when no URL is given (default: vtest.avi)")
    parser.add_argument("--frames", type=int, default=200, help="frames out of taptr to measure (default 200)")
    parser.add_argument("--latency", type=int, default=200, help="rtspsrc latency, ms (default 200)")
    parser.add_argument("--transport", default="", help="rtspsrc protocols (default: its own)")
    parser.add_argument("--drop", type=int, default=0, metavar="N",
                        help="a leaky queue of N frames before taptr (rtsp-track.sh's DROP=1; default 0: none)")
    parser.add_argument("--watch", action="store_true", help="no taptr: the frames/s the stream comes at")
    parser.add_argument("--skip", type=int, default=8,
                        help="first frames out left out of the time measures (start-up; default 8)")
    argv = sys.argv[1:]
    properties = argv[argv.index("--") + 1:] if "--" in argv else []
    args = parser.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    args.properties = properties
    if args.frames <= args.skip + 1:
        parser.error("--frames must be larger than --skip + 1")

    Gst.init(None)
    if not args.watch and Gst.ElementFactory.find("taptr") is None:
        build = os.path.join(ROOT, "build", "gst-taptr")
        sys.exit(f"rtsp-latency.py: no taptr element (GST_PLUGIN_PATH={build} for a build tree)")
    server = None
    url = args.url
    if url is None:
        path = args.serve or next((p for p in SAMPLES if os.path.exists(p)), None)
        if path is None or not os.path.exists(path):
            sys.exit("rtsp-latency.py: nothing to serve (no --serve FILE, no sample video)")
        server, url = start_server(path, 30)
    try:
        measure(url, args)
    finally:
        if server is not None:
            os.killpg(server.pid, signal.SIGINT)
            try:
                server.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(server.pid, signal.SIGKILL)
                server.wait()


def measure(url, args):
    protocols = f" protocols={args.transport}" if args.transport else ""
    queue = (f"queue max-size-buffers={args.drop} max-size-bytes=0 max-size-time=0 leaky=downstream ! "
             if args.drop else "")
    tracking = "" if args.watch else f"{queue}videoconvert ! taptr name=tracker {' '.join(args.properties)} ! "
    description = (f"rtspsrc location={url} latency={args.latency}{protocols} ! application/x-rtp,media=video ! "
                   f"decodebin ! identity name=decoded ! {tracking}fakesink name=sink sync=false")
    print(f"pipeline: {description}", flush=True)
    pipeline = Gst.parse_launch(description)
    tracker = pipeline.get_by_name("tracker") or pipeline.get_by_name("decoded")
    decoded = [0]
    arrivals = {}  # pts -> (index, wall time)
    inputs = [0]
    held, in_element, out_times = [], [], []

    def on_decoded(pad, info):
        decoded[0] += 1
        return Gst.PadProbeReturn.OK

    def on_in(pad, info):
        arrivals[info.get_buffer().pts] = (inputs[0], time.monotonic())
        inputs[0] += 1
        return Gst.PadProbeReturn.OK

    def on_out(pad, info):
        now = time.monotonic()
        index, arrived = arrivals.pop(info.get_buffer().pts, (None, None))
        if index is not None:
            held.append(inputs[0] - index - 1)
            in_element.append(now - arrived)
        out_times.append(now)
        return Gst.PadProbeReturn.OK

    if not args.watch:
        pipeline.get_by_name("decoded").get_static_pad("src").add_probe(Gst.PadProbeType.BUFFER, on_decoded)
    tracker.get_static_pad("sink").add_probe(Gst.PadProbeType.BUFFER, on_in)
    tracker.get_static_pad("src").add_probe(Gst.PadProbeType.BUFFER, on_out)
    pipeline.set_state(Gst.State.PLAYING)
    bus = pipeline.get_bus()
    started = time.monotonic()
    error = None
    reported = None
    while len(out_times) < args.frames:
        message = bus.timed_pop_filtered(100 * Gst.MSECOND, Gst.MessageType.ERROR | Gst.MessageType.EOS)
        if message is not None:
            if message.type == Gst.MessageType.ERROR:
                error = message.parse_error()[0].message
            break
        if time.monotonic() - started > 600:
            error = "not done in 600 s"
            break
    # The latency the pipeline would configure now, after the element's processing time has settled.
    query = Gst.Query.new_latency()
    if error is None and pipeline.get_by_name("sink").get_static_pad("sink").peer_query(query):
        reported = query.parse_latency()[1]
    latency_frames = None if args.watch else tracker.get_property("latency-frames")
    pipeline.set_state(Gst.State.NULL)
    if error:
        print(f"error: {error}")
    if len(out_times) <= args.skip + 1:
        sys.exit(f"rtsp-latency.py: only {len(out_times)} frames out of taptr")
    steady = out_times[args.skip:]
    fps = (len(steady) - 1) / (steady[-1] - steady[0])
    if args.watch:
        print(f"frames: {len(out_times)} decoded; frames/s: {fps:.2f} (frames {args.skip}-{len(out_times) - 1})")
        return
    ms = sorted(1000 * t for t in in_element[args.skip:])
    print(f"frames: {decoded[0]} decoded, {inputs[0]} into taptr ({decoded[0] - inputs[0]} dropped before it), "
          f"{len(out_times)} out")
    print(f"frames/s out of taptr: {fps:.2f} (frames {args.skip}-{len(out_times) - 1})")
    print(f"held by taptr, frames: max {max(held)}, median {statistics.median(held):g} "
          f"(latency-frames property: {latency_frames})")
    print(f"time in taptr, ms: median {statistics.median(ms):.0f}, 90th percentile {ms[int(0.9 * (len(ms) - 1))]:.0f}, "
          f"max {ms[-1]:.0f}")
    if reported is not None:
        print(f"pipeline latency reported at the end (rtspsrc + taptr, LATENCY query): {reported / 1e6:.0f} ms")


if __name__ == "__main__":
    main()
