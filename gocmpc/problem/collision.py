"""Whole-arm collision avoidance for the horizon QP: linearised signed-distance rows.

Every agent is a set of capsules (:mod:`gocmpc.geometry.bodies`: a UR5e's links and gripper,
a point agent's gripper) plus a capsule for each object it holds, attached to the tool from the
grasp on. Objects that nobody holds are capsules standing where their keypoints are; the table
is the plane ``z = table_height``. At the horizon's linearisation points (the previous plan
shifted by one step: positions ``xbar_{i,k}`` and angles) each capsule pair's signed distance
``d`` and its gradient with respect to the agents' tool positions give one row per step,

    d_k + g_i,k . (x_i,k - xbar_i,k) + g_j,k . (x_j,k - xbar_j,k) >= margin,

a :class:`~gocmpc.problem.horizon.SeparationRows` row between two agents, or on one agent for
an object or the table. The gradient of a capsule endpoint with respect to the tool position
(orientation held) comes from the arm's Jacobian; a held object's capsule moves with the tool
one to one. Only pairs closer than ``margin + band`` at some step enter (the broad phase); the
QP's decomposition then adds a row to its block only when the plan comes near it.

Exempt, because touching them is the task: the agent and the object it is about to grasp or
has just released, and the object a held one is being put on (a hand-over: the taker and the
object the giver holds); a held object and the table; the gripper and the table (the backends
keep the finger tips above it), and the links mounted on it. The exemption is per (agent,
object): the gripper passing a neighbouring block is still kept ``margin`` away from it. What is not modelled: self-collision of one arm (its IK keeps to one
branch), the cloth (deformable), and an object's exact shape (capsules around it).

Units: metres; rows are in the horizon's position coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gocmpc.geometry.bodies import TOOL as TOOL_CAPSULE
from gocmpc.geometry.bodies import (
    BodyLinearisation,
    PointBody,
    linearise_all,
    make_body,
    shape_capsules,
)
from gocmpc.geometry.distance import capsule_distance, capsule_plane_distance
from gocmpc.geometry.ur5e import rotation_matrices
from gocmpc.ir.scene import AgentInfo, ObjectInfo
from gocmpc.ir.settings import CollisionSettings
from gocmpc.problem.horizon import SeparationRows
from gocmpc.problem.waypoints import Cut
from gocmpc.rotation import shortest_turn

#: capsule groups: a link of the arm, the gripper, an object held by the agent, and a real
#: arm's tool capsule (``bodies.TOOL``: the gripper as the UR5e backend's clearance guard
#: checks it between arms; kept from other agents only: round the TCP, it would keep the
#: gripper off the table and off the neighbours of what it grasps, which the palm and finger
#: capsules do)
ARM, GRIPPER, HELD, TOOL = 0, 1, 2, 3
#: links the table plane does not constrain: those mounted on it, and the upper arm, which
#: reaches the table only in an elbow-down posture - one the IK chain can pass through in the
#: model while the tool turns far (a 1.95 rad pour), pinning the arm to a table row it
#: cannot leave
FIXED_LINKS = ("base", "shoulder", "upper_arm")


@dataclass(frozen=True)
class ObjectCapsule:
    """An object as a capsule ``a -> b`` (3,) of ``radius`` (m), world frame."""

    name: str
    a: np.ndarray
    b: np.ndarray
    radius: float


@dataclass(frozen=True)
class BodySamples:
    """One agent's capsules at the H linearisation points.

    a, b: (H, K, 3) endpoints; radius (K,); group (K,) ARM/GRIPPER/HELD; owner (K,) the
    held object's name ("" for the agent's own links); da, db: (H, K, 3, 3) derivatives of
    the endpoints with respect to the tool position; names (K,) for reports.
    """

    a: np.ndarray
    b: np.ndarray
    radius: np.ndarray
    group: np.ndarray
    owner: tuple[str, ...]
    da: np.ndarray
    db: np.ndarray
    names: tuple[str, ...]


@dataclass
class Clearance:
    """Per agent pair, the smallest signed distance the rows saw at the first step (m; a
    lower bound where the broad phase left the pair out: then beyond the band); per agent
    capsule and object within the band, the same."""

    pairs: dict[tuple[int, int], float] = field(default_factory=dict)  # agents (i, j) -> m
    #: (agent i, its capsule's name, object) -> m, for the objects within the broad-phase band
    objects: dict[tuple[int, str, str], float] = field(default_factory=dict)


def _local_capsules(info: ObjectInfo) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """An object's capsules in its own frame (:func:`gocmpc.geometry.bodies.shape_capsules`)."""
    return shape_capsules(info.shape, info.size, f"object {info.name!r}")


