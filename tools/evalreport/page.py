# SPDX-License-Identifier: LGPL-2.1-or-later
"""The markdown page: its tables, its sections and the summary sentences drawn from the numbers."""

import math
import os
from pathlib import Path

from evalreport.common import (AGE_EDGES, BENCH_POINTS, BENCH_SIZE, FPS_TARGET, GROUPS, INDEPENDENT, POINTS,
                               REFERENCES, SET_NAMES, TRAINING_SETS, display_path, fmt, fmt_duration, fmt_rate,
                               sha256_prefix, signed)
from evalreport.runs import label
from evalreport.scoring import paired_difference
from evalreport.sets import independent_command


def table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(x) for x in row) + " |" for row in rows]
    return "\n".join(out)


def best(items, key):
    items = [x for x in items if math.isfinite(key(x))]
    return max(items, key=key) if items else None


def paired_rows(runs):
    """(model run, baseline run, paired difference) for every set, model (final and refined runs) and
    non-reference baseline."""
    out = []
    for set_name in SET_NAMES:
        bs = [r for r in runs if r["set"] == set_name and r["kind"] == "baseline" and r["method"] not in REFERENCES]
        for r in runs:
            if r["set"] != set_name or r["kind"] != "model" or r["mode"] not in ("final", "refined"):
                continue
            for b in bs:
                p = paired_difference(r.get("clip_aj", {}), b.get("clip_aj", {}))
                if p:
                    out.append((r, b, p))
    return out


def reading(runs, models, benches, ks, length, gaps):
    """Sentences derived from the numbers only."""
    out = []
    for set_name in SET_NAMES:
        rs = [r for r in runs if r["set"] == set_name]
        top = best(rs, lambda r: r["aj"])
        top_b = best([r for r in rs if r["kind"] == "baseline"], lambda r: r["aj"])
        top_m = best([r for r in rs if r["kind"] == "model"], lambda r: r["aj"])
        if top is None:
            continue
        s = f"On the {set_name} set the highest AJ is {fmt(top['aj'])} ({label(top)})"
        if top_m is not None and top_b is not None:
            d = top_m["aj"] - top_b["aj"]
            s += (f"; the best model run ({label(top_m)}) is {fmt(abs(d))} AJ points "
                  f"{'above' if d >= 0 else 'below'} the best baseline ({label(top_b)}, {fmt(top_b['aj'])})")
        out.append(s + ".")
    for r, b, p in paired_rows(runs):
        if not math.isfinite(p["se"]):
            continue
        clear = abs(p["mean"]) > 2 * p["se"]
        out.append(f"On the {r['set']} set {r['method']} is {fmt(abs(p['mean']))} ± {fmt(p['se'])} AJ "
                   f"{'above' if p['mean'] >= 0 else 'below'} {b['method']} clip by clip, ahead on {p['wins']} of "
                   f"{p['clips']} clips ({'more' if clear else 'less'} than two standard errors).")
    for name, _ in models:
        fin = next((r for r in runs if r["set"] == "first" and r["method"] == name and r["mode"] == "final"), None)
        low = next((r for r in runs if r["set"] == "first" and r["method"] == name and r["mode"] == "low-latency"), None)
        if fin and low and math.isfinite(fin["aj"]) and math.isfinite(low["aj"]):
            d = low["aj"] - fin["aj"]
            out.append(f"For {name}, low-latency mode gives AJ {fmt(low['aj'])} against {fmt(fin['aj'])} in final "
                       f"mode ({signed(d)}).")
        lfin = next((r for r in runs if r["set"] == "long" and r["method"] == name and r["mode"] == "final"), None)
        lives = [r for r in runs if r["set"] == "long" and r["method"] == name and r["mode"].startswith("live")]
        lives = [r for r in lives if math.isfinite(r["aj"])]
        if lfin and lives and math.isfinite(lfin["aj"]):
            lo = min(lives, key=lambda r: r["aj"])
            hi = max(lives, key=lambda r: r["aj"])
            if lo is hi:
                out.append(f"In live mode on the long set {name} scores AJ {fmt(lo['aj'])} ({lo['mode']}), "
                           f"against {fmt(lfin['aj'])} with the clip length known.")
            else:
                out.append(f"In live mode on the long set {name} scores AJ {fmt(lo['aj'])} ({lo['mode']}) to "
                           f"{fmt(hi['aj'])} ({hi['mode']}), against {fmt(lfin['aj'])} with the clip length known.")
    fastest = best([r for r in runs if r["set"] == "first"], lambda r: r["points_per_s"])
    if fastest:
        out.append(f"The fastest run on the first set is {label(fastest)} at {fmt_rate(fastest['points_per_s'])} "
                   f"points/s ({fmt_rate(fastest['fps'])} frames/s with {POINTS} points).")
    for name, _ in models:
        b = benches.get(name)
        if b:
            verdict = "meets" if b["fps"] >= FPS_TARGET else "does not meet"
            out.append(f"taptr-bench streams {name} at {fmt(b['fps'], 2)} frames/s ({BENCH_POINTS} points, "
                       f"{BENCH_SIZE}x{BENCH_SIZE}), which {verdict} the {FPS_TARGET:g} frames/s target on this machine.")
    if len(ks) >= 2:
        drops = []
        for r in runs:
            if r["set"] != "long":
                continue
            a, z = length[r["id"]][ks[0]], length[r["id"]][ks[-1]]
            if math.isfinite(a) and math.isfinite(z):
                drops.append((a - z, r, a, z))
        if drops:
            def change(x):
                return f"{signed(-x[0])}, {fmt(x[2])} → {fmt(x[3])}"
            worst = max(drops, key=lambda x: x[0])
            least = min(drops, key=lambda x: x[0])
            if worst is least:
                out.append(f"From the first {ks[0]} to all {ks[-1]} frames of the long set, AJ of "
                           f"{label(worst[1])} changes by {change(worst)}.")
            else:
                out.append(f"From the first {ks[0]} to all {ks[-1]} frames of the long set, the change in AJ "
                           f"ranges from {change(worst)} ({label(worst[1])}) to {change(least)} "
                           f"({label(least[1])}).")
    return " ".join(out)


