"""The GoC-MPC cycle (paper, Algorithm 1), made reactive and safe.

Each call to :meth:`Controller.step` takes one :class:`Observation` and:

1. **backtracks** - for every cut edge (done node -> remaining node) it evaluates the edge's
   path constraints on the observation (a held keypoint that drifted from its grasp offset
   breaks ``holding``); a broken edge re-opens its source, repeatedly, so only the agent whose
   work was undone goes back;
2. **assigns and places waypoints** - ranks assignments with a cheap bound
   (:mod:`gocmpc.mpc.assignment`), solves the waypoint NLP for the incumbent every cycle and
   for challengers when something changed, and switches only for a clear improvement
   (hysteresis);
3. **times** every agent's spline through its waypoints with ``<=``/``=`` arrival constraints;
4. **progresses** - an agent whose next node is less than ``tau`` s away and whose constraints
   hold within ``epsilon`` on the observation is ready; a node completes when all its agents
   are ready, and its grasp/release effects are commanded;
5. **tracks** the splines over a short horizon with a QP (limits, separation, reach, and
   whole-body collision rows: :mod:`gocmpc.problem.collision`).

A failed solve never reaches the robot as NaN: the controller keeps the last feasible plan
(re-timed from now) or brakes, and reports the failure as an event.

Before the loop, :meth:`Controller.prepare` does the one-off work (placing the nodes without
reach to rank assignments, building and cold-solving the candidates' NLPs), so that cycles
warm-solve problems that already exist; a new NLP is built mid-run only for a challenger
assignment whose bound is clearly better than the incumbent's, at most one per cycle.

**Tracker and planners.** Steps 1, 4 and 5 are cheap and answer every observation (the
*tracker*); steps 2 and 3 are the slow *planners*. By default (``external=False``, the
deterministic mode) :meth:`Controller.step` runs them all in order, as above. With
``external=True`` the planners run elsewhere (:mod:`gocmpc.mpc.workers`: a thread or a worker
process holding its own Controller): the tracker hands out a :class:`PlanRequest` (a snapshot
of the observation and of what it knows: remaining nodes, assignment, locks), a planner turns
it into a :class:`Plan` (waypoints, splines timed from the request's observation, the
assignment it chose), and :meth:`Controller.adopt` installs the newest compatible plan in one
assignment. The tracker then follows that plan's splines from where they are *now* (shifted by
the plan's age), checks progression and backtracking on every observation and solves only the
horizon QP.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import networkx as nx
import numpy as np

from gocmpc.errors import SolverError
from gocmpc.ir.expr import AgentAngle, AgentPos, Constraint, Expr, KeypointPos, evaluate
from gocmpc.ir.goc import EdgeInfo, Goc, NodeInfo, bound_text
from gocmpc.ir.refs import object_of
from gocmpc.ir.scene import DOF_ANGLES
from gocmpc.ir.settings import EstimatorSettings
from gocmpc.ir.traversal import node_agents, one_gripper_feasible
from gocmpc.mpc.assignment import AssignmentProblem, candidates, score
from gocmpc.mpc.estimation import KeypointEstimator
from gocmpc.mpc.events import Event, EventKind
from gocmpc.mpc.interface import AgentCommand, Observation
from gocmpc.problem.collision import BodySamples, Clearance, CollisionModel
from gocmpc.problem.timing import arrival_constraints
from gocmpc.rotation import AXES, nearest_rpy, rotation_matrix
from gocmpc.solvers.horizon import HorizonLimits, HorizonProblem, HorizonWeights, SeparationRows
from gocmpc.solvers.spline import CubicHermiteSpline
from gocmpc.solvers.status import SolveStatus
from gocmpc.solvers.timing import AgentPath, TimingConstraint, TimingResult, TimingSolver
from gocmpc.solvers.waypoints import WaypointResult, WaypointSolver

log = logging.getLogger(__name__)

#: the ``estimation`` argument of :class:`Controller` that means "the task's settings"
FROM_SETTINGS = "settings"


#: the waypoint problem's failures (the runner counts them): with agents to choose, and
#: without (every agent is given: the waypoints themselves cannot hold)
NO_ASSIGNMENT = "waypoint problem: no feasible assignment"
NO_WAYPOINTS = "waypoint problem: no feasible waypoints"


def waypoints_failed(events) -> bool:
    """Whether ``events`` report a waypoint solve that found no waypoints."""
    return any(e.kind == EventKind.SOLVER_FAILURE and e.detail in (NO_ASSIGNMENT, NO_WAYPOINTS)
               for e in events)
#: the horizon's failure (a braking plan is sent; the runner does not count it)
HORIZON_BRAKING = "horizon QP: no plan within the limits, even relaxed; the arms brake"


@dataclass
class PathViolation:
    """A path relation of edge ``edge`` (source, target) broken beyond its tolerance for
    longer than ``settings.path_grace``: from ``start`` to ``end`` (simulated s; ``end`` None
    while it lasts), worst excess ``worst`` over its bound (its units, > 0)."""

    edge: tuple[str, str]
    label: str
    location: str | None
    start: float
    end: float | None
    worst: float

    def to_json(self) -> dict:
        return {"edge": f"{self.edge[0]}->{self.edge[1]}", "relation": self.label,
                "location": self.location, "from_s": round(self.start, 4),
                "to_s": None if self.end is None else round(self.end, 4),
                "worst": round(self.worst, 6)}

    def message(self) -> str:
        until = "the end" if self.end is None else f"{self.end:.2f} s"
        return (f"{self.location or '<spec>'}: path `{self.label}` on {self.edge[0]} -> "
                f"{self.edge[1]} broken by {self.worst:.3g} from {self.start:.2f} s to {until}")


@dataclass(frozen=True)
class PlanRequest:
    """What a planner needs to plan: the observation and the tracker's discrete state.

    ``seq`` numbers the requests of one run; ``changed`` says the state changed since the last
    request (a planner then weighs challenger assignments again). Plain data: it crosses a
    process boundary."""

    seq: int
    obs: Observation
    remaining: frozenset[str]
    assignment: dict[str, str]
    locked: frozenset[str]
    disabled: frozenset[str]
    keypoints: dict[str, np.ndarray]
    angle_rates: dict[str, np.ndarray]
    changed: bool
    holds: dict[str, _Hold] = field(default_factory=dict)  # what is held (body cuts)
    gripper: dict[str, bool] = field(default_factory=dict)
    #: subtask -> agents the tracker took off it (its give-ways could not end a deadlock)
    barred: dict[str, frozenset[str]] = field(default_factory=dict)


@dataclass(frozen=True)
class Plan:
    """A planner's answer to a :class:`PlanRequest`.

    ``time`` (s) is the request's observation time: the splines of ``timing`` start there.
    ``remaining``/``disabled`` are the request's, so the tracker can tell a plan made for an
    older state. ``times`` are wall seconds and ``cpu`` CPU seconds of the planner's thread per
    planner (``waypoints`` includes the assignment search and challenger builds, ``timing`` the
    spline timing); ``finished`` is ``time.monotonic()`` when it was done (the worker fills it).
    """

    seq: int
    time: float
    remaining: frozenset[str]
    disabled: frozenset[str]
    waypoints: WaypointResult | None
    timing: TimingResult | None
    knot_of: dict[str, dict[int, int]]
    assignment: dict[str, str]
    events: tuple[Event, ...]
    times: dict[str, float]
    cpu: dict[str, float]
    iterations: dict[str, int]
    finished: float = 0.0

    @property
    def failed(self) -> bool:
        """Whether the planner found no waypoints (``waypoints`` are then the last ones)."""
        return waypoints_failed(self.events)


@dataclass(frozen=True)
class CycleResult:
    """The outcome of one cycle: commands to send and what happened.

    With external planners, ``plan`` is the seq of the plan followed (None: none yet),
    ``plan_age`` (s) how old it was, ``adopted`` the planner times (wall and CPU, s) of a plan
    taken this cycle, and ``waiting`` the agents standing still because their part of the plan
    ended and the plan for what they do next has not arrived. ``latency`` (wall s, observation
    to command) and ``expired`` (agent -> seconds it held at the end of its last command) are
    filled in by the runner."""

    commands: dict[str, AgentCommand]
    events: list[Event]
    times: dict[str, float]  # seconds per subproblem: waypoints, timing, horizon, total
    remaining: frozenset[str]
    assignment: dict[str, str]
    waypoint_status: SolveStatus | None
    timing_status: SolveStatus | None
    horizon_status: SolveStatus | None
    iterations: dict[str, int] = field(default_factory=dict)
    done: bool = False
    plan: int | None = None
    plan_age: float | None = None
    adopted: dict[str, float] = field(default_factory=dict)
    waiting: tuple[str, ...] = ()
    latency: float | None = None
    expired: dict[str, float] = field(default_factory=dict)
    paths: PlannedPaths | None = None  # what the cycle planned, for logs and viewers


class PlannedPaths:
    """What one cycle planned beyond its commands, for logs and viewers (world frame, m).

    ``waypoints[agent]``: the agent's remaining nodes in the order it visits them, each as
    ``(node, (3,) position)``; ``splines[agent]``: (K, 3) positions sampled along the timed
    spline from now to its end (``samples`` points). Made on first reading, from the cycle's
    (immutable) waypoint and timing results: the samples are for the log, and taking them in
    the cycle would add to the command's latency (~0.4 ms a cycle on pick-and-pour)."""

    def __init__(self, agents: tuple[str, ...], remaining: frozenset[str],
                 wp: WaypointResult | None, timing, samples: int):
        self._inputs = (agents, remaining, wp, timing, samples)
        self._made: tuple[dict, dict] | None = None

    def _make(self) -> tuple[dict, dict]:
        if self._made is None:
            agents, remaining, wp, timing, samples = self._inputs
            waypoints: dict[str, list[tuple[str, np.ndarray]]] = {}
            splines: dict[str, np.ndarray] = {}
            for a in agents:
                seq = wp.sequences.get(a, []) if wp is not None else []
                waypoints[a] = [(n, np.asarray(wp.waypoints[(n, a)], float)[:3].copy())
                                for n in seq if n in remaining and (n, a) in wp.waypoints]
                if timing is not None and a in timing.splines:
                    spline = timing.splines[a]
                    ts = np.linspace(spline.times[0], spline.times[-1], samples)
                    # the first three planned coordinates are always x, y, z (unscaled)
                    splines[a] = spline.sample(ts)[:, :3].copy()
            self._made = (waypoints, splines)
        return self._made

    @property
    def waypoints(self) -> dict[str, list[tuple[str, np.ndarray]]]:
        return self._make()[0]

    @property
    def splines(self) -> dict[str, np.ndarray]:
        return self._make()[1]


@dataclass
class _Hold:
    agent: str
    local: np.ndarray  # (3,) keypoint in the agent's tool frame at grasp time


@dataclass
class _Prepared:
    """What :meth:`Controller.prepare_next` made for the next cycle: the linearisation
    ``plan`` (M, S, 6) and the arms' forward kinematics along it; with the last cycle's
    held objects, the bodies and the agent-pair and table rows (None until a cycle has
    made collision rows), and the :func:`_rows_key` they were made for."""

    plan: np.ndarray
    linearised: list
    held: dict | None = None
    bodies: list | None = None
    rows: SeparationRows | None = None
    clearance: Clearance | None = None
    key: tuple | None = None
    #: the rows against the objects where the last observation put them, the objects'
    #: capsules (names, (C, 6) ends) and the (agent, object) pairs kept close they used
    object_rows: SeparationRows | None = None
    object_clearance: Clearance | None = None
    obstacles: tuple | None = None
    close: frozenset | None = None
    exempt: frozenset | None = None  # the contacts the object rows were made for


def _rows_key(exempt: set[tuple[str, str]], carried: set[str],
              meeting: frozenset[tuple[int, int]], active: np.ndarray) -> tuple:
    """What the agent-pair and table rows depend on beyond the plan and the bodies: the
    exempt contacts that concern a held object (a hand-over's; the table rows and the other
    agent-pair rows name no exemption), the agents meeting and the agents moving. An
    exemption for an object nobody holds (the next grasp's, a release's support) changes
    the rows against the objects only, so it does not make the others again."""
    return (frozenset(e for e in exempt if e[1] in carried), meeting, tuple(active.tolist()))


def _capsule_key(obstacles: list) -> tuple:
    """Object capsules as (names, (C, 6) ends) to compare two scenes by."""
    return (tuple(o.name for o in obstacles),
            np.array([np.concatenate([o.a, o.b]) for o in obstacles]).reshape(-1, 6))


def _same_obstacles(a: tuple | None, b: tuple, tol: float = 1e-4) -> bool:
    """The same object capsules, no end moved more than ``tol`` m (an object standing
    still: tracker noise on a moving or pushed one exceeds it)."""
    return a is not None and a[0] == b[0] and a[1].shape == b[1].shape and \
        bool(np.all(np.abs(a[1] - b[1]) <= tol))


def _carried(held: dict[str, list[tuple[str, np.ndarray]]]) -> set[str]:
    """The names of the objects in ``held`` (:meth:`Controller._held_objects`)."""
    return {name for items in held.values() for name, _ in items}


def _same_held(a: dict | None, b: dict, tol: float = 1e-3) -> bool:
    """The same objects held by the same agents, each centre (in the tool frame) within
    ``tol`` m."""
    if a is None or a.keys() != b.keys():
        return False
    for agent, items in b.items():
        other = a[agent]
        if [n for n, _ in other] != [n for n, _ in items] or any(
                np.linalg.norm(p - q) > tol for (_, p), (_, q) in zip(other, items, strict=True)):
            return False
    return True


def linearise(goc: Goc) -> Goc:
    """The sequence baseline's graph: the GoC forced into one total (topological) order.

    A group of nodes reached together (``order: a = b``) is one place in that order: every
    member follows every node before it, and no edge joins two members."""
    g = nx.DiGraph(goc.graph)
    units: list[tuple[str, ...]] = []
    for n in goc.nodes:
        group = goc.sync_group(n)
        if group not in units:
            units.append(group)
    for before, after in zip(units, units[1:], strict=False):
        for a in before:
            for b in after:
                if not g.has_edge(a, b):
                    g.add_edge(a, b, info=EdgeInfo(a, b, "order", ()))
    nx.freeze(g)
    return dataclasses.replace(goc, graph=g)


