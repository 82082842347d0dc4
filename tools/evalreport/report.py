# SPDX-License-Identifier: LGPL-2.1-or-later
"""The whole run in order: sets, tracker runs, scores, benchmarks, plots, the page, results.json."""

import datetime
import json
import os
import shlex
import sys
import time
from pathlib import Path

from evalreport.common import (BENCH_POINTS, FIRST_SEED, INDEPENDENT, LONG_SEED, PROG, SET_NAMES, TOOLS, Failure,
                               display_path)
from evalreport.machine import cpu_model, nproc, repo_revision
from evalreport.options import parse_args
from evalreport.page import write_doc
from evalreport.plots import plot_length, plot_speed, plot_strip
from evalreport.progress import Progress
from evalreport.runs import bench, execute_runs, label, plan_runs
from evalreport.scoring import evaluate, group_study, length_study
from evalreport.sets import ensure_independent_set, ensure_set, independent_photos


def main(argv, description):
    """Writes the page, its plots and results.json; description heads --help."""
    t_start = time.perf_counter()
    a = parse_args(argv, description)
    tools = {}
    for t in TOOLS:
        p = a.build / "tools" / t
        if not (p.is_file() and os.access(p, os.X_OK)):
            raise Failure(f"tool not found: {p} (build the project, or pass --build DIR)")
        tools[t] = p.resolve()
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as e:
        raise Failure(f"matplotlib is needed ({e})")

    meta = {
        "command": "tools/evaluation-report" + ("" if not argv else " " + shlex.join(argv)),
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "nproc": nproc(),
        "cpu": cpu_model(),
        "load": " ".join(f"{x:.2f}" for x in os.getloadavg()),
        "revision": repo_revision(),
    }
    a.work.mkdir(parents=True, exist_ok=True)
    png_dir = a.out_doc.parent / a.out_doc.stem

    set_list = list(a.set_list)
    skipped = None
    if any(x in INDEPENDENT for x in set_list):
        photos, why = independent_photos(a)
        if photos is None:
            if a.sets_given:
                raise Failure(f"the independent sets need their photographs: {why}")
            skipped = why
            set_list = [x for x in set_list if x not in INDEPENDENT]
            sys.stderr.write(f"{PROG}: skipping the independent sets ({why})\n")
    meta["skipped"] = skipped
    runs = plan_runs(a.models, a.gap_list, a.threads, set_list)
    nclips = {"first": a.first_clips, "long": a.long_clips, "independent": a.independent_clips,
              "independent-long": a.independent_long_clips}
    nframes = {"first": a.first_frames, "long": a.long_frames, "independent": a.independent_frames,
               "independent-long": a.independent_long_frames}
    jobs = [(r["family"], nframes[r["set"]]) for r in runs for _ in range(nclips[r["set"]])]
    progress = Progress(jobs)

    sets = {}
    for name in SET_NAMES:
        if name not in set_list:
            continue
        if name in INDEPENDENT:
            d, params = ensure_independent_set(a.work, name, nclips[name], nframes[name], photos,
                                               bool(a.independent_photo), progress.note)
        else:
            seed = FIRST_SEED if name == "first" else LONG_SEED
            d, params, _ = ensure_set(tools, a.work, name, nclips[name], nframes[name], seed, progress.note)
        sets[name] = (d, params)

    execute_runs(tools, a.work, runs, sets, progress)
    progress.finish()

    for r in runs:
        res = evaluate(tools, sets[r["set"]][0], r["pred_dir"], a.work / "runs" / r["set"] / f"{r['id']}.json",
                       f"taptr-eval ({r['set']}: {label(r)})")
        r.update(aj=res["aj"], davg=res["davg"], oa=res["oa"], ages=res["ages"], clip_aj=res["clip_aj"],
                 metrics=res["all"]["mean"])

    for name in sets:
        if name in INDEPENDENT:
            group_study(tools, a.work, runs, name, *sets[name], progress.note)
    ks, length = length_study(tools, a.work, runs, *sets["long"], progress.note) if "long" in sets else ([], {})

    benches = {}
    for name, path in a.models:
        progress.note(f"taptr-bench {name}: {a.bench_frames} frames, {BENCH_POINTS} points, "
                      f"--threads {a.bench_threads}")
        benches[name] = bench(tools, path, a.bench_frames, a.bench_threads, name)

    png_dir.mkdir(parents=True, exist_ok=True)
    plot_speed(runs, png_dir / "accuracy-vs-speed.png", plt, a.threads)
    if ks:
        plot_length(runs, ks, length, png_dir / "accuracy-vs-length.png", plt)
    strip_model = next((n for n, _ in a.models if n == "default"), a.models[0][0])
    strip_set = next(x for x in ("independent", "first", "independent-long", "long") if x in sets)
    strip_run = next(r for r in runs if r["set"] == strip_set and r["method"] == strip_model and r["mode"] == "final")
    clip_name = "clip-0000.safetensors"
    frames = plot_strip(sets[strip_set][0] / clip_name, strip_run["pred_dir"] / clip_name,
                        png_dir / "tracks-strip.png", plt, f"{strip_model}, final mode, {strip_set} set {clip_name[:-12]}")
    strip = {"clip": f"`{clip_name[:-12]}`", "frames": frames, "model": strip_model, "set": strip_set}

    meta["total_s"] = time.perf_counter() - t_start
    write_doc(a, a.out_doc, png_dir, runs, a.models, sets, benches, ks, length, a.gap_list, strip, meta)

    summary = {"meta": meta, "sets": {k: v[1] for k, v in sets.items()}, "benches": benches,
               "lengths": ks, "length_aj": length,
               "runs": [{k: (str(v) if isinstance(v, Path) else v) for k, v in r.items() if k != "argv"}
                        for r in runs]}
    (a.work / "results.json").write_text(json.dumps(summary, indent=1, default=str) + "\n")
    progress.note(f"wrote {display_path(a.out_doc)}, {display_path(png_dir)}/*.png, "
                  f"{display_path(a.work / 'results.json')}")
    return 0
