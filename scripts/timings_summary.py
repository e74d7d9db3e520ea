#!/usr/bin/env python3
"""Summarises a `cargo build --timings` report: wall time, the sum of unit
times, and the units that took longest (what docs/BENCHMARKS.md quotes).

Usage: scripts/timings_summary.py TARGET/cargo-timings/cargo-timing.html [TOP]
"""
import json
import re
import sys


def main() -> None:
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    path = sys.argv[1]
    top = int(sys.argv[2]) if len(sys.argv) > 2 else 12
    html = open(path, encoding="utf-8").read()
    found = re.search(r"const UNIT_DATA = (\[.*?\]);\n", html, re.S)
    if not found:
        sys.exit(f"{path}: no UNIT_DATA; is it a cargo --timings report?")
    units = json.loads(found.group(1))
    wall = max(u["start"] + u["duration"] for u in units)
    total = sum(u["duration"] for u in units)
    print(f"{len(units)} units, {wall:.0f} s wall, {total:.0f} s of unit time")
    for u in sorted(units, key=lambda u: -u["duration"])[:top]:
        what = f" ({u['target'].strip()})" if u.get("target", "").strip() else ""
        print(f"  {u['duration']:6.1f} s  {u['name']} {u['version']}{what}")


if __name__ == "__main__":
    main()