class Controller:
    """GoC-MPC (``planner="goc"``) or the sequence baseline (``planner="sequence"``).

    ``external=True``: :meth:`step` only tracks; plans come from :meth:`adopt` (see the module
    docstring). ``plan_hook`` is called at the start of every planning pass (tests make a
    planner slow with it). ``estimation``: the keypoint estimator's settings (the default:
    ``goc.settings.estimation``; None: no estimator, every keypoint taken as last seen).
    Every tuning value comes from ``goc.settings`` (:mod:`gocmpc.ir.settings`)."""

    def __init__(self, goc: Goc, planner: str | None = None, external: bool = False,
                 plan_hook: Callable[[], None] | None = None,
                 estimation: EstimatorSettings | None | Literal["settings"] = FROM_SETTINGS):
        """Long (~90 lines) on purpose: it declares every piece of state a cycle may read or
        change, each with why it exists, in one place a reader can scan."""
        self.planner = planner or goc.settings.planner
        if estimation == FROM_SETTINGS:
            estimation = goc.settings.estimation
        #: keypoint estimates from observations (None: take the last value seen)
        self.estimator = KeypointEstimator(estimation) if estimation is not None else None
        #: cycles in a row a cut edge's constraint must look broken before its node re-opens
        #: (hysteresis: one noisy estimate never re-opens a grasp); 1 without an estimator
        self._persist = estimation.confirm if estimation is not None else 1
        self._broken: dict[tuple[str, str], int] = {}  # (node, what) -> cycles broken so far
        #: node -> (last cycle counted, failing cycles in a row) while it dwells
        self._dwell_misses: dict[str, tuple[int | None, int]] = {}
        self.external = external
        self.plan_hook = plan_hook
        #: anything with a ``requested`` flag (a :class:`gocmpc.mpc.stop.StopRequest`): once set,
        #: the waypoint search tries no further candidates, so a stop is not held up by a
        #: string of IPOPT solves
        self.stop = None
        #: plan each command from where the agents will be when it lands (the last command
        #: carried on for the recent median latency): a world that runs on while the controller
        #: computes (the runner's honest and realtime clocks) otherwise sees a controller that
        #: answers late, and a 30 ms lag in a 50 ms loop set the arms oscillating
        self.compensate = False
        self._latencies: list[float] = []
        self._sent: dict[str, tuple[float, object, AgentCommand]] = {}
        self._seen_angles: dict[str, np.ndarray] = {}  # last observed angles, continuous
        self._seen: Observation | None = None  # this cycle's observation, before any prediction
        self._rigid = frozenset(o.name for o in goc.objects if not o.deformable)
        self._held_since: dict[str, float] = {}  # node -> time its relations began to hold
        self._plan: Plan | None = None
        self._adopted: dict[str, float] = {}
        self._requests = 0
        self.goc = linearise(goc) if self.planner == "sequence" else goc
        self.settings = goc.settings
        s = self.settings
        self.remaining: set[str] = set(self.goc.graph.nodes)
        self.assignment: dict[str, str] = {}
        self.locked: set[str] = set()
        self.disabled: set[str] = set()
        self.abandoned: set[str] = set()  # nodes dropped because only disabled agents may do them
        self.holds: dict[str, _Hold] = {}
        self.gripper: dict[str, bool] = {a: False for a in self.goc.agent_names}
        self.keypoints: dict[str, np.ndarray] = {}
        self.waypoints = WaypointSolver(self.goc)
        self.timing = TimingSolver(s.timing)
        self.horizon = HorizonProblem(len(self.goc.agents), 6, s.horizon.steps, s.dt, s.horizon)
        self._last_wp: WaypointResult | None = None
        #: the solves of the last cycle that found no usable waypoints (each with the row of
        #: its largest residual where IPOPT stopped): what a run that stops on them names
        self.failed_solves: tuple[WaypointResult, ...] = ()
        self._pending: list[Event] = []  # events of prepare(), reported by the first cycle
        self._unreached: dict[tuple[str, str], np.ndarray] = {}  # waypoints without reach
        self._last_timing = None
        self._last_horizon = None
        self._changed = True
        self._cycle = 0
        #: the preparation phase's result (:meth:`prepare_next`)
        self._prepared: _Prepared | None = None
        # (held objects, exempt contacts, active agents) of the last collision rows
        self._last_rows_inputs: tuple | None = None
        # a grasp or release was made this cycle (the rows for it wait for the preparation),
        # and the active agents of the rows that waited
        self._effected = False
        self._rows_pending: np.ndarray | None = None
        self._joints: dict[str, np.ndarray | None] = {}  # last observed joints per agent
        self._preparation = 0.0  # s the last preparation took (reported by the next cycle)
        self._slot_of_node = self._slots_by_node()
        self._knot_of: dict[str, dict[int, int]] = {}
        self._angle_rates: dict[str, np.ndarray] = {}
        self._timing_structure: tuple = ()
        self._last_angles: tuple[float, dict[str, np.ndarray]] | None = None
        self.collisions = self._new_collision_model() if s.collision.avoidance else None
        self.clearance = Clearance()  # what the last cycle's collision rows saw
        self._released: dict[str, set[str]] = {}  # agent -> objects it let go of just now
        self._grasp_yaw: dict[str, float] = {}  # grasp node -> the yaw its grasp turned to
        # (agent, grasp node, object) -> (object centre, TCP) when the gripper last was clear
        # of it or first touched it; grasp node -> pushes backed off (_guard_pushes)
        self._push_ref: dict[tuple[str, str, str], tuple[np.ndarray, np.ndarray]] = {}
        self._pushes: dict[str, int] = {}
        # agent -> (the grasp it stopped short of, every object's centre then)
        self._push_stopped: dict[str, tuple[str, dict[str, np.ndarray]]] = {}
        self._blocked: dict[tuple[int, int], int] = {}  # agent pair -> cycles stuck together
        self._yields: dict[tuple[str, str | None], int] = {}  # (agent, node) -> give-ways
        self._barred: dict[str, set[str]] = {}  # subtask -> agents taken off it (_bar)
        # subtask -> (agent taken off it, requests made before, plans since that found no
        # assignment): a bar no plan made with it has found waypoints for yet (_weigh_bars)
        self._on_trial: dict[str, tuple[str, int, int]] = {}
        # (subtask, agent) put back on it: without that agent no assignment was feasible
        self._unbarrable: set[tuple[str, str]] = set()
        # agent giving way -> (the agent it lets pass, that agent's node, since when)
        self._yielding: dict[str, tuple[str, str | None, float]] = {}
        self._futile: dict[str, int] = {}  # agent giving way -> cycles it did not help (at home)
        # agent -> (its next node, the nearest it came to that node's waypoint so far (m)):
        # an agent that comes no nearer is held, moving or not (_advancing)
        self._approach: dict[str, tuple[str | None, float]] = {}
        # (agent that gave way, agent it let pass, that one's node) -> give-ways that ended
        # without the node done: the pair's order is turned round after yielding.tries
        self._fruitless: dict[tuple[str, str, str | None], int] = {}
        #: path relations broken beyond tolerance for longer than ``path_grace``: a run with
        #: any is not a success (gocmpc.mpc.runner)
        self.path_violations: list[PathViolation] = []
        # (edge, relation index) -> [since when broken (s), worst excess, its record or None]
        self._breaking: dict[tuple[str, str, int], list] = {}
        #: node -> times a numeric path relation re-opened it (at most settings.max_reopens)
        self.reopen_counts: dict[str, int] = {}
        self._awaiting: dict[str, set[str]] = {}  # agent -> done stages it will go on from
        self._left: dict[str, set[str]] = {}  # such stages -> agents that left them (_left_behind)

    # ------------------------------------------------------------------ public
    @property
    def done(self) -> bool:
        return not self.remaining

    def prepare(self, obs: Observation) -> float:
        """Set up before the control loop starts (returns the seconds it took): find where
        the task puts things, then build and cold-solve the waypoint NLPs of the best
        candidate assignments, so that cycles warm-solve built problems from the first one
        on (build once, solve many). Optional: without it the first cycles do this work,
        one new NLP per cycle."""
        t0 = time.perf_counter()
        self._observe_keypoints(obs)
        if self.remaining:
            q0, p0 = self._parameters(obs)
            self._waypoints(q0, p0, obs, self._pending, cold_budget=self.settings.assignment.candidates)
            self._changed = True  # the first cycle weighs the candidates again
        return time.perf_counter() - t0

    def warm_up(self, obs: Observation) -> float:
        """Run the tracker's solvers once before the first cycle, on throwaway copies (returns
        the seconds it took): the horizon QP (its column, reach and separation-row paths,
        dense and sparse) and the collision model (IK, capsules, rows) at the agents' poses
        in ``obs``. The first calls into NumPy's and proxsuite's code pay one-time costs
        (cloth folding's first cycle took 14 ms against 4-6 ms for the next ones, on the
        honest clock), which belong to the set-up and not to the first command's latency.
        Nothing of this controller's state is touched, so a run is the same with or
        without it."""
        t0 = time.perf_counter()
        s = self.settings
        agents = self.goc.agent_names
        m, h = len(agents), s.horizon.steps
        fixed = self._fixed_limits
        x0 = np.array([np.concatenate([obs.agents[a].position, obs.agents[a].angles])
                       for a in agents], dtype=float)
        if not np.all(np.isfinite(x0)):
            return 0.0
        separation = None
        if self.collisions is not None:
            model = self._new_collision_model()
            plan = np.repeat(x0[:, None], h, 1)[:, s.collision.evaluated(h)]
            bodies = list(model.samples_all(
                [(a, plan[i, :, :3], plan[i, :, 3:6], obs.agents[a].joints, [])
                 for i, a in enumerate(agents)]))
            keypoints = {k: np.asarray(v, float) for k, v in obs.keypoints.items()
                         if np.all(np.isfinite(v))}
            separation, _ = model.rows(plan, bodies, model.obstacles(keypoints, set()), set(),
                                       np.ones(m, dtype=bool), steps=h)
        # outwards from each base, far beyond its reach and faster than its limits: columns,
        # reach blocks and (with rows) the decomposition's loop all run
        out = x0[:, :3] - fixed["centres"]
        out[:, 2] = 0.0
        out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9)
        ref = np.repeat(x0[:, None], h, 1)
        ref[:, :, :3] += (2.0 * fixed["radii"][:, None] * out)[:, None] * \
            np.linspace(0.1, 1.0, h)[None, :, None]
        ref[:, :, 3:] += 1.0
        limits, weights = self._horizon_limits(separation)
        horizon = HorizonProblem(m, 6, h, s.dt, s.horizon)
        v0 = np.zeros((m, 6))
        with np.errstate(all="ignore"):
            for _ in range(2):  # the second solve takes the warm (update) path
                try:
                    horizon.solve(x0, v0, ref, limits, weights)
                except SolverError:
                    break
        return time.perf_counter() - t0

    def _observe_keypoints(self, obs: Observation) -> None:
        """Fold the observation into the keypoint estimates (:mod:`gocmpc.mpc.estimation`):
        held keypoints ride the tool, outliers wait for confirmation, gaps keep the last
        estimate; without an estimator, and for deformable objects, the last finite value
        seen is taken."""
        # a cloth's points are not objects at rest between moves (they sag and slide as the
        # cloth is pulled): the last finite value seen, as without an estimator
        rigid: dict[str, np.ndarray] = {}
        for k, v in obs.keypoints.items():
            if self.estimator is not None and object_of(k) in self._rigid:
                rigid[k] = v
            elif np.all(np.isfinite(v)):
                self.keypoints[k] = np.asarray(v, float)
        if self.estimator is None:
            return
        held, bodies = {}, {}
        for k, h in self.holds.items():
            st = obs.agents.get(h.agent)
            if st is not None and self.gripper.get(h.agent) and object_of(k) in self._rigid:
                held[k] = np.asarray(st.position, float) + rotation_matrix(st.angles) @ h.local
                bodies[k] = f"{object_of(k)}@{h.agent}"  # one rigid object in one hand
        self.keypoints.update(self.estimator.update(rigid, held, bodies))

    def step(self, obs: Observation) -> CycleResult:
        t_start = time.perf_counter()
        self._cycle += 1
        obs = self._continuous(obs)
        self._seen_angles = {a: st.angles for a, st in obs.agents.items()}
        self._seen = obs
        self._effected = False
        events, self._pending = self._pending, []
        self._observe_keypoints(obs)
        self._estimate_angle_rates(obs)
        self._check_agents(obs, events)
        self._backtrack(obs, events)
        self._guard_pushes(obs, events)
        self._monitor_paths(obs)
        times = {"waypoints": 0.0, "timing": 0.0, "horizon": 0.0}
        iters: dict[str, int] = {}
        adopted, self._adopted = self._adopted, {}
        plan = self._plan
        extra = {"plan": plan.seq if plan else None,
                 "plan_age": obs.time - plan.time if plan else None, "adopted": adopted}
        if not self.remaining:
            commands = self._hold_still(obs)
            times["total"] = time.perf_counter() - t_start
            return CycleResult(commands, events, times, frozenset(), dict(self.assignment),
                               None, None, None, iters, True, **extra)
        waiting: tuple[str, ...] = ()
        if self.external:
            wp = plan.waypoints if plan else None
            timing = self._timing_at(plan, obs.time) if plan else None
            iters.update(plan.iterations if plan else {})
            waiting = self._waiting(plan, timing)
        else:
            if self.plan_hook is not None:
                self.plan_hook()
            q0, p0 = self._parameters(obs)
            t0 = time.perf_counter()
            wp = self._waypoints(q0, p0, obs, events)
            self._weigh_bars(waypoints_failed(events), None, obs.time)
            times["waypoints"] = time.perf_counter() - t0
            iters["waypoints"] = wp.iterations if wp else 0
            t0 = time.perf_counter()
            timing = self._timing(wp, obs) if wp is not None else None
            times["timing"] = time.perf_counter() - t0
            if timing is not None:
                iters["timing"] = timing.iterations
        if timing is not None:
            self._progress(wp, timing, obs, events)
            if self.external:
                timing = self._held_at_open_nodes(wp, timing)
        t0 = time.perf_counter()
        # plan from where the agents will be when the command lands (see compensate)
        lead = self._expected_latency() if self.compensate else 0.0
        track_obs = self._predicted(obs, lead) if lead > 0.0 else obs
        track_timing = self._shifted(timing, lead) if lead > 0.0 else timing
        commands, hstatus, hiter = self._track(track_timing, track_obs)
        if hstatus is SolveStatus.FAILED:
            events.append(Event(obs.time, EventKind.SOLVER_FAILURE, detail=HORIZON_BRAKING))
        commands = {a: dataclasses.replace(c, time=obs.time + lead)
                    for a, c in commands.items()}
        self._sent = {a: (obs.time + lead, track_obs.agents[a], c) for a, c in commands.items()}
        times["horizon"] = time.perf_counter() - t0
        iters["horizon"] = hiter
        step_time = time.perf_counter() - t_start
        self._latencies = (self._latencies + [step_time])[-self.settings.latency_window:]
        # the cycle's compute includes the preparation it used, made before its observation
        times["prepare"], self._preparation = self._preparation, 0.0
        times["total"] = step_time + times["prepare"]
        if not self.remaining:
            events.append(Event(obs.time, EventKind.DONE))
        # a failed solve leaves the last waypoints to follow; the status is the solve's
        failed = (plan is not None and plan.failed) if self.external else waypoints_failed(events)
        return CycleResult(commands, events, times, frozenset(self.remaining),
                           dict(self.assignment),
                           SolveStatus.INFEASIBLE if failed else
                           wp.status if wp else SolveStatus.FAILED,
                           timing.status if timing else None, hstatus, iters,
                           not self.remaining, waiting=waiting, paths=self._paths(wp, timing),
                           **extra)

    def _continuous(self, obs: Observation) -> Observation:
        """``obs`` with each agent's angles in the rpy triple nearest the last observed ones.

        A backend reads angles from a rotation (:func:`matrix_to_rpy`, |pitch| <= pi/2), so a
        tool tipped past pi/2 comes back as the other triple (roll and yaw half a turn away);
        the constraints on ``?a.roll`` and the tracking of the angles need them continuous.
        Angles within ``settings.angle_jump`` of the last ones are kept as measured."""
        agents = dict(obs.agents)
        changed = False
        for a, st in obs.agents.items():
            prev = self._seen_angles.get(a)
            ang = np.asarray(st.angles, dtype=float)
            if prev is None or not np.all(np.isfinite(ang)) or \
                    np.abs(ang - prev).max() <= self.settings.angle_jump:
                continue
            agents[a] = dataclasses.replace(st, angles=nearest_rpy(rotation_matrix(ang), prev))
            changed = True
        return dataclasses.replace(obs, agents=agents) if changed else obs

    # ------------------------------------------------------------------ planners apart
    def request(self, obs: Observation) -> PlanRequest:
        """A snapshot for a planner of the state after the last :meth:`step` on ``obs``."""
        self._requests += 1
        obs = self._continuous(obs)
        changed, self._changed = self._changed, False
        return PlanRequest(self._requests, obs, frozenset(self.remaining),
                           dict(self.assignment), frozenset(self.locked),
                           frozenset(self.disabled), dict(self.keypoints),
                           dict(self._angle_rates), changed, dict(self.holds),
                           dict(self.gripper),
                           {sid: frozenset(a) for sid, a in self._barred.items()})

    def plan(self, request: PlanRequest) -> Plan:
        """The planners' pass (waypoints and assignment, then timing) for ``request``, on this
        Controller's own solvers and warm starts: it runs in a planner's Controller, never in
        the tracker's. The request replaces this Controller's discrete state."""
        if self.plan_hook is not None:
            self.plan_hook()
        obs = request.obs
        self.remaining = set(request.remaining)
        self.assignment = dict(request.assignment)
        self.locked = set(request.locked)
        self.disabled = set(request.disabled)
        self.keypoints.update({k: np.asarray(v, float) for k, v in request.keypoints.items()})
        self._observe_keypoints(obs)  # a request made before the tracker's first cycle
        self._angle_rates = dict(request.angle_rates)
        self.holds = dict(request.holds)
        self.gripper.update(request.gripper)
        # the tracker decides whom to take off a subtask (_bar, in its give-ways): without
        # its word a planner beside it gave the subtask back to the barred agent in every
        # plan, and the tracker barred it again every yielding.after cycles
        self._barred = {sid: set(a) for sid, a in request.barred.items()}
        self._changed = self._changed or request.changed
        self._cycle += 1
        events, self._pending = self._pending, []
        times: dict[str, float] = {"waypoints": 0.0, "timing": 0.0}
        cpu = dict(times)
        iters: dict[str, int] = {}
        wp = timing = None
        if self.remaining:
            q0, p0 = self._parameters(obs)
            t0, c0 = time.perf_counter(), time.thread_time()
            # a challenger's NLP is built (the slow part, seconds at 20 blocks) only every
            # other pass, so that a fresh plan for the incumbent follows every build
            budget = self.settings.assignment.cold_challengers if self._cycle % 2 == 0 else 0
            wp = self._waypoints(q0, p0, obs, events, cold_budget=budget)
            times["waypoints"] = time.perf_counter() - t0
            cpu["waypoints"] = time.thread_time() - c0
            iters["waypoints"] = wp.iterations if wp else 0
            t0, c0 = time.perf_counter(), time.thread_time()
            timing = self._timing(wp, obs) if wp is not None else None
            times["timing"] = time.perf_counter() - t0
            cpu["timing"] = time.thread_time() - c0
            if timing is not None:
                iters["timing"] = timing.iterations
        return Plan(request.seq, obs.time, request.remaining, request.disabled, wp, timing,
                    {a: dict(k) for a, k in self._knot_of.items()}, dict(self.assignment),
                    tuple(events), times, cpu, iters)

    def adopt(self, plan: Plan) -> bool:
        """Follow ``plan`` from the next :meth:`step` on, unless it contradicts what the
        tracker learnt since its request: a subtask locked to one agent (its first node done)
        given to another, or work for an agent that has since been disabled. Returns whether
        it was taken; its events (assignments, solver failures) are reported by the next
        cycle."""
        for sid, agent in plan.assignment.items():
            if agent in self.disabled:
                return False
            if sid in self.locked and self.assignment.get(sid, agent) != agent:
                return False
        self._weigh_bars(waypoints_failed(plan.events), plan.seq, plan.time)
        self.assignment.update(plan.assignment)
        self._plan = plan
        self._knot_of = plan.knot_of
        if plan.waypoints is not None:
            self._last_wp = plan.waypoints  # the tracker's next nodes (give-way priority)
        self._pending.extend(plan.events)
        self._adopted = {**{f"{k}_s": v for k, v in plan.times.items()},
                         **{f"{k}_cpu_s": v for k, v in plan.cpu.items()}}
        return True

    def rebase(self, now: float) -> None:
        """Let the followed plan start at ``now``: for a set-up during which the world ran on
        but no agent was commanded (a real cell), so they still stand where it starts."""
        if self._plan is not None:
            self._plan = dataclasses.replace(self._plan, time=now)

    def _timing_at(self, plan: Plan, now: float) -> TimingResult | None:
        """``plan``'s timing seen from ``now``: every spline and arrival time shifted by the
        plan's age, so that t = 0 is now (splines hold their end once it is past)."""
        return self._shifted(plan.timing, now - plan.time)

    def _held_at_open_nodes(self, wp: WaypointResult | None,
                            timing: TimingResult) -> TimingResult:
        """``timing`` (seen from now) with each agent's spline ending at its first node not
        yet done, held there, where that node's knot is more than ``horizon.catch_up`` + dt
        in the past: the plan came too late for the agent to pass through it.

        A plan older than an agent's next leg is past that leg's node: the reference runs on
        towards the one after, the catch-up joins it there, and the agent cuts the corner and
        never reaches the node, plan after plan (stacking_8x4 seed 0 on a loaded machine:
        with plans 0.5-0.9 s old, three arms rose 3-5 cm of the 8 cm to their carries and
        sank back towards the puts for 25 s). Held, the reference leads to the node, and the
        rest of the plan follows once it is done."""
        if wp is None:
            return timing
        late = self.settings.horizon.catch_up + self.settings.dt
        splines = None
        for a, sp in timing.splines.items():
            seq = wp.sequences.get(a, [])
            i = next((j for j, n in enumerate(seq) if n in self.remaining), None)
            arrival = timing.arrival.get(a)
            k = self._knot_of.get(a, {}).get(i, 0 if i == 0 else None) if i is not None else None
            if k is None or arrival is None or len(arrival) <= k or arrival[k] >= -late or \
                    sp.times.size < k + 3:
                continue
            # the knots up to the node's (spline knot k + 1: knot 0 is the start), at rest
            end = k + 2
            vel = sp.velocities[:end].copy()
            vel[-1] = 0.0
            splines = splines if splines is not None else dict(timing.splines)
            splines[a] = CubicHermiteSpline(sp.times[:end], sp.positions[:end], vel)
        return timing if splines is None else dataclasses.replace(timing, splines=splines)

    def _expected_latency(self) -> float:
        """The latency to plan ahead for, s: the median of the recent cycles (at most half
        the horizon). Not their slowest: a spike (a loaded machine) is not predictable, and
        planning 20 cycles ahead for one sent the agents ahead of their plan."""
        if not self._latencies:
            return 0.0
        return min(float(np.median(self._latencies)), 0.5 * self.settings.horizon.steps * self.settings.dt)

    def _predicted(self, obs: Observation, lead: float) -> Observation:
        """``obs`` moved ``lead`` s on along the commands sent last: where the agents will be
        when this cycle's command reaches them (they carry on with the last one meanwhile)."""
        agents = dict(obs.agents)
        for a, st in obs.agents.items():
            sent = self._sent.get(a)
            if sent is None or not st.enabled or a in self.disabled:
                continue
            origin, start, cmd = sent
            # the command's targets are dt apart from its origin and a servo moves straight
            # between them: the pose interpolates linearly (held at the ends), the velocity is
            # the one of the step under way (cmd.velocities[k - 1] over ((k-1) dt, k dt]),
            # zero once the targets are done. Interpolating the velocities as if they were
            # values at the targets put the predicted start half a step off its own pose, and
            # the horizon's first step then broke its acceleration bound in most cycles.
            knots = np.hstack([np.vstack([start.position, cmd.positions]),
                               np.vstack([start.angles, cmd.angles])])
            last = len(knots) - 1
            u = np.clip((np.array([obs.time, obs.time + lead]) - origin) / cmd.dt, 0.0, last)
            k = np.minimum(u.astype(int), max(last - 1, 0))
            w = (u - k)[:, None]
            now, then = knots[k] * (1.0 - w) + knots[np.minimum(k + 1, last)] * w
            step = math.ceil((obs.time + lead - origin) / cmd.dt - 1e-9)
            velocity = start.velocity if step <= 0 else \
                cmd.velocities[step - 1] if step <= len(cmd.velocities) else np.zeros(3)
            agents[a] = dataclasses.replace(
                st, position=st.position + then[:3] - now[:3],
                angles=st.angles + then[3:6] - now[3:6], velocity=np.array(velocity, float))
        return dataclasses.replace(obs, agents=agents)

    def _shifted(self, timing: TimingResult | None, age: float) -> TimingResult | None:
        """``timing`` with t = 0 moved ``age`` s later (splines hold their end past it)."""
        if timing is None or age <= 0.0:
            return timing
        splines = {a: sp.later(age) for a, sp in timing.splines.items()}
        arrival = {a: np.asarray(t, float) - age for a, t in timing.arrival.items()}
        return dataclasses.replace(timing, splines=splines, arrival=arrival)

    def _waiting(self, plan: Plan | None, timing: TimingResult | None) -> tuple[str, ...]:
        """Agents with work left whose followed plan is over, while a plan for the state the
        tracker has reached since (a node done or re-opened, an agent lost) is still to come."""
        if plan is not None and plan.remaining == frozenset(self.remaining) and \
                plan.disabled == frozenset(self.disabled):
            return ()
        busy = {ref.resolve(self.assignment) for n in self.remaining
                for ref in self.goc.node(n).agents
                if not ref.slot or ref.name in self.assignment}  # unassigned: nobody's yet
        out = []
        for a in self.goc.agent_names:
            if a in self.disabled or a not in busy:
                continue
            spline = timing.splines.get(a) if timing is not None else None
            if spline is None or spline.end_time <= 0.0:
                out.append(a)
        return tuple(out)

    def _estimate_angle_rates(self, obs: Observation) -> None:
        """Angular rates by finite differences between cycles (observations carry only the
        linear velocity); without them every re-timed spline would start a rotation from rest
        and never speed up."""
        last = self._last_angles
        if last is not None and obs.time > last[0]:
            h = obs.time - last[0]
            # wrapped: a backend reporting angles in (-pi, pi] jumps by 2 pi at the seam
            self._angle_rates = {
                a: (np.mod(obs.agents[a].angles - last[1][a] + np.pi, 2 * np.pi) - np.pi) / h
                for a in obs.agents if a in last[1]}
        self._last_angles = (obs.time, {a: np.array(st.angles, float)
                                        for a, st in obs.agents.items()})

    def _start_velocity(self, agent: str, obs: Observation) -> np.ndarray:
        """(6,) measured linear velocity and angular rates of ``agent``, within its limits.

        Plans start from it; unclamped, a backend whose tracking runs a little ahead of the
        command made each cycle's plan start faster than the last, and the lead grew."""
        v = np.array(obs.agents[agent].velocity, float)
        speed = float(np.linalg.norm(v))
        limit = self.goc.agent(agent).max_speed
        if speed > limit:
            v *= limit / speed
        turn = self.goc.agent(agent).max_angular_speed
        w = np.clip(self._angle_rates.get(agent, np.zeros(3)), -turn, turn)
        return np.concatenate([v, w])

    # ------------------------------------------------------------------ evaluation
    def _lookup(self, obs: Observation):
        def lookup(sym: Expr):
            if isinstance(sym, KeypointPos):
                return self.keypoints[sym.key]
            agent = sym.agent.resolve(self.assignment)
            st = obs.agents[agent]
            if isinstance(sym, AgentPos):
                return np.asarray(st.position, float)
            assert isinstance(sym, AgentAngle)
            return float(st.angles[AXES.index(sym.axis)])
        return lookup

    def checkable_violation(self, c: Constraint, obs: Observation,
                            strict: bool = False) -> float | None:
        """:meth:`violation`, or None while ``c`` cannot be evaluated yet (an agent slot not
        assigned, a keypoint not seen)."""
        try:
            return self.violation(c, obs, strict=strict)
        except (KeyError, ValueError):
            return None

    def violation(self, c: Constraint, obs: Observation,
                  keypoints: tuple[str, ...] | None = None, strict: bool = False) -> float:
        """How far the observation is from satisfying ``c`` (<= 0: satisfied), in its units.

        For ``holding``, ``keypoints`` restricts the check to some of the held keypoints.
        Loose (the default: success tests and re-opening): a relation holds within
        ``epsilon`` beyond its own tolerance. ``strict`` (node completion, path monitoring):
        a one-sided bound (``<=``, ``>=``, ``above``, ``near``, ``inside``...) holds at that
        bound within ``min(epsilon, settings.track_slack)``; an equality keeps ``epsilon`` beyond its
        tolerance (nothing reaches a point exactly, and pick_and_pour's tip is reached only
        2.7 cm from its spout point, 1.7 cm past its 1 cm tolerance: issue 10)."""
        if c.kind == "holding":
            agent = c.agent.resolve(self.assignment)
            worst = -1.0
            st = obs.agents[agent]
            for k in keypoints or c.keypoints:
                h = self.holds.get(k)
                if h is None or h.agent != agent or not self.gripper[agent]:
                    return 1.0
                expected = st.position + rotation_matrix(st.angles) @ h.local
                drift = float(np.linalg.norm(self.keypoints[k] - expected))
                worst = max(worst, drift - self.settings.grasp.hold_tolerance)
            return worst
        if c.kind == "gripper":
            agent = c.agent.resolve(self.assignment)
            want = c.tol > 0.5
            return 0.0 if obs.agents[agent].gripper_closed == want else 1.0
        try:
            r = np.atleast_1d(np.asarray(evaluate(c.residual, self._lookup(obs)), float))
        except KeyError:
            return float("inf")  # a keypoint never seen: cannot be satisfied yet
        if not np.all(np.isfinite(r)):
            return float("inf")
        eps = self.settings.epsilon
        if strict and c.kind == "le":
            return float(r.max()) - min(eps, self.settings.track_slack)
        if c.kind == "le":
            return float(r.max()) - eps
        return float(np.abs(r).max()) - c.tol - eps

    def tolerance(self, c: Constraint) -> float:
        """How far from zero ``c``'s residual may be for :meth:`violation` to accept it
        (violation = residual - tolerance), in its units."""
        if c.kind == "holding":
            return float(self.settings.grasp.hold_tolerance)
        if c.kind == "gripper":
            return 0.0
        if c.kind == "le":
            return float(self.settings.epsilon)
        return float(c.tol + self.settings.epsilon)


    def satisfied(self, constraints, obs: Observation, strict: bool = False) -> bool:
        return all(self.violation(c, obs, strict=strict) <= 0.0 for c in constraints)

    def _monitor_paths(self, obs: Observation) -> None:
        """Record the numeric path relations of the edges being travelled (source done,
        target not) that stay broken beyond their tolerance (strict) for longer than
        ``settings.path_grace``. ``holding`` is not recorded: a lost hold re-opens the grasp
        (a knock is a disturbance to recover from, not a broken promise)."""
        grace = self.settings.path_grace
        seen: set[tuple[str, str, int]] = set()
        for a, b in self.goc.graph.edges:
            if a in self.remaining or b not in self.remaining:
                continue
            for i, c in enumerate(self.goc.edge(a, b).path):
                if c.residual is None:
                    continue
                v = self.checkable_violation(c, obs, strict=True)
                if v is None or v <= 0.0:
                    continue
                key = (a, b, i)
                seen.add(key)
                rec = self._breaking.setdefault(key, [obs.time, v, None])
                rec[1] = max(rec[1], v)
                if rec[2] is None and obs.time - rec[0] > grace:
                    rec[2] = PathViolation((a, b), c.label, c.span.location() if c.span
                                           else None, rec[0], None, rec[1])
                    self.path_violations.append(rec[2])
                    log.info("path violation: %s", rec[2].message())
                if rec[2] is not None:
                    rec[2].worst = rec[1]
        for key in [k for k in self._breaking if k not in seen]:
            rec = self._breaking.pop(key)
            if rec[2] is not None:
                rec[2].end = obs.time

    # ------------------------------------------------------------------ steps 1 and 4
    def _check_agents(self, obs: Observation, events: list[Event]) -> None:
        for name, st in obs.agents.items():
            if not st.enabled and name not in self.disabled:
                self.disabled.add(name)
                events.append(Event(obs.time, EventKind.DISABLED, agent=name))
                for sid, a in list(self.assignment.items()):
                    if a == name:
                        self.locked.discard(sid)
                        self._reopen_subtask(sid, obs, events)
                        del self.assignment[sid]
                for k in [k for k, h in self.holds.items() if h.agent == name]:
                    del self.holds[k]
                self._changed = True
        if self.disabled:  # every cycle: a done stage of theirs may have been re-opened since
            self._abandon_orphans(obs, events)

    def _abandon_orphans(self, obs: Observation, events: list[Event]) -> None:
        """Drop the remaining nodes that only disabled agents may do: a stage of a step bound to
        a disabled agent by name (its retreat after a put), or of a subtask none of whose
        eligible agents is left. Nobody can do them, and an order on them (``retreat <
        approach``) would otherwise hold every later stage back for the rest of the run; the
        success test says whether the task got done without them."""
        for n in sorted(self.remaining):
            who = [set(self.goc.subtask(r.name).eligible) if r.slot else {r.name}
                   for r in self.goc.node(n).agents]
            stuck = [w for w in who if w <= self.disabled]
            if stuck:
                self.remaining.discard(n)
                self.abandoned.add(n)
                self._changed = True
                events.append(Event(obs.time, EventKind.ABANDON, n, ",".join(sorted(set().union(*stuck))),
                                    "only disabled agents may do it"))

    def _reopen_subtask(self, sid: str, obs: Observation, events: list[Event]) -> None:
        """A subtask changes hands: every node of its unfinished steps is to be done again."""
        sub = self.goc.subtask(sid)
        for step in sub.steps:
            nodes = [n for n in self.goc.nodes if self.goc.node(n).step == step]
            if all(n not in self.remaining for n in nodes):
                continue
            for n in nodes:
                if n not in self.remaining:
                    self.remaining.add(n)
                    events.append(Event(obs.time, EventKind.REOPEN, n, detail="reassigned"))

    def _backtrack(self, obs: Observation, events: list[Event]) -> None:
        """Re-open the node whose work a broken edge constraint undid.

        A numeric path constraint on a cut edge (a, b) re-opens a (the paper's rule). A broken
        ``holding`` re-opens the grasp that established the hold, which is a unless the edge
        joins another agent's branch; a hold whose grasp is not done yet is not checked.

        A constraint must look broken on ``self._persist`` consecutive cycles (hysteresis);
        the count restarts whenever it holds again."""
        counted: dict[tuple[str, str], int] = {}  # this cycle's counts, each counted once

        def broken(key: tuple[str, str]) -> bool:
            if key not in counted:
                counted[key] = self._broken.get(key, 0) + 1
            return counted[key] >= self._persist

        def said(c: Constraint, b: str) -> str:
            # with the step's arguments, as the graph picture writes it: a library action's
            # `holding(?a, o)` is `holding(?b, shaft)` in its step
            return bound_text(c.label, self.goc.node(b).bound) if c.label else str(c.label)

        for _ in range(len(self.goc.graph) + 1):
            reopen: dict[str, str] = {}
            for a, b in self.goc.graph.edges:
                if a in self.remaining or b not in self.remaining:
                    continue
                for c in self.goc.edge(a, b).path:
                    if c.kind != "holding":
                        # hysteresis: a node completes with the relation held strictly, and
                        # re-opens only once it is broken by epsilon more than that, on
                        # consecutive cycles, at most max_reopens times (after that a broken
                        # path is a recorded violation, not a loop of completing and
                        # re-opening)
                        if self.reopen_counts.get(a, 0) < self.settings.max_reopens and \
                                self.violation(c, obs) > 0.5 * self.settings.epsilon and \
                                broken((a, f"{b}: {c.label}")):
                            reopen.setdefault(a, f"edge {a}->{b}: {said(c, b)}")
                        continue
                    for k in c.keypoints:
                        state = self.goc.keypoint_states.get(b, {}).get(k)
                        grasp = self.goc.manipulation(state.manipulation).grasp \
                            if state is not None and state.manipulation else a
                        if grasp in self.remaining:
                            continue  # that hold is not established yet
                        if self.violation(c, obs, (k,)) > 0.0 and broken((grasp, k)):
                            why = f"edge {a}->{b}: {said(c, b)} ({k})"
                            reopen.setdefault(grasp, why)
                            # and what was done since the grasp on the way to b (a carry):
                            # otherwise nothing orders the grasp before b again, and the
                            # agent would go on to b without the object
                            between = nx.descendants(self.goc.graph, grasp) & \
                                nx.ancestors(self.goc.graph, b)
                            for n in sorted(between, key=self.goc.node_index.get):
                                if n not in self.remaining and n not in self.abandoned:
                                    reopen.setdefault(n, why)
            if not reopen:
                break
            for node, why in reopen.items():
                if " (" not in why:  # a numeric path relation, not a lost hold
                    self.reopen_counts[node] = self.reopen_counts.get(node, 0) + 1
                self.remaining.add(node)
                self._undo_effects(node, obs, events)
                events.append(Event(obs.time, EventKind.REOPEN, node, detail=why))
            self._changed = True
        # what held this cycle (or was re-opened) starts from zero next time
        self._broken = {key: n for key, n in counted.items()
                        if n < self._persist and key[0] not in self.remaining}

    def _undo_effects(self, node: str, obs: Observation, events: list[Event]) -> None:
        for e in self.goc.node(node).grasps:
            agent = e.agent.resolve(self.assignment)
            for k in e.keypoints:
                self.holds.pop(k, None)
            if self.gripper.get(agent):
                self.gripper[agent] = False
                events.append(Event(obs.time, EventKind.RELEASE, node, agent, "re-grasp"))

    def _doubted(self, constraints) -> bool:
        """Whether a keypoint of ``constraints`` has an estimate the latest observations
        contradict (:meth:`KeypointEstimator.doubted`)."""
        if self.estimator is None:
            return False
        doubted = self.estimator.doubted()
        return bool(doubted) and any(k in doubted for c in constraints
                                     for k in c.keypoint_keys())

    def _progress(self, wp: WaypointResult, timing, obs: Observation,
                  events: list[Event]) -> None:
        ready: dict[str, set[str]] = {}
        for agent, seq in wp.sequences.items():
            if not seq or agent in self.disabled:
                continue
            # the agent's next node: the first of its plan still to do (an older plan, followed
            # while the planners work, may start with nodes done since)
            i = next((j for j, n in enumerate(seq) if n in self.remaining), None)
            if i is None:
                continue
            arrival = timing.arrival.get(agent)
            k = self._knot_of.get(agent, {}).get(i, 0 if i == 0 else None)
            if k is None or arrival is None or len(arrival) <= k or \
                    arrival[k] > self.settings.tau:
                continue
            ready.setdefault(seq[i], set()).add(agent)

        def reached(node: str) -> bool:
            if node not in self.remaining:
                return False  # a stale plan (kept after a failed solve) may still list it
            needed = set(node_agents(self.goc, node, self.assignment))
            if ready.get(node) != needed:
                return False
            if any(p in self.remaining for p in self.goc.graph.predecessors(node)):
                return False
            info = self.goc.node(node)
            # the paths into the node, and the numeric ones out of it: they hold where their
            # edge starts (the waypoint problem puts them there), so a node that completes
            # with one broken would be re-opened by it at once
            path = [c for p in self.goc.graph.predecessors(node)
                    for c in self.goc.edge(p, node).path]
            path += [c for q in self.goc.graph.successors(node)
                     for c in self.goc.edge(node, q).path if c.residual is not None]
            needs = list(info.waypoint) + path
            if self._doubted(needs):
                # the estimate of a keypoint it needs is contradicted by what was seen, and
                # not yet confirmed: a block just knocked out of the hand would otherwise be
                # "put" where the hand is, and released there
                return False
            if not self.satisfied(needs, obs, strict=True):
                # hysteresis: a dwell survives fewer than `_persist` failing cycles in a row
                # (10 mm of tracker noise flickers a tipped cup's tilt at its tolerance, and
                # restarting a 2 s pour on each flicker made it 25 % longer); counted once a
                # cycle, however often a group asks
                cycle, misses = self._dwell_misses.get(node, (None, 0))
                if cycle != self._cycle:
                    misses += 1
                    self._dwell_misses[node] = (self._cycle, misses)
                if misses >= self._persist:
                    self._held_since.pop(node, None)
                return False
            self._dwell_misses.pop(node, None)
            since = self._held_since.setdefault(node, obs.time)
            # reached, but held for less than its dwell so far?
            if obs.time - since < info.dwell - 1e-9:
                return False
            return self._at_rest_for_effects(info, obs) and self._turn_settled(node)

        done: list[str] = []
        for node in ready:
            if node in done or not reached(node):
                continue
            # nodes reached together (`order: a = b`) complete together, in one cycle (a
            # member done before, and not re-opened since, does not hold the others back)
            group = self.goc.sync_group(node)
            if all(m == node or m in done or m not in self.remaining or reached(m)
                   for m in group):
                done.extend(m for m in group if m not in done and m in self.remaining)
        for node in done:
            needed = set(node_agents(self.goc, node, self.assignment))
            self._held_since.pop(node, None)
            self.remaining.discard(node)
            self._changed = True
            for sid in self._slot_of_node.get(node, ()):
                self.locked.add(sid)
            events.append(Event(obs.time, EventKind.COMPLETE, node, ",".join(sorted(needed))))
            self._apply_effects(node, obs, events)
        self._left_behind(wp, obs, events)

    def _at_rest_for_effects(self, info: NodeInfo, obs: Observation) -> bool:
        """Whether every agent that grasps or releases at node ``info`` is slower than
        ``settings.grasp.effect_speed`` (a node without effects: always). A gripper closing or
        opening on the move grasps off where it should and carries the object on with the
        arm's momentum, or drops it where the cycle happens to fall."""
        limit = self.settings.grasp.effect_speed
        for e in info.effects:
            agent = e.agent.resolve(self.assignment)
            if float(np.linalg.norm(obs.agents[agent].velocity)) > limit:
                return False
        return True

    def _left_behind(self, wp: WaypointResult, obs: Observation, events: list[Event]) -> None:
        """Do a stage again that one of its agents left to serve other steps before going on.

        GoC may complete a block's ``approach``, serve another step and come back to that
        block's ``grasp``: straight from wherever it is, at table height, sweeping what is in
        the way. A done stage without effects whose successor in the same step is still to do
        (with one of its agents) is *left* once one of its agents completes a node of some
        other step; when that agent's plan then turns to the successor and the stage's
        waypoint no longer holds (by epsilon more than it completed at), the stage re-opens,
        once per leaving: the plan comes back through the approach. A stage of several agents
        (a hand-over's ``meet``) re-opens for all of them; those that stayed still hold it.
        An agent that gives way (a ``yield`` event) leaves its stages too, for its start pose:
        they are checked once it has stopped giving way (clear_row, trial 12: right went back
        from its start straight down to a block it had approached before, and its fingers hit
        the block 6.4 mm deep in PyBullet)."""
        for e in events:
            if e.kind == EventKind.YIELD and e.agent in self._awaiting:
                self._left_behind_by(e.agent, None)
        done_now = [e for e in events if e.kind == EventKind.COMPLETE and e.time == obs.time]
        for e in done_now:
            for agent in e.agent.split(","):
                self._left_behind_by(agent, e.node)
            if self._later(e.node):
                for agent in node_agents(self.goc, e.node, self.assignment):
                    self._awaiting.setdefault(agent, set()).add(e.node)
                self._left.pop(e.node, None)
        for p in sorted(self._left):
            info = self.goc.node(p)
            later = self._later(p)
            leavers = sorted(self._left[p])
            if p in self.remaining or not later or any(a in self.disabled for a in leavers):
                del self._left[p]
                continue
            nexts = {a: self._next_node(a, wp) for a in leavers}
            back = next((a for a in leavers if nexts[a] in later and a not in self._yielding),
                        None)
            if back is None:
                continue
            nxt = nexts[back]
            try:
                gone = any(self.violation(c, obs) > 0.5 * self.settings.epsilon
                           for c in info.waypoint if c.residual is not None)
            except (KeyError, ValueError):
                continue
            del self._left[p]
            if gone:
                self.remaining.add(p)
                self._changed = True
                events.append(Event(obs.time, EventKind.REOPEN, p, back,
                                    f"left for other steps before {nxt}"))

    def _left_behind_by(self, agent: str, node: str | None) -> None:
        """``agent`` goes to serve ``node`` (None: its start pose, giving way): the stages it
        awaits a successor of, in other steps than ``node``'s, are left."""
        step = self.goc.node(node).step if node is not None else None
        for p in list(self._awaiting.get(agent, ())):
            if p == node or self.goc.node(p).step == step:
                continue
            self._awaiting[agent].discard(p)
            self._left.setdefault(p, set()).add(agent)

    def _later(self, p: str) -> list[str]:
        """The remaining successors, in p's own step and sharing one of p's agents, of a
        stage p without effects (none for a stage with effects)."""
        info = self.goc.node(p)
        if info.effects:
            return []
        agents = set(node_agents(self.goc, p, self.assignment))
        return [q for q in self.goc.graph.successors(p) if q in self.remaining
                and self.goc.node(q).step == info.step
                and agents & set(node_agents(self.goc, q, self.assignment))]

    def _apply_effects(self, node: str, obs: Observation, events: list[Event]) -> None:
        info = self.goc.node(node)
        self._effected = self._effected or bool(info.releases or info.grasps)
        for e in info.releases:
            agent = e.agent.resolve(self.assignment)
            for k in e.keypoints:
                self.holds.pop(k, None)
                self._released.setdefault(agent, set()).add(object_of(k))
            self.gripper[agent] = any(h.agent == agent for h in self.holds.values())
            events.append(Event(obs.time, EventKind.RELEASE, node, agent, e.target))
        for e in info.grasps:
            agent = e.agent.resolve(self.assignment)
            st = obs.agents[agent]
            r = rotation_matrix(st.angles)
            for k in e.keypoints:
                if k in self.keypoints:
                    self.holds[k] = _Hold(agent, r.T @ (self.keypoints[k] - st.position))
            self.gripper[agent] = True
            events.append(Event(obs.time, EventKind.GRASP, node, agent, e.target))

    # ------------------------------------------------------------------ step 2
    def _slots_by_node(self) -> dict[str, tuple[str, ...]]:
        out: dict[str, tuple[str, ...]] = {}
        for n in self.goc.graph.nodes:
            out[n] = tuple(a.name for a in self.goc.node(n).agents if a.slot)
        return out

    def _parameters(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        q0 = np.array([np.concatenate([obs.agents[a].position, obs.agents[a].angles])
                       for a in self.goc.agent_names], float)
        keys = self.goc.keypoint_keys()
        p0 = np.array([self.keypoints.get(k, np.zeros(3)) for k in keys], float)
        return q0, p0

    def _eligible(self) -> dict[str, tuple[str, ...]]:
        out = {}
        for s in self.goc.subtasks:
            elig = tuple(a for a in s.eligible if a not in self.disabled)
            out[s.id] = elig or s.eligible
            # an agent that could not get to this subtask's node past another one, however
            # often that one gave way (see _give_way), is not offered it again while others are
            barred = self._barred.get(s.id, set())
            if barred and any(a not in barred for a in out[s.id]):
                out[s.id] = tuple(a for a in out[s.id] if a not in barred)
        return out

    def _anchors(self, q0: np.ndarray) -> dict[str, np.ndarray]:
        anchors: dict[str, np.ndarray] = {}
        last = self._last_wp.waypoints if self._last_wp else self._unreached
        for n in self.remaining:
            found = [v[:3] for (node, _), v in last.items() if node == n]
            if found:
                anchors[n] = found[0]
                continue
            keys: set[str] = set()
            for c in self.goc.node(n).waypoint:
                keys |= c.keypoint_keys()
            pts = [self.keypoints[k] for k in sorted(keys) if k in self.keypoints]
            anchors[n] = np.mean(pts, axis=0) if pts else q0[0, :3]
        return anchors

    def _waypoints(self, q0: np.ndarray, p0: np.ndarray, obs: Observation,
                   events: list[Event], cold_budget: int | None = None
                   ) -> WaypointResult | None:
        if cold_budget is None:
            cold_budget = self.settings.assignment.cold_challengers
        remaining = frozenset(self.remaining)
        # in plan order, never a set's order: the assignment dicts built from it (and so the
        # log, and every later iteration over them) must not depend on PYTHONHASHSEED
        slots = {a.name for n in remaining for a in self.goc.node(n).agents if a.slot}
        needed = tuple(s.id for s in self.goc.subtasks if s.id in slots)
        eligible = self._eligible()
        static = self.planner == "sequence" and bool(self.assignment)
        free = tuple(s for s in (x.id for x in self.goc.subtasks)
                     if s in needed and s not in self.locked and not static)
        fixed = {s: a for s, a in self.assignment.items() if s not in free}
        positions = {a: q0[i, :3] for i, a in enumerate(self.goc.agent_names)}
        # not an agent taken off its subtask (_bar): kept as the incumbent, the hysteresis
        # gave the subtask straight back to it, and the bar never took effect
        incumbent = {s: self.assignment[s] for s in needed if s in self.assignment and
                     (s not in free or self.assignment[s] in eligible[s])}
        reassess = self._changed or self._cycle % self.settings.assignment.reassess_every == 1 or \
            len(incumbent) < len(needed)
        count = self.settings.assignment.candidates if reassess else 1
        if free and self._last_wp is None and not self._unreached:
            self._place_without_reach(remaining, free, fixed, eligible, positions, q0, p0)
        problem = AssignmentProblem(self.goc, remaining, free, fixed, eligible,
                                    self._anchors(q0) if free else {}, positions)
        cands = candidates(problem, incumbent if len(incumbent) == len(needed) else None,
                           max(count, self.settings.assignment.hand_search) if reassess else count)
        # one object in hand at a time: drop assignments no agent order can serve with one
        # gripper (kept only if nothing else is left)
        cands = ([c for c in cands if one_gripper_feasible(self.goc, remaining, c)]
                 or cands)[:count]
        self._changed = False
        makespan = self.settings.assignment.makespan
        best, inc_result = self._solve_candidates(cands, problem, needed, incumbent, fixed, free,
                                                  remaining, q0, p0, obs, cold_budget)
        if best is None:
            events.append(Event(obs.time, EventKind.SOLVER_FAILURE,
                                detail=NO_ASSIGNMENT if needed else NO_WAYPOINTS))
            self._changed = True
            return self._last_wp if self._last_wp and \
                self._last_wp.waypoints and set(n for n, _ in self._last_wp.waypoints) >= \
                remaining else None
        if inc_result is not None and inc_result.status.usable and best is not inc_result and \
                best.score(makespan) > inc_result.score(makespan) * (
                    1.0 - self.settings.assignment.hysteresis):
            best = inc_result  # not clearly better: keep the incumbent
        new = {s: best.assignment[s] for s in needed}
        if new != incumbent:
            for s, a in sorted(new.items()):
                if incumbent.get(s) != a:
                    events.append(Event(obs.time, EventKind.ASSIGN, agent=a, detail=s))
        self.assignment.update(new)
        self._last_wp = best
        return best

    def _solve_candidates(self, cands, problem: AssignmentProblem, needed: tuple[str, ...],
                          incumbent: dict[str, str], fixed: dict[str, str], free: tuple,
                          remaining: frozenset[str], q0: np.ndarray, p0: np.ndarray,
                          obs: Observation, cold_budget: int
                          ) -> tuple[WaypointResult | None, WaypointResult | None]:
        """Solve the waypoint NLP for the candidate assignments ``cands`` (best bound first);
        returns the best usable result and the incumbent's (None where there is none).
        Building and cold-solving an NLP is the expensive part of a cycle: a challenger
        without a built NLP is tried only if its bound is clearly better than the
        incumbent's (else hysteresis would not take it), and at most ``cold_budget`` of them
        (then the next cycle reassesses)."""
        best: WaypointResult | None = None
        inc_result: WaypointResult | None = None
        makespan = self.settings.assignment.makespan
        cold = 0
        failed: list[WaypointResult] = []
        complete = len(incumbent) == len(needed)
        inc_bound = score(problem, {**fixed, **incumbent}) if complete and free else np.inf
        cuts = self._body_cuts(obs)
        grasp_yaw = self._grasp_yaws()
        for cand in cands:
            if self.stop is not None and self.stop.requested:
                break
            asg = {s: cand[s] for s in needed}
            # finished subtasks stay in the NLP's assignment: its key then survives their
            # completion, and one built problem serves the rest of the task
            whole = {**self.assignment, **cand}
            if asg != incumbent and not self.waypoints.has_problem(remaining, whole):
                if score(problem, cand) > inc_bound * (1.0 - self.settings.assignment.hysteresis):
                    continue
                if cold >= cold_budget and best is not None:
                    self._changed = True
                    continue
                cold += 1
            r = self.waypoints.solve(remaining, whole, q0, p0, cuts=cuts, grasp_yaw=grasp_yaw)
            if asg == incumbent:
                inc_result = r
            if not r.status.usable:
                failed.append(r)
            elif best is None or r.score(makespan) < best.score(makespan):
                best = r
        if best is None and failed:
            self.failed_solves = tuple(failed)
        return best, inc_result

    def _place_without_reach(self, remaining, free, fixed, eligible, positions, q0, p0) -> None:
        """Before any plan exists, find where the task puts things, whoever does it (the
        waypoint NLP without the arms' reach), so the assignment bound can see which arms
        reach those places: the keypoints a node mentions are where things are now, not
        where a tower goes, and a bound on those chose arms that could not reach the tower."""
        first = candidates(AssignmentProblem(self.goc, remaining, free, fixed, eligible,
                                             self._anchors(q0), positions), None, 1)[0]
        r = self.waypoints.solve(remaining, {**self.assignment, **first}, q0, p0,
                                 relax_reach=True)
        if r.status.usable:
            self._unreached = dict(r.waypoints)

    # ------------------------------------------------------------------ step 3
    def _agent_dims(self, agent: str) -> list[int]:
        """Indices into [x, y, z, roll, pitch, yaw] of the agent's planned coordinates."""
        return [0, 1, 2] + [3 + AXES.index(a) for a in DOF_ANGLES[self.goc.agent(agent).dof]]

    def _timing_scale(self, agent: str) -> np.ndarray:
        """Per planned coordinate, the factor into the timing problem's units (m per m, m
        per rad). The timing solver limits the norm of the whole velocity by one speed; with
        angles in rad a 2 rad tilt at 0.5 m/s took 4 s. Scaled so that the angular limits of
        the horizon QP correspond to the linear ones, rotation is timed at its own speed."""
        info = self.goc.agent(agent)
        k = min(info.max_speed / info.max_angular_speed, info.max_accel / info.max_angular_accel)
        dims = self._agent_dims(agent)
        return np.array([1.0 if d < 3 else k for d in dims])

    def _horizon_limits(self, separation: SeparationRows | None
                        ) -> tuple[HorizonLimits, HorizonWeights]:
        """The horizon's limits (the fixed ones with this cycle's separation rows) and cost
        weights."""
        s, fixed = self.settings, self._fixed_limits
        limits = HorizonLimits(max_speed=fixed["speed"], max_accel=fixed["accel"],
                               lower=fixed["lower"], upper=fixed["upper"],
                               reach_centres=fixed["centres"], reach_radii=fixed["radii"],
                               min_distance=s.collision.min_agent_distance,
                               max_angular_speed=fixed["angular_speed"],
                               max_angular_accel=fixed["angular_accel"],
                               separation=separation)
        return limits, HorizonWeights(tracking=s.horizon.tracking,
                                      smoothness=s.horizon.smoothness)

    def _new_collision_model(self) -> CollisionModel:
        s = self.settings
        return CollisionModel(self.goc.agents, self.goc.objects, s.collision,
                              s.scene.table_height)

    @functools.cached_property
    def _fixed_limits(self) -> dict[str, np.ndarray]:
        """The horizon's per-agent limits that never change (M,) / (M, 3), and each agent's
        planned coordinates and their timing scale: made once, not in every tracker cycle."""
        agents = [self.goc.agent(a) for a in self.goc.agent_names]
        centres = np.array([a.base_position for a in agents], dtype=float)
        radii = np.array([a.reach for a in agents], dtype=float)
        lower, upper = centres - radii[:, None], centres + radii[:, None]
        lower[:, 2] = self.settings.scene.table_height
        return {
            "speed": np.array([a.max_speed for a in agents], dtype=float),
            "accel": np.array([a.max_accel for a in agents], dtype=float),
            "angular_speed": np.array([a.max_angular_speed for a in agents], dtype=float),
            "angular_accel": np.array([a.max_angular_accel for a in agents], dtype=float),
            "centres": centres, "radii": radii, "lower": lower, "upper": upper,
            "dims": {a.name: self._agent_dims(a.name) for a in agents},
            "scale": {a.name: self._timing_scale(a.name) for a in agents},
        }

    def _timing(self, wp: WaypointResult, obs: Observation):
        """Per-agent splines. Before a node that waits for another agent (a ``<=`` edge from
        a remaining node of someone else) a *wait knot* repeats the previous point: the agent
        dwells where it is and then moves at full speed, instead of creeping towards a spot
        the other agent is still using."""
        paths = []
        seqs = self._planned(wp)
        knot_of: dict[str, dict[int, int]] = {}
        for a in self.goc.agent_names:
            info = self.goc.agent(a)
            dims = self._agent_dims(a)
            st = obs.agents[a]
            full = np.concatenate([st.position, st.angles])
            vel = self._start_velocity(a, obs)
            scale = self._timing_scale(a)
            prev = full[dims] * scale
            knots: list[np.ndarray] = []
            rest: list[np.ndarray] = []
            index: dict[int, int] = {}
            for i, n in enumerate(seqs[a]):
                point = np.asarray(wp.waypoints[(n, a)], float) * scale
                if self._waits(n, a):
                    knots.append(prev)
                    rest.append(np.zeros(len(dims), dtype=bool))
                index[i] = len(knots)
                knots.append(point)
                rest.append(self._knot_rest(n, a, dims))
                prev = point
            if not knots and a not in self.disabled:
                if self._waits_on_path(a, wp):
                    # waiting for another agent on an edge with a path relation (a stroke
                    # held low): it waits where it is; carried home and back, a held sponge
                    # broke its stroke's height while the other arm cleared the strip
                    knots.append(prev)
                else:
                    # an agent without work goes back to its start, out of the others' way
                    knots.append(np.concatenate([info.start, np.zeros(3)])[dims] * scale)
                rest.append(np.ones(len(dims), dtype=bool))
            knot_of[a] = index
            pts = np.array(knots, float).reshape(-1, len(dims))
            paths.append(AgentPath(a, full[dims] * scale, vel[dims] * scale, pts, info.max_speed,
                                   info.max_accel,
                                   np.array(rest, dtype=bool).reshape(-1, len(dims))))
        arrivals = arrival_constraints(self.goc, frozenset(self.remaining), self.assignment, seqs)
        cons = [TimingConstraint(c.kind, c.agent_a, knot_of[c.agent_a][c.index_a], c.agent_b,
                                 knot_of[c.agent_b][c.index_b]) for c in arrivals]
        # Warm-start only while the knot structure is unchanged, and without the previous
        # solve's segment stretch factors: they hold segments long after the motion that
        # needed them is done (an agent then creeps towards a node it should reach).
        structure = tuple((a, tuple(seqs[a]), tuple(knot_of[a].values()))
                          for a in self.goc.agent_names)
        warm = self._last_timing if structure == self._timing_structure else None
        if warm is not None:
            warm = dataclasses.replace(warm, stretch={})
        result = self.timing.solve(paths, cons, warm)
        self._timing_structure = structure
        if result.status.usable or self._last_timing is None:
            self._last_timing = result
        self._knot_of = knot_of
        return result

    def _knot_rest(self, node: str, agent: str, dims: list[int]) -> np.ndarray:
        """The planned coordinates (``dims``) in which ``agent``'s spline is at rest at
        ``node``'s waypoint: all of them at a grasp, release or dwell (a gripper closes and
        opens at rest; the plan also ends there, :meth:`_until_effect`), and the angles at
        either end of an edge with a path relation that the agent's rotation moves
        (:meth:`_turn_bound`)."""
        info = self.goc.node(node)
        if info.effects or info.dwell > 0.0:
            return np.ones(len(dims), dtype=bool)
        angles = np.array([d >= 3 for d in dims])
        if angles.any() and self._stops_turning(node, agent):
            return angles
        return np.zeros(len(dims), dtype=bool)

    def _stops_turning(self, node: str, agent: str) -> bool:
        """Whether ``node`` is an end of an edge with a path relation that ``agent``'s
        rotation moves (:meth:`_turn_bound`)."""
        edges = [self.goc.edge(p, node) for p in self.goc.graph.predecessors(node)]
        edges += [self.goc.edge(node, q) for q in self.goc.graph.successors(node)]
        return any(self._turn_bound(e, agent) for e in edges)

    def _turn_settled(self, node: str) -> bool:
        """Whether every agent of ``node`` whose spline stops turning there
        (:meth:`_stops_turning`) turns slower than ``settings.turn_rate`` in each angle it
        controls. Completed on its tolerance band alone, a cup stood up out of a pour left
        ``upright`` still turning at 1.1 rad/s 0.12 rad from vertical, and the next plan,
        starting at that rate, swung it 0.16 rad past vertical (pour_coaster, seed 3)."""
        for agent in node_agents(self.goc, node, self.assignment):
            axes = DOF_ANGLES[self.goc.agent(agent).dof]
            if not axes or not self._stops_turning(node, agent):
                continue
            rates = self._angle_rates.get(agent, np.zeros(3))
            if max(abs(float(rates[AXES.index(a)])) for a in axes) > self.settings.turn_rate:
                return False
        return True

    def _turn_bound(self, edge: EdgeInfo, agent: str) -> bool:
        """Whether ``edge`` has a numeric path relation that ``agent``'s rotation moves: one
        on its angles or on keypoints it holds along the edge (a cup's tilt).

        Between two knots a free knot velocity swings such a relation out of its band: a cup
        stood up out of a pour at ~1.8 rad/s came out of ``upright`` still turning, and the
        acceleration-optimal spline carried its pitch 0.23 rad past vertical on a carry that
        allowed 0.2 (pour_coaster, kinematic seed 3). At rest in the angles at both ends,
        the angles of a segment move along the straight line between its knots, which both
        satisfy the relation (the waypoint problem puts a path relation at its edge's ends)."""
        held: set[str] = set()
        for c in edge.path:
            if c.kind == "holding" and c.agent is not None and \
                    c.agent.resolved(self.assignment) == agent:
                held.update(c.keypoints)
        for c in edge.path:
            if c.residual is None:
                continue
            if held & c.keypoint_keys():
                return True
            if any(isinstance(e, AgentAngle) and e.agent.resolved(self.assignment) == agent
                   for e in c.symbols()):
                return True
        return False

    def _waits_on_path(self, agent: str, wp: WaypointResult) -> bool:
        """Whether ``agent``'s next node (which :meth:`_planned` held back: it waits for
        another agent) is entered by an edge from a done node with a numeric path relation.
        Such an agent waits where it is. Any other waiting agent goes back towards its start,
        out of the others' way: with blocks in hand, waiting in place instead slowed block
        stacking by up to 35 % (seeds 3 and 4, the other arm had to work round it)."""
        nxt = next((n for n in wp.sequences.get(agent, ()) if n in self.remaining), None)
        if nxt is None:
            return False
        return any(c.residual is not None
                   for p in self.goc.graph.predecessors(nxt) if p not in self.remaining
                   for c in self.goc.edge(p, nxt).path)

    def _planned(self, wp: WaypointResult) -> dict[str, list[str]]:
        """Each agent's nodes to time now: up to its next grasp or release, and stopping
        before a node that waits for another agent's node beyond that agent's own plan (it
        then waits at rest where it is, out of the way)."""
        seqs = {a: (self._until_effect(s) if a not in self.disabled else [])
                for a, s in wp.sequences.items()}
        changed = True
        while changed:
            changed = False
            planned = {(a, n) for a, s in seqs.items() for n in s}
            for a, seq in seqs.items():
                for i, n in enumerate(seq):
                    blocked = any(
                        p in self.remaining and (j, p) not in planned
                        for p in self.goc.graph.predecessors(n)
                        for j in node_agents(self.goc, p, self.assignment)
                        if j != a)
                    if blocked:
                        seqs[a] = seq[:i]
                        changed = True
                        break
        return seqs

    def _until_effect(self, seq: list[str]) -> list[str]:
        """The agent's nodes up to and including its next grasp, release or dwell: the spline
        ends at rest there, as a gripper should (a spline free to pass through a grasp starts
        with almost no acceleration, and re-planning from that start creeps forever), and an
        agent that must stay at a node for a while stops there."""
        for i, n in enumerate(seq):
            info = self.goc.node(n)
            if info.effects or info.dwell > 0.0:
                return seq[: i + 1]
        return seq

    def _waits(self, node: str, agent: str) -> bool:
        for p in self.goc.graph.predecessors(node):
            if p in self.remaining and agent not in node_agents(self.goc, p, self.assignment):
                return True
        return False

    # ------------------------------------------------------------------ step 5
    def _track(self, timing, obs: Observation):
        s = self.settings
        agents = self.goc.agent_names
        M, H = len(agents), s.horizon.steps
        x0 = np.zeros((M, 6))
        v0 = np.zeros((M, 6))
        ref = np.zeros((M, H, 6))
        ts = s.dt * np.arange(1, H + 1)
        fixed = self._fixed_limits
        # pinned at x0, not only given x0 as reference: the collision and clearance rows
        # would otherwise still move it - in a hand-over they pushed the giver (still
        # holding) up and the taker (still closing) down 4 cm apart, and the taker's hold
        # check then re-grasped (the UR5e backend faulted: told to open before it held).
        # Only once it can stop within one step at its acceleration limit: faster, it is
        # only given x0 as reference and the horizon brakes it within its limits
        gripping = np.array([self._gripping(a, obs) for a in agents])
        at_rest = np.array([np.linalg.norm(obs.agents[a].velocity) <=
                            self.goc.agent(a).max_accel * s.dt for a in agents])
        for i, a in enumerate(agents):
            st = obs.agents[a]
            x0[i] = np.concatenate([st.position, st.angles])
            v0[i] = self._start_velocity(a, obs)
            ref[i] = x0[i]
            stopped = a in self._push_stopped and \
                self._next_node(a) == self._push_stopped[a][0] or gripping[i]
            if timing is not None and a in timing.splines and a not in self.disabled and \
                    not stopped:
                dims = fixed["dims"][a]
                scale = fixed["scale"][a]
                ref[i][:, dims] = timing.splines[a].sample(ts) / scale
                if self.external and s.horizon.catch_up > 0.0:
                    # a plan made a while ago from an older state: the reference starts where
                    # the agent is, as fast as it goes, and joins the plan critically damped,
                    # instead of asking the first step to jump the gap (which broke its
                    # acceleration bound in most cycles, each then a set of constrained QPs
                    # instead of the closed form)
                    tau, now = s.horizon.catch_up, np.zeros(1)
                    gap = x0[i][dims] - timing.splines[a].sample(now)[0] / scale
                    rate = v0[i][dims] - timing.splines[a].sample_velocity(now)[0] / scale
                    ref[i][:, dims] += np.exp(-ts / tau)[:, None] * (
                        gap + (rate + gap / tau) * ts[:, None])
        active = np.array([a not in self.disabled for a in agents]) & ~(gripping & at_rest)
        separation = None
        if self.collisions:
            self._give_way(obs, x0, ref)
            separation = self._collision_rows(obs, x0, active)
        limits, weights = self._horizon_limits(separation)
        result = self.horizon.solve(x0, v0, ref, limits, weights, active)
        commands = {}
        for i, a in enumerate(agents):
            pos = result.positions[i]
            vel = result.velocities[i]
            commands[a] = AgentCommand(pos[:, :3].copy(), vel[:, :3].copy(), pos[:, 3:].copy(),
                                       s.dt, "close" if self.gripper[a] else "open")
        return commands, result.status, result.iterations

    def _gripping(self, agent: str, obs: Observation) -> bool:
        """Whether ``agent``'s gripper has not yet done what the last command sent asked
        (``obs`` is later than that command): the agent then holds where it is. A real
        gripper takes 0.3-1 s to close, and a hand-over's giver opens only once the taker
        holds (the UR5e backend); an arm that moved on meanwhile would lift before its
        fingers closed or pull the object between two hands. The simulated worlds report the
        new state in the first observation after the command, so there this never holds an
        agent."""
        sent = self._sent.get(agent)
        if sent is None or sent[2].gripper is None or agent in self.disabled:
            return False
        st = obs.agents[agent]
        return st.enabled and (sent[2].gripper == "close") != bool(st.gripper_closed)

    def _give_way(self, obs: Observation, x0: np.ndarray, ref: np.ndarray) -> None:
        """Resolve a deadlock between two agents whose bodies block each other.

        Each agent's reference runs through the other, the separation rows hold both, and
        neither moves or comes nearer its next node (:meth:`_advancing`): after
        ``yielding.after`` such cycles the agent of lower priority (whose
        next node comes later in the graph's order) gives way - its reference becomes its
        start pose, out of the work area - until the other has done the node it was heading
        for (or ``yielding.duration`` s pass). A give-way that stops helping
        (:meth:`_yield_futile`) ends early: if the start pose blocks the other as well, the
        other is taken off that node's subtask; if the other waits for something else, the
        agent goes back to work. ``ref`` (M, H, 6) is changed in place.

        The other can only be taken off a subtask that is not under way: one that already
        holds its block cannot, and the agent of lower priority then gave way to it again and
        again - parked, back to work when parking did not help, blocked again six cycles
        later (33 times at one put in stacking_11x4 on the honest clock). So a pair's order is
        turned round once ``yielding.tries`` of one agent's give-ways to the other at one node
        ended without that node done, while the other cannot be taken off it
        (:meth:`_turned`): the agent that kept being let pass in vain gives way instead, so
        that at least the other's node gets done rather than neither. The counts stay for
        the rest of the run, so the pair keeps the turned order at its next encounters
        instead of flipping back; once the turned order has been as fruitless, the graph's
        order holds again (a livelock that the run's time-limit reason then names)."""
        agents = self.goc.agent_names
        y = self.settings.yielding
        near = self.settings.collision.margin + y.near
        advancing = self._advancing(x0)
        for a, (other, node, since) in list(self._yielding.items()):
            if node is None or node not in self.remaining or other in self.disabled or \
                    obs.time - since > y.duration:
                if node is not None and node in self.remaining and other not in self.disabled:
                    self._fruitless[(a, other, node)] = \
                        self._fruitless.get((a, other, node), 0) + 1
                del self._yielding[a]
                self._futile.pop(a, None)
            else:
                futile = self._yield_futile(a, other, obs, x0, ref, near)
                # blocked by where a waits: the task level chooses; waiting for something
                # else (perhaps a itself): a goes back to work
                if futile == "waiting" or (futile == "blocked" and self._bar(other, node, obs)):
                    if futile == "waiting":
                        self._fruitless[(a, other, node)] = \
                            self._fruitless.get((a, other, node), 0) + 1
                    del self._yielding[a]
                    self._futile.pop(a, None)
        for (i, j), d in self.clearance.pairs.items():
            stuck = d < near and all(
                (np.linalg.norm(obs.agents[agents[k]].velocity) < y.still_speed
                 or not advancing[k]) and
                np.linalg.norm(ref[k, -1, :3] - x0[k, :3]) > y.short for k in (i, j))
            count = self._blocked.get((i, j), 0) + 1 if stuck else 0
            self._blocked[(i, j)] = count
            a, b = agents[i], agents[j]
            if count < y.after or a in self._yielding or b in self._yielding:
                continue
            first, second = sorted((a, b), key=self._priority)
            node = self._next_node(first)
            self._blocked[(i, j)] = 0
            tries = self._yields.get((first, node), 0) + 1
            self._yields[(first, node)] = tries
            if tries > y.tries:
                if self._bar(first, node, obs):
                    continue
                if self._turned(first, second, node):
                    first, second = second, first
                    node = self._next_node(first)
            self._yielding[second] = (first, node, obs.time)
            self._pending.append(Event(obs.time, EventKind.YIELD, node, second,
                                       f"gives way to {first}"))
        for a in self._yielding:
            i = agents.index(a)
            ref[i, :, :3] = np.asarray(self.goc.agent(a).start, float)

    def _advancing(self, x0: np.ndarray) -> list[bool]:
        """Per agent, whether it came nearer to its next node's waypoint in this cycle, by
        ``yielding.progress`` beyond the nearest it had been; for an agent with nothing left
        to do, nearer to its start pose, where its plan takes it (stacking_8x4 seed 0: idle
        arm0 rocked by its start, 3 cm from arm1 held under block5's approach, for 50 s).
        An agent giving way counts as advancing, and starts afresh once it is back at work
        (else held for being farther from its node than before it gave way).

        Standing still is not the only way to be held: on the honest clock, arms pressed
        together by the separation rows rock or slide along each other at 2-20 cm/s (each
        cycle's rows are made for where the arms were a latency ago), so the speed test
        never saw them stand, and neither gave way - stacking_8x4 seed 0 had three arms at the
        middle tower rocking for 12 s, then two sliding 1 cm into each other until the time
        limit."""
        out = []
        wp = self._last_wp.waypoints if self._last_wp is not None else {}
        for i, a in enumerate(self.goc.agent_names):
            node = self._next_node(a)
            target = wp.get((node, a)) if node is not None else self.goc.agent(a).start
            if target is None or a in self._yielding:
                self._approach.pop(a, None)
                out.append(True)
                continue
            dist = float(np.linalg.norm(x0[i, :3] - np.asarray(target, float)[:3]))
            last = self._approach.get(a)
            nearer = last is None or last[0] != node or \
                dist < last[1] - self.settings.yielding.progress
            if nearer:
                self._approach[a] = (node, dist)
            out.append(nearer)
        return out

    def _turned(self, first: str, second: str, node: str | None) -> bool:
        """Whether ``second`` should not give way to ``first`` at ``node`` again: at least
        ``yielding.tries`` of its give-ways there ended with the node still open, and fewer
        of ``first``'s give-ways to ``second`` at ``second``'s next node did. Never while
        ``second``'s next node waits for one still open (often ``first``'s own: a block
        stacked on the one ``first`` has just put and must retreat from): let pass, second
        could not get it done (stacking_8x4 seed 1 on the honest clock: arm1 gave way to
        arm0 at block2's carry, which waited for arm1's retreat from block1)."""
        tries = self.settings.yielding.tries
        own = self._next_node(second)
        if own is None or self._fruitless.get((second, first, node), 0) < tries:
            return False  # with nothing of its own to do, giving way costs second nothing
        if any(p in self.remaining for p in self.goc.graph.predecessors(own)):
            return False
        return self._fruitless.get((first, second, own), 0) < tries

    def _yield_futile(self, a: str, other: str, obs: Observation, x0: np.ndarray,
                      ref: np.ndarray, near: float) -> str | None:
        """Whether agent ``a``'s give-way to ``other`` has stopped helping: ``a`` has stood at
        its start pose and ``other`` has stood still for ``yielding.after`` cycles. Then
        ``"blocked"`` if ``other`` still wants to move and is within reach of ``a``'s body
        (the start pose is in the way itself: a tower next to ``a``'s base), else
        ``"waiting"`` (``other`` waits for something else, perhaps for ``a``: keeping ``a``
        parked would hold both until the run stalls); None while it may still help.
        ``ref`` is before the give-way."""
        y = self.settings.yielding
        agents = self.goc.agent_names
        i, j = agents.index(a), agents.index(other)
        home = np.asarray(self.goc.agent(a).start, float)
        # both standing: counting the other as held also when it rocks without getting
        # nearer (as the blocked test does) ended give-ways that were still helping, and
        # frozen stacking_11x4 seed 0 stalled (it succeeds without; honest 8x4 stays 5/5)
        still = (np.linalg.norm(x0[i, :3] - home) < y.pending
                 and all(np.linalg.norm(obs.agents[agents[k]].velocity) < y.still_speed
                         for k in (i, j)))
        self._futile[a] = self._futile.get(a, 0) + 1 if still else 0
        if self._futile[a] < y.after:
            return None
        d = self.clearance.pairs.get((min(i, j), max(i, j)), np.inf)
        wants = np.linalg.norm(ref[j, -1, :3] - x0[j, :3]) > y.pending
        return "blocked" if wants and d < near else "waiting"

    def _bar(self, agent: str, node: str | None, obs: Observation) -> bool:
        """The task level's answer to a deadlock that giving way did not end: ``agent`` is
        taken off the subtask of ``node`` (if the subtask is not under way and another agent
        may do it) and the assignment is solved again. True if it was.

        Under way means that a grasp or release of the subtask is done (:meth:`_under_way`),
        not merely a node: a subtask whose approach is done is locked to its agent, but
        nothing is in hand yet, and its done nodes are opened again for the next agent.
        Counting it as under way left a livelock: stacking_11x4 seed 3 on the honest clock,
        arm1's approach to a block in front of idle arm0's start pose, done once and then
        left, was held off by arm0 standing at that start pose; arm0 gave way to it 19 times,
        parking where it already stood, until the time limit."""
        if node is None:
            return False
        for sid in self._slot_of_node.get(node, ()):
            if self.assignment.get(sid) != agent or self._under_way(sid) or \
                    (sid, agent) in self._unbarrable:
                continue
            barred = agent in self._barred.get(sid, ())
            others = [a for a in self.goc.subtask(sid).eligible
                      if a != agent and a not in self.disabled
                      and a not in self._barred.get(sid, set())]
            if not (others or barred):
                continue
            if sid in self.locked:
                self.locked.discard(sid)
                self._reopen_subtask(sid, obs, self._pending)
            if barred:
                # the plan without it is on its way (20 s at 20 blocks on a busy machine):
                # no new event at every encounter meanwhile, and its trial goes on
                return True
            self._barred.setdefault(sid, set()).add(agent)
            self._on_trial[sid] = (agent, self._requests, 0)
            self._changed = True
            self._pending.append(Event(obs.time, EventKind.REASSIGN, node, agent,
                                       f"blocked at {node} after {self.settings.yielding.tries} give-ways"))
            return True
        return False

    def _weigh_bars(self, failed: bool, seq: int | None, now: float) -> None:
        """Judge the bars (:meth:`_bar`) by the plans made with them: ``failed`` tells whether
        a plan (request ``seq``; None: planned in this cycle, after every bar so far) found
        no feasible assignment. A bar is kept once a plan made with it finds waypoints; after
        ``yielding.bar_plans`` that found none it is lifted and the agent is not taken off
        that subtask again. The other agents the spec allows may all be unable to do it
        (out of their reach): stacking_20x6 seed 3 on the honest clock, arm3 taken off the
        block in front of it, ended after 20 plans without a feasible assignment."""
        for sid, (agent, since, fails) in list(self._on_trial.items()):
            if seq is not None and seq <= since:
                continue  # requested before the bar
            if not failed:
                del self._on_trial[sid]
                continue
            if fails + 1 < self.settings.yielding.bar_plans:
                self._on_trial[sid] = (agent, since, fails + 1)
                continue
            del self._on_trial[sid]
            barred = self._barred.get(sid, set())
            barred.discard(agent)
            if not barred:
                self._barred.pop(sid, None)
            self._unbarrable.add((sid, agent))
            self._changed = True
            self._pending.append(Event(now, EventKind.REASSIGN, None, agent,
                                       f"back on {sid}: no feasible assignment without it"))

    def _under_way(self, sid: str) -> bool:
        """Whether a node of subtask ``sid`` with a grasp or release is done: its agent holds,
        or has put, what the subtask is about, and cannot hand the subtask on."""
        steps = set(self.goc.subtask(sid).steps)
        return any(self.goc.node(n).effects and n not in self.remaining
                   for n in self.goc.nodes if self.goc.node(n).step in steps)

    @property
    def dwelling(self) -> bool:
        """Whether an open node with a ``dwell`` holds and is being held for it (a pour's
        tipped cup while the liquid runs out): its agents stand still on purpose."""
        return any(n in self.remaining and self.goc.node(n).dwell > 0.0
                   for n in self._held_since)

    def body_conflict(self, obs: Observation) -> tuple[str, ...]:
        """The nodes where meeting arms' body cuts make the waypoint problem infeasible, if it
        is feasible without any cuts under the current assignment: the nodes whose own cuts
        alone make it infeasible, or, when none does on its own, every node with cuts; () if
        it is infeasible without cuts too (something else is the conflict) or there are no
        cuts. Diagnostic solves (one, and one per node with cuts), for the report of a run
        that found no waypoints: a chain of two hand-overs named all four meeting nodes, and
        the user could not tell which hand-over to change (trial 14, F1)."""
        cuts = self._body_cuts(obs)
        if not cuts:
            return ()
        q0, p0 = self._parameters(obs)
        remaining, assignment = frozenset(self.remaining), dict(self.assignment)

        def feasible(kept: dict) -> bool:
            try:
                return self.waypoints.solve(remaining, assignment, q0, p0, cuts=kept,
                                            grasp_yaw=self._grasp_yaws()).status.usable
            except SolverError:
                return False

        if not feasible({}):
            return ()
        nodes = tuple(dict.fromkeys(n for n, _, _ in cuts))
        alone = tuple(n for n in nodes
                      if not feasible({k: c for k, c in cuts.items() if k[0] == n}))
        return alone or nodes

    def _body_cuts(self, obs: Observation) -> dict[tuple[str, str, str], list]:
        """Body cuts for the waypoint problem (:mod:`gocmpc.problem.waypoints`): for every
        open node where agents meet, the capsule models of the meeting agents at the last
        solution's waypoints (holding what the graph says they hold there), linearised."""
        wp, model = self._last_wp, self.collisions
        if wp is None or model is None:
            return {}
        out: dict[tuple[str, str, str], list] = {}
        assignment = {**wp.assignment, **self.assignment}
        meetings = []
        for v in sorted(self.remaining):
            try:
                together = node_agents(self.goc, v, assignment)
            except KeyError:  # a subtask taken from a disabled agent, not yet reassigned
                continue
            if len(together) >= 2 and all((v, a) in wp.waypoints for a in together):
                meetings.append((v, together))
        if not meetings:  # most cycles of most tasks: nothing to build
            return out
        held_now = self._held_objects(obs)
        exempt = self._exempt([], [None] * len(self.goc.agents), released=False)
        for v, together in meetings:
            bodies, positions = {}, {}
            for a in together:
                config = np.asarray(wp.waypoints[(v, a)], float)
                angles = np.array(obs.agents[a].angles, float)
                for k, axis in enumerate(DOF_ANGLES[self.goc.agent(a).dof]):
                    angles[AXES.index(axis)] = config[3 + k]
                now = dict(held_now.get(a, []))
                held = [(name, now.get(name, np.zeros(3)))
                        for name in self._held_at(v, a, assignment)]
                positions[a] = config[:3]
                bodies[a] = model.samples(a, config[None, :3], angles[None],
                                          obs.agents[a].joints, held)
            for i, a in enumerate(together):
                for b in together[i + 1:]:
                    found = model.cuts(a, b, bodies[a], bodies[b], positions[a], positions[b],
                                       exempt, self.settings.waypoints.cuts)
                    if found:
                        out[(v, a, b)] = found
        return out

    def _held_at(self, node: str, agent: str, assignment: dict[str, str]) -> list[str]:
        """The objects the graph says ``agent`` holds when ``node`` is reached."""
        names = set()
        for key, state in self.goc.keypoint_states.get(node, {}).items():
            if state.kind != "held" or state.manipulation is None:
                continue
            holder = self.goc.manipulation(state.manipulation).agent
            if holder.resolve(assignment) == agent:
                names.add(object_of(key))
        return sorted(names)

    def _related(self) -> set[tuple[str, str]]:
        """(agent, object): an object that the agent's next stage relates what it holds to
        (pouring over a cup's rim): kept only ``close_margin`` away, not exempt."""
        out: set[tuple[str, str]] = set()
        holding: dict[str, set[str]] = {}
        for k, h in self.holds.items():
            holding.setdefault(h.agent, set()).add(object_of(k))
        for agent, held in holding.items():
            nxt = self._next_node(agent)
            if nxt is None:
                continue
            for c in self.goc.node(nxt).waypoint:
                named = {object_of(k) for k in c.keypoint_keys()}
                if named & held:
                    out |= {(agent, o) for o in named - held}
        return out

    def _meeting_pairs(self) -> frozenset[tuple[int, int]]:
        """Agent pairs (i < j) whose next nodes are one node they visit together."""
        nxt = [self._next_node(a) for a in self.goc.agent_names]
        return frozenset((i, j) for i in range(len(nxt)) for j in range(i + 1, len(nxt))
                         if nxt[i] is not None and nxt[i] == nxt[j])

    def _next_node(self, agent: str, wp: WaypointResult | None = None) -> str | None:
        """The first remaining node of ``agent``'s sequence in ``wp`` (default: the last
        solution), None if it has none."""
        wp = wp if wp is not None else self._last_wp
        seq = wp.sequences.get(agent, []) if wp is not None else []
        return next((n for n in seq if n in self.remaining), None)

    def _priority(self, agent: str) -> tuple[int, int]:
        """Sort key: an agent whose next node comes earlier in the graph's order goes first
        (one with nothing left to do last), ties by the agents' order."""
        node = self._next_node(agent)
        rank = self.goc.node_index[node] if node is not None else len(self.goc.graph)
        return rank, self.goc.agent_names.index(agent)

    def _collision_rows(self, obs: Observation, x0: np.ndarray, active: np.ndarray):
        """Linearised body-separation rows at the horizon's linearisation plan (the previous
        plan shifted; the current pose on a cold start)."""
        model = self.collisions
        plan = self._linearisation_plan(x0)
        prepared, self._prepared = self._prepared, None
        if prepared is not None and not np.array_equal(prepared.plan, plan):
            prepared = None
        self._joints = {a: st.joints for a, st in obs.agents.items()}
        if self._effected and prepared is not None and prepared.rows is not None and \
                prepared.object_rows is not None:
            # A grasp or release made in this cycle goes out with this cycle's command: at
            # the observation the gripper had not closed (or opened) yet, and the rows made
            # before it, for the bodies and contacts as they were, serve this cycle. The
            # preparation after the command makes the rows of the new holds; made here, they
            # were the slowest part of the slowest cycles (2-3.5 ms of ~10).
            self._rows_pending = active.copy()
            self.clearance = Clearance(pairs=prepared.clearance.pairs,
                                       objects=prepared.object_clearance.objects)
            return SeparationRows.concatenate([prepared.rows, prepared.object_rows],
                                              self.settings.horizon.steps)
        self._rows_pending = None
        # the held objects' offsets in the tool frame from the observed poses, which the
        # keypoint estimates belong to: against the predicted poses of the honest clock
        # (``obs`` here) they lagged by the lead's travel (1-2 mm at 0.2 m/s), so the
        # rows prepared for the next cycle never matched while an arm carried something
        held = self._held_objects(self._seen if self._seen is not None else obs)
        obstacles = model.obstacles(self.keypoints, _carried(held))
        steps, meeting = self.settings.horizon.steps, self._meeting_pairs()
        if prepared is not None and prepared.bodies is not None and \
                _same_held(prepared.held, held):
            bodies = prepared.bodies
        else:
            bodies = list(model.samples_all([
                (a, plan[i, :, :3], plan[i, :, 3:6], obs.agents[a].joints, held.get(a, []))
                for i, a in enumerate(self.goc.agent_names)],
                prepared.linearised if prepared is not None else None))
            prepared = None  # its rows were made with other bodies
        exempt = self._exempt(obstacles, bodies)
        self._last_rows_inputs = (held, exempt, active.copy())
        if prepared is not None and prepared.rows is not None and \
                prepared.key == _rows_key(exempt, _carried(held), meeting, active):
            # the agent pairs and the table, made before this observation (prepare_next),
            # and the objects' rows too if no object moved and the same contacts are exempt
            close = frozenset(self._related())
            if close == prepared.close and exempt == prepared.exempt and \
                    _same_obstacles(prepared.obstacles, _capsule_key(obstacles)):
                objects, report = prepared.object_rows, prepared.object_clearance
            else:
                objects, report = model.rows(plan, bodies, obstacles, exempt, active,
                                             steps=steps, meeting=meeting, close=close,
                                             parts=frozenset({"objects"}))
            self.clearance = Clearance(pairs=prepared.clearance.pairs, objects=report.objects)
            return SeparationRows.concatenate([prepared.rows, objects], steps)
        rows, self.clearance = model.rows(plan, bodies, obstacles, exempt, active,
                                          steps=steps, meeting=meeting,
                                          close=self._related())
        return rows

    def _linearisation_plan(self, x0: np.ndarray) -> np.ndarray:
        """(M, S, 6) the horizon's linearisation plan at the steps the collision rows
        evaluate."""
        plan = self.horizon.linearisation(x0)
        return plan[:, self.collisions.settings.evaluated(plan.shape[1])]

    def prepare_next(self) -> None:
        """The preparation phase of the next cycle, run after this cycle's command is out and
        before the next observation (as in acados' real-time iteration): the arms' capsules,
        joints and Jacobians along the plan the next horizon solve linearises about (the plan
        just sent, shifted by one step), IK seeded by the last observed joints, and the
        collision rows along it. That plan needs no new observation, so the
        tracker's answer to it does not wait for this work; :meth:`step` uses it only if the
        plan it linearises about is the same (a cold start or a braking plan linearises
        about the new start instead), and the rows only if their inputs are too."""
        self._prepared = None
        if not self.collisions or not self.remaining or self.horizon.cold:
            return
        t0 = time.perf_counter()
        model = self.collisions
        agents = self.goc.agent_names
        plan = self._linearisation_plan(np.zeros((len(agents), 6)))
        linearised = model.linearise([(a, plan[i, :, :3], plan[i, :, 3:6], self._joints.get(a))
                                      for i, a in enumerate(agents)])
        prepared = _Prepared(plan, linearised)
        if self._last_rows_inputs is not None or self._rows_pending is not None:
            # The agent-pair and table rows need only the plan and the bodies: made now with
            # the objects held at the last observation, they serve the next cycle if it
            # holds the same (a held object's centre in the tool within 1 mm), exempts the
            # same contacts and has the same agents meeting and moving; the rows against
            # the objects, made where the last observation put them, serve it if no object
            # moved either. After a cycle that grasped or released, they are made for its
            # new holds and contacts (that cycle used the ones of before: _collision_rows).
            if self._rows_pending is not None:  # the rows of this cycle's grasp or release
                held, exempt, active = self._held_objects(self._seen), None, self._rows_pending
            else:
                held, exempt, active = self._last_rows_inputs
            prepared.held = held
            prepared.bodies = list(model.samples_all(
                [(a, plan[i, :, :3], plan[i, :, 3:6], None, held.get(a, []))
                 for i, a in enumerate(agents)], linearised))
            obstacles = model.obstacles(self.keypoints, _carried(held))
            if exempt is None:
                exempt = self._exempt(obstacles, prepared.bodies)
                self._last_rows_inputs, self._rows_pending = (held, exempt, active), None
            meeting = self._meeting_pairs()
            steps = self.settings.horizon.steps
            prepared.rows, prepared.clearance = model.rows(
                plan, prepared.bodies, [], exempt, active, steps=steps,
                meeting=meeting, parts=frozenset({"agents", "table"}))
            prepared.key = _rows_key(exempt, _carried(held), meeting, active)
            prepared.exempt = frozenset(exempt)
            prepared.close = frozenset(self._related())
            prepared.obstacles = _capsule_key(obstacles)
            prepared.object_rows, prepared.object_clearance = model.rows(
                plan, prepared.bodies, obstacles, exempt, active, steps=steps,
                meeting=meeting, close=prepared.close, parts=frozenset({"objects"}))
        self._prepared = prepared
        self._preparation = time.perf_counter() - t0

    def _held_objects(self, obs: Observation) -> dict[str, list[tuple[str, np.ndarray]]]:
        """Per agent, the rigid objects it holds with their centres in its tool frame."""
        out: dict[str, list[tuple[str, np.ndarray]]] = {}
        by_object: dict[str, str] = {}
        for k, h in sorted(self.holds.items()):
            if self.gripper.get(h.agent):
                by_object.setdefault(object_of(k), h.agent)
        for name, agent in by_object.items():
            pose = self.collisions.pose(name, self.keypoints)
            if pose is None:
                continue
            st = obs.agents[agent]
            local = rotation_matrix(st.angles).T @ (pose[0] - st.position)
            out.setdefault(agent, []).append((name, local))
        return out

    def _guard_pushes(self, obs: Observation, events: list[Event]) -> None:
        """Back an open gripper off an object it pushes on the way to grasping it.

        An agent whose next node grasps object o, whose open gripper touches o (palm or
        fingers within ``close_margin`` of o's capsules; o is exempt from its rows) and has
        moved o more than ``grasp.push_distance`` sideways since the touch began, along with
        itself (the object's shift and the tool's point the same way, the tool's at least
        half as far), is pushing o instead of closing on it: a finger that landed on o's
        side, or a neighbour that keeps the fingers from straddling it. Driving on slides o
        (and what o leans on) across the table. The done stages of the grasp's step that
        lead to it (its approach) are re-opened, so the plan comes back from above where o
        now is (and, for an agent that turns its tool, with a yaw chosen for o's new
        neighbours: :meth:`_grasp_yaws`). After ``grasp.push_retries`` back-offs of one grasp its
        agent stops at the approach (:meth:`_track` holds it) until something in the scene
        moves: an arm that cannot close on o stands still rather than shove it along (the
        run's stall diagnosis then names the grasp). Its subtask is under way (the approach
        is done), so it is not handed to another agent here."""
        model, wp = self.collisions, self._last_wp
        if model is None or wp is None:
            self._push_ref.clear()
            return
        def centres() -> dict[str, tuple | None]:
            # only a stop (made or to lift) needs every object's pose; a carried object's is
            # otherwise not wanted, and it moves, so it would be refitted every cycle
            return {n: model.pose(n, self.keypoints) for n in model.objects}

        if self._push_stopped:
            self._resume_push_stops(centres())
        assignment = {**wp.assignment, **self.assignment}
        held = {object_of(k) for k in self.holds}  # a hand-over's object moves with its giver
        live: set[tuple[str, str, str]] = set()
        for agent, seq in sorted(wp.sequences.items()):
            nxt = next((n for n in seq if n in self.remaining), None)
            if nxt is None or agent in self.disabled or self.gripper.get(agent):
                continue
            try:
                grasps = [e for e in self.goc.node(nxt).grasps
                          if e.agent.resolve(assignment) == agent]
            except KeyError:  # a subtask taken from a disabled agent, not yet reassigned
                continue
            st = obs.agents[agent]
            tool = np.asarray(st.position, float)
            for name in sorted({object_of(k) for e in grasps for k in e.keypoints} - held):
                caps = model.capsules_of(name, self.keypoints)
                if caps is None:
                    continue
                key = (agent, nxt, name)
                live.add(key)
                centre = model.pose(name, self.keypoints)[0]
                touching = model.gripper_clearance(agent, tool, np.asarray(st.angles, float),
                                                   caps)[0] < model.settings.close_margin
                ref = self._push_ref.get(key)
                if not touching or ref is None:
                    self._push_ref[key] = (centre.copy(), tool.copy())
                    continue
                moved, went = (centre - ref[0])[:2], (tool - ref[1])[:2]
                if np.linalg.norm(moved) <= self.settings.grasp.push_distance or \
                        float(moved @ went) < 0.5 * float(moved @ moved):
                    continue
                self._push_ref.pop(key)
                if agent in self._push_stopped:
                    continue
                step = self.goc.node(nxt).step
                back = [p for p in self.goc.graph.predecessors(nxt)
                        if p not in self.remaining and self.goc.node(p).step == step
                        and agent in node_agents(self.goc, p, assignment)]
                if not back:
                    continue
                self._pushes[nxt] = self._pushes.get(nxt, 0) + 1
                what = f"{100 * np.linalg.norm(moved):.1f} cm, backing off"
                if self._pushes[nxt] >= self.settings.grasp.push_retries:
                    what += "; stopping at the approach"
                    self._push_stopped[agent] = (nxt, {n: c[0].copy() for n, c
                                                       in centres().items() if c is not None})
                events.append(Event(obs.time, EventKind.PUSH, nxt, agent, f"{name}: {what}"))
                for p in sorted(back, key=self.goc.node_index.get):
                    self.remaining.add(p)
                    events.append(Event(obs.time, EventKind.REOPEN, p, agent,
                                        f"pushing {name} before {nxt}"))
                self._changed = True
        for key in [k for k in self._push_ref if k not in live]:
            del self._push_ref[key]

    def _resume_push_stops(self, centres: dict[str, tuple | None]) -> None:
        """Let an agent stopped at an approach by the push guard go again once something in
        the scene moved (an object's centre in ``centres``, name -> pose, by more than
        ``push_distance``, or out of sight) or its plan turned elsewhere; its grasp's
        back-off count starts again."""
        for agent, (node, then) in list(self._push_stopped.items()):
            moved = any(centres.get(n) is None or
                        np.linalg.norm(centres[n][0] - c) > self.settings.grasp.push_distance
                        for n, c in then.items())
            if moved or self._next_node(agent) not in (node, *self.goc.graph.predecessors(node)):
                del self._push_stopped[agent]
                self._pushes.pop(node, None)

    def _grasp_yaws(self) -> dict[str, float]:
        """Grasp node -> yaw (rad) for the open grasps whose agent turns its tool
        (``dof: xyz_yaw``/``pose``; the waypoint problem pins it, 0 by default): where the
        open fingers at the grasp's current yaw would come down within ``grasp.clearance``
        of another object (a block knocked flush against another one along the fingers'
        axis), the candidate of ``grasp.yaws`` with the most clearance, if it has more.
        Sticky: a turned grasp stays turned while its yaw keeps that clearance, so the
        tool does not swing back and forth on the way down. The TCP is taken where the last
        solution put the grasp (else at the grasped keypoints)."""
        model = self.collisions
        if model is None or not any("yaw" in a.angles for a in self.goc.agents):
            return {}
        last = self._last_wp.waypoints if self._last_wp is not None else {}
        carried = {object_of(k) for k in self.holds}
        out: dict[str, float] = {}
        obstacles = None
        for v in self.goc.nodes:
            grasps = self.goc.node(v).grasps
            if v not in self.remaining or not grasps:
                continue
            agents = [a for (n, a) in last if n == v] or \
                [a.name for a in self.goc.agents if "yaw" in a.angles]
            agent = agents[0]
            if "yaw" not in self.goc.agent(agent).angles:
                continue
            keys = [k for e in grasps for k in e.keypoints if k in self.keypoints]
            if (v, agent) in last:
                tcp = np.asarray(last[(v, agent)][:3], float)
            elif keys:
                tcp = np.mean([self.keypoints[k] for k in keys], axis=0)
            else:
                continue
            if obstacles is None:
                obstacles = model.obstacles(self.keypoints, carried)
            targets = {object_of(k) for e in grasps for k in e.keypoints}
            others = [ob for ob in obstacles if ob.name not in targets]
            current = self._grasp_yaw.get(v, 0.0)
            down = np.zeros((1, 3))
            down[0, 2] = current  # pointing down, turned about the vertical
            here = float(model.gripper_clearance(agent, tcp, down, others)[0])
            if here < self.settings.grasp.clearance:  # the rare case: every candidate
                yaws = np.array([y for y in self.settings.grasp.yaws if y != current])
                angles = np.zeros((len(yaws), 3))
                angles[:, 2] = yaws
                clear = model.gripper_clearance(agent, tcp, angles, others)
                if clear.max() > here:
                    current = float(yaws[int(np.argmax(clear))])  # first of equals: 0, pi/2
            if current != 0.0:
                out[v] = current
        self._grasp_yaw = out
        return out

    def _exempt(self, obstacles, bodies: list[BodySamples | None],
                released: bool = True) -> set[tuple[str, str]]:
        """(agent, object) contacts that are the task: the object of the agent's next grasp,
        the objects its next release puts the held one on (those its release node's
        constraints name), and an object it has just let go of until it is clear of it."""
        out: set[tuple[str, str]] = set()
        seqs = self._last_wp.sequences if self._last_wp is not None else {}
        # a subtask taken from a disabled agent is unassigned until the next solve
        wp_assignment = self._last_wp.assignment if self._last_wp is not None else {}
        for agent, seq in seqs.items():
            for n in seq:
                info = self.goc.node(n)
                mine = [e for e in info.effects
                        if e.agent.resolve({**wp_assignment, **self.assignment}) == agent]
                for e in mine:
                    if e.kind == EventKind.GRASP:
                        out |= {(agent, object_of(k)) for k in e.keypoints}
                    else:
                        for c in info.waypoint:
                            out |= {(agent, object_of(k)) for k in c.keypoint_keys()}
                if mine:
                    break
        by_name: dict[str, list] = {}
        for ob in obstacles:
            by_name.setdefault(ob.name, []).append(ob)
        for agent, names in self._released.items() if released else ():
            body = bodies[self.goc.agent_names.index(agent)]
            for name in sorted(names):
                ob = by_name.get(name)
                if ob is None or self.collisions.gripper_clear_of(body, ob):
                    names.discard(name)
                else:
                    out.add((agent, name))
        return out

    def _hold_still(self, obs: Observation) -> dict[str, AgentCommand]:
        H, dt = self.settings.horizon.steps, self.settings.dt
        out = {}
        for a in self.goc.agent_names:
            st = obs.agents[a]
            out[a] = AgentCommand(np.tile(st.position, (H, 1)), np.zeros((H, 3)),
                                  np.tile(st.angles, (H, 1)), dt,
                                  "close" if self.gripper[a] else "open")
        return out

    def _paths(self, wp: WaypointResult | None, timing) -> PlannedPaths:
        """The cycle's waypoints (remaining nodes only) and sampled splines, xyz only."""
        return PlannedPaths(self.goc.agent_names, frozenset(self.remaining), wp, timing,
                            self.settings.spline_samples)
