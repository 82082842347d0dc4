#!/usr/bin/python3
"""Test tools/tapvid-to-clips on small pickles in the published TAP-Vid layouts.

    test-tapvid-to-clips.py SRCDIR TMPDIR TAPTR_EVAL

Writes a DAVIS-style dict pickle, an RGB-Stacking-style list pickle and a Kinetics-style shard
(frames as JPEG bytes), converts them, reads the clips back and checks the shapes, the resized
frames, the query sampling of both modes and both coordinate conventions; then checks that
taptr-eval scores a perfect prediction made from each clip's own ground truth at 100, and that bad
inputs are refused with one line and nothing written.  Exits non-zero and lists the failures.
"""

import io
import os
import pickle
import sys
from pathlib import Path

import numpy as np
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent / "common"))
from taptr_safetensors import read as read_safetensors, write as write_safetensors  # noqa: E402
from taptr_testing import Checks, arguments, fresh_dir, run  # noqa: E402

CHECKS = Checks()
check = CHECKS.check


# One video's ground truth, designed for the query sampling checks (T = 12):
#   track 0 visible everywhere, at (0, 0) in frame 0 and (1, 1) in frame 1 (normalised);
#   track 1 occluded in frames 0..6; track 2 never visible (dropped);
#   track 3 visible in frames 0..2 only; track 4 visible in frames 5 and 10 only.
T = 12


def ground_truth(rng):
    points = rng.uniform(0.05, 0.95, size=(5, T, 2)).astype(np.float32)
    points[0, 0] = (0.0, 0.0)
    points[0, 1] = (1.0, 1.0)
    occ = np.zeros((5, T), dtype=bool)
    occ[1, :7] = True
    occ[2, :] = True
    occ[3, 3:] = True
    occ[4, :] = True
    occ[4, [5, 10]] = False
    return points, occ


FIRST = [(0, 0), (7, 1), (0, 3), (5, 4)]  # (query frame, track)
STRIDED = [(0, 0), (0, 3), (5, 0), (5, 4), (10, 0), (10, 1), (10, 4)]


def video(rng, h, w):
    return rng.integers(0, 256, size=(T, h, w, 3), dtype=np.uint8)


def lanczos(frames, h, w):
    return np.stack([np.asarray(Image.fromarray(f).resize((w, h), Image.LANCZOS)) for f in frames])


def jpeg(frame):
    b = io.BytesIO()
    Image.fromarray(frame).save(b, format="JPEG", quality=90)
    return b.getvalue()


def make_inputs(d, rng):
    """The three layouts; returns name -> (source frames as decoded, normalised points, occluded)."""
    src = {}
    davis = {}
    for name, (h, w) in (("bear", (48, 64)), ("dog jump/1", (40, 40))):
        points, occ = ground_truth(rng)
        frames = video(rng, h, w)
        davis[name] = {"video": frames, "points": points, "occluded": occ}
        src[name.replace(" ", "_").replace("/", "_")] = (frames, points, occ)
    with open(os.path.join(d, "tapvid_davis.pkl"), "wb") as f:
        pickle.dump(davis, f)

    points, occ = ground_truth(rng)
    frames = video(rng, 256, 256)
    with open(os.path.join(d, "tapvid_rgb_stacking.pkl"), "wb") as f:
        pickle.dump([{"video": frames, "points": points, "occluded": occ}], f)
    src["tapvid_rgb_stacking-0000"] = (frames, points, occ)

    # Kinetics, as generate_tapvid.py writes it: np.array of JPEG bytes, float64 points.
    kin_dir = os.path.join(d, "kinetics")
    os.makedirs(kin_dir)
    shard = []
    for i in range(2):
        points, occ = ground_truth(rng)
        frames = video(rng, 36, 52)
        encoded = np.array([jpeg(f) for f in frames])
        shard.append({"video": encoded, "points": points.astype(np.float64), "occluded": occ})
        decoded = np.stack([np.asarray(Image.open(io.BytesIO(bytes(b))).convert("RGB")) for b in encoded])
        src[f"0000_of_0010-{i:04d}"] = (decoded, points.astype(np.float64), occ)
    with open(os.path.join(kin_dir, "0000_of_0010.pkl"), "wb") as f:
        pickle.dump(shard, f)
    return src


