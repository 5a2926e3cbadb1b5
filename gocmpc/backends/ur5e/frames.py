"""Frame maths for the UR5e backend: world <-> robot base, rotation vectors, tool angles.

UR controllers speak poses as ``[x, y, z, rx, ry, rz]`` in the *base* frame with the
orientation as a rotation vector (axis * angle, rad). gocmpc speaks world-frame positions and
``rpy`` angles *relative to the neutral tool orientation* (gripper pointing down). This module
is the only place that converts between the two, so the convention is stated once:

* a base pose ``[x, y, z, roll, pitch, yaw]`` places the robot base in the world:
  ``p_world = R(rpy) @ p_base + xyz`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)``;
* the neutral tool orientation ``R0`` (world frame) defaults to ``Rx(pi)``: tool z along
  world -z, tool x along world +x;
* commanded angles are applied in the world frame on top of it:
  ``R_tool_world = R(angles) @ R0``, so ``yaw`` turns the gripper about the vertical.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gocmpc.rotation import matrix_to_rpy, rotation_matrix

#: neutral tool orientation in the world frame, as rpy: pointing straight down
NEUTRAL_RPY: tuple[float, float, float] = (float(np.pi), 0.0, 0.0)


def rotvec_to_matrix(v: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation vector (3,) -> rotation matrix (3, 3)."""
    v = np.asarray(v, dtype=float)
    theta = float(np.linalg.norm(v))
    if theta < 1e-12:
        return np.eye(3)
    k = v / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(theta) * kx + (1.0 - np.cos(theta)) * (kx @ kx)


def matrix_to_rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) -> rotation vector (3,), angle in [0, pi]; exact near pi too."""
    r = np.asarray(r, dtype=float)
    cos = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    theta = float(np.arccos(cos))
    if theta < 1e-9:
        return np.zeros(3)
    if np.pi - theta > 1e-4:
        axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
        return axis / (2.0 * np.sin(theta)) * theta
    # near pi the antisymmetric part vanishes; the axis is the dominant column of (R + I) / 2
    b = (r + np.eye(3)) / 2.0
    i = int(np.argmax(np.diag(b)))
    axis = b[:, i] / np.sqrt(max(b[i, i], 1e-12))
    axis /= np.linalg.norm(axis)
    # fix the sign from the (small) antisymmetric part so slightly-below-pi stays continuous
    s = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if float(s @ axis) < 0.0:
        axis = -axis
    return axis * theta


@dataclass(frozen=True)
class BaseFrame:
    """Where one robot base sits in the world, and its neutral tool orientation.

    ``rotation`` (3, 3) and ``translation`` (3,) map base coordinates to world coordinates;
    ``neutral`` (3, 3) is the tool orientation (world frame) that angles are relative to.
    """

    rotation: np.ndarray
    translation: np.ndarray
    neutral: np.ndarray

    @classmethod
    def from_pose(cls, base: tuple[float, ...] | np.ndarray,
                  neutral_rpy: tuple[float, ...] | np.ndarray = NEUTRAL_RPY) -> BaseFrame:
        """``base`` is (6,) [x, y, z, roll, pitch, yaw] of the base in the world."""
        b = np.asarray(base, dtype=float)
        return cls(rotation_matrix(b[3:6]), b[:3].copy(), rotation_matrix(np.asarray(neutral_rpy)))

    def world_to_base_pose(self, position: np.ndarray, angles: np.ndarray) -> list[float]:
        """World position (3,) and relative angles (3,) -> UR base pose [x,y,z,rx,ry,rz]."""
        p_base = self.rotation.T @ (np.asarray(position, dtype=float) - self.translation)
        r_world = rotation_matrix(np.asarray(angles, dtype=float)) @ self.neutral
        r_base = self.rotation.T @ r_world
        return [*map(float, p_base), *map(float, matrix_to_rotvec(r_base))]

    def base_pose_to_world(self, pose: list[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """UR base pose (6,) -> (world position (3,), angles relative to neutral (3,))."""
        p = np.asarray(pose, dtype=float)
        position = self.rotation @ p[:3] + self.translation
        r_world = self.rotation @ rotvec_to_matrix(p[3:6])
        return position, matrix_to_rpy(r_world @ self.neutral.T)

    def base_vector_to_world(self, v: np.ndarray) -> np.ndarray:
        """A free vector (3,) (velocity) from base to world coordinates."""
        return self.rotation @ np.asarray(v, dtype=float)