def group_cell(g):
    return f"{fmt(g['aj'])} / {fmt(g['davg'])} / {fmt(g['oa'])}" if g else "—"


def headline(runs, sets, meta):
    L = ["## Headline: the independent 48-frame set", ""]
    rs = [r for r in runs if r["set"] == "independent"]
    if not rs:
        L += ["Not run" + (f": {meta['skipped']}." if meta.get("skipped") else " (not among `--sets`)."), ""]
        return L
    p = sets["independent"][1]
    L.append(f"{p['clips']} clips of {p['frames']} frames, {p['size']}x{p['size']}, {p['points']} points each; "
             "TAP-Vid 'first' mode (each point queried at its first visible frame), ×100, mean over the clips. "
             "Cells: AJ / δ_avg / OA. A group's figure is the mean over the clips that have points of it.")
    L.append("")
    hdr = ["method", "mode", "all"] + [g for g, _ in GROUPS]
    rows = [[r["method"], r["mode"], f"**{fmt(r['aj'])}** / {fmt(r['davg'])} / {fmt(r['oa'])}"]
            + [group_cell(r.get("groups", {}).get(g)) for g, _ in GROUPS] for r in rs]
    L.append(table(hdr, rows))
    L.append("")
    g0 = rs[0].get("groups", {})
    if g0:
        L.append("Points: " + ", ".join(f"{g} {g0[g]['points']}" for g, _ in GROUPS) + f" (of {p['clips'] * p['points']}).")
        L.append("")
    return L


