#!/usr/bin/python3
"""The taptr element under a video editor: a GES timeline (ges-launch-1.0) of
two clips of vtest.avi with in-points, `taptr ! taptroverlay` as the effect
of each, rendered to a file. GES prerolls each clip and then seeks to its
in-point (a flush), so this is the element across flushing seeks as real
clients drive it.

Checks: the render succeeds; each clip's CSV has unique (segment, frame, id)
keys (GES prerolls frames 0..3 from the file's start, then seeks: two
segments); in the last segment pts_ns is the time in the source file (from
the in-point) and stream_time_ns the time in the clip (pts_ns - in-point);
every frame of the rendered file has exactly one CSV frame at its timestamp
(the clip's start on the timeline + stream_time_ns; the file keeps
milliseconds) with every point of the grid, and the CSVs have no other
frames in their last segments.

Usage: test-ges.py SCRATCH_DIR MODEL. Exits 77 (meson: SKIP) without
ges-launch-1.0 or the video, saying why."""

import csv
import shutil
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "common"))
from taptr_testing import Checks, arguments, fresh_dir, skip  # noqa: E402

VIDEO = Path("/usr/share/doc/opencv-doc/examples/data/vtest.avi")
GRID = 3
CLIPS = ((5.0, 1.0), (10.0, 1.0))  # (in-point, duration) in seconds


def rendered_timestamps(path):
    """The PTS of every frame of the rendered file, in ns."""
    import gi
    gi.require_version("Gst", "1.0")
    from gi.repository import Gst
    Gst.init(None)
    pipe = Gst.parse_launch(f"filesrc location={path} ! matroskademux ! fakesink name=sink signal-handoffs=true sync=false")
    stamps = []
    pipe.get_by_name("sink").connect("handoff", lambda sink, buf, pad: stamps.append(buf.pts))
    pipe.set_state(Gst.State.PLAYING)
    msg = pipe.get_bus().timed_pop_filtered(60 * Gst.SECOND, Gst.MessageType.EOS | Gst.MessageType.ERROR)
    pipe.set_state(Gst.State.NULL)
    if msg is None or msg.type != Gst.MessageType.EOS:
        raise SystemExit(f"FAIL: cannot read {path}: {msg.parse_error() if msg else 'timeout'}")
    return stamps


def main():
    scratch, model = arguments("SCRATCH_DIR", "MODEL")
    ges = shutil.which("ges-launch-1.0")
    if ges is None:
        skip("ges-launch-1.0 is not installed (Debian package ges1.0-tools)")
    if not VIDEO.is_file():
        skip(f"{VIDEO} is missing (Debian package opencv-doc)")
    fresh_dir(scratch)
    out = scratch / "edit.mkv"
    cmd = [ges, "-t", "video"]
    csvs = []
    for k, (inpoint, duration) in enumerate(CLIPS):
        tracks = scratch / f"clip{k}.csv"
        csvs.append(tracks)
        cmd += ["+clip", str(VIDEO), f"inpoint={inpoint}", f"duration={duration}",
                "+effect", f"taptr model={model} device=cpu threads=1 grid-size={GRID} "
                           f"tracks-location={tracks} ! taptroverlay"]
    cmd += ["-o", out.as_uri(), "-f", "video/x-matroska:image/jpeg"]
    print(" ".join(cmd), flush=True)
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    checks = Checks()
    if r.returncode != 0 or not out.is_file():
        print(r.stdout[-2000:], r.stderr[-2000:])
        raise SystemExit(f"FAIL: ges-launch-1.0 exited {r.returncode}")
    stamps = rendered_timestamps(out)
    print(f"rendered {len(stamps)} frames, {stamps[0]} .. {stamps[-1]} ns")
    if not stamps or stamps[-1] > sum(d for _, d in CLIPS) * 1e9:
        checks.fail(f"rendered timestamps up to {stamps[-1] if stamps else None} ns")

    # Each clip's CSV: unique keys; the frames of its last segment (after
    # GES's seek to the in-point) are the rendered ones at their timeline time.
    by_time = {}
    start = 0.0  # the clip's start on the timeline, s
    for k, tracks in enumerate(csvs):
        inpoint, duration = CLIPS[k]
        with open(tracks, newline="") as f:
            rows = list(csv.DictReader(f))
        header = open(tracks).readline().strip()
        if header != "frame,pts_ns,id,x,y,visible,visibility,segment,stream_time_ns":
            checks.fail(f"{tracks.name}: header {header}")
            continue
        keys = [(r["segment"], r["frame"], r["id"]) for r in rows]
        if len(set(keys)) != len(keys):
            checks.fail(f"{tracks.name}: {len(keys) - len(set(keys))} duplicate (segment, frame, id) keys")
        segments = sorted({int(r["segment"]) for r in rows})
        last = [r for r in rows if int(r["segment"]) == segments[-1]]
        print(f"{tracks.name}: {len(rows)} rows, segments {segments}, {len(last)} rows in the last")
        if len(segments) < 2:
            checks.fail(f"{tracks.name}: one segment only: GES did not flush?")
        frames = {}
        for r in last:
            if int(r["pts_ns"]) - round(inpoint * 1e9) != int(r["stream_time_ns"]):
                checks.fail(f"{tracks.name}: pts_ns {r['pts_ns']}, stream_time_ns {r['stream_time_ns']}, "
                            f"in-point {inpoint} s")
                break
        for r in last:
            # The timeline time, as the rendered file keeps it (milliseconds).
            t = round((start * 1e9 + int(r["stream_time_ns"])) / 1e6) * 1000000
            frames.setdefault(t, set()).add(int(r["id"]))
        for t, ids in frames.items():
            by_time.setdefault(t, []).append((k, ids))
        start += duration
    for t in stamps:
        got = by_time.get(round(t / 1e6) * 1000000, [])
        if len(got) != 1:
            checks.fail(f"rendered frame at {t} ns: {len(got)} CSV frames at that time")
        elif got[0][1] != set(range(GRID * GRID)):
            checks.fail(f"rendered frame at {t} ns: points {sorted(got[0][1])}")
    extra = sorted(set(by_time) - {round(t / 1e6) * 1000000 for t in stamps})
    if extra:
        checks.fail(f"CSV frames at {len(extra)} times not in the rendered file: {extra[:5]}")
    return checks.exit_status()


if __name__ == "__main__":
    sys.exit(main())
