# SPDX-License-Identifier: LGPL-2.1-or-later
"""The command line: its options, their defaults and their checks."""

import argparse
import re
from pathlib import Path

from evalreport.common import BASELINES, PROG, REPO, SET_NAMES, Failure

DEFAULTS = dict(first_clips=30, first_frames=48, long_clips=12, long_frames=240, gaps="1,2,4,10",
                bench_frames=200, bench_threads=2, independent_clips=30, independent_frames=48,
                independent_long_clips=8, independent_long_frames=240)
QUICK = dict(first_clips=3, first_frames=16, long_clips=1, long_frames=48, gaps="1,4",
             bench_frames=20, bench_threads=2, independent_clips=2, independent_frames=16,
             independent_long_clips=1, independent_long_frames=32)


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise Failure(message)


def parse_args(argv, description):
    ap = _Parser(prog=PROG, description=description)
    ap.add_argument("--build", metavar="DIR", default=None, help="build directory with tools/ (default: build)")
    ap.add_argument("--model", action="append", metavar="NAME=FILE",
                    help="a model to evaluate (repeatable; default: default=models/taptr-default.safetensors)")
    ap.add_argument("--out-doc", metavar="FILE", default=None, help="the page to write (default: docs/benchmarks.md); "
                    "the plots go into the folder of the same name without .md")
    ap.add_argument("--work", metavar="DIR", default=None, help="scratch folder (default: build/evaluation-report)")
    ap.add_argument("--first-clips", metavar="N", type=int, help=f"clips of the first set (default {DEFAULTS['first_clips']})")
    ap.add_argument("--first-frames", metavar="T", type=int, help=f"frames per clip of the first set (default {DEFAULTS['first_frames']})")
    ap.add_argument("--long-clips", metavar="N", type=int, help=f"clips of the long set (default {DEFAULTS['long_clips']})")
    ap.add_argument("--long-frames", metavar="T", type=int, help=f"frames per clip of the long set (default {DEFAULTS['long_frames']})")
    ap.add_argument("--independent-clips", metavar="N", type=int,
                    help=f"clips of the independent 48-frame set (default {DEFAULTS['independent_clips']})")
    ap.add_argument("--independent-frames", metavar="T", type=int,
                    help=f"frames per clip of the independent set (default {DEFAULTS['independent_frames']})")
    ap.add_argument("--independent-long-clips", metavar="N", type=int,
                    help=f"clips of the independent long set (default {DEFAULTS['independent_long_clips']})")
    ap.add_argument("--independent-long-frames", metavar="T", type=int,
                    help=f"frames per clip of the independent long set (default {DEFAULTS['independent_long_frames']})")
    ap.add_argument("--independent-photo", action="append", metavar="FILE",
                    help="photographs for the independent sets instead of the reserved packages' (repeatable; "
                    "for tests)")
    ap.add_argument("--sets", metavar="S,S,...", default=None,
                    help="the sets to run, of " + ",".join(SET_NAMES) + " (default: all; the independent sets "
                    "are skipped with a note when their photographs are not installed, unless named here)")
    ap.add_argument("--gaps", metavar="G,G,...", help=f"content-padding gaps of the live runs (default {DEFAULTS['gaps']})")
    ap.add_argument("--threads", metavar="N", type=int, default=1, help="threads of every tracker run (default 1)")
    ap.add_argument("--bench-frames", metavar="T", type=int, help=f"taptr-bench frames (default {DEFAULTS['bench_frames']})")
    ap.add_argument("--bench-threads", metavar="N", type=int, help=f"taptr-bench threads (default {DEFAULTS['bench_threads']})")
    ap.add_argument("--quick", action="store_true",
                    help="tiny sizes for a smoke run (%s); explicit options still win" %
                    ", ".join(f"{k.replace('_', '-')} {v}" for k, v in QUICK.items()))
    a = ap.parse_args(argv)
    base = QUICK if a.quick else DEFAULTS
    for k, v in base.items():
        if getattr(a, k) is None:
            setattr(a, k, v)
    for k in ("first_clips", "first_frames", "long_clips", "long_frames", "threads", "bench_frames",
              "bench_threads", "independent_clips", "independent_frames", "independent_long_clips",
              "independent_long_frames"):
        if getattr(a, k) < 1:
            raise Failure(f"--{k.replace('_', '-')} must be at least 1")
    try:
        a.gap_list = [int(x) for x in a.gaps.split(",") if x.strip()]
    except ValueError:
        raise Failure(f"--gaps expects integers separated by commas, got '{a.gaps}'")
    if any(g < 1 for g in a.gap_list) or len(set(a.gap_list)) != len(a.gap_list):
        raise Failure(f"--gaps expects distinct integers ≥ 1, got '{a.gaps}'")
    a.sets_given = a.sets is not None
    a.set_list = [x.strip() for x in (a.sets or ",".join(SET_NAMES)).split(",") if x.strip()]
    bad = [x for x in a.set_list if x not in SET_NAMES]
    if bad or not a.set_list or len(set(a.set_list)) != len(a.set_list):
        raise Failure(f"--sets expects distinct names of {','.join(SET_NAMES)}, got '{a.sets}'")
    a.build = Path(a.build) if a.build else REPO / "build"
    a.work = Path(a.work) if a.work else a.build / "evaluation-report"
    a.out_doc = Path(a.out_doc) if a.out_doc else REPO / "docs" / "benchmarks.md"
    models = []
    for spec in a.model or ["default=" + str(REPO / "models" / "taptr-default.safetensors")]:
        name, sep, path = spec.partition("=")
        if not sep or not name or not path:
            raise Failure(f"--model expects NAME=FILE, got '{spec}'")
        if not re.fullmatch(r"[A-Za-z0-9._-]+", name):
            raise Failure(f"--model name '{name}' may only use letters, digits, '.', '_' and '-'")
        if name in BASELINES or name in [n for n, _ in models]:
            raise Failure(f"--model name '{name}' is used twice or names a baseline")
        p = Path(path).resolve()
        if not p.is_file():
            raise Failure(f"model file not found: {path}")
        models.append((name, p))
    a.models = models
    return a