def group_sections(runs, sets):
    L = []
    for set_name in (x for x in SET_NAMES if x in INDEPENDENT and x in sets):
        rs = [r for r in runs if r["set"] == set_name and r.get("groups")]
        if not rs:
            continue
        p = sets[set_name][1]
        L += [f"## Query groups: {set_name} set", ""]
        L.append(f"AJ / δ_avg / OA by query group ({p['clips']} clips of {p['frames']} frames): points queried at "
                 "frame 0; later (first visible after frame 0), split into emerging (inside the frame but covered "
                 "by a nearer layer just before) and entering (outside the frame just before).")
        L.append("")
        L.append(table(["method", "mode", "all"] + [g for g, _ in GROUPS],
                       [[r["method"], r["mode"], f"{fmt(r['aj'])} / {fmt(r['davg'])} / {fmt(r['oa'])}"]
                        + [group_cell(r["groups"].get(g)) for g, _ in GROUPS] for r in rs]))
        L.append("")
        e0 = rs[0]["edges"]
        L.append("By the distance of the query to the nearest layer edge or the frame border at the query frame "
                 "(`gt.query_edge_distance`, pixels; points: " + ", ".join(f"{k} px {v['points']}" for k, v in e0.items())
                 + "):")
        L.append("")
        L.append(table(["method", "mode"] + [f"{k} px" for k in e0],
                       [[r["method"], r["mode"]] + [group_cell(r["edges"].get(k)) for k in e0] for r in rs]))
        L.append("")
        ages = [r for r in rs if r["groups"].get("later", {}).get("ages")]
        if ages:
            def age_name(g):
                return f"{g['first']}" if g["last"] == g["first"] else (
                    f"{g['first']}+" if g["last"] is None else f"{g['first']}–{g['last']}")
            cols = [age_name(g) for g in ages[0]["groups"]["frame 0"]["ages"]]
            L.append("AJ by frames from the query (`taptr-eval --by-frames-from-query "
                     f"{','.join(map(str, AGE_EDGES))}`), points queried at frame 0 / later:")
            L.append("")
            rows = []
            for r in ages:
                a0 = {age_name(g): g for g in r["groups"]["frame 0"]["ages"]}
                a1 = {age_name(g): g for g in r["groups"]["later"]["ages"]}
                rows.append([r["method"], r["mode"]] + [
                    f"{fmt(a0[c]['aj']) if c in a0 else '—'} / {fmt(a1[c]['aj']) if c in a1 else '—'}" for c in cols])
            L.append(table(["method", "mode"] + cols, rows))
            L.append("")
    return L


