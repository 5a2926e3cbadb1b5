"""Time the timing solver and the horizon QP at realistic sizes (mean / max ms over cycles).

Run: ``python benchmarks/bench_qp.py``. Not a test: numbers depend on the machine.
"""

from __future__ import annotations

import time

import numpy as np

from gocmpc.solvers.horizon import HorizonLimits, HorizonProblem
from gocmpc.solvers.timing import AgentPath, TimingConstraint, TimingSolver


def _report(name: str, times: list[float], extra: str = "") -> None:
    ms = np.asarray(times) * 1e3
    print(f"{name:<40} mean {ms.mean():7.2f} ms   max {ms.max():7.2f} ms   {extra}")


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
    solver = TimingSolver()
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


def bench_horizon(agents: int, dim: int, steps: int, cycles: int = 50, dt: float = 0.05) -> None:
    problem = HorizonProblem(agents, dim, steps, dt)
    limits = HorizonLimits(
        max_speed=np.full(agents, 1.0),
        max_accel=np.full(agents, 5.0),
        lower=np.full((agents, 3), -2.0),
        upper=np.full((agents, 3), 2.0),
        reach_centres=np.zeros((agents, 3)),
        reach_radii=np.full(agents, 1.5),
        min_distance=0.15,
    )
    angle = np.linspace(0, 2 * np.pi, agents, endpoint=False)
    x = np.zeros((agents, dim))
    x[:, 0], x[:, 1] = 0.6 * np.cos(angle), 0.6 * np.sin(angle)
    v = np.zeros((agents, dim))
    times, statuses, t = [], set(), 0.0
    for _ in range(cycles):
        ts = t + dt * np.arange(1, steps + 1)
        ref = np.zeros((agents, steps, dim))
        # Every agent heads through the centre to the opposite side: many close pairs.
        s = np.clip(ts / 2.0, 0.0, 1.0)[None, :]
        ref[:, :, 0] = 0.6 * np.cos(angle)[:, None] * (1 - 2 * s)
        ref[:, :, 1] = 0.6 * np.sin(angle)[:, None] * (1 - 2 * s)
        result = problem.solve(x, v, ref, limits)
        times.append(result.solve_time)
        statuses.add(result.status.value)
        x, v, t = result.positions[:, 0], result.velocities[:, 0], t + dt
    _report(
        f"horizon {agents} agents, d={dim}, H={steps}",
        times,
        f"statuses {sorted(statuses)}",
    )


def main() -> None:
    start = time.perf_counter()
    bench_timing(2, 4)
    bench_timing(4, 8)
    bench_timing(6, 10)
    bench_horizon(2, 3, 10)
    bench_horizon(2, 6, 10)
    bench_horizon(4, 6, 10)
    bench_horizon(6, 6, 20)
    print(f"total {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
