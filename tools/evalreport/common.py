# SPDX-License-Identifier: LGPL-2.1-or-later
"""The constants, the error type, running a tool and the number formats that every module shares."""

import hashlib
import math
import shutil
import subprocess
import time
from pathlib import Path

PROG = "evaluation-report"
REPO = Path(__file__).resolve().parent.parent.parent

SIZE = 256
POINTS = 64
FIRST_SEED = 1001
LONG_SEED = 2002
LENGTHS = (24, 48, 96, 144, 240)
BENCH_SIZE = 256
BENCH_POINTS = 256
FPS_TARGET = 25.0
AGE_EDGES = (1, 2, 5, 9, 17, 33)  # taptr-eval --by-frames-from-query

TOOLS = ("taptr-synth", "taptr-track", "taptr-baseline", "taptr-eval", "taptr-bench")
BASELINES = ("static", "lk", "dis")
REFERENCES = ("static",)  # scored and shown, never "the best baseline"

# The independent sets (tools/make-independent-set) first: they are the headline. "first" and
# "long" are the training generator's (taptr-synth): not evidence of transfer.
SET_NAMES = ("independent", "independent-long", "first", "long")
INDEPENDENT = {"independent": "first", "independent-long": "long"}  # report set -> --set
TRAINING_SETS = ("first", "long")
MAKE_INDEPENDENT = REPO / "tools" / "make-independent-set"
# Query groups of the independent sets (gt.query_group: 0 frame 0, 1 emerging, 2 entering).
GROUPS = (("frame 0", (0,)), ("later", (1, 2)), ("emerging", (1,)), ("entering", (2,)))
EDGE_BINS = ((0.0, 2.0), (2.0, 8.0), (8.0, float("inf")))  # px from the query to an edge or the border


class Failure(Exception):
    pass


def run_tool(argv, what):
    """Runs a tool; returns (CompletedProcess, wall seconds). Raises Failure on a non-zero exit."""
    t0 = time.perf_counter()
    try:
        p = subprocess.run([str(a) for a in argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    except OSError as e:
        raise Failure(f"{what}: cannot run {argv[0]} ({e})")
    dt = time.perf_counter() - t0
    if p.returncode != 0:
        lines = [x for x in p.stderr.strip().splitlines() if x.strip()]
        raise Failure(f"{what}: {lines[-1] if lines else 'exit status %d' % p.returncode}")
    return p, dt


def fmt_duration(s):
    if s is None or not math.isfinite(s):
        return "?"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


def fmt(x, digits=1):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "nan"
    return f"{x:.{digits}f}"


def fmt_rate(x):
    if x is None or not math.isfinite(x):
        return "nan"
    if x >= 100:
        return f"{x:,.0f}"
    if x >= 10:
        return f"{x:.1f}"
    return f"{x:.2f}"


def signed(d, digits=1):
    t = f"{abs(d):.{digits}f}"
    if float(t) == 0:
        return "±" + t
    return ("+" if d > 0 else "−") + t


def num(x):
    return float("nan") if x is None else float(x)


def clean_dir(d):
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)


def sha256_prefix(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:12]


def display_path(p):
    p = Path(p).resolve()
    try:
        return str(p.relative_to(REPO))
    except ValueError:
        return str(p)
