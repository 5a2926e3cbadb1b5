"""The task-spec AST: pydantic models shared by the YAML and the ``.goc`` syntaxes.

Both front-ends build the same plain-data document (dicts, lists, strings, numbers) and
validate it with :func:`TaskSpec.model_validate`; expressions stay source text here and are
parsed by :mod:`gocmpc.spec.expr` with their position. Every model carries a ``span`` that
the loader fills in after validation (it is not part of the YAML format or its JSON Schema).

Units: metres, seconds, radians. Poses are ``[x, y, z]`` or ``[x, y, z, roll, pitch, yaw]``.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, field_validator, model_validator
from pydantic.json_schema import SkipJsonSchema

from gocmpc.source import Span

AgentKind = Literal["ur5e", "point"]
Dof = Literal["xyz", "xyz_yaw", "xyz_tilt", "pose"]
ShapeKind = Literal["box", "cylinder", "sphere", "cup", "cloth", "point"]
ParamType = Literal["agent", "object", "keypoint", "vector", "number"]
Planner = Literal["goc", "sequence"]

#: A coordinate that is either fixed or drawn uniformly from ``[low, high]`` by the scene seed.
Coordinate = float | Annotated[list[float], Field(min_length=2, max_length=2)]


#: tags the key spans in :attr:`Node._field_spans`
KEY_SPAN = "\0key"


class Node(BaseModel):
    """Base of every AST model: strict (unknown keys are errors), immutable, with a span."""

    # allow_inf_nan: every number of a spec is finite (a NaN base would reach the solvers)
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True,
                              allow_inf_nan=False)
    span: SkipJsonSchema[Span | None] = Field(default=None, exclude=True, repr=False)
    #: spans of individual fields (e.g. the ``after`` entries), keyed by field name / index
    _field_spans: dict[Any, Span] = PrivateAttr(default_factory=dict)

    def field_span(self, key: Any) -> Span | None:
        """Span of one field or list entry, falling back to the node's own span."""
        return self._field_spans.get(key, self.span)

    def key_span(self, key: Any) -> Span | None:
        """Span of the key of one field (``name``) or mapping entry (``(name, key)``), else
        of its value. A block's key is on the line before its
        value in YAML: comments between them belong inside. Falls back to the node's own
        span, as :meth:`field_span` does."""
        mark = (KEY_SPAN, key) if isinstance(key, str) else (*key, KEY_SPAN)
        return self._field_spans.get(mark) or self._field_spans.get(key, self.span)


class AgentDecl(Node):
    """A robot (or free end-effector) that can be assigned subtasks."""

    kind: AgentKind = "point"
    base: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0],
                              description="base pose in the world: [x,y,z] or [x,y,z,r,p,y]")
    dof: Dof = Field("xyz", description="end-effector degrees of freedom the planner controls")
    start: list[float] | None = Field(
        None, description="initial end-effector position [x,y,z] (default: above the base)")
    max_speed: float = Field(0.5, gt=0, description="end-effector speed limit, m/s")
    max_accel: float = Field(2.0, gt=0, description="end-effector acceleration limit, m/s^2")
    max_angular_speed: float | None = Field(None, gt=0, description=(
        "end-effector rotation speed limit, rad/s (default 2)"))
    max_angular_accel: float | None = Field(None, gt=0, description=(
        "end-effector rotation acceleration limit, rad/s^2 (default 8)"))
    reach: float = Field(0.85, gt=0, description="radius around the base the end-effector reaches, m")
    gripper: Literal["parallel", "suction", "none"] = "parallel"

    @field_validator("base")
    @classmethod
    def _pose_len(cls, v: list[float]) -> list[float]:
        if len(v) not in (3, 6):
            raise ValueError("a pose has 3 ([x,y,z]) or 6 ([x,y,z,roll,pitch,yaw]) numbers")
        return v

    @field_validator("start")
    @classmethod
    def _start_len(cls, v: list[float] | None) -> list[float] | None:
        if v is not None and len(v) != 3:
            raise ValueError("start is an [x, y, z] position")
        return v