def object_pose(info: ObjectInfo, keypoints: dict[str, np.ndarray]
                ) -> tuple[np.ndarray, np.ndarray] | None:
    """The object's centre (3,) and rotation (3, 3) from its observed keypoints (Kabsch on
    the keypoints it declares); None if none is observed. One keypoint gives no rotation;
    collinear ones (a cup's rim and base) give the shortest turn of their declared line onto
    the observed one, so the rotation about that line is identity's. (Kabsch leaves that
    turn to the SVD of a rank-one matrix: in PyBullet a standing cup's cage spun between
    cycles by up to its diameter, and the rows against it were made again in 75 of 205
    cycles of pick-and-pour.)"""
    local, world = [], []
    for k, v in info.keypoints.items():
        key = f"{info.name}.{k}"
        if key in keypoints:
            local.append(np.asarray(v, float))
            world.append(np.asarray(keypoints[key], float))
    if not world:
        return None
    local_a, world_a = np.array(local), np.array(world)
    lc, wc = local_a.mean(axis=0), world_a.mean(axis=0)
    rot = np.eye(3)
    if len(world) >= 2:
        spread = local_a - lc
        _, sv, line = np.linalg.svd(spread)
        if sv[0] > 0.0 and (len(sv) < 2 or sv[1] <= 1e-9 * sv[0]):
            seen = (world_a - wc).T @ (spread @ line[0])  # (3,) the observed line, scaled
            if np.linalg.norm(seen) > 0.0:
                rot = shortest_turn(line[0], seen / np.linalg.norm(seen))
            return wc - rot @ lc, rot
        u, _, vt = np.linalg.svd(spread.T @ (world_a - wc))
        d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
        candidate = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
        if np.all(np.isfinite(candidate)):
            rot = candidate
    return wc - rot @ lc, rot


