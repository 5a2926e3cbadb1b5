"""PyBullet with collisions on: arms stop each other, and the contact report names the bodies
of every unplanned contact but not the planned grasp contact (backend module docstring)."""

from __future__ import annotations

import numpy as np
import pytest

from gocmpc.backends.pybullet import PyBulletBackend
from gocmpc.ir.scene import AgentInfo, ObjectInfo, Scene, SceneObject
from gocmpc.mpc.interface import AgentCommand, CollisionReport, CollisionSummary


def arm(name: str, base=(0.0, -0.5, 0.0, 0.0, 0.0, np.pi / 2), start=(0.0, 0.05, 0.2)):
    return AgentInfo(name, "ur5e", base, "xyz", start, 0.5, 2.0, 0.85)


def two_arms() -> Scene:
    return Scene((arm("left", (0.0, -0.5, 0.0), (0.30, -0.35, 0.30)),
                  arm("right", (0.0, 0.5, 0.0), (0.30, 0.35, 0.30))), (), 0)


def block(name: str, pos) -> SceneObject:
    info = ObjectInfo(name, "box", (0.05, 0.05, 0.05), pos, (0.0, 0.0, 0.0),
                      {"center": (0.0, 0.0, 0.0)})
    return SceneObject(info, np.array(pos, dtype=float), np.zeros(3))


def line_command(start, end, duration: float, dt: float = 0.1, gripper=None) -> AgentCommand:
    s = (dt * np.arange(1, int(round(duration / dt)) + 1) / duration)[:, None]
    return AgentCommand(start + (end - start) * s, np.tile((end - start) / duration,
                                                           (len(s), 1)),
                        np.zeros((len(s), 3)), dt, gripper)


def drive(b: PyBulletBackend, targets: dict, duration: float) -> list[CollisionReport]:
    """Command straight lines to ``targets`` and return the report after every 0.05 s."""
    obs = b.observe()
    b.command({n: line_command(obs.agents[n].position, np.asarray(t, dtype=float), duration)
               for n, t in targets.items()})
    reports = []
    for _ in range(int(round(duration / 0.05)) + 6):
        b.advance(0.05)
        reports.append(b.observe().collisions)
    return reports


@pytest.mark.parametrize("collide", [True, False])
def test_arms_driven_into_each_other_are_reported_and_collide_by_default(collide):
    b = PyBulletBackend() if collide else PyBulletBackend(agent_collisions=False)
    try:
        first = b.start(two_arms()).collisions
        assert first.contacts == () and first.min_clearance > 0.3
        # both tool points to the same spot between the arms
        reports = drive(b, {"left": (0.32, 0.03, 0.2), "right": (0.32, -0.03, 0.2)}, 1.0)
    finally:
        b.close()
    summary = CollisionSummary.of(reports)
    assert summary.contacts > 0
    a, _, c = summary.deepest.partition(" vs ")
    assert a.startswith("left.") and c.startswith("right.")
    assert summary.closest.startswith("left.") and " vs right." in summary.closest
    if collide:  # the default: the arms stop each other, nothing passes through
        assert summary.max_penetration < 0.005
    else:  # the debugging option: they pass through each other, and the report says so
        assert summary.max_penetration > 0.02
        assert summary.min_clearance == pytest.approx(-summary.max_penetration)


def test_grasped_block_is_exempt_and_a_neighbour_touched_is_reported():
    b = PyBulletBackend()
    try:
        # b2's near face is 1 cm from b1's: the open fingers, 6.2 cm off the tool axis
        # across it, come down on b2 while the gripper descends on b1
        b.start(Scene((arm("a"),), (block("b1", (0.0, 0.05, 0.025)),
                                    block("b2", (0.0, 0.13, 0.025))), 0))
        reports = drive(b, {"a": (0.0, 0.05, 0.11)}, 1.0)
        reports += drive(b, {"a": (0.0, 0.05, 0.025)}, 1.0)
        b.command({"a": line_command(b.observe().agents["a"].position,
                                     np.array([0.0, 0.05, 0.2]), 1.0, gripper="close")})
        for _ in range(20):
            b.advance(0.05)
            reports.append(b.contact_report())
        assert b.holder("b1") == "a"
    finally:
        b.close()
    bodies = {c.bodies for r in reports for c in r.contacts}
    assert bodies == {"a.gripper vs b2"}
    assert all(r.min_clearance is None for r in reports)  # one agent: no clearance


SWAP = """
task: swap
agents:
  left:  {kind: point, start: [0.30, -0.20, 0.20]}
  right: {kind: point, start: [0.30, 0.20, 0.20]}
actions:
  - name: go
    params: ['?a: agent', 'to: vector']
    stages:
      - {name: there, agents: ['?a'], waypoint: ['at(?a.ee, to)']}
plan:
  - {id: l, action: go, args: [left, [0.30, 0.20, 0.20]]}
  - {id: r, action: go, args: [right, [0.30, -0.20, 0.20]]}
settings:
  min_agent_distance: 0.0
  collision_avoidance: false
  max_penetration: LIMIT
"""


@pytest.mark.parametrize("limit", [0.005, 1.0])
def test_a_run_with_a_deep_unplanned_contact_is_not_a_success(limit):
    from gocmpc.ir.compile import compile_spec
    from gocmpc.mpc.runner import run_episode
    from gocmpc.spec.loader import parse_spec_text

    goc = compile_spec(parse_spec_text(SWAP.replace("LIMIT", str(limit)), "swap.yaml", "yaml"))
    # the grippers swap places through each other: with no avoidance and collisions off
    # (the debugging option) nothing keeps them apart, and the report sees them inside
    # each other
    r = run_episode(goc, PyBulletBackend(agent_collisions=False), seed=0, time_limit=4.0)
    assert r.collisions.max_penetration > 0.02
    assert r.collisions.deepest == "left.gripper vs right.gripper"
    if limit < r.collisions.max_penetration:
        assert not r.success
        assert r.reason.startswith("unplanned contact ")
        assert "left.gripper vs right.gripper" in r.reason and " mm deep" in r.reason
    else:  # a limit of 1 m lets the same run pass: the setting is what judges
        assert r.success, r.reason
    assert r.summary()["contacts"] == r.collisions.contacts > 0