class Liquid(Node):
    """Liquid a cup starts filled with (simulation only: PyBullet spawns it as small rigid
    spheres; the kinematic world has no liquid)."""

    particles: int = Field(30, ge=0, le=2000, description="number of particles (0: none)")
    radius: float = Field(0.006, gt=0, le=0.05, description="particle radius, m")
    into: str | None = Field(None, description=(
        "the cup the task pours it into (default: the scene's other cup); a run in PyBullet "
        "fails unless `fraction` of the particles end there"))
    fraction: float = Field(0.8, ge=0, le=1, description=(
        "share of the particles that must end in the target cup for a success"))


class ObjectDecl(Node):
    """A tracked object: a shape, an initial pose (possibly ranges) and named keypoints."""

    shape: ShapeKind = "box"
    size: list[float] = Field(default_factory=lambda: [0.05, 0.05, 0.05],
                              description="box: [x,y,z]; cylinder/cup: [radius, height]; "
                                          "sphere: [radius]; cloth: [x, y]")
    position: list[Coordinate] = Field(
        default_factory=lambda: [0.0, 0.0, 0.0],
        description="[x,y,z]; any coordinate may be a [low, high] range drawn by the seed")
    orientation: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0],
                                     description="[roll, pitch, yaw], rad")
    keypoints: dict[str, list[float]] = Field(
        default_factory=lambda: {"center": [0.0, 0.0, 0.0]},
        description="named points in the object frame (origin at the shape's centre), m")
    mass: float = Field(0.1, gt=0)
    color: str | None = None
    fixed: bool = Field(False, description="a fixture (table spot, bin): never grasped")
    friction: float | None = Field(None, gt=0, le=10, description=(
        "simulation: lateral friction coefficient (default: the backend's, 0.8 in PyBullet)"))
    liquid: Liquid | None = Field(None, description=(
        "simulation: a cup that starts filled with liquid (PyBullet particles)"))

    @field_validator("size")
    @classmethod
    def _size(cls, v: list[float]) -> list[float]:
        if not v or any(x <= 0 for x in v):
            raise ValueError("sizes are positive lengths, m")
        return v

    @field_validator("position")
    @classmethod
    def _position(cls, v: list[Any]) -> list[Any]:
        if len(v) != 3:
            raise ValueError("position is [x, y, z]")
        for c in v:
            if isinstance(c, list) and c[0] > c[1]:
                raise ValueError(f"range [{c[0]}, {c[1]}] has low > high")
        return v

    @field_validator("orientation")
    @classmethod
    def _orientation(cls, v: list[float]) -> list[float]:
        if len(v) != 3:
            raise ValueError("orientation is [roll, pitch, yaw]")
        return v

    @field_validator("keypoints")
    @classmethod
    def _keypoints(cls, v: dict[str, list[float]]) -> dict[str, list[float]]:
        if not v:
            raise ValueError("an object needs at least one keypoint")
        for name, p in v.items():
            if len(p) != 3:
                raise ValueError(f"keypoint '{name}' must be [x, y, z]")
        return v


class Param(Node):
    """A parameter of an action schema. Agent parameters are written ``?a``.

    In YAML a parameter may be written as one string: ``"?a: agent"``,
    ``"height: number = 0.05"``.
    """

    name: str
    type: ParamType
    default: float | list[float] | str | None = None

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, v: Any) -> Any:
        if not isinstance(v, str):
            return v
        head, _, default = v.partition("=")
        name, sep, typ = head.partition(":")
        if not sep:
            raise ValueError("a parameter is written 'name: type' or 'name: type = default'")
        out: dict[str, Any] = {"name": name.strip(), "type": typ.strip()}
        if default.strip():
            d = default.strip()
            try:
                out["default"] = float(d)
            except ValueError:
                out["default"] = d
        return out


