"""Contacts and clearance of a kinematic scene, measured on the capsule body model.

The kinematic world lets everything pass through everything; this module tells it what passed
through what, with the same rules and names as the PyBullet backend's contact report (its
module docstring), so a test sees a collision without a simulator. Agents are their
:mod:`gocmpc.geometry.bodies` capsules (a UR5e at the joints of its closed-form IK), held
objects the capsules of their shape rigid with the tool (a cup the cage of thin capsules the
controller uses, :func:`gocmpc.geometry.bodies.shape_capsules`), free boxes and cylinders
exact (a can's capsules reach 1.5-2.5 cm past its top, so the wrist of an arm grasping it
counted as a 1 cm contact), other free rigid shapes the same capsules, the table the plane
z = 0.

Capsules *contain* the bodies they stand for, so the figures are conservative: a 5 cm cube
held in a gripper is a capsule reaching 1.45 to 2.2 cm past its faces, and a palm reaches
1.7 cm past its ends along the finger axis. A distance here may thus be up to ~2 cm smaller than PyBullet's for
the same poses; never larger.

Planned, and not reported (as in PyBullet): an agent with what it holds; the gripper of an
agent holding nothing with the free object nearest its TCP within ``GRASP_ZONE``; a held
object resting on a free object (normal within 45 degrees of vertical) and a held object
with the table; an arm's base and shoulder with the table; free objects with each other and
the table; cloth. The gripper meets the table as its exact boxes (a backend keeps the finger
tips 1 mm above it; the capsules reach 0.7 mm past them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gocmpc.geometry.bodies import shape_capsule, shape_capsules
from gocmpc.geometry.distance import (
    capsule_box_distance,
    capsule_cylinder_distance,
    capsule_distance,
    capsule_plane_distance,
)
from gocmpc.mpc.interface import CollisionReport, Contact

#: how far (m) from its TCP the free object an empty gripper may touch lies
GRASP_ZONE = 0.05
#: arm-to-arm clearance is measured up to this distance, m (farther: not reported)
CLEARANCE_RANGE = 1.0
#: a held object touching a free one along a normal this close to vertical rests on it
RESTING_NORMAL_Z = math.cos(math.radians(45.0))
#: the parts of an arm that stand on the table
MOUNTED_PARTS = ("base", "shoulder")


@dataclass(frozen=True)
class AgentCapsules:
    """One agent's capsules in the world: endpoints ``a``, ``b`` (K, 3), ``radius`` (K,),
    ``parts`` (K,) report names (``left.wrist_2``, ``held red``), ``held`` (K,) bool (the
    capsule is a held object), ``gripper`` (K,) bool (palm or finger), ``mounted`` (K,)
    bool (stands on the table); ``tcp`` (3,) and whether it holds anything;
    ``gripper_low``: the height of the gripper's lowest point (m, exact: its boxes, for the
    table, which the capsules would touch 0.7 mm early), None for the capsules' own."""

    name: str
    a: np.ndarray
    b: np.ndarray
    radius: np.ndarray
    parts: tuple[str, ...]
    held: np.ndarray
    gripper: np.ndarray
    mounted: np.ndarray
    tcp: np.ndarray
    holding: bool
    gripper_low: float | None = None


@dataclass(frozen=True)
class FreeObject:
    """A free rigid object: its world ``pose`` (4, 4), ``shape`` and ``size`` as in the spec."""

    name: str
    pose: np.ndarray
    shape: str
    size: tuple[float, ...]

    @property
    def bound(self) -> float:
        """Radius (m) of a sphere about the object's centre that contains it."""
        if self.shape == "box":
            return float(np.linalg.norm(np.asarray(self.size[:3]) / 2))
        la, _, r = shape_capsule(self.shape, self.size, f"object {self.name!r}")
        return float(np.linalg.norm(la)) + r

    def distance(self, a: np.ndarray, b: np.ndarray, r: np.ndarray) -> tuple[np.ndarray,
                                                                            np.ndarray]:
        """Signed distances (K,) of capsules (a, b (K, 3), r (K,)) to the object, and the
        unit normals (K, 3) from the object towards each capsule."""
        if self.shape == "box":
            d = capsule_box_distance(a, b, r, self.pose, np.asarray(self.size[:3]) / 2)
            return d.distance, d.normal
        if self.shape == "cylinder":
            d = capsule_cylinder_distance(a, b, r, self.pose, self.size[0], self.size[1])
            return d.distance, d.normal
        caps = shape_capsules(self.shape, self.size, f"object {self.name!r}")
        rot, pos = self.pose[:3, :3], self.pose[:3, 3]
        la = np.array([c[0] for c in caps]) @ rot.T + pos  # (C, 3)
        lb = np.array([c[1] for c in caps]) @ rot.T + pos
        rr = np.array([c[2] for c in caps])
        d = capsule_distance(a[:, None], b[:, None], np.asarray(r)[:, None], la[None],
                             lb[None], rr[None])  # (K, C): the nearest capsule of the object
        pick = np.argmin(d.distance, axis=1)
        rows = np.arange(len(pick))
        return d.distance[rows, pick], d.normal[rows, pick]

    def point_distance(self, point: np.ndarray) -> float:
        """Distance (m; < 0 inside) of a point (3,) to the object (a box or a cylinder
        exactly)."""
        if self.shape == "box":
            q = np.abs(self.pose[:3, :3].T @ (point - self.pose[:3, 3])) - np.asarray(
                self.size[:3]) / 2
            return float(np.linalg.norm(np.maximum(q, 0.0)) + min(float(q.max()), 0.0))
        d, _ = self.distance(point[None], point[None], np.zeros(1))
        return float(d[0])


