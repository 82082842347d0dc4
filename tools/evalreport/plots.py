# SPDX-License-Identifier: LGPL-2.1-or-later
"""The plots of docs/benchmarks/: accuracy against speed, accuracy against length, a clip's tracks."""

import math

import numpy as np

from evalreport.runs import label
from evalreport.tensorfiles import read_safetensors


def colours_by_label(runs, plt):
    labels = []
    for r in runs:
        if label(r) not in labels:
            labels.append(label(r))
    cmap = plt.get_cmap("tab10" if len(labels) <= 10 else "tab20")
    return {lab: cmap(i % cmap.N) for i, lab in enumerate(labels)}


def plot_speed(runs, path, plt, threads):
    from matplotlib.ticker import FuncFormatter, LogLocator
    fig, ax = plt.subplots(figsize=(8.5, 5))
    colour = colours_by_label(runs, plt)
    markers = {"independent": "D", "independent-long": "^", "first": "o", "long": "s"}
    markers = {k: v for k, v in markers.items() if any(r["set"] == k for r in runs)}
    for r in runs:
        if r["kind"] == "reference" or not (math.isfinite(r["aj"]) and math.isfinite(r["points_per_s"])):
            continue  # the static reference has no meaningful speed
        ax.scatter(r["points_per_s"], r["aj"], marker=markers[r["set"]], s=60, color=colour[label(r)],
                   edgecolor="black", linewidth=0.5, zorder=3)
    ax.set_xscale("log")
    ax.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:,.0f}" if x >= 1 else f"{x:g}"))
    ax.xaxis.set_minor_formatter(FuncFormatter(lambda x, _: ""))
    ax.set_xlabel(f"points/s (points x frames / tracking time, {threads} thread{'s' if threads > 1 else ''})")
    ax.set_ylabel("AJ (%)")
    ax.set_title("Accuracy vs speed (256x256)")
    ax.grid(True, which="both", alpha=0.3)
    shown = {label(r) for r in runs if r["kind"] != "reference"}
    handles = [ax.scatter([], [], marker="o", color=c, edgecolor="black", linewidth=0.5, label=lab)
               for lab, c in colour.items() if lab in shown]
    handles += [ax.scatter([], [], marker=m, color="white", edgecolor="black", label=f"{s} set")
                for s, m in markers.items()]
    ax.legend(handles=handles, loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_length(runs, ks, results, path, plt):
    fig, ax = plt.subplots(figsize=(8.5, 5))
    colour = colours_by_label(runs, plt)
    for r in runs:
        if r["set"] != "long":
            continue
        ys = [results[r["id"]][k] for k in ks]
        style = "--" if r["mode"] == "baseline" else ("-" if r["mode"] == "final" else ":")
        ax.plot(ks, ys, style, marker="o", color=colour[label(r)], label=label(r))
    ax.set_xlabel("frames evaluated (first K of each clip)")
    ax.set_ylabel("AJ (%)")
    ax.set_xticks(ks)
    ax.set_title("Accuracy vs video length (long set)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_strip(clip_path, pred_path, path, plt, title):
    c, _ = read_safetensors(clip_path, ["video", "queries", "gt.tracks", "gt.occluded"])
    p, _ = read_safetensors(pred_path, ["tracks", "occluded"])
    video = c["video"]
    T, H, W = video.shape[:3]
    q = c["queries"]
    qt = np.rint(q[:, 0]).astype(np.int64)
    colours = plt.get_cmap("rainbow")(np.clip(q[:, 2] / max(H - 1, 1), 0, 1))
    n_frames = min(5, T)
    frames = sorted(set(int(round(x)) for x in np.linspace(0, T - 1, n_frames)))
    from matplotlib import patheffects
    outline = [patheffects.withStroke(linewidth=2.2, foreground="black")]
    fig, axes = plt.subplots(1, len(frames), figsize=(3.2 * len(frames), 3.5))
    axes = np.atleast_1d(axes)
    for ax, t in zip(axes, frames):
        ax.imshow(video[t], interpolation="nearest")
        live = qt <= t
        gv = live & (c["gt.occluded"][:, t] == 0)
        gt = ax.scatter(c["gt.tracks"][gv, t, 0], c["gt.tracks"][gv, t, 1], marker="x", s=22,
                        c=colours[gv], linewidths=1.0, zorder=3)
        gt.set_path_effects(outline)
        vis = live & (p["occluded"][:, t] == 0)
        occ = live & (p["occluded"][:, t] != 0)
        ax.scatter(p["tracks"][vis, t, 0], p["tracks"][vis, t, 1], marker="o", s=18, c=colours[vis],
                   edgecolors="black", linewidths=0.4, zorder=4)
        hollow = ax.scatter(p["tracks"][occ, t, 0], p["tracks"][occ, t, 1], marker="o", s=20,
                            facecolors="none", edgecolors=colours[occ], linewidths=1.2, zorder=4)
        hollow.set_path_effects(outline)
        ax.set_xlim(-0.5, W - 0.5)
        ax.set_ylim(H - 0.5, -0.5)
        ax.set_title(f"frame {t}", fontsize=9)
        ax.axis("off")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return frames
