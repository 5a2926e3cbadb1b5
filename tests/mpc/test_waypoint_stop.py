"""A run that stops because the waypoint problem has no solution names the relation the
solver stopped on (the row of the largest residual at IPOPT's last iterate) at the line
of the spec that wrote it, as a failed success test names its relation."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.solvers.status import SolveStatus
from gocmpc.solvers.waypoints import WaypointSolver
from gocmpc.spec.loader import parse_spec_text

# one stage asks the tool to be within 1 cm of a point 30 cm up and at least 50 cm up
SPEC = """task: stop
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
        waypoint: ['near(?x.ee, [0.5, 0.0, 0.3], 0.01)', 'height(?x.ee) >= 0.5']
settings:
  max_infeasible_cycles: 3
"""


def _goc(tmp_path: Path):
    path = tmp_path / "stop.yaml"
    path.write_text(SPEC)
    return path, compile_spec(parse_spec_text(SPEC, str(path), "yaml"))


def test_a_failed_waypoint_solve_locates_its_largest_residual(tmp_path):
    path, goc = _goc(tmp_path)
    q0 = np.array([[0.3, 0.0, 0.3, 0.0, 0.0, 0.0]])
    p0 = np.array([[0.5, 0.3, 0.02]] * len(goc.keypoint_keys()))
    res = WaypointSolver(goc).solve(frozenset(goc.nodes), {}, q0, p0)
    assert not res.status.usable and res.status != SolveStatus.FAILED
    assert res.worst.startswith("go.there: ")
    file, line, _ = res.worst_at.rsplit(":", 2)
    assert file == str(path)
    written = SPEC.splitlines()[int(line) - 1]
    relation = res.worst.removeprefix("go.there: ")
    assert relation.split("(")[0] in written, (relation, written)
    assert res.violation > 0.05  # the two relations are 19 cm apart


def test_the_stop_names_where_the_waypoint_solver_stopped(tmp_path):
    path, goc = _goc(tmp_path)
    episode = run_episode(goc, KinematicWorld(), seed=0, time_limit=30.0)
    assert not episode.success
    assert "no feasible waypoint solution for 3 consecutive cycles" in episode.reason
    tail = episode.reason.split("where it stopped (the largest residual):\n", 1)[1]
    first = tail.splitlines()[0]
    assert first.startswith(f"{path}:") and ": note: " in first
    assert "the waypoint solver stopped on `go.there: " in first
    assert "beyond its bounds by" in first


def test_an_unexplained_stop_with_one_node_left_does_not_speak_of_a_conflict_between_nodes():
    from types import SimpleNamespace

    from gocmpc.mpc.runner import _unexplained

    one = _unexplained(SimpleNamespace(remaining={"c_out.retreat"}))
    assert "c_out.retreat, the only node left" in one and "between nodes" not in one
    two = _unexplained(SimpleNamespace(remaining={"b.put", "a.put"}))
    assert "conflict between nodes (remaining: a.put, b.put)" in two
