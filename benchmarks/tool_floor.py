"""Measure PyBullet's lowest tool (TCP) height: empty gripper, and holding a 5 cm block.

    python benchmarks/tool_floor.py

A UR5e is commanded to z = -0.05 m (below the table top at z = 0) and held there; the
printed height is where the TCP settles. The backend keeps the TCP at or above its floor
(gocmpc/backends/pybullet/agents.py): the finger tips reach 2 cm below the TCP, plus 1 mm
clearance; holding an object, the floor is raised so the object's underside stays 1 mm over
the table. Numbers quoted in docs/tutorial.md come from this script.
"""

from __future__ import annotations

import numpy as np

from gocmpc.backends.pybullet import PyBulletBackend
from gocmpc.ir.scene import AgentInfo, ObjectInfo, Scene, SceneObject
from gocmpc.mpc.interface import AgentCommand


def _hold(b: PyBulletBackend, position, gripper=None, t: float = 1.0) -> None:
    b.command({"a": AgentCommand(np.tile(position, (5, 1)), np.zeros((5, 3)),
                                 np.zeros((5, 3)), 0.1, gripper)})
    b.advance(t)


def main() -> None:
    arm = AgentInfo("a", "ur5e", (0.0, -0.5, 0.0), "xyz", (0.35, -0.25, 0.2), 0.5, 2.0, 0.85)
    info = ObjectInfo("b", "box", (0.05, 0.05, 0.05), (0.35, -0.25, 0.025), (0.0, 0.0, 0.0),
                      {"center": (0.0, 0.0, 0.0)})
    block = SceneObject(info, np.array([0.35, -0.25, 0.025]), np.zeros(3))
    b = PyBulletBackend()
    try:
        b.start(Scene((arm,), (block,), 0))
        _hold(b, [0.45, -0.25, -0.05])
        empty = b.observe().agents["a"].position[2]
        _hold(b, [0.35, -0.25, 0.025])
        _hold(b, [0.35, -0.25, 0.025], "close", 0.5)
        _hold(b, [0.35, -0.25, -0.05])
        obs = b.observe()
        held = obs.agents["a"].position[2]
        base = obs.keypoints["b.center"][2] - 0.025
    finally:
        b.close()
    print(f"empty gripper: lowest TCP height {empty * 1e3:.1f} mm")
    print(f"holding a 5 cm block by its centre: lowest TCP height {held * 1e3:.1f} mm "
          f"(block underside {base * 1e3:.1f} mm over the table)")


if __name__ == "__main__":
    main()
