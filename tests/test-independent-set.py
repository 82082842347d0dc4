#!/usr/bin/python3
"""Test tools/make-independent-set on generated photographs (no wallpaper package needed): the
ground truth must be exact.

    test-independent-set.py SRCDIR BUILDDIR TMPDIR

- At visible track positions the rendered frame (--clean: no blur, noise, lighting or JPEG) has
  the colour of the layer's photograph at the point's source coordinate (both bilinear, sampled
  by this test's own code); the same truth moved by half a pixel must fail that check.
- Occlusion flags match the coverage of the nearer layers as rendered (combined alpha > 0.5)
  and the frame bounds.
- Each query is at its track's first visible frame, at the track's position; the groups are
  right (frame 0 / emerging / entering); a good share of the queries is after frame 0.
- Rendering is deterministic; the command line writes clips that taptr-eval (and taptr-track)
  accept; it refuses opencv-doc's and the training packages' images.
- Non-rigid cut-outs (the set 'second'): the same exact-truth checks, and their points are not on
  one affine map per frame (rigid ones are).
- The content check (--check-disjoint) catches a copy under another name and a smaller
  re-encoding, and passes unrelated pictures.

Exits non-zero and lists the failures.
"""

import shutil
import sys
from pathlib import Path

import numpy as np
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent / "common"))
import taptr_safetensors  # noqa: E402
from taptr_photos import smooth_noise_photos  # noqa: E402
from taptr_testing import Checks, arguments, fresh_dir, load_tool, run  # noqa: E402

CHECKS = Checks()
check = CHECKS.check
T, S, N = 14, 96, 64


def sample(img, x, y):
    """Bilinear, pixel centres at integers (this test's own)."""
    h, w = img.shape[:2]
    img = img.astype(np.float64)
    x0 = np.clip(np.floor(x).astype(int), 0, w - 2)
    y0 = np.clip(np.floor(y).astype(int), 0, h - 2)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    return ((img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx) * (1 - fy)
            + (img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx) * fy)


def colour_errors(clip, layers, alphas, shift=0.0):
    """|rendered frame - photograph| at visible track positions whose four neighbouring pixels are
    fully the point's own layer (no blending with another layer)."""
    errs = []
    video, tracks, occ = clip["video"], clip["gt.tracks"].astype(np.float64), clip["gt.occluded"]
    layer_of, src = clip["gt.layer"], clip["gt.source_xy"].astype(np.float64)
    for i in range(len(layer_of)):
        L = int(layer_of[i])
        want = sample(layers[L].photo, src[i, 0], src[i, 1])
        for t in range(video.shape[0]):
            if occ[i, t]:
                continue
            x, y = tracks[i, t, 0] + shift, tracks[i, t, 1]
            x0, y0 = int(np.floor(x)), int(np.floor(y))
            if x0 < 0 or y0 < 0 or x0 + 1 >= S or y0 + 1 >= S:
                continue
            a = alphas[t][:, y0:y0 + 2, x0:x0 + 2]
            if not (np.all(a[L] == 1) and np.all(a[L + 1:] == 0)):
                continue
            errs.append(np.abs(sample(video[t], x, y) - want).mean())
    return np.array(errs)


def affine_residual(clip):
    """Largest RMS distance, over objects and frames, of an object's visible and hidden points from
    the best affine map of their source coordinates: ~0 for rigid cut-outs."""
    worst = 0.0
    tracks, layer_of, src = clip["gt.tracks"].astype(np.float64), clip["gt.layer"], clip["gt.source_xy"]
    for L in np.unique(layer_of):
        idx = np.nonzero(layer_of == L)[0]
        if L == 0 or len(idx) < 6:
            continue
        A = np.concatenate([src[idx].astype(np.float64), np.ones((len(idx), 1))], 1)
        for t in range(tracks.shape[1]):
            coef, *_ = np.linalg.lstsq(A, tracks[idx, t], rcond=None)
            worst = max(worst, float(np.sqrt(((A @ coef - tracks[idx, t]) ** 2).sum(1).mean())))
    return worst


