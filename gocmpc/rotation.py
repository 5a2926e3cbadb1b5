"""Orientations as roll, pitch, yaw (rad): R = Rz(yaw) Ry(pitch) Rx(roll), the URDF convention.

The matrix is written once (:func:`_entries`) and built three ways: for one rpy (3,)
(:func:`rotation_matrix`), for a stack (..., 3) (:func:`rotation_matrices`) and for a CasADi
symbol (:func:`rotation_symbolic`, used by the problem builders). :func:`matrix_to_rpy` is
the inverse, :func:`nearest_rpy` the inverse closest to a reference (continuous measured
angles). A base module: it imports nothing of gocmpc (CasADi only when asked for).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: the three angles, in the order an rpy vector holds them
AXES = ("roll", "pitch", "yaw")


def _entries(cr: Any, sr: Any, cp: Any, sp: Any, cy: Any, sy: Any) -> tuple[tuple[Any, ...], ...]:
    """The rows of Rz(yaw) Ry(pitch) Rx(roll) from the cosines and sines of the angles (any
    type with ``*``, ``+``, ``-``: floats, arrays, CasADi symbols)."""
    return (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )


def rotation_matrix(rpy: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) for rpy (3,); returns (3, 3)."""
    r, p, y = (float(a) for a in rpy)
    return np.array(_entries(np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)))


def rotation_matrices(rpy: np.ndarray) -> np.ndarray:
    """Vectorised :func:`rotation_matrix`: rpy (..., 3) -> (..., 3, 3)."""
    rpy = np.asarray(rpy, dtype=float)
    c, s = np.cos(rpy), np.sin(rpy)
    rows = _entries(c[..., 0], s[..., 0], c[..., 1], s[..., 1], c[..., 2], s[..., 2])
    # filled in place: nested np.stack calls cost more than the arithmetic at these sizes
    out = np.empty(rpy.shape[:-1] + (3, 3))
    for i, row in enumerate(rows):
        for j, value in enumerate(row):
            out[..., i, j] = value
    return out


def rotation_symbolic(rpy: Any) -> Any:
    """:func:`rotation_matrix` as a 3x3 CasADi expression of a 3-vector of angles."""
    import casadi as ca

    r, p, y = rpy[0], rpy[1], rpy[2]
    rows = _entries(ca.cos(r), ca.sin(r), ca.cos(p), ca.sin(p), ca.cos(y), ca.sin(y))
    return ca.vertcat(*(ca.horzcat(*row) for row in rows))


def matrix_to_rpy(r: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotation_matrix`: a rotation (3, 3) -> rpy (3,); at gimbal lock
    (pitch = +-pi/2) the whole turn about z is put into yaw."""
    r = np.asarray(r, dtype=float)
    pitch = math.asin(max(-1.0, min(1.0, -float(r[2, 0]))))
    if abs(math.cos(pitch)) > 1e-9:
        roll = math.atan2(r[2, 1], r[2, 2])
        yaw = math.atan2(r[1, 0], r[0, 0])
    else:
        roll = 0.0
        yaw = math.atan2(-r[0, 1], r[1, 1])
    return np.array([roll, pitch, yaw])


#: |cos(pitch)| below this: roll and yaw are not separable (only roll -/+ yaw is)
GIMBAL_EPS = 1e-4


def _nearest_turn(value: float, near: float) -> float:
    """``value`` shifted by whole turns to lie within pi of ``near``."""
    return value + 2.0 * math.pi * round((near - value) / (2.0 * math.pi))


def nearest_rpy(r: np.ndarray, near: np.ndarray) -> np.ndarray:
    """The rpy (3,) of rotation ``r`` (3, 3) closest to ``near`` (3,) among all that give it.

    Every rotation has two rpy triples, ``(roll, pitch, yaw)`` and ``(roll + pi, pi - pitch,
    yaw + pi)``, each up to whole turns, and at pitch = +-pi/2 a line of them (only roll - yaw,
    or roll + yaw, is fixed). :func:`matrix_to_rpy` always answers with |pitch| <= pi/2, so a
    tool tipped past pi/2 (a pour) would jump to the other triple between two cycles and the
    controller would steer roll and yaw through half a turn to "return". Measured angles are
    read with this function against the previous ones instead, so they stay continuous."""
    near = np.asarray(near, dtype=float).reshape(3)
    roll, pitch, yaw = (float(v) for v in matrix_to_rpy(r))
    if abs(math.cos(pitch)) < GIMBAL_EPS:
        p = _nearest_turn(pitch, near[1])
        sign = 1.0 if math.sin(pitch) > 0 else -1.0
        # pitch +pi/2 fixes roll - yaw, -pi/2 fixes roll + yaw: split what is free evenly
        fixed = roll - sign * yaw
        fixed = _nearest_turn(fixed, near[0] - sign * near[2])
        free = near[0] + sign * near[2]
        return np.array([0.5 * (free + fixed), p, sign * 0.5 * (free - fixed)])
    best = None
    for cand in ((roll, pitch, yaw), (roll + math.pi, math.pi - pitch, yaw + math.pi)):
        c = np.array([_nearest_turn(v, n) for v, n in zip(cand, near, strict=True)])
        if best is None or np.abs(c - near).max() < np.abs(best - near).max():
            best = c
    return best


def shortest_turn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation (3, 3) of least angle that takes unit vector ``a`` (3,) to unit vector
    ``b`` (3,): about ``a x b``; for opposite vectors a half turn about an axis normal to
    ``a`` (the one nearest x, else y)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    v, c = np.cross(a, b), float(a @ b)
    if c <= -1.0 + 1e-12:
        ref = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        axis = np.cross(a, ref)
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + k + k @ k / (1.0 + c)