def check_clip(path, name, source, mode, coords, size):
    t, meta = read_safetensors(path)
    frames, points, occ = source
    h, w = size if size else frames.shape[1:3]
    expected = FIRST if mode == "first" else STRIDED
    n = len(expected)
    check(set(t) == {"video", "queries", "gt.tracks", "gt.occluded", "gt.track_index"}, f"{name}: tensors {sorted(t)}")
    check(t["video"].dtype == np.uint8 and t["video"].shape == (T, h, w, 3), f"{name}: video {t['video'].shape}")
    want_video = frames if (h, w) == frames.shape[1:3] else lanczos(frames, h, w)
    check(np.array_equal(t["video"], want_video), f"{name}: frames differ from a Lanczos resize of the source")
    check(t["queries"].dtype == np.float32 and t["queries"].shape == (n, 3), f"{name}: queries {t['queries'].shape}")
    check(t["gt.tracks"].dtype == np.float32 and t["gt.tracks"].shape == (n, T, 2), f"{name}: gt.tracks shape")
    check(t["gt.occluded"].dtype == np.uint8 and t["gt.occluded"].shape == (n, T), f"{name}: gt.occluded shape")
    tracks_idx = [e[1] for e in expected]
    check(list(t["gt.track_index"]) == tracks_idx, f"{name}: {mode} track_index {list(t['gt.track_index'])}")
    check(list(t["queries"][:, 0]) == [float(e[0]) for e in expected], f"{name}: {mode} query frames {t['queries'][:, 0]}")

    scale = np.array([w - 1, h - 1]) if coords == "taptr" else np.array([w, h])
    shift = 0.0 if coords == "taptr" else -0.5
    want_tracks = (points[tracks_idx].astype(np.float64) * scale + shift).astype(np.float32)
    check(np.allclose(t["gt.tracks"], want_tracks, atol=1e-4), f"{name}: {coords} coordinates")
    check(np.array_equal(t["gt.occluded"], occ[tracks_idx].astype(np.uint8)), f"{name}: occluded flags")
    # The query is the ground truth at the query frame, moved inside the frame where needed.
    for row, (qt, k) in enumerate(expected):
        want = np.clip(t["gt.tracks"][row, qt], 0, [w - 1, h - 1])
        check(np.array_equal(t["queries"][row, 1:], want), f"{name}: query {row} at {t['queries'][row, 1:]}, want {want}")
        check(t["gt.occluded"][row, qt] == 0, f"{name}: query {row} is on an occluded frame")
    check(meta.get("tapvid.query_mode") == mode and meta.get("tapvid.coords") == coords, f"{name}: metadata {meta}")
    return t


def perfect_predictions(clips_dir, pred_dir):
    os.makedirs(pred_dir, exist_ok=True)
    for n in os.listdir(clips_dir):
        t, _ = read_safetensors(os.path.join(clips_dir, n))
        write_safetensors(os.path.join(pred_dir, n), {"tracks": t["gt.tracks"], "occluded": t["gt.occluded"]})


def expect_failure(tool, args, needle, out_dir, what):
    r = run([tool] + args)
    lines = r.stderr.splitlines()
    check(r.returncode == 1, f"{what}: exit status {r.returncode}")
    check(len(lines) == 1 and lines[0].startswith("tapvid-to-clips: error: ") and needle in lines[0],
          f"{what}: stderr {r.stderr!r} (want one line with {needle!r})")
    check(r.stdout == "", f"{what}: stdout {r.stdout!r}")
    check(not os.path.exists(out_dir), f"{what}: {out_dir} was created")
    leftovers = [n for n in os.listdir(os.path.dirname(out_dir)) if n.startswith(".tapvid-to-clips-")]
    check(not leftovers, f"{what}: temporary files left: {leftovers}")


