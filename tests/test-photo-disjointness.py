#!/usr/bin/python3
"""The evaluation photographs of both independent sets share no content with the training sources
or opencv-doc's images (tools/make-independent-set --check-disjoint: same file, same pixels, or a
near-duplicate). SKIP (exit 77) where the photo packages are not installed.

    test-photo-disjointness.py SRCDIR
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "common"))
from taptr_testing import arguments, load_tool, skip  # noqa: E402


def main():
    (src,) = arguments("SRCDIR")
    tool = load_tool(src, "make-independent-set")
    try:
        print("\n".join(tool.check_disjoint()))
    except tool.Failure as e:
        if "installed" in str(e):
            skip(e)
        print(f"FAIL: {e}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