class StageDecl(Node):
    """One stage of an action: a node of the graph.

    ``waypoint`` relations must hold when the stage is reached; ``path`` relations must hold on
    the way to it. ``agents`` lists who does it (parameter names like ``?a``, or agent names);
    several agents make a synchronised stage. ``grasp``/``release`` name objects (``o``) or
    single keypoints (``cloth.corner``) attached to / detached from the stage's agent.
    ``dwell`` (s): how long the waypoint relations must hold, without a break, before the
    stage counts as done (a pour held tipped while the liquid runs out); a number, or the
    name of one of the action's ``number`` parameters.
    """

    name: str
    agents: list[str] = Field(default_factory=list)
    waypoint: list[str] = Field(default_factory=list)
    path: list[str] = Field(default_factory=list)
    grasp: list[str] = Field(default_factory=list)
    release: list[str] = Field(default_factory=list)
    dwell: float | str = Field(default=0.0,
                               description="seconds the waypoint relations must hold before "
                                           "the stage is done: a number (0..600), or the name "
                                           "of a number parameter of the action")

    @field_validator("dwell")
    @classmethod
    def _dwell(cls, v: float | str) -> float | str:
        # a name is checked against the action's parameters when a step binds them
        if isinstance(v, str):
            if not v.isidentifier():
                raise ValueError(f"dwell takes seconds: a number, or the name of a number "
                                 f"parameter of the action, got {v!r}")
            return v
        if not 0.0 <= v <= 600.0:
            raise ValueError(f"dwell must be a time within 0..600 s, got {v:g}")
        return v


class ActionSchema(Node):
    """A parameterised action (pick, place, pour, fold, handover, ...)."""

    name: str
    params: list[Param] = Field(default_factory=list)
    stages: list[StageDecl] = Field(min_length=1)
    doc: str | None = None


class PlanStep(Node):
    """An action instance in the plan.

    ``args`` bind the schema's parameters by name (or by position when a list). An agent
    parameter bound to ``?x`` is a plan variable: every step using ``?x`` gets the same
    (optimiser-chosen) agent; left unbound it gets a fresh variable. ``after`` lists step ids
    (``id``) or stages (``id.stage``) that must be done before this step starts.
    """

    id: str
    action: str
    args: dict[str, Any] | list[Any] = Field(default_factory=dict)
    after: list[str] = Field(default_factory=list)
    agents: list[str] | None = Field(
        None, description="restrict which agents may be assigned to this step's variables")


class Disturbance(Node):
    """A scripted disturbance for simulation."""

    kind: Literal["push", "move", "knock", "disable"]
    target: str = Field(description="an object (push/move/knock) or an agent (disable)")
    at: float | None = Field(None, ge=0, description="time, s")
    on: str | None = Field(None, description="event, e.g. 'grasp red' or 'complete stack_red.place'")
    delta: list[float] | None = Field(None, description="push: displacement [dx,dy,dz], m")
    to: list[float] | None = Field(None, description="move: new position [x,y,z], m")
    delay: float = Field(0.0, ge=0, description="seconds after the event")


class Weights(Node):
    """Cost weights of the timing and short-horizon subproblems, of the waypoint problem's
    pull to the middle of tolerance bands (its cost is otherwise the path length itself),
    and of the assignment's makespan."""

    makespan: float = Field(1.0, ge=0, description=(
        "assignment: the longest agent path, added to the total path length this many "
        "times (0: the paper's total path length alone, which can give every step to one "
        "arm; 1, the default, spreads work over agents)"))
    centre: float = Field(4.0, ge=0, description=(
        "waypoints: pull of a relation with a tolerance band (at/offset with tol, near, "
        "align, tilt) towards the band's middle, |aim|^2 / half-width times this, m of path "
        "(4: within a quarter of the band where the path pulls hardest; 0: the shortest "
        "path alone, on the band's nearest edge)"))
    time: float = Field(1.0, ge=0, description="spline timing: total time, 1/s")
    acceleration: float = Field(0.01, ge=0, description="spline timing: integrated |accel|^2")
    tracking: float = Field(1.0, ge=0, description="short horizon: |x - ref|^2, 1/m^2")
    smoothness: float = Field(1e-6, ge=0, description="short horizon: |accel|^2, s^4/m^2")


