"""Time the body model at the controller's sizes: per agent per control cycle, in ms.

Run: ``python benchmarks/bench_geometry.py`` (``--quick`` for fewer repetitions). Not a test:
numbers depend on the machine and its load, so the 1-minute load average is printed; compare
medians on a busy machine. ``cpu`` is the process's CPU time per call (``time.process_time``),
which other processes inflate much less than wall-clock time; BLAS is single-threaded, as in
the CLI, so the two agree on a quiet machine.

What the horizon QP needs every cycle for each UR5e agent over H = 10 steps: joints for the
planned TCP poses (``joints_for``: closed-form IK chained step to step), the capsules there
(``at_joints``) and their endpoint Jacobians wrt the TCP position (``endpoint_jacobians``),
separately, as one ``linearise`` call, and for two arms in one ``linearise_all`` call;
plus the all-pairs clearance of two arms over the horizon and of one arm to 8 boxes and the
table (``pairwise_clearance``, ``scene_clearance``).
"""

from __future__ import annotations

import argparse
import os
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import ur_analytic_ik  # noqa: E402

from gocmpc.geometry.bodies import UR5eBody, linearise_all  # noqa: E402
from gocmpc.geometry.clearance import Box, pairwise_clearance, scene_clearance  # noqa: E402
from gocmpc.geometry.ur5e import pose_matrix  # noqa: E402
from gocmpc.ir.scene import AgentInfo  # noqa: E402

LEFT = AgentInfo("left", "ur5e", (0.0, -0.5, 0.0, 0.0, 0.0, 0.0), "pose", (0.4, -0.2, 0.2),
                 0.5, 1.0, 0.85)
RIGHT = AgentInfo("right", "ur5e", (0.0, 0.5, 0.0, 0.0, 0.0, 0.0), "pose", (0.4, 0.2, 0.2),
                  0.5, 1.0, 0.85)


def _time(fun, repeat: int) -> tuple[np.ndarray, float]:
    """Wall-clock ms of each call (repeat,) and the mean CPU ms per call."""
    fun()  # warm up
    out = []
    cpu0 = time.process_time()
    for _ in range(repeat):
        t = time.perf_counter()
        fun()
        out.append(time.perf_counter() - t)
    return np.asarray(out) * 1e3, (time.process_time() - cpu0) / repeat * 1e3


def _report(name: str, timing: tuple[np.ndarray, float]) -> None:
    ms, cpu = timing
    print(f"{name:<46} mean {ms.mean():7.3f}  median {np.median(ms):7.3f}  "
          f"max {ms.max():7.3f}  cpu {cpu:7.3f} ms")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--horizon", type=int, default=10, help="steps H per agent")
    args = parser.parse_args()
    repeat = 50 if args.quick else 400
    h = args.horizon
    print(f"load average (1 min): {os.getloadavg()[0]:.2f}; H = {h}; {repeat} repetitions")
    left, right = UR5eBody(LEFT), UR5eBody(RIGHT)
    ramp = np.linspace(0, 1, h)[:, None]
    pos_l = np.array([0.45, -0.25, 0.25]) + ramp * [0.0, 0.2, -0.1]
    pos_r = np.array([0.45, 0.25, 0.25]) - ramp * [0.0, 0.2, 0.1]
    ang = ramp * [0.5, 0.0, 0.3]
    seed_l = left.kinematics.home_seed(pos_l[0])
    seed_r = right.kinematics.home_seed(pos_r[0])
    q_l = left.joints_for(pos_l, ang, seed_l)
    q_r = right.joints_for(pos_r, ang, seed_r)
    assert np.isfinite(q_l).all() and np.isfinite(q_r).all()

    targets = left.kinematics.base_inv @ np.stack(
        [left.tool_poses(q_l[i:i + 1])[0] for i in range(h)]) @ left._tcp_to_flange
    t_c = _time(lambda: [ur_analytic_ik.ur5e.inverse_kinematics(t) for t in targets], repeat)
    t_ik = _time(lambda: left.joints_for(pos_l, ang, seed_l), repeat)
    t_fk = _time(lambda: left.at_joints(q_l), repeat)
    t_jac = _time(lambda: left.endpoint_jacobians(q_l, ang), repeat)

    def cycle() -> None:
        q = left.joints_for(pos_l, ang, seed_l)
        left.at_joints(q)
        left.endpoint_jacobians(q, ang)

    t_cycle = _time(cycle, repeat)
    t_lin = _time(lambda: left.linearise(pos_l, ang, seed_l), repeat)
    _report(f"  of which ur_analytic_ik alone ({h} calls)", t_c)
    _report(f"joints_for (H={h})", t_ik)
    _report(f"at_joints (H={h}, K={len(left.names)})", t_fk)
    _report(f"endpoint_jacobians (H={h})", t_jac)
    _report("per agent per cycle (the three calls)", t_cycle)
    _report("per agent per cycle (linearise: one FK pass)", t_lin)
    both = [(left, pos_l, ang, seed_l), (right, pos_r, ang, seed_r)]
    _report("2 arms: linearise each", _time(lambda: [b.linearise(p, a, s) for b, p, a, s in both],
                                            repeat))
    _report("2 arms: linearise_all (one stacked FK pass)", _time(lambda: linearise_all(both),
                                                                 repeat))

    bodies = {"left": left.at_joints(q_l), "right": right.at_joints(q_r)}
    _report(f"pairwise_clearance 2 arms (H={h})", _time(lambda: pairwise_clearance(bodies),
                                                        repeat))
    rng = np.random.default_rng(0)
    boxes = [Box(f"b{i}", pose_matrix(rng.uniform([0.3, -0.4, 0.0], [0.7, 0.4, 0.1]),
                                      np.eye(3)), np.full(3, 0.025)) for i in range(8)]
    one = {"left": bodies["left"]}
    _report(f"scene_clearance 1 arm, 8 boxes + table (H={h})",
            _time(lambda: scene_clearance(one, boxes), max(10, repeat // 4)))


if __name__ == "__main__":
    main()
