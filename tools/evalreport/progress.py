# SPDX-License-Identifier: LGPL-2.1-or-later
"""The progress lines on stderr, with an ETA."""

import sys
import time

from evalreport.common import PROG, fmt_duration


class Progress:
    """One stderr line per step with an ETA; the ETA uses measured seconds per frame of each
    method (a model, or a baseline), so runs of a method not measured yet count only once one
    of its runs has finished."""

    def __init__(self, jobs):
        self.jobs = jobs            # list of (family, frames) for every clip of every run
        self.done = 0
        self.spent = {}             # family -> [seconds, frames]
        self.start = time.perf_counter()
        self.tty = sys.stderr.isatty()
        self.last_print = 0.0

    def record(self, family, frames, seconds):
        s = self.spent.setdefault(family, [0.0, 0])
        s[0] += seconds
        s[1] += frames
        self.done += 1

    def eta(self):
        rest, unknown = 0.0, 0
        total_s = sum(v[0] for v in self.spent.values())
        total_f = sum(v[1] for v in self.spent.values())
        for family, frames in self.jobs[self.done:]:
            s = self.spent.get(family)
            if s and s[1]:
                rest += s[0] / s[1] * frames
            elif total_f:
                rest += total_s / total_f * frames
                unknown += 1
            else:
                return None, True
        return rest, unknown > 0

    def show(self, text, force=False):
        now = time.perf_counter()
        if not self.tty and not force and now - self.last_print < 5.0:
            return
        self.last_print = now
        eta, rough = self.eta()
        line = (f"{PROG}: [{self.done}/{len(self.jobs)}] {text}  elapsed {fmt_duration(now - self.start)}"
                f"  ETA {'~' if rough and eta is not None else ''}{fmt_duration(eta)}")
        if self.tty:
            sys.stderr.write("\r\033[K" + line)
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    def note(self, text):
        if self.tty:
            sys.stderr.write("\r\033[K")
        sys.stderr.write(f"{PROG}: {text}\n")
        sys.stderr.flush()

    def finish(self):
        if self.tty:
            sys.stderr.write("\r\033[K")
        sys.stderr.write(f"{PROG}: {len(self.jobs)} tracker runs in "
                         f"{fmt_duration(time.perf_counter() - self.start)}\n")
        sys.stderr.flush()
