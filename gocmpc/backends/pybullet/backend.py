"""The PyBullet backend: simulated UR5e arms and point grippers, grasping, keypoints, cloth.

One :class:`PyBulletBackend` owns one physics client (DIRECT by default, GUI on request). The
world is a table top at z = 0, the scene's agents (:mod:`.agents`), rigid objects
(:mod:`.objects`) and cloth (:mod:`.cloth`, which switches the world to PyBullet's
deformable mode).

Grasping is a simulation shortcut (no friction grasp is simulated): on "close" the fingers close
and the object nearest the tool centre point, if within ``grasp_tolerance`` of it, is welded
to the TCP by a fixed constraint, which keeps the object's orientation in the tool frame, so
a tilted tool tilts a held cup (a cloth: its nearest node is anchored; agents and cloth do
not collide, as PyBullet's cloth crumples when pinched); "open" removes the weld and physics
takes over. Within one command the grippers that open act before those that close, so an
object can pass from one agent to another in one cycle (std's one-stage handover).
Disturbances on a held object take it out of the hand (weld removed, fingers
snapped open; they stay open, whatever is commanded, until the hand is commanded open, as the
kinematic world's hand stays closed on nothing): ``push`` shifts it by ``delta`` (m), ``move`` puts its centre at ``to``,
``knock`` throws it at ``delta`` (m/s) or, by default, out through the open side of the
gripper; ``disable`` freezes an agent, which then ignores commands.

Everything collides (``agent_collisions=True``, the default): the links of different
agents, an agent with what other agents hold, held objects with each other, agents and
objects with free objects and the table. Not simulated as contact: an agent with the object
it holds (the weld holds it; the fingers close on it), agents with cloth (see above) and
agents with the liquid's particles (:mod:`.liquid`). ``agent_collisions=False`` is for
debugging only (``gocmpc run --no-collisions``): agents, and what they hold, then pass
through other agents and what those hold, as they did before whole-arm collision avoidance.

Every observation carries a :class:`~gocmpc.mpc.interface.CollisionReport`
(:meth:`PyBulletBackend.contact_report`, also with ``agent_collisions=False``): the
*unplanned* contacts of this moment, deepest per pair of bodies, and the smallest distance
between different agents' bodies (what they hold included, up to ``CLEARANCE_RANGE``). A
contact is a pair of bodies at a negative signed distance (``getClosestPoints``) among: two
agents' links; an agent and what another agent holds; two held objects; an agent and a free
object or the table; a held object and a free object. Planned, and not reported:

* an agent with what it holds (welded; the fingers close on it);
* the gripper (palm and fingers, not the arm) of an agent holding nothing with the free
  object nearest its TCP within ``GRASP_ZONE``: the object it comes down on, closes on, or
  has just let go of (a neighbouring block touched on the way down is reported);
* a held object resting on a free object (the contact normal within 45 degrees of
  vertical: a put, a stack), and a held object with the table (the tool's floor keeps it
  off; a put sets it down);
* an arm's base and shoulder with the table it stands on;
* free objects with each other and with the table; cloth and particles.

Keypoints come from ground truth (``camera=False``) or from depth + segmentation images
(:mod:`.camera`), then optionally get Gaussian noise (``noise_std``, m) and dropout (a dropped
keypoint is absent from the map this cycle).

Pouring: a scene with a source and a target cup gets ``particles`` small spheres of radius
``particle_radius`` (m) in the source cup (:mod:`.liquid`). ``pour=(source, target)`` names
the cups; a spec's ``liquid:`` on a cup makes it the source (``into:`` or the other cup the
target) and sets the count, radius and fraction the constructor leaves unset; without either,
a scene with exactly two cups pours from the smaller one (the first declared if both are the
same size) into the other; ``particles=0`` means no liquid. A run is
then judged physically as well (:meth:`PyBulletBackend.physical_failure`): at least
``pour_fraction`` of the particles must end in the target cup. Particles are not moved by
``push``/``move`` disturbances of their cup.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass

import numpy as np
import pybullet
from pybullet_utils import bullet_client

from gocmpc.backends.pybullet.agents import SimAgent, make_agent
from gocmpc.backends.pybullet.camera import CameraTracker
from gocmpc.backends.pybullet.cloth import Cloth, load_cloth
from gocmpc.backends.pybullet.kinematics import matrix_to_rpy
from gocmpc.backends.pybullet.liquid import (
    PARTICLE_RADIUS,
    PARTICLES,
    POUR_FRACTION,
    PourCount,
)
from gocmpc.backends.pybullet.liquid import inside as inside_cup
from gocmpc.backends.pybullet.liquid import spawn as spawn_particles
from gocmpc.backends.pybullet.objects import Geometry, body_pose, create_rigid, geometry
from gocmpc.backends.pybullet.objects import keypoints_world as rigid_keypoints
from gocmpc.backends.pybullet.quiet import quiet_stdout
from gocmpc.errors import BackendError
from gocmpc.geometry.bodies import tool_floor
from gocmpc.ir.refs import object_of
from gocmpc.ir.scene import ObjectInfo, Scene
from gocmpc.mpc.interface import (
    AgentCommand,
    CollisionReport,
    Contact,
    DisturbanceAction,
    Observation,
)

log = logging.getLogger(__name__)

GRAVITY = 9.81
#: most force a grasp weld may apply, N (enough for any object we simulate)
GRASP_FORCE = 200.0
#: knock speed when the disturbance gives no velocity, m/s
KNOCK_SPEED = 0.6
TABLE_HALF = (1.5, 1.5, 0.02)
#: viewpoint of :meth:`PyBulletBackend.render_frame`: distance (m), yaw and pitch (deg)
FRAME_DISTANCE, FRAME_YAW, FRAME_PITCH = 1.5, 90.0, -35.0
#: how long a finished run is left to settle before it is judged, s
SETTLE_TIME = 1.0
#: an object slower than this is at rest, m/s
REST_SPEED = 0.01
#: how far (m) from its TCP the free object an empty gripper may touch lies (module doc)
GRASP_ZONE = 0.05
#: arm-to-arm clearance is measured up to this distance, m (farther: not reported)
CLEARANCE_RANGE = 1.0
#: a held object touching another body along a normal this close to vertical rests on it
RESTING_NORMAL_Z = math.cos(math.radians(45.0))
#: the parts of an arm that stand on the table (their contact with it is the mounting)
MOUNTED_PARTS = ("base", "shoulder")
#: link names of the URDFs -> the body part a contact report names (``agent.part``)
LINK_PARTS = {"base_link": "base", "shoulder_link": "shoulder", "upper_arm_link": "upper_arm",
              "forearm_link": "forearm", "wrist_1_link": "wrist_1", "wrist_2_link": "wrist_2",
              "wrist_3_link": "wrist_3", "flange": "flange", "gripper_palm": "gripper",
              "finger_left_link": "gripper", "finger_right_link": "gripper", "tcp": "gripper"}


@dataclass
class SimObject:
    """One object in the simulation: rigid (``geometry`` set) or cloth (``cloth`` set)."""

    info: ObjectInfo
    body: int
    geometry: Geometry | None = None
    cloth: Cloth | None = None

    @property
    def name(self) -> str:
        return self.info.name


@dataclass
class Grasp:
    """What an agent holds: an object (a rigid weld or a cloth anchor) and its keypoints."""

    object: str
    constraint: int
    keys: tuple[str, ...]


class PyBulletBackend:
    """A PyBullet world implementing :class:`gocmpc.mpc.interface.Backend`.

    ``unreachable_count[agent]`` counts the commands whose horizon held a pose the agent could
    not reach (the agent then held its last reachable pose instead). ``last_pour`` keeps the
    particle count of the last :meth:`physical_failure` check (it outlives :meth:`close`).
    """

    name = "pybullet"
    #: the contact report measures the simulated bodies themselves: a contact deeper than
    #: ``settings.run.max_penetration`` fails a run (gocmpc.mpc.runner)
    contacts_are_physical = True

    def __init__(self, gui: bool = False, camera: bool = False, time_step: float = 1 / 240,
                 noise_std: float = 0.0, dropout: float = 0.0, seed: int = 0,
                 grasp_tolerance: float = 0.03, agent_collisions: bool = True,
                 pour: tuple[str, str] | None = None, particles: int | None = None,
                 particle_radius: float | None = None,
                 pour_fraction: float | None = None):
        if not (math.isfinite(time_step) and time_step > 0):
            raise BackendError(f"time_step must be a positive number of seconds, got {time_step}")
        if not (math.isfinite(noise_std) and noise_std >= 0):
            raise BackendError(f"noise_std must be >= 0 m, got {noise_std}")
        if not (0.0 <= dropout <= 1.0):
            raise BackendError(f"dropout must be a probability in [0, 1], got {dropout}")
        if not (math.isfinite(grasp_tolerance) and grasp_tolerance > 0):
            raise BackendError(f"grasp_tolerance must be > 0 m, got {grasp_tolerance}")
        if particles is not None and (isinstance(particles, bool) or
                                      not isinstance(particles, int) or particles < 0):
            raise BackendError(f"particles must be a whole number >= 0, got {particles!r}")
        if particle_radius is not None and not (math.isfinite(particle_radius) and
                                                particle_radius > 0):
            raise BackendError(f"particle_radius must be > 0 m, got {particle_radius}")
        if pour_fraction is not None and not (0.0 <= pour_fraction <= 1.0):
            raise BackendError(f"pour_fraction must be in [0, 1], got {pour_fraction}")
        if pour is not None and (len(pour) != 2 or pour[0] == pour[1]):
            raise BackendError(f"pour names two different cups (source, target), got {pour!r}")
        self.gui = gui
        self.use_camera = camera
        self.time_step = float(time_step)
        self.noise_std = float(noise_std)
        self.dropout = float(dropout)
        self.seed = seed
        self.grasp_tolerance = float(grasp_tolerance)
        self.agent_collisions = bool(agent_collisions)
        self.unreachable_count: dict[str, int] = {}
        self.pour = tuple(pour) if pour is not None else None
        # what the caller set wins over a spec's `liquid:`, which wins over the defaults
        self._liquid_options = (pour, particles, particle_radius, pour_fraction)
        self.particles = PARTICLES if particles is None else particles
        self.particle_radius = float(PARTICLE_RADIUS if particle_radius is None
                                     else particle_radius)
        self.pour_fraction = float(POUR_FRACTION if pour_fraction is None else pour_fraction)
        self.last_pour: PourCount | None = None
        self._pour_cups: tuple[str, str] | None = None
        self._particles: list[int] = []
        self._pb: bullet_client.BulletClient | None = None
        self._rng = np.random.default_rng(seed)
        self._agents: dict[str, SimAgent] = {}
        self._objects: dict[str, SimObject] = {}
        self._grasps: dict[str, Grasp] = {}
        #: agents a disturbance took the object from: their fingers stay open, whatever
        #: is commanded, until they are commanded open (the controller has seen the loss)
        self._sprung: set[str] = set()
        self._parts: dict[str, dict[int, str]] = {}  # agent -> link index -> body part
        self._camera: CameraTracker | None = None
        self._time = 0.0

    # --- Backend protocol -------------------------------------------------------------------

    def start(self, scene: Scene) -> Observation:
        if self._pb is None:
            mode = pybullet.GUI if self.gui else pybullet.DIRECT
            with quiet_stdout():  # connecting prints "argv[0]=" on fd 1
                self._pb = bullet_client.BulletClient(connection_mode=mode)
        pb = self._pb
        deformable = any(o.info.shape == "cloth" for o in scene.objects)
        pb.resetSimulation(pb.RESET_USE_DEFORMABLE_WORLD if deformable else 0)
        pb.setGravity(0, 0, -GRAVITY)
        pb.setTimeStep(self.time_step)
        self._rng = np.random.default_rng(self.seed)
        self._time = 0.0
        self._grasps = {}
        self._sprung = set()
        self.last_pour = None  # a reused backend does not report the last run's pour
        self._table = self._make_table(pb)
        self._agents = {}
        for info in scene.agents:
            if info.name in self._agents:
                raise BackendError(f"two agents are named {info.name!r}")
            self._agents[info.name] = make_agent(pb, info, self.time_step)
        self.unreachable_count = {name: 0 for name in self._agents}
        self._parts = {name: _link_parts(pb, a.body) for name, a in self._agents.items()}
        if not self.agent_collisions:
            self._separate_agents(pb)
        self._objects = {}
        for obj in scene.objects:
            if obj.name in self._objects:
                raise BackendError(f"two objects are named {obj.name!r}")
            if obj.info.shape == "cloth":
                cloth = load_cloth(pb, obj)
                self._objects[obj.name] = SimObject(obj.info, cloth.body, cloth=cloth)
            else:
                self._objects[obj.name] = SimObject(obj.info, create_rigid(pb, obj),
                                                    geometry=geometry(obj.info))
        self._separate_cloth_from_agents(pb)
        self._fill_source_cup(pb)
        self._camera = None
        if self.use_camera:
            self._camera = CameraTracker(pb, scene, self._rigid_bodies(), self._cloth_bodies())
        return self.observe()

    def observe(self) -> Observation:
        self._require()
        t0 = time.perf_counter()
        if self._camera is not None:
            held = {g.object: self._agents[agent].tcp_pose() for agent, g in self._grasps.items()
                    if self._objects[g.object].cloth is None}
            keypoints = self._camera.keypoints(held)
        else:
            keypoints = self.true_keypoints()
        keypoints = self._corrupt(keypoints)
        extraction = time.perf_counter() - t0
        agents = {name: a.state() for name, a in self._agents.items()}
        attached = {k: agent for agent, g in self._grasps.items() for k in g.keys}
        return Observation(time=self._time, agents=agents, keypoints=keypoints,
                           extraction_time=extraction, attached=attached,
                           collisions=self.contact_report())

    def command(self, commands: dict[str, AgentCommand]) -> None:
        self._require()
        unknown = set(commands) - set(self._agents)
        if unknown:
            raise BackendError(f"commands for unknown agents: {sorted(unknown)}")
        for name, agent in self._agents.items():
            cmd = commands.get(name)
            if not agent.enabled:
                continue
            if cmd is None:
                agent.hold(self._time)
                continue
            if not agent.plan(cmd, self._time, cmd.time):
                self.unreachable_count[name] += 1
                log.warning("agent %s: commanded pose unreachable at t=%.3f s; holding the "
                            "last reachable pose", name, self._time)
        # grippers open before others close (as in the kinematic world): in a one-stage
        # hand-over the giver's weld goes first, so the taker's close finds the object free
        # whichever of the two was declared first; no physics step runs in between, so the
        # object does not fall
        for want in ("open", "close"):
            for name, agent in self._agents.items():
                cmd = commands.get(name)
                if cmd is None or not agent.enabled or cmd.gripper != want:
                    continue
                if want == "open":
                    self._sprung.discard(name)
                    if agent.gripper_closed:
                        self._open_gripper(name)
                # a hand whose object was knocked out is still told to close by a
                # controller that has not yet seen the loss; closing would weld the object
                # again, centimetres from the fingers (a knock along the hand's own motion
                # was caught the next cycle and carried on as if nothing had happened)
                elif not agent.gripper_closed and name not in self._sprung:
                    self._close_gripper(name)

    def advance(self, duration: float) -> None:
        pb = self._require()
        if not (math.isfinite(duration) and duration >= 0):
            raise BackendError(f"advance needs a duration >= 0 s, got {duration}")
        for _ in range(int(round(duration / self.time_step))):
            target_time = self._time + self.time_step
            for agent in self._agents.values():
                agent.apply(target_time)
            pb.stepSimulation()
            self._time = target_time

    def disturb(self, action: DisturbanceAction) -> None:
        pb = self._require()
        if action.kind == "disable":
            agent = self._agents.get(action.target)
            if agent is None:
                raise BackendError(f"disable: no agent named {action.target!r}")
            agent.enabled = False
            agent.hold(self._time)
            return
        name = object_of(action.target)
        obj = self._objects.get(name)
        if obj is None:
            raise BackendError(f"{action.kind}: no object named {name!r}")
        if obj.info.fixed:
            raise BackendError(f"{action.kind}: object {name!r} is fixed")
        holder = self.holder(name)
        if holder is not None:
            # the object leaves the hand: the weld goes and the fingers spring open, or
            # friction between closed fingers would keep holding it
            self._release(holder)
            self._agents[holder].open_fingers_now()
            self._sprung.add(holder)
        if action.kind == "knock":
            self._knock(obj, holder, action.delta)
            return
        if action.kind == "push":
            if action.delta is None:
                raise BackendError("push needs a displacement `delta` (3,), m")
            shift = np.asarray(action.delta, dtype=float)
        elif action.kind == "move":
            if action.to is None:
                raise BackendError("move needs a target position `to` (3,), m")
            shift = np.asarray(action.to, dtype=float) - self._object_position(obj)
        else:
            raise BackendError(f"unknown disturbance kind {action.kind!r}")
        if shift.shape != (3,) or not np.all(np.isfinite(shift)):
            raise BackendError(f"{action.kind}: expected a finite (3,) vector, got {shift}")
        self._translate(pb, obj, shift)

    def close(self) -> None:
        if self._pb is not None:
            try:
                self._pb.disconnect()
            except pybullet.error:
                pass
            self._pb = None

    # --- pictures ----------------------------------------------------------------------------

    @property
    def camera(self) -> CameraTracker | None:
        """The simulated keypoint camera (``camera=True``), for viewers: its ``last_frame``
        (world points (H, W, 3), body ids (H, W)) and ``project``; None without one."""
        return self._camera

    def render_frame(self, width: int = 480, height: int = 360) -> np.ndarray:
        """An RGB picture (height, width, 3) uint8 of the scene from an oblique viewpoint in
        front of the agents (for recordings; keypoints come from :mod:`.camera`)."""
        pb = self._require()
        points = [a.info.base_position for a in self._agents.values()]
        points += [self._object_position(o) for o in self._objects.values()]
        centre = np.mean(points, axis=0) if points else np.zeros(3)
        centre[2] = 0.1
        view = pb.computeViewMatrixFromYawPitchRoll(centre.tolist(), FRAME_DISTANCE,
                                                    FRAME_YAW, FRAME_PITCH, 0.0, 2)
        projection = pb.computeProjectionMatrixFOV(50.0, width / height, 0.05, 5.0)
        _, _, rgba, _, _ = pb.getCameraImage(width, height, view, projection,
                                             renderer=pb.ER_TINY_RENDERER)
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3].copy()

    # --- judging a run -----------------------------------------------------------------------

    def settle(self, duration: float = SETTLE_TIME) -> Observation:
        """Let physics run ``duration`` s with every agent holding still, then observe the
        ground truth (no camera, noise or dropout): what a run is judged on, so a tower that
        only stood while the controller looked at it fails."""
        for agent in self._agents.values():
            agent.hold(self._time)
        self.advance(duration)
        obs = self.observe()
        return dataclasses.replace(obs, keypoints=self.true_keypoints())

    def at_rest(self, speed: float = REST_SPEED) -> bool:
        """Whether every free rigid object moves slower than ``speed`` m/s."""
        pb = self._require()
        for obj in self._objects.values():
            if obj.geometry is None or obj.info.fixed:
                continue
            if float(np.linalg.norm(pb.getBaseVelocity(obj.body)[0])) > speed:
                return False
        return True

    def pour_count(self) -> PourCount | None:
        """How many particles are in the target cup now; None if the scene has no liquid."""
        if self._pour_cups is None:
            return None
        source, target = self._pour_cups
        obj = self._objects[target]
        inside = inside_cup(self.particle_positions(), *self.object_pose(target), obj.geometry)
        return PourCount(source, target, int(np.count_nonzero(inside)), len(self._particles))

    def physical_failure(self) -> str | None:
        """Why a settled run fails what the task's success test cannot see, or None: fewer
        than ``pour_fraction`` of the particles in the target cup. Run after :meth:`settle`."""
        count = self.pour_count()
        self.last_pour = count
        if count is None:
            return None
        log.info("pour: %d/%d particles in %s", count.inside, count.total, count.target)
        if count.fraction + 1e-9 < self.pour_fraction:
            return (f"only {count.inside}/{count.total} particles ({count.fraction:.0%}) ended "
                    f"in {count.target}; the pour needs {self.pour_fraction:.0%}")
        return None

    def contact_report(self) -> CollisionReport:
        """The unplanned contacts now and the smallest distance between different agents'
        bodies (what they hold included); what counts as planned is in the module doc."""
        pb = self._require()
        held = {g.object: agent for agent, g in self._grasps.items()
                if self._objects[g.object].cloth is None}
        free = [o for o in self._objects.values() if o.cloth is None and o.name not in held]
        found: dict[tuple[str, str], float] = {}
        closest: list[tuple[float, str, str]] = []

        def note(a: str, b: str, depth: float) -> None:
            key = (a, b) if a <= b else (b, a)
            found[key] = max(found.get(key, 0.0), depth)

        def between(body_a: int, name_a, body_b: int, name_b, measure: bool) -> None:
            """Contacts (and, if ``measure``, the clearance) of two bodies; ``name_*`` give a
            point's body part from its link index."""
            points = pb.getClosestPoints(body_a, body_b, CLEARANCE_RANGE if measure else 0.0)
            for p in points:
                if p[8] < 0.0:
                    note(name_a(p[3]), name_b(p[4]), -float(p[8]))
            if measure and points:
                p = min(points, key=lambda q: q[8])
                closest.append((float(p[8]), *sorted((name_a(p[3]), name_b(p[4])))))

        agents = list(self._agents.items())
        for i, (na, a) in enumerate(agents):
            part_a = self._part_namer(na)
            zone = self._grasp_zone(na)
            for nb, b in agents[i + 1:]:
                between(a.body, part_a, b.body, self._part_namer(nb), True)
            for obj, holder in held.items():
                if holder != na:
                    between(a.body, part_a, self._objects[obj].body, _named(f"held {obj}"),
                            True)
            for o in free:
                for p in pb.getClosestPoints(a.body, o.body, 0.0):
                    part = part_a(p[3])
                    # the planned grasp contact: an empty gripper with what it comes down on
                    if p[8] < 0.0 and not (o.name == zone and part == f"{na}.gripper"):
                        note(part, o.name, -float(p[8]))
            for p in pb.getClosestPoints(a.body, self._table, 0.0):
                part = part_a(p[3])
                # an arm stands on the table: its base and shoulder touch it by design
                if p[8] < 0.0 and part not in (f"{na}.{m}" for m in MOUNTED_PARTS):
                    note(part, "table", -float(p[8]))
        pairs = list(held.items())
        for i, (obj, holder) in enumerate(pairs):
            body = self._objects[obj].body
            for other, other_holder in pairs[i + 1:]:
                if other_holder != holder:
                    between(body, _named(f"held {obj}"), self._objects[other].body,
                            _named(f"held {other}"), True)
            for o in free:
                # normal on the free object, towards the held one: up when it rests on it
                for p in pb.getClosestPoints(body, o.body, 0.0):
                    if p[8] < 0.0 and p[7][2] < RESTING_NORMAL_Z:
                        note(f"held {obj}", o.name, -float(p[8]))
        contacts = tuple(Contact(a, b, d) for (a, b), d in sorted(found.items()))
        if not closest:
            return CollisionReport(contacts)
        dist, a, b = min(closest)
        return CollisionReport(contacts, dist, (a, b))

    # --- simulation truth, for tests and logging ----------------------------------------------

    def true_keypoints(self) -> dict[str, np.ndarray]:
        """Exact world keypoints of every object, keyed ``object.keypoint``."""
        pb = self._require()
        out: dict[str, np.ndarray] = {}
        for obj in self._objects.values():
            if obj.cloth is not None:
                out.update(obj.cloth.keypoints())
            else:
                out.update(rigid_keypoints(obj.info, *body_pose(pb, obj.body)))
        return out

    def object_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation (3, 3) of a rigid object (simulation truth)."""
        obj = self._objects.get(name)
        if obj is None or obj.cloth is not None:
            raise BackendError(f"no rigid object named {name!r}")
        return body_pose(self._require(), obj.body)

    def particle_positions(self) -> np.ndarray:
        """World positions (N, 3) of the liquid's particles (simulation truth; (0, 3) if
        there is no liquid)."""
        pb = self._require()
        if not self._particles:
            return np.zeros((0, 3))
        return np.array([pb.getBasePositionAndOrientation(b)[0] for b in self._particles])

    @property
    def particle_bodies(self) -> tuple[int, ...]:
        """PyBullet body ids of the liquid's particles (for tests and debugging)."""
        return tuple(self._particles)

    def cloth_nodes(self, name: str) -> np.ndarray:
        """World positions (N, 3) of every node of cloth ``name`` (simulation truth)."""
        obj = self._objects.get(name)
        if obj is None or obj.cloth is None:
            raise BackendError(f"no cloth named {name!r}")
        return obj.cloth.nodes()

    @property
    def floor_clamps(self) -> dict[str, int]:
        """Per agent, how many commands went below the table floor and were raised to it."""
        return {name: a.floor_clamps for name, a in self._agents.items()}

    def holder(self, name: str) -> str | None:
        """The agent holding object ``name``, if any."""
        for agent, g in self._grasps.items():
            if g.object == name:
                return agent
        return None

    def joint_positions(self, agent: str) -> np.ndarray:
        """Measured joint positions (6,) of a UR5e agent, rad."""
        a = self._agents.get(agent)
        if a is None or not hasattr(a, "joints"):
            raise BackendError(f"no UR5e agent named {agent!r}")
        return a.joints()

    @property
    def client(self) -> bullet_client.BulletClient:
        """The PyBullet client (for tests and debugging)."""
        return self._require()

    @property
    def time(self) -> float:
        """Simulated time since start, s."""
        return self._time

    # --- internals ------------------------------------------------------------------------

    def _require(self) -> bullet_client.BulletClient:
        if self._pb is None:
            raise BackendError("the PyBullet backend is not started (call start(scene))")
        return self._pb

    def _make_table(self, pb) -> int:
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=TABLE_HALF)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=TABLE_HALF,
                                   rgbaColor=(0.75, 0.65, 0.5, 1.0))
        body = pb.createMultiBody(0, col, vis, basePosition=[0, 0, -TABLE_HALF[2]])
        pb.changeDynamics(body, -1, lateralFriction=0.8)
        return body

    def _part_namer(self, agent: str):
        parts = self._parts[agent]
        return lambda link: f"{agent}.{parts.get(link, str(link))}"

    def _grasp_zone(self, agent: str) -> str | None:
        """The free rigid object nearest an empty gripper's TCP within ``GRASP_ZONE`` (the
        one whose contact with the gripper is planned; module doc), or None."""
        if agent in self._grasps:
            return None
        tcp, _ = self._agents[agent].tcp_pose()
        best: tuple[float, str] | None = None
        for obj in self._objects.values():
            if obj.geometry is None or self.holder(obj.name) is not None:
                continue
            pos, r = body_pose(self._pb, obj.body)
            d = obj.geometry.surface_distance(r.T @ (tcp - pos))
            if d <= GRASP_ZONE and (best is None or d < best[0]):
                best = (d, obj.name)
        return best[1] if best is not None else None

    def _separate_agents(self, pb) -> None:
        """No contact between the links of different agents (see the module doc)."""
        agents = list(self._agents.values())
        for i, a in enumerate(agents):
            for b in agents[i + 1:]:
                for la in range(-1, pb.getNumJoints(a.body)):
                    for lb in range(-1, pb.getNumJoints(b.body)):
                        pb.setCollisionFilterPair(a.body, b.body, la, lb, 0)

    def _collide_with_other_agents(self, obj: SimObject, holder: str, enable: bool) -> None:
        """``agent_collisions=False`` only (debugging): switch contact between a held rigid
        object and every agent but its holder, and every rigid object another agent holds."""
        if self.agent_collisions or obj.cloth is not None:
            return
        pb = self._pb
        for name, agent in self._agents.items():
            if name == holder:
                continue
            for link in range(-1, pb.getNumJoints(agent.body)):
                pb.setCollisionFilterPair(obj.body, agent.body, -1, link, int(enable))
            grasp = self._grasps.get(name)
            other = self._objects[grasp.object] if grasp is not None else None
            if other is not None and other.cloth is None and other is not obj:
                pb.setCollisionFilterPair(obj.body, other.body, -1, -1, int(enable))

    def _pour_pair(self) -> tuple[str, str] | None:
        """(source, target) cups of the scene's liquid, or None (see the module doc)."""
        if self.particles == 0:
            return None
        if self.pour is not None:
            for name in self.pour:
                obj = self._objects.get(name)
                if obj is None or obj.info.shape != "cup":
                    raise BackendError(f"pour: {name!r} is not a cup of the scene")
            return self.pour[0], self.pour[1]
        cups = [o for o in self._objects.values() if o.info.shape == "cup"]
        if len(cups) != 2:
            return None
        # stable sort: the first declared wins a tie
        small, large = sorted(cups, key=lambda o: float(o.geometry.half_extents[0]))
        return small.name, large.name

    def _apply_spec_liquid(self) -> None:
        """Take the liquid a spec declares on a cup (``liquid:``) for whatever the caller
        left unset: the source (that cup), its target (``into``, else the other cup), the
        particle count and radius, and the fraction a success needs."""
        pour, particles, radius, fraction = self._liquid_options
        source = next((o for o in self._objects.values()
                       if o.info.liquid is not None), None)
        liquid = source.info.liquid if source is not None else None
        self.particles = (particles if particles is not None else
                          liquid.particles if liquid is not None else PARTICLES)
        self.particle_radius = float(radius if radius is not None else
                                     liquid.radius if liquid is not None else PARTICLE_RADIUS)
        self.pour_fraction = float(fraction if fraction is not None else
                                   liquid.fraction if liquid is not None else POUR_FRACTION)
        self.pour = tuple(pour) if pour is not None else None
        if pour is None and liquid is not None:
            into = liquid.into
            if into is None:
                others = [o.name for o in self._objects.values()
                          if o.info.shape == "cup" and o is not source]
                into = others[0] if len(others) == 1 else None
            if into is None:
                raise BackendError(f"the liquid of {source.name!r} needs `into:` (the cup it "
                                   "is poured into)")
            self.pour = (source.name, into)

    def _fill_source_cup(self, pb) -> None:
        """Spawn the liquid in the source cup; particles do not touch agents (module doc)."""
        self._apply_spec_liquid()
        self._particles = []
        self._pour_cups = self._pour_pair()
        if self._pour_cups is None:
            return
        source = self._objects[self._pour_cups[0]]
        # its own generator, so the liquid does not shift the noise and dropout draws
        rng = np.random.default_rng([self.seed, 1])
        self._particles = spawn_particles(pb, *body_pose(pb, source.body), source.geometry,
                                          self.particles, self.particle_radius, rng)
        for body in self._particles:
            for agent in self._agents.values():
                for link in range(-1, pb.getNumJoints(agent.body)):
                    pb.setCollisionFilterPair(body, agent.body, -1, link, 0)
        log.info("liquid: %d particles of radius %.3f m in %s (target %s)",
                 len(self._particles), self.particle_radius, *self._pour_cups)

    def _separate_cloth_from_agents(self, pb) -> None:
        """No contact between agents and cloth: PyBullet's cloth crumples or blows up when
        fingers pinch it against the table, so agents pass through cloth and grasp it by
        anchoring a node (see the module doc)."""
        for obj in self._objects.values():
            if obj.cloth is None:
                continue
            for agent in self._agents.values():
                for link in range(-1, pb.getNumJoints(agent.body)):
                    pb.setCollisionFilterPair(obj.body, agent.body, -1, link, 0)

    def _rigid_bodies(self) -> dict[str, tuple[int, ObjectInfo, Geometry]]:
        return {n: (o.body, o.info, o.geometry) for n, o in self._objects.items()
                if o.geometry is not None}

    def _cloth_bodies(self) -> dict[str, Cloth]:
        return {n: o.cloth for n, o in self._objects.items() if o.cloth is not None}

    def _corrupt(self, keypoints: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = {}
        for k, v in keypoints.items():
            if self.dropout > 0 and self._rng.random() < self.dropout:
                continue
            if self.noise_std > 0:
                v = v + self._rng.normal(0.0, self.noise_std, 3)
            out[k] = np.asarray(v, dtype=float)
        return out

    def _object_position(self, obj: SimObject) -> np.ndarray:
        if obj.cloth is not None:
            return obj.cloth.nodes().mean(axis=0)
        return body_pose(self._require(), obj.body)[0]

    def _close_gripper(self, name: str) -> None:
        agent = self._agents[name]
        agent.set_gripper(True)
        if agent.info.gripper == "none":
            return
        tcp, rot = agent.tcp_pose()
        best: tuple[float, SimObject, int] | None = None
        for obj in self._objects.values():
            # a cloth can be held by several agents at once (each pins its own node)
            if obj.info.fixed or (obj.cloth is None and self.holder(obj.name) is not None):
                continue
            if obj.cloth is not None:
                node, dist = obj.cloth.nearest_node(tcp)
                # a keypoint's own node within reach is the one to pin: pinning a neighbour
                # leaves the keypoint dangling, and the hold looks broken at once
                nodes = obj.cloth.nodes()
                near = [(float(np.linalg.norm(nodes[i] - tcp)), i)
                        for i in obj.cloth.keypoint_nodes.values()]
                if near and min(near)[0] <= self.grasp_tolerance:
                    dist, node = min(near)
            else:
                pos, r = body_pose(self._pb, obj.body)
                node, dist = -1, obj.geometry.surface_distance(r.T @ (tcp - pos))
            if dist <= self.grasp_tolerance and (best is None or dist < best[0]):
                best = (dist, obj, node)
        if best is None:
            log.info("agent %s closed its gripper on nothing", name)
            return
        _, obj, node = best
        pb = self._pb
        if obj.cloth is not None:
            cid = pb.createSoftBodyAnchor(obj.body, node, agent.body, agent.tcp_link)
            keys = obj.cloth.keys_near_node(node, self.grasp_tolerance)
        else:
            pos, r = body_pose(pb, obj.body)
            rel_pos = rot.T @ (pos - tcp)
            rel_rot = rot.T @ r
            cid = pb.createConstraint(
                agent.body, agent.tcp_link, obj.body, -1, pb.JOINT_FIXED, [0, 0, 0],
                rel_pos.tolist(), [0, 0, 0],
                parentFrameOrientation=_quat(pb, rel_rot))
            pb.changeConstraint(cid, maxForce=GRASP_FORCE)
            keys = tuple(obj.info.keypoint_keys())
            # the tool may not go lower than would press the held object into the table
            lowest = pos[2] - float((np.abs(r) @ obj.geometry.half_extents)[2])
            agent.floor = tool_floor(tcp[2], lowest)
        self._grasps[name] = Grasp(obj.name, cid, keys)
        self._collide_with_other_agents(obj, name, False)
        if self._camera is not None and obj.cloth is None:
            self._camera.start_hold(obj.name, tcp, rot)
        log.info("agent %s grasped %s (%s)", name, obj.name, ", ".join(keys) or "no keypoint")

    def _open_gripper(self, name: str) -> None:
        self._agents[name].set_gripper(False)
        self._release(name)

    def _release(self, name: str) -> None:
        self._agents[name].floor = tool_floor()
        grasp = self._grasps.pop(name, None)
        if grasp is not None:
            self._pb.removeConstraint(grasp.constraint)
            self._collide_with_other_agents(self._objects[grasp.object], name, True)

    def _knock(self, obj: SimObject, holder: str | None, velocity: np.ndarray | None) -> None:
        pb = self._pb
        pos = self._object_position(obj)
        if velocity is not None:
            v = np.asarray(velocity, dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise BackendError(f"knock: expected a finite (3,) velocity, got {v}")
        else:
            v = KNOCK_SPEED * self._away(pos, holder) + np.array([0.0, 0.0, 0.2])
        if obj.cloth is not None:
            return  # node velocities cannot be set: a knocked cloth is just let go
        pb.resetBaseVelocity(obj.body, linearVelocity=v.tolist())

    def _away(self, pos: np.ndarray, holder: str | None) -> np.ndarray:
        """A horizontal unit vector (3,) along which a knock sends an object at ``pos``.

        A held object leaves through the open side of the gripper (along the tool x axis,
        the fingers close along tool y), on the side away from the agent's base; a free
        object is sent away from the nearest agent's TCP.
        """
        if holder is not None:
            agent = self._agents[holder]
            d = agent.tcp_pose()[1][:, 0].copy()
            d[2] = 0.0
            outward = pos - agent.info.base_position
            if float(d @ outward) < 0:
                d = -d
        elif self._agents:
            tcp = min((a.tcp_pose()[0] for a in self._agents.values()),
                      key=lambda p: float(np.linalg.norm(p - pos)))
            d = pos - tcp
            d[2] = 0.0
        else:
            d = np.zeros(3)
        if np.linalg.norm(d) < 1e-6:
            return np.array([1.0, 0.0, 0.0])
        return d / np.linalg.norm(d)

    def _translate(self, pb, obj: SimObject, shift: np.ndarray) -> None:
        if obj.cloth is not None:
            obj.cloth.translate(shift)
            return
        pos, quat = pb.getBasePositionAndOrientation(obj.body)
        new = np.asarray(pos) + shift
        # never push a rigid object into the table
        lowest = (np.abs(body_pose(pb, obj.body)[1]) @ obj.geometry.half_extents)[2]
        new[2] = max(new[2], float(lowest))
        pb.resetBasePositionAndOrientation(obj.body, new.tolist(), quat)
        pb.resetBaseVelocity(obj.body, [0, 0, 0], [0, 0, 0])


def _named(name: str):
    """A body-part namer for a single-part body (an object, the table)."""
    return lambda link: name


def _link_parts(pb, body: int) -> dict[int, str]:
    """Link index (-1: the base) -> body part name (``LINK_PARTS``) of an agent's body."""
    names = {-1: pb.getBodyInfo(body)[0].decode()}
    names.update({j: pb.getJointInfo(body, j)[12].decode() for j in range(pb.getNumJoints(body))})
    return {j: LINK_PARTS.get(n, n) for j, n in names.items()}


def _quat(pb, r: np.ndarray) -> tuple[float, ...]:
    return pb.getQuaternionFromEuler(matrix_to_rpy(r).tolist())
