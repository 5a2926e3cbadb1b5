"""Time the timing solver and the horizon QP at the controller's sizes (per-call ms).

Run: ``python benchmarks/bench_qp.py`` (``--quick`` for fewer cycles). Not a test: numbers
depend on the machine and on its load, so the 1-minute load average is printed too; compare
medians when the machine is busy (a preempted call inflates the mean and the max).

Timing: agents x waypoints with ordering and synchronisation constraints between
neighbours, warm-started from the previous result as the controller does. Horizon: the
controller's configuration (d = 6 = xyz + roll/pitch/yaw, dt = 0.05 s, smoothness 1e-6,
angular limits, 0.12 m separation, reach balls) in two closed-loop scenarios: ``apart``
(each agent moves in its own area: pair rows inactive) and ``crossing`` (every agent heads
through the centre to the opposite side: many close pairs, the worst case).

``--relaxed SPEC`` records every relaxed (slack) horizon QP of one kinematic closed-loop
episode of ``specs/SPEC.yaml`` (seed 0, frozen clock) and times each again with proxsuite's
dense and sparse back ends from a fresh workspace (best of three): the measurement behind
the horizon's choice of back end for its relaxed QPs.

``--factorisation SPEC`` records every dense horizon QP of one kinematic closed-loop episode
(seed 0, frozen clock) and replays them, in order and through workspaces as the solver uses
them, with each of proxsuite's dense factorisations (automatic, primal-dual, primal):
CPU time, iterations, QPs rejected and the largest difference between the answers.

``--solvers SPEC`` (``--seed N``) records every dense horizon QP of one kinematic closed-loop
episode (frozen clock) and replays them in order, warm-started as recorded, with proxsuite
(through workspaces, primal-dual) and with DAQP: per block size the mean and slowest CPU
time, iterations, QPs rejected and the largest difference between the two answers: the
measurement behind ``HorizonSettings.dense_solver``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from gocmpc.ir.settings import HorizonSettings, TimingSettings
from gocmpc.solvers.horizon import HorizonLimits, HorizonProblem, HorizonWeights
from gocmpc.solvers.timing import AgentPath, TimingConstraint, TimingSolver


def _report(name: str, times: list[float], extra: str = "") -> None:
    ms = np.asarray(times) * 1e3
    print(
        f"{name:<44} mean {ms.mean():7.2f}  median {np.median(ms):7.2f}  max {ms.max():8.2f} ms"
        f"   {extra}"
    )


def bench_timing(agents: int, waypoints: int, cycles: int = 30, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    paths = [
        AgentPath(
            f"r{j}",
            rng.uniform(-0.5, 0.5, 3),
            rng.uniform(-0.1, 0.1, 3),
            rng.uniform(-0.6, 0.6, (waypoints, 3)),
            1.0,
            3.0,
        )
        for j in range(agents)
    ]
    cons = []
    for j in range(agents - 1):
        cons.append(TimingConstraint("le", f"r{j}", 0, f"r{j + 1}", 1))
        cons.append(TimingConstraint("eq", f"r{j}", waypoints - 1, f"r{j + 1}", waypoints - 1))
    solver = TimingSolver(TimingSettings(time_weight=1.0, accel_weight=0.01))
    cold = solver.solve(paths, cons)
    times, result = [], cold
    for _ in range(cycles):
        result = solver.solve(paths, cons, warm=result)
        times.append(result.solve_time)
    _report(
        f"timing {agents} agents x {waypoints} waypoints",
        times,
        f"cold {cold.solve_time * 1e3:.2f} ms, status {result.status.value}",
    )


def bench_horizon(
    agents: int, steps: int, scenario: str, cycles: int = 60, dt: float = 0.05, **options
) -> None:
    dim = 6
    problem = HorizonProblem(agents, dim, steps, dt, HorizonSettings(**options))
    angle = np.linspace(0, 2 * np.pi, agents, endpoint=False)
    bases = np.zeros((agents, 3))
    bases[:, 0], bases[:, 1] = 0.9 * np.cos(angle), 0.9 * np.sin(angle)
    limits = HorizonLimits(
        max_speed=np.full(agents, 1.0),
        max_accel=np.full(agents, 5.0),
        lower=bases - 1.2,
        upper=bases + 1.2,
        reach_centres=bases,
        reach_radii=np.full(agents, 1.2),
        min_distance=0.12,
        max_angular_speed=np.full(agents, 2.0),
        max_angular_accel=np.full(agents, 8.0),
    )
    weights = HorizonWeights(tracking=1.0, smoothness=1e-6)
    x = np.zeros((agents, dim))
    x[:, :2] = 0.6 * bases[:, :2]
    x[:, 2] = 0.2
    v = np.zeros((agents, dim))
    start = x.copy()
    times, statuses, solves, t = [], set(), [], 0.0
    for _ in range(cycles):
        ts = t + dt * np.arange(1, steps + 1)
        ref = np.repeat(start[:, None], steps, axis=1)
        if scenario == "crossing":
            s = np.clip(ts / 2.0, 0.0, 1.0)[None, :]
            ref[:, :, 0] = 0.6 * np.cos(angle)[:, None] * (1 - 2 * s)
            ref[:, :, 1] = 0.6 * np.sin(angle)[:, None] * (1 - 2 * s)
        else:  # apart: circles of 0.2 m around each start, yaw turning
            phase = 2.0 * ts[None, :] + angle[:, None]
            ref[:, :, 0] += 0.2 * np.cos(phase)
            ref[:, :, 1] += 0.2 * np.sin(phase)
        ref[:, :, 5] = np.sin(ts)[None, :]
        result = problem.solve(x, v, ref, limits, weights)
        times.append(result.solve_time)
        statuses.add(result.status.value)
        solves.append(result.qp_solves)
        x, v, t = result.positions[:, 0], result.velocities[:, 0], t + dt
    _report(
        f"horizon {agents} agents, H={steps}, {scenario}",
        times,
        f"QPs/cycle {np.mean(solves):.1f}, statuses {sorted(statuses)}",
    )


def _horizon_qps(spec: str, seed: int) -> list[tuple]:
    """Every horizon QP one kinematic closed-loop episode of ``specs/SPEC.yaml`` solves (frozen
    clock), as the arguments of ``HorizonProblem._run_qp`` (the solver first)."""
    from gocmpc.backends import registry
    from gocmpc.ir.compile import compile_spec
    from gocmpc.mpc.runner import run_episode
    from gocmpc.spec.loader import load_spec

    caught = []
    original = HorizonProblem._run_qp

    def record(self, *args):
        caught.append((self, *args))
        return original(self, *args)

    HorizonProblem._run_qp = record
    try:
        goc = compile_spec(load_spec(f"specs/{spec}.yaml"))
        run_episode(goc, registry.create("kinematic"), seed=seed)
    finally:
        HorizonProblem._run_qp = original
    return caught


def bench_relaxed(spec: str, seed: int = 0) -> None:
    """Dense vs sparse proxsuite on the relaxed QPs a closed-loop episode solves."""
    import scipy.sparse as sp

    from gocmpc.solvers.qp import QpProblem, QpWorkspaces

    caught = [(self._qp_settings(True, cap), hess, grad, rows, lo, hi, box_lo, box_hi, start)
              for self, key, hess, grad, rows, lo, hi, box_lo, box_hi, start, is_sparse, cap
              in _horizon_qps(spec, seed) if key[0] == "relaxed"]
    by_size: dict[int, list[list[float]]] = {}
    for settings, hess, grad, rows, lo, hi, box_lo, box_hi, start in caught:
        dense_h = hess.toarray() if sp.issparse(hess) else hess
        dense_a = rows.toarray() if sp.issparse(rows) else rows
        best = []
        for is_sparse in (False, True):
            h, a = (sp.csc_matrix(np.triu(dense_h)), sp.csc_matrix(dense_a)) if is_sparse \
                else (dense_h, dense_a)
            problem = QpProblem(h, grad, a, lo, hi, box_lo=box_lo, box_hi=box_hi,
                                is_sparse=is_sparse)
            times = []
            for _ in range(3):
                t = time.perf_counter()
                result = QpWorkspaces().solve(("bench",), problem, settings, start)
                times.append(time.perf_counter() - t)
            best += [min(times), result.iterations, result.x is not None]
        by_size.setdefault(grad.size, []).append(best)
    print(f"{spec}: {len(caught)} relaxed horizon QPs")
    for n, pairs in sorted(by_size.items()):
        ms = 1e3 * np.asarray(pairs)
        runs = np.asarray(pairs)
        ms = 1e3 * runs[:, [0, 3]]
        print(f"  {n:4d} variables x{len(pairs):3d}: dense {ms[:, 0].mean():7.2f} ms "
              f"{runs[:, 1].mean():6.0f} it {runs[:, 2].mean():4.0%} solved | sparse "
              f"{ms[:, 1].mean():7.2f} ms {runs[:, 4].mean():6.0f} it {runs[:, 5].mean():4.0%} "
              "solved (means of best-of-3)")


def bench_factorisation(spec: str, seed: int = 0) -> None:
    """proxsuite's dense factorisations on the dense horizon QPs of an episode."""
    import dataclasses

    from gocmpc.solvers.qp import QpProblem, QpWorkspaces

    caught = [(key, self._qp_settings(key[0] == "relaxed", cap),
               QpProblem(hess, grad, rows, lo, hi, box_lo=box_lo, box_hi=box_hi), start)
              for self, key, hess, grad, rows, lo, hi, box_lo, box_hi, start, is_sparse, cap
              in _horizon_qps(spec, seed) if not is_sparse]
    answers = {}
    print(f"{spec}: {len(caught)} dense horizon QPs")
    for backend in ("automatic", "primal_dual", "primal"):
        spaces, xs, rejected = QpWorkspaces(), [], 0
        t = time.process_time()
        for key, settings, problem, start in caught:
            result = spaces.solve(key, problem,
                                  dataclasses.replace(settings, dense_backend=backend), start)
            rejected += result.x is None
            xs.append(result.x)
        cpu = time.process_time() - t
        answers[backend] = xs
        pairs = zip(xs, answers["automatic"], strict=True)
        diff = max((float(np.abs(a - b).max()) for a, b in pairs
                    if a is not None and b is not None), default=0.0)
        print(f"  {backend:<12} CPU {cpu * 1e3:8.1f} ms  iterations {spaces.iterations:7d}  "
              f"rejected {rejected:3d}  max |x - automatic| {diff:.1e}")


