"""UR5e kinematics and tool-orientation conventions shared by the PyBullet agents.

Forward and inverse kinematics are UR's closed form (the ``ur_analytic_ik`` package, standard
DH frames). The shipped URDF (``gocmpc/data/ur5e/ur5e.urdf``) uses the same DH frames, so the
URDF's ``flange`` link equals :func:`ur_analytic_ik.ur5e.forward_kinematics`.

Tool orientation convention (every agent kind): the *neutral* tool frame points the tool z
axis straight down with the tool x axis along world x, ``NEUTRAL = diag(1, -1, -1)``. A
commanded or measured ``angles`` triple (roll, pitch, yaw) is a rotation *in the world frame*
applied to the neutral frame: ``R_tool = rotation_matrix(angles) @ NEUTRAL``. So yaw turns the
gripper about the vertical, roll tilts it about world x (pouring), whatever the arm's base yaw.
The gripper's fingers close along the tool y axis (world -y at neutral).
"""

from __future__ import annotations

import math

import numpy as np
import ur_analytic_ik

from gocmpc.ir.scene import rotation_matrix

#: neutral tool rotation in the world: tool z down, tool x along world x
NEUTRAL = np.diag([1.0, -1.0, -1.0])
#: flange -> tool centre point (between the finger tips), m along the flange z axis
TCP_OFFSET = 0.09
#: joint position limits, rad (the elbow is kept within +-pi, as in UR's own descriptions)
JOINT_LOWER = np.array([-2 * math.pi, -2 * math.pi, -math.pi, -2 * math.pi, -2 * math.pi,
                        -2 * math.pi])
JOINT_UPPER = -JOINT_LOWER
#: joint speed limit, rad/s (UR5e: 180 deg/s on every joint)
JOINT_SPEED = math.pi
#: a home posture: elbow up, wrist down, used to seed the first IK solution
HOME = np.array([0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])


def tool_rotation(angles: np.ndarray) -> np.ndarray:
    """World rotation (3, 3) of the tool for ``angles`` rpy (3,) relative to neutral."""
    return rotation_matrix(np.asarray(angles, dtype=float)) @ NEUTRAL


def matrix_to_rpy(r: np.ndarray) -> np.ndarray:
    """Inverse of :func:`gocmpc.ir.scene.rotation_matrix` (R = Rz Ry Rx): rpy (3,)."""
    pitch = math.asin(max(-1.0, min(1.0, -float(r[2, 0]))))
    if abs(math.cos(pitch)) > 1e-9:
        roll = math.atan2(r[2, 1], r[2, 2])
        yaw = math.atan2(r[1, 0], r[0, 0])
    else:  # gimbal lock: put everything into yaw
        roll = 0.0
        yaw = math.atan2(-r[0, 1], r[1, 1])
    return np.array([roll, pitch, yaw])


def relative_angles(r_tool: np.ndarray) -> np.ndarray:
    """The ``angles`` rpy (3,) of a world tool rotation (3, 3), relative to neutral."""
    return matrix_to_rpy(r_tool @ NEUTRAL.T)


def pose_matrix(position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Homogeneous (4, 4) transform from a position (3,) and a rotation (3, 3)."""
    t = np.eye(4)
    t[:3, :3] = rotation
    t[:3, 3] = position
    return t


class UR5eKinematics:
    """Closed-form FK/IK of one UR5e whose DH base frame sits at ``base`` [x,y,z,r,p,y] (6,)."""

    def __init__(self, base: tuple[float, ...] | np.ndarray, tcp_offset: float = TCP_OFFSET):
        b = np.zeros(6)
        b[: len(base)] = np.asarray(base, dtype=float)
        self.base = pose_matrix(b[:3], rotation_matrix(b[3:]))
        self.base_inv = np.linalg.inv(self.base)
        self.flange_to_tcp = np.eye(4)
        self.flange_to_tcp[2, 3] = tcp_offset
        self.tcp_to_flange = np.linalg.inv(self.flange_to_tcp)

    def flange(self, q: np.ndarray) -> np.ndarray:
        """World pose (4, 4) of the flange for joints ``q`` (6,)."""
        return self.base @ ur_analytic_ik.ur5e.forward_kinematics(*(float(v) for v in q))

    def tcp(self, q: np.ndarray) -> np.ndarray:
        """World pose (4, 4) of the tool centre point for joints ``q`` (6,)."""
        return self.flange(q) @ self.flange_to_tcp

    def solutions(self, position: np.ndarray, rotation: np.ndarray) -> list[np.ndarray]:
        """Every closed-form joint solution (6,) placing the TCP at a world pose (<= 8)."""
        target = self.base_inv @ pose_matrix(position, rotation) @ self.tcp_to_flange
        return [np.asarray(s, dtype=float)
                for s in ur_analytic_ik.ur5e.inverse_kinematics(np.ascontiguousarray(target))]

    def inverse(self, position: np.ndarray, rotation: np.ndarray,
                near: np.ndarray) -> np.ndarray | None:
        """The solution closest to ``near`` (6,), each joint unwrapped by 2*pi towards it.

        Returns None if the pose is out of reach or no solution respects the joint limits.
        """
        best, best_cost = None, math.inf
        for s in self.solutions(position, rotation):
            if not np.all(np.isfinite(s)):
                continue
            # the same pose is reached with any joint shifted by 2*pi: take the nearest copy
            s = s + 2 * math.pi * np.round((near - s) / (2 * math.pi))
            s = np.where(s < JOINT_LOWER, s + 2 * math.pi, s)
            s = np.where(s > JOINT_UPPER, s - 2 * math.pi, s)
            if np.any(s < JOINT_LOWER) or np.any(s > JOINT_UPPER):
                continue
            cost = float(np.max(np.abs(s - near)))
            if cost < best_cost:
                best, best_cost = s, cost
        return best

    def home_seed(self, position: np.ndarray) -> np.ndarray:
        """A home posture (6,) with the shoulder turned towards a world ``position`` (3,)."""
        local = self.base_inv @ np.append(np.asarray(position, dtype=float), 1.0)
        seed = HOME.copy()
        # at q1 = 0 the DH arm stretches along the base's -x axis
        seed[0] = math.atan2(-local[1], -local[0])
        return seed
