"""Every tuning value of the controller, as one typed tree of frozen dataclasses.

:class:`ControllerSettings` is what a compiled task (:class:`~gocmpc.ir.goc.Goc`) carries as
``settings``; :func:`compile_settings` builds it from the spec's pydantic
:class:`~gocmpc.spec.ast.Settings` (what a user may write in ``settings:``). Values the spec
exposes keep their spec defaults (a test checks ``compile_settings(Settings())`` equals
``ControllerSettings()``); the rest have their defaults here and nowhere else. Each section is
what one part of the controller reads:

- ``waypoints``: the waypoint NLP and IPOPT (:mod:`gocmpc.problem.waypoints`,
  :mod:`gocmpc.solvers.waypoints`)
- ``assignment``: the assignment search and incumbent switching
  (:mod:`gocmpc.mpc.assignment`)
- ``timing``: the spline timing SQP (:mod:`gocmpc.problem.timing`,
  :mod:`gocmpc.solvers.timing`)
- ``horizon``: the short-horizon QP (:mod:`gocmpc.problem.horizon`,
  :mod:`gocmpc.solvers.horizon`)
- ``collision``: separation and whole-body collision rows (:mod:`gocmpc.problem.collision`)
- ``estimation``: the keypoint estimator (:mod:`gocmpc.mpc.estimation`)
- ``grasp``: grasp yaws and the push guard (:class:`gocmpc.mpc.controller.Controller`)
- ``yielding``: give-way between deadlocked agents (the controller)
- ``feasibility``: the diagnosis of what cannot hold (:mod:`gocmpc.problem.feasibility`)
- ``run``: an episode's limits and judgement (:mod:`gocmpc.mpc.runner`)
- ``scene``: facts of the work cell (table height)
- ``agents``: limits of an agent whose spec gives none (the compiler fills :class:`AgentInfo`)

The top level holds what the cycle itself uses (period, progression, tolerances). Per-agent
limits live in the IR's :class:`~gocmpc.ir.scene.AgentInfo`, filled from ``agents``.
Units are SI (m, s, rad); the reasons for a value stay beside the code that uses it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from gocmpc.errors import SolverError

if TYPE_CHECKING:
    from gocmpc.spec.ast import Settings

__all__ = ["AgentDefaults", "AssignmentSettings", "CollisionSettings", "ControllerSettings",
           "EstimatorSettings", "FeasibilitySettings", "GraspSettings", "HorizonSettings", "RunSettings",
           "SceneSettings", "TimingSettings", "WaypointSettings", "YieldSettings",
           "compile_settings"]

#: the timing problem's acceleration weight is kept above this (a spec may give 0) so that
#: its reduced Hessian stays positive definite
MIN_ACCEL_WEIGHT = 1e-6


@dataclass(frozen=True)
class WaypointSettings:
    """The waypoint NLP."""

    #: pull of a tolerance band's middle, |aim|^2 / half-width times this, m of path (spec
    #: ``weights.centre``)
    centre: float = 4.0
    #: m of path per rad of rotation in the surrogate cost
    angle_weight: float = 0.1
    #: body cuts per pair of agents meeting at a node
    cuts: int = 2
    #: rad: the initial guess of every controlled angle (off zero, where a smooth norm is flat)
    angle_guess: float = 0.05
    #: rad: the same guess after 1, 2, ... failed solves in a row of one problem (in turn): a
    #: pour's joint problem stopped at the same local infeasibility from 0.05 every cycle,
    #: and solved from 0.2 (session 11)
    restart_angle_guesses: tuple[float, ...] = (0.2, -0.2, 0.4, -0.4)
    #: constraint violation (m or rad) a result may have and count as solved
    feasibility_tol: float = 1e-3
    #: built NLPs kept (least recently used dropped first)
    max_problems: int = 256
    #: IPOPT iterations of a warm solve, at most, and of a cold one, at least
    max_iter: int = 150
    cold_max_iter: int = 300
    #: IPOPT's convergence tolerance, and the looser one it accepts after
    #: ``acceptable_iter`` iterations in a row
    tol: float = 1e-6
    acceptable_tol: float = 1e-4
    acceptable_iter: int = 5
    #: IPOPT's warm start: how far the initial point (and multipliers) are pushed off the
    #: bounds, and the initial barrier parameter
    warm_bound_push: float = 1e-6
    warm_mu_init: float = 1e-3


@dataclass(frozen=True)
class AssignmentSettings:
    """The assignment search (bounds of candidate assignments) and incumbent switching."""

    #: assignments solved per cycle (spec ``candidates``)
    candidates: int = 3
    #: relative improvement a new assignment needs before it replaces the incumbent (spec)
    hysteresis: float = 0.1
    #: times the longest agent path is added to the total path length (spec
    #: ``weights.makespan``)
    makespan: float = 1.0
    #: cycles between challenger solves when nothing else changed
    reassess_every: int = 10
    #: new (unbuilt) assignment NLPs tried per cycle
    cold_challengers: int = 1
    #: assignments ranked before the one-object-in-hand filter
    hand_search: int = 16
    #: assignments up to this many are enumerated; beyond, a greedy start and local search
    enumeration_limit: int = 512
    #: m of surrogate path for an anchor out of reach
    unreachable_penalty: float = 10.0
    #: m: an anchor closer than this to the edge of an arm's reach counts as out of it
    reach_margin: float = 0.03
    #: bound evaluations per local search, at most
    local_search_evaluations: int = 3000


@dataclass(frozen=True)
class TimingSettings:
    """Weights and bounds of the timing problem.

    ``iterations`` is the maximum number of SQP rounds per pass; a pass stops early once the
    deltas move less than ``tolerance`` s or the model predicts no decrease, so a warm solve
    usually takes one or two rounds while a cold one needs about five to converge (hence 8,
    not 3). ``limit_passes`` bounds how often violated speed or acceleration limits trigger a
    re-solve with longer segments; a limit counts as met within ``limit_tolerance``
    (relative). QPs with more than ``sparse_above`` deltas use proxsuite's sparse backend.
    """

    #: cost per s of total time, 1/s (spec ``weights.time``)
    time_weight: float = 1.0
    #: cost of the integrated |accel|^2 (spec ``weights.acceleration``)
    accel_weight: float = 0.01
    #: s, shortest and longest segment
    min_delta: float = 0.01
    max_delta: float = 100.0
    #: SQP rounds per pass, at most
    iterations: int = 8
    #: s: a pass stops once the deltas move less than this
    tolerance: float = 1e-5
    #: re-solves with longer segments for violated limits, at most
    limit_passes: int = 4
    #: relative: a speed or acceleration limit counts as met within this
    limit_tolerance: float = 1e-3
    #: proxsuite outer iterations per QP, at most
    qp_max_iter: int = 2000
    #: s: proxsuite's absolute stopping tolerance
    qp_eps_abs: float = 1e-9
    #: s: a QP answer is accepted when no bound is off by more than this
    qp_accept_tol: float = 1e-7
    #: QPs with more deltas than this use proxsuite's sparse backend
    sparse_above: int = 80
    #: proxsuite workspaces kept, at most
    qp_workspaces: int = 256
    #: per-cycle decay of the learnt stretch factors (well inside limit_tolerance's reach)
    stretch_decay: float = 0.999

    def __post_init__(self) -> None:
        if not (0.0 < self.min_delta < self.max_delta) or not math.isfinite(self.max_delta):
            raise SolverError(
                f"need 0 < min_delta < max_delta < inf, got {self.min_delta}, {self.max_delta}"
            )
        if self.time_weight < 0.0 or self.accel_weight < 0.0:
            raise SolverError("time_weight and accel_weight must be >= 0")
        if self.time_weight == 0.0 and self.accel_weight == 0.0:
            raise SolverError("time_weight and accel_weight cannot both be 0")
        if self.iterations < 1 or self.limit_passes < 0 or self.qp_max_iter < 1:
            raise SolverError("iterations and qp_max_iter must be >= 1, limit_passes >= 0")


@dataclass(frozen=True)
class HorizonSettings:
    """The short-horizon QP (the reasons for the values: :class:`HorizonProblem`)."""

    #: steps of the horizon (spec ``horizon``); each lasts the control period ``dt``
    steps: int = 10
    #: cost of |x - ref|^2, 1/m^2 (spec ``weights.tracking``)
    tracking: float = 1.0
    #: cost of |accel|^2, s^4/m^2 (spec ``weights.smoothness``)
    smoothness: float = 1e-6
    #: 1/m^2: the price of the relaxed QP's slacks
    slack_weight: float = 1e4
    #: proxsuite outer iterations of the hard and the relaxed QP, at most
    max_iter: int = 200
    relaxed_max_iter: int = 1000
    #: proxsuite inner iterations per outer one, at most
    max_iter_in: int = 30
    #: m: proxsuite's absolute stopping tolerance
    eps_abs: float = 1e-7
    #: proxsuite's primal infeasibility test of the hard and the relaxed QP
    eps_primal_inf: float = 1e-8
    relaxed_eps_primal_inf: float = 1e-12
    #: solve per column and per coupled block (False: the whole QP as one block)
    decompose: bool = True
    #: m: pair rows within this of their bound join the QP
    pair_margin: float = 0.0
    #: blocks with more variables than this use proxsuite's sparse back end, the others
    #: ``dense_solver``. With DAQP, dense up to 120 (four arms): on the QPs recorded in a
    #: 20-block, 6-arm stacking episode and replayed (an ad-hoc measurement, helpers
    #: stopped), DAQP dense took 1.9 ms per three-arm 90-variable block against 7.4 ms
    #: with proxsuite sparse, and 4.0 against 10.2 ms at 120 variables, answers within
    #: 1.4e-5 m. (With proxsuite dense, sparse won from three arms up: 17.4 against 8.0 ms.)
    dense_max: int = 120
    #: the same threshold for the relaxed QPs with slack variables (the block's variables
    #: and its slacks; DAQP's blocks have soft bounds instead, ``soft_relaxed``): their
    #: slacks are diagonal, which the sparse back end exploits; on the 13 relaxed 250-variable
    #: QPs of kinematic swap_blocks seed 0 (ad hoc, under load) proxsuite sparse took 3.6 ms
    #: and DAQP dense 14.2
    relaxed_dense_max: int = 60
    #: a closed-form (unconstrained) block is accepted when no row is off by more than this
    free_tol: float = 1e-9
    #: m: a left-out pair row counts as violated (and is added to the QP) beyond this
    pair_tol: float = 1e-6
    #: a QP answer is accepted when no row or bound is off by more than this (rows are
    #: scaled to position differences)
    accept_tol: float = 1e-6
    #: proxsuite workspaces kept, at most
    max_workspaces: int = 256
    #: share of a start's separation-row violation that each horizon step must give back
    recovery: float = 0.1
    #: proxsuite's factorisation of the dense blocks: "primal_dual", "automatic" or
    #: "primal" (:meth:`HorizonProblem._qp_settings` says why primal-dual)
    dense_backend: str = "primal_dual"
    #: the solver of the dense blocks: "daqp" (an active-set solver, warm-started from the
    #: same guess) or "proxsuite". On the dense QPs of kinematic block stacking, seed 3
    #: (234 QPs recorded and replayed in order, helpers stopped), DAQP took 0.06 ms per
    #: 10-variable column QP against proxsuite's 0.20, and 0.33 ms per two-arm 60-variable
    #: block against 2.26 (slowest 0.73 against 14.8), answers within 8e-6 m: proxsuite
    #: stops at eps_abs, DAQP's active set is exact (``python benchmarks/bench_qp.py
    #: --solvers block_stacking --solvers pick_and_pour --seed 3``). Blocks above
    #: ``dense_max`` go to proxsuite's sparse back end either way.
    dense_solver: str = "daqp"
    #: a DAQP block starts from the active set of its last accepted solve (same block, same
    #: sizes) instead of the constraints the shifted plan meets. Off: a block's key names
    #: its pair rows, which change from cycle to cycle, so on the hard QPs recorded in
    #: 11-block four-arm stacking (seed 0, kinematic) only 14 of the 148 three-arm solves
    #: found a previous active set, 62 against 65 iterations over all, while the bookkeeping cost the 10- and 30-variable columns 20 us a solve (90
    #: against 67); started from the last cycle's states of its speed, acceleration, reach
    #: rows and box (kept by agents and axes, shifted by one step or not) a block took as
    #: many iterations as from the plan (docs/benchmarks.md, session 15)
    warm_active_set: bool = False
    #: with DAQP, a dense block's relaxed QP is its hard QP with the relaxed bounds soft
    #: (priced by ``slack_weight`` as the slacks are) instead of a QP with a slack variable
    #: per bound, which is three times the block's size and went to proxsuite sparse above
    #: ``relaxed_dense_max``: on the relaxed QPs of six-arm stacking (seed 0, kinematic)
    #: 3.5 and 6.4 ms per 90- and 120-variable block instead of 8.9 and 18.7, plans within
    #: 1e-6 m (docs/benchmarks.md, session 15)
    soft_relaxed: bool = True
    #: s: with plans from planners beside the tracker (an honest or real clock), the gap
    #: between the state and where the followed plan is now is closed over this time
    #: constant instead of in the first step (0: in the first step)
    catch_up: float = 0.1

    def __post_init__(self) -> None:
        if self.steps < 1:
            raise SolverError(f"horizon needs steps >= 1, got {self.steps}")
        if not self.pair_margin >= 0.0 or self.dense_max < 0 or self.relaxed_dense_max < 0:
            raise SolverError("horizon needs pair_margin >= 0, dense_max >= 0 and "
                              "relaxed_dense_max >= 0")
        if not self.catch_up >= 0.0:
            raise SolverError(f"horizon needs catch_up >= 0 s, got {self.catch_up}")
        if self.dense_solver not in ("daqp", "proxsuite"):
            raise SolverError(f"horizon dense_solver must be 'daqp' or 'proxsuite', "
                              f"got {self.dense_solver!r}")


@dataclass(frozen=True)
class CollisionSettings:
    """``margin`` (m): the clearance rows demand; ``close_margin`` (m): the clearance where
    bodies must come close, though never into each other: two agents on their way to a node
    they do together (a pour, a hand-over), a gripper's palm and fingers and the objects
    it does not handle (grasping one block of a row), a held object and what the next stage
    relates it to (a cup poured into); ``band`` (m): how much farther than the
    margin a pair may be and still enter the QP; ``stride``: the
    bodies are evaluated at every ``stride``-th horizon step (0, 3, 6, 9 of 10 at 3) and each
    step's rows use the nearest evaluated one, so no step is more than ``stride // 2`` steps
    from its linearisation point (at most ``dt * max_speed`` at 3, well inside the band) and
    the first, executed step is exact; 3 does 4 of the 10 steps' IK and distance work where
    every second step did 5, with the same largest offset; ``max_rows``:
    the most capsule pairs one agent pair, or one agent and the scene, puts into the QP (the
    closest; a cup's cage alone has 26 capsules, and every pair near it made the QP 700
    rows deep)."""

    #: whole-body avoidance on (False: end-effector separation only; spec
    #: ``collision_avoidance``)
    avoidance: bool = True
    #: m: end-effector separation of every pair of agents (spec ``min_agent_distance``)
    min_agent_distance: float = 0.12
    #: m: clearance between bodies of different agents, and agents and other objects (spec
    #: ``collision_margin``)
    margin: float = 0.03
    #: m: clearance where bodies must come close (spec ``close_margin``)
    close_margin: float = 0.005
    #: m: how much farther than the margin a pair may be and still enter the QP
    band: float = 0.08
    #: horizon steps between two evaluations of the bodies
    stride: int = 3
    #: capsule pairs per agent pair (or agent and scene) in the QP, at most
    max_rows: int = 12

    def evaluated(self, steps: int) -> np.ndarray:
        """The horizon steps (S,) the bodies are evaluated at, of ``steps``."""
        return np.arange(0, steps, self.stride)


@dataclass(frozen=True)
class EstimatorSettings:
    """``gate`` (m): an observation farther than this from the prediction is an outlier;
    ``confirm``: consecutive agreeing outliers that are a real jump (and, in the controller,
    consecutive cycles a held keypoint must look out of the hand before its grasp re-opens);
    ``held_gain`` in (0, 1]: how far one observation moves a held estimate; ``free_gain`` in
    (0, 1]: the smallest weight of an observation of a free keypoint at rest (1: taken as
    seen); ``move_gain``: smoothing of the innovation that tells a moving keypoint;
    ``move_sigmas`` and ``move_floor`` (m): how large that smoothed innovation must be to be
    a move rather than noise; ``noise_gain``: how fast the noise level is learnt."""

    #: m: an observation farther than this from the prediction is an outlier
    gate: float = 0.05
    #: consecutive agreeing outliers that are a real jump
    confirm: int = 3
    #: (0, 1]: how far one observation moves a held estimate
    held_gain: float = 0.2
    #: (0, 1]: smallest weight of an observation of a free keypoint at rest
    free_gain: float = 0.1
    #: (0, 1]: smoothing of the innovation that tells a moving keypoint
    move_gain: float = 0.3
    #: smoothed innovation, in noise standard deviations, that is a move
    move_sigmas: float = 4.0
    #: m: smoothed innovation that is a move whatever the noise
    move_floor: float = 0.001
    #: (0, 1]: how fast the noise level is learnt
    noise_gain: float = 0.05

    def __post_init__(self) -> None:
        if not (self.gate > 0 and np.isfinite(self.gate)):
            raise ValueError(f"gate must be a positive distance, got {self.gate}")
        if self.confirm < 1:
            raise ValueError(f"confirm must be >= 1, got {self.confirm}")
        if not (self.move_sigmas > 0 and self.move_floor >= 0):
            raise ValueError("move_sigmas must be positive and move_floor not negative")
        for name in ("held_gain", "free_gain", "move_gain", "noise_gain"):
            g = getattr(self, name)
            if not 0.0 < g <= 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {g}")


@dataclass(frozen=True)
class GraspSettings:
    """Where a grasp turns and when a gripper backs off an object it pushes."""

    #: m: how far a held keypoint may drift from its grasp offset (spec ``hold_tolerance``)
    hold_tolerance: float = 0.03
    #: rad: yaws a grasp may turn to when the fingers at yaw 0 would land in or next to a
    #: neighbouring object (a parallel gripper: yaw and yaw + pi are the same grasp)
    yaws: tuple[float, ...] = (0.0, math.pi / 2, -math.pi / 4, math.pi / 4)
    #: m: a grasp keeps its yaw while its fingers clear every other object by this much
    clearance: float = 0.01
    #: m, horizontally: a grasp target moved this far by the open gripper touching it is pushed
    push_distance: float = 0.01
    #: times one grasp backs off a push before its agent stops at the approach
    push_retries: int = 2
    #: m/s: a node with a grasp or release completes only once each agent of its effects is
    #: slower than this (its spline ends at rest there): completed on tolerance alone, cups
    #: were grasped 1.4 cm off their centre at 0.17 m/s, the arm carrying on downwards with
    #: the cup in hand, and released while still descending
    effect_speed: float = 0.05


@dataclass(frozen=True)
class YieldSettings:
    """When one of two agents whose bodies block each other gives way."""

    #: cycles two agents stand blocked by each other before one gives way
    after: int = 6
    #: s at most that one agent gives way before the pair is weighed again
    duration: float = 4.0
    #: give-ways for one agent's node before that agent is taken off its subtask
    tries: int = 2
    #: m beyond the collision margin within which a pair counts as touching
    near: float = 0.01
    #: m/s: an agent slower than this stands
    still_speed: float = 0.03
    #: m: an agent that comes no nearer than this to its next node's waypoint than it has
    #: been (while touching another) is held as well as one that stands: on the honest
    #: clock two arms pressed together rock or slide along each other at 2-20 cm/s without
    #: getting anywhere (stacking_8x4 seed 0 for 74 s, until the time limit)
    progress: float = 0.005
    #: m: an agent whose reference ends farther than this from it still wants to move
    pending: float = 0.03
    #: m: two agents that touch and stand count as blocked while each one's reference ends
    #: farther than this from it: below the node tolerance (``epsilon``, 2 cm), since an
    #: agent held short of its node by less than ``pending`` cannot complete it either
    #: (stacking_5x4 seed 4: two arms held 2.1 and 4.6 cm short of their puts stood 10 s
    #: without a give-way until the stall diagnosis)
    short: float = 0.015
    #: plans without a feasible assignment, made after an agent was taken off a subtask,
    #: before it is put back on it (the others may be unable to do it)
    bar_plans: int = 2


@dataclass(frozen=True)
class FeasibilitySettings:
    """The diagnosis of constraints that cannot hold (:mod:`gocmpc.problem.feasibility`)."""

    #: constraint units: a residual above this after the solve cannot hold
    tolerance: float = 1e-3
    #: agent choices tried for one node, at most
    max_choices: int = 6
    #: IPOPT's iterations, at most, its tolerance and its constraint-violation tolerance
    max_iter: int = 300
    tol: float = 1e-8
    constr_viol_tol: float = 1e-6
    #: cost weights that pick one solution among many: 1/m^2 on the distance from the
    #: agents' start, 1/rad^2 on the angles, and the cost's share in the least-squares retry
    start_weight: float = 1e-2
    angle_weight: float = 1e-3
    ls_cost_weight: float = 1e-6


@dataclass(frozen=True)
class RunSettings:
    """An episode: when it ends and how it is judged (:func:`gocmpc.mpc.runner.run_episode`)."""

    #: simulated s before giving up (spec ``time_limit``)
    time_limit: float = 120.0
    #: consecutive cycles without a feasible waypoint solution that end a run (spec)
    max_infeasible_cycles: int = 20
    #: m: deepest unplanned contact a successful run may have (spec ``max_penetration``)
    max_penetration: float = 0.005
    #: s more a simulator may settle at the end while objects still move, in steps of
    #: ``settle_step`` s
    settle_more: float = 2.0
    settle_step: float = 0.25
    #: m/s: a command whose last target velocity is below this meant to stop there
    at_rest: float = 1e-3
    #: a run in which no node completes and no agent gets ``still`` m from where it last
    #: counted as moving for this many times ``max_infeasible_cycles`` cycles (cycles spent
    #: waiting for a plan or holding a node for its dwell not counted) has stalled ...
    stall_factor: int = 2
    still: float = 1e-3
    #: ... if, with planners beside the tracker, this many new plans came within them
    stall_plans: int = 3


@dataclass(frozen=True)
class SceneSettings:
    """Facts of the work cell the controller plans in."""

    #: m: height of the table top (world z); no agent goes below it
    table_height: float = 0.0


@dataclass(frozen=True)
class AgentDefaults:
    """Limits and start of an agent whose spec gives none (kept per agent in AgentInfo)."""

    #: rad/s, rad/s^2: end-effector rotation limits, each controlled angle
    max_angular_speed: float = 2.0
    max_angular_accel: float = 8.0
    #: m above the base: the start position of an agent that declares none
    start_height: float = 0.35


@dataclass(frozen=True)
class ControllerSettings:
    """The whole tree (module docstring); the defaults suit table-top manipulation."""

    #: "goc" (GoC-MPC) or "sequence" (the baseline; spec ``planner``)
    planner: str = "goc"
    #: s: control period and horizon step (spec ``dt``)
    dt: float = 0.05
    #: s: progression cutoff, an agent less than this from its node is ready (spec ``tau``)
    tau: float = 0.4
    #: constraint tolerance, in the constraint's units (spec ``epsilon``)
    epsilon: float = 0.02
    #: m or rad: a one-sided bound (<=, >=) must hold within this, or ``epsilon`` if smaller,
    #: for its node to complete and its path to count as kept
    track_slack: float = 0.005
    #: s a path relation may stay broken beyond its tolerance before it is a violation (spec)
    path_grace: float = 0.5
    #: rad/s: a node at an end of an edge with a path relation that an agent's rotation moves
    #: (a held cup's tilt) completes once that agent turns slower than this in every angle it
    #: controls; its spline stops turning there (the timing problem's rest knots). Over a
    #: ~1 s segment a start rate w swings a rest-ended cubic ~0.15 w rad past its end
    turn_rate: float = 0.2
    #: times a broken path relation may re-open its source node (spec ``max_reopens``)
    max_reopens: int = 3
    #: recent cycles whose median latency a command plans ahead for
    latency_window: int = 20
    #: rad: a measured angle this far from the last one is re-read as its continuous branch
    angle_jump: float = 0.5
    #: points per agent spline in a cycle's planned paths (for logs and viewers)
    spline_samples: int = 20
    waypoints: WaypointSettings = field(default_factory=WaypointSettings)
    assignment: AssignmentSettings = field(default_factory=AssignmentSettings)
    timing: TimingSettings = field(default_factory=TimingSettings)
    horizon: HorizonSettings = field(default_factory=HorizonSettings)
    collision: CollisionSettings = field(default_factory=CollisionSettings)
    estimation: EstimatorSettings = field(default_factory=EstimatorSettings)
    grasp: GraspSettings = field(default_factory=GraspSettings)
    yielding: YieldSettings = field(default_factory=YieldSettings)
    feasibility: FeasibilitySettings = field(default_factory=FeasibilitySettings)
    run: RunSettings = field(default_factory=RunSettings)
    scene: SceneSettings = field(default_factory=SceneSettings)
    agents: AgentDefaults = field(default_factory=AgentDefaults)


def compile_settings(spec: Settings) -> ControllerSettings:
    """The tree for a spec's ``settings:`` (every value the spec does not expose at its
    default)."""
    w = spec.weights
    return ControllerSettings(
        planner=spec.planner, dt=spec.dt, tau=spec.tau, epsilon=spec.epsilon,
        path_grace=spec.path_grace, max_reopens=spec.max_reopens,
        waypoints=WaypointSettings(centre=w.centre),
        assignment=AssignmentSettings(candidates=spec.candidates,
                                      hysteresis=spec.hysteresis, makespan=w.makespan),
        timing=TimingSettings(time_weight=w.time,
                              accel_weight=max(w.acceleration, MIN_ACCEL_WEIGHT)),
        horizon=HorizonSettings(steps=spec.horizon, tracking=w.tracking,
                                smoothness=w.smoothness),
        collision=CollisionSettings(avoidance=spec.collision_avoidance,
                                    min_agent_distance=spec.min_agent_distance,
                                    margin=spec.collision_margin,
                                    close_margin=spec.close_margin),
        grasp=GraspSettings(hold_tolerance=spec.hold_tolerance),
        run=RunSettings(time_limit=spec.time_limit,
                        max_infeasible_cycles=spec.max_infeasible_cycles,
                        max_penetration=spec.max_penetration),
    )