def bench_solvers(spec: str, seed: int = 0) -> None:
    """proxsuite and DAQP on the dense horizon QPs of an episode, per block size."""
    import dataclasses

    from gocmpc.solvers.qp import QpProblem, QpWorkspaces

    caught = [(key, self._qp_settings(key[0] == "relaxed", cap),
               QpProblem(hess, grad, rows, lo, hi, box_lo=box_lo, box_hi=box_hi), start)
              for self, key, hess, grad, rows, lo, hi, box_lo, box_hi, start, is_sparse, cap
              in _horizon_qps(spec, seed) if not is_sparse]
    print(f"{spec} seed {seed}: {len(caught)} dense horizon QPs")
    runs = {}
    for solver in ("proxsuite", "daqp"):
        spaces, rows = QpWorkspaces(), []
        for key, settings, problem, start in caught:
            chosen = dataclasses.replace(settings, solver=solver)
            t = time.thread_time()
            result = spaces.solve(key, problem, chosen, start)
            rows.append((problem.grad.size, time.thread_time() - t, result.iterations,
                         result.x))
        runs[solver] = rows
    for n in sorted({r[0] for r in runs["daqp"]}):
        line = f"  {n:4d} variables x{sum(r[0] == n for r in runs['daqp']):4d}:"
        for solver, rows in runs.items():
            mine = [r for r in rows if r[0] == n]
            ms = 1e3 * np.array([r[1] for r in mine])
            line += (f" | {solver} {ms.mean():6.3f} ms mean {ms.max():7.3f} max "
                     f"{np.mean([r[2] for r in mine]):5.1f} it "
                     f"{sum(r[3] is None for r in mine):3d} rejected")
        pairs = [(a[3], b[3]) for a, b in zip(runs["proxsuite"], runs["daqp"], strict=True)
                 if a[0] == n and a[3] is not None and b[3] is not None]
        diff = max((float(np.abs(a - b).max()) for a, b in pairs), default=0.0)
        print(line + f" | max |x difference| {diff:.1e} m")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer cycles")
    parser.add_argument("--relaxed", metavar="SPEC", action="append",
                        help="dense vs sparse on the relaxed QPs of an episode (repeatable)")
    parser.add_argument("--factorisation", metavar="SPEC", action="append",
                        help="proxsuite's dense factorisations on an episode's horizon QPs "
                             "(repeatable)")
    parser.add_argument("--solvers", metavar="SPEC", action="append",
                        help="proxsuite and DAQP on an episode's dense horizon QPs (repeatable)")
    parser.add_argument("--seed", type=int, default=0, help="the episode's seed (--solvers)")
    args = parser.parse_args()
    if args.solvers:
        print(f"load average (1 min) {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
        for spec in args.solvers:
            bench_solvers(spec, args.seed)
        return
    if args.factorisation:
        for spec in args.factorisation:
            bench_factorisation(spec)
        return
    if args.relaxed:
        print(f"load average (1 min) {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
        for spec in args.relaxed:
            bench_relaxed(spec)
        return
    cycles = 20 if args.quick else 60
    start = time.perf_counter()
    print(f"load average (1 min) {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    for agents, waypoints in ((2, 5), (4, 15), (6, 20)):
        bench_timing(agents, waypoints, cycles=cycles // 2)
    for agents, steps in ((2, 10), (4, 10), (6, 10), (6, 20)):
        for scenario in ("apart", "crossing"):
            bench_horizon(agents, steps, scenario, cycles=cycles)
    print(f"total {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
