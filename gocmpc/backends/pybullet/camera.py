"""Keypoints from a simulated depth camera: render, segment, back-project, fit each object.

One fixed camera looks straight down at the workspace (the objects' initial spread plus a
margin) and renders depth and segmentation with PyBullet's TinyRenderer. Each object's pixels
are back-projected to world points through the inverse of projection x view, and the object
pose is estimated from those points alone:

* box: the top face (points within ``TOP_BAND`` of the highest point) is fitted with a
  minimum-area rectangle. Its centre gives x, y; z is the top height minus the box's
  vertical half extent; yaw is the rectangle's angle, disambiguated by the known size
  (x vs y side) and, for the remaining symmetry (pi, or pi/2 for a square top), by the
  previous estimate. Roll and pitch are *assumed* to stay those of the scene (upright
  objects on a table); a tipped-over box is estimated as if it were upright.
* cylinder, cup: x, y is the centre of the points' xy bounding box (the rim's outermost
  points are always visible from above), z is the top height minus half the height; the
  yaw of a rotationally symmetric object cannot be seen and stays the scene's.
* sphere, point: a least-squares sphere of the known radius through the points.
* cloth: each keypoint is the visible cloth point farthest from the cloth's centroid in the
  keypoint's horizontal direction in the initial flat layout (for corners: the diagonals).
  This is right for a cloth lying open, shifted or slightly turned; it is *not* a cloth
  tracker: once a corner is lifted and carried or the cloth folded, the extreme points are
  no longer the corners (tracking each corner by its last estimate was tried and lets
  keypoints collapse onto one point). Use ground truth (``camera=False``) for folding.

Keypoints are the estimated pose applied to the known object-frame offsets. An object seen
too little (fewer points, or a smaller top face, than ``VISIBLE_FRACTION`` of what the camera
should see, e.g. hidden under a gripper) keeps its last estimate, which starts as the
scene's initial pose.

A held object is hidden under the gripper's palm for the whole carry, so its last estimate
would stay where it was picked up. Instead, while the backend reports that an agent holds it
(the gripper closed on it, which a real gripper senses too), its pose is carried along with
the holder's tool centre point: the last camera estimate is fixed in the tool frame when the
hold starts and moved with the tool's measured pose (forward kinematics) until the hold
ends, after which the camera takes over again as soon as it sees the object. A knocked-out
object is released by the backend at once, so the camera, not the hand, reports where it
fell. Poses of tilted objects (a cup being poured) are tracked only this way, while held.
"""

from __future__ import annotations

import math

import numpy as np

from gocmpc.backends.pybullet.cloth import Cloth
from gocmpc.backends.pybullet.objects import Geometry
from gocmpc.ir.scene import ObjectInfo, Scene, rotation_matrix

WIDTH, HEIGHT = 320, 240
FOV = 60.0  # vertical field of view, deg
NEAR, FAR = 0.1, 4.0
MARGIN = 0.15  # workspace margin around the objects' initial positions, m
TOP_BAND = 0.004  # points this close below the highest one belong to the top face, m
VISIBLE_FRACTION = 0.7
MIN_POINTS = 8