class CollisionModel:
    """Bodies of every agent and the rows they give; build once per task. ``table_height``
    (m): the table top's z (``ControllerSettings.scene``)."""

    def __init__(self, agents: tuple[AgentInfo, ...], objects: tuple[ObjectInfo, ...],
                 settings: CollisionSettings, table_height: float):
        self.agents = agents
        self.table_height = float(table_height)
        self.index = {a.name: i for i, a in enumerate(agents)}
        self.bodies = [make_body(a) for a in agents]
        self.objects = {o.name: o for o in objects if not o.deformable}
        self.settings = settings
        self._seeds: dict[str, np.ndarray] = {}
        self._poses: dict[str, tuple] = {}  # name -> (keypoint bytes, pose, capsules)
        self._groups: dict[tuple[str, ...], np.ndarray] = {}  # capsule names -> groups
        self._table: dict[tuple[str, ...], np.ndarray] = {}  # capsule names -> table links
        # capsule names -> (the distinct names, each capsule's index into them)
        self._names: dict[tuple[str, ...], tuple[list[str], np.ndarray]] = {}
        # agent -> its gripper alone, and the radius (m) of a ball about the TCP holding it
        self._grippers: dict[str, tuple[PointBody, float]] = {}
        # per object: its capsules in its own frame, stacked (C, 3), (C, 3), (C,)
        self._local = {name: tuple(np.array(v) for v in zip(*_local_capsules(info),
                                                              strict=True))
                       for name, info in self.objects.items()}

    # ------------------------------------------------------------------ objects
    def pose(self, name: str, keypoints: dict[str, np.ndarray]
             ) -> tuple[np.ndarray, np.ndarray] | None:
        """:func:`object_pose` of object ``name``, recomputed only when its keypoints moved
        (most objects stand still most cycles)."""
        info = self.objects.get(name)
        if info is None:
            return None
        key = tuple(np.asarray(keypoints[k], float).tobytes() if k in keypoints else b""
                    for k in (f"{name}.{kp}" for kp in info.keypoints))
        hit = self._poses.get(name)
        if hit is None or hit[0] != key:
            hit = (key, object_pose(info, keypoints), None)  # capsules when asked for
            self._poses[name] = hit
        return hit[1]

    def _capsules(self, name: str) -> list[ObjectCapsule]:
        """The world capsules of object ``name`` at its last :meth:`pose`, made when first
        asked for (a held object's pose changes every cycle and its capsules are not
        needed)."""
        key, pose, capsules = self._poses[name]
        if capsules is None:
            centre, rotation = pose
            a, b, r = self._local[name]
            wa, wb = centre + a @ rotation.T, centre + b @ rotation.T
            capsules = [ObjectCapsule(name, wa[k], wb[k], float(r[k])) for k in range(len(r))]
            self._poses[name] = (key, pose, capsules)
        return capsules

    def obstacles(self, keypoints: dict[str, np.ndarray], carried: set[str]
                  ) -> list[ObjectCapsule]:
        """The capsules of every modelled object that nobody carries, where its keypoints
        put it (objects not observed are left out)."""
        out: list[ObjectCapsule] = []
        for name in self.objects:
            if name not in carried and self.pose(name, keypoints) is not None:
                out.extend(self._capsules(name))
        return out

    # ------------------------------------------------------------------ bodies
    def samples(self, agent: str, positions: np.ndarray, angles: np.ndarray,
                joints: np.ndarray | None, held: list[tuple[str, np.ndarray]]) -> BodySamples:
        """Capsules of ``agent`` at tool ``positions``/``angles`` (H, 3) with ``held`` objects
        (name, centre in the tool frame (3,)), the arm's IK seeded by ``joints`` (6,)."""
        return self.samples_all([(agent, positions, angles, joints, held)])[0]

    def samples_all(self, requests: list[tuple],
                    linearised: list[BodyLinearisation] | None = None) -> list[BodySamples]:
        """:meth:`samples` for several agents, one (agent, positions, angles, joints, held)
        each, with one stacked forward-kinematics pass (:meth:`linearise`), or with
        ``linearised``, that pass made beforehand for the same agents, positions and angles
        (the controller's preparation phase)."""
        if linearised is None:
            linearised = self.linearise([r[:4] for r in requests])
        return [self._finish(a, np.asarray(pos, float), np.asarray(ang, float), held, lin)
                for (a, pos, ang, _, held), lin in zip(requests, linearised, strict=True)]

    def linearise(self, requests: list[tuple]) -> list[BodyLinearisation]:
        """The arms' capsules, joints and Jacobians, one (agent, positions (N, 3), angles
        (N, 3), joints (6,) or None) each: the part of :meth:`samples_all` that needs neither
        the held objects nor the scene, so it can run before the observation it serves."""
        return linearise_all([(self.bodies[self.index[a]], np.asarray(pos, float),
                               np.asarray(ang, float),
                               joints if joints is not None else self._seeds.get(a))
                              for a, pos, ang, joints in requests])

    def _finish(self, agent: str, positions: np.ndarray, angles: np.ndarray,
                held: list[tuple[str, np.ndarray]], lin: BodyLinearisation) -> BodySamples:
        h = len(positions)
        q = lin.joints
        if q is not None:
            bad = ~np.all(np.isfinite(q), axis=1)
            if np.all(bad):
                # nowhere reachable: the tool-rigid gripper alone stands for the agent
                lin = PointBody(self.agents[self.index[agent]]).linearise(positions, angles)
                q = None
            elif np.any(bad):
                # an unreachable step borrows the nearest reachable one (the plan's geometry
                # there is the backend's problem; the rows stay finite)
                good = np.flatnonzero(~bad)
                pick = good[np.abs(np.arange(h)[:, None] - good[None]).argmin(axis=1)]
                q = q[pick]
                lin = type(lin)(type(lin.capsules)(lin.capsules.a[pick], lin.capsules.b[pick],
                                                   lin.capsules.radius, lin.capsules.names),
                                q, lin.da[pick], lin.db[pick])
        if q is not None:
            self._seeds[agent] = q[0]
        caps, da, db = lin.capsules, lin.da, lin.db
        names = tuple(caps.names)
        group = self._groups.get(names)
        if group is None:
            group = np.array([TOOL if n == TOOL_CAPSULE else
                              GRIPPER if ("gripper" in n or "finger" in n) else ARM
                              for n in names])
            self._groups[names] = group
        a, b, radius = np.asarray(caps.a, float), np.asarray(caps.b, float), \
            np.asarray(caps.radius, float)
        owner = [""] * len(names)
        extra_a, extra_b, extra_r = [], [], []
        rots = rotation_matrices(angles) if held else None  # (H, 3, 3)
        for name, local in held:
            shape = self._local.get(name)
            if shape is None:
                continue
            la, lb, r = shape
            # grasped upright in the neutral tool orientation, the object turns with the tool
            centres = positions + np.einsum("hij,j->hi", rots, local)
            extra_a.append(centres[:, None] + np.einsum("hij,cj->hci", rots, la))
            extra_b.append(centres[:, None] + np.einsum("hij,cj->hci", rots, lb))
            extra_r.append(r)
            names = names + (f"held:{name}",) * len(r)
            owner += [name] * len(r)
        if extra_a:
            k = sum(len(r) for r in extra_r)
            a = np.concatenate([a, *extra_a], axis=1)
            b = np.concatenate([b, *extra_b], axis=1)
            radius = np.concatenate([radius, *extra_r])
            group = np.concatenate([group, np.full(k, HELD)])
            eye = np.broadcast_to(np.eye(3), (h, k, 3, 3))
            da = np.concatenate([da, eye], axis=1)
            db = np.concatenate([db, eye], axis=1)
        return BodySamples(a, b, radius, group, tuple(owner), da, db, names)

    # ------------------------------------------------------------------ rows
    def rows(self, plan: np.ndarray, bodies: list[BodySamples | None],
             obstacles: list[ObjectCapsule], exempt: set[tuple[str, str]],
             active: np.ndarray, scene: bool = True, steps: int | None = None,
             meeting: frozenset[tuple[int, int]] = frozenset(),
             close: set[tuple[str, str]] = frozenset(),
             parts: frozenset[str] = frozenset({"agents", "objects", "table"})
             ) -> tuple[SeparationRows, Clearance]:
        """Rows for the horizon from the linearisation ``plan`` (M, S, >=3) and every
        agent's ``bodies`` (None: the agent is not modelled) at the S evaluated steps;
        ``exempt`` holds (agent, object) pairs whose contact is the task (module docstring);
        ``scene`` False leaves out the table (agent pairs and ``obstacles`` only). The rows
        cover ``steps`` horizon steps (default S), step k using the nearest evaluation,
        round(k / stride) (:meth:`CollisionSettings.evaluated`).
        Agent pairs in ``meeting``, and (agent, object) pairs in ``close``, keep
        ``close_margin`` apart instead of ``margin``. ``parts``: which rows to make, of
        "agents" (agent pairs), "objects" (agents and ``obstacles``) and "table" (the
        report has the pairs or the objects accordingly): the first and the last need
        only the plan and the bodies, so the controller makes them before the observation
        (:meth:`~gocmpc.mpc.controller.Controller.prepare_next`)."""
        s = self.settings
        n = plan.shape[1]
        h = n if steps is None else steps
        expand = np.minimum(np.rint(np.arange(h) / (s.stride if steps is not None else 1)
                                    ).astype(int), n - 1)
        rows = _Rows(h, s.margin, s.margin + s.band, expand, s.max_rows)
        report = Clearance()
        m = len(bodies)
        spheres = [None if b is None else _swept_spheres(b.a, b.b, b.radius) for b in bodies]
        # one ball per body, for the agent pairs only (most cycles make just the object rows)
        hulls = [None if sp is None or "agents" not in parts else _enclosing(*sp)
                 for sp in spheres]
        if obstacles:
            oa = np.array([ob.a for ob in obstacles])
            ob_ = np.array([ob.b for ob in obstacles])
            orad = np.array([ob.radius for ob in obstacles])
            ocentre, oreach = _swept_spheres(oa[None], ob_[None], orad)
            # per object name (the capsules of one object share it), as integer codes: the
            # masks and the report below are array operations, not loops over capsule pairs
            onames = list(dict.fromkeys(ob.name for ob in obstacles))
            ocode = {n: c for c, n in enumerate(onames)}
            ocodes = np.array([ocode[ob.name] for ob in obstacles])
        for i in range(m):
            bi = bodies[i]
            if bi is None:
                continue
            name_i = self.agents[i].name
            for j in range(i + 1, m) if "agents" in parts else ():
                bj = bodies[j]
                if bj is None or not (active[i] or active[j]):
                    continue
                gap = _hull_gap(hulls[i], hulls[j])
                if gap > rows.limit:
                    # the two bodies' balls are apart by more than the band: so is every
                    # capsule pair (their spheres lie inside), no row, and the gap is the
                    # report's lower bound (6 arms: 15 pairs, most of them across the table)
                    report.pairs[(i, j)] = gap
                    continue
                keep = self._pair_mask(bi, bj, name_i, self.agents[j].name, exempt)
                bound = _sphere_gap(spheres[i], spheres[j])  # (Ki, Kj) <= the distance
                near = keep & (bound < rows.limit)
                far = float(np.min(np.where(keep & ~near, bound, np.inf), initial=np.inf))
                report.pairs[(i, j)] = far
                if not np.any(near):
                    continue
                ki, kj = np.nonzero(near)
                d = capsule_distance(bi.a[:, ki], bi.b[:, ki], bi.radius[ki],
                                     bj.a[:, kj], bj.b[:, kj], bj.radius[kj])  # (H, P)
                report.pairs[(i, j)] = min(far, float(np.min(d.distance[0])))
                p = np.flatnonzero(np.any(d.distance < rows.limit, axis=0))
                rows.add(i, j, plan, d.distance[:, p], d.normal[:, p],
                         (bi, ki[p], d.s[:, p]), (bj, kj[p], d.t[:, p]),
                         margin=s.close_margin if (i, j) in meeting else None)
            if not active[i]:
                continue
            near = None
            if obstacles and "objects" in parts:
                # objects nobody holds, and never an object against the capsules holding it
                bound = _sphere_gap(spheres[i], (ocentre, oreach))
                near = (bound < rows.limit) & (bi.group != TOOL)[:, None]
                if np.any(near):
                    allowed = np.array([(name_i, n) not in exempt for n in onames])
                    owners = np.array([ocode.get(w, -1) for w in bi.owner])
                    near &= allowed[ocodes][None, :] & (owners[:, None] != ocodes[None, :])
            if near is not None and np.any(near):
                k, o = np.nonzero(near)
                d = capsule_distance(bi.a[:, k], bi.b[:, k], bi.radius[k],
                                     oa[o][None], ob_[o][None], orad[o])
                self._report_objects(report, i, bi, k, ocodes[o], onames, d.distance[0])
                p = np.flatnonzero(np.any(d.distance < rows.limit, axis=0))
                k, o = k[p], o[p]
                related = np.array([(name_i, n) in close for n in onames])[ocodes]
                fine = related[o] | (bi.group[k] == GRIPPER)
                rows.add(i, -1, plan, d.distance[:, p], d.normal[:, p], (bi, k, d.s[:, p]),
                         margin=np.where(fine, s.close_margin, s.margin))
            arm = self._table_links(bi)
            if scene and arm.size and "table" in parts:
                d = capsule_plane_distance(bi.a[:, arm], bi.b[:, arm], bi.radius[arm][None],
                                           self.table_height)
                k = np.flatnonzero(np.any(d.distance < rows.limit, axis=0))
                rows.add(i, -1, plan, d.distance[:, k], d.normal[:, k],
                         (bi, arm[k], d.s[:, k]))
        return rows.build(), report

    def _report_objects(self, report: Clearance, i: int, body: BodySamples, k: np.ndarray,
                        codes: np.ndarray, onames: list[str], gaps: np.ndarray) -> None:
        """The smallest first-step gap (m) per (capsule name, object) among the pairs
        (``body``'s capsules ``k``, objects ``codes`` into ``onames``, (P,) each) into
        ``report.objects``; several capsules share a name (a cup's cage), several pairs a
        key, hence a minimum per key."""
        names, code = self._names.get(body.names, (None, None))
        if names is None:
            names = list(dict.fromkeys(body.names))
            code = np.array([names.index(n) for n in body.names])
            self._names[body.names] = (names, code)
        key = code[k] * len(onames) + codes
        keys, inverse = np.unique(key, return_inverse=True)
        least = np.full(len(keys), np.inf)
        np.minimum.at(least, inverse, gaps)
        for kk, gap in zip(keys.tolist(), least.tolist(), strict=True):
            entry = (i, names[kk // len(onames)], onames[kk % len(onames)])
            report.objects[entry] = min(report.objects.get(entry, np.inf), gap)

    def _table_links(self, body: BodySamples) -> np.ndarray:
        """Indices of the capsules the table constrains: the arm links that move (the
        base and the shoulder stand on it), cached per capsule layout."""
        hit = self._table.get(body.names)
        if hit is None:
            hit = np.array([k for k, (n, g) in enumerate(zip(body.names, body.group,
                                                             strict=True))
                            if g == ARM and n not in FIXED_LINKS], dtype=int)
            self._table[body.names] = hit
        return hit

    def cuts(self, a: str, b: str, body_a: BodySamples, body_b: BodySamples,
             position_a: np.ndarray, position_b: np.ndarray, exempt: set[tuple[str, str]],
             count: int) -> list[Cut]:
        """Up to ``count`` linearised separations of two agents' bodies at one node (the
        closest capsule pairs within the broad-phase band, closest first), for the waypoint
        problem: ``coef_a . x_a + coef_b . x_b >= lower`` with positions (3,)."""
        m = len(self.agents)
        i, j = self.index[a], self.index[b]
        bodies: list[BodySamples | None] = [None] * m
        bodies[i], bodies[j] = body_a, body_b
        plan = np.zeros((m, 1, 3))
        plan[i, 0], plan[j, 0] = position_a, position_b
        active = np.zeros(m, dtype=bool)
        active[[i, j]] = True
        rows, _ = self.rows(plan, bodies, [], exempt, active, scene=False,
                            meeting=frozenset({(min(i, j), max(i, j))}))
        if not len(rows.agent_i):
            return []
        gi, gj = rows.coef_i[:, 0], rows.coef_j[:, 0]
        flip = rows.agent_i != i  # rows are (lower index, higher index)
        ga = np.where(flip[:, None], gj, gi)
        gb = np.where(flip[:, None], gi, gj)
        slack = rows.lower[:, 0] - ga @ position_a - gb @ position_b  # margin - distance
        order = np.argsort(-slack)[:count]
        return [Cut(ga[k].copy(), gb[k].copy(), float(rows.lower[k, 0])) for k in order]

    def gripper_clear_of(self, body: BodySamples, capsules: list[ObjectCapsule]) -> bool:
        """Whether the gripper (and what it holds) is farther than the margin plus half the
        broad-phase band from an object's ``capsules`` at the first step: a released object
        stops being exempt."""
        mask = (body.group == GRIPPER) | (body.group == HELD)
        if not np.any(mask):
            return True
        oa = np.array([ob.a for ob in capsules])
        ob_ = np.array([ob.b for ob in capsules])
        orad = np.array([ob.radius for ob in capsules])
        d = capsule_distance(body.a[0, mask][:, None], body.b[0, mask][:, None],
                             body.radius[mask][:, None], oa[None], ob_[None], orad[None])
        return bool(np.min(d.distance) > self.settings.margin + 0.5 * self.settings.band)

    def gripper_clearance(self, agent: str, position: np.ndarray, angles: np.ndarray,
                          obstacles: list[ObjectCapsule]) -> np.ndarray:
        """(Y,) the smallest signed distance (m) between ``agent``'s palm and open fingers,
        TCP at ``position`` (3,) with each of the tool ``angles`` (Y, 3) rad, and the
        ``obstacles``; inf where no obstacle comes within ``margin`` of the ball about the TCP
        that holds the gripper (the distance is then beyond the margin). The gripper alone,
        its capsules rigid with the TCP (as :class:`~gocmpc.geometry.bodies.PointBody`; no
        IK): whether the fingers touch an object, and which way a grasp lets them come down
        beside its object without landing in a neighbour."""
        angles = np.atleast_2d(np.asarray(angles, float))
        position = np.asarray(position, float)
        hit = self._grippers.get(agent)
        if hit is None:
            gripper = PointBody(self.agents[self.index[agent]])
            caps, _ = gripper.at_pose(np.zeros((1, 3)), np.zeros((1, 3)))
            reach = float(np.max(np.maximum(np.linalg.norm(caps.a[0], axis=-1),
                                            np.linalg.norm(caps.b[0], axis=-1))
                                 + caps.radius))  # the gripper lies in this ball, any angles
            hit = self._grippers[agent] = (gripper, reach)
        gripper, reach = hit
        # broad phase: the bounding balls of the gripper and of each obstacle
        oa = np.array([ob.a for ob in obstacles]).reshape(-1, 3)  # (O, 3)
        ob_ = np.array([ob.b for ob in obstacles]).reshape(-1, 3)
        orad = np.array([ob.radius for ob in obstacles])
        gap = np.linalg.norm(0.5 * (oa + ob_) - position, axis=-1) - \
            0.5 * np.linalg.norm(ob_ - oa, axis=-1) - orad - reach
        near = gap < self.settings.margin
        if not np.any(near):
            return np.full(len(angles), np.inf)
        oa, ob_, orad = oa[near], ob_[near], orad[near]
        positions = np.broadcast_to(position, (len(angles), 3))
        caps, _ = gripper.at_pose(positions, angles)
        d = capsule_distance(caps.a[:, :, None], caps.b[:, :, None], caps.radius[None, :, None],
                             oa[None, None], ob_[None, None], orad[None, None])  # (Y, K, O)
        return d.distance.reshape(len(angles), -1).min(axis=1)

    def capsules_of(self, name: str, keypoints: dict[str, np.ndarray]
                    ) -> list[ObjectCapsule] | None:
        """Object ``name``'s capsules where its keypoints put it (None: not modelled or not
        observed)."""
        if self.pose(name, keypoints) is None:
            return None
        return self._capsules(name)

    @staticmethod
    def _pair_mask(bi: BodySamples, bj: BodySamples, name_i: str, name_j: str,
                   exempt: set[tuple[str, str]]) -> np.ndarray:
        """(Ki, Kj) capsule pairs of two agents that must keep apart: all but a held object
        against the gripper of an agent that is about to take it (a hand-over) and an object
        both hold."""
        keep = np.ones((len(bi.names), len(bj.names)), dtype=bool)
        for ki, owner in enumerate(bi.owner):
            if owner and (name_j, owner) in exempt:
                keep[ki, :] = False
            if owner and owner in bj.owner:
                keep[ki, [k for k, o in enumerate(bj.owner) if o == owner]] = False
        for kj, owner in enumerate(bj.owner):
            if owner and (name_i, owner) in exempt:
                keep[:, kj] = False
        return keep


def _swept_spheres(a: np.ndarray, b: np.ndarray, radius: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """For capsules with endpoints ``a``, ``b`` (H, K, 3) over H steps and radii (K,): centres
    (K, 3) and radii (K,) of spheres that contain each capsule at every step (a segment lies
    in the convex hull of its ends), the broad phase's bound."""
    ends = np.concatenate([a, b], axis=0)  # (2H, K, 3)
    centre = 0.5 * (ends.min(axis=0) + ends.max(axis=0))
    reach = np.sqrt(((ends - centre) ** 2).sum(axis=-1)).max(axis=0)
    return centre, reach + radius


def _enclosing(centre: np.ndarray, radius: np.ndarray) -> tuple[np.ndarray, float]:
    """A ball (centre (3,), radius m) holding the spheres ``centre`` (K, 3), ``radius``
    (K,): one body's swept capsules at once."""
    middle = 0.5 * ((centre - radius[:, None]).min(axis=0) + (centre + radius[:, None]).max(axis=0))
    return middle, float(np.max(np.sqrt(((centre - middle) ** 2).sum(axis=-1)) + radius))


def _hull_gap(one: tuple[np.ndarray, float], two: tuple[np.ndarray, float]) -> float:
    """A lower bound of the distance between what two :func:`_enclosing` balls hold, m,
    less 1e-9 m so that rounding cannot make it exceed any sphere pair's
    :func:`_sphere_gap`."""
    d = one[0] - two[0]
    return float(np.sqrt(d @ d)) - one[1] - two[1] - 1e-9


def _sphere_gap(one: tuple[np.ndarray, np.ndarray], two: tuple[np.ndarray, np.ndarray]
                ) -> np.ndarray:
    """(K1, K2) lower bounds of the distances between the capsules the spheres contain."""
    gap = one[0][:, None] - two[0][None]
    return np.sqrt((gap ** 2).sum(axis=-1)) - one[1][:, None] - two[1][None]


def _gradient(body: BodySamples, k: np.ndarray, s: np.ndarray, normal: np.ndarray
              ) -> np.ndarray:
    """(H, P, 3) gradients of P distances with respect to the tool position through capsules
    ``k`` (P,), whose witnesses sit at parameters ``s`` (H, P) and move along ``normal``
    (H, P, 3)."""
    da, db = body.da[:, k], body.db[:, k]  # (H, P, 3, 3): d endpoint / d tool position
    return (1.0 - s)[..., None] * np.einsum("hpcx,hpc->hpx", da, normal) + \
        s[..., None] * np.einsum("hpcx,hpc->hpx", db, normal)


class _Rows:
    """Accumulates separation rows: P distances (H, P) at a time, linearised."""

    def __init__(self, steps: int, margin: float, limit: float, expand: np.ndarray,
                 most: int):
        self.steps, self.margin, self.limit, self.most = steps, margin, limit, most
        self.expand = expand  # (steps,) the evaluation each horizon step uses
        self.parts: list[tuple] = []

    def add(self, i: int, j: int, plan: np.ndarray, dist: np.ndarray, normal: np.ndarray,
            side_i: tuple, side_j: tuple | None = None,
            margin: float | np.ndarray | None = None) -> None:
        """Rows ``d + g_i . (x_i - xbar_i) [+ g_j . (x_j - xbar_j)] >= margin`` for the P
        distances ``dist`` (H, P) with unit ``normal`` (H, P, 3) pointing towards side i;
        a side is (body, capsule indices (P,), witness parameters (H, P)); ``j = -1``: one
        agent. Steps farther than the broad-phase limit get -inf."""
        if dist.shape[1] == 0:
            return
        if dist.shape[1] > self.most:
            keep = np.argsort(dist.min(axis=0), kind="stable")[:self.most]
            dist, normal = dist[:, keep], normal[:, keep]
            side_i = (side_i[0], side_i[1][keep], side_i[2][:, keep])
            if side_j is not None:
                side_j = (side_j[0], side_j[1][keep], side_j[2][:, keep])
            if isinstance(margin, np.ndarray):
                margin = margin[keep]
        gi = _gradient(side_i[0], side_i[1], side_i[2], normal)
        margin = self.margin if margin is None else margin
        rhs = margin - dist + np.einsum("hpc,hc->hp", gi, plan[i, :, :3])
        if side_j is not None:
            gj = _gradient(side_j[0], side_j[1], side_j[2], -normal)
            rhs += np.einsum("hpc,hc->hp", gj, plan[j, :, :3])
        else:
            gj = np.zeros_like(gi)
        p, e = dist.shape[1], self.expand
        self.parts.append((np.full(p, i), np.full(p, j), gi[e].transpose(1, 0, 2),
                           gj[e].transpose(1, 0, 2),
                           np.where(dist < self.limit, rhs, -np.inf)[e].T))

    def build(self) -> SeparationRows:
        if not self.parts:
            return SeparationRows.empty(self.steps)
        return SeparationRows(*(np.concatenate(x) for x in zip(*self.parts, strict=True)))
