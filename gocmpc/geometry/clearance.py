"""Scene-wide clearances: the closest approach between agents, and of agents to objects/table.

For run reports (the minimum arm-to-arm clearance of a run), for tests that must see a
collision without PyBullet, and for the real robot's safety layer. Every body is a
:class:`~gocmpc.geometry.bodies.Capsules` with the same leading shape (``()`` or ``(N,)``);
distances are signed (negative: the capsules overlap), in metres, and vectorised over all
capsule pairs and configurations at once.

A NaN endpoint (a configuration without joint solution) makes the clearance NaN: an unknown
clearance is never reported as a safe one.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from gocmpc.geometry.bodies import BodyLinearisation, Capsules, shape_capsule
from gocmpc.geometry.distance import (
    capsule_box_distance,
    capsule_distance,
    capsule_plane_distance,
)
from gocmpc.geometry.ur5e import pose_matrix, rotation_matrices
from gocmpc.ir.scene import ObjectInfo

#: capsules that stand on the table by construction and are never checked against it
TABLE_EXEMPT = ("base", "shoulder")


@dataclass(frozen=True)
class Clearance:
    """The closest pair: signed ``distance`` (m) between ``first`` and ``second``.

    ``first``/``second`` are ``(owner, part)``: an agent and one of its capsule names, or an
    object name / ``"table"`` with part ``""``. ``index`` is the configuration (a tuple into
    the leading shape) where the minimum occurs. ``distance`` is +inf if nothing was compared.
    """

    distance: float
    first: tuple[str, str]
    second: tuple[str, str]
    index: tuple[int, ...] = ()

    def describe(self) -> str:
        """``left/wrist_2 <-> right/held:cup 0.013 m``."""
        def name(p: tuple[str, str]) -> str:
            return f"{p[0]}/{p[1]}" if p[1] else p[0]
        return f"{name(self.first)} <-> {name(self.second)} {self.distance:.3f} m"


_NOTHING = Clearance(float("inf"), ("", ""), ("", ""))


def pair_distances(first: Capsules, second: Capsules) -> np.ndarray:
    """Signed distances (..., K1, K2) of every capsule of ``first`` to every one of ``second``."""
    return capsule_distance(first.a[..., :, None, :], first.b[..., :, None, :],
                            first.radius[:, None], second.a[..., None, :, :],
                            second.b[..., None, :, :], second.radius[None, :]).distance


def _argmin(values: np.ndarray) -> tuple[float, tuple[int, ...]]:
    """Minimum of an array and its index; NaN anywhere makes it NaN (at the first NaN)."""
    nan = np.isnan(values)
    flat = int(np.argmax(nan)) if nan.any() else int(np.argmin(values))
    idx = np.unravel_index(flat, values.shape)
    return float(values[idx]), tuple(int(i) for i in idx)


def pairwise_clearance(bodies: Mapping[str, Capsules]) -> Clearance:
    """The closest pair of capsules of two *different* agents over all configurations.

    ``bodies`` maps agent name -> capsules (same leading shape for all). Capsules of one agent
    are not compared with each other (self-collision is not modelled).
    """
    best = _NOTHING
    names = list(bodies)
    for i, n1 in enumerate(names):
        for n2 in names[i + 1:]:
            d = pair_distances(bodies[n1], bodies[n2])
            if d.size == 0:
                continue
            value, idx = _argmin(d)
            if np.isnan(value) or value < best.distance:
                best = Clearance(value, (n1, bodies[n1].names[idx[-2]]),
                                 (n2, bodies[n2].names[idx[-1]]), idx[:-2])
            if np.isnan(value):
                return best
    return best


@dataclass(frozen=True)
class Box:
    """An obstacle box: world ``pose`` (4, 4) of its centre and ``half_extents`` (3,), m."""

    name: str
    pose: np.ndarray
    half_extents: np.ndarray


def object_box(info: ObjectInfo, position: np.ndarray, orientation: np.ndarray) -> Box:
    """The box of a scene object at a pose: a box itself, the bounding box of a cylinder, cup
    or sphere (sizes as in the spec; the object frame is its geometric centre)."""
    a, b, r = shape_capsule(info.shape, info.size, f"object {info.name!r}")
    s = [float(v) for v in info.size]
    if info.shape == "box":
        half = np.array(s[:3]) / 2
    elif info.shape in ("cylinder", "cup"):
        half = np.array([s[0], s[0], s[1] / 2])
    else:
        half = np.full(3, r)
    rot = rotation_matrices(np.asarray(orientation, dtype=float))
    return Box(info.name, pose_matrix(np.asarray(position, dtype=float), rot), half)


def scene_clearance(bodies: Mapping[str, Capsules], boxes: Iterable[Box] = (),
                    table_height: float | None = 0.0,
                    exempt: Iterable[tuple[str, str]] = (),
                    table_exempt: Iterable[str] = TABLE_EXEMPT) -> Clearance:
    """The closest approach of any agent's capsules to the obstacle boxes and the table top.

    ``exempt`` (agent, object) pairs are skipped (the object an agent holds or is grasping:
    its own capsule ``held:<name>`` stands for it). Capsules named in ``table_exempt`` (the
    base and shoulder, mounted on the table) are not checked against the table;
    ``table_height`` None skips the table.
    """
    boxes = list(boxes)
    skip = set(exempt)
    table_skip = set(table_exempt)
    best = _NOTHING
    for agent, caps in bodies.items():
        keep = [b for b in boxes if (agent, b.name) not in skip]
        if keep:
            poses = np.stack([b.pose for b in keep])  # (B, 4, 4)
            halves = np.stack([b.half_extents for b in keep])  # (B, 3)
            d = _box_distances(caps, poses, halves)  # (..., K, B)
            value, idx = _argmin(d)
            if np.isnan(value) or value < best.distance:
                best = Clearance(value, (agent, caps.names[idx[-2]]), (keep[idx[-1]].name, ""),
                                 idx[:-2])
            if np.isnan(value):
                return best
        if table_height is not None:
            rows = [k for k, n in enumerate(caps.names) if n not in table_skip]
            if rows:
                sub = caps.select(rows)
                d = capsule_plane_distance(sub.a, sub.b, sub.radius, table_height).distance
                value, idx = _argmin(d)
                if np.isnan(value) or value < best.distance:
                    best = Clearance(value, (agent, sub.names[idx[-1]]), ("table", ""),
                                     idx[:-1])
                if np.isnan(value):
                    return best
    return best


def _box_distances(caps: Capsules, poses: np.ndarray, halves: np.ndarray) -> np.ndarray:
    """Signed distances (..., K, B) of K capsules to B boxes (poses (B, 4, 4), halves (B, 3))."""
    lead = caps.a.shape[:-1]  # (..., K)
    nb = poses.shape[0]
    a = np.broadcast_to(caps.a[..., :, None, :], lead + (nb, 3))
    b = np.broadcast_to(caps.b[..., :, None, :], lead + (nb, 3))
    r = np.broadcast_to(caps.radius[:, None], lead[-1:] + (nb,))
    pose = np.broadcast_to(poses, lead + (nb, 4, 4))
    half = np.broadcast_to(halves, lead + (nb, 3))
    return capsule_box_distance(a, b, r, pose, half).distance


@dataclass(frozen=True)
class PairLinearisation:
    """Signed distances of every capsule pair of two agents and their gradients wrt each
    agent's TCP position (orientation held): ``distance`` (N, K1, K2), ``grad_first`` and
    ``grad_second`` (N, K1, K2, 3). ``d(p1 + dp1, p2 + dp2) ~ d + g1 . dp1 + g2 . dp2``."""

    distance: np.ndarray
    grad_first: np.ndarray
    grad_second: np.ndarray


def pair_linearisation(first: BodyLinearisation, second: BodyLinearisation) -> PairLinearisation:
    """:class:`PairLinearisation` of two agents' bodies along their plans (same N).

    The envelope gradients of :func:`~gocmpc.geometry.distance.capsule_gradients` chained with
    each body's endpoint Jacobians: ``g1 = (1 - s) n^T da1 + s n^T db1``, ``g2 = -((1 - t)
    n^T da2 + t n^T db2)``.
    """
    c1, c2 = first.capsules, second.capsules
    res = capsule_distance(c1.a[..., :, None, :], c1.b[..., :, None, :], c1.radius[:, None],
                           c2.a[..., None, :, :], c2.b[..., None, :, :], c2.radius[None, :])
    n = res.normal  # (N, K1, K2, 3)
    s = res.s[..., None]
    t = res.t[..., None]
    g1 = (np.einsum("nijc,nicd->nijd", (1.0 - s) * n, first.da)
          + np.einsum("nijc,nicd->nijd", s * n, first.db))
    g2 = -(np.einsum("nijc,njcd->nijd", (1.0 - t) * n, second.da)
           + np.einsum("nijc,njcd->nijd", t * n, second.db))
    return PairLinearisation(res.distance, g1, g2)


@dataclass(frozen=True)
class ObstacleLinearisation:
    """Signed distances of an agent's capsules to fixed obstacles and their gradients wrt its
    TCP position: ``distance`` (N, K, B), ``grad`` (N, K, B, 3); obstacle b is ``names[b]``
    (boxes in order, then ``"table"`` if checked)."""

    distance: np.ndarray
    grad: np.ndarray
    names: tuple[str, ...]


def obstacle_linearisation(body: BodyLinearisation, boxes: Iterable[Box] = (),
                           table_height: float | None = 0.0,
                           table_exempt: Iterable[str] = TABLE_EXEMPT) -> ObstacleLinearisation:
    """:class:`ObstacleLinearisation` of one agent against boxes and the table top.

    Capsules named in ``table_exempt`` get distance +inf (and zero gradient) to the table.
    """
    caps = body.capsules
    boxes = list(boxes)
    dists, grads, names = [], [], []
    lead = caps.a.shape[:-1]  # (N, K)
    if boxes:
        nb = len(boxes)
        poses = np.stack([b.pose for b in boxes])
        halves = np.stack([b.half_extents for b in boxes])
        res = capsule_box_distance(np.broadcast_to(caps.a[..., None, :], lead + (nb, 3)),
                                   np.broadcast_to(caps.b[..., None, :], lead + (nb, 3)),
                                   np.broadcast_to(caps.radius[:, None], lead[-1:] + (nb,)),
                                   np.broadcast_to(poses, lead + (nb, 4, 4)),
                                   np.broadcast_to(halves, lead + (nb, 3)))
        s = res.s[..., None]
        g = (np.einsum("nkbc,nkcd->nkbd", (1.0 - s) * res.normal, body.da)
             + np.einsum("nkbc,nkcd->nkbd", s * res.normal, body.db))
        dists.append(res.distance)
        grads.append(g)
        names += [b.name for b in boxes]
    if table_height is not None:
        res = capsule_plane_distance(caps.a, caps.b, caps.radius, table_height)
        skip = np.array([n in set(table_exempt) for n in caps.names])
        s = res.s[..., None]
        g = (np.einsum("nkc,nkcd->nkd", (1.0 - s) * res.normal, body.da)
             + np.einsum("nkc,nkcd->nkd", s * res.normal, body.db))
        dists.append(np.where(skip, np.inf, res.distance)[..., None])
        grads.append(np.where(skip[:, None], 0.0, g)[..., None, :])
        names.append("table")
    if not dists:
        return ObstacleLinearisation(np.zeros(lead + (0,)), np.zeros(lead + (0, 3)), ())
    return ObstacleLinearisation(np.concatenate(dists, axis=-1), np.concatenate(grads, axis=-2),
                                 tuple(names))
