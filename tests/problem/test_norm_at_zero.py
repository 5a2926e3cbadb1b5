"""A norm has no derivative at zero, and the waypoint solver evaluates it there whenever two
points start at one guess (trial 15: two arms carrying a mat by its ends both started over
its left end, and `distance(p, q) >= 0.28` on the carry made every solve NaN, blamed on the
arms' bodies, with a hundred CasADi warnings on the terminal). Bounds on a norm are held in
their squared form, any other norm is smooth within a micrometre, the guess puts each
carrier over what it carries, and a NaN that remains is a solver failure that names its
row, printed nowhere."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.ir.expr import KeypointPos, evaluate
from gocmpc.mpc.runner import run_episode
from gocmpc.problem.symbolic import CASADI, NORM_EPS
from gocmpc.solvers.status import SolveStatus
from gocmpc.solvers.waypoints import WaypointSolver
from gocmpc.spec.loader import parse_spec_text

MAT = """
task: mat
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
objects:
  mat:
    shape: cloth
    size: [0.10, 0.40]
    position: [0.40, 0.0, 0.002]
    keypoints: {center: [0, 0, 0], end_l: [0, -0.18, 0], end_r: [0, 0.18, 0]}
actions:
  - name: co_carry
    params: ['?a: agent', '?b: agent', 'p: keypoint', 'q: keypoint', 'p_to: vector',
             'q_to: vector']
    stages:
      - name: grasp
        agents: ['?a', '?b']
        waypoint: ['at(?a.ee, p)', 'at(?b.ee, q)']
        grasp: ['?a: p', '?b: q']
      - name: lay
        agents: ['?a', '?b']
        path: ['holding(?a, p)', 'holding(?b, q)', 'RELATION']
        waypoint: ['offset(p, p_to, [0, 0, 0.01], 0.01)', 'offset(q, q_to, [0, 0, 0.01], 0.01)']
        release: ['?a: p', '?b: q']
plan:
  - {id: carry, action: co_carry, args: ['?a', '?b', mat.end_l, mat.end_r,
                                         [0.55, -0.18, 0.002], [0.55, 0.18, 0.002]]}
"""


def _goc(relation: str = "distance(p, q) >= 0.28"):
    return compile_spec(parse_spec_text(MAT.replace("RELATION", relation), "m.yaml", "yaml"))


def _gradient_at_zero(residual) -> np.ndarray:
    """The derivative of ``residual`` with respect to p where p and q coincide."""
    p = ca.SX.sym("p", 3)
    q = ca.DM([0.4, 0.0, 0.1])

    def lookup(sym):
        assert isinstance(sym, KeypointPos)
        return p if sym.key == "mat.end_l" else q

    r = ca.vec(evaluate(residual, lookup, CASADI))
    jac = ca.Function("j", [p], [ca.jacobian(r, p)])
    return np.asarray(jac(q), float)


@pytest.mark.parametrize("relation", ["distance(p, q) >= 0.28", "norm(p - q) >= 0.28",
                                      "0.28 <= distance(p, q)", "distance(p, q) <= 0.5",
                                      "distance(p, q) - abs(height(p) - 0.1) >= 0.2"])
def test_a_norm_has_a_derivative_where_its_points_coincide(relation: str) -> None:
    path = [c for c in _goc(relation).edge("carry.grasp", "carry.lay").path
            if c.residual is not None]
    assert len(path) == 1
    assert np.all(np.isfinite(_gradient_at_zero(path[0].residual)))


def test_the_smooth_norm_is_within_a_micrometre_of_the_norm() -> None:
    v = ca.SX.sym("v", 3)
    f = ca.Function("n", [v], [CASADI.norm(v)])
    for x in ([0.0, 0.0, 0.0], [1e-4, 0.0, 0.0], [0.1, -0.2, 0.3]):
        assert abs(float(f(x)) - np.linalg.norm(x)) <= NORM_EPS


def test_each_carrier_starts_over_the_keypoint_it_carries() -> None:
    goc = _goc()
    solver = WaypointSolver(goc)
    q0 = np.array([[0.4, -0.18, 0.002, 0, 0, 0], [0.4, 0.18, 0.002, 0, 0, 0]])
    p0 = np.array([[0.4, 0.0, 0.002], [0.4, -0.18, 0.002], [0.4, 0.18, 0.002]])
    _, prob, _ = solver.problem(frozenset(goc.nodes), {"?a": "left", "?b": "right"})
    x0, _, _ = solver._initial(None, prob, q0, p0)
    left, right = (x0[prob.slots[("carry.lay", a)]][:3] for a in ("left", "right"))
    assert left[1] == pytest.approx(-0.18) and right[1] == pytest.approx(0.18)


POINT = """
task: nan
agents:
  a: {kind: point, dof: xyz, start: [0.3, 0.0, 0.3]}