def test_truth(tool, photos, non_rigid=False):
    cache = tool.PhotoCache([str(p) for p in photos])
    total = np.zeros(3, int)
    errs, shifted = [], []
    residual = 0.0
    for index in range(4):
        clip, _ = tool.render_clip(7, index, cache, T, S, S, N, clean=True, keep_layers=True, non_rigid=non_rigid)
        residual = max(residual, affine_residual(clip))
        layers, alphas = clip["layers"], clip["alphas"]
        tracks, occ = clip["gt.tracks"].astype(np.float64), clip["gt.occluded"]
        q, group, layer_of = clip["queries"], clip["gt.query_group"], clip["gt.layer"]
        name = f"{'non-rigid ' if non_rigid else ''}clip {index}"
        check(clip["video"].shape == (T, S, S, 3) and clip["video"].dtype == np.uint8, f"{name}: video")
        check(tracks.shape == (N, T, 2) and occ.shape == (N, T) and q.shape == (N, 3), f"{name}: shapes")
        # colours
        errs.append(colour_errors(clip, layers, alphas))
        shifted.append(colour_errors(clip, layers, alphas, shift=0.5))
        # occlusion against the rendered coverage
        x, y = tracks[..., 0], tracks[..., 1]
        inside = (x >= 0) & (x <= S - 1) & (y >= 0) & (y <= S - 1)
        cover = np.zeros((N, T))
        for t in range(T):
            free = np.ones(N)
            for L in range(1, len(layers)):
                a = sample(alphas[t][L][..., None], x[:, t], y[:, t])[:, 0]
                free = np.where(layer_of < L, free * (1 - a), free)
            cover[:, t] = 1 - free
        want = ~inside | (cover > 0.5)
        bad = want != (occ == 1)
        clear = np.abs(cover - 0.5) > 0.2
        check(not (bad & clear & inside).any(),
              f"{name}: {int((bad & clear & inside).sum())} flags disagree with the rendered coverage")
        check(not (~inside & (occ == 0)).any(), f"{name}: visible outside the frame")
        check(bad.mean() < 0.01, f"{name}: {bad.mean():.3%} of the flags disagree")
        # queries at the first visible frame, and the groups
        vis = occ == 0
        check(vis.any(axis=1).all(), f"{name}: a point never visible")
        first = np.argmax(vis, axis=1)
        check(np.array_equal(q[:, 0], first.astype(np.float32)), f"{name}: a query not at its first visible frame")
        check(np.allclose(q[:, 1:], clip["gt.tracks"][np.arange(N), first]), f"{name}: a query not on its track")
        for i in range(N):
            f = first[i]
            if f == 0:
                check(group[i] == 0, f"{name}: point {i} queried at frame 0 in group {group[i]}")
            else:
                want_g = 1 if inside[i, f - 1] else 2
                check(group[i] == want_g, f"{name}: point {i} (first visible {f}) in group {group[i]}, want {want_g}")
                if want_g == 1:
                    check(cover[i, f - 1] > 0.3, f"{name}: emerging point {i} not covered before ({cover[i, f - 1]:.2f})")
        check(np.all(clip["gt.query_edge_distance"] >= 0), f"{name}: negative edge distance")
        total += np.bincount(group, minlength=3)
    errs, shifted = np.concatenate(errs), np.concatenate(shifted)
    print(f"colour check: {len(errs)} entries, mean error {errs.mean():.2f} grey levels "
          f"(99th percentile {np.percentile(errs, 99):.2f}); moved by half a pixel: {shifted.mean():.2f}")
    check(len(errs) > 1000, f"too few entries for the colour check ({len(errs)})")
    check(errs.mean() < 1.0 and np.percentile(errs, 99) < 4.0,
          f"rendered colour differs from the photograph at the track: mean {errs.mean():.2f}")
    # the check can fail: truth off by half a pixel is caught
    check(shifted.mean() > 3 * max(errs.mean(), 0.5), f"half a pixel is not visible in the colour ({shifted.mean():.2f})")
    # rigid cut-outs follow one affine map each; non-rigid ones do not
    print(f"{'non-rigid' if non_rigid else 'rigid'} cut-outs: largest RMS distance from an affine map {residual:.3f} px")
    if non_rigid:
        check(residual > 0.3, f"non-rigid cut-outs move affinely (residual {residual:.3f} px)")
    else:
        check(residual < 1e-3, f"rigid cut-outs do not move affinely (residual {residual:.3f} px)")
    late = (total[1] + total[2]) / total.sum()
    print(f"groups over 4 clips: {total[0]} frame 0, {total[1]} emerging, {total[2]} entering")
    check(late >= 0.3 and total[1] > 0 and total[2] > 0, f"groups {total}")
    # deterministic
    a, _ = tool.render_clip(7, 1, cache, T, S, S, N, clean=False)
    b, _ = tool.render_clip(7, 1, tool.PhotoCache([str(p) for p in photos]), T, S, S, N, clean=False)
    check(all(np.array_equal(a[k], b[k]) for k in a), "two renderings of one clip differ")