def write_doc(a, doc_path, png_dir, runs, models, sets, benches, ks, length, gaps, strip, meta):
    rel = os.path.relpath(png_dir, doc_path.parent)
    L = []
    L.append("# Benchmarks")
    L.append("")
    L.append("Accuracy and speed of the TAPTR models and of the classical baselines on the **independent "
             "evaluation sets** (real photographs under camera and object motion, rendered by "
             "`tools/make-independent-set`, which shares no code or photograph with training; see "
             "[evaluation.md](evaluation.md#the-independent-set)) and on the training generator's two "
             "synthetic sets (`taptr-synth`, the generator the model is trained on: **not evidence of "
             "transfer**). Everything on this page — tables, plots and the summary — is written by "
             "`tools/evaluation-report`; rerun it instead of editing the page.")
    L.append("")
    L += headline(runs, sets, meta)
    L.append("## How it was made")
    L.append("")
    L.append("```")
    L.append(meta["command"])
    L.append("```")
    L.append("")
    L.append(f"- Date: {meta['date']}")
    L.append(f"- Machine: {meta['nproc']} CPUs (`nproc`), {meta['cpu']}; load average {meta['load']} at the start")
    if meta["revision"]:
        L.append(f"- Source: commit {meta['revision']}")
    L.append(f"- Tools: `{display_path(a.build)}/tools/` (taptr-synth, taptr-track, taptr-baseline, taptr-eval, taptr-bench)")
    for name, path in models:
        L.append(f"- Model `{name}`: `{display_path(path)}` (sha256 {sha256_prefix(path)}…)")
    L.append(f"- Threads: `--threads {a.threads}` for every tracker run; taptr-bench `--threads {a.bench_threads}`")
    L.append(f"- Total time: {fmt_duration(meta['total_s'])}")
    L.append("")
    L.append("Accuracy is the TAP-Vid 'first' mode of `taptr-eval` (the frames after each query frame), ×100, "
             "mean over the clips of a set. Speed: every clip is tracked by its own process and timed; the "
             "time is the tracking wall time that taptr-track / taptr-baseline print (loading the model and "
             "the clip excluded; the process's whole wall time where a tool printed none, marked †); "
             "frames/s = frames / median time over the clips, points/s = points × frames / median time. "
             "Runs are sequential, on a machine that may be shared, so speeds are indicative.")
    L.append("")
    L.append("## Sets")
    L.append("")
    srows = []
    for n in SET_NAMES:
        if n not in sets:
            continue
        p = sets[n][1]
        if n in INDEPENDENT:
            srows.append([n, "independent (real photographs)", p["clips"], p["frames"], f"{p['size']}x{p['size']}",
                          p["points"], p["seed"], independent_command(p)])
        else:
            srows.append([n, "training generator's set (not evidence of transfer)", p["clips"], p["frames"],
                          f"{p['size']}x{p['size']}", p["points"], p["seed"],
                          f"`taptr-synth --out DIR --clips {p['clips']} --seed {p['seed']} --frames {p['frames']} "
                          f"--size {p['size']} --points {p['points']}`"])
    L.append(table(["set", "source", "clips", "frames", "size", "points per clip", "seed", "command"], srows))
    L.append("")
    if meta.get("skipped"):
        L.append(f"The independent sets were skipped: {meta['skipped']}.")
        L.append("")
    L.append("The independent sets: a photograph as background under a smooth homography, 1–4 cut-outs of "
             "other photographs under smooth affine motion, motion blur, lighting drift, sensor noise and "
             "JPEG; queries at each track's first visible frame, about half of them after frame 0 "
             "(emerging from behind an object or entering the frame). Photographs from the Debian packages of "
             "`tools/evaluation-photo-packages.txt`, which training does not read.")
    L.append("")
    L.append("The training generator's sets: procedural textures only (no texture bank), the generator's other defaults (2–6 objects, "
             "25 % of the points queried after the first frame, photometric effects on); see "
             "[synthetic-data.md](synthetic-data.md). The first set holds short clips for the mode "
             "comparison; the long set is for live tracking and for accuracy against video length.")
    L.append("")
    L.append("## Accuracy and speed")
    L.append("")
    for title, names in (("Independent sets", [x for x in SET_NAMES if x in INDEPENDENT]),
                         ("Training generator's sets (not evidence of transfer)", list(TRAINING_SETS))):
        rows = []
        for r in runs:
            if r["set"] not in names:
                continue
            mark = "" if r["timing"] == "tracking" else " †"
            rows.append([r["set"], r["method"], r["mode"], fmt(r["aj"]), fmt(r["davg"]), fmt(r["oa"]),
                         fmt_rate(r["fps"]) + mark, fmt_rate(r["points_per_s"]) + mark])
        if not rows:
            continue
        L.append(f"### {title}")
        L.append("")
        L.append(table(["set", "method", "mode", "AJ", "δ_avg", "OA", "frames/s", "points/s"], rows))
        L.append("")
    L.append("`lk` and `dis` are `taptr-baseline --method lk|dis` (OpenCV pyramidal Lucas-Kanade, DIS "
             "optical flow); `static` (`--method static`) keeps every point at its query position, "
             "visible: the score of a tracker that does not track. Modes of `taptr-track`: `final` (`--no-refine`: "
             "the model alone, the official result), `low-latency` "
             "(`--mode low-latency --no-refine`), `refined` (final mode with the sub-pixel refinement of "
             "[online-tracker.md](online-tracker.md#sub-pixel-refinement), its support points, late-query motion and visibility check, additions to "
             "TAPTR that are the default of `taptr-track` and of the `taptr` element), "
             "`live, gap G` (`--live --content-gap G --no-refine`: the clip treated as a stream of unknown length).")
    ov = [(label(r), r["overhead_s"]) for r in runs if r["set"] == "first" and math.isfinite(r["overhead_s"])]
    if ov:
        L.append("")
        L.append("Start-up cost per process, not counted above (median process wall time minus the "
                 "tracking time, first set): " + ", ".join(f"{n} {fmt(s, 2)} s" for n, s in ov) + ".")
    L.append("")
    L.append("### Against the baselines, clip by clip")
    L.append("")
    L.append("AJ of each model's final-mode and refined run minus the baseline's, clip by clip: the mean difference, its "
             "standard error (s.e., standard deviation of the differences / √clips) and the clips on which "
             "the model is ahead. A mean within about two standard errors of 0 is not a clear lead either way.")
    L.append("")
    prow = []
    for r, b, p in paired_rows(runs):
        spread = f" ± {fmt(p['se'])}" if math.isfinite(p["se"]) else " (one clip)"
        prow.append([r["set"], r["method"], r["mode"], b["method"], signed(p["mean"]) + spread,
                     f"{p['wins']} of {p['clips']}"])
    L.append(table(["set", "model", "mode", "baseline", "AJ difference ± s.e.", "clips ahead"], prow))
    L.append("")
    L.append("### Streaming speed (taptr-bench)")
    L.append("")
    brows = []
    for name, _ in models:
        b = benches[name]
        brows.append([name, f"`taptr-bench --model FILE --size {BENCH_SIZE} --points {BENCH_POINTS} --frames "
                      f"{a.bench_frames} --stream --threads {a.bench_threads}`", f"`{b['line']}`",
                      "yes" if b["fps"] >= FPS_TARGET else "no"])
    L.append(table(["model", "command", "last line", f"≥ {FPS_TARGET:g} fps"], brows))
    L.append("")
    L += group_sections(runs, sets)
    if "long" in sets:
        L.append("## Live mode: content-padding gap")
        L.append("")
        L.append("Long set, final mode, `--live --content-gap G` against the same model with the clip length known.")
        L.append("")
        grows = []
        for name, _ in models:
            for r in runs:
                if r["set"] == "long" and r["method"] == name and r["kind"] == "model" and (
                        r["mode"] == "final" or r["mode"].startswith("live")):
                    g = "—" if r["mode"] == "final" else r["mode"].split("gap ")[1]
                    grows.append([name, "no" if r["mode"] == "final" else "yes", g, fmt(r["aj"]), fmt(r["davg"]),
                                  fmt(r["oa"]), fmt_rate(r["fps"]) + ("" if r["timing"] == "tracking" else " †")])
        L.append(table(["model", "live", "gap", "AJ", "δ_avg", "OA", "frames/s"], grows))
        L.append("")
        L.append("## Accuracy vs video length")
        L.append("")
        L.append("AJ on the long set over the first K frames of each clip (the same predictions, truncated; "
                 "points queried at or after frame K are left out).")
        L.append("")
        lrows = [[r["method"], r["mode"]] + [fmt(length[r["id"]][k]) for k in ks] for r in runs if r["set"] == "long"]
        L.append(table(["method", "mode"] + [f"K={k}" for k in ks], lrows))
        L.append("")
    L.append("## Accuracy by frames from the query")
    L.append("")
    L.append("First set, AJ / δ_avg of the entries |t − q| frames after their query frame "
             f"(`taptr-eval --by-frames-from-query {','.join(map(str, AGE_EDGES))}`): how accuracy decays "
             "as a track ages, and how much is lost already one frame after the query. Each range is "
             "the mean over the clips that reach it.")
    L.append("")
    frs = [r for r in runs if r["set"] == "first" and r.get("ages")]
    if frs:
        def age_name(g):
            return f"{g['first']}" if g["last"] == g["first"] else (
                f"{g['first']}+" if g["last"] is None else f"{g['first']}–{g['last']}")
        arows = [[r["method"], r["mode"]] + [f"{fmt(g['aj'])} / {fmt(g['davg'])}" for g in r["ages"]] for r in frs]
        L.append(table(["method", "mode"] + [age_name(g) for g in frs[0]["ages"]], arows))
        L.append("")
    L.append("## Plots")
    L.append("")
    L.append(f"![AJ against points/s]({rel}/accuracy-vs-speed.png)")
    L.append("")
    L.append("AJ against points/s (log scale); diamonds: independent set, triangles: independent long set, "
             "circles: first set, squares: long set (the last two: the training generator's).")
    L.append("")
    if ks:
        L.append(f"![AJ against the number of frames]({rel}/accuracy-vs-length.png)")
        L.append("")
        L.append("AJ over the first K frames of the long set.")
        L.append("")
    L.append(f"![Tracks on a clip]({rel}/tracks-strip.png)")
    L.append("")
    L.append(f"{strip['clip']} of the {strip['set']} set, frames {', '.join(map(str, strip['frames']))}, tracked by "
             f"`{strip['model']}` in final mode: filled circles are points predicted visible, hollow ones "
             "predicted occluded, crosses the ground truth where the point is visible; the colour of a "
             "point follows its query's y (matplotlib's `rainbow`: violet at the top of the frame, red at "
             "the bottom). Points appear from their query frame on.")
    L.append("")
    L.append("## Reading the numbers")
    L.append("")
    L.append(reading(runs, models, benches, ks, length, gaps))
    L.append("")
    tmp = Path(str(doc_path) + ".tmp")
    tmp.write_text("\n".join(L))
    os.replace(tmp, doc_path)
