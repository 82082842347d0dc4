# SPDX-License-Identifier: LGPL-2.1-or-later
"""The evaluation sets: taptr-synth's, and the independent ones of tools/make-independent-set."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from evalreport.common import INDEPENDENT, MAKE_INDEPENDENT, POINTS, SIZE, Failure, display_path, run_tool


def is_rendered(d, params, clips):
    """Whether set folder d holds its clips, made with these parameters (its params.json)."""
    stamp = d / "params.json"
    if not stamp.is_file():
        return False
    try:
        old = json.loads(stamp.read_text())
    except ValueError:
        return False
    present = sorted(p.name for p in d.glob("*.safetensors"))
    return old == params and present == [f"clip-{i:04d}.safetensors" for i in range(clips)]


def ensure_set(tools, work, name, clips, frames, seed, progress_note):
    d = work / "sets" / name
    params = {"generator": "taptr-synth", "clips": clips, "frames": frames, "size": SIZE,
              "points": POINTS, "seed": seed}
    if is_rendered(d, params, clips):
        progress_note(f"set '{name}': reusing {clips} clips in {display_path(d)}")
        return d, params, False
    progress_note(f"set '{name}': generating {clips} clips x {frames} frames (seed {seed})")
    tmp = work / "sets" / (name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.parent.mkdir(parents=True, exist_ok=True)
    run_tool([tools["taptr-synth"], "--out", tmp, "--clips", clips, "--seed", seed, "--frames", frames,
              "--size", SIZE, "--points", POINTS, "--threads", 1], f"taptr-synth (set '{name}')")
    (tmp / "params.json").write_text(json.dumps(params, indent=1) + "\n")
    if d.exists():
        shutil.rmtree(d)
    os.replace(tmp, d)
    return d, params, True


def load_independent_tool():
    import importlib.machinery
    import importlib.util
    loader = importlib.machinery.SourceFileLoader("make_independent_set", str(MAKE_INDEPENDENT))
    spec = importlib.util.spec_from_loader("make_independent_set", loader)
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod


def independent_photos(a):
    """The photographs of the independent sets, or (None, reason) when they are not installed."""
    tool = load_independent_tool()
    try:
        paths = [str(Path(p).resolve()) for p in a.independent_photo] if a.independent_photo else tool.default_photos()
    except tool.Failure as e:
        return None, str(e)
    return paths, None


def ensure_independent_set(work, name, clips, frames, photos, explicit, progress_note):
    """Renders (or reuses) an independent set; the clips are not kept in git, they regenerate
    deterministically from the set's seed."""
    import zlib
    tool = load_independent_tool()
    d = work / "sets" / name
    which = INDEPENDENT[name]
    seed = tool.SETS[which]["seed"]
    want = {"generator": tool.PROG, "set": which, "clips": clips, "frames": frames, "size": SIZE,
            "points": POINTS, "seed": seed, "clean": False, "photos": photos,
            "source_crc": zlib.crc32(MAKE_INDEPENDENT.read_bytes())}
    stamp = d / "params.json"
    if is_rendered(d, want, clips):
        progress_note(f"set '{name}': reusing {clips} clips in {display_path(d)}")
        return d, want
    progress_note(f"set '{name}': rendering {clips} clips x {frames} frames (seed {seed})")
    argv = [sys.executable, MAKE_INDEPENDENT, "--set", which, "--clips", clips, "--frames", frames,
            "--size", SIZE, "--points", POINTS, "--out", d]
    if explicit:
        for ph in photos:
            argv += ["--photo", ph]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    p = subprocess.run([str(x) for x in argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    if p.returncode != 0:
        lines = [x for x in p.stderr.strip().splitlines() if x.strip()]
        raise Failure(f"make-independent-set (set '{name}'): {lines[-1] if lines else p.returncode}")
    return d, json.loads(stamp.read_text())


def independent_command(params):
    return f"`tools/make-independent-set --set {params['set']} --out DIR`" + (
        "" if params["clips"] == tool_default(params["set"], "clips") and params["frames"] == tool_default(params["set"], "frames")
        else f" with `--clips {params['clips']} --frames {params['frames']}`")


def tool_default(which, key):
    return load_independent_tool().SETS[which][key]