def test_cli(tool, src, build, tmp, photos):
    prog = str(Path(src) / "tools" / "make-independent-set")
    out = tmp / "set"
    args = [sys.executable, prog, "--out", str(out), "--clips", "2", "--frames", "8", "--size", "64",
            "--points", "16", "--seed", "5"]
    for p in photos:
        args += ["--photo", str(p)]
    r = run(args)
    if not check(r.returncode == 0, f"make-independent-set failed: {r.stderr[-1000:]}"):
        return
    clip = out / "clip-0000.safetensors"
    t, _ = taptr_safetensors.read(clip)
    for k, dt, shape in (("video", np.uint8, (8, 64, 64, 3)), ("queries", np.float32, (16, 3)),
                         ("gt.tracks", np.float32, (16, 8, 2)), ("gt.occluded", np.uint8, (16, 8)),
                         ("gt.query_group", np.uint8, (16,)), ("gt.query_edge_distance", np.float32, (16,))):
        check(k in t and t[k].dtype == dt and t[k].shape == shape, f"{k}: {t.get(k, np.zeros(0)).shape}")
    check((out / "params.json").is_file(), "params.json missing")
    tool.write_safetensors(str(tmp / "pred.safetensors"), {"tracks": t["gt.tracks"], "occluded": t["gt.occluded"]}, {})
    ev = Path(build) / "tools" / "taptr-eval"
    if not ev.exists():
        CHECKS.skip(f"taptr-eval on the clip: {ev} is not built")
    else:
        r = run([ev, "--gt", clip, "--pred", tmp / "pred.safetensors"])
        check(r.returncode == 0 and "AJ=100.0 DAVG=100.0 OA=100.0" in r.stdout, f"taptr-eval: {r.stdout} {r.stderr}")
    tr = Path(build) / "tools" / "taptr-track"
    model = Path(src) / "models" / "taptr-default.safetensors"
    if not (tr.exists() and model.exists()):
        CHECKS.skip(f"taptr-track on the clip: {tr if not tr.exists() else model} is missing")
    else:
        r = run([tr, "--model", model, "--clip", clip, "--out", tmp / "track.safetensors", "--threads", "1"])
        check(r.returncode == 0, f"taptr-track refused the clip: {r.stderr[-500:]}")
    # refused photographs
    bad = tmp / "opencv" / "lena.png"
    bad.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(photos[0], bad)
    r = run([sys.executable, prog, "--out", tmp / "refused", "--photo", bad, "--photo", photos[1]])
    check(r.returncode == 1 and "refused" in r.stderr and not (tmp / "refused").exists(),
          f"an opencv path was not refused: {r.returncode} {r.stderr}")


def test_disjointness(tool, tmp, photos):
    """The content check catches the same picture under another name, re-encoded smaller, and
    passes unrelated ones (the shipped lists against training: test-photo-disjointness.py)."""
    same = tmp / "renamed.png"
    shutil.copy(photos[0], same)
    small = tmp / "smaller.jpg"
    Image.open(photos[0]).convert("RGB").resize((320, 320), Image.BICUBIC).save(small, quality=80)
    for other, what in ((same, "same file"), (small, "look alike")):
        try:
            tool.check_disjoint([str(photos[0])], [str(other), str(photos[1])], [])
            check(False, f"{other.name}: not caught")
        except tool.Failure as e:
            check(what in str(e) and str(photos[1]) not in str(e), f"{other.name}: {e}")
    lines = tool.check_disjoint([str(photos[0])], [str(photos[1]), str(photos[2])], [])
    check("0 shared or alike" in lines[0], f"unrelated pictures flagged: {lines}")


def main():
    src, build, tmp = arguments("SRCDIR", "BUILDDIR", "TMPDIR")
    fresh_dir(tmp)
    photos = smooth_noise_photos(tmp, 100, "noise")
    tool = load_tool(src, "make-independent-set")
    test_truth(tool, photos)
    test_truth(tool, photos, non_rigid=True)
    test_cli(tool, src, build, tmp, photos)
    test_disjointness(tool, tmp, photos)
    return CHECKS.exit_status()


if __name__ == "__main__":
    sys.exit(main())
