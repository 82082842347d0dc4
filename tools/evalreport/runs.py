# SPDX-License-Identifier: LGPL-2.1-or-later
"""Planning, running and timing the tracker and baseline runs (taptr-track, taptr-baseline, taptr-bench)."""

import math
import re
import statistics

from evalreport.common import (BASELINES, BENCH_POINTS, BENCH_SIZE, INDEPENDENT, REFERENCES, SET_NAMES, Failure,
                               clean_dir, display_path, run_tool)


_TIME_RE = re.compile(r"(\d+(?:\.\d+)?) s[ ,]")
_PFS_RE = re.compile(r"\((\d+(?:\.\d+)?) point-frames/s\)")


def reported_seconds(stderr, point_frames):
    """The tracking time a tool prints in its summary line (taptr-track's point-frames/s carries
    more digits than its seconds); NaN when there is none."""
    lines = [x for x in stderr.strip().splitlines() if x.strip()]
    if not lines:
        return float("nan")
    m = _PFS_RE.search(lines[-1])
    if m and float(m.group(1)) > 0:
        return point_frames / float(m.group(1))
    m = _TIME_RE.search(lines[-1])
    return float(m.group(1)) if m else float("nan")


def plan_runs(models, gaps, threads, set_names=SET_NAMES):
    """Every run: dict(id, set, method, mode, family, argv(clip, out) -> list)."""
    runs = []

    def model_run(set_name, name, path, mode, extra):
        def argv(tools, clip, out, extra=extra, path=path):
            return [tools["taptr-track"], "--model", path, "--clip", clip, "--out", out,
                    "--threads", threads] + extra
        rid = f"{name}-" + re.sub(r"[^A-Za-z0-9]+", "-", mode).strip("-")
        runs.append(dict(id=rid, set=set_name, method=name, mode=mode, family="model:" + name,
                         kind="model", argv=argv))

    def baseline_run(set_name, method):
        def argv(tools, clip, out, method=method):
            return [tools["taptr-baseline"], "--method", method, "--clip", clip, "--out", out,
                    "--threads", threads]
        runs.append(dict(id=method, set=set_name, method=method, mode="baseline",
                         family="baseline:" + method,
                         kind="reference" if method in REFERENCES else "baseline", argv=argv))

    for set_name in (x for x in SET_NAMES if x in set_names and x in INDEPENDENT):
        for name, path in models:
            model_run(set_name, name, path, "final", ["--mode", "final", "--no-refine"])
            model_run(set_name, name, path, "refined", ["--mode", "final", "--refine"])
        for b in BASELINES:
            baseline_run(set_name, b)
    if "first" in set_names:
        for name, path in models:
            model_run("first", name, path, "final", ["--mode", "final", "--no-refine"])
            model_run("first", name, path, "low-latency", ["--mode", "low-latency", "--no-refine"])
            model_run("first", name, path, "refined", ["--mode", "final", "--refine"])
        for b in BASELINES:
            baseline_run("first", b)
    if "long" in set_names:
        for name, path in models:
            model_run("long", name, path, "final", ["--mode", "final", "--no-refine"])
            model_run("long", name, path, "refined", ["--mode", "final", "--refine"])
            for g in gaps:
                model_run("long", name, path, f"live, gap {g}",
                          ["--mode", "final", "--live", "--content-gap", g, "--no-refine"])
        for b in BASELINES:
            baseline_run("long", b)
    return runs


def execute_runs(tools, work, runs, sets, progress):
    for run in runs:
        set_dir, params = sets[run["set"]]
        out_dir = work / "runs" / run["set"] / run["id"]
        clean_dir(out_dir)
        walls, tool_times = [], []
        for i in range(params["clips"]):
            clip = set_dir / f"clip-{i:04d}.safetensors"
            progress.show(f"{run['set']}: {run['method']} {run['mode']}, clip {i + 1}/{params['clips']}")
            p, wall = run_tool(run["argv"](tools, clip, out_dir / clip.name),
                               f"{run['method']} {run['mode']} on {display_path(clip)}")
            walls.append(wall)
            tool_times.append(reported_seconds(p.stderr, params["points"] * params["frames"]))
            progress.record(run["family"], params["frames"], wall)
        T, N = params["frames"], params["points"]
        timed = all(math.isfinite(t) and t > 0 for t in tool_times)
        med = statistics.median(tool_times if timed else walls)
        run["pred_dir"] = out_dir
        run["wall_s"] = walls
        run["tool_s"] = tool_times
        run["timing"] = "tracking" if timed else "process"
        run["median_s"] = med
        run["fps"] = T / med
        run["points_per_s"] = N * T / med
        run["process_fps"] = T / statistics.median(walls)
        finite = [w - t for w, t in zip(walls, tool_times) if math.isfinite(t)]
        run["overhead_s"] = statistics.median(finite) if finite else float("nan")
        progress.show(f"{run['set']}: {run['method']} {run['mode']} done", force=True)


_BENCH_RE = re.compile(r"fps=(\S+)\s+points_per_s=(\S+)\s+peak_rss_mb=(\S+)")


def bench(tools, path, frames, threads, name):
    p, wall = run_tool([tools["taptr-bench"], "--model", path, "--size", BENCH_SIZE, "--points",
                        BENCH_POINTS, "--frames", frames, "--stream", "--threads", threads],
                       f"taptr-bench ({name})")
    lines = [x for x in p.stdout.strip().splitlines() if x.strip()]
    m = _BENCH_RE.search(lines[-1]) if lines else None
    if not m:
        raise Failure(f"taptr-bench ({name}): no fps= line in its output")
    return {"line": lines[-1].strip(), "fps": float(m.group(1)), "points_per_s": float(m.group(2)),
            "peak_rss_mb": float(m.group(3)), "wall_s": wall}


def label(run):
    return run["method"] if run["mode"] == "baseline" else f"{run['method']} {run['mode']}"
