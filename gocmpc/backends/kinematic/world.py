"""A simulator-free world: point end-effectors and rigid keypoint groups.

Agents follow their commanded horizon exactly, within their speed limit; grippers hold
objects by the shared keypoint-grasp model (:class:`gocmpc.backends.grasps.KeypointGrasps`:
a closing gripper attaches every object with a keypoint within ``grasp_radius`` of the
end-effector, the nearest keypoint only for cloth; attached keypoints move rigidly with the
agent, rotation included). A released rigid object settles: it drops straight down onto the
highest support whose top face its centre is over (another free object, the bottom of an
upright cup it fits in, else the table at z = 0; one let go partly into a support, its centre
still above the support's top, rests on it), so a block let go off its base's centre
falls past it as it would in PyBullet (it does not tip or slide; cloth and ``point`` objects
stay where they are let go). Disturbances move
objects, knock them out of a gripper, or disable an agent. Integration runs at ``substep``
seconds; everything is deterministic given the scene.

UR5e agents also report ``AgentState.joints``: the closed-form IK of their own TCP pose
(:meth:`gocmpc.geometry.bodies.UR5eBody.joints_for`), seeded by the joints reported last, so the
body model sees the same arm posture a real arm tracking this pose would have (None while the
pose is out of the arm's reach; point agents None).

Nothing stops anything from passing through anything, but every observation says what did
(:meth:`KinematicWorld.contact_report`, :mod:`gocmpc.backends.kinematic.contacts`): the unplanned contacts
and the smallest arm-to-arm clearance on the capsule body model, a UR5e at those joints, a
held rigid object moving with the tool from the grasp on.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from gocmpc.backends.grasps import KeypointGrasps
from gocmpc.backends.kinematic.contacts import (
    AgentCapsules,
    FreeObject,
    held_capsules,
    measure,
    part_name,
)
from gocmpc.errors import BackendError
from gocmpc.geometry.bodies import CUP_WALL, UR5eBody, gripper_lowest, make_body, tool_floor
from gocmpc.geometry.ur5e import pose_matrix, tool_rotation
from gocmpc.ir.scene import ObjectInfo, Scene, rotation_matrix
from gocmpc.mpc.interface import (
    AgentCommand,
    AgentState,
    CollisionReport,
    DisturbanceAction,
    Observation,
)


@dataclass
class _Agent:
    position: np.ndarray
    velocity: np.ndarray
    angles: np.ndarray
    max_speed: float
    closed: bool = False
    enabled: bool = True
    command: AgentCommand | None = None
    command_time: float = 0.0
    command_start: tuple[np.ndarray, np.ndarray] | None = None
    command_offset: float = 0.0  # s after command_time at which the command was received
    command_velocity: np.ndarray | None = None  # (3,) velocity then (a late command)
    body: UR5eBody | None = None  # articulated agents only: for their joints
    seed: np.ndarray | None = None  # the last joints found (6,), the next IK's seed
    #: the lowest TCP height that presses nothing the tool carries into the table, m
    floor: float = tool_floor()
    floor_clamps: int = 0  # commands that needed the floor


class KinematicWorld:
    """The Backend protocol over an ideal kinematic model (tests and benchmarks)."""

    name = "kinematic"
    #: its contact report is on conservative capsules (gocmpc.backends.kinematic.contacts): reported, not
    #: a reason for a run to fail (gocmpc.mpc.runner)
    contacts_are_physical = False

    def __init__(self, grasp_radius: float = 0.03, substep: float = 0.01,
                 noise_std: float = 0.0, seed: int = 0):
        self.grasp_radius = grasp_radius
        self.substep = substep
        self.noise_std = noise_std
        self.rng = np.random.default_rng(seed)
        self.time = 0.0
        self.agents: dict[str, _Agent] = {}
        self.grasps = KeypointGrasps(Scene((), (), seed), grasp_radius)  # set by start()
        self.rest_height: dict[str, float] = {}
        self._bodies: dict = {}  # agent -> its capsule body model
        self._info: dict[str, ObjectInfo] = {}  # rigid objects
        self._poses: dict[str, np.ndarray] = {}  # free rigid object -> world pose (4, 4)
        self._in_tool: dict[str, tuple[str, np.ndarray]] = {}  # held -> (agent, pose in tool)
        self._falling: set[str] = set()  # let go of this cycle, to settle

    # ------------------------------------------------------------------ protocol
    def start(self, scene: Scene) -> Observation:
        self.time = 0.0
        self.agents = {a.name: _Agent(np.array(a.start, float), np.zeros(3), np.zeros(3),
                                      a.max_speed) for a in scene.agents}
        for info in scene.agents:
            if info.kind == "ur5e":
                agent = self.agents[info.name]
                agent.body = UR5eBody(info)
                agent.seed = agent.body.kinematics.home_seed(agent.position)
        self.grasps = KeypointGrasps(scene, self.grasp_radius)
        self.rest_height = {o.name: float(o.position[2]) for o in scene.objects}
        self._bodies = {a.name: self.agents[a.name].body or make_body(a) for a in scene.agents}
        self._info = {o.name: o.info for o in scene.objects if not o.info.deformable}
        self._poses = {name: pose_matrix(o.position, rotation_matrix(o.orientation))
                       for o in scene.objects if (name := o.name) in self._info}
        self._in_tool = {}
        return self.observe()

    def observe(self) -> Observation:
        agents = {n: AgentState(a.position.copy(), a.velocity.copy(), a.angles.copy(),
                                a.closed, a.enabled, self._joints(a))
                  for n, a in self.agents.items()}
        kps = {k: v + (self.rng.normal(0.0, self.noise_std, 3) if self.noise_std else 0.0)
               for k, v in self.grasps.keypoints.items()}
        return Observation(self.time, agents, kps, attached=self.grasps.holders(),
                           collisions=self.contact_report(
                               {n: st.joints for n, st in agents.items()}))

    def contact_report(self, joints: dict[str, np.ndarray | None] | None = None
                       ) -> CollisionReport:
        """Unplanned contacts and arm-to-arm clearance now, on the capsule model
        (:mod:`gocmpc.backends.kinematic.contacts`); ``joints`` (6,) of the UR5e agents if known (else
        from their IK). A UR5e whose pose is out of reach is left out."""
        agents = []
        for name, a in self.agents.items():
            body = self._bodies[name]
            tool = pose_matrix(a.position, tool_rotation(a.angles))
            if body.articulated:
                q = joints[name] if joints is not None else self._joints(a)
                if q is None:
                    continue
                caps = body.at_joints(q[None])
            else:
                caps, _ = body.at_pose(a.position[None], a.angles[None])
            ends_a, ends_b = [caps.a[0]], [caps.b[0]]
            radius = list(caps.radius)
            parts = [part_name(name, n) for n in caps.names]
            for obj, (holder, in_tool) in self._in_tool.items():
                if holder == name:
                    info = self._info[obj]
                    for ha, hb, hr in held_capsules(tool, in_tool, info.shape, info.size, obj):
                        ends_a.append(ha[None])
                        ends_b.append(hb[None])
                        radius.append(hr)
                        parts.append(f"held {obj}")
            held = np.array([p.startswith("held ") for p in parts])
            agents.append(AgentCapsules(
                name, np.vstack(ends_a), np.vstack(ends_b), np.array(radius), tuple(parts),
                held, np.array([p == f"{name}.gripper" for p in parts]),
                np.array([p in (f"{name}.base", f"{name}.shoulder") for p in parts]),
                a.position.copy(), bool(held.any()),
                gripper_lowest(tool, body.opening)))
        free = [FreeObject(n, pose, self._info[n].shape, self._info[n].size)
                for n, pose in self._poses.items() if n not in self._in_tool]
        return measure(agents, free)

    def command(self, commands: dict[str, AgentCommand]) -> None:
        for name, cmd in commands.items():
            a = self.agents.get(name)
            if a is None:
                raise BackendError(f"command for unknown agent '{name}'")
            if not (np.all(np.isfinite(cmd.positions)) and np.all(np.isfinite(cmd.angles))):
                raise BackendError(f"non-finite command for agent '{name}'")
            if not a.enabled:
                continue
            origin = self.time if cmd.time is None else min(cmd.time, self.time)
            if np.any(cmd.positions[:, 2] < a.floor):
                # the backends' floor (PyBullet's agents): finger tips, or what the tool holds,
                # stop just above the table top
                positions = cmd.positions.copy()
                positions[:, 2] = np.maximum(positions[:, 2], a.floor)
                cmd = dataclasses.replace(cmd, positions=positions)
                a.floor_clamps += 1
            a.command, a.command_time, a.command_offset = cmd, origin, self.time - origin
            a.command_velocity = a.velocity.copy() if a.command_offset > 0.0 else None
            # the plan starts where the agent is now: interpolate from here to the first knot
            a.command_start = (a.position.copy(), a.angles.copy())
        # grippers open before others close: a hand-over within one cycle frees the object
        # for the taker whatever the agents' order
        for name, cmd in commands.items():
            a = self.agents[name]
            if a.enabled and cmd.gripper == "open" and a.closed:
                a.closed = False
                self._release(name)
        for name, cmd in commands.items():
            a = self.agents[name]
            if a.enabled and cmd.gripper == "close" and not a.closed:
                a.closed = True
                self._grasp(name)
        self._settle_released()

    def advance(self, duration: float) -> None:
        if duration <= 0.0:
            return
        steps = max(1, int(round(duration / self.substep)))
        h = duration / steps
        for _ in range(steps):
            self.time += h
            for name, a in self.agents.items():
                self._move(name, a, h)

    def disturb(self, action: DisturbanceAction) -> None:
        if action.kind == "disable":
            a = self.agents[action.target]
            a.enabled = False
            a.velocity = np.zeros(3)
            a.command = None
            if a.closed:  # a dead arm's gripper lets go: what it held drops beside it
                a.closed = False
                held = self.grasps.held_objects(action.target)
                self._release(action.target)
                self._falling.clear()  # knocked onto the table below
                for obj in held:
                    self.disturb(DisturbanceAction("knock", obj))
            return
        keys = self.grasps.groups[action.target]
        for k in keys:
            self.grasps.attached.pop(k, None)
        if action.target in self._in_tool:
            self._let_go(action.target)
            self._falling.discard(action.target)  # placed by the disturbance itself
        if action.kind == "push":
            shift = np.asarray(action.delta, float)
        elif action.kind == "move":
            shift = np.asarray(action.to, float) - self._centre(action.target)
        else:  # knock: out of the hand, onto the table beside where it was
            c = self._centre(action.target)
            shift = np.array([0.06, 0.06, self.rest_height[action.target] - c[2]])
        for k in keys:
            self.grasps.keypoints[k] = self.grasps.keypoints[k] + shift
        if action.target in self._poses:
            self._poses[action.target][:3, 3] += shift

    def close(self) -> None:
        for a in self.agents.values():
            a.command = None
            a.velocity = np.zeros(3)

    # ------------------------------------------------------------------ internals
    def _centre(self, obj: str) -> np.ndarray:
        key = f"{obj}.center"
        if key in self.grasps.keypoints:
            return self.grasps.keypoints[key]
        return np.mean([self.grasps.keypoints[k] for k in self.grasps.groups[obj]], axis=0)

    def _grasp(self, agent: str) -> None:
        a = self.agents[agent]
        for obj in self.grasps.grasp(agent, a.position, rotation_matrix(a.angles)):
            if obj in self._poses:  # from now on its shape moves with the tool
                pose = self._poses[obj]
                self._in_tool[obj] = (agent, np.linalg.inv(self._tool(agent)) @ pose)
                # as the PyBullet backend: the tool may not press the held object into the
                # table
                lowest = pose[2, 3] - _half_extents(self._info[obj], pose[:3, :3])[2]
                a.floor = max(a.floor, tool_floor(a.position[2], lowest))

    def _release(self, agent: str) -> None:
        self.agents[agent].floor = tool_floor()
        self.grasps.release(agent)
        for obj in [o for o, (ag, _) in self._in_tool.items() if ag == agent]:
            self._let_go(obj)

    def _let_go(self, obj: str) -> None:
        """A held object leaves the tool where it has brought it; it settles once the
        commands of this cycle are all applied (another gripper closing on it in the same
        cycle, a hand-over, takes it before it falls)."""
        agent, in_tool = self._in_tool.pop(obj)
        self._poses[obj] = self._tool(agent) @ in_tool
        self._falling.add(obj)

    def _settle_released(self) -> None:
        for obj in sorted(self._falling):
            if obj not in self._in_tool and obj in self._poses:
                self._settle(obj)
        self._falling.clear()

    def _settle(self, obj: str) -> None:
        """Drop a just-released rigid object onto what is under its centre (never lift it:
        one let go slightly into its support stays there)."""
        info = self._info[obj]
        if info.shape == "point":
            return
        pose = self._poses[obj]
        centre = pose[:3, 3]
        half_own = _half_extents(info, pose[:3, :3])
        bottom = centre[2] - half_own[2]
        support = 0.0
        for other, op in self._poses.items():
            if other == obj or other in self._in_tool or self._info[other].shape == "point":
                continue
            half = _half_extents(self._info[other], op[:3, :3])
            top = op[2, 3] + half[2]
            over = np.all(np.abs(centre[:2] - op[:2, 3]) <= half[:2])
            floor = _cup_floor(self._info[other], op, centre, half_own)
            if floor is not None:
                top = floor  # into an upright cup it fits in: onto its bottom, not its rim
            # a support whose top is below the object's centre: let go into it, the object
            # rests on it, as a physics engine pushes an interpenetrating pair apart the short
            # way (up, for less than half the object's height). A node completes within
            # settings.epsilon (2 cm) of its waypoint, so a put may let go a block up to 2 cm
            # low; with a fixed 1 cm allowance such a block fell through the one under it onto
            # the table (stacking_11x4 seed 1: block10 let go 11 mm into block9)
            if over and top <= bottom + max(_SETTLE_SLACK, half_own[2]) and top > support:
                support = top
        drop = bottom - support
        if drop <= 0.0:
            return
        shift = np.array([0.0, 0.0, -drop])
        pose[:3, 3] += shift
        for k in self.grasps.groups[obj]:
            self.grasps.keypoints[k] = self.grasps.keypoints[k] + shift

    def _tool(self, agent: str) -> np.ndarray:
        a = self.agents[agent]
        return pose_matrix(a.position, tool_rotation(a.angles))

    def _joints(self, a: _Agent) -> np.ndarray | None:
        """The arm's joints (6,) for its current TCP pose, or None (point agent, no reach)."""
        if a.body is None:
            return None
        q = a.body.joints_for(a.position[None], a.angles[None], a.seed)[0]
        if not np.all(np.isfinite(q)):
            return None
        a.seed = q
        return q.copy()


    def _move(self, name: str, a: _Agent, h: float) -> None:
        cmd = a.command
        if cmd is None or not a.enabled:
            a.velocity = np.zeros(3)
            return
        tau = self.time - a.command_time
        times = cmd.dt * np.arange(0, len(cmd.positions) + 1)
        p0, r0 = a.command_start
        positions = np.vstack([p0, cmd.positions])
        rotations = np.vstack([r0, cmd.angles])
        if a.command_offset > 0.0:
            # received late: from where the agent was then to the targets not yet due
            keep = np.concatenate([[True], times[1:] > a.command_offset + 1e-9])
            if keep.sum() == 1:
                keep[-1] = True
            times = np.concatenate([[a.command_offset], times[keep][1:]])
            positions, rotations = positions[keep], rotations[keep]
            if len(times) > 1 and times[1] <= times[0]:  # the last target, already due
                times[1] = times[0] + 1e-6
        if a.command_velocity is not None and len(times) > 1 and tau < times[1]:
            # a late command joins the motion under way (a cubic from the velocity now into
            # the plan's next segment) instead of jerking to catch its first target up
            target = _hermite_start(times, positions, tau, a.command_velocity)
        else:
            target = np.array([np.interp(tau, times, positions[:, i]) for i in range(3)])
        angles = np.array([np.interp(tau, times, rotations[:, i]) for i in range(3)])
        step = target - a.position
        dist = float(np.linalg.norm(step))
        limit = a.max_speed * h * 1.001
        if dist > limit:
            step *= limit / dist
        a.position = a.position + step
        a.velocity = step / h
        a.angles = angles
        self.grasps.carry(name, a.position, rotation_matrix(a.angles))


