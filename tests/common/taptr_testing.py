"""What the Python tests share to run: their command line, a fresh scratch folder, checks that
count and print their failures, SKIP (exit status 77, meson's SKIP), and the tools under test
(run, or imported from their scripts).

A test finds this folder next to itself (tests/gst/ ones one level up):

    sys.path.insert(0, str(Path(__file__).resolve().parent / "common"))
"""

import importlib.machinery
import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

SKIP = 77  # the exit status meson reads as SKIP


def arguments(*names):
    """The command line's arguments as Paths, one for each of names (SRCDIR, TMPDIR, ...); with
    another number of them, a usage line and exit status 1."""
    if len(sys.argv) != len(names) + 1:
        sys.exit(f"usage: {Path(sys.argv[0]).name} {' '.join(names)}")
    return [Path(a) for a in sys.argv[1:]]


def fresh_dir(path):
    """The folder path, removed with all it holds and made again (parents too), as a Path."""
    path = Path(path)
    shutil.rmtree(path, ignore_errors=True)
    path.mkdir(parents=True)
    return path


def skip(why):
    """Ends the test as SKIPPED, saying why."""
    print(f"SKIP: {why}")
    sys.exit(SKIP)


class Checks:
    """A test's failures, each printed as it comes ("FAIL: what", on stdout or on file), and the
    checks that could not run here."""

    def __init__(self, file=None):
        self.failures = []
        self.skipped = []
        self.file = file

    def check(self, cond, what):
        """cond, and a failure saying what when it is false."""
        if not cond:
            self.fail(what)
        return cond

    def fail(self, what):
        self.failures.append(what)
        print("FAIL: " + what, file=self.file or sys.stdout, flush=True)

    def skip(self, why):
        """A check that could not run here: the test is SKIPPED when nothing failed."""
        self.skipped.append(why)

    def exit_status(self, passed="all checks passed"):
        """1 after a line counting the failures, else 77 after the skipped checks' reasons, else 0
        after passed (when given)."""
        if self.failures:
            print(f"{len(self.failures)} failure(s)", file=self.file or sys.stdout)
            return 1
        if self.skipped:
            for why in self.skipped:
                print(f"SKIP: {why}")
            return SKIP
        if passed:
            print(passed)
        return 0


def load_tool(src, name):
    """The Python tool tools/NAME of the source tree src, imported from its script as a module
    (named NAME with _ for -)."""
    module = name.replace("-", "_")
    loader = importlib.machinery.SourceFileLoader(module, str(Path(src) / "tools" / name))
    spec = importlib.util.spec_from_loader(module, loader)
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod


def run(argv, **kwargs):
    """subprocess.run of argv (Paths allowed) with its stdout and stderr captured as text."""
    return subprocess.run([str(a) for a in argv], capture_output=True, text=True, **kwargs)
