"""Rigid scene objects in PyBullet: bodies built from primitive shapes, and their geometry.

Every object frame is the object's geometric centre (a box's centre, a cylinder's or cup's
mid-height on its axis, a sphere's centre), which is where ``SceneObject.position`` puts it and
where the body's centre of mass sits, so ``getBasePositionAndOrientation`` is the object pose.
A cup is an open thin-walled cylinder: a bottom disc plus ``CUP_WALLS`` boxes in a ring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gocmpc.errors import BackendError
from gocmpc.geometry.bodies import CUP_WALL  # noqa: F401 (liquid.py imports it from here)
from gocmpc.ir.scene import ObjectInfo, SceneObject

CUP_WALLS = 12
POINT_RADIUS = 0.01  # a ``point`` object is a small sphere of this radius unless sized, m

COLORS: dict[str, tuple[float, float, float, float]] = {
    "red": (0.85, 0.2, 0.2, 1.0), "green": (0.2, 0.7, 0.3, 1.0), "blue": (0.2, 0.35, 0.85, 1.0),
    "yellow": (0.9, 0.8, 0.2, 1.0), "orange": (0.95, 0.55, 0.15, 1.0),
    "purple": (0.6, 0.3, 0.75, 1.0), "white": (0.95, 0.95, 0.95, 1.0),
    "black": (0.1, 0.1, 0.1, 1.0), "grey": (0.6, 0.6, 0.6, 1.0), "gray": (0.6, 0.6, 0.6, 1.0),
    "brown": (0.55, 0.35, 0.2, 1.0), "pink": (0.95, 0.6, 0.7, 1.0),
}
DEFAULT_COLOR = (0.8, 0.5, 0.2, 1.0)


#: lateral friction of an object whose spec sets none (`friction:`)
DEFAULT_FRICTION = 0.8


def rgba(color: str | None) -> tuple[float, float, float, float]:
    """A colour name (see ``COLORS``) to rgba; unknown or missing names get a default."""
    return COLORS.get((color or "").lower(), DEFAULT_COLOR)


@dataclass(frozen=True)
class Geometry:
    """The dimensions of one rigid object, m: half extents (3,) of its bounding box."""

    shape: str
    size: tuple[float, ...]

    @property
    def half_extents(self) -> np.ndarray:
        s = self.size
        if self.shape == "box":
            return np.array(s[:3], dtype=float) / 2
        if self.shape in ("cylinder", "cup"):
            return np.array([s[0], s[0], s[1] / 2])
        r = s[0] if s else POINT_RADIUS
        return np.array([r, r, r])

    def surface_distance(self, local: np.ndarray) -> float:
        """Distance (>= 0) from a point (3,) in the object frame to the solid, m."""
        p = np.asarray(local, dtype=float)
        h = self.half_extents
        if self.shape == "box":
            q = np.abs(p) - h
        elif self.shape in ("cylinder", "cup"):
            q = np.array([math.hypot(p[0], p[1]) - h[0], abs(p[2]) - h[2]])
        else:
            return max(0.0, float(np.linalg.norm(p)) - h[0])
        return float(np.linalg.norm(np.maximum(q, 0.0)))


def geometry(info: ObjectInfo) -> Geometry:
    """The :class:`Geometry` of a rigid object, checking its size has enough numbers."""
    need = {"box": 3, "cylinder": 2, "cup": 2, "sphere": 1, "point": 0}
    if info.shape not in need:
        raise BackendError(f"object {info.name!r}: shape {info.shape!r} is not a rigid shape")
    if len(info.size) < need[info.shape] or any(v <= 0 for v in info.size[:need[info.shape]]):
        raise BackendError(f"object {info.name!r}: a {info.shape} needs {need[info.shape]} "
                           f"positive size values, got {list(info.size)}")
    return Geometry(info.shape, tuple(float(v) for v in info.size))


def create_rigid(pb, obj: SceneObject) -> int:
    """Create the body of a rigid object at its scene pose; returns the body id."""
    info = obj.info
    geo = geometry(info)
    color = rgba(info.color)
    h = geo.half_extents
    if info.shape == "box":
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=h.tolist())
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=h.tolist(), rgbaColor=color)
    elif info.shape == "cylinder":
        col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=h[0], height=2 * h[2])
        vis = pb.createVisualShape(pb.GEOM_CYLINDER, radius=h[0], length=2 * h[2],
                                   rgbaColor=color)
    elif info.shape == "cup":
        col, vis = _cup_shapes(pb, h[0], 2 * h[2], color)
    else:  # sphere, point
        col = pb.createCollisionShape(pb.GEOM_SPHERE, radius=h[0])
        vis = pb.createVisualShape(pb.GEOM_SPHERE, radius=h[0], rgbaColor=color)
    mass = 0.0 if info.fixed else float(info.mass)
    quat = pb.getQuaternionFromEuler([float(a) for a in obj.orientation])
    body = pb.createMultiBody(baseMass=mass, baseCollisionShapeIndex=col,
                              baseVisualShapeIndex=vis, basePosition=obj.position.tolist(),
                              baseOrientation=quat)
    friction = DEFAULT_FRICTION if info.friction is None else float(info.friction)
    pb.changeDynamics(body, -1, lateralFriction=friction, rollingFriction=1e-4,
                      spinningFriction=1e-3)
    return body


def _cup_shapes(pb, radius: float, height: float, color) -> tuple[int, int]:
    """Compound collision and visual shapes of an open cup centred at mid-height."""
    types, halves, frames, orients = [], [], [], []
    # the walls overlap a little so no gap opens between neighbouring boxes
    chord = 2 * radius * math.sin(math.pi / CUP_WALLS) * 1.05
    for k in range(CUP_WALLS):
        a = 2 * math.pi * k / CUP_WALLS
        rr = radius - CUP_WALL / 2
        types.append(pb.GEOM_BOX)
        halves.append([CUP_WALL / 2, chord / 2, height / 2])
        frames.append([rr * math.cos(a), rr * math.sin(a), 0.0])
        orients.append(pb.getQuaternionFromEuler([0, 0, a]))
    col = pb.createCollisionShapeArray(
        shapeTypes=[pb.GEOM_CYLINDER] + types,
        radii=[radius] + [0.0] * CUP_WALLS,
        halfExtents=[[0, 0, 0]] + halves,
        lengths=[CUP_WALL] + [0.0] * CUP_WALLS,
        collisionFramePositions=[[0, 0, -height / 2 + CUP_WALL / 2]] + frames,
        collisionFrameOrientations=[[0, 0, 0, 1]] + orients)
    vis = pb.createVisualShapeArray(
        shapeTypes=[pb.GEOM_CYLINDER] + types,
        radii=[radius] + [0.0] * CUP_WALLS,
        halfExtents=[[0, 0, 0]] + halves,
        lengths=[CUP_WALL] + [0.0] * CUP_WALLS,
        rgbaColors=[list(color)] * (CUP_WALLS + 1),
        visualFramePositions=[[0, 0, -height / 2 + CUP_WALL / 2]] + frames,
        visualFrameOrientations=[[0, 0, 0, 1]] + orients)
    return col, vis


def body_pose(pb, body: int) -> tuple[np.ndarray, np.ndarray]:
    """World position (3,) and rotation (3, 3) of a body's base."""
    pos, quat = pb.getBasePositionAndOrientation(body)
    return np.array(pos), np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)


def keypoints_world(info: ObjectInfo, position: np.ndarray,
                    rotation: np.ndarray) -> dict[str, np.ndarray]:
    """World keypoints ``object.keypoint`` -> (3,) of a rigid object at a pose."""
    return {f"{info.name}.{k}": position + rotation @ np.asarray(v, dtype=float)
            for k, v in info.keypoints.items()}
