"""HorizonProblem: tracking, limits, pair distances, inactive agents, relaxation, fallbacks."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from gocmpc.errors import SolverError
from gocmpc.ir.settings import HorizonSettings
from gocmpc.solvers.horizon import (
    HorizonLimits,
    HorizonProblem,
    HorizonResult,
    HorizonWeights,
)
from gocmpc.solvers.status import SolveStatus

H, DT = 10, 0.05


def _limits(m: int, vmax=1.0, amax=5.0, dmin=0.0, box=2.0, **kw) -> HorizonLimits:
    return HorizonLimits(
        max_speed=np.full(m, vmax),
        max_accel=np.full(m, amax),
        lower=np.full((m, 3), -box),
        upper=np.full((m, 3), box),
        min_distance=dmin,
        **kw,
    )


def _step(result: HorizonResult) -> tuple[np.ndarray, np.ndarray]:
    """Execute the first step of the plan."""
    return result.positions[:, 0].copy(), result.velocities[:, 0].copy()


def _assert_finite(result: HorizonResult, m: int, d: int) -> None:
    assert result.positions.shape == (m, H, d) and result.velocities.shape == (m, H, d)
    assert np.all(np.isfinite(result.positions)) and np.all(np.isfinite(result.velocities))


def test_tracking_a_reachable_reference_converges():
    problem = HorizonProblem(2, 3, H, DT)
    x, v = np.array([[0.0, 0, 0], [1.0, 0, 0]]), np.zeros((2, 3))
    target = np.array([[0.3, 0.2, 0.1], [1.2, 0.3, 0.0]])
    ref = np.repeat(target[:, None], H, axis=1)
    for _ in range(60):
        result = problem.solve(x, v, ref, _limits(2))
        assert result.status is SolveStatus.SOLVED
        x, v = _step(result)
    np.testing.assert_allclose(x, target, atol=1e-4)
    np.testing.assert_allclose(v, 0.0, atol=1e-3)


def test_plan_starts_from_x0_and_velocities_are_differences():
    problem = HorizonProblem(1, 3, H, DT)
    x0, v0 = np.array([[0.1, 0.0, 0.0]]), np.array([[0.2, 0.0, 0.0]])
    ref = np.tile([0.5, 0.0, 0.0], (1, H, 1))
    result = problem.solve(x0, v0, ref, _limits(1))
    full = np.concatenate([x0[:, None], result.positions], axis=1)
    np.testing.assert_allclose(result.velocities, np.diff(full, axis=1) / DT, atol=1e-12)


def test_speed_and_accel_limits_hold_on_the_output():
    vmax, amax = 0.5, 4.0
    problem = HorizonProblem(1, 3, H, DT)
    x, v = np.zeros((1, 3)), np.zeros((1, 3))
    far = np.tile([3.0, 3.0, 3.0], (1, H, 1))  # outside the box too: clipped
    for _ in range(15):
        result = problem.solve(x, v, far, _limits(1, vmax=vmax, amax=amax))
        assert result.status is SolveStatus.SOLVED
        speeds = np.linalg.norm(result.velocities, axis=2)
        assert speeds.max() <= vmax + 1e-5
        vel = np.concatenate([v[:, None], result.velocities], axis=1)
        accel = np.linalg.norm(np.diff(vel, axis=1) / DT, axis=2)
        assert accel.max() <= amax + 1e-3
        assert np.all(result.positions <= 2.0 + 1e-6)
        x, v = _step(result)
    assert speeds.max() > 0.9 * vmax / np.sqrt(3.0)  # it did move at its (per-axis) limit


def test_fast_start_brakes_without_infeasibility():
    # Faster than the limit at the start: the plan must decelerate, not fail.
    problem = HorizonProblem(1, 3, H, DT)
    x0, v0 = np.zeros((1, 3)), np.array([[1.5, 0.0, 0.0]])
    result = problem.solve(x0, v0, np.zeros((1, H, 3)), _limits(1, vmax=1.0, amax=5.0))
    assert result.status is SolveStatus.SOLVED
    speeds = np.linalg.norm(result.velocities, axis=2)[0]
    assert speeds[-1] <= 1.0 + 1e-6
    assert np.all(np.diff(speeds[: int(0.5 / (5.0 / np.sqrt(3) * DT))]) <= 1e-9)


def test_crossing_references_keep_min_distance():
    dmin = 0.3
    problem = HorizonProblem(2, 3, H, DT)
    x, v = np.array([[-0.5, 0.01, 0.0], [0.5, -0.01, 0.0]]), np.zeros((2, 3))
    t, closest = 0.0, np.inf
    for _ in range(70):
        s = np.clip(-0.5 + 0.5 * (t + DT * np.arange(1, H + 1)), -0.5, 0.5)
        ref = np.zeros((2, H, 3))
        ref[0, :, 0], ref[1, :, 0] = s, -s  # straight through each other
        ref[0, :, 1], ref[1, :, 1] = 0.01, -0.01
        result = problem.solve(x, v, ref, _limits(2, dmin=dmin))
        assert result.status is SolveStatus.SOLVED
        gaps = np.linalg.norm(result.positions[0] - result.positions[1], axis=1)
        closest = min(closest, gaps.min())
        x, v = _step(result)
        t += DT
    assert closest >= dmin - 1e-4
    assert x[0, 0] > 0.4 and x[1, 0] < -0.4  # and they did get past each other


def test_reach_ball_is_respected_along_the_reference_direction():
    problem = HorizonProblem(1, 3, H, DT)
    limits = _limits(1, reach_centres=np.zeros((1, 3)), reach_radii=np.array([0.5]))
    x, v = np.array([[0.4, 0.0, 0.0]]), np.zeros((1, 3))
    ref = np.tile([1.0, 0.0, 0.0], (1, H, 1))
    for _ in range(30):
        result = problem.solve(x, v, ref, limits)
        assert result.status is SolveStatus.SOLVED
        assert np.linalg.norm(result.positions[0], axis=1).max() <= 0.5 + 1e-5
        x, v = _step(result)
    assert x[0, 0] == pytest.approx(0.5, abs=1e-3)


def test_inactive_agent_is_held_still_and_avoided():
    problem = HorizonProblem(2, 4, H, DT)
    x = np.array([[0.0, 0.0, 0.0, 0.3], [0.25, 0.0, 0.0, -0.2]])
    ref = np.zeros((2, H, 4))
    ref[0, :, 0] = 0.5  # agent 0 wants to go through agent 1
    ref[1, :, 0] = -1.0  # ignored: agent 1 is inactive
    result = problem.solve(
        x, np.zeros((2, 4)), ref, _limits(2, dmin=0.2), active=np.array([True, False])
    )
    assert result.status is SolveStatus.SOLVED
    np.testing.assert_allclose(result.positions[1], np.repeat(x[1:], H, axis=0))
    np.testing.assert_allclose(result.velocities[1], 0.0)
    gaps = np.linalg.norm(result.positions[0, :, :3] - x[1, :3], axis=1)
    assert gaps.min() >= 0.2 - 1e-5


def test_angle_axes_track_and_respect_angular_limits():
    problem = HorizonProblem(1, 4, H, DT)
    limits = _limits(1, max_angular_speed=np.array([1.0]), max_angular_accel=np.array([10.0]))
    ref = np.zeros((1, H, 4))
    ref[0, :, 3] = 2.0
    result = problem.solve(np.zeros((1, 4)), np.zeros((1, 4)), ref, limits)
    assert result.status is SolveStatus.SOLVED
    assert np.abs(result.velocities[0, :, 3]).max() <= 1.0 + 1e-5
    assert result.positions[0, -1, 3] > 0.2


def test_start_outside_box_still_returns_a_finite_relaxed_plan():
    problem = HorizonProblem(2, 3, H, DT)
    x = np.array([[2.5, 0.0, 0.0], [1.0, 0.0, 0.0]])
    result = problem.solve(x, np.zeros((2, 3)), np.zeros((2, H, 3)), _limits(2, vmax=1.0))
    assert result.status is SolveStatus.SOLVED_INACCURATE
    _assert_finite(result, 2, 3)
    assert result.max_violation > 0.0
    # It heads back into the box at its speed limit.
    assert np.all(np.diff(result.positions[0, :, 0]) < 0.0)
    assert np.linalg.norm(result.velocities, axis=2).max() <= 1.0 + 1e-4


def test_agents_starting_too_close_are_pushed_apart():
    # 25 cm inside the margin, at rest: more than the acceleration can give back in the
    # horizon, so the recovery asks for what the limits allow and the hard QP solves it
    problem = HorizonProblem(2, 3, H, DT)
    x = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0]])
    result = problem.solve(x, np.zeros((2, 3)), np.repeat(x[:, None], H, 1), _limits(2, dmin=0.3))
    assert result.status is SolveStatus.SOLVED  # not the relaxed QP (SOLVED_INACCURATE)
    _assert_finite(result, 2, 3)
    gaps = np.linalg.norm(result.positions[0] - result.positions[1], axis=1)
    assert np.all(np.diff(gaps) > 0) and gaps[0] > 0.05


def test_agents_starting_at_one_point_separate_in_the_hard_qp():
    # two tool points at one spot (the fake UR5e rig's start): the pair's normal falls
    # back to the reference's, and the recovery stays within what an arm at rest can do
    problem = HorizonProblem(2, 3, H, DT)
    x = np.zeros((2, 3))
    ref = np.repeat(x[:, None], H, 1)
    ref[0, :, 0], ref[1, :, 0] = -0.2, 0.2
    result = problem.solve(x, np.zeros((2, 3)), ref, _limits(2, dmin=0.12))
    assert result.status is SolveStatus.SOLVED  # not the relaxed QP (SOLVED_INACCURATE)
    gaps = np.linalg.norm(result.positions[0] - result.positions[1], axis=1)
    assert np.all(np.diff(gaps) > 0) and gaps[0] > 0.0


def test_braking_plan_when_proxsuite_fails(monkeypatch):
    problem = HorizonProblem(1, 3, H, DT)
    monkeypatch.setattr(problem, "_solve_hard", lambda *a: (None, 0))
    monkeypatch.setattr(problem, "_solve_relaxed", lambda *a: (None, 0))
    v0 = np.array([[0.5, 0.0, 0.0]])
    result = problem.solve(np.zeros((1, 3)), v0, np.zeros((1, H, 3)), _limits(1, amax=5.0))
    assert result.status is SolveStatus.FAILED
    _assert_finite(result, 1, 3)
    speeds = result.velocities[0, :, 0]
    np.testing.assert_allclose(speeds[:3], [0.25, 0.0, 0.0], atol=1e-12)


def test_warm_start_reproduces_the_steady_plan():
    problem = HorizonProblem(1, 3, H, DT)
    ref = np.tile([0.2, 0.0, 0.0], (1, H, 1))
    first = problem.solve(np.zeros((1, 3)), np.zeros((1, 3)), ref, _limits(1))
    again = problem.solve(np.zeros((1, 3)), np.zeros((1, 3)), ref, _limits(1))
    np.testing.assert_allclose(again.positions, first.positions, atol=1e-5)
    problem.reset()
    cold = problem.solve(np.zeros((1, 3)), np.zeros((1, 3)), ref, _limits(1))
    np.testing.assert_allclose(cold.positions, first.positions, atol=1e-5)


def test_bad_input_raises_solver_error():
    problem = HorizonProblem(2, 3, H, DT)
    with pytest.raises(SolverError):
        problem.solve(np.zeros((3, 3)), np.zeros((2, 3)), np.zeros((2, H, 3)), _limits(2))
    with pytest.raises(SolverError):
        problem.solve(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, H - 1, 3)), _limits(2))
    with pytest.raises(SolverError):
        problem.solve(
            np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, H, 3)), _limits(2),
            HorizonWeights(tracking=0.0),
        )  # fmt: skip
    with pytest.raises(SolverError):
        HorizonProblem(1, 2, H, DT)


def test_start_that_cannot_brake_inside_the_box_is_relaxed_not_failed():
    # 3 m/s towards a wall 0.1 m away: no plan stays in the box, the relaxed QP still plans.
    problem = HorizonProblem(1, 3, H, DT)
    x0, v0 = np.array([[1.9, 0.0, 0.0]]), np.array([[3.0, 0.0, 0.0]])
    result = problem.solve(x0, v0, np.zeros((1, H, 3)), _limits(1, vmax=3.0, amax=5.0))
    assert result.status is SolveStatus.SOLVED_INACCURATE
    _assert_finite(result, 1, 3)
    vel = np.concatenate([v0[:, None], result.velocities], axis=1)
    assert np.abs(np.diff(vel, axis=1) / DT).max() <= 5.0 / np.sqrt(3.0) + 1e-3
    assert result.velocities[0, -1, 0] < result.velocities[0, 0, 0]  # it is braking


# ---------------------------------------------------------------- decomposition (differential)
def _both(m, d, **kw) -> tuple[HorizonProblem, HorizonProblem]:
    return (HorizonProblem(m, d, H, DT, HorizonSettings(**kw)),
            HorizonProblem(m, d, H, DT, HorizonSettings(decompose=False)))


def _assert_same(a: HorizonResult, b: HorizonResult, atol=1e-4) -> None:
    assert a.status is b.status
    np.testing.assert_allclose(a.positions, b.positions, atol=atol)


def test_unconstrained_plan_needs_no_qp_and_equals_the_coupled_qp():
    fast, full = _both(2, 6)
    x = np.array([[0.0, 0, 0, 0, 0, 0], [1.0, 0, 0, 0, 0, 0]])
    ref = np.repeat(x[:, None], H, axis=1) + 0.001 * np.arange(1, H + 1)[None, :, None]
    limits = _limits(2, dmin=0.2, max_angular_speed=np.full(2, 2.0))
    a = fast.solve(x, np.zeros((2, 6)), ref, limits)
    b = full.solve(x, np.zeros((2, 6)), ref, limits)
    assert a.qp_solves == 0 and b.qp_solves == 1
    _assert_same(a, b)


def test_decomposed_equals_coupled_over_a_closed_loop():
    # Two agents, 6 axes, far apart: speed, accel, angular and reach limits all bind at times.
    fast, full = _both(2, 6)
    limits = _limits(
        2, vmax=0.8, amax=3.0, dmin=0.12, reach_centres=np.array([[0.0, 0, 0], [2.0, 0, 0]]),
        reach_radii=np.array([0.6, 0.6]), max_angular_speed=np.full(2, 1.0),
        max_angular_accel=np.full(2, 6.0),
    )  # fmt: skip
    x = np.array([[0.0, 0, 0.2, 0, 0, 0], [2.0, 0, 0.2, 0, 0, 0]])
    v = np.zeros((2, 6))
    goal = np.array([[0.9, 0.4, 0.2, 1.0, -0.5, 2.0], [1.5, -0.3, 0.5, -1.0, 0.3, 0.0]])
    for _ in range(25):
        ref = np.repeat(goal[:, None], H, axis=1)
        a = fast.solve(x, v, ref, limits)
        b = full.solve(x, v, ref, limits)
        _assert_same(a, b)
        assert a.status is SolveStatus.SOLVED
        x, v = _step(b)
    direction = goal[0, :3] / np.linalg.norm(goal[0, :3])
    assert x[0, :3] @ direction == pytest.approx(0.6, abs=1e-4)  # the reach half-space bound


def test_pair_missed_by_the_screen_is_added_and_kept():
    # Agent 1 comes in too fast to stop; the unconstrained plan stops it in time, so the pair
    # is not screened in, but the speed/accel-limited plan would come too close: the pair
    # rows are added after the fact and agent 0 has to make room.
    fast, full = _both(2, 3, pair_margin=0.0)
    limits = _limits(2, vmax=1.0, amax=2.0, dmin=0.3)
    x = np.array([[0.0, 0, 0], [0.5, 0, 0]])
    v = np.array([[0.0, 0, 0], [-0.8, 0, 0]])
    ref = np.repeat(x[:, None], H, axis=1)
    a = fast.solve(x, v, ref, limits)
    b = full.solve(x, v, ref, limits)
    _assert_same(a, b)
    assert a.status is SolveStatus.SOLVED
    gaps = np.linalg.norm(a.positions[0] - a.positions[1], axis=1)
    assert gaps.min() >= 0.3 - 1e-5
    assert a.positions[0, -1, 0] < -0.01  # agent 0 moved away


def test_decomposed_equals_coupled_with_crossing_agents_and_an_inactive_one():
    fast, full = _both(3, 4)
    limits = _limits(3, dmin=0.25)
    x = np.array([[-0.5, 0.01, 0, 0], [0.5, -0.01, 0, 0], [0.0, 0.3, 0, 0.5]])
    v = np.zeros((3, 4))
    active = np.array([True, True, False])
    t = 0.0
    for _ in range(30):
        s = np.clip(-0.5 + 0.5 * (t + DT * np.arange(1, H + 1)), -0.5, 0.5)
        ref = np.zeros((3, H, 4))
        ref[0, :, 0], ref[1, :, 0] = s, -s
        ref[0, :, 1], ref[1, :, 1] = 0.01, 0.15  # agent 1 passes near the parked agent 2
        ref[:, :, 3] = 1.0
        a = fast.solve(x, v, ref, limits, active=active)
        b = full.solve(x, v, ref, limits, active=active)
        _assert_same(a, b)
        pos = a.positions[:, :, :3]
        for i, j in ((0, 1), (0, 2), (1, 2)):
            assert np.linalg.norm(pos[i] - pos[j], axis=1).min() >= 0.25 - 1e-5
        x, v, t = a.positions[:, 0].copy(), a.velocities[:, 0].copy(), t + DT
    np.testing.assert_allclose(x[2], [0.0, 0.3, 0, 0.5])


def test_sparse_blocks_match_dense_blocks():
    dense, sparse_ = HorizonProblem(2, 3, H, DT), HorizonProblem(2, 3, H, DT, HorizonSettings(dense_max=0))
    limits = _limits(2, dmin=0.3)
    x = np.array([[-0.3, 0.0, 0.0], [0.3, 0.02, 0.0]])
    ref = np.repeat(x[::-1, None], H, axis=1)  # swap places: the pair binds
    a = dense.solve(x, np.zeros((2, 3)), ref, limits)
    b = sparse_.solve(x, np.zeros((2, 3)), ref, limits)
    _assert_same(a, b)


def test_relaxation_stays_inside_the_block_that_needs_it():
    # Agent 0 starts outside the box; agent 1, far away, is planned exactly as if alone.
    problem = HorizonProblem(2, 3, H, DT)
    alone = HorizonProblem(1, 3, H, DT)
    x = np.array([[2.5, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    ref = np.repeat(np.array([[2.5, 0, 0], [-0.5, 0.2, 0]])[:, None], H, axis=1)
    result = problem.solve(x, np.zeros((2, 3)), ref, _limits(2, dmin=0.2))
    single = alone.solve(x[1:], np.zeros((1, 3)), ref[1:], _limits(1))
    assert result.status is SolveStatus.SOLVED_INACCURATE
    np.testing.assert_allclose(result.positions[1], single.positions[0], atol=1e-6)


def test_a_start_inside_a_pair_margin_is_owed_back_by_the_hard_qp():
    # 5 cm inside a 0.25 m pair distance, both agents asked to stay put: no slack QP, the
    # plan gives back ``recovery`` of what is owed per step, and in closed loop the gap only grows
    problem = HorizonProblem(2, 3, H, DT)
    x, v = np.array([[-0.1, 0.0, 0.0], [0.1, 0.0, 0.0]]), np.zeros((2, 3))
    ref = np.repeat(x[:, None], H, axis=1)
    limits = _limits(2, dmin=0.25)
    result = problem.solve(x, v, ref, limits)
    assert result.status is SolveStatus.SOLVED
    gap = np.linalg.norm(result.positions[0] - result.positions[1], axis=1)
    owed = 0.25 - 0.2
    assert np.all(gap >= 0.25 - owed * (1.0 - HorizonSettings().recovery) ** np.arange(1, H + 1) - 1e-6)
    assert gap[0] < 0.25 - 1e-3  # owed back over time, not all at once
    previous = 0.2
    for _ in range(60):
        result = problem.solve(x, v, ref, limits)
        assert result.status is SolveStatus.SOLVED
        x, v = _step(result)
        now = float(np.linalg.norm(x[0] - x[1]))
        assert now >= previous - 1e-6
        previous = now
    assert previous >= 0.25 - 1e-3


def _solve_recorded(name: str, key: str, cap: str) -> tuple[np.ndarray | None, int]:
    """A QP recorded in a closed-loop run (tests/solvers/data/``name``.npz) through
    ``HorizonProblem._run_qp`` with the workspace ``key`` and the settings' ``cap``
    attribute; a solution returned must meet the recorded rows."""
    rec = np.load(Path(__file__).parent / "data" / f"{name}.npz")
    problem = HorizonProblem(2, 6, H, DT)
    x, iters = problem._run_qp((key,), rec["hess"], rec["grad"], rec["rows"], rec["lo"],
                               rec["hi"], rec["box_lo"], rec["box_hi"], rec["start"], False,
                               getattr(problem.settings, cap))
    if x is not None:
        cx = rec["rows"] @ x
        assert np.all(cx >= rec["lo"] - 1e-6) and np.all(cx <= rec["hi"] + 1e-6)
    return x, iters


def test_a_recorded_column_whose_dual_floor_sits_at_eps_solves_in_few_iterations():
    # Block 1/z of shared-tower seed 8 (kinematic world): feasible, but its dual residual
    # stops at 1.3e-7 against eps 1e-7. With proxsuite's inner cap of 1500 it ran 288 000
    # iterations to the outer cap and failed; the default cap makes the outer loop move on.
    x, iters = _solve_recorded("stalled_column", "recorded", "max_iter")
    assert x is not None and iters < 2000


def test_a_recorded_relaxed_qp_is_not_called_infeasible():
    # The slack QP of a block of shared-tower seed 1 (kinematic world) is feasible by
    # construction; proxsuite's infeasibility test at 1e-8 declared it infeasible after 21
    # iterations and the cycle braked.
    x, _ = _solve_recorded("relaxed_called_infeasible", "relaxed", "relaxed_max_iter")
    assert x is not None


def _relaxed_reference(built, box_idx, slack_weight, is_sparse):
    """The relaxed QP's matrices as scipy's block_diag, hstack, vstack and a sum made them
    (before :func:`gocmpc.solvers.horizon._relaxed_matrices` assembled them directly)."""
    import scipy.sparse as sp

    n = built.var.size
    n_box, n_r, n_p = box_idx.size, built.n_reach, built.n_pair
    n_s = n_box + n_r + n_p
    n_vel, n_rows = 2 * n, built.lo.size
    rows_idx = np.arange(n_rows)
    s_rows = np.concatenate([rows_idx[n_vel: n_vel + n_r], rows_idx[n_vel + n_r:]])
    s_cols = n + n_box + np.arange(n_r + n_p)
    box_rows = n_rows + np.arange(n_box)
    slack = sp.csc_matrix((np.ones(n_r + n_p + 2 * n_box),
                           (np.concatenate([s_rows, box_rows, box_rows]),
                            np.concatenate([s_cols, box_idx, n + np.arange(n_box)]))),
                          shape=(n_rows + n_box, n + n_s))
    hess = sp.block_diag([sp.csc_matrix(built.hess), slack_weight * sp.eye(n_s)], format="csc")
    padded = sp.hstack([sp.csc_matrix(built.rows), sp.csc_matrix((n_rows, n_s))])
    rows = sp.vstack([padded, sp.csc_matrix((n_box, n + n_s))], format="csc") + slack
    if not is_sparse:
        return hess.toarray(), rows.toarray()
    return sp.csc_matrix(sp.triu(hess)), rows


@pytest.mark.parametrize("dense_max", [0, 120])
def test_relaxed_matrices_are_the_ones_scipy_assembled(dense_max):
    # bit for bit, as proxsuite and DAQP read them: same entries, same order, same dtypes
    from gocmpc.problem.horizon import Block, SeparationRows
    from gocmpc.solvers.horizon import _relaxed_matrices

    rng = np.random.default_rng(3)
    m, r = 3, 7
    problem = HorizonProblem(m, 3, H, DT, HorizonSettings(dense_max=dense_max))
    coef = rng.normal(size=(r, H, 3))
    coef[:, :, 2] = 0.0  # exact zeros in the rows, as a horizontal normal has
    lower = rng.normal(size=(r, H))
    lower[:, ::3] = -np.inf  # steps without a bound
    rows = SeparationRows(np.array([0, 0, 1, 0, 1, 2, 0]), np.array([1, 2, 2, -1, -1, 0, 1]),
                          coef, -coef, lower)
    limits = _limits(m, dmin=0.2, reach_centres=np.zeros((m, 3)),
                     reach_radii=np.full(m, 0.9), separation=rows)
    x0 = rng.uniform(-0.5, 0.5, size=(m, 3))
    ref = np.repeat(x0[::-1, None], H, axis=1)
    for active in (np.ones(m, dtype=bool), np.array([True, True, False])):
        data = problem.qp.prepare(x0, np.zeros((m, 3)), ref, limits, HorizonWeights(), active)
        for agents in ((0, 1), (0, 1, 2)):
            block = Block(agents, (0, 1, 2), pairs=tuple(range(3)), obstacles=(3, 4, 5, 6))
            built = problem.qp.build(data, block)
            box_idx = np.flatnonzero(built.position)
            for is_sparse in ((True,) if built.is_sparse else (False, True)):
                got = _relaxed_matrices(built, box_idx, 1e4, is_sparse)
                want = _relaxed_reference(built, box_idx, 1e4, is_sparse)
                for g, w in zip(got, want, strict=True):
                    if is_sparse:
                        assert g.shape == w.shape and g.format == w.format == "csc"
                        for f in ("indptr", "indices", "data"):
                            a, b = getattr(g, f), getattr(w, f)
                            assert a.dtype == b.dtype and np.array_equal(a, b), f
                    else:
                        assert g.dtype == w.dtype and np.array_equal(g, w)
                        assert not np.any(np.signbit(g) & (g == 0.0))


def _position_rows_reference(self, data, block, local, base, lo, hi):
    """HorizonQp._position_rows as a loop over the separation rows (before it made them at
    once): the reference the built blocks must equal."""
    if not block.has_positions:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int), np.zeros(0), 0, 0
    h, agents = self.steps, list(block.agents)
    n_a = len(agents)
    rows = base + np.arange(n_a * h).reshape(n_a, h)
    on = data.reach_on[agents]
    cols = local[:, :, :3]
    r_rows = [np.broadcast_to(rows[:, :, None], cols.shape)[on]]
    r_cols = [cols[on]]
    r_vals = [data.reach_normal[agents][on]]
    lo.append(np.full(n_a * h, -np.inf))
    hi.append(data.reach_upper[agents].reshape(-1))
    n_reach = n_a * h
    base += n_reach
    slot = {a: s for s, a in enumerate(agents)}
    n_pair = 0
    for p in list(block.pairs) + list(block.obstacles):
        rows = base + np.arange(h)
        bound = data.row_lower[p].copy()
        for agent, coef in ((data.row_i[p], data.coef_i[p]), (data.row_j[p], data.coef_j[p])):
            if agent < 0:
                continue
            if agent in slot:
                r_rows.append(np.repeat(rows, 3))
                r_cols.append(local[slot[agent], :, :3].reshape(-1))
                r_vals.append(coef.reshape(-1))
            else:
                bound = bound - coef @ data.x0[agent, :3]
        lo.append(bound)
        hi.append(np.full(h, np.inf))
        base += h
        n_pair += h
    return (np.concatenate([np.reshape(r, -1) for r in r_rows]),
            np.concatenate([np.reshape(c, -1) for c in r_cols]),
            np.concatenate([np.reshape(v, -1) for v in r_vals]), n_reach, n_pair)


@pytest.mark.parametrize("dense_max", [0, 120])
def test_built_blocks_equal_the_ones_made_row_by_row(dense_max, monkeypatch):
    from gocmpc.problem.horizon import Block, HorizonQp, SeparationRows

    rng = np.random.default_rng(5)
    m, r = 4, 11
    qp = HorizonQp(m, 3, H, DT, HorizonSettings(dense_max=dense_max))
    coef = rng.normal(size=(r, H, 3))
    lower = rng.normal(size=(r, H))
    lower[:, 1::4] = -np.inf
    agent_i = rng.integers(0, m, size=r)
    agent_j = np.where(rng.random(r) < 0.3, -1, (agent_i + rng.integers(1, m, size=r)) % m)
    rows = SeparationRows(agent_i, agent_j, coef, -coef, lower)
    limits = _limits(m, dmin=0.2, reach_centres=np.zeros((m, 3)),
                     reach_radii=np.full(m, 0.9), separation=rows)
    x0 = rng.uniform(-0.5, 0.5, size=(m, 3))
    ref = np.repeat(x0[::-1, None], H, axis=1)
    every = tuple(range(len(qp.pairs) + r))
    for active in (np.ones(m, dtype=bool), np.array([True, False, True, True])):
        data = qp.prepare(x0, np.zeros((m, 3)), ref, limits, HorizonWeights(), active)
        for agents in ((0,), (0, 2), (1, 2, 3), (0, 1, 2, 3)):
            inside = [p for p in every if data.row_i[p] in agents and
                      (data.row_j[p] in agents)]
            touching = [p for p in every if p not in inside and
                        (data.row_i[p] in agents or data.row_j[p] in agents)]
            block = Block(agents, (0, 1, 2), tuple(inside), tuple(touching))
            got = qp.build(data, block)
            with monkeypatch.context() as patch:
                patch.setattr(HorizonQp, "_position_rows", _position_rows_reference)
                want = qp.build(data, block)
            assert got.n_pair == want.n_pair and got.n_reach == want.n_reach
            assert np.array_equal(got.lo, want.lo) and np.array_equal(got.hi, want.hi)
            if got.is_sparse:
                for f in ("indptr", "indices", "data"):
                    assert np.array_equal(getattr(got.rows, f), getattr(want.rows, f)), f
            else:
                assert np.array_equal(got.rows, want.rows)


def test_the_held_plan_values_are_made_once_and_are_the_plain_ones():
    from gocmpc.problem.horizon import Block, HorizonQp, SeparationRows

    rng = np.random.default_rng(9)
    m, r = 3, 6
    qp = HorizonQp(m, 3, H, DT)
    coef = rng.normal(size=(r, H, 3))
    rows = SeparationRows(np.array([0, 0, 1, 2, 1, 0]), np.array([1, 2, 2, -1, -1, 1]),
                          coef, -coef, rng.normal(size=(r, H)) - 1.0)
    x0 = rng.uniform(-0.5, 0.5, size=(m, 3))
    data = qp.prepare(x0, np.zeros((m, 3)), np.repeat(x0[:, None], H, 1),
                      _limits(m, dmin=0.1, separation=rows), HorizonWeights(), np.ones(m, bool))
    qp.close_pairs(data)
    made = data.held_values
    assert np.array_equal(made, qp.pair_values(data, np.repeat(x0[:, None], H, 1)))
    block = Block((0, 1, 2), (0, 1, 2), tuple(range(len(qp.pairs) + r)))
    assert qp.start_feasible(data, block, qp.build(data, block)) is \
        qp.start_feasible(dataclasses.replace(data, held_values=None), block,
                          qp.build(data, block))
    assert data.held_values is made


@pytest.mark.parametrize("case", ["outside_box", "cannot_brake"])
def test_the_soft_relaxed_qp_plans_as_the_one_with_slack_variables(case):
    # the same relaxed QP, its bounds soft in DAQP or a slack variable each (proxsuite)
    if case == "outside_box":
        m, x0, v0 = 2, np.array([[2.5, 0.0, 0.0], [1.0, 0.0, 0.0]]), np.zeros((2, 3))
    else:
        m, x0, v0 = 1, np.array([[1.9, 0.0, 0.0]]), np.array([[3.0, 0.0, 0.0]])
    plans = {}
    for soft in (True, False):
        problem = HorizonProblem(m, 3, H, DT, HorizonSettings(soft_relaxed=soft))
        calls = []
        for name in ("_solve_soft", "_run_qp"):
            method = getattr(problem, name)

            def spy(*a, _method=method, _name=name, _calls=calls, **k):
                _calls.append(_name if _name == "_solve_soft" or a[0][0] != "relaxed"
                              else "slack")
                return _method(*a, **k)
            setattr(problem, name, spy)
        result = problem.solve(x0, v0, np.zeros((m, H, 3)), _limits(m, vmax=1.0))
        assert result.status is SolveStatus.SOLVED_INACCURATE
        assert ("_solve_soft" if soft else "slack") in calls
        assert ("slack" if soft else "_solve_soft") not in calls
        plans[soft] = result.positions
    np.testing.assert_allclose(plans[True], plans[False], atol=1e-5)
