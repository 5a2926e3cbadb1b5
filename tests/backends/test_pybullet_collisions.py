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
