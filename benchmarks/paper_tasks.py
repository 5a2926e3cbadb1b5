"""Benchmark the paper's tasks: GoC vs the sequence baseline, seeds 0-9, any world.

    python benchmarks/paper_tasks.py --world kinematic --seeds 0-9 --json results.json
    python benchmarks/paper_tasks.py --family 11x4 --seeds 0-4 --planner goc
    python benchmarks/paper_tasks.py --world pybullet --disturbed --seeds 0-9
    python benchmarks/paper_tasks.py --world pybullet --no-collisions --spec swap_blocks
    python benchmarks/paper_tasks.py --clock frozen   # the world waits for every cycle

By default it runs the three paper tasks and the three interaction tasks of issue 10
(``swap_blocks``, ``handover``, ``shared_tower``: the arms work in the same place).

Runs are on the honest clock by default: the world runs on while the tracker computes, the
planners working beside it in a worker process (see :mod:`gocmpc.mpc.runner`), so the
latency columns are what a real cell would see; run with nothing else on the machine when
they are to be published. ``--clock frozen`` stops the world for every cycle instead:
success, path and completion are then the same on any machine (the older tables in
docs/benchmarks.md, and comparisons of behaviour). ``--realtime`` runs the world in
wall-clock time.

Prints a markdown table in the paper's columns (success, max and mean cycle time, total
end-effector path length) plus completion time, command latency (observation to command,
p99 and max over the runs' cycles), plan-expired holds, seconds agents stood waiting for a
plan, per-subproblem means and the collision figures (cycles with an unplanned contact,
deepest contact and smallest arm-to-arm clearance over the seeds, mm; PyBullet with
collisions on unless ``--no-collisions``); the numbers in docs/benchmarks.md come from this
script. Cycle times are wall-clock controller time only (simulation excluded): with planners
beside the tracker they are the tracker's, and the waypoints / timing columns are then the
planners' CPU time per plan (``planner_cpu_mean_s`` in the JSON records). In PyBullet,
pick-and-pour is judged on its liquid as well (at least
80 % of the particles in the target cup); the table's last column gives the mean share that
got there.

``--disturbed`` adds ``block_stacking_disturbed``: block stacking with red knocked out of
the gripper 0.5 s after it is grasped, and green pushed 5 cm aside at 2.0 s (wherever it is
then: on the table, or in a gripper, which then loses it).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

# single-threaded BLAS, as the CLI runs it (see gocmpc_cli/__init__.py): reproducible runs
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from gocmpc.backends import registry  # noqa: E402
from gocmpc.backends.registry import BackendOptions  # noqa: E402
from gocmpc.ir.compile import compile_spec  # noqa: E402
from gocmpc.ir.goc import Disturbance  # noqa: E402
from gocmpc.mpc.runner import CLOCK_ENV, run_episode  # noqa: E402
from gocmpc.spec.families import family_spec  # noqa: E402
from gocmpc.spec.loader import load_spec  # noqa: E402
from gocmpc.sweep.grid import parse_seeds  # noqa: E402

SPECS = Path(__file__).resolve().parents[1] / "specs"
PAPER = ("block_stacking", "pick_and_pour", "cloth_folding")
#: tasks that force the arms to work in the same place (issue 10)
INTERACTION = ("swap_blocks", "handover", "shared_tower")
#: the disturbances of ``block_stacking_disturbed`` (see the module docstring)
DISTURBANCES = (
    Disturbance("knock", "red", None, ("grasp", "red"), 0.5, None, None),
    Disturbance("push", "green", 2.0, None, 0.0, (0.04, -0.03, 0.0), None),
)


def _world(name: str, seed: int, collisions: bool = True):
    return registry.create(name, BackendOptions(seed=seed, agent_collisions=collisions))


def _collision_cells(rows: list[dict]) -> tuple[str, str, str]:
    """Mean contact cycles per run, the deepest contact and the smallest clearance of all
    runs (mm); '-' where the world does not measure them."""
    measured = [r for r in rows if r["contacts"] is not None]
    if not measured:
        return "-", "-", "-"
    clear = [r["min_clearance_m"] for r in measured if r["min_clearance_m"] is not None]
    return (f"{np.mean([r['contacts'] for r in measured]):.1f}",
            f"{1e3 * max(r['max_penetration_m'] for r in measured):.1f}",
            f"{1e3 * min(clear):.1f}" if clear else "-")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", default="kinematic", choices=registry.names(hardware=False))
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--planner", action="append", choices=["goc", "sequence"])
    ap.add_argument("--spec", action="append", help="spec name in specs/ (default: the three)")
    ap.add_argument("--family", action="append", help="stacking family BxA, e.g. 11x4")
    ap.add_argument("--disturbed", action="store_true",
                    help="also block stacking with a knock and a push (module docstring)")
    ap.add_argument("--no-collisions", action="store_true",
                    help="PyBullet, for debugging: agents pass through each other")
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--clock", default=os.environ.get(CLOCK_ENV) or "honest",
                    choices=["honest", "frozen"], help=f"default: honest (${CLOCK_ENV})")
    ap.add_argument("--realtime", action="store_true", help="the world in wall-clock time")
    ap.add_argument("--planners", choices=["sync", "thread", "process"],
                    help="default: sync with --clock frozen, else process")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    if args.clock not in ("honest", "frozen"):  # argparse does not check a default
        ap.error(f"${CLOCK_ENV} is {args.clock!r}: use honest or frozen")
    if args.no_collisions and args.world not in registry.supporting("agent_collisions"):
        ap.error("--no-collisions is for --world "
                 + ", ".join(registry.supporting("agent_collisions")))
    tasks = []
    for name in args.spec or ([] if args.family else PAPER + INTERACTION):
        tasks.append((name, compile_spec(load_spec(SPECS / f"{name}.yaml")), ()))
    if args.disturbed:
        tasks.append(("block_stacking_disturbed",
                      compile_spec(load_spec(SPECS / "block_stacking.yaml")), DISTURBANCES))
    for fam in args.family or []:
        b, a = (int(x) for x in fam.split("x"))
        tasks.append((f"stacking_{b}x{a}",
                      compile_spec(family_spec("stacking", {"blocks": b, "arms": a})), ()))
    planners = args.planner or ["goc", "sequence"]
    clock = "realtime" if args.realtime else args.clock
    mode = args.planners or ("sync" if clock == "frozen" else "process")
    records = []
    for name, goc, disturbances in tasks:
        for planner in planners:
            for seed in parse_seeds(args.seeds):
                t0 = time.perf_counter()
                world = _world(args.world, seed, not args.no_collisions)
                r = run_episode(goc, world, seed=seed, planner=planner,
                                time_limit=args.time_limit, extra_disturbances=disturbances,
                                clock=clock, planners=mode)
                rec = r.summary() | {"spec": name, "wall_s": time.perf_counter() - t0}
                rec["latencies"] = r.latencies  # for percentiles over all runs' cycles
                poured = getattr(world, "last_pour", None)
                if poured is not None:
                    rec["poured_fraction"] = poured.fraction
                records.append(rec)
                note = f", poured {poured.inside}/{poured.total}" if poured is not None else ""
                if rec["contacts"] is not None:
                    note += (f", {rec['contacts']} contact cycles, deepest "
                             f"{rec['max_penetration_m'] * 1e3:.1f} mm")
                print(f"{name} {planner} seed {seed}: {'ok' if r.success else 'FAIL'} "
                      f"({r.reason}{note}) mean {r.cycle_mean * 1e3:.1f} ms, latency p99 "
                      f"{r.latency(99) * 1e3:.1f} max {rec['latency_max_s'] * 1e3:.1f} ms, "
                      f"expired {r.plan_expired}, wall {rec['wall_s']:.0f} s", flush=True)
    print(f"\nmachine: {platform.processor() or platform.machine()}, "
          f"{__import__('os').cpu_count()} cores, python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.1f} at the end; clock {clock}, planners {mode}\n")
    print("| task | planner | success | max cycle (s) | mean cycle (s) | total length (m) "
          "| completion (s) | latency p99 / max (ms) | plan expired | waiting (s) "
          "| waypoints / timing / horizon (ms) | poured "
          "| contact cycles | max penetration (mm) | min clearance (mm) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, _, _ in tasks:
        for planner in planners:
            rs = [r for r in records if r["spec"] == name and r["planner"] == planner]
            ok = [r for r in rs if r["success"]]

            def ms(key: str, rows=rs) -> float:
                # planners beside the tracker: their CPU time per plan, not per cycle
                name = key.removesuffix("_mean_s")
                return 1e3 * float(np.mean([
                    r["planner_cpu_mean_s"].get(name, 0.0) if r["planners"] != "sync" and
                    name != "horizon" else r[key] for r in rows]))

            length = (f"{np.mean([r['path_length_m'] for r in ok]):.2f} ± "
                      f"{np.std([r['path_length_m'] for r in ok]):.2f}") if ok else "-"
            done = f"{np.mean([r['completion_time_s'] for r in ok]):.1f}" if ok else "-"
            shares = [r["poured_fraction"] for r in rs if "poured_fraction" in r]
            poured = f"{100 * np.mean(shares):.0f} %" if shares else "-"
            lat = np.concatenate([r["latencies"] for r in rs]) if rs else np.zeros(1)
            expired = sum(r["plan_expired"] for r in rs)
            waiting = np.mean([sum(r["waiting_s"].values()) for r in rs])
            contacts, depth, clear = _collision_cells(rs)
            print(f"| {name} | {planner} | {len(ok)}/{len(rs)} | "
                  f"{np.mean([r['cycle_max_s'] for r in rs]):.3f} ± "
                  f"{np.std([r['cycle_max_s'] for r in rs]):.3f} | "
                  f"{np.mean([r['cycle_mean_s'] for r in rs]):.3f} ± "
                  f"{np.std([r['cycle_mean_s'] for r in rs]):.3f} | {length} | {done} | "
                  f"{1e3 * np.percentile(lat, 99):.1f} / {1e3 * lat.max():.1f} | {expired} | "
                  f"{waiting:.2f} | {ms('waypoints_mean_s'):.1f} / {ms('timing_mean_s'):.1f} / "
                  f"{ms('horizon_mean_s'):.1f} | {poured} | {contacts} | {depth} | {clear} |")
    if args.json:
        args.json.write_text(json.dumps(records, indent=2) + "\n")


if __name__ == "__main__":
    main()
