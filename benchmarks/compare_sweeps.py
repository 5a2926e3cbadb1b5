"""Compare two sweep outputs trial by trial (e.g. serial against Ray):

    gocmpc sweep benchmarks/scalability.yaml --json serial.json
    gocmpc sweep benchmarks/scalability.yaml --executor ray --workers 2 --json ray.json
    python benchmarks/compare_sweeps.py serial.json ray.json

Prints, per trial, whether success and cycles agree and how far apart the path lengths are,
then the summed trial wall times (s) of each file; exits 1 if success or cycles differ
anywhere or a path differs by more than ``--tolerance`` metres.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--tolerance", type=float, default=1e-9, help="m, path length")
    args = ap.parse_args()
    a, b = (json.loads(p.read_text()) for p in (args.a, args.b))
    if [r["trial"] for r in a] != [r["trial"] for r in b]:
        print("the files hold different trials")
        return 1
    bad = 0
    worst = 0.0
    for x, y in zip(a, b, strict=True):
        same = x["success"] == y["success"] and x["cycles"] == y["cycles"]
        gap = abs((x["path_length_m"] or 0.0) - (y["path_length_m"] or 0.0))
        worst = max(worst, gap)
        flag = "" if same and gap <= args.tolerance else "  <-- differs"
        bad += bool(flag)
        print(f"{x['trial']:4d} {x['spec']:<16} {x['variant']:<14} seed {x['seed']:<3} "
              f"{'ok' if x['success'] else 'FAIL':<4}/{'ok' if y['success'] else 'FAIL':<4} "
              f"cycles {x['cycles']}/{y['cycles']} path gap {gap:.1e} m{flag}")
    wall = [sum(r["wall_s"] or 0.0 for r in rs) for rs in (a, b)]
    print(f"\n{len(a)} trials, {bad} differ; largest path gap {worst:.1e} m; "
          f"summed trial wall time {wall[0]:.0f} s ({args.a.name}) / {wall[1]:.0f} s "
          f"({args.b.name})")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
