#!/usr/bin/python3
"""The evaluation photographs of both independent sets share no content with the training sources
or opencv-doc's images (tools/make-independent-set --check-disjoint: same file, same pixels, or a
near-duplicate). SKIP (exit 77) where the photo packages are not installed.

    test-photo-disjointness.py SRCDIR
"""

import importlib.machinery
import importlib.util
import sys
from pathlib import Path


def main():
    path = str(Path(sys.argv[1]) / "tools" / "make-independent-set")
    loader = importlib.machinery.SourceFileLoader("make_independent_set", path)
    spec = importlib.util.spec_from_loader("make_independent_set", loader)
    tool = importlib.util.module_from_spec(spec)
    loader.exec_module(tool)
    try:
        print("\n".join(tool.check_disjoint()))
    except tool.Failure as e:
        if "installed" in str(e):
            print(f"SKIP: {e}")
            return 77
        print(f"FAIL: {e}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
