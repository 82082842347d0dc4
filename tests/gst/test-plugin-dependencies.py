#!/usr/bin/python3
# SPDX-License-Identifier: LGPL-2.1-or-later
"""The plugin and taptr-track load the tracker library alone: no training, synthetic-data or
evaluation code in their dependency closure.

    test-plugin-dependencies.py SRCDIR LIBTAPTR_TRAIN BINARY...

No file of libtaptr's folders (runtime, io, model, tracking) includes a header of theirs. The names
those concerns declare are read from their headers (lib/taptr/{synthetic,training,evaluation}/*.h);
no shared library of the project that a BINARY loads (ldd) may define one, and libtaptr-train must
not be loaded at all. As a check on the check, libtaptr-train itself must define most of the names.
"""

import re
import subprocess
import sys
from pathlib import Path

SKIP = 77
FOLDERS = ("synthetic", "training", "evaluation")
LIBTAPTR_FOLDERS = ("runtime", "io", "model", "tracking")
failures = 0


def check(ok, what):
    global failures
    print(("ok: " if ok else "FAIL: ") + what)
    if not ok:
        failures += 1


def declared_names(src):
    """Classes, structs and free functions declared at namespace level in the headers."""
    names = set()
    for folder in FOLDERS:
        for header in sorted((Path(src) / "lib" / "taptr" / folder).glob("*.h")):
            text = header.read_text()
            names.update(re.findall(r"^(?:class|struct)\s+(\w+)\s*[:{]", text, re.M))
            # A declaration starts its line with the return type: "Type name(", "std::vector<T> name(".
            names.update(re.findall(r"^(?:[\w:<>,]+[ \t&*]+)+([a-z_]\w*)\(", text, re.M))
    return {n for n in names if n not in ("operator", "main")}


def includes_of_train_headers(src):
    """Files of libtaptr that include a header of libtaptr-train, as 'file: header'."""
    root = Path(src) / "lib" / "taptr"
    found = []
    for folder in LIBTAPTR_FOLDERS:
        for f in sorted((root / folder).rglob("*")):
            if f.suffix not in (".h", ".cpp"):
                continue
            for header in re.findall(r'#include "taptr/([a-z_]+)/', f.read_text()):
                if header in FOLDERS:
                    found.append("%s: taptr/%s/" % (f.relative_to(root), header))
    return found


def defined_symbols(library):
    out = subprocess.run(["nm", "-D", "--defined-only", "-C", str(library)],
                         capture_output=True, text=True, check=True).stdout
    return out.splitlines()


def names_defined(symbols, names):
    pattern = re.compile(r"\btaptr::(\w+)(?:::|\()")
    found = set()
    for line in symbols:
        for name in pattern.findall(line):
            if name in names:
                found.add(name)
    return found


def loaded_libraries(binary):
    """Resolved shared libraries of BINARY, as (soname, path)."""
    out = subprocess.run(["ldd", str(binary)], capture_output=True, text=True, check=True).stdout
    libraries = []
    for line in out.splitlines():
        m = re.match(r"\s*(\S+) => (\S+) \(", line)
        if m:
            libraries.append((m.group(1), m.group(2)))
    return libraries


def main():
    if len(sys.argv) < 4:
        print(__doc__)
        return 2
    src, train_library, binaries = sys.argv[1], Path(sys.argv[2]), sys.argv[3:]
    for tool in ("nm", "ldd"):
        if subprocess.run(["sh", "-c", "command -v " + tool], capture_output=True).returncode != 0:
            print("SKIP: no %s (binutils / libc-bin)" % tool)
            return SKIP

    included = includes_of_train_headers(src)
    check(not included, "no file of libtaptr includes a header of libtaptr-train%s"
          % ("" if not included else " (" + ", ".join(included[:8]) + ")"))
    names = declared_names(src)
    in_train = names_defined(defined_symbols(train_library), names)
    check(len(names) >= 20 and len(in_train) >= len(names) // 2,
          "libtaptr-train defines %d of the %d names its headers declare" % (len(in_train), len(names)))

    for binary in binaries:
        libraries = loaded_libraries(binary)
        check(any("libtaptr.so" in soname for soname, _ in libraries), "%s loads libtaptr" % Path(binary).name)
        check(not any("libtaptr-train" in soname for soname, _ in libraries),
              "%s does not load libtaptr-train" % Path(binary).name)
        ours = [Path(binary)] + [Path(path) for soname, path in libraries
                                 if "taptr" in soname]
        for library in ours:
            leaked = sorted(names_defined(defined_symbols(library), names))
            check(not leaked, "%s defines no training, synthetic or evaluation name%s"
                  % (library.name, "" if not leaked else " (it defines " + ", ".join(leaked[:8]) + ")"))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
