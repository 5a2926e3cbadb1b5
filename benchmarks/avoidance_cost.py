"""What whole-body collision avoidance costs per control cycle: the same task and seeds with
``settings.collision_avoidance`` false and true, side by side in one process (kinematic world,
frozen clock, so both runs see the same observations until their plans differ).

    python benchmarks/avoidance_cost.py                      # block stacking, pick-and-pour
    python benchmarks/avoidance_cost.py --spec swap_blocks --seeds 0-4
    python benchmarks/avoidance_cost.py --seeds 0-2 --repeat 5   # medians of 5 off/on pairs

Prints, per task and setting, the mean wall-clock and CPU time of ``Controller.step`` (ms) and
the rise with avoidance. Run it with nothing else on the machine: on the 2-core sandbox a
second busy process slows cycles 3x or more; the CPU column is the less disturbed one.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from gocmpc.backends.kinematic import KinematicWorld  # noqa: E402
from gocmpc.ir.compile import compile_spec  # noqa: E402
from gocmpc.mpc import controller as control  # noqa: E402
from gocmpc.mpc.runner import run_episode  # noqa: E402
from gocmpc.spec.loader import load_spec  # noqa: E402

SPECS = Path(__file__).resolve().parents[1] / "specs"


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def measure(spec: str, avoid: bool, seeds: list[int]) -> tuple[float, float, int]:
    """Mean wall and CPU seconds per ``Controller.step`` over the seeds, and successes."""
    goc = compile_spec(load_spec(SPECS / f"{spec}.yaml"))
    goc = dataclasses.replace(goc, settings=goc.settings.model_copy(
        update={"collision_avoidance": avoid}))
    wall: list[float] = []
    cpu: list[float] = []
    original = control.Controller.step

    def timed(self, obs):
        w, c = time.perf_counter(), time.process_time()
        result = original(self, obs)
        wall.append(time.perf_counter() - w)
        cpu.append(time.process_time() - c)
        return result

    control.Controller.step = timed
    ok = 0
    try:
        for seed in seeds:
            ok += run_episode(goc, KinematicWorld(), seed=seed, time_limit=60).success
    finally:
        control.Controller.step = original
    return float(np.mean(wall)), float(np.mean(cpu)), ok


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", action="append", help="spec name in specs/")
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--repeat", type=int, default=1,
                    help="off/on pairs, alternating; the table gives the medians")
    args = ap.parse_args()
    seeds = _seeds(args.seeds)
    print(f"machine: {os.uname().machine}, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f} at the start")
    print("| task | avoidance | success | wall ms/cycle | CPU ms/cycle |")
    print("|---|---|---|---|---|")
    for spec in args.spec or ["block_stacking", "pick_and_pour"]:
        # off and on alternate, so that a change of the machine's speed during the run
        # (another process, frequency scaling) falls on both alike; medians over the pairs
        runs: dict[bool, list[tuple[float, float, int]]] = {False: [], True: []}
        for _ in range(args.repeat):
            for avoid in (False, True):
                runs[avoid].append(measure(spec, avoid, seeds))
        rows = {avoid: (float(np.median([r[0] for r in rs])),
                        float(np.median([r[1] for r in rs])), min(r[2] for r in rs))
                for avoid, rs in runs.items()}
        for avoid, (wall, cpu, ok) in rows.items():
            print(f"| {spec} | {'on' if avoid else 'off'} | {ok}/{len(seeds)} | "
                  f"{wall * 1e3:.1f} | {cpu * 1e3:.1f} |")
        rise = rows[True][1] / rows[False][1] - 1.0
        pairs = [on[1] / off[1] - 1.0 for off, on in zip(runs[False], runs[True], strict=True)]
        print(f"| {spec} | rise | | | {rise * 100:+.0f} % (pairs: "
              + ", ".join(f"{p * 100:+.0f} %" for p in pairs) + ") |")
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
