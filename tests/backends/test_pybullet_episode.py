"""Whole episodes in PyBullet: a one-arm pick-place succeeds (ground truth and camera), a
knocked-out block is grasped again, and the command clean-up the arm driver does."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gocmpc.backends.pybullet import PyBulletBackend
from gocmpc.ir.compile import compile_spec
from gocmpc.ir.goc import Disturbance
from gocmpc.ir.scene import AgentInfo, ObjectInfo, Scene, SceneObject
from gocmpc.mpc.interface import AgentCommand, DisturbanceAction
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import load_spec, parse_spec_text

SPECS = Path(__file__).resolve().parents[2] / "specs"

TARGET = np.array([0.35, 0.0, 0.025])

PICK_PLACE = """
task: one_arm_pick_place
agents:
  arm: {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
objects:
  red: {shape: box, size: [0.05, 0.05, 0.05], position: [0.35, -0.25, 0.025], color: red}
plan:
  - {id: move, action: pick_place, args: [arm, red, [0.35, 0.0, 0.025]]}
success:
  - near(red.center, [0.35, 0.0, 0.025], 0.02)
"""


class JudgedBackend(PyBulletBackend):
    """Keeps what the run was judged on: the settled block pose and whether it was at rest."""

    final: np.ndarray | None = None
    rested: bool | None = None

    def settle(self, duration: float = 1.0):
        obs = super().settle(duration)
        self.final = self.object_pose("red")[0]
        self.rested = self.at_rest()
        return obs


@pytest.fixture(scope="module")
def pick_place():
    return compile_spec(parse_spec_text(PICK_PLACE, "one_arm_pick_place.yaml", "yaml"))


@pytest.mark.parametrize("camera", [False, True], ids=["ground_truth", "camera"])
def test_one_arm_pick_place_succeeds(pick_place, camera):
    backend = JudgedBackend(camera=camera)
    r = run_episode(pick_place, backend, time_limit=20.0)
    assert r.success, r.reason
    assert backend.rested
    assert np.linalg.norm(backend.final - TARGET) < 0.02
    assert backend.unreachable_count == {"arm": 0}
    assert not any(e.kind == "reopen" for e in r.events)  # the hold never looked broken


def test_knocked_out_block_is_grasped_again(pick_place):
    knock = Disturbance("knock", "red", None, ("grasp", "red"), 0.6, None, None)
    backend = JudgedBackend()
    r = run_episode(pick_place, backend, time_limit=30.0, extra_disturbances=(knock,))
    reopened = [e for e in r.events if e.kind == "reopen"]
    assert reopened and reopened[0].node == "move.grasp"
    grasps = [e for e in r.events if e.kind == "grasp" and e.detail == "red"]
    assert len(grasps) >= 2
    assert r.success, r.reason
    assert np.linalg.norm(backend.final - TARGET) < 0.02


def test_a_knock_along_the_carry_takes_the_block_out_of_the_hand():
    # the carry runs along +x, away from the base, which is where the default knock throws:
    # the block flew beside the fingers, the still-closing hand welded it back the next
    # cycle, and the run went on with it 2 cm off-centre as if nothing had happened
    spec = PICK_PLACE.replace("[0.35, -0.25, 0.025]", "[0.33, -0.27, 0.025]") \
        .replace("[0.35, 0.0, 0.025]", "[0.52, -0.11, 0.025]")
    goc = compile_spec(parse_spec_text(spec, "carry_knock.yaml", "yaml"))
    knock = Disturbance("knock", "red", None, ("grasp", "red"), 0.4, None, None)
    r = run_episode(goc, PyBulletBackend(), time_limit=30.0, extra_disturbances=(knock,))
    assert [e.node for e in r.events if e.kind == "reopen"][:1] == ["move.grasp"], r.events
    assert len([e for e in r.events if e.kind == "grasp" and e.detail == "red"]) >= 2
    assert r.success, r.reason


def _arm(dof: str = "xyz") -> AgentInfo:
    return AgentInfo("a", "ur5e", (0.0, -0.5, 0.0), dof, (0.35, -0.25, 0.2), 0.5, 2.0, 0.85)


def _block() -> SceneObject:
    info = ObjectInfo("b", "box", (0.05, 0.05, 0.05), (0.35, -0.25, 0.025), (0.0, 0.0, 0.0),
                      {"center": (0.0, 0.0, 0.0)})
    return SceneObject(info, np.array([0.35, -0.25, 0.025]), np.zeros(3))


def _hold(b: PyBulletBackend, position, gripper=None, yaw: float = 0.0, t: float = 0.6):
    angles = np.tile([0.0, 0.0, yaw], (5, 1))
    b.command({"a": AgentCommand(np.tile(position, (5, 1)), np.zeros((5, 3)), angles, 0.1,
                                 gripper)})
    b.advance(t)


def test_uncontrolled_angles_stay_neutral_and_tool_stays_above_table():
    b = PyBulletBackend()
    try:
        b.start(Scene((_arm("xyz"),), (), 0))
        _hold(b, [0.35, -0.25, -0.05], yaw=0.5)  # yaw is not this agent's to control
        st = b.observe().agents["a"]
        assert np.abs(st.angles).max() < 0.02
        assert st.position[2] > 0.018  # finger tips (0.02 m below the TCP) not in the table
        assert b.floor_clamps["a"] >= 1
    finally:
        b.close()


def test_camera_follows_the_held_block_and_sees_it_fall():
    b = PyBulletBackend(camera=True)
    try:
        b.start(Scene((_arm(),), (_block(),), 0))
        _hold(b, [0.35, -0.25, 0.025])
        _hold(b, [0.35, -0.25, 0.025], "close", t=0.3)
        _hold(b, [0.40, -0.15, 0.25], "close", t=1.5)
        seen = b.observe().keypoints["b.center"]
        truth = b.true_keypoints()["b.center"]
        assert truth[2] > 0.2  # carried
        assert np.linalg.norm(seen - truth) < 0.01
        b.disturb(DisturbanceAction("knock", "b"))
        _hold(b, [0.30, -0.35, 0.35], t=2.0)  # out of the camera's way
        seen = b.observe().keypoints["b.center"]
        truth = b.true_keypoints()["b.center"]
        assert truth[2] < 0.05  # on the table again
        assert np.linalg.norm(seen[:2] - truth[:2]) < 0.01
        assert math.isfinite(float(seen[2]))
    finally:
        b.close()


def test_two_arms_fold_the_cloth_together():
    goc = compile_spec(load_spec(SPECS / "cloth_folding.yaml"))
    r = run_episode(goc, PyBulletBackend(), time_limit=15.0)
    grasped = {e.agent for e in r.events if e.kind == "grasp"}
    assert grasped == {"left", "right"}  # both arms pin their corner of the one cloth
    assert r.success, r.reason  # corners within 3 cm after settling
