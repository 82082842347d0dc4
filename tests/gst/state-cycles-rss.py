#!/usr/bin/python3
"""Cycles a taptr pipeline NULL -> PLAYING (preroll) -> NULL and prints the
process's resident memory along the way: it stays flat when nothing leaks per
start/stop.

  GST_PLUGIN_PATH=build/gst-taptr LD_LIBRARY_PATH=build/gst-taptr/meta \\
    tests/gst/state-cycles-rss.py tests/data/official-v1/tiny-r18.weights.safetensors [CYCLES]
"""
import sys

import gi

gi.require_version("Gst", "1.0")
from gi.repository import Gst  # noqa: E402


def rss_mb():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) // 1024
    return -1


def main():
    model = sys.argv[1]
    cycles = int(sys.argv[2]) if len(sys.argv) > 2 else 120
    Gst.init(None)
    p = Gst.parse_launch(
        "videotestsrc pattern=ball num-buffers=12 ! video/x-raw,format=I420,width=64,height=64,framerate=30/1 ! "
        "taptr name=t device=cpu input-size=64 threads=1 points=20,20 ! fakesink sync=false")
    p.get_by_name("t").set_property("model", model)
    report = {1, 10, 20} | set(range(40, cycles + 1, 20)) | {cycles}
    for i in range(1, cycles + 1):
        p.set_state(Gst.State.PLAYING)
        if p.get_state(60 * Gst.SECOND)[0] != Gst.StateChangeReturn.SUCCESS:
            print(f"cycle {i}: no preroll", file=sys.stderr)
            return 1
        p.set_state(Gst.State.NULL)
        if i in report:
            print(f"{i} cycles, RSS {rss_mb()} MB", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
