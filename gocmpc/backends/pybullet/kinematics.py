"""UR5e kinematics for the PyBullet agents: re-exported from :mod:`gocmpc.geometry.ur5e`.

The one definition lives in the geometry package, which the controller side (the body model
for collision avoidance) uses too; this module keeps the backend's old import path working.
"""

from gocmpc.geometry.ur5e import (
    HOME,
    JOINT_LOWER,
    JOINT_SPEED,
    JOINT_UPPER,
    NEUTRAL,
    TCP_OFFSET,
    UR5eKinematics,
    matrix_to_rpy,
    pose_matrix,
    relative_angles,
    tool_rotation,
)

__all__ = ["HOME", "JOINT_LOWER", "JOINT_SPEED", "JOINT_UPPER", "NEUTRAL", "TCP_OFFSET",
           "UR5eKinematics", "matrix_to_rpy", "pose_matrix", "relative_angles", "tool_rotation"]
