#!/usr/bin/python3
"""Test tools/vtest-truth: the still-point figures on tracks whose errors are known, the virtual
camera's truth against a rendered dot, and bad input.

    test-vtest-truth.py SRCDIR TMPDIR

No video is needed (the camera is checked on a synthetic frame). Exits non-zero and lists the
failures.
"""
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent / "common"))
import taptr_safetensors  # noqa: E402
from taptr_testing import Checks, arguments, load_tool, run  # noqa: E402

CHECKS = Checks()
check = CHECKS.check


def main():
    src, tmp = arguments("SRCDIR", "TMPDIR")
    os.makedirs(tmp, exist_ok=True)
    tool = os.path.join(src, "tools", "vtest-truth")
    vt = load_tool(src, "vtest-truth")

    # 10 still points, 21 frames, queried at 0. Point 0 is dragged 30 px while walked over
    # (frames 5-9 hidden in truth, then visible and still 30 px off); the others are exact but
    # for point 1, 3 px off at frames 1-10 (within 4, not 2).
    N, T = 10, 21
    q = np.stack([np.zeros(N), 10.0 + 20 * np.arange(N), np.full(N, 50.0)], 1)
    gt = np.repeat(q[:, None, 1:], T, 1)
    gt_occ = np.zeros((N, T), bool)
    gt_occ[0, 5:10] = True
    pred = gt.copy()
    pred[0, 5:, 0] += 30
    pred[1, 1:11, 0] += 3
    pred_occ = gt_occ.copy()
    pred_occ[0, 5:10] = False  # the model does not see the occlusion
    s = vt.still_scores(q, gt, gt_occ, pred, pred_occ)
    visible = N * (T - 1) - 5
    check(s["points"] == 10 and s["points_walked_over"] == 1, f"counts: {s}")
    check(abs(s["within_2px"] - (visible - 11 - 10) / visible) < 1e-9, f"within 2 px: {s['within_2px']}")
    check(abs(s["within_4px"] - (visible - 11) / visible) < 1e-9, f"within 4 px: {s['within_4px']}")
    # Worst decile of 10 points: point 0 alone, 4 of its 15 visible frames within 2 px.
    check(abs(s["worst_decile_within_2px"] - 4 / 15) < 1e-9, f"worst decile: {s['worst_decile_within_2px']}")
    check(abs(s["walked_over_within_2px"] - 4 / 15) < 1e-9, f"walked over: {s['walked_over_within_2px']}")
    check(s["dragged_over_16px"] == 1, f"dragged: {s['dragged_over_16px']}")
    check(abs(s["oa"] - (N * (T - 1) - 5) / (N * (T - 1))) < 1e-9, f"OA: {s['oa']}")
    check(abs(s["oa_always_visible"] - s["oa"]) < 1e-9, "OA of always-visible")

    # The virtual camera: a dot drawn in the frame lands at the truth in the view.
    rng = np.random.default_rng(7)
    H, W = 576, 768
    maps = vt.camera_maps(rng, 40, W, H)
    p = np.array([400.0, 300.0])
    for t in (0, 13, 39):
        a, inv = maps[t]
        corners = a @ np.array([[0, vt.VIEW_W - 1, 0, vt.VIEW_W - 1], [0, 0, vt.VIEW_H - 1, vt.VIEW_H - 1], [1, 1, 1, 1]])
        check(corners[0].min() >= -1e-6 and corners[0].max() <= W - 1 + 1e-6 and corners[1].min() >= -1e-6
              and corners[1].max() <= H - 1 + 1e-6, f"frame {t}: the view leaves the frame")
        frame = np.zeros((H, W, 1), np.float32)
        yy, xx = np.mgrid[0:H, 0:W]
        frame[..., 0] = np.exp(-((xx - p[0]) ** 2 + (yy - p[1]) ** 2) / (2 * 3.0 ** 2))
        u, v = np.meshgrid(np.arange(vt.VIEW_W, dtype=np.float64), np.arange(vt.VIEW_H, dtype=np.float64))
        x = a[0, 0] * u + a[0, 1] * v + a[0, 2]
        y = a[1, 0] * u + a[1, 1] * v + a[1, 2]
        view = vt.sample(frame, x, y)[..., 0]
        w = view / view.sum()
        centroid = np.array([(w * u).sum(), (w * v).sum()])
        truth = inv @ np.array([p[0], p[1], 1.0])
        check(np.hypot(*(centroid - truth)) < 0.2, f"frame {t}: dot at {centroid}, truth {truth}")

    # Late queries. emerging_frames: the first frame after 0 visible after a hidden one.
    occ = np.array([[0, 1, 1, 0, 0, 1, 0], [1, 1, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0, 0], [0, 1, 1, 1, 1, 1, 1]], bool)
    check(list(vt.emerging_frames(occ, 6)) == [3, 2, -1, -1], f"emerging frames: {vt.emerging_frames(occ, 6)}")
    # The still clip's late points: a box over some grid points at frames 3-6; the points under it
    # are queried at frame 7 (emerging), those never covered or uncovered too late are left out.
    Tl, Hl, Wl = 24, 64, 96
    masks = np.zeros((Tl, Hl, Wl), bool)
    masks[3:7, 0:40, 0:40] = True     # grid points (16, 16), (32, 16), (16, 32), (32, 32): emerge at 7
    masks[0:20, 40:56, 60:90] = True  # (64, 48), (80, 48): emerge at 20, fewer than 8 frames before the end
    ql, tl, ol, gl = vt.still_late_clip(np.zeros((Tl, Hl, Wl, 3), np.uint8), masks, 16)
    got = sorted((int(f), int(x), int(y)) for f, x, y in ql)
    check(got == [(7, 16, 16), (7, 16, 32), (7, 32, 16), (7, 32, 32)], f"still late queries: {got}")
    check((gl == 1).all() and np.allclose(tl, ql[:, None, 1:]) and ol[:, 3:7].all() and not ol[:, 7:].any(),
          "still late points: group, truth or occlusion")
    # The camera clips' late points enter the view: outside it a frame before the query, inside at it.
    maps = vt.camera_maps(np.random.default_rng(11), 60, W, H)
    qc, tcam, ocam, gc = vt.camera_late(maps, np.zeros((60, H, W), bool), 24)
    check(len(qc) > 0 and (gc == 2).all(), f"camera late points: {len(qc)}, groups {set(gc.tolist())}")
    f = qc[:, 0].astype(int)
    idx = np.arange(len(qc))
    inside = lambda p: (p[:, 0] >= 0) & (p[:, 1] >= 0) & (p[:, 0] <= vt.VIEW_W - 1) & (p[:, 1] <= vt.VIEW_H - 1)
    check(inside(tcam[idx, f]).all() and not inside(tcam[idx, f - 1]).any() and not ocam[idx, f].any(),
          "camera late points are not queried where they come into the view")
    check(np.allclose(qc[:, 1:], tcam[idx, f]) and (f >= 1).all() and (f <= 60 - 9).all(), "camera late queries")
    # A late clip holds the frame-0 points first (group 0), then the late ones.
    vt.write_late(os.path.join(tmp, "late.safetensors"), np.zeros((Tl, Hl, Wl, 3), np.uint8),
                  (q, np.repeat(gt[:, :1], Tl, 1), np.zeros((N, Tl), bool)),
                  (ql, tl, ol, gl), {"vtest.kind": "still-late"})
    late_clip = taptr_safetensors.read(os.path.join(tmp, "late.safetensors"))[0]
    check(list(late_clip["gt.query_group"]) == [0] * N + [1] * len(ql) and len(late_clip["queries"]) == N + len(ql),
          "late clip layout")
    # score --later: the late points alone (a frame-0 point dragged off does not count there).
    lp = np.array(late_clip["gt.tracks"], np.float32)
    lp[0, 5:, 0] += 30
    late_pred = os.path.join(tmp, "late-pred.safetensors")
    taptr_safetensors.write(late_pred, {"tracks": lp, "occluded": np.array(late_clip["gt.occluded"], np.uint8)})
    r = run([tool, "score", "--clip", os.path.join(tmp, "late.safetensors"), "--pred", late_pred, "--later"])
    check(r.returncode == 0 and "points 4 " in r.stdout and "dragged > 16 px: 0" in r.stdout, f"--later: {r.stdout} {r.stderr}")
    r = run([tool, "score", "--clip", os.path.join(tmp, "late.safetensors"), "--pred", late_pred])
    check(r.returncode == 0 and "dragged > 16 px: 1" in r.stdout, f"all points: {r.stdout} {r.stderr}")

    # Bad input: a prediction of another shape; a missing file.
    clip = os.path.join(tmp, "clip.safetensors")
    vt.write_clip(clip, np.zeros((T, 64, 256, 3), np.uint8), q, gt, gt_occ, {"vtest.kind": "still"})
    small = os.path.join(tmp, "pred.safetensors")
    taptr_safetensors.write(small, {"tracks": pred[:5].astype(np.float32), "occluded": pred_occ[:5].astype(np.uint8)})
    r = run([tool, "score", "--clip", clip, "--pred", small])
    check(r.returncode == 1 and "do not match" in r.stderr, f"shape mismatch: {r.returncode} {r.stderr}")
    full = os.path.join(tmp, "pred-full.safetensors")
    taptr_safetensors.write(full, {"tracks": pred.astype(np.float32), "occluded": pred_occ.astype(np.uint8)})
    r = run([tool, "score", "--clip", clip, "--pred", full, "--json", os.path.join(tmp, "s.json")])
    check(r.returncode == 0 and "dragged > 16 px: 1" in r.stdout, f"score: {r.returncode} {r.stdout} {r.stderr}")
    r = run([tool, "score", "--clip", clip, "--pred", full, "--later"])
    check(r.returncode == 1 and "gt.query_group" in r.stderr and "Traceback" not in r.stderr, f"--later on a clip without groups: {r.stderr}")
    r = run([tool, "score", "--clip", os.path.join(tmp, "none.safetensors"), "--pred", full])
    check(r.returncode == 1 and "none.safetensors" in r.stderr and "Traceback" not in r.stderr, f"missing: {r.stderr}")
    r = run([tool, "make", "--out", tmp, "--video", os.path.join(tmp, "none.avi")])
    check(r.returncode == 1 and "no such file" in r.stderr, f"missing video: {r.stderr}")

    return CHECKS.exit_status(passed=None)


if __name__ == "__main__":
    sys.exit(main())