def main():
    src_dir, tmp, taptr_eval = arguments("SRCDIR", "TMPDIR", "TAPTR_EVAL")
    tool = os.path.join(src_dir, "tools", "tapvid-to-clips")
    fresh_dir(tmp)
    rng = np.random.default_rng(3)
    inputs = os.path.join(tmp, "in")
    os.makedirs(inputs)
    src = make_inputs(inputs, rng)
    pkls = [os.path.join(inputs, "tapvid_davis.pkl"), os.path.join(inputs, "tapvid_rgb_stacking.pkl"),
            os.path.join(inputs, "kinetics")]

    for mode, coords, size_arg, size in (("first", "taptr", "256", (256, 256)), ("strided", "tapnet", "256", (256, 256)),
                                         ("first", "taptr", "native", None)):
        out = os.path.join(tmp, f"clips-{mode}-{coords}-{size_arg}")
        r = run([tool, "--input"] + pkls + ["--out", out, "--query-mode", mode, "--coords", coords, "--size", size_arg])
        if not check(r.returncode == 0, f"{mode}/{coords}: tapvid-to-clips failed: {r.stderr}"):
            continue
        check(len(r.stderr.splitlines()) == 1 and "5 clips" in r.stderr, f"{mode}/{coords}: summary {r.stderr!r}")
        names = sorted(n[:-len(".safetensors")] for n in os.listdir(out))
        check(names == sorted(src), f"{mode}/{coords}: clips {names}, want {sorted(src)}")
        for name in names:
            check_clip(os.path.join(out, name + ".safetensors"), name, src[name], mode, coords, size)
        if mode == "strided":
            # tapnet coordinates: the edge point (0, 0) lies at (-0.5, -0.5), and its query at (0, 0).
            t, _ = read_safetensors(os.path.join(out, "bear.safetensors"))
            check(np.array_equal(t["gt.tracks"][0, 0], [-0.5, -0.5]) and np.array_equal(t["gt.tracks"][0, 1], [255.5, 255.5]),
                  f"tapnet coords of the edge points: {t['gt.tracks'][0, :2]}")
            check(np.array_equal(t["queries"][0], [0, 0, 0]), f"clamped query {t['queries'][0]}")
        else:
            t, _ = read_safetensors(os.path.join(out, "bear.safetensors"))
            far = 255 if size else 63
            check(np.array_equal(t["gt.tracks"][0, 0], [0, 0]) and t["gt.tracks"][0, 1, 0] == far,
                  f"taptr coords of the edge points: {t['gt.tracks'][0, :2]}")

        # taptr-eval accepts the clips and scores a perfect prediction at 100.
        preds = out + "-pred"
        perfect_predictions(out, preds)
        e = run([taptr_eval, "--gt", out, "--pred", preds, "--mode", mode])
        last = e.stdout.strip().splitlines()[-1] if e.stdout.strip() else ""
        check(e.returncode == 0 and last == "AJ=100.0 DAVG=100.0 OA=100.0",
              f"{mode}/{coords}: taptr-eval: {e.returncode} {e.stdout!r} {e.stderr!r}")

    # --limit, and a video with no visible point (skipped with a warning).
    points, occ = ground_truth(rng)
    empty = {"none": {"video": video(rng, 20, 20), "points": np.zeros((2, T, 2), np.float32),
                      "occluded": np.ones((2, T), bool)},
             "some": {"video": video(rng, 20, 20), "points": points, "occluded": occ}}
    with open(os.path.join(inputs, "empty.pkl"), "wb") as f:
        pickle.dump(empty, f)
    out = os.path.join(tmp, "clips-empty")
    r = run([tool, "--input", os.path.join(inputs, "empty.pkl"), "--out", out])
    check(r.returncode == 0 and "warning: none: no point is ever visible" in r.stderr, f"empty video: {r.stderr!r}")
    check(os.listdir(out) == ["some.safetensors"] if os.path.isdir(out) else False, "empty video: output files")
    out = os.path.join(tmp, "clips-limit")
    r = run([tool, "--input"] + pkls + ["--out", out, "--limit", "2"])
    check(r.returncode == 0 and sorted(os.listdir(out)) == ["bear.safetensors", "dog_jump_1.safetensors"],
          f"--limit 2: {r.stderr!r}")

    # Bad inputs: one line, exit 1, no output directory, no temporary files.
    bad = os.path.join(tmp, "bad")
    os.makedirs(bad)
    out = os.path.join(bad, "out")
    expect_failure(tool, ["--input", os.path.join(bad, "missing.pkl"), "--out", out], "missing.pkl", out, "missing pickle")
    with open(os.path.join(bad, "garbage.pkl"), "wb") as f:
        f.write(b"this is not a pickle")
    expect_failure(tool, ["--input", os.path.join(bad, "garbage.pkl"), "--out", out], "not a readable pickle", out, "garbage")
    points, occ = ground_truth(rng)
    layouts = {
        "short-points": ({"v": {"video": video(rng, 20, 20), "points": points[:, :-1], "occluded": occ[:, :-1]}}, "'points' must be"),
        "no-occluded": ({"v": {"video": video(rng, 20, 20), "points": points}}, "'occluded' is missing"),
        "float-video": ({"v": {"video": video(rng, 20, 20).astype(np.float32), "points": points, "occluded": occ}}, "'video' must be"),
        "bad-jpeg": ([{"video": np.array([b"\xff\xd8 not a jpeg"] * T), "points": points, "occluded": occ}], "frame 0"),
        "not-a-dataset": (np.zeros(3), "expected a dict of videos"),
    }
    for name, (data, needle) in layouts.items():
        p = os.path.join(bad, name + ".pkl")
        with open(p, "wb") as f:
            pickle.dump(data, f)
        # The good DAVIS pickle first: its clips must not be left behind either.
        expect_failure(tool, ["--input", pkls[0], p, "--out", out], needle, out, name)
    expect_failure(tool, ["--input", pkls[0], "--out", out, "--query-mode", "every"], "--query-mode", out, "bad mode")
    expect_failure(tool, ["--input", pkls[0], "--out", out, "--size", "big"], "--size", out, "bad size")
    expect_failure(tool, ["--input", pkls[0], pkls[0], "--out", out], "a second video is named bear", out, "duplicate")

    return CHECKS.exit_status("all tapvid-to-clips checks passed")


if __name__ == "__main__":
    sys.exit(main())
