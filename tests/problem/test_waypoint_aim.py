"""Waypoints aim at the middle of a relation's tolerance band, not at its nearest edge
(``Constraint.aim``, ``settings.weights.centre``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gocmpc.ir.compile import compile_spec
from gocmpc.ir.expr import evaluate
from gocmpc.solvers.status import SolveStatus
from gocmpc.solvers.waypoints import WaypointSolver
from gocmpc.spec.ast import Weights
from gocmpc.spec.loader import parse_spec_text

WEIGHT = Weights().centre  # the default

SPEC = """
task: aim
agents:
  a: {kind: point, dof: xyz, start: [0.3, 0.0, 0.3]}
objects:
  block: {shape: box, size: [0.04, 0.04, 0.04], position: [0.5, 0.3, 0.02]}
plan:
  - id: go
    action: visit
    args: [a]
actions:
  - name: visit
    params: ['?x: agent']
    stages:
      - name: there
        agents: ['?x']
        waypoint: ['RELATION']
settings: {weights: {centre: WEIGHT}}
"""


def _compile(relation: str, weight: float = WEIGHT):
    text = SPEC.replace("RELATION", relation).replace("WEIGHT", repr(weight))
    return compile_spec(parse_spec_text(text, "aim.yaml", "yaml"))


def _there(relation: str, weight: float) -> np.ndarray:
    """Where the waypoint problem puts agent a for ``relation``, starting at (0.3, 0, 0.3)."""
    goc = _compile(relation, weight)
    q0 = np.array([[0.3, 0.0, 0.3, 0.0, 0.0, 0.0]])
    p0 = np.array([[0.5, 0.3, 0.02]] * len(goc.keypoint_keys()))
    res = WaypointSolver(goc).solve(frozenset(goc.nodes), {}, q0, p0)
    assert res.status == SolveStatus.SOLVED
    return np.asarray(res.waypoints[("go.there", "a")], float)[:3]


@pytest.mark.parametrize("relation", ["near(?x.ee, [0.5, 0.0, 0.3], 0.05)",
                                      "offset(?x.ee, [0.45, 0.0, 0.3], [0.05, 0, 0], 0.05)",
                                      "at(?x.ee, [0.5, 0.0, 0.3], 0.05)"])
def test_a_toleranced_waypoint_lies_in_the_middle_of_its_band(relation: str) -> None:
    middle = np.array([0.5, 0.0, 0.3])
    # without the pull: on the edge of the band nearest the start (0.3, 0, 0.3)
    edge = _there(relation, 0.0)
    assert np.abs(edge - middle).max() == pytest.approx(0.05, abs=2e-3)
    assert edge[0] < middle[0]
    # with it: within a quarter of the band of the middle (slope of the path length: 1)
    aimed = _there(relation, WEIGHT)
    assert np.abs(aimed - middle).max() < 0.05 / 4


def test_an_exact_relation_has_no_band_to_aim_in() -> None:
    goc = _compile("at(?x.ee, [0.5, 0, 0.3])")
    (c,) = goc.node("go.there").waypoint
    assert c.aim is None


@pytest.mark.parametrize("angle, tol", [(1.85, 0.1), (1.2, 0.15), (0.0, 0.1)])
def test_tilt_aims_at_its_angle(angle: float, tol: float) -> None:
    relation = f"tilt(?x.ee - [0.5, 0.3, 0.02], {angle}, {tol})"
    goc = _compile(relation)
    (c,) = goc.node("go.there").waypoint

    def aim(phi: float) -> float:
        v = np.array([math.sin(phi), 0.0, math.cos(phi)])
        return float(evaluate(c.aim, lambda sym: v + [0.5, 0.3, 0.02]))

    assert aim(angle) == pytest.approx(0.0, abs=1e-12)
    lo, hi = max(angle - tol, 0.0), angle + tol
    assert c.band == pytest.approx((math.cos(lo) - math.cos(hi)) / 2)
    if angle > tol:  # the band's edges lie about one half-width (in cosines) from its middle
        assert abs(aim(lo)) == pytest.approx(c.band, rel=0.05)
        assert abs(aim(hi)) == pytest.approx(c.band, rel=0.05)


PATH_SPEC = """
task: aim_path
agents:
  a: {kind: point, dof: xyz, start: [0.3, 0.0, 0.3]}
plan:
  - {id: go, action: visit, args: [a]}
actions:
  - name: visit
    params: ['?x: agent']
    stages:
      - name: first
        agents: ['?x']
        waypoint: ['at(?x.ee, [0.46, 0.0, 0.3])']
      - name: there
        agents: ['?x']
        path: ['near(?x.ee, [0.5, 0.0, 0.3], 0.05)']
        waypoint: ['height(?x.ee) >= 0.2']
settings: {weights: {centre: WEIGHT}}
"""


@pytest.mark.parametrize("weight", [0.0, WEIGHT])
def test_a_toleranced_path_relation_pulls_its_edge_end_to_the_middle(weight: float) -> None:
    # `there` is free within the path band: without the pull it stays where `first` left the
    # agent, 1 cm inside the band's edge, so any swing on the way out of it breaks the path
    goc = compile_spec(parse_spec_text(PATH_SPEC.replace("WEIGHT", repr(weight)),
                                       "aim_path.yaml", "yaml"))
    q0 = np.array([[0.3, 0.0, 0.3, 0.0, 0.0, 0.0]])
    res = WaypointSolver(goc).solve(frozenset(goc.nodes), {}, q0, np.zeros((0, 3)))
    assert res.status == SolveStatus.SOLVED
    there = np.asarray(res.waypoints[("go.there", "a")], float)[:3]
    off = np.linalg.norm(there - [0.5, 0.0, 0.3])
    if weight == 0.0:
        assert off == pytest.approx(0.04, abs=2e-3)
    else:
        assert off < 0.05 / 4