def held_capsules(tool: np.ndarray, in_tool: np.ndarray, shape: str, size: tuple[float, ...],
                  name: str) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """World endpoints (3,), (3,) and radius of each of a held object's capsules
    (:func:`shape_capsules`): the tool pose (4, 4) times the object's pose in the tool frame
    (4, 4) fixed at the grasp."""
    t = tool @ in_tool
    return [(t[:3, :3] @ la + t[:3, 3], t[:3, :3] @ lb + t[:3, 3], r)
            for la, lb, r in shape_capsules(shape, size, f"held object {name!r}")]


def measure(agents: list[AgentCapsules], free: list[FreeObject]) -> CollisionReport:
    """The :class:`CollisionReport` of a scene: unplanned contacts (deepest per pair of
    parts) and the smallest signed distance between different agents' capsules.

    Objects: a broad phase (each capsule against a sphere bounding the object) leaves only
    the pairs that may touch for the exact distance."""
    found: dict[tuple[str, str], float] = {}
    closest: tuple[float, str, str] | None = None

    def note(a: str, b: str, depth: float) -> None:
        key = (a, b) if a <= b else (b, a)
        found[key] = max(found.get(key, 0.0), depth)

    if not agents:
        return CollisionReport()
    # every capsule of every agent in one set: one call for all agent pairs, one for the
    # objects' broad phase
    a = np.vstack([x.a for x in agents])
    b = np.vstack([x.b for x in agents])
    r = np.concatenate([x.radius for x in agents])
    parts = [p for x in agents for p in x.parts]
    owner = np.repeat(np.arange(len(agents)), [len(x.parts) for x in agents])
    held = np.concatenate([x.held for x in agents])
    gripper = np.concatenate([x.gripper for x in agents])
    mounted = np.concatenate([x.mounted for x in agents])
    d = capsule_distance(a[:, None], b[:, None], r[:, None], a[None], b[None],
                         r[None]).distance  # (K, K)
    d = np.where(owner[:, None] < owner[None, :], d, np.inf)  # different agents, once
    for k, m in zip(*np.nonzero(d < 0.0), strict=True):
        note(parts[k], parts[m], -float(d[k, m]))
    k, m = np.unravel_index(int(np.argmin(d)), d.shape)
    if d[k, m] <= CLEARANCE_RANGE:
        closest = (float(d[k, m]), *sorted((parts[k], parts[m])))
    if free:
        centres = np.array([o.pose[:3, 3] for o in free])
        bounds = np.array([o.bound for o in free])
        # (K, M) lower bounds of the capsule-object distances
        low = capsule_distance(a[:, None], b[:, None], r[:, None], centres[None],
                               centres[None], bounds[None]).distance
        zone = np.full(len(parts), "", dtype=object)  # per capsule: its agent's grasp object
        for n, x in enumerate(agents):
            if x.holding:
                continue
            near = [(o.point_distance(x.tcp), o.name) for o, lo in
                    zip(free, np.linalg.norm(centres - x.tcp, axis=1) - bounds, strict=True)
                    if lo <= GRASP_ZONE]
            near = [z for z in near if z[0] <= GRASP_ZONE]
            if near:
                zone[owner == n] = min(near)[1]
        for m in np.nonzero(np.any(low < 0.0, axis=0))[0]:
            o = free[m]
            idx = np.nonzero(low[:, m] < 0.0)[0]
            dist, normal = o.distance(a[idx], b[idx], r[idx])
            planned = ((gripper[idx] & (zone[idx] == o.name))
                       | (held[idx] & (normal[:, 2] >= RESTING_NORMAL_Z)))
            for k in np.nonzero((dist < 0.0) & ~planned)[0]:
                note(parts[idx[k]], o.name, -float(dist[k]))
    table = capsule_plane_distance(a, b, r).distance
    exact = np.concatenate([np.full(len(x.parts), x.gripper_low is not None) for x in agents])
    for k in np.nonzero((table < 0.0) & ~held & ~mounted & ~(gripper & exact))[0]:
        note(parts[k], "table", -float(table[k]))
    for x in agents:
        if x.gripper_low is not None and x.gripper_low < 0.0:
            note(f"{x.name}.gripper", "table", -x.gripper_low)
    contacts = tuple(Contact(a, b, depth) for (a, b), depth in sorted(found.items()))
    if closest is None:
        return CollisionReport(contacts)
    return CollisionReport(contacts, closest[0], (closest[1], closest[2]))


def part_name(agent: str, capsule: str) -> str:
    """The report name of one of an agent's capsules (``held:red`` -> ``held red``)."""
    if capsule.startswith("held:"):
        return f"held {capsule[5:]}"
    # PyBullet names palm and fingers one part; a finger is several capsules (its tip strips)
    return f"{agent}.{'gripper' if capsule.startswith('finger_') else capsule}"
