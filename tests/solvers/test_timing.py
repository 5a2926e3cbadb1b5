"""TimingSolver: bounds, limits, synchronisation, ordering, warm starts, infeasibility."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gocmpc.errors import SolverError
from gocmpc.ir.settings import TimingSettings
from gocmpc.solvers.status import SolveStatus
from gocmpc.solvers.timing import (
    AgentPath,
    TimingConstraint,
    TimingResult,
    TimingSolver,
)

ZERO = np.zeros(3)
LIMIT_SLACK = 1.0 + 2e-3  # limit_tolerance plus rounding


def _path(name, start, waypoints, vmax=1.0, amax=2.0, velocity=ZERO) -> AgentPath:
    return AgentPath(
        name, np.asarray(start, float), np.asarray(velocity, float),
        np.asarray(waypoints, float).reshape(-1, 3), vmax, amax,
    )  # fmt: skip


def _assert_finite(result: TimingResult) -> None:
    for table in (result.deltas, result.velocities, result.arrival):
        for value in table.values():
            assert np.all(np.isfinite(value))
    for spline in result.splines.values():
        assert np.all(np.isfinite(spline.sample(np.linspace(0.0, spline.duration + 1.0, 50))))


def _assert_limits(result: TimingResult, paths: list[AgentPath]) -> None:
    for p in paths:
        spline = result.splines[p.agent]
        assert spline.max_speed() <= p.max_speed * LIMIT_SLACK
        assert spline.max_accel() <= p.max_accel * LIMIT_SLACK


def test_rest_to_rest_single_waypoint_respects_bounds_and_limits():
    vmax, amax, dist = 1.0, 2.0, 1.0
    paths = [_path("a", ZERO, [[dist, 0.0, 0.0]], vmax, amax)]
    result = TimingSolver().solve(paths, [])
    assert result.status is SolveStatus.SOLVED
    delta = result.deltas["a"][0]
    assert delta >= dist / vmax
    assert delta >= math.sqrt(2.0 * dist / amax)
    # A rest-to-rest cubic peaks at 1.5 d/h and 6 d/h^2, so the limits force h >= sqrt(3).
    assert delta >= math.sqrt(6.0 * dist / amax) - 1e-6
    _assert_limits(result, paths)
    spline = result.splines["a"]
    np.testing.assert_allclose(spline.evaluate(0.0)[0], ZERO, atol=1e-12)
    np.testing.assert_allclose(spline.evaluate(delta)[0], [dist, 0, 0], atol=1e-9)
    np.testing.assert_allclose(result.velocities["a"], np.zeros((1, 3)))
    np.testing.assert_allclose(result.arrival["a"], [delta])


def test_unconstrained_segment_matches_closed_form_optimum():
    # With loose limits the optimum of w_t h + w_a 12 d^2 / h^3 is h = (36 w_a d^2 / w_t)^(1/4).
    paths = [_path("a", ZERO, [[0.5, 0.0, 0.0]], vmax=100.0, amax=100.0)]
    settings = TimingSettings(time_weight=1.0, accel_weight=0.01)
    result = TimingSolver(settings).solve(paths, [])
    assert result.deltas["a"][0] == pytest.approx((36 * 0.01 * 0.25) ** 0.25, rel=1e-4)


def test_start_velocity_and_multi_waypoint_spline():
    v0 = np.array([0.3, -0.1, 0.0])
    paths = [_path("a", ZERO, [[0.5, 0, 0], [0.5, 0.5, 0], [0, 0.5, 0.2]], velocity=v0)]
    result = TimingSolver().solve(paths, [])
    assert result.status is SolveStatus.SOLVED
    spline = result.splines["a"]
    _, vel, _ = spline.evaluate(0.0)
    np.testing.assert_allclose(vel, v0, atol=1e-12)
    for i, t in enumerate(result.arrival["a"]):
        np.testing.assert_allclose(spline.evaluate(t)[0], paths[0].waypoints[i], atol=1e-9)
    np.testing.assert_allclose(result.velocities["a"][-1], 0.0)
    assert result.velocities["a"].shape == (3, 3)
    _assert_limits(result, paths)


def test_eq_constraint_synchronises_arrivals():
    paths = [
        _path("near", ZERO, [[0.2, 0.0, 0.0]]),
        _path("far", [0.0, 1.0, 0.0], [[3.0, 1.0, 0.0]]),
    ]
    con = [TimingConstraint("eq", "near", 0, "far", 0)]
    result = TimingSolver().solve(paths, con)
    assert result.status is SolveStatus.SOLVED
    assert abs(result.arrival["near"][0] - result.arrival["far"][0]) < 1e-3
    alone = TimingSolver().solve(paths[:1], [])
    assert result.arrival["near"][0] > alone.arrival["near"][0] + 1.0
    _assert_limits(result, paths)


def test_eq_constraint_on_later_waypoints():
    paths = [
        _path("a", ZERO, [[0.2, 0, 0], [0.3, 0.2, 0]]),
        _path("b", [0, 1.0, 0], [[2.0, 1.0, 0], [3.0, 1.0, 0.5]]),
    ]
    result = TimingSolver().solve(paths, [TimingConstraint("eq", "a", 1, "b", 1)])
    assert result.status is SolveStatus.SOLVED
    assert abs(result.arrival["a"][1] - result.arrival["b"][1]) < 1e-3
    _assert_limits(result, paths)


def test_le_constraint_makes_nearer_agent_wait():
    paths = [
        _path("near", ZERO, [[0.2, 0.0, 0.0]]),
        _path("far", [0.0, 1.0, 0.0], [[2.0, 1.0, 0.0]]),
    ]
    free = TimingSolver().solve(paths, [])
    assert free.arrival["near"][0] < free.arrival["far"][0]  # the premise of the test
    result = TimingSolver().solve(paths, [TimingConstraint("le", "far", 0, "near", 0)])
    assert result.status is SolveStatus.SOLVED
    assert result.arrival["near"][0] >= result.arrival["far"][0] - 1e-6
    np.testing.assert_allclose(result.deltas["far"], free.deltas["far"], rtol=1e-4)


def test_warm_solve_gives_the_same_answer():
    # Loose limits: nothing is stretched, so cold and warm solve the same smooth problem.
    paths = [
        _path("a", ZERO, [[0.4, 0, 0], [0.4, 0.4, 0], [0.0, 0.4, 0.0]], 10.0, 20.0),
        _path("b", [1.0, 0, 0], [[1.5, 0.5, 0], [1.0, 1.0, 0.3]], 10.0, 20.0),
    ]
    cons = [TimingConstraint("le", "a", 0, "b", 0), TimingConstraint("eq", "a", 2, "b", 1)]
    solver = TimingSolver()
    cold = solver.solve(paths, cons)
    warm = solver.solve(paths, cons, warm=cold)
    assert cold.status is SolveStatus.SOLVED and warm.status is SolveStatus.SOLVED
    for name in ("a", "b"):
        np.testing.assert_allclose(warm.deltas[name], cold.deltas[name], rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(warm.velocities[name], cold.velocities[name], atol=1e-4)
    assert abs(warm.arrival["a"][2] - warm.arrival["b"][1]) < 1e-3


def test_warm_solve_with_binding_limits_stays_close_and_within_limits():
    paths = [_path("a", ZERO, [[1, 0, 0], [1, 1, 0], [0, 1, 0]]), _path("b", ZERO, [[0, 0, 1]])]
    cons = [TimingConstraint("eq", "a", 1, "b", 0)]
    solver = TimingSolver()
    cold = solver.solve(paths, cons)
    warm = solver.solve(paths, cons, warm=cold)
    assert warm.status is SolveStatus.SOLVED
    np.testing.assert_allclose(warm.arrival["a"], cold.arrival["a"], rtol=1e-2)
    _assert_limits(warm, paths)


def test_agent_without_waypoints_brakes_to_a_stop():
    v0 = np.array([0.5, 0.0, 0.0])
    paths = [
        _path("idle", ZERO, np.zeros((0, 3)), amax=2.0, velocity=v0),
        _path("a", ZERO, [[1, 0, 0]]),
    ]
    result = TimingSolver().solve(paths, [])
    assert result.deltas["idle"].shape == (0,)
    assert result.velocities["idle"].shape == (0, 3)
    spline = result.splines["idle"]
    np.testing.assert_allclose(spline.evaluate(0.0)[1], v0)
    assert spline.max_accel() <= 2.0 + 1e-9
    np.testing.assert_allclose(spline.evaluate(spline.duration + 1.0)[1], 0.0)
    np.testing.assert_allclose(spline.evaluate(spline.duration)[0], [0.0625, 0, 0], atol=1e-12)


def test_conflicting_eq_constraints_are_infeasible_but_finite():
    # b's waypoints 0 and 1 cannot be reached at the same time (delta >= min_delta > 0).
    paths = [
        _path("a", ZERO, [[0.2, 0, 0], [0.3, 0.2, 0]]),
        _path("b", [0, 1.0, 0], [[2.0, 1.0, 0], [3.0, 1.0, 0.5]]),
    ]
    cons = [TimingConstraint("eq", "a", 1, "b", 1), TimingConstraint("eq", "a", 1, "b", 0)]
    result = TimingSolver().solve(paths, cons)
    assert result.status is SolveStatus.INFEASIBLE
    _assert_finite(result)
    _assert_limits(result, paths)


def test_eq_conflicting_with_max_delta_is_infeasible():
    settings = TimingSettings(max_delta=2.0)
    paths = [_path("slow", ZERO, [[10.0, 0, 0]]), _path("quick", [0, 1.0, 0], [[0.1, 1.0, 0]])]
    cons = [TimingConstraint("eq", "slow", 0, "quick", 0)]
    result = TimingSolver(settings).solve(paths, cons)
    assert result.status is not SolveStatus.SOLVED
    _assert_finite(result)


def test_bad_input_raises_solver_error():
    paths = [_path("a", ZERO, [[1, 0, 0]])]
    with pytest.raises(SolverError):
        TimingSolver().solve(paths, [TimingConstraint("eq", "a", 0, "ghost", 0)])
    with pytest.raises(SolverError):
        TimingSolver().solve(paths, [TimingConstraint("le", "a", 0, "a", 3)])
    with pytest.raises(SolverError):
        TimingSolver().solve(paths + paths, [])
    with pytest.raises(SolverError):
        TimingSolver().solve([_path("a", ZERO, [[1, 0, 0]], vmax=0.0)], [])
    with pytest.raises(SolverError):
        TimingSettings(min_delta=1.0, max_delta=0.5)


# ---------------------------------------------------------------- batched and sparse paths
def _mixed_paths() -> list[AgentPath]:
    """Agents of different waypoint counts and dimensions (padding in both)."""
    four = AgentPath(
        "wrist", np.zeros(4), np.array([0.1, 0.0, 0.0, 0.2]),
        np.array([[0.3, 0.1, 0.0, 0.5], [0.5, 0.4, 0.1, 0.0], [0.2, 0.6, 0.2, -0.4],
                  [0.0, 0.3, 0.1, 0.3]]), 1.0, 2.0,
    )  # fmt: skip
    return [
        _path("one", ZERO, [[0.4, 0.0, 0.0]]),
        four,
        _path("two", [1.0, 0, 0], [[1.2, 0.3, 0], [0.9, 0.5, 0.2]], velocity=[0.0, 0.2, 0.0]),
        _path("idle", [0.0, 1.0, 0.0], np.zeros((0, 3))),
    ]


def test_independent_agents_are_timed_as_if_alone():
    paths = _mixed_paths()
    together = TimingSolver().solve(paths, [])
    assert together.status is SolveStatus.SOLVED
    for path in paths:
        alone = TimingSolver().solve([path], [])
        np.testing.assert_allclose(
            together.deltas[path.agent], alone.deltas[path.agent], rtol=1e-4, atol=1e-7
        )


def test_sparse_qp_backend_matches_dense():
    paths = _mixed_paths()
    cons = [
        TimingConstraint("le", "one", 0, "wrist", 1),
        TimingConstraint("eq", "two", 1, "wrist", 3),
    ]
    dense = TimingSolver().solve(paths, cons)
    sparse_ = TimingSolver(TimingSettings(sparse_above=0)).solve(paths, cons)
    assert dense.status is SolveStatus.SOLVED and sparse_.status is SolveStatus.SOLVED
    for path in paths:
        np.testing.assert_allclose(
            sparse_.deltas[path.agent], dense.deltas[path.agent], rtol=1e-5, atol=1e-7
        )
    assert abs(sparse_.arrival["two"][1] - sparse_.arrival["wrist"][3]) < 1e-6


def _assert_derivatives_match_finite_differences(paths: list[AgentPath], seed: int):
    """The reduced gradient at random deltas is the central difference of the objective, and
    the model Hessian the exact one wherever that is positive definite; returns the batch
    and the deltas."""
    from gocmpc.problem.timing import SegmentBatch, timing_agents

    solver = TimingSolver(TimingSettings(time_weight=0.0, accel_weight=1.0))
    batch = SegmentBatch(timing_agents(paths))
    h = np.random.default_rng(seed).uniform(0.5, 1.5, int(batch.counts.sum()))
    grad, hess = solver._model(batch, h)
    eps = 1e-6
    exact = np.zeros((h.size, h.size))
    for k in range(h.size):
        step = np.zeros(h.size)
        step[k] = eps
        numeric = (solver._objective(batch, h + step) - solver._objective(batch, h - step)) / (
            2 * eps
        )
        assert grad[k] == pytest.approx(numeric, rel=1e-5, abs=1e-7)
        exact[:, k] = (solver._model(batch, h + step)[0] - solver._model(batch, h - step)[0]) / (
            2 * eps
        )
    if np.all(np.linalg.eigvalsh(0.5 * (exact + exact.T)) > 0):
        np.testing.assert_allclose(hess, exact, rtol=1e-4, atol=1e-5)
    return batch, h


def test_reduced_gradient_and_hessian_match_finite_differences():
    _assert_derivatives_match_finite_differences(_mixed_paths(), seed=3)


def test_only_agents_without_waypoints_is_not_an_error():
    paths = [_path("idle", ZERO, np.zeros((0, 3)), velocity=[0.2, 0.0, 0.0])]
    result = TimingSolver().solve(paths, [])
    assert result.status is SolveStatus.SOLVED
    _assert_finite(result)


# ------------------------------------------------------------------ rest knots

def _through(rest=None) -> list[AgentPath]:
    """One agent through three waypoints in a row, optionally at rest at some of them."""
    wps = np.array([[0.3, 0.0, 0.1], [0.6, 0.1, 0.1], [0.9, 0.1, 0.0]])
    return [AgentPath("a", ZERO, np.array([0.2, 0.0, 0.0]), wps, 1.0, 2.0, rest)]


def test_a_rest_waypoint_gets_zero_velocity_and_the_others_stay_free():
    free = TimingSolver().solve(_through())
    assert np.linalg.norm(free.velocities["a"][0]) > 0.1  # passing through, not stopping
    result = TimingSolver().solve(_through(np.array([True, False, False])))
    assert result.status is SolveStatus.SOLVED
    np.testing.assert_array_equal(result.velocities["a"][0], 0.0)
    np.testing.assert_array_equal(result.velocities["a"][2], 0.0)  # the last, as always
    assert np.linalg.norm(result.velocities["a"][1]) > 0.1
    # the spline itself stops there, and still meets its limits
    spline = result.splines["a"]
    np.testing.assert_allclose(spline.sample(np.array([result.arrival["a"][0]]))[0],
                               [0.3, 0.0, 0.1], atol=1e-9)
    _assert_limits(result, _through())
    # stopping costs time
    assert result.arrival["a"][-1] > free.arrival["a"][-1]


def test_rest_in_some_coordinates_only_zeroes_those():
    rest = np.array([[False, False, True], [False, False, False], [False, False, False]])
    result = TimingSolver().solve(_through(rest))
    v = result.velocities["a"][0]
    assert v[2] == 0.0 and abs(v[0]) > 0.1


def test_reduced_derivatives_match_finite_differences_with_rest_knots():
    from gocmpc.problem.timing import timing_agents

    paths = _mixed_paths()
    w = paths[1]  # the wrist: 4 waypoints in 4 coordinates
    rest = np.zeros(w.waypoints.shape, dtype=bool)
    rest[0] = True
    rest[1, 3] = True
    paths[1] = AgentPath(w.agent, w.start_position, w.start_velocity, w.waypoints, w.max_speed,
                         w.max_accel, rest)
    batch, h = _assert_derivatives_match_finite_differences(paths, seed=5)
    # the batched velocities are the single agent's, rest coordinates zero
    from gocmpc.problem.timing import knot_velocities

    ag = timing_agents(paths)[1]
    vel, _ = batch.velocities(batch.pad(h))
    single, _ = knot_velocities(ag, h[ag.slice])
    np.testing.assert_allclose(vel[1, : ag.n + 1, :4], single, atol=1e-12)
    np.testing.assert_array_equal(single[1], 0.0)
    assert single[2, 3] == 0.0 and np.all(single[2, :3] != 0.0)


def test_a_segment_into_a_rest_knot_is_bounded_by_the_stopping_distance():
    from gocmpc.problem.timing import lower_bounds, timing_agents

    rest = np.array([True, False, False])
    s = TimingSettings()
    moving = lower_bounds(timing_agents(_through()), s)
    stopping = lower_bounds(timing_agents(_through(rest)), s)
    dist = np.linalg.norm([0.3, 0.0, 0.1])
    assert stopping[0] == pytest.approx(math.sqrt(2.0 * dist / 2.0))
    assert moving[0] < stopping[0]
    # the segment out of it starts at rest too
    assert stopping[1] > moving[1]
