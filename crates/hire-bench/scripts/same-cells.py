#!/usr/bin/env python3
"""Compare the cell results of two matrix output dirs, ignoring what may differ between two
runs of the same code: wall time and provenance (commit, host, dirty tree, timestamps).

Usage: same-cells.py BEFORE_DIR AFTER_DIR     (each holds cells/*.json)
Exit status 0 when every cell is present in both and identical (floats compared exactly),
1 otherwise, with the first differences printed.
"""
import json
import os
import sys

IGNORED = {"wall_time_s", "provenance"}


def load(d):
    cells = os.path.join(d, "cells")
    out = {}
    for f in sorted(os.listdir(cells)):
        if f.endswith(".json") and not f.startswith("."):
            with open(os.path.join(cells, f)) as fh:
                out[f] = {k: v for k, v in json.load(fh).items() if k not in IGNORED}
    return out


def diff(a, b, path, out):
    if type(a) is not type(b):
        out.append(f"{path}: {a!r} != {b!r}")
    elif isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{path}.{k}: only in {'after' if k in b else 'before'}")
            else:
                diff(a[k], b[k], f"{path}.{k}", out)
    elif isinstance(a, list):
        if len(a) != len(b):
            out.append(f"{path}: {len(a)} items != {len(b)}")
        for i, (x, y) in enumerate(zip(a, b)):
            diff(x, y, f"{path}[{i}]", out)
    elif a != b:
        out.append(f"{path}: {a!r} != {b!r}")


def main():
    before, after = load(sys.argv[1]), load(sys.argv[2])
    problems = []
    for name in sorted(set(before) | set(after)):
        if name not in before or name not in after:
            problems.append(f"{name}: only in {'after' if name in after else 'before'}")
            continue
        d = []
        diff(before[name], after[name], name, d)
        problems.extend(d)
        print(f"{name}: {'identical' if not d else f'{len(d)} differences'}")
    for p in problems[:40]:
        print("  " + p)
    print(f"{len(before)} cells before, {len(after)} after, {len(problems)} differences")
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    main()
