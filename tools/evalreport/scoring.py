# SPDX-License-Identifier: LGPL-2.1-or-later
"""Scoring with taptr-eval: whole sets, clip by clip, subsets of the points, the first K frames."""

import json
import math
import shutil
import statistics

import numpy as np

from evalreport.common import AGE_EDGES, EDGE_BINS, GROUPS, LENGTHS, num, run_tool
from evalreport.runs import label
from evalreport.tensorfiles import read_safetensors, write_safetensors


def evaluate(tools, gt_dir, pred_dir, json_path, what):
    run_tool([tools["taptr-eval"], "--gt", gt_dir, "--pred", pred_dir, "--json", json_path,
              "--by-frames-from-query", ",".join(map(str, AGE_EDGES))], what)
    with open(json_path) as f:
        data = json.load(f)
    m = data["mean"]
    ages = [{"first": g["first"], "last": g["last"], "clips": g["num_clips"],
             "aj": num(g["mean"].get("average_jaccard")), "davg": num(g["mean"].get("average_pts_within_thresh"))}
            for g in data.get("by_frames_from_query", [])]
    clip_aj = {name: num(c.get("average_jaccard")) for name, c in data.get("clips", {}).items()}
    return {"aj": num(m.get("average_jaccard")), "davg": num(m.get("average_pts_within_thresh")),
            "oa": num(m.get("occlusion_accuracy")), "ages": ages, "clip_aj": clip_aj, "all": data}


def paired_difference(a, b):
    """Mean and standard error of a[c] - b[c] over the clips c scored in both, and how many of
    them a wins. Clips of one set differ far more from each other than two trackers do on one
    clip, so a difference of the means only means something next to its spread."""
    d = [a[c] - b[c] for c in sorted(a) if c in b and math.isfinite(a[c]) and math.isfinite(b[c])]
    if not d:
        return None
    se = statistics.stdev(d) / math.sqrt(len(d)) if len(d) > 1 else float("nan")
    return {"mean": statistics.fmean(d), "se": se, "wins": sum(x > 0 for x in d), "clips": len(d)}


def subset_files(src, dst, keep, names):
    t, _ = read_safetensors(src, names)
    write_safetensors(dst, {k: v[keep] for k, v in t.items()})


def group_study(tools, work, runs, set_name, set_dir, params, note):
    """Scores every run of an independent set on subsets of its points: by query group (frame 0,
    later, emerging, entering) and by the query's distance to an edge. A subset's number is the
    mean over the clips that have such points. Sets r['groups'] and r['edges']."""
    base = work / "groups" / set_name
    if base.exists():
        shutil.rmtree(base)
    subsets = [("group", g, lambda t, codes=codes: np.isin(t["gt.query_group"], codes)) for g, codes in GROUPS]
    subsets += [("edge", f"{lo:g}-{hi:g}" if math.isfinite(hi) else f"{lo:g}+",
                 lambda t, lo=lo, hi=hi: (t["gt.query_edge_distance"] >= lo) & (t["gt.query_edge_distance"] < hi))
                for lo, hi in EDGE_BINS]
    keeps = {}
    counts = {}
    gt_names = ["queries", "gt.tracks", "gt.occluded"]
    for kind, g, pick in subsets:
        gdir = base / f"{kind}-{g}" / "gt"
        gdir.mkdir(parents=True)
        n = 0
        for i in range(params["clips"]):
            name = f"clip-{i:04d}.safetensors"
            t, _ = read_safetensors(set_dir / name, gt_names + ["gt.query_group", "gt.query_edge_distance"])
            keep = pick(t)
            if keep.any():
                subset_files(set_dir / name, gdir / name, keep, gt_names)
                keeps[(kind, g, name)] = keep
                n += int(keep.sum())
        counts[(kind, g)] = n
    set_runs = [r for r in runs if r["set"] == set_name]
    for n_run, run in enumerate(set_runs):
        note(f"groups ({set_name}): {label(run)} ({n_run + 1}/{len(set_runs)})")
        run["groups"], run["edges"] = {}, {}
        for kind, g, _ in subsets:
            d = base / f"{kind}-{g}"
            pred = d / run["id"]
            pred.mkdir()
            clips = 0
            for (k2, g2, name), keep in keeps.items():
                if (k2, g2) == (kind, g):
                    subset_files(run["pred_dir"] / name, pred / name, keep, ["tracks", "occluded"])
                    clips += 1
            if not clips:
                res = {"aj": float("nan"), "davg": float("nan"), "oa": float("nan"), "ages": []}
            else:
                res = evaluate(tools, d / "gt", pred, d / f"{run['id']}.json",
                               f"taptr-eval ({set_name}, {kind} {g}: {label(run)})")
            entry = {"aj": res["aj"], "davg": res["davg"], "oa": res["oa"], "ages": res["ages"],
                     "clips": clips, "points": counts[(kind, g)]}
            (run["groups"] if kind == "group" else run["edges"])[g] = entry


def truncate_gt(src, dst, K):
    t, _ = read_safetensors(src, ["queries", "gt.tracks", "gt.occluded"])
    keep = np.rint(t["queries"][:, 0]).astype(np.int64) < K
    if not keep.any():
        return None
    write_safetensors(dst, {"queries": t["queries"][keep], "gt.tracks": t["gt.tracks"][keep, :K],
                            "gt.occluded": t["gt.occluded"][keep, :K]})
    return keep


def truncate_pred(src, dst, K, keep):
    t, _ = read_safetensors(src, ["tracks", "occluded"])
    write_safetensors(dst, {"tracks": t["tracks"][keep, :K], "occluded": t["occluded"][keep, :K]})


def length_study(tools, work, runs, set_dir, params, note):
    T = params["frames"]
    ks = [k for k in LENGTHS if k < T] + [T]
    base = work / "length"
    if base.exists():
        shutil.rmtree(base)
    keeps = {}
    for K in ks:
        gt = base / f"K{K}" / "gt"
        gt.mkdir(parents=True)
        for i in range(params["clips"]):
            name = f"clip-{i:04d}.safetensors"
            keep = truncate_gt(set_dir / name, gt / name, K)
            if keep is not None:
                keeps[(K, name)] = keep
    results = {}
    long_runs = [r for r in runs if r["set"] == "long"]
    for n, run in enumerate(long_runs):
        note(f"length: {run['method']} {run['mode']} ({n + 1}/{len(long_runs)})")
        res = {}
        for K in ks:
            pred = base / f"K{K}" / run["id"]
            pred.mkdir(parents=True)
            for (k, name), keep in keeps.items():
                if k == K:
                    truncate_pred(run["pred_dir"] / name, pred / name, K, keep)
            res[K] = evaluate(tools, base / f"K{K}" / "gt", pred, base / f"K{K}" / f"{run['id']}.json",
                              f"taptr-eval ({run['method']} {run['mode']}, first {K} frames)")["aj"]
        results[run["id"]] = res
    return ks, results