class Settings(Node):
    """Controller settings; the defaults suit table-top manipulation."""

    planner: Planner = "goc"
    tau: float = Field(0.4, ge=0, description="progression cutoff: time-to-node below this, s")
    epsilon: float = Field(0.02, gt=0, description="constraint tolerance, in constraint units")
    hold_tolerance: float = Field(0.03, gt=0, description="how far a held keypoint may drift "
                                                          "from its grasp offset, m")
    horizon: int = Field(10, ge=2, le=200, description="short-horizon steps")
    dt: float = Field(0.05, gt=0, le=1.0, description="control period and horizon step, s")
    min_agent_distance: float = Field(0.12, ge=0, description="end-effector separation, m")
    collision_avoidance: bool = Field(True, description=(
        "keep whole arms, what they hold and the objects apart (false: end-effector "
        "separation only, to measure what avoidance buys)"))
    collision_margin: float = Field(0.03, ge=0, le=0.5, description=(
        "clearance the controller keeps between the bodies of different agents, and between "
        "agents and objects they do not handle, m"))
    close_margin: float = Field(0.005, ge=0, le=0.5, description=(
        "clearance kept where bodies must come close: two agents on their way to a stage "
        "they do together (a pour, a hand-over), a gripper and the objects beside the one "
        "it grasps, a held object and what a stage pours it into, m"))
    max_penetration: float = Field(0.005, ge=0, description=(
        "deepest unplanned contact a successful run may have (a simulator's report), m"))
    path_grace: float = Field(0.5, ge=0, description=(
        "how long a path relation may stay broken beyond its tolerance before the run "
        "records a violation (a run with one is not a success), s"))
    max_reopens: int = Field(3, ge=0, description=(
        "times a broken path relation may re-open the node its edge starts at; after that "
        "the breach is a recorded violation, not a loop of completing and re-opening"))
    candidates: int = Field(3, ge=1, le=64, description="assignments solved per cycle")
    hysteresis: float = Field(0.1, ge=0, description="relative improvement a new assignment "
                                                     "needs before it replaces the incumbent")
    time_limit: float = Field(120.0, gt=0, description="simulated seconds before giving up")
    max_infeasible_cycles: int = Field(
        20, ge=1, description="a run ends (with a diagnosis of the constraints that cannot "
                              "hold) after this many consecutive cycles without a feasible "
                              "waypoint solution")
    weights: Weights = Field(default_factory=Weights)


class TaskSpec(Node):
    """A whole task: agents, objects, action schemas, the plan and its success test."""

    task: str
    description: str | None = None
    uses: list[str] = Field(default_factory=lambda: ["std"],
                            description="libraries of action schemas ('std' ships with gocmpc)")
    agents: dict[str, AgentDecl] = Field(min_length=1)
    objects: dict[str, ObjectDecl] = Field(default_factory=dict)
    actions: list[ActionSchema] = Field(default_factory=list)
    plan: list[PlanStep] = Field(min_length=1)
    order: list[str] = Field(default_factory=list, description=(
        "extra stage orderings: 'a.stage < b.stage' (a before b) or 'a.stage = b.stage' (two "
        "stages of different steps reached together); chains like 'a.x < b.y = c.z' too"))
    distinct: list[list[str]] = Field(default_factory=list, description=(
        "groups of plan variables (or agent names) that must be different agents: "
        "[['?a', '?b']]; one flat list ['?a', '?b'] is one group"))
    success: list[str] = Field(default_factory=list)
    disturbances: list[Disturbance] = Field(default_factory=list)
    settings: Settings = Field(default_factory=Settings)


    @field_validator("distinct", mode="before")
    @classmethod
    def _distinct_groups(cls, v: Any) -> Any:
        # one flat list of names is one group: `distinct: ['?a', '?b']`
        if isinstance(v, list) and v and all(isinstance(x, str) for x in v):
            return [v]
        return v


#: models whose dict keys are names (so the key's span names them)
NAMED_MAPS = {"agents": AgentDecl, "objects": ObjectDecl}
