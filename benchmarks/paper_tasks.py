"""Benchmark the paper's tasks: GoC vs the sequence baseline, seeds 0-9, any world.

    python benchmarks/paper_tasks.py --world kinematic --seeds 0-9 --json results.json
    python benchmarks/paper_tasks.py --family 11x4 --seeds 0-4 --planner goc

Prints a markdown table in the paper's columns (success, max and mean cycle time, total
end-effector path length) plus completion time and per-subproblem means; the numbers in
docs/benchmarks.md come from this script. Cycle times are wall-clock controller time only
(simulation excluded).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.families import family_spec
from gocmpc.spec.loader import load_spec

SPECS = Path(__file__).resolve().parents[1] / "specs"
PAPER = ("block_stacking", "pick_and_pour", "cloth_folding")


def _world(name: str, seed: int):
    if name == "kinematic":
        from gocmpc.world.kinematic import KinematicWorld

        return KinematicWorld(seed=seed)
    from gocmpc.backends.pybullet.backend import PyBulletBackend

    return PyBulletBackend(seed=seed)


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi) + 1)) if hi else [int(lo)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", default="kinematic", choices=["kinematic", "pybullet"])
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--planner", action="append", choices=["goc", "sequence"])
    ap.add_argument("--spec", action="append", help="spec name in specs/ (default: the three)")
    ap.add_argument("--family", action="append", help="stacking family BxA, e.g. 11x4")
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    tasks = []
    for name in args.spec or ([] if args.family else PAPER):
        tasks.append((name, compile_spec(load_spec(SPECS / f"{name}.yaml"))))
    for fam in args.family or []:
        b, a = (int(x) for x in fam.split("x"))
        tasks.append((f"stacking_{b}x{a}",
                      compile_spec(family_spec("stacking", {"blocks": b, "arms": a}))))
    planners = args.planner or ["goc", "sequence"]
    records = []
    for name, goc in tasks:
        for planner in planners:
            for seed in _seeds(args.seeds):
                t0 = time.perf_counter()
                r = run_episode(goc, _world(args.world, seed), seed=seed, planner=planner,
                                time_limit=args.time_limit)
                rec = r.summary() | {"spec": name, "wall_s": time.perf_counter() - t0}
                records.append(rec)
                print(f"{name} {planner} seed {seed}: {'ok' if r.success else 'FAIL'} "
                      f"mean {r.cycle_mean * 1e3:.1f} ms", flush=True)
    print(f"\nmachine: {platform.processor() or platform.machine()}, "
          f"{__import__('os').cpu_count()} cores, python {platform.python_version()}\n")
    print("| task | planner | success | max cycle (s) | mean cycle (s) | total length (m) "
          "| completion (s) | waypoints / timing / horizon (ms) |")
    print("|---|---|---|---|---|---|---|---|")
    for name, _ in tasks:
        for planner in planners:
            rs = [r for r in records if r["spec"] == name and r["planner"] == planner]
            ok = [r for r in rs if r["success"]]

            def ms(key: str, rows=rs) -> float:
                return 1e3 * float(np.mean([r[key] for r in rows]))

            length = (f"{np.mean([r['path_length_m'] for r in ok]):.2f} ± "
                      f"{np.std([r['path_length_m'] for r in ok]):.2f}") if ok else "-"
            done = f"{np.mean([r['completion_time_s'] for r in ok]):.1f}" if ok else "-"
            print(f"| {name} | {planner} | {len(ok)}/{len(rs)} | "
                  f"{np.mean([r['cycle_max_s'] for r in rs]):.3f} ± "
                  f"{np.std([r['cycle_max_s'] for r in rs]):.3f} | "
                  f"{np.mean([r['cycle_mean_s'] for r in rs]):.3f} ± "
                  f"{np.std([r['cycle_mean_s'] for r in rs]):.3f} | {length} | {done} | "
                  f"{ms('waypoints_mean_s'):.1f} / {ms('timing_mean_s'):.1f} / "
                  f"{ms('horizon_mean_s'):.1f} |")
    if args.json:
        args.json.write_text(json.dumps(records, indent=2) + "\n")


if __name__ == "__main__":
    main()