plan:
  - {id: go, action: visit, args: [a]}
actions:
  - name: visit
    params: ['?x: agent']
    stages:
      - name: there
        agents: ['?x']
        waypoint: ['sqrt(abs(height(?x.ee) - 0.3)) + height(?x.ee) <= 0.5']
"""


def test_a_nan_is_a_failure_that_names_its_row_and_prints_nothing(capfd) -> None:
    # the guess is the start, 0.3 high: d sqrt(|z - 0.3|) / dz = inf * 0 there
    goc = compile_spec(parse_spec_text(POINT, "nan.yaml", "yaml"))
    q0 = np.array([[0.3, 0.0, 0.3, 0.0, 0.0, 0.0]])
    res = WaypointSolver(goc).solve(frozenset(goc.nodes), {}, q0, np.zeros((0, 3)))
    assert res.status == SolveStatus.FAILED and res.not_a_number
    assert "sqrt(abs(height(?x.ee) - 0.3))" in res.worst
    assert res.worst_at is not None and res.worst_at.startswith("nan.yaml:")
    out, err = capfd.readouterr()
    assert "CasADi" not in out + err and "NaN" not in out + err


CARRY = """
task: mat_carry
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
objects:
  mat:
    shape: cloth
    size: [0.10, 0.40]
    position: [[0.38, 0.42], [-0.02, 0.02], 0.002]
    keypoints: {center: [0, 0, 0], end_l: [0, -0.18, 0], end_r: [0, 0.18, 0]}
actions:
  - name: co_carry
    params: ['?a: agent', '?b: agent', 'p: keypoint', 'q: keypoint', 'p_to: vector',
             'q_to: vector', 'up: number = 0.15', 'clearance: number = 0.08']
    stages:
      - name: approach
        agents: ['?a', '?b']
        waypoint: ['offset(?a.ee, p, [0, 0, clearance])', 'offset(?b.ee, q, [0, 0, clearance])']
      - name: grasp
        agents: ['?a', '?b']
        waypoint: ['at(?a.ee, p)', 'at(?b.ee, q)']
        grasp: ['?a: p', '?b: q']
      - name: lift
        agents: ['?a', '?b']
        path: ['holding(?a, p)', 'holding(?b, q)']
        waypoint: ['offset(p, p_to, [0, 0, up])', 'offset(q, q_to, [0, 0, up])']
      - name: lay
        agents: ['?a', '?b']
        path: ['holding(?a, p)', 'holding(?b, q)', 'distance(p, q) >= 0.28',
               'abs(height(p) - height(q)) <= 0.03']
        waypoint: ['offset(p, p_to, [0, 0, 0.01], 0.01)', 'offset(q, q_to, [0, 0, 0.01], 0.01)']
        dwell: 0.3
        release: ['?a: p', '?b: q']
      - name: retreat
        agents: ['?a', '?b']
        waypoint: ['offset(?a.ee, p, [0, 0, clearance])', 'offset(?b.ee, q, [0, 0, clearance])']
plan:
  - {id: carry, action: co_carry, args: ['?a', '?b', mat.end_l, mat.end_r,
                                         [0.55, -0.18, 0.002], [0.55, 0.18, 0.002]]}
success:
  - near(mat.end_l, [0.55, -0.18, 0.002], 0.04)
  - near(mat.end_r, [0.55, 0.18, 0.002], 0.04)
  - distance(mat.end_l, mat.end_r) >= 0.30
"""


@pytest.mark.slow
def test_trial_15s_mat_carry_keeps_its_ends_apart_and_succeeds(capfd) -> None:
    goc = compile_spec(parse_spec_text(CARRY, "mat_carry.yaml", "yaml"))
    r = run_episode(goc, KinematicWorld(), seed=0, time_limit=20)
    assert r.success, r.reason
    assert not r.path_violations
    out, err = capfd.readouterr()
    assert "CasADi" not in out + err


@pytest.mark.slow
def test_a_run_stopped_by_nans_says_so_and_names_the_relation() -> None:
    goc = compile_spec(parse_spec_text(POINT, "nan.yaml", "yaml"))
    r = run_episode(goc, KinematicWorld(), seed=0, time_limit=10)
    assert not r.success
    assert "not a number (NaN) in `go.there: sqrt(abs(height(?x.ee) - 0.3))" in r.reason
    assert "nan.yaml:13:" in r.reason and "bodies" not in r.reason
