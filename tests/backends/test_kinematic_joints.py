"""The kinematic world reports UR5e joints from IK of its own pose (the body model's input)."""

from __future__ import annotations

import numpy as np

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.geometry.bodies import UR5eBody
from gocmpc.geometry.ur5e import tool_rotation
from gocmpc.ir.scene import AgentInfo, Scene
from gocmpc.mpc.interface import AgentCommand

ARM = AgentInfo("arm", "ur5e", (0.0, -0.5, 0.0, 0.0, 0.0, 0.0), "pose", (0.45, -0.2, 0.25),
                0.5, 1.0, 0.85)
POINT = AgentInfo("p", "point", (0.0, 0.5, 0.0, 0.0, 0.0, 0.0), "xyz", (0.4, 0.3, 0.2),
                  0.5, 1.0, 1.0)


def test_kinematic_world_reports_arm_joints_that_reach_its_pose():
    world = KinematicWorld()
    obs = world.start(Scene((ARM, POINT), (), 0))
    assert obs.agents["p"].joints is None
    body = UR5eBody(ARM)
    q0 = obs.agents["arm"].joints
    assert q0.shape == (6,)
    np.testing.assert_allclose(body.tool_poses(q0[None])[0, :3, 3], ARM.start, atol=1e-9)
    # move and tilt: the joints follow continuously and still reach the measured pose
    h = 10
    last = q0
    for k in range(1, 6):
        pos = np.tile(np.asarray(ARM.start) + k / 5 * np.array([0.05, 0.1, -0.05]), (h, 1))
        ang = np.tile(k / 5 * np.array([0.3, 0.0, 0.2]), (h, 1))
        world.command({"arm": AgentCommand(pos, np.zeros_like(pos), ang, 0.05)})
        world.advance(0.2)
        obs = world.observe()
        state = obs.agents["arm"]
        tool = body.tool_poses(state.joints[None])[0]
        np.testing.assert_allclose(tool[:3, 3], state.position, atol=1e-9)
        np.testing.assert_allclose(tool[:3, :3], tool_rotation(state.angles), atol=1e-9)
        assert np.max(np.abs(state.joints - last)) < 0.3
        last = state.joints
    assert np.abs(state.angles).max() > 0.05 and np.abs(state.joints - q0).max() > 0.05


def test_kinematic_world_joints_none_out_of_reach():
    far = AgentInfo("arm", "ur5e", (0.0, -0.5, 0.0, 0.0, 0.0, 0.0), "xyz", (3.0, 0.0, 0.2),
                    0.5, 1.0, 0.85)
    obs = KinematicWorld().start(Scene((far,), (), 0))
    assert obs.agents["arm"].joints is None
