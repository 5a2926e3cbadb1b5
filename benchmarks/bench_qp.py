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
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from gocmpc.solvers.horizon import HorizonLimits, HorizonProblem, HorizonWeights
from gocmpc.solvers.timing import AgentPath, TimingConstraint, TimingSettings, TimingSolver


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
    problem = HorizonProblem(agents, dim, steps, dt, **options)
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer cycles")
    args = parser.parse_args()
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
