#!/usr/bin/python3
"""Test tools/average-models on model files whose average is known, then on bad input.

    test-average-models.py SRCDIR TMPDIR

Two small model files written here (their own writer, not the tool's) with the same tensors; the
average at given and at equal weights, the metadata kept; the shipped model averaged with itself
is itself; refusals: a missing file, other tensors, another config, a shape, a
negative weight, weights on some models only, one model.
Exits non-zero and lists the failures.
"""
import json
import os
import struct
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent / "common"))
from taptr_testing import Checks, arguments, fresh_dir, run  # noqa: E402

CHECKS = Checks()
check = CHECKS.check


def write(path, tensors, config="{\"hidden_dim\": 8}"):
    header = {"__metadata__": {"format": "pt", "taptr.config": config}}
    offset, blobs = 0, []
    for name, a in tensors.items():
        b = np.ascontiguousarray(a, dtype="<f4").tobytes()
        header[name] = {"dtype": "F32", "shape": list(a.shape), "data_offsets": [offset, offset + len(b)]}
        offset += len(b)
        blobs.append(b)
    h = json.dumps(header).encode()
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)) + h + b"".join(blobs))


def read(path):
    data = open(path, "rb").read()
    n = struct.unpack("<Q", data[:8])[0]
    header = json.loads(data[8:8 + n])
    meta = header.pop("__metadata__", {})
    out = {}
    for name, t in header.items():
        s, e = t["data_offsets"]
        out[name] = np.frombuffer(data[8 + n + s:8 + n + e], dtype="<f4").reshape(t["shape"])
    return meta, out


def main():
    src, tmp = arguments("SRCDIR", "TMPDIR")
    tmp = fresh_dir(tmp)
    tool = str(src / "tools" / "average-models")
    a = {"w": np.arange(6, dtype=np.float32).reshape(2, 3), "b": np.array([1.0, -2.0], np.float32)}
    b = {"w": np.full((2, 3), 10, np.float32), "b": np.array([3.0, 2.0], np.float32)}
    write(tmp / "a.safetensors", a)
    write(tmp / "b.safetensors", b)

    p = run([tool, "--out", str(tmp / "ab.safetensors"), f"{tmp / 'a.safetensors'}:3", f"{tmp / 'b.safetensors'}:1"])
    check(p.returncode == 0, f"weighted average: exit {p.returncode}: {p.stderr}")
    if p.returncode == 0:
        meta, out = read(tmp / "ab.safetensors")
        check(np.allclose(out["w"], 0.75 * a["w"] + 0.25 * b["w"]), f"weighted w: {out['w']}")
        check(np.allclose(out["b"], [1.5, -1.0]), f"weighted b: {out['b']}")
        check(meta.get("taptr.config") == "{\"hidden_dim\": 8}", f"config kept: {meta}")
        sources = json.loads(meta.get("taptr.weight_average", "[]"))
        check([s["weight"] for s in sources] == [0.75, 0.25], f"sources recorded: {sources}")
    p = run([tool, "--out", str(tmp / "equal.safetensors"), str(tmp / "a.safetensors"), str(tmp / "b.safetensors")])
    check(p.returncode == 0, f"equal average: exit {p.returncode}: {p.stderr}")
    if p.returncode == 0:
        _, out = read(tmp / "equal.safetensors")
        check(np.allclose(out["w"], (a["w"] + b["w"]) / 2), f"equal w: {out['w']}")

    # The shipped model with itself: every tensor and the config as they were.
    shipped = src / "models" / "taptr-default.safetensors"
    if check(shipped.exists(), f"{shipped} is missing"):
        out_path = tmp / "shipped-twice.safetensors"
        p = run([tool, "--out", str(out_path), f"{shipped}:0.3", f"{shipped}:0.7"])
        check(p.returncode == 0, f"shipped with itself: exit {p.returncode}: {p.stderr}")
        if p.returncode == 0:
            m0, t0 = read(shipped)
            m1, t1 = read(out_path)
            check(set(t0) == set(t1), "shipped with itself: the tensors' names differ")
            worst = max(float(np.abs(t0[k] - t1[k]).max()) for k in t0 if k in t1)
            check(worst <= 1e-6 * max(1.0, max(float(np.abs(v).max()) for v in t0.values())),
                  f"shipped with itself: differs by {worst}")
            check(m1.get("taptr.config") == m0.get("taptr.config"), "shipped with itself: the config changed")

    # Refusals, each with a message and no output file.
    c = {"w": a["w"], "other": a["b"]}
    write(tmp / "other-tensors.safetensors", c)
    write(tmp / "other-config.safetensors", a, config="{\"hidden_dim\": 16}")
    write(tmp / "other-shape.safetensors", {"w": np.zeros((3, 2), np.float32), "b": a["b"]})
    A, B = str(tmp / "a.safetensors"), str(tmp / "b.safetensors")
    for argv, what, needle in [
            ([A, str(tmp / "missing.safetensors")], "a missing file", "missing.safetensors"),
            ([A, str(tmp / "other-tensors.safetensors")], "other tensors", "tensors differ"),
            ([A, str(tmp / "other-config.safetensors")], "another config", "taptr.config differs"),
            ([A, str(tmp / "other-shape.safetensors")], "another shape", "tensor w is [3, 2]"),
            ([A + ":-1", B + ":1"], "a negative weight", "weight must be"),
            ([A + ":1", B], "weights on some models only", "every model or to none"),
            ([A + ":0", B + ":0"], "weights that sum to 0", "sum to 0"),
            ([A], "one model", "at least two")]:
        out_path = tmp / "refused.safetensors"
        p = run([tool, "--out", str(out_path)] + argv)
        check(p.returncode == 1 and needle in p.stderr, f"{what}: exit {p.returncode}, stderr {p.stderr!r}")
        check(not out_path.exists() and not Path(str(out_path) + ".tmp").exists(), f"{what}: an output was written")
    with open(tmp / "not-a-model.safetensors", "wb") as f:
        f.write(b"\xff" * 16)
    p = run([tool, "--out", str(tmp / "refused.safetensors"), A, str(tmp / "not-a-model.safetensors")])
    check(p.returncode == 1 and "not a safetensors file" in p.stderr, f"a broken file: {p.returncode} {p.stderr!r}")
    return CHECKS.exit_status()


if __name__ == "__main__":
    sys.exit(main())
