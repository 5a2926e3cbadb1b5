"""What whole-body collision avoidance costs per control cycle: the same task and seeds with
``settings.collision_avoidance`` false and true, side by side in one process (kinematic world,
frozen clock, so both runs see the same observations until their plans differ).

    python benchmarks/avoidance_cost.py                      # block stacking, pick-and-pour
    python benchmarks/avoidance_cost.py --spec swap_blocks --seeds 0-4
    python benchmarks/avoidance_cost.py --seeds 0-2 --repeat 5   # medians of 5 rounds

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
from gocmpc.sweep.grid import parse_seeds  # noqa: E402

SPECS = Path(__file__).resolve().parents[1] / "specs"


def episode(goc, seed: int) -> tuple[list[float], list[float], bool]:
    """Wall and CPU seconds of every ``Controller.step`` of one episode, and its success."""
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
    try:
        ok = run_episode(goc, KinematicWorld(), seed=seed, time_limit=60).success
    finally:
        control.Controller.step = original
    return wall, cpu, ok


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", action="append", help="spec name in specs/")
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--repeat", type=int, default=1,
                    help="rounds over the seeds; the table gives the medians over rounds")
    args = ap.parse_args()
    seeds = parse_seeds(args.seeds)
    print(f"machine: {os.uname().machine}, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f} at the start")
    print("| task | avoidance | success | wall ms/cycle | CPU ms/cycle |")
    print("|---|---|---|---|---|")
    for spec in args.spec or ["block_stacking", "pick_and_pour"]:
        base = compile_spec(load_spec(SPECS / f"{spec}.yaml"))
        gocs = {avoid: dataclasses.replace(base, settings=dataclasses.replace(
            base.settings, collision=dataclasses.replace(base.settings.collision,
                                                         avoidance=avoid)))
                for avoid in (False, True)}
        # Off and on run the same seed back to back, the order swapped every round, so a
        # change of the machine's speed (another process, the VM's neighbours, frequency
        # scaling) falls on both alike; a round's figure is the mean over its cycles.
        rounds: dict[bool, list[tuple[float, float]]] = {False: [], True: []}
        ok = {False: len(seeds) * args.repeat, True: len(seeds) * args.repeat}
        for r in range(args.repeat):
            times = {False: ([], []), True: ([], [])}
            for seed in seeds:
                for avoid in ((False, True) if r % 2 == 0 else (True, False)):
                    wall, cpu, success = episode(gocs[avoid], seed)
                    times[avoid][0].extend(wall)
                    times[avoid][1].extend(cpu)
                    ok[avoid] -= not success
            for avoid, (wall, cpu) in times.items():
                rounds[avoid].append((float(np.mean(wall)), float(np.mean(cpu))))
        rows = {avoid: tuple(float(np.median([x[c] for x in rs])) for c in (0, 1))
                for avoid, rs in rounds.items()}
        for avoid, (wall, cpu) in rows.items():
            print(f"| {spec} | {'on' if avoid else 'off'} | "
                  f"{ok[avoid]}/{len(seeds) * args.repeat} | "
                  f"{wall * 1e3:.1f} | {cpu * 1e3:.1f} |")
        pairs = sorted(on[1] / off[1] - 1.0 for off, on in
                       zip(rounds[False], rounds[True], strict=True))
        print(f"| {spec} | rise | | | {float(np.median(pairs)) * 100:+.0f} % (rounds: "
              + ", ".join(f"{p * 100:+.0f} %" for p in pairs) + ") |")
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
