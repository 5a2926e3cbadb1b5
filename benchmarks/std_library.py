"""The standard library's closed-loop tasks (specs/std/*.yaml), in either world, many seeds.

    python benchmarks/std_library.py --world pybullet --seeds 0-4
    python benchmarks/std_library.py --world kinematic --seeds 0-9 --task handover

Prints one line per run (success, reason when not, completion time, path violations) and a
success count per task; the tests run the same specs at seeds 0-1 (tests/mpc/
test_std_library.py, tests/backends/test_pybullet_std.py). Runs stop the world for every
cycle (the frozen clock), so success does not depend on the machine; the wall time printed
does.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import load_spec
from gocmpc.sweep.grid import parse_seeds

STD = Path(__file__).resolve().parents[1] / "specs" / "std"


def _world(name: str, seed: int):
    if name == "kinematic":
        from gocmpc.backends.kinematic import KinematicWorld

        return KinematicWorld(seed=seed)
    from gocmpc.backends.pybullet.backend import PyBulletBackend

    return PyBulletBackend(seed=seed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", default="kinematic", choices=["kinematic", "pybullet"])
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--task", action="append", help="name in specs/std/ (default: all)")
    ap.add_argument("--time-limit", type=float, default=40.0)
    args = ap.parse_args()
    tasks = args.task or sorted(p.stem for p in STD.glob("*.yaml"))
    totals: dict[str, list[int]] = {}
    for task in tasks:
        goc = compile_spec(load_spec(STD / f"{task}.yaml"))
        for seed in parse_seeds(args.seeds):
            t0 = time.perf_counter()
            r = run_episode(goc, _world(args.world, seed), seed=seed,
                            time_limit=args.time_limit)
            wall = time.perf_counter() - t0
            ok = totals.setdefault(task, [0, 0])
            ok[0] += r.success
            ok[1] += 1
            why = "" if r.success else " - " + r.reason.splitlines()[0][:160]
            print(f"{task} seed {seed}: {'ok' if r.success else 'FAIL'} done "
                  f"{r.completion_time:.1f} s, {len(r.path_violations)} path violations, "
                  f"wall {wall:.0f} s{why}", flush=True)
    print(f"\nworld {args.world}, seeds {args.seeds}")
    for task, (ok, n) in totals.items():
        print(f"{task}: {ok}/{n}")


if __name__ == "__main__":
    main()