#: a support's top may be this far above a released object's bottom (m) at least (more for an
#: object taller than twice this, see _settle): a block let go slightly into the one under
#: it still rests on it, not on the table
_SETTLE_SLACK = 0.01


def _cup_floor(cup: ObjectInfo, pose: np.ndarray, centre: np.ndarray,
               half: np.ndarray) -> float | None:
    """The height of an upright cup's bottom (inside) if an object centred at ``centre``
    (3,) with world half extents ``half`` (3,) fits inside its wall there, else None."""
    if cup.shape != "cup" or abs(pose[2, 2]) < 0.95:
        return None
    inner = float(cup.size[0]) - CUP_WALL
    if np.linalg.norm(centre[:2] - pose[:2, 3]) + float(np.max(half[:2])) > inner:
        return None
    return float(pose[2, 3] - float(cup.size[1]) / 2 + CUP_WALL)


def _half_extents(info: ObjectInfo, rot: np.ndarray) -> np.ndarray:
    """World-axis half extents (3,) of an object's shape at rotation ``rot`` (3, 3): its
    bounding box, sizes as in :func:`gocmpc.geometry.bodies.shape_capsule`."""
    s = [float(v) for v in info.size]
    if info.shape == "box":
        return np.abs(rot) @ (np.array(s[:3]) / 2)
    if info.shape in ("cylinder", "cup"):
        r, h = s[0], s[1] / 2
        axis = np.abs(rot[:, 2])
        return r * np.sqrt(np.clip(1.0 - axis ** 2, 0.0, 1.0)) + h * axis
    r = s[0] if s else 0.0
    return np.full(3, r)


def _hermite_start(times: np.ndarray, knots: np.ndarray, tau: float,
                   v0: np.ndarray) -> np.ndarray:
    """Position (3,) at ``tau`` on the cubic from ``knots[0]`` with velocity ``v0`` (3,) to
    ``knots[1]`` with the slope of the segment after it (knots (K, 3) at ``times`` (K,))."""
    h = times[1] - times[0]
    v1 = (knots[2] - knots[1]) / (times[2] - times[1]) if len(times) > 2 else np.zeros(3)
    s = (tau - times[0]) / h
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * knots[0] + (s3 - 2 * s2 + s) * v0 * h
            + (-2 * s3 + 3 * s2) * knots[1] + (s3 - s2) * v1 * h)
