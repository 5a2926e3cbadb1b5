"""A waypoint problem that fails is not started again from the same point: each failed solve
in a row moves the angles of the geometric guess to the next of
``settings.waypoints.restart_angle_guesses`` (a pour's joint problem stopped at the same local
infeasibility from the default guess for all 20 cycles a run allows, and solved from
another), and a solved one goes back to the default."""

from __future__ import annotations

import numpy as np

from gocmpc.ir.compile import compile_spec
from gocmpc.problem.waypoints import WaypointProblem
from gocmpc.solvers.status import SolveStatus
from gocmpc.solvers.waypoints import WaypointSolver
from gocmpc.spec.loader import parse_spec_text

SPEC = """
task: restarts
agents:
  a: {kind: point, dof: pose, start: [0.3, 0.0, 0.3]}
plan:
  - {id: go, action: visit, args: [a]}
actions:
  - name: visit
    params: ['?x: agent']
    stages:
      - name: there
        agents: ['?x']
        waypoint: [WAYPOINT]
"""


def _starts(monkeypatch, waypoint: str, solves: int) -> tuple[list[SolveStatus], list[float]]:
    """Statuses of ``solves`` solves in a row, and the roll each cold solve started from."""
    goc = compile_spec(parse_spec_text(SPEC.replace("WAYPOINT", waypoint), "r.yaml", "yaml"))
    rolls: list[float] = []
    cold = WaypointProblem.cold_solver

    def spied(self):
        solver = cold(self)

        def call(**kw):
            rolls.append(float(np.asarray(kw["x0"]).ravel()[3]))  # x, y, z, roll, ...
            return solver(**kw)
        call.stats = solver.stats
        return call

    monkeypatch.setattr(WaypointProblem, "cold_solver", spied)
    solver = WaypointSolver(goc)
    q0 = np.array([[0.3, 0.0, 0.3, 0.0, 0.0, 0.0]])
    statuses = [solver.solve(frozenset(goc.nodes), {}, q0, np.zeros((0, 3))).status
                for _ in range(solves)]
    return statuses, rolls


def test_each_failed_solve_restarts_from_the_next_angle_guess(monkeypatch):
    # no height is both >= 0.5 and <= 0.4: every solve fails, each from a new start
    statuses, rolls = _starts(monkeypatch, "'height(?x.ee) >= 0.5', 'height(?x.ee) <= 0.4'", 6)
    assert all(not s.usable for s in statuses)
    assert rolls == [0.05, 0.2, -0.2, 0.4, -0.4, 0.2]


def test_a_solved_problem_starts_warm_and_from_the_default_guess(monkeypatch):
    statuses, rolls = _starts(monkeypatch, "'height(?x.ee) >= 0.2'", 2)
    assert statuses[0] == SolveStatus.SOLVED
    assert rolls == [0.05]  # the second solve is warm
