#!/usr/bin/python3
"""Test tools/still-point-spread on tracks CSVs whose spread is known.

    test-still-point-spread.py SRCDIR TMPDIR

Three still points that jitter by 1 px (reference) or 0.1 px (other) about their query position
and one moving point; an occluded frame far away that must not count; then bad input.
Exits non-zero and lists the failures.
"""
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "common"))
from taptr_testing import Checks, arguments, run  # noqa: E402

CHECKS = Checks()
check = CHECKS.check


def write_csv(path, jitter, frames=10):
    with open(path, "w") as f:
        f.write("frame,pts_ns,id,x,y,visible,visibility\n")
        for t in range(frames):
            for i in range(4):
                x, y, visible = 20.0 + 10 * i, 30.0, 1
                if i < 3 and t > 0:
                    x += jitter if t % 2 else -jitter
                if i == 3:
                    x += 5.0 * t  # moves: not a still point
                if i == 0 and t == 5:
                    x, visible = 200.0, 0  # occluded, far off: left out
                f.write(f"{t},{t * 40000000},{i},{x:.3f},{y:.3f},{visible},{0.9 if visible else 0.1}\n")


def main():
    src, tmp = arguments("SRCDIR", "TMPDIR")
    os.makedirs(tmp, exist_ok=True)
    tool = os.path.join(src, "tools", "still-point-spread")
    ref, other = os.path.join(tmp, "ref.csv"), os.path.join(tmp, "other.csv")
    write_csv(ref, 1.0)
    write_csv(other, 0.1)
    p = run([tool, ref, other])
    check(p.returncode == 0, f"exit {p.returncode}: {p.stderr}")
    lines = p.stdout.splitlines()
    check(len(lines) == 3, f"output lines: {lines}")
    if len(lines) == 3:
        check(lines[0].startswith("3 of 4 points"), f"still points: {lines[0]}")
        check("median spread 1.00 px, 90th percentile 1.00 px" in lines[1], f"reference: {lines[1]}")
        check("median spread 0.10 px, 90th percentile 0.10 px" in lines[2] and "3 of 3 points" in lines[2],
              f"other: {lines[2]}")
    p = run([tool, "--max-p90", "0.5", ref])
    check(p.returncode == 0 and p.stdout.startswith("0 of 4 points"), f"--max-p90 0.5: {p.stdout} {p.stderr}")

    bad = os.path.join(tmp, "bad.csv")
    with open(bad, "w") as f:
        f.write("frame,pts_ns,id,x,y,visible,visibility\n0,0,0,1.0,oops,1,0.9\n")
    short = os.path.join(tmp, "short.csv")
    with open(short, "w") as f:
        f.write("frame,pts_ns,id,x,y,visible,visibility\n0,0,0,20.0,30.0,1,0.9\n")
    for args, want in (((os.path.join(tmp, "missing.csv"),), "No such file"),
                       ((bad,), "bad.csv:2: malformed row"),
                       ((ref, short), "other frames"),
                       (("--max-p90", "-1", ref), "positive number"),
                       (("--max-p90",), "needs a value")):
        p = run([tool, *args])
        check(p.returncode == 1 and want in p.stderr and len(p.stderr.strip().splitlines()) == 1,
              f"{args}: exit {p.returncode}, stderr {p.stderr!r}")
    return CHECKS.exit_status("ok: still-point-spread")


if __name__ == "__main__":
    sys.exit(main())
