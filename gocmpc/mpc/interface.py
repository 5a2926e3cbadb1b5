"""The one small protocol every world implements: kinematic, PyBullet, real UR5e arms.

It lives with the controller that consumes it, so that layers only import downwards: the
backends (and the kinematic world) import it from here.

The controller speaks only in end-effector space: it reads an :class:`Observation` and sends
one :class:`AgentCommand` per agent each cycle. A backend turns commands into motion (IK,
servoing) and keypoint observations (camera, tracker stream, ground truth).

Frames and units: world frame, z up, metres, seconds, radians (roll, pitch, yaw, URDF
convention R = Rz Ry Rx). Angles are relative to the agent's *neutral* tool orientation
(gripper pointing down).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np

from gocmpc.ir.scene import AgentInfo, Scene


@dataclass(frozen=True)
class AgentState:
    """Measured state of one agent: ``position``/``velocity`` (3,), ``angles`` rpy (3,).

    ``joints`` (6,) rad: the measured joint positions of an articulated agent (a UR5e), which
    the controller's body model needs for whole-arm collision checks; None for point agents
    and for worlds that do not know them."""

    position: np.ndarray
    velocity: np.ndarray
    angles: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gripper_closed: bool = False
    enabled: bool = True
    joints: np.ndarray | None = None


@dataclass(frozen=True)
class Contact:
    """One unplanned contact between two bodies, ``depth`` m (> 0) into each other.

    Bodies are named ``agent.link`` (``left.wrist_2``; palm and fingers are ``left.gripper``),
    ``held <object>`` for an object an agent holds, ``<object>`` for a free one, ``table``."""

    a: str
    b: str
    depth: float

    @property
    def bodies(self) -> str:
        return f"{self.a} vs {self.b}"


@dataclass(frozen=True)
class CollisionReport:
    """What a world measured about collisions after one cycle (simulation truth).

    ``contacts``: the unplanned contacts (every contact but the planned ones the world
    documents, such as a gripper with the object it holds), deepest per pair of bodies.
    ``min_clearance``: the smallest signed distance, m (< 0: interpenetrating), between the
    bodies of different agents, what they hold included; ``clearance_bodies`` the pair; None
    when there is no pair within the world's measuring range (one agent, arms far apart).
    """

    contacts: tuple[Contact, ...] = ()
    min_clearance: float | None = None
    clearance_bodies: tuple[str, str] | None = None

    @property
    def deepest(self) -> Contact | None:
        return max(self.contacts, key=lambda c: c.depth, default=None)

    def to_json(self) -> dict:
        return {"contacts": [{"bodies": c.bodies, "depth_m": c.depth} for c in self.contacts],
                "min_clearance_m": self.min_clearance,
                "closest": " vs ".join(self.clearance_bodies) if self.clearance_bodies else None}


@dataclass(frozen=True)
class CollisionSummary:
    """The collision figures of a whole run (:meth:`of` the per-cycle reports).

    ``contacts``: cycles with at least one unplanned contact; ``max_penetration`` (m, 0 when
    none) and the ``deepest`` pair ("left.wrist_2 vs right.wrist_3"); ``min_clearance`` (m,
    signed, None if never measured) and the ``closest`` pair of different agents' bodies.
    """

    contacts: int = 0
    max_penetration: float = 0.0
    deepest: str | None = None
    min_clearance: float | None = None
    closest: str | None = None

    @classmethod
    def of(cls, reports) -> CollisionSummary:
        """The summary of an iterable of :class:`CollisionReport`."""
        contacts, depth, deepest, clear, closest = 0, 0.0, None, None, None
        for r in reports:
            if r.contacts:
                contacts += 1
                d = r.deepest
                if d.depth > depth:
                    depth, deepest = d.depth, d.bodies
            if r.min_clearance is not None and (clear is None or r.min_clearance < clear):
                clear = r.min_clearance
                closest = " vs ".join(r.clearance_bodies) if r.clearance_bodies else None
        return cls(contacts, depth, deepest, clear, closest)

    def to_json(self) -> dict:
        """The fields of ``summary.json`` and ``gocmpc bench --json``."""
        return {"contacts": self.contacts, "max_penetration_m": self.max_penetration,
                "deepest_contact": self.deepest, "min_clearance_m": self.min_clearance,
                "closest_bodies": self.closest}


@dataclass(frozen=True)
class Observation:
    """What the controller sees at ``time`` (s since start).

    ``keypoints`` maps ``object.keypoint`` to a world position (3,); a keypoint missing from
    the map was not seen this cycle (the controller keeps its last estimate).
    ``extraction_time`` is the wall time spent producing the keypoints (camera, parsing), s.
    A simulator's ``observe`` fills ``collisions`` from its ``contact_report()``.
    """

    time: float
    agents: dict[str, AgentState]
    keypoints: dict[str, np.ndarray]
    extraction_time: float = 0.0
    attached: dict[str, str] = field(default_factory=dict)  # keypoint key -> agent (sim truth)
    #: contacts and clearance measured by a simulator (truth, for the run's report; the
    #: controller does not read it); None for worlds that do not measure them
    collisions: CollisionReport | None = None


@dataclass(frozen=True)
class AgentCommand:
    """A short-horizon plan for one agent.

    ``positions``/``velocities`` are (H, 3): targets at times ``dt * (1..H)`` after the
    observation; ``angles`` (H, 3) rpy. ``gripper`` asks to open or close now (None: keep).
    ``time`` is that observation's time (s, the Observation clock): a simulator that receives
    the command later (it charges the controller's latency) starts the plan's clock there, as
    a servo would, and skips targets already due; None: the plan starts when it is received.
    """

    positions: np.ndarray
    velocities: np.ndarray
    angles: np.ndarray
    dt: float
    gripper: Literal["open", "close"] | None = None
    time: float | None = None


@dataclass(frozen=True)
class DisturbanceAction:
    """A scripted disturbance to apply now (simulation only)."""

    kind: Literal["push", "move", "knock", "disable"]
    target: str
    delta: np.ndarray | None = None
    to: np.ndarray | None = None


@runtime_checkable
class Backend(Protocol):
    """A world the controller can run against."""

    name: str

    def start(self, scene: Scene) -> Observation:
        """Set up (or connect to) the world for ``scene`` and return the first observation."""
        ...

    def observe(self) -> Observation:
        """The current observation."""
        ...

    def command(self, commands: dict[str, AgentCommand]) -> None:
        """Send this cycle's plan; agents not in ``commands`` hold still."""
        ...

    def advance(self, duration: float) -> None:
        """Let ``duration`` seconds pass (integrate a simulator, or pace a real robot)."""
        ...

    def disturb(self, action: DisturbanceAction) -> None:
        """Apply a disturbance; real-robot backends raise BackendError."""
        ...

    def close(self) -> None:
        """Stop every agent and release resources; safe to call twice."""
        ...


@runtime_checkable
class SimulatedBackend(Backend, Protocol):
    """A simulator with physics that runs on after the plan (PyBullet), judged on its truth.

    The runner asks ``isinstance(backend, SimulatedBackend)`` once the graph is done: such a
    world is settled first, must be at rest, and may name a failure keypoints cannot show.
    """

    def settle(self) -> Observation:
        """Let physics run on with the agents holding still; the observation after it."""
        ...

    def at_rest(self) -> bool:
        """Whether every object has stopped moving (a tower still stands)."""
        ...

    def physical_failure(self) -> str | None:
        """Why the run failed physically (where poured liquid went), or None."""
        ...


@runtime_checkable
class DescribesAgents(Backend, Protocol):
    """A world whose agents are not the spec's simulated ones (real arms): it says what they
    are, and the controller models them so (its bodies come from the agents' infos:
    :func:`gocmpc.geometry.bodies.make_body`).

    The runner asks once, before it builds the controller and its planners; nothing in the
    controller knows which world answered.
    """

    def describe_agents(self, agents: tuple[AgentInfo, ...]) -> tuple[AgentInfo, ...]:
        """``agents`` (the spec's) as this world has them: the same names and order, with
        their real base, TCP offset and tool (``AgentInfo.tcp_offset``, ``tool_radius``)."""
        ...