def _angle_distance(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def min_area_rectangle(xy: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Centre (2,), angle in [0, pi/2) and side lengths (2,) of the tightest box around xy.

    ``xy`` is (N, 2); a coarse search over angles is refined once around the best.
    """
    centre0 = xy.mean(axis=0)
    p = xy - centre0

    def extents(angles: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
        u = p[:, 0] * c + p[:, 1] * s
        v = -p[:, 0] * s + p[:, 1] * c
        return u, v, (u.max(1) - u.min(1)) * (v.max(1) - v.min(1))

    coarse = np.linspace(0.0, math.pi / 2, 90, endpoint=False)
    best = coarse[int(np.argmin(extents(coarse)[2]))]
    fine = best + np.linspace(-math.pi / 180, math.pi / 180, 41)
    u, v, area = extents(fine)
    k = int(np.argmin(area))
    angle = float(fine[k]) % (math.pi / 2)
    mid_u = (u[k].max() + u[k].min()) / 2
    mid_v = (v[k].max() + v[k].min()) / 2
    c, s = math.cos(fine[k]), math.sin(fine[k])
    centre = centre0 + np.array([mid_u * c - mid_v * s, mid_u * s + mid_v * c])
    sides = np.array([u[k].max() - u[k].min(), v[k].max() - v[k].min()])
    return centre, angle, sides


def fit_sphere(points: np.ndarray, radius: float, guess: np.ndarray) -> np.ndarray:
    """Centre (3,) of a sphere of known radius best fitting points (N, 3) (Gauss-Newton)."""
    c = guess.astype(float).copy()
    for _ in range(10):
        d = points - c
        n = np.linalg.norm(d, axis=1)
        n = np.where(n < 1e-9, 1e-9, n)
        r = n - radius
        jac = -d / n[:, None]
        step, *_ = np.linalg.lstsq(jac, -r, rcond=None)
        c += step
        if np.linalg.norm(step) < 1e-7:
            break
    return c


class CameraTracker:
    """Estimates every object's keypoints from one top-down depth + segmentation image."""

    def __init__(self, pb, scene: Scene, rigid: dict[str, tuple[int, ObjectInfo, Geometry]],
                 cloths: dict[str, Cloth]):
        self.pb = pb
        self.rigid = rigid
        self.cloths = cloths
        xy = np.array([o.position[:2] for o in scene.objects] or [[0.0, 0.0]])
        centre = (xy.min(axis=0) + xy.max(axis=0)) / 2
        half = max(float(np.max(np.abs(xy - centre))) + MARGIN, 0.3)
        # the narrower (vertical) field of view must hold the workspace
        height = half / math.tan(math.radians(FOV) / 2)
        self.eye = np.array([centre[0], centre[1], height])
        self.view = pb.computeViewMatrix(self.eye.tolist(), [centre[0], centre[1], 0.0],
                                         [0.0, 1.0, 0.0])
        self.projection = pb.computeProjectionMatrixFOV(FOV, WIDTH / HEIGHT, NEAR, FAR)
        v = np.array(self.view).reshape(4, 4).T
        p = np.array(self.projection).reshape(4, 4).T
        self.unproject = np.linalg.inv(p @ v)
        # metres per pixel at unit depth, for the expected size of a face in the image
        self.pixel_per_depth = 2 * math.tan(math.radians(FOV) / 2) / HEIGHT
        # last estimates: start from the scene's initial layout
        self.pose: dict[str, tuple[np.ndarray, float]] = {}
        self.rpy: dict[str, np.ndarray] = {}
        self.last: dict[str, np.ndarray] = {}
        for obj in scene.objects:
            self.rpy[obj.name] = np.array(obj.orientation, dtype=float)
            self.pose[obj.name] = (np.array(obj.position, dtype=float), float(obj.orientation[2]))
            self.last.update(obj.keypoint_world())
        # held objects: pose (local centre (3,), rotation (3, 3)) in the holder's tool frame
        self.in_hand: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.last_frame: tuple[np.ndarray, np.ndarray] | None = None
        self.directions: dict[str, dict[str, np.ndarray]] = {}
        for name, cloth in cloths.items():
            kps = cloth.keypoints()
            centre = cloth.nodes().mean(axis=0)
            dirs = {}
            for k, p in kps.items():
                d = p - centre
                d[2] = 0.0
                dirs[k] = d / max(float(np.linalg.norm(d)), 1e-9)
            self.directions[name] = dirs

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """World points (H, W, 3) and body id per pixel (H, W) (-1: background)."""
        pb = self.pb
        _, _, _, depth, seg = pb.getCameraImage(
            WIDTH, HEIGHT, self.view, self.projection, renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX)
        depth = np.asarray(depth, dtype=float).reshape(HEIGHT, WIDTH)
        seg = np.asarray(seg, dtype=np.int64).reshape(HEIGHT, WIDTH)
        body = np.where(seg < 0, -1, seg & ((1 << 24) - 1))
        # TinyRenderer samples pixel (i, j) at the integer point (i, H - 1 - j) of a bottom-up
        # raster (measured: pixel-centre coordinates are off by half a pixel)
        u = 2 * np.arange(WIDTH) / WIDTH - 1
        v = 1 - (2 * np.arange(HEIGHT) + 2) / HEIGHT
        uu, vv = np.meshgrid(u, v)
        ndc = np.stack([uu, vv, 2 * depth - 1, np.ones_like(depth)], axis=-1)
        world = ndc @ self.unproject.T
        points = world[..., :3] / world[..., 3:4]
        self.last_frame = (points, body)  # for viewers (gocmpc.viz), not for estimation
        return points, body

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (n, 2), (column, row), of world points (n, 3) in the image
        :meth:`render` makes (its pixel convention inverted)."""
        v = np.array(self.view).reshape(4, 4).T
        p = np.array(self.projection).reshape(4, 4).T
        x = np.c_[np.asarray(points, float).reshape(-1, 3), np.ones(len(points))] @ (p @ v).T
        ndc = x[:, :2] / x[:, 3:4]
        return np.c_[(ndc[:, 0] + 1) * WIDTH / 2, ((1 - ndc[:, 1]) * HEIGHT - 2) / 2]

    def keypoints(self, held: dict[str, tuple[np.ndarray, np.ndarray]] | None = None
                  ) -> dict[str, np.ndarray]:
        """Estimated keypoints ``object.keypoint`` -> world position (3,).

        ``held`` maps each rigid object an agent holds to its holder's tool pose (position
        (3,), rotation (3, 3)); those objects follow the tool (see the module docstring).
        """
        held = held or {}
        for name in [n for n in self.in_hand if n not in held]:
            del self.in_hand[name]
        points, body = self.render()
        for name, (bid, info, geo) in self.rigid.items():
            if name in held:
                self._follow_tool(name, *held[name])
                continue
            pts = points[body == bid]
            est = self._estimate_rigid(name, info, geo, pts)
            if est is None:
                continue
            centre, yaw = est
            self.pose[name] = (centre, yaw)
            rpy = self.rpy[name].copy()
            rpy[2] = yaw
            self._set_keypoints(name, centre, rotation_matrix(rpy))
        for name, cloth in self.cloths.items():
            pts = points[body == cloth.body]
            if len(pts) < MIN_POINTS:
                continue
            centre = pts.mean(axis=0)
            for k, d in self.directions[name].items():
                self.last[k] = pts[int(np.argmax((pts - centre) @ d))].copy()
        return {k: v.copy() for k, v in self.last.items()}

    def _set_keypoints(self, name: str, centre: np.ndarray, rotation: np.ndarray) -> None:
        for k, off in self.rigid[name][1].keypoints.items():
            self.last[f"{name}.{k}"] = centre + rotation @ np.asarray(off, dtype=float)

    def start_hold(self, name: str, tcp: np.ndarray, tool: np.ndarray) -> None:
        """An agent whose tool is at ``tcp`` (3,), ``tool`` (3, 3) just grasped ``name``: fix
        the object's last estimate in the tool frame."""
        centre, yaw = self.pose[name]
        rpy = self.rpy[name].copy()
        rpy[2] = yaw
        self.in_hand[name] = (tool.T @ (centre - tcp), tool.T @ rotation_matrix(rpy))

    def _follow_tool(self, name: str, tcp: np.ndarray, tool: np.ndarray) -> None:
        """Move a held object's estimate rigidly with its holder's tool pose."""
        if name not in self.in_hand:
            self.start_hold(name, tcp, tool)
        local, rel = self.in_hand[name]
        centre, rotation = tcp + tool @ local, tool @ rel
        self.pose[name] = (centre, math.atan2(rotation[1, 0], rotation[0, 0]))
        self._set_keypoints(name, centre, rotation)

    def _expected_pixels(self, area: float, height: float) -> float:
        depth = max(self.eye[2] - height, NEAR)
        return area / (depth * self.pixel_per_depth) ** 2

    def _estimate_rigid(self, name: str, info: ObjectInfo, geo: Geometry,
                        pts: np.ndarray) -> tuple[np.ndarray, float] | None:
        if len(pts) < MIN_POINTS:
            return None
        last_centre, last_yaw = self.pose[name]
        # world half extents at yaw 0 in the assumed roll and pitch
        tilt = self.rpy[name] * np.array([1.0, 1.0, 0.0])
        up = np.abs(rotation_matrix(tilt)) @ geo.half_extents
        if info.shape in ("sphere", "point"):
            centre = fit_sphere(pts, float(geo.half_extents[0]), pts.mean(axis=0)
                                - np.array([0.0, 0.0, geo.half_extents[0] / 2]))
            return centre, last_yaw
        top = float(pts[:, 2].max())
        if info.shape in ("cylinder", "cup"):
            lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
            if np.any(hi - lo < VISIBLE_FRACTION * 2 * geo.half_extents[0]):
                return None
            return np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, top - up[2]]), last_yaw
        face = pts[pts[:, 2] > top - TOP_BAND]
        # the top face's sides along the object's (yawed) x and y axes
        sx, sy = 2 * up[0], 2 * up[1]
        if len(face) < VISIBLE_FRACTION * self._expected_pixels(sx * sy, top):
            return None
        centre_xy, angle, sides = min_area_rectangle(face[:, :2])
        if abs(sx - sy) < 0.1 * max(sx, sy):
            period = math.pi / 2
        else:
            period = math.pi
            # the rectangle's first side runs along `angle`: is it the box's x side?
            if abs(sides[0] - sx) + abs(sides[1] - sy) > abs(sides[0] - sy) + abs(sides[1] - sx):
                angle += math.pi / 2
        candidates = [angle + period * k for k in range(-4, 5)]
        yaw = min(candidates, key=lambda a: _angle_distance(a, last_yaw))
        yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
        return np.array([centre_xy[0], centre_xy[1], top - up[2]]), yaw
