# SPDX-License-Identifier: LGPL-2.1-or-later
"""What the page says about the machine and the source: CPU, CPU count, load and git revision."""

import os
import subprocess

from evalreport.common import REPO


def cpu_model():
    """The CPU's name, family/model and widest vector extension: machines that all call themselves
    "AMD EPYC" differ by a factor of two in the stream benchmark (docs/performance.md)."""
    fields = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if not line.strip():
                    break  # the first processor is enough
                key, _, value = line.partition(":")
                fields[key.strip().lower()] = value.strip()
    except OSError:
        return "unknown"
    name = fields.get("model name", "unknown")
    flags = fields.get("flags", "").split()
    vector = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "no AVX2"
    if "cpu family" in fields and "model" in fields:
        return f"{name} (family {fields['cpu family']}, model {fields['model']}, {vector})"
    return f"{name} ({vector})"


def nproc():
    """The CPUs this process may use (what `nproc` prints without OMP_NUM_THREADS, which it
    would otherwise echo)."""
    try:
        return str(len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return str(os.cpu_count())


def repo_revision():
    try:
        rev = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                             check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    dirty = subprocess.run(["git", "-C", str(REPO), "diff-index", "--quiet", "HEAD", "--"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode != 0
    return rev + (" (with uncommitted changes)" if dirty else "")
