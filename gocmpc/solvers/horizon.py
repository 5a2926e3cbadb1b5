"""Short receding-horizon QP: track the agents' reference splines over H steps of dt.

Decision variables are the positions ``x_{i,k}`` of every agent i at times ``k dt``,
k = 1..H (``x_{i,0} = x0_i`` is given), stacked as ``z[(i H + k - 1) d + a]``; a is the axis
(the first three are Cartesian position in m, any others controlled angles in rad).
Finite differences give velocities ``v_k = (x_k - x_{k-1}) / dt`` (``v_0 = v0``) and
accelerations ``a_k = (v_k - v_{k-1}) / dt``. The QP is

    min  sum_{i,k} tracking |x_{i,k} - ref_{i,k}|^2 + smoothness |a_{i,k}|^2
    s.t. lower_i <= x_{i,k}[:3] <= upper_i                      (workspace box)
         |v_{i,k}[a]| <= max_speed_i / sqrt(3),  a < 3           (per-axis speed box)
         |a_{i,k}[a]| <= max_accel_i / sqrt(3),  a < 3           (per-axis accel box)
         n_{i,k} . (x_{i,k}[:3] - c_i) <= r_i                    (reach, linearised)
         n_{ij,k} . (x_{i,k}[:3] - x_{j,k}[:3]) >= min_distance   (pairs, linearised)
         g_{r,k} . x_{i,k}[:3] + h_{r,k} . x_{j,k}[:3] >= l_{r,k}  (separation rows)

Speed and acceleration: boxes of ``limit / sqrt(3)`` per position axis, which guarantees the
Euclidean norm stays within the limit (conservative by up to sqrt(3) along a diagonal).
Angle axes get per-axis boxes from ``max_angular_speed`` / ``max_angular_accel`` when given
and are otherwise only smoothed. The speed box at step k is widened to the speed a
maximal-deceleration brake from v0 would still have, so a start that is faster than the
limit never makes the QP infeasible.

Linearisations: the reach half-space uses the direction from the centre to the reference
(the ball's supporting plane there). The pair normal ``n_ij`` is taken from the previous
plan shifted by one step (the current positions on a cold start), not from the reference:
crossing references flip their normal at the crossing, which would demand that the agents
swap sides within one step; the plan's geometry is always consistent with the state, and
``n . (x_i - x_j) >= d`` implies ``|x_i - x_j| >= d`` (the pair constraint is conservative).

Separation rows (:class:`SeparationRows`) are linearised signed-distance constraints that a
caller builds (whole-arm collision avoidance, :mod:`gocmpc.problem.collision`): row r couples
agent i with agent j (two agents, like a pair) or with nothing (``j = -1``: a static obstacle,
like a pinned agent). Internally the end-effector pairs are rows of the same kind (g = n,
h = -n, l = min_distance), so the decomposition below treats both alike.

Decomposition (``decompose=True``, the default). The cost is a sum over *columns* (one agent,
one axis, all H steps) with the same H x H Hessian ``Q`` for every column, and every
constraint except reach (the three position axes of one agent) and pairs (two agents) acts on
one column. So the QP splits exactly into blocks: each agent's angle axes, and the position
axes of each group of agents joined by pair rows. Solving it:

1. the unconstrained optimum of every column is one product with the precomputed ``Q^-1``;
   a block whose unconstrained optimum satisfies all its rows *is* its constrained optimum;
2. a pair enters the QP only if it is close: its linearised separation is below
   ``min_distance + pair_margin`` at the current positions, on the warm start or on the
   unconstrained optimum. Close pairs of active agents merge their agents into one block;
   a pair with an inactive (pinned) agent becomes a half-space of the active one. The
   default margin is 0 (only rows one of those plans violates): with whole-arm rows a
   5 cm margin pulled in rows that stayed slack, merged the two arms of block stacking into
   one 60-variable block, and doubled the QP time per cycle (1.49 against 0.72 ms, same
   plans: ``benchmarks/avoidance_cost.py``); step 4 adds whatever a solve then violates;
3. the remaining blocks are small proxsuite QPs (dense, or sparse above ``dense_max``
   variables; :mod:`gocmpc.solvers.qp`), warm-started from the shifted previous plan (the
   primal only, see ``HorizonProblem._run_qp``);
4. every left-out pair row is checked on the combined plan; a violated one is added (its
   blocks merge) and only the changed blocks are solved again. The final plan is optimal
   for a relaxation (fewer pair rows) and feasible for the full QP, hence optimal for it.

``decompose=False`` solves the whole QP as one block (the reference for the decomposed path).

A start that already violates a pair or separation row (agents or an arm and an object
closer than their margin) does not make the hard QP infeasible: the row's bound is lowered
by what the start owes, less ``HorizonSettings.recovery`` of it per step and never more than half of what
the agents' limits can give back by then (``HorizonProblem._recovering``), so every plan
moves away and the closed loop recovers geometrically.

If a block's hard QP is infeasible all the same (a start outside the box, rows whose
recoveries pull one agent apart), a second QP with heavily penalised slacks on that block's position-type constraints (box,
reach, pairs) is solved and the plan is reported as SOLVED_INACCURATE; if that fails too, a
braking plan is returned with status FAILED. Inactive agents are held at x0 exactly (their
limits are not imposed; other agents still keep their distance from them). Results are
always finite.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sparse
from networkx.utils import UnionFind

from gocmpc.errors import SolverError
from gocmpc.ir.settings import HorizonSettings

# (_PROXQP is re-exported: tests/solvers/test_portable.py builds its QPs from it)
from gocmpc.solvers.qp import _PROXQP, QpProblem, QpSettings, QpWorkspaces  # noqa: F401
from gocmpc.solvers.status import SolveStatus

log = logging.getLogger(__name__)

_SQRT3 = math.sqrt(3.0)


@dataclass(frozen=True)
class HorizonLimits:
    """Per-agent limits for the horizon QP (M agents).

    max_speed, max_accel: (M,) m/s, m/s^2 (Euclidean norm over the position axes).
    lower, upper: (M, 3) workspace box of the position axes, m.
    reach_centres (M, 3), reach_radii (M,): optional reach balls, m (inf radius: none).
    min_distance: minimum distance between every pair of agents' positions, m (0: none).
    max_angular_speed, max_angular_accel: optional (M,) rad/s, rad/s^2 per angle axis.
    """

    max_speed: np.ndarray
    max_accel: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    reach_centres: np.ndarray | None = None
    reach_radii: np.ndarray | None = None
    min_distance: float = 0.0
    max_angular_speed: np.ndarray | None = None
    max_angular_accel: np.ndarray | None = None
    separation: SeparationRows | None = None


@dataclass(frozen=True)
class SeparationRows:
    """R linear rows ``coef_i[r, k] . x_{agent_i[r], k} + coef_j[r, k] . x_{agent_j[r], k}
    >= lower[r, k]`` on the position axes at every step k = 1..H (m).

    agent_i, agent_j: (R,) int agent indices; ``agent_j[r] = -1`` for a row on one agent (an
    obstacle). coef_i, coef_j: (R, H, 3) (coef_j ignored where agent_j = -1). lower: (R, H),
    -inf where a row does not apply at a step.
    """

    agent_i: np.ndarray
    agent_j: np.ndarray
    coef_i: np.ndarray
    coef_j: np.ndarray
    lower: np.ndarray

    @staticmethod
    def empty(steps: int) -> SeparationRows:
        return SeparationRows(np.zeros(0, int), np.zeros(0, int), np.zeros((0, steps, 3)),
                              np.zeros((0, steps, 3)), np.zeros((0, steps)))

    @staticmethod
    def concatenate(parts: list[SeparationRows], steps: int) -> SeparationRows:
        parts = [p for p in parts if p is not None and len(p.agent_i)]
        if not parts:
            return SeparationRows.empty(steps)
        return SeparationRows(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                                ("agent_i", "agent_j", "coef_i", "coef_j", "lower")))


@dataclass(frozen=True)
class HorizonWeights:
    """Cost weights: tracking on |x - ref|^2 (1/m^2), smoothness on |a|^2 (s^4/m^2)."""

    tracking: float = 1.0
    smoothness: float = 1e-4


@dataclass(frozen=True)
class HorizonResult:
    """Plan for steps 1..H: positions (M, H, d) at t = k dt and velocities (M, H, d) over
    ``[(k-1) dt, k dt]``; ``max_violation`` is the largest position-type constraint
    violation of the plan (m, > 0 only when relaxed or failed). ``qp_solves`` counts the
    proxsuite QPs solved (blocks whose unconstrained optimum was feasible need none)."""

    status: SolveStatus
    positions: np.ndarray
    velocities: np.ndarray
    solve_time: float
    iterations: int
    max_violation: float = 0.0
    message: str = ""
    qp_solves: int = 0


@dataclass
class _Data:
    """Everything one solve needs, as arrays over (agent, step, axis); solver-internal.

    Shapes: x0, v0 (M, d); reference, grad, free, speed, accel, v_off, a_off, warm (M, H, d);
    lower, upper (M, 3); reach_normal (M, H, 3), reach_upper (M, H), reach_on (M, H);
    separation rows (R of them, the end-effector pairs first): row_i, row_j (R,) agents
    (row_j = -1: one-agent row), coef_i, coef_j (R, H, 3), row_lower (R, H), row_on (R,).
    """

    x0: np.ndarray
    v0: np.ndarray
    reference: np.ndarray
    active: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    max_accel: np.ndarray
    grad: np.ndarray
    free: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    v_off: np.ndarray
    a_off: np.ndarray
    warm: np.ndarray
    reach_normal: np.ndarray
    reach_upper: np.ndarray
    reach_on: np.ndarray
    row_i: np.ndarray
    row_j: np.ndarray
    coef_i: np.ndarray
    coef_j: np.ndarray
    row_lower: np.ndarray
    row_on: np.ndarray
    row_inside: np.ndarray  # (R,) rows the start violates (their bounds recover, _recovering)
    free_columns: np.ndarray | None = None  # (M, d) column rows hold on the free optimum
    free_reach: np.ndarray | None = None  # (M,) reach rows hold on the free optimum


@dataclass(frozen=True)
class _Block:
    """A separable part of the QP: ``agents`` x ``axes`` columns, the separation rows among
    the agents (``pairs``) and rows whose other side is a pinned agent or nothing
    (``obstacles``)."""

    agents: tuple[int, ...]
    axes: tuple[int, ...]
    pairs: tuple[int, ...] = ()
    obstacles: tuple[int, ...] = ()

    @property
    def has_positions(self) -> bool:
        return self.axes[:3] == (0, 1, 2)


@dataclass
class _Built:
    """One block's QP data (rows ordered speed, accel, reach, pairs); solver-internal.

    ``var`` (n,) are the block's entries of the flat z; ``position`` (n,) marks the active
    agents' position variables (the ones the relaxed QP may push outside the box).
    """

    key: tuple
    var: np.ndarray
    hess: np.ndarray | sparse.csc_matrix
    grad: np.ndarray
    rows: np.ndarray | sparse.csc_matrix
    lo: np.ndarray
    hi: np.ndarray
    box_lo: np.ndarray
    box_hi: np.ndarray
    n_reach: int
    n_pair: int
    position: np.ndarray
    is_sparse: bool


def _difference_matrix(steps: int) -> np.ndarray:
    """(H, H) first difference with x_0 removed: (D z)_k = z_k - z_{k-1}, (D z)_0 = z_0."""
    return np.eye(steps) - np.eye(steps, k=-1)


class HorizonProblem:
    """The horizon QP for a fixed number of agents, axes, steps and dt; build once.

    Matrices that depend only on the sizes (difference operators, block Hessians, the
    speed/acceleration rows) are built once and cached; proxsuite workspaces are cached per
    block (:class:`~gocmpc.solvers.qp.QpWorkspaces`), so consecutive cycles with the same
    blocks only update the data of a dense block and warm-start from the shifted plan.
    ``steps`` and ``dt`` are the problem's shape (the controller passes its settings'
    ``horizon.steps`` and ``dt``); the tuning comes from ``settings``
    (:class:`~gocmpc.ir.settings.HorizonSettings`), whose values are chosen as follows.
    ``slack_weight`` (1/m^2) prices the relaxed QP's slacks: 1e4 keeps proxsuite well
    conditioned (1e6 often failed to converge) while a 1 cm violation still costs as much
    as 1 m of tracking error. ``max_iter`` caps the hard QP's outer iterations (an
    infeasible one that the start screen misses runs to the cap before the relaxed QP is
    tried) and ``max_iter_in`` each outer iteration's inner ones. The inner cap matters
    more than it looks: at proxsuite's 1500 a recorded 10-variable column whose dual residual
    floor (1.3e-7) sat just above ``eps_abs`` spun 288 000 inner iterations (3.4 s, one
    cycle of shared-tower seed 8) and failed; at 30 the outer loop moves the proximal
    parameters sooner and the same QP solves in 386. Over 40 kinematic episodes (block
    stacking, pick-and-pour, shared tower, swap) 30 gave the same plans with 60 % fewer
    iterations and a worst QP of 0.09 s instead of 3.3 s. ``eps_abs`` (m): at 1e-8 proxsuite stalled for 18 000 inner iterations (0.35 s)
    on a recorded 10-variable block whose primal residual floor was 1.8e-8; at 1e-7 it
    solved it in 12 with the same plan to 2e-9 m. ``decompose``,
    ``pair_margin`` (m) and ``dense_max`` (variables) control the decomposition (module
    docstring).
    """

    def __init__(self, n_agents: int, dim: int, steps: int, dt: float,
                 settings: HorizonSettings | None = None):
        if n_agents < 1 or dim < 3 or steps < 1 or not dt > 0.0:
            raise SolverError(
                f"horizon needs n_agents >= 1, dim >= 3, steps >= 1, dt > 0; got "
                f"{n_agents}, {dim}, {steps}, {dt}"
            )
        self.settings = s = settings or HorizonSettings()
        self.n_agents, self.dim, self.steps, self.dt = n_agents, dim, steps, float(dt)
        m, h, d = n_agents, steps, dim
        self.n_z = m * h * d
        self.pairs = [(i, j) for i in range(m) for j in range(i + 1, m)]
        self._pair_i = np.array([p[0] for p in self.pairs], dtype=int)
        self._pair_j = np.array([p[1] for p in self.pairs], dtype=int)
        diff = _difference_matrix(h)
        self._dv = diff / self.dt  # per-column velocity map (H, H)
        self._da = diff @ diff / self.dt**2  # per-column acceleration map (H, H)
        self._index = np.arange(self.n_z).reshape(m, h, d)
        self._previous: np.ndarray | None = None  # (M, H, d) last plan
        self._weights: HorizonWeights | None = None
        self._q: np.ndarray | None = None  # (H, H) per-column Hessian
        self._q_inv: np.ndarray | None = None
        self._cache: dict[tuple, object] = {}  # size-only matrices
        self._qps = QpWorkspaces(s.max_workspaces)  # proxsuite QPs by block key
        self._qp_settings_made: dict[tuple, QpSettings] = {}

    def reset(self) -> None:
        """Forget the previous plan (next solve is cold)."""
        self._previous = None

    @property
    def cold(self) -> bool:
        """True if the next solve has no previous plan to linearise about (it starts from
        its x0)."""
        return self._previous is None or not np.all(np.isfinite(self._previous))

    def linearisation(self, x0: np.ndarray) -> np.ndarray:
        """(M, H, d) the plan the next solve linearises about: the previous plan shifted by
        one step (its last step repeated), or x0 (M, d) held on a cold start."""
        x0 = np.asarray(x0, dtype=float)
        if self.cold:
            return np.repeat(x0[:, None], self.steps, 1)
        return np.concatenate([self._previous[:, 1:], self._previous[:, -1:]], axis=1)

    # ------------------------------------------------------------------ checks
    def _check(self, name: str, value: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
        arr = np.asarray(value, dtype=float)
        if arr.shape != shape:
            raise SolverError(f"horizon {name} has shape {arr.shape}, expected {shape}")
        if np.any(np.isnan(arr)):
            raise SolverError(f"horizon {name} contains NaN")
        return arr

    # ------------------------------------------------------------------ per-solve data
    def _set_weights(self, weights: HorizonWeights) -> None:
        if self._q is None or weights != self._weights:
            h = self.steps
            self._q = 2.0 * weights.tracking * np.eye(h) + 2.0 * weights.smoothness * (
                self._da.T @ self._da
            )
            self._q_inv = np.linalg.inv(self._q)
            self._weights = weights
            self._cache = {k: v for k, v in self._cache.items() if k[0] != "hess"}

    def _axis_limits(
        self, limits: HorizonLimits, v0: np.ndarray, active: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Per-entry speed and acceleration bounds (M, H, d); inf where unconstrained."""
        m, h, d = self.n_agents, self.steps, self.dim
        speed = np.full((m, h, d), np.inf)
        accel = np.full((m, h, d), np.inf)
        vmax = self._check("max_speed", limits.max_speed, (m,))
        amax = self._check("max_accel", limits.max_accel, (m,))
        speed[:, :, :3] = (vmax / _SQRT3)[:, None, None]
        accel[:, :, :3] = (amax / _SQRT3)[:, None, None]
        if d > 3 and limits.max_angular_speed is not None:
            wmax = self._check("max_angular_speed", limits.max_angular_speed, (m,))
            speed[:, :, 3:] = wmax[:, None, None]
        if d > 3 and limits.max_angular_accel is not None:
            bmax = self._check("max_angular_accel", limits.max_angular_accel, (m,))
            accel[:, :, 3:] = bmax[:, None, None]
        # Widen the speed bound to what a full brake from v0 still has after k steps.
        k = np.arange(1, h + 1)[None, :, None]
        braking = np.abs(v0)[:, None, :] - k * self.dt * np.where(np.isfinite(accel), accel, 0.0)
        speed = np.where(np.isfinite(accel), np.maximum(speed, braking), speed)
        speed[~active] = np.inf
        accel[~active] = np.inf
        return speed, accel

    @staticmethod
    def _unit(vectors: np.ndarray, fallback: np.ndarray) -> np.ndarray:
        """Row-normalise (..., 3); rows shorter than 1e-9 take the fallback row instead."""
        norm = np.linalg.norm(vectors, axis=-1, keepdims=True)
        fb_norm = np.linalg.norm(fallback, axis=-1, keepdims=True)
        fb = np.where(fb_norm > 1e-9, fallback / np.maximum(fb_norm, 1e-300), 0.0)
        return np.where(norm > 1e-9, vectors / np.maximum(norm, 1e-300), fb)

    def _normals(self, x0, reference, limits, active):
        """Reach normals (M, H, 3), bounds (M, H), flags (M, H); pair normals (P, H, 3)."""
        m, h = self.n_agents, self.steps
        plan = self._previous if self._previous is not None else np.repeat(x0[:, None], h, 1)
        plan_pos = plan[:, :, :3]
        ref_pos = reference[:, :, :3]
        reach_n = np.zeros((m, h, 3))
        reach_u = np.full((m, h), np.inf)
        reach_on = np.zeros((m, h), dtype=bool)
        if limits.reach_centres is not None and limits.reach_radii is not None:
            centres = self._check("reach_centres", limits.reach_centres, (m, 3))
            radii = self._check("reach_radii", limits.reach_radii, (m,))
            normal = self._unit(ref_pos - centres[:, None], plan_pos - centres[:, None])
            reach_on = (active & np.isfinite(radii))[:, None] & np.any(normal != 0.0, axis=2)
            reach_n = np.where(reach_on[:, :, None], normal, 0.0)
            bound = radii[:, None] + np.einsum("mhc,mc->mh", reach_n, centres)
            reach_u = np.where(reach_on, bound, np.inf)
        pi, pj = self._pair_i, self._pair_j
        pair_on = (active[pi] | active[pj]) if len(self.pairs) else np.zeros(0, dtype=bool)
        pair_on = pair_on & (float(limits.min_distance) > 0.0)
        sep = plan_pos[pi] - plan_pos[pj]
        fallback = np.broadcast_to((x0[pi, :3] - x0[pj, :3])[:, None], sep.shape)
        normal = self._unit(sep, self._unit(ref_pos[pi] - ref_pos[pj], fallback))
        normal = np.where(np.any(normal != 0.0, axis=2, keepdims=True), normal, [1.0, 0, 0])
        return reach_n, reach_u, reach_on, normal, pair_on

    def _prepare(self, x0, v0, reference, limits, weights, active) -> _Data:
        m, h, d = self.n_agents, self.steps, self.dim
        lower = self._check("lower", limits.lower, (m, 3))
        upper = self._check("upper", limits.upper, (m, 3))
        if np.any(lower > upper):
            raise SolverError("horizon workspace box has lower > upper")
        # Inactive agents track and are pinned to their start.
        reference = np.where(active[:, None, None], reference, x0[:, None, :])
        if self._previous is not None and not np.all(np.isfinite(self._previous)):
            self._previous = None
        self._set_weights(weights)
        v_off = np.zeros((m, h, d))
        v_off[:, 0] = -x0 / self.dt
        a_off = np.zeros((m, h, d))
        a_off[:, 0] = -x0 / self.dt**2 - v0 / self.dt
        if h > 1:
            a_off[:, 1] = x0 / self.dt**2
        grad = -2.0 * weights.tracking * reference + 2.0 * weights.smoothness * np.einsum(
            "lk,mld->mkd", self._da, a_off
        )
        free = -np.einsum("kl,mld->mkd", self._q_inv, grad)
        speed, accel = self._axis_limits(limits, v0, active)
        warm = self.linearisation(x0)
        reach_n, reach_u, reach_on, pair_n, pair_on = self._normals(x0, reference, limits, active)
        pairs = SeparationRows(self._pair_i, self._pair_j, pair_n, -pair_n,
                               np.full((len(self.pairs), h), float(limits.min_distance)))
        rows = SeparationRows.concatenate([pairs, self._check_rows(limits.separation)], h)
        row_on = np.concatenate([pair_on, self._rows_on(rows, active)[len(self.pairs):]])
        row_lower, inside = self._recovering(rows, x0, v0, speed, accel, active)
        return _Data(
            x0=x0, v0=v0, reference=reference, active=active, lower=lower, upper=upper,
            max_accel=np.asarray(limits.max_accel, dtype=float), grad=grad, free=free,
            speed=speed, accel=accel, v_off=v_off, a_off=a_off, warm=warm,
            reach_normal=reach_n, reach_upper=reach_u, reach_on=reach_on,
            row_i=rows.agent_i, row_j=rows.agent_j, coef_i=rows.coef_i, coef_j=rows.coef_j,
            row_lower=row_lower, row_on=row_on, row_inside=inside,
        )  # fmt: skip

    def _recovering(self, rows: SeparationRows, x0: np.ndarray, v0: np.ndarray,
                    speed: np.ndarray, accel: np.ndarray, active: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Lower bounds (R, H) of the separation rows that a start already inside a row's
        margin can meet, and which rows (R,) start inside.

        A row the agents violate where they stand (by e < 0, with both held at x0 on the
        first step's row) is owed back geometrically, a discrete control-barrier-function
        condition: step k (1..H) must have given back 1 - (1 - recovery)^k of e
        (``HorizonSettings.recovery``, 0.1: from rest at the default 2 m/s^2 one 50 ms step
        moves ~1.4 mm per axis, 10 % of the deepest start violations seen, 1.6 cm,
        pick-and-pour's tip beside the target cup), but never
        more than half of what the agents' speed and acceleration limits let them give back
        by then (from v0 (M, d), with ``speed``/``accel`` (M, H, d) of ``_axis_limits``): a
        deep start (two arms at one point) would otherwise ask the first steps for more than
        an arm at rest can move, and the hard QP would run to its cap before the relaxed one.
        A hard QP then still has a solution (the relaxed QP with slacks, ~10x the cost, is
        for what this cannot fix), and in closed loop the violation shrinks every cycle
        instead of lingering at whatever the slack penalty tolerates."""
        held = np.einsum("rhc,rc->rh", rows.coef_i, x0[rows.agent_i, :3])
        held = held + np.einsum("rhc,rc->rh", rows.coef_j,
                                x0[np.maximum(rows.agent_j, 0), :3])
        with np.errstate(invalid="ignore"):
            start = held[:, 0] - rows.lower[:, 0]
        inside = np.isfinite(start) & (start < -self.settings.accept_tol)
        if not np.any(inside):
            return rows.lower, inside
        r = np.flatnonzero(inside)
        owed = -start[r]
        k = np.arange(1, self.steps + 1)
        geometric = owed[:, None] * (1.0 - (1.0 - self.settings.recovery) ** k)[None]
        best = self._best_gain(rows.agent_i[r], rows.coef_i[r], v0, speed, accel, active)
        other = rows.agent_j[r] >= 0
        if np.any(other):
            best[other] += self._best_gain(rows.agent_j[r][other], rows.coef_j[r][other],
                                           v0, speed, accel, active)
        cap = np.where(best > 0.0, 0.5 * best, 1.5 * best)
        lower = rows.lower.copy()
        lower[r] = rows.lower[r] - owed[:, None] + np.minimum(geometric, cap)
        return lower, inside

    def _best_gain(self, agents: np.ndarray, coef: np.ndarray, v0: np.ndarray,
                   speed: np.ndarray, accel: np.ndarray, active: np.ndarray) -> np.ndarray:
        """(R, H) the most that ``agents``' (R,) moves can add to rows ``coef`` (R, H, 3) by
        step k: each axis pushed along its coefficient's sign at full acceleration from v0
        (x_k - x0 = k dt v0 + dt^2 a k (k + 1) / 2), no faster than the speed bound; an
        inactive agent is held at x0."""
        k = np.arange(1, self.steps + 1)[None, :, None]
        sign = np.sign(coef)
        a = np.where(np.isfinite(accel[agents, :, :3]), accel[agents, :, :3], 0.0)
        vmax = np.where(np.isfinite(speed[agents, :, :3]), speed[agents, :, :3], np.inf)
        v = sign * v0[agents, None, :3]
        reach = k * self.dt * v + self.dt**2 * a * k * (k + 1) / 2.0
        reach = np.minimum(reach, k * self.dt * vmax)
        gain = np.einsum("rhc,rhc->rh", np.abs(coef), reach)
        return np.where(active[agents][:, None], gain, 0.0)

    def _check_rows(self, rows: SeparationRows | None) -> SeparationRows | None:
        if rows is None:
            return None
        r, h, m = len(rows.agent_i), self.steps, self.n_agents
        agent_i = np.asarray(rows.agent_i, dtype=int).reshape(-1)
        agent_j = np.asarray(rows.agent_j, dtype=int).reshape(-1)
        if agent_i.shape != (r,) or agent_j.shape != (r,):
            raise SolverError("horizon separation rows: agent_i and agent_j must be (R,)")
        if np.any((agent_i < 0) | (agent_i >= m) | (agent_j < -1) | (agent_j >= m)) or \
                np.any(agent_i == agent_j):
            raise SolverError("horizon separation rows name agents out of range or twice")
        coef_i = self._check("separation coef_i", rows.coef_i, (r, h, 3))
        coef_j = self._check("separation coef_j", rows.coef_j, (r, h, 3))
        lower = np.asarray(rows.lower, dtype=float)
        if lower.shape != (r, h) or np.any(np.isnan(lower)) or np.any(lower == np.inf):
            raise SolverError("horizon separation lower must be (R, H), finite or -inf")
        if not (np.all(np.isfinite(coef_i)) and np.all(np.isfinite(coef_j))):
            raise SolverError("horizon separation coefficients must be finite")
        coef_j = np.where((agent_j >= 0)[:, None, None], coef_j, 0.0)
        return SeparationRows(agent_i, agent_j, coef_i, coef_j, lower)

    @staticmethod
    def _rows_on(rows: SeparationRows, active: np.ndarray) -> np.ndarray:
        """(R,) rows that constrain something: one of their agents is active, some step
        has a bound."""
        j_active = np.where(rows.agent_j >= 0, active[np.maximum(rows.agent_j, 0)], False)
        return (active[rows.agent_i] | j_active) & np.any(np.isfinite(rows.lower), axis=1)

    # ------------------------------------------------------------------ feasibility on arrays
    def _column_ok(self, data: _Data, z: np.ndarray) -> np.ndarray:
        """(M, d): speed, acceleration and box rows of each column hold for plan z (M, H, d)."""
        vel = np.diff(np.concatenate([data.x0[:, None], z], axis=1), axis=1) / self.dt
        acc = np.diff(np.concatenate([data.v0[:, None], vel], axis=1), axis=1) / self.dt
        tol = self.settings.free_tol
        ok = (np.abs(vel) <= data.speed + tol) & (np.abs(acc) <= data.accel + tol)
        pos = z[:, :, :3]
        ok[:, :, :3] &= (pos >= data.lower[:, None] - tol) & (pos <= data.upper[:, None] + tol)
        return np.all(ok, axis=1)

    def _reach_ok(self, data: _Data, z: np.ndarray) -> np.ndarray:
        """(M,): the agent's reach rows hold for plan z."""
        value = np.einsum("mhc,mhc->mh", data.reach_normal, z[:, :, :3])
        return np.all(value <= data.reach_upper + self.settings.free_tol, axis=1)

    def _pair_values(self, data: _Data, z: np.ndarray) -> np.ndarray:
        """(R, H) left-hand sides of the separation rows for plan z, minus their lower
        bound (>= 0: the row holds; a row's steps without a bound give +inf)."""
        value = np.einsum("rhc,rhc->rh", data.coef_i, z[data.row_i, :, :3])
        value += np.einsum("rhc,rhc->rh", data.coef_j, z[np.maximum(data.row_j, 0), :, :3])
        return value - data.row_lower

    # ------------------------------------------------------------------ solve
    def solve(
        self,
        x0: np.ndarray,
        v0: np.ndarray,
        reference: np.ndarray,
        limits: HorizonLimits,
        weights: HorizonWeights | None = None,
        active: np.ndarray | None = None,
    ) -> HorizonResult:
        """Plan H steps from (x0 (M, d), v0 (M, d)) towards reference (M, H, d).

        ``reference[:, k-1]`` is the desired state at time ``k dt``. ``active`` (M,) bool:
        inactive agents are held at x0. Raises SolverError only for malformed input.
        """
        t_start = time.perf_counter()
        m, h, d = self.n_agents, self.steps, self.dim
        x0 = self._check("x0", x0, (m, d))
        v0 = self._check("v0", v0, (m, d))
        reference = self._check("reference", reference, (m, h, d))
        if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(v0))):
            raise SolverError("horizon start state must be finite")
        if not np.all(np.isfinite(reference)):
            raise SolverError("horizon reference must be finite")
        weights = weights or HorizonWeights()
        if weights.tracking <= 0.0 or weights.smoothness < 0.0:
            raise SolverError("horizon weights need tracking > 0 and smoothness >= 0")
        active = np.ones(m, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        if active.shape != (m,):
            raise SolverError(f"horizon active has shape {active.shape}, expected ({m},)")
        data = self._prepare(x0, v0, reference, limits, weights, active)

        if self.settings.decompose:
            z, status, iters, solves = self._solve_decomposed(data)
        else:
            on = data.row_on
            block = _Block(
                tuple(range(m)), tuple(range(d)),
                tuple(np.flatnonzero(on & (data.row_j >= 0)).tolist()),
                tuple(np.flatnonzero(on & (data.row_j < 0)).tolist()),
            )
            z = data.free.copy()
            status, iters, solves = self._solve_block(data, block, z, use_free=False)
        message = ""
        if status is SolveStatus.FAILED:
            log.warning("horizon QP failed; returning a braking plan")
            positions, velocities = self._braking_plan(x0, v0, limits, active)
            self._previous = None
            message = "QP failed; braking plan"
        else:
            positions = np.where(active[:, None, None], z, x0[:, None, :])
            velocities = self._velocities(x0, positions)
            self._previous = positions.copy()
            if status is SolveStatus.SOLVED_INACCURATE:
                message = "position-type constraints relaxed with slack"
        return HorizonResult(
            status=status,
            positions=positions,
            velocities=velocities,
            solve_time=time.perf_counter() - t_start,
            iterations=iters,
            max_violation=self._violation(data, positions),
            message=message,
            qp_solves=solves,
        )

    def _solve_decomposed(self, data: _Data) -> tuple[np.ndarray, SolveStatus, int, int]:
        """Blocks as in the module docstring; returns the plan (M, H, d), status, QP
        iterations and QP count. FAILED as soon as any block fails."""
        active = data.active
        z = np.where(active[:, None, None], data.free, data.x0[:, None, :])
        data.free_columns = self._column_ok(data, data.free)
        data.free_reach = self._reach_ok(data, data.free)
        iters = solves = 0
        outcome: dict[_Block, SolveStatus] = {}

        def run(block: _Block) -> bool:
            nonlocal iters, solves
            status, used, count = self._solve_block(data, block, z, use_free=True)
            iters, solves = iters + used, solves + count
            outcome[block] = status
            return status is not SolveStatus.FAILED

        # Every column on its own first: speed, acceleration and (positions) the box.
        broken = ~data.free_columns & active[:, None]
        columns = [_Block((int(i),), (int(a),)) for i, a in np.argwhere(broken)]
        for block in columns:
            if not run(block):
                return z, SolveStatus.FAILED, iters, solves
        # Then three-axis blocks for agents whose reach rows fail and for groups joined by
        # close pairs, adding violated left-out rows until there are none.
        included = self._close_pairs(data)
        coupled = np.zeros(self.n_agents, dtype=bool)
        blocks: list[_Block] = []
        for _ in range(len(data.row_i) + self.n_agents + 1):
            coupled |= active & ~self._reach_ok(data, z)
            blocks = self._position_blocks(data, included, coupled)
            for block in blocks:
                if block not in outcome and not run(block):
                    return z, SolveStatus.FAILED, iters, solves
            values = self._pair_values(data, z)
            violated = data.row_on & ~included & np.any(values < -self.settings.pair_tol, axis=1)
            reach_broken = active & ~coupled & ~self._reach_ok(data, z)
            if not (np.any(violated) or np.any(reach_broken)):
                break
            included |= violated
        in_blocks = {i for b in blocks for i in b.agents}
        final = blocks + [b for b in columns if b.axes[0] >= 3 or b.agents[0] not in in_blocks]
        relaxed = any(outcome[b] is SolveStatus.SOLVED_INACCURATE for b in final)
        return z, SolveStatus.SOLVED_INACCURATE if relaxed else SolveStatus.SOLVED, iters, solves

    def _close_pairs(self, data: _Data) -> np.ndarray:
        """(R,) rows within ``pair_margin`` of their bound at the start, on the warm start or
        on the unconstrained optimum."""
        if not np.any(data.row_on):
            return np.zeros(len(data.row_i), dtype=bool)
        held = np.repeat(data.x0[:, None], self.steps, 1)
        close = np.zeros(len(data.row_i), dtype=bool)
        for plan in (held, data.warm, data.free):
            close |= np.any(self._pair_values(data, plan) < self.settings.pair_margin, axis=1)
        return close & data.row_on

    def _position_blocks(
        self, data: _Data, included: np.ndarray, coupled: np.ndarray
    ) -> list[_Block]:
        """Three-axis blocks: groups of active agents joined by included pairs, with the
        included pairs to pinned agents as obstacles; a lone agent gets one only if it has
        obstacles or is ``coupled`` (its reach rows are needed)."""
        active = data.active
        groups = UnionFind(range(self.n_agents))
        chosen = [(int(p), int(data.row_i[p]), int(data.row_j[p]))
                  for p in np.flatnonzero(included)]
        for _, i, j in chosen:
            if j >= 0 and active[i] and active[j]:
                groups.union(i, j)
        members: dict[int, list[int]] = {}
        for i in np.flatnonzero(active):
            members.setdefault(groups[int(i)], []).append(int(i))
        blocks = []
        for agents in members.values():
            inside = set(agents)
            pairs = tuple(p for p, i, j in chosen if i in inside and j in inside)
            obstacles = tuple(
                p for p, i, j in chosen if (i in inside) != (j in inside)
            )  # the other agent is pinned: active pairs share a group
            if pairs or obstacles or np.any(coupled[agents]):
                blocks.append(_Block(tuple(agents), (0, 1, 2), pairs, obstacles))
        return blocks

    # ------------------------------------------------------------------ one block
    def _solve_block(
        self, data: _Data, block: _Block, z: np.ndarray, *, use_free: bool
    ) -> tuple[SolveStatus, int, int]:
        """Solve one block and write its plan into z (M, H, d); returns status, QP
        iterations and the number of QPs solved."""
        agents, axes = list(block.agents), list(block.axes)
        if use_free and self._free_feasible(data, block):
            z[np.ix_(agents, range(self.steps), axes)] = data.free[
                np.ix_(agents, range(self.steps), axes)
            ]
            return SolveStatus.SOLVED, 0, 0
        built = self._build(data, block)
        warm = data.warm.reshape(-1)[built.var]
        status, iters, solves, x = SolveStatus.FAILED, 0, 0, None
        if self._start_feasible(data, block, built):
            x, iters = self._solve_hard(built, warm)
            solves += 1
            if x is not None:
                status = SolveStatus.SOLVED
        if x is None:
            x, more = self._solve_relaxed(built, warm)
            iters, solves = iters + more, solves + 1
            if x is not None:
                status = SolveStatus.SOLVED_INACCURATE
        if x is not None:
            z.reshape(-1)[built.var] = x
        return status, iters, solves

    def _free_feasible(self, data: _Data, block: _Block) -> bool:
        agents = list(block.agents)
        free = data.free
        if data.free_columns is None:
            data.free_columns = self._column_ok(data, free)
            data.free_reach = self._reach_ok(data, free)
        if not np.all(data.free_columns[np.ix_(agents, block.axes)]):
            return False
        if not block.has_positions:
            return True
        if not np.all(data.free_reach[agents]):
            return False
        rows = list(block.pairs) + list(block.obstacles)
        if not rows:
            return True
        plan = np.where(data.active[:, None, None], free, data.x0[:, None, :])
        values = self._pair_values(data, plan)[rows]
        return bool(np.all(values >= -self.settings.free_tol))

    def _start_feasible(self, data: _Data, block: _Block, built: _Built) -> bool:
        """Cheap screen for the common infeasible cases, which would burn the iteration cap.

        The box test is exact: box, speed and acceleration bounds separate per axis, and
        braking each axis at its full per-axis deceleration minimises its excursion, so if
        that brake leaves the box within the horizon nothing stays inside. Reach and pair
        rows are tested at the first step with the agents held at x0. The tolerance is the
        one a solved plan may have (``accept_tol``): a start that the last accepted plan put on
        a bound is not infeasible.
        """
        axes = [a for a in block.axes if a < 3]
        if not axes:
            return True
        tol = self.settings.accept_tol
        agents = [i for i in block.agents if data.active[i]]
        sel = np.ix_(agents, axes)
        pos, v0 = data.x0[sel], data.v0[sel]
        k = np.arange(1, self.steps + 1)[None, :, None]
        decel = (data.max_accel[agents] / _SQRT3)[:, None, None]
        speed = np.maximum(0.0, np.abs(v0[:, None]) - k * self.dt * decel)
        brake = pos[:, None] + np.sign(v0[:, None]) * np.cumsum(speed, axis=1) * self.dt
        points = np.concatenate([pos[:, None], brake], axis=1)
        lower, upper = data.lower[sel][:, None], data.upper[sel][:, None]
        if np.any((points < lower - tol) | (points > upper + tol)):
            return False
        if not block.has_positions:
            return True
        pos = data.x0[agents, :3]
        reach = np.einsum("mc,mc->m", data.reach_normal[agents, 0], pos)
        if np.any(reach > data.reach_upper[agents, 0] + tol):
            return False
        # a row the start violates only asks for a first step away from it (_recovering)
        rows = [r for r in list(block.pairs) + list(block.obstacles)
                if not data.row_inside[r]]
        if not rows:
            return True
        held = np.repeat(data.x0[:, None, :], self.steps, 1)
        values = self._pair_values(data, held)[rows, 0]
        return not np.any(values < -tol)

    # ------------------------------------------------------------------ block matrices
    def _sizes(self, n_agents: int, n_axes: int, is_sparse: bool):
        """Block Hessian (n, n) and speed+accel rows (2n, n) for a block shape (cached)."""
        key = ("hess", n_agents, n_axes, is_sparse)
        cached = self._cache.get(key)
        if cached is None:
            eye_a, eye_x = np.eye(n_agents), np.eye(n_axes)
            hess = np.kron(eye_a, np.kron(self._q, eye_x))
            ops = (self._dv * self.dt, self._da * self.dt**2)  # differences, see _build
            chain = np.vstack([np.kron(eye_a, np.kron(op, eye_x)) for op in ops])
            if is_sparse:
                hess, chain = sparse.csc_matrix(np.triu(hess)), sparse.csr_matrix(chain)
            h = self.steps
            n = n_agents * h * n_axes
            local = np.arange(n).reshape(n_agents, h, n_axes)
            cached = (hess, chain, local)
            self._cache[key] = cached
        return cached

    def _build(self, data: _Data, block: _Block) -> _Built:
        h = self.steps
        agents, axes = list(block.agents), list(block.axes)
        n_a, n_x = len(agents), len(axes)
        n = n_a * h * n_x
        is_sparse = n > self.settings.dense_max
        hess, chain, local = self._sizes(n_a, n_x, is_sparse)
        sel = np.ix_(agents, range(h), axes)
        var = self._index[sel].reshape(-1)
        # Speed rows are scaled by dt and acceleration rows by dt^2 (differences of
        # positions with O(1) coefficients): unscaled, proxsuite needed up to ~600 iterations
        # on blocks that take ~15 once scaled.
        speed, accel = data.speed[sel].reshape(-1), data.accel[sel].reshape(-1)
        v_off, a_off = data.v_off[sel].reshape(-1), data.a_off[sel].reshape(-1)
        dt, dt2 = self.dt, self.dt**2
        lo = [(-speed - v_off) * dt, (-accel - a_off) * dt2]
        hi = [(speed - v_off) * dt, (accel - a_off) * dt2]
        active = data.active
        rr, cc, vv, n_reach, n_pair = self._position_rows(data, block, local, 2 * n, lo, hi)
        lo, hi = np.concatenate(lo), np.concatenate(hi)
        base = 2 * n + n_reach + n_pair
        n_lin = base - 2 * n
        if is_sparse:
            linear = sparse.csr_matrix((vv, (rr - 2 * n, cc)), shape=(n_lin, n))
            rows_mat = sparse.vstack([chain, linear], format="csc")
        else:
            rows_mat = np.zeros((base, n))
            rows_mat[: 2 * n] = chain
            rows_mat[rr, cc] = vv
        box_lo = np.full((n_a, h, n_x), -np.inf)
        box_hi = np.full((n_a, h, n_x), np.inf)
        position = np.zeros((n_a, h, n_x), dtype=bool)
        slots = [x for x, a in enumerate(axes) if a < 3]
        if slots:
            cart = [axes[x] for x in slots]
            box_lo[:, :, slots] = data.lower[np.ix_(agents, cart)][:, None]
            box_hi[:, :, slots] = data.upper[np.ix_(agents, cart)][:, None]
            position[:, :, slots] = active[agents, None, None]
        pinned = ~active[agents]
        box_lo[pinned] = data.x0[np.ix_(np.array(agents)[pinned], axes)][:, None]
        box_hi[pinned] = box_lo[pinned]
        key = (block, is_sparse)
        return _Built(
            key=key, var=var, hess=hess, grad=data.grad.reshape(-1)[var], rows=rows_mat,
            lo=lo, hi=hi, box_lo=box_lo.reshape(-1), box_hi=box_hi.reshape(-1),
            n_reach=n_reach, n_pair=n_pair, position=position.reshape(-1),
            is_sparse=is_sparse,
        )  # fmt: skip

    def _position_rows(self, data: _Data, block: _Block, local: np.ndarray, base: int,
                       lo: list, hi: list) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                    int, int]:
        """The reach and pair/obstacle rows of a three-axis block, numbered from ``base``:
        their entries as (row, column, value) arrays, their bounds appended to ``lo`` and
        ``hi``, and how many rows of each kind. None for an angle or one-axis block."""
        if not block.has_positions:
            return np.zeros(0, dtype=int), np.zeros(0, dtype=int), np.zeros(0), 0, 0
        h, agents = self.steps, list(block.agents)
        n_a = len(agents)
        # Reach: one row per agent and step on that agent's three position variables.
        rows = base + np.arange(n_a * h).reshape(n_a, h)
        on = data.reach_on[agents]
        cols = local[:, :, :3]
        r_rows = [np.broadcast_to(rows[:, :, None], cols.shape)[on]]
        r_cols = [cols[on]]
        r_vals = [data.reach_normal[agents][on]]
        lo.append(np.full(n_a * h, -np.inf))
        hi.append(data.reach_upper[agents].reshape(-1))
        n_reach = n_a * h
        base += n_reach
        slot = {a: s for s, a in enumerate(agents)}
        n_pair = 0
        for p in list(block.pairs) + list(block.obstacles):
            rows = base + np.arange(h)
            bound = data.row_lower[p].copy()
            for agent, coef in ((data.row_i[p], data.coef_i[p]),
                                (data.row_j[p], data.coef_j[p])):  # coef (H, 3)
                if agent < 0:
                    continue
                if agent in slot:
                    r_rows.append(np.repeat(rows, 3))
                    r_cols.append(local[slot[agent], :, :3].reshape(-1))
                    r_vals.append(coef.reshape(-1))
                else:  # pinned agent: its part of the row is a constant
                    bound = bound - coef @ data.x0[agent, :3]
            lo.append(bound)
            hi.append(np.full(h, np.inf))
            base += h
            n_pair += h
        return (np.concatenate([np.reshape(r, -1) for r in r_rows]),
                np.concatenate([np.reshape(c, -1) for c in r_cols]),
                np.concatenate([np.reshape(v, -1) for v in r_vals]), n_reach, n_pair)

    # ------------------------------------------------------------------ proxsuite
    def _qp_settings(self, relaxed: bool, cap: int) -> QpSettings:
        """The proxsuite settings of the hard (or relaxed) QP with ``cap`` outer iterations
        (made once per combination).

        The duality-gap test: without it proxsuite stopped on small residuals up to ~1e-3 m
        from the optimum; with it the plan is within ~1e-5 m at eps 1e-8. The primal
        infeasibility test: the default (1e-4) declared feasible scaled blocks infeasible
        after ~10 steps, hence 1e-8. The relaxed QP is feasible by construction (slacks on
        every position-type row; speed and acceleration rows are widened to a full brake),
        yet at 1e-8 proxsuite called a recorded 250-variable one infeasible after 21
        iterations (shared tower seed 1, kinematic: a braking plan); at 1e-12 it solves in
        23. ``eps_abs`` and ``max_iter_in``: see the class docstring.
        """
        key = (relaxed, cap)
        settings = self._qp_settings_made.get(key)
        if settings is None:
            settings = QpSettings(
                eps_abs=self.settings.eps_abs, max_iter=cap,
                max_iter_in=self.settings.max_iter_in,
                eps_primal_inf=(self.settings.relaxed_eps_primal_inf if relaxed
                                else self.settings.eps_primal_inf), duality_gap=True,
                accept_tol=self.settings.accept_tol,
            )  # fmt: skip
            self._qp_settings_made[key] = settings
        return settings

    def _run_qp(
        self, key, hess, grad, rows, lo, hi, box_lo, box_hi, start, is_sparse, cap
    ) -> tuple[np.ndarray | None, int]:
        """Solve min 0.5 x'Hx + g'x, lo <= rows x <= hi, box_lo <= x <= box_hi from the
        primal guess ``start`` in the workspace of ``key`` (``key[0] == "relaxed"``: the
        relaxed QP's settings); None unless solved and within ``settings.accept_tol``.

        Only the primal is warm-started. With each block's last accepted duals (box duals
        included, ``QpSettings.warm_duals``) 7 kinematic episodes (block stacking seeds 0
        and 1, pick-and-pour 0, shared tower 1 and 8, swap 0, handover 0) took 31 264
        hard-QP iterations against 25 764 with the primal alone, and 5 hard QPs failed (one
        braking plan) against none (an earlier measurement found step-shifted duals slower
        too). Passed through proxsuite 0.8's ``solve``, a dense box's duals are lost: 291 of
        295 hard QPs failed, hence the layer writes them into the results itself.
        """
        problem = QpProblem(hess, grad, rows, lo, hi, box_lo=box_lo, box_hi=box_hi,
                            is_sparse=is_sparse)
        settings = self._qp_settings(key[0] == "relaxed", cap)
        result = self._qps.solve(key, problem, settings, start)
        return result.x, result.iterations

    def _solve_hard(self, built: _Built, warm: np.ndarray) -> tuple[np.ndarray | None, int]:
        return self._run_qp(
            ("hard",) + built.key, built.hess, built.grad, built.rows, built.lo, built.hi,
            built.box_lo, built.box_hi, warm, built.is_sparse, self.settings.max_iter,
        )  # fmt: skip

    def _solve_relaxed(self, built: _Built, warm: np.ndarray) -> tuple[np.ndarray | None, int]:
        """Slacks on the box of the active positions and on the reach and pair rows."""
        n = built.var.size
        box_idx = np.flatnonzero(built.position)
        n_box, n_r, n_p = box_idx.size, built.n_reach, built.n_pair
        n_s = n_box + n_r + n_p
        n_vel = 2 * n
        n_rows = built.lo.size
        rows_idx = np.arange(n_rows)
        # Rows: speed and accel (hard), reach + s, pair + s, then workspace box + s.
        s_rows = np.concatenate([rows_idx[n_vel : n_vel + n_r], rows_idx[n_vel + n_r :]])
        s_cols = n + n_box + np.arange(n_r + n_p)
        box_rows = n_rows + np.arange(n_box)
        slack = sparse.csc_matrix(
            (
                np.ones(n_r + n_p + 2 * n_box),
                (
                    np.concatenate([s_rows, box_rows, box_rows]),
                    np.concatenate([s_cols, box_idx, n + np.arange(n_box)]),
                ),
            ),
            shape=(n_rows + n_box, n + n_s),
        )
        hess = sparse.block_diag(
            [sparse.csc_matrix(built.hess), self.settings.slack_weight * sparse.eye(n_s)],
            format="csc"
        )
        padded = sparse.hstack([sparse.csc_matrix(built.rows), sparse.csc_matrix((n_rows, n_s))])
        rows = sparse.vstack([padded, sparse.csc_matrix((n_box, n + n_s))], format="csc") + slack
        lo = np.concatenate([built.lo, built.box_lo[box_idx]])
        hi = np.concatenate([built.hi, built.box_hi[box_idx]])
        v_lo = np.concatenate(
            [np.where(built.position, -np.inf, built.box_lo), np.full(n_s, -np.inf)]
        )
        v_hi = np.concatenate(
            [np.where(built.position, np.inf, built.box_hi), np.full(n_s, np.inf)]
        )
        grad = np.concatenate([built.grad, np.zeros(n_s)])
        start = np.concatenate([warm, np.zeros(n_s)])
        # the slacks more than double a block's size, and what they add is diagonal: the
        # size rule is the relaxed QP's own (a 250-variable relaxed QP of the swap task took
        # 30-140 ms dense, 3-9 ms sparse: benchmarks/bench_qp.py --relaxed)
        is_sparse = built.is_sparse or n + n_s > self.settings.dense_max
        if not is_sparse:
            hess, rows = hess.toarray(), rows.toarray()
        else:
            hess = sparse.csc_matrix(sparse.triu(hess))
        key = ("relaxed",) + built.key
        x, iters = self._run_qp(
            key, hess, grad, rows, lo, hi, v_lo, v_hi, start, is_sparse,
            self.settings.relaxed_max_iter,
        )  # fmt: skip
        return (None if x is None else x[:n]), iters

    # ------------------------------------------------------------------ outputs
    def _velocities(self, x0: np.ndarray, positions: np.ndarray) -> np.ndarray:
        full = np.concatenate([x0[:, None], positions], axis=1)
        return np.diff(full, axis=1) / self.dt

    def _violation(self, data: _Data, positions: np.ndarray) -> float:
        pos = positions[:, :, :3]
        box = np.maximum(data.lower[:, None] - pos, pos - data.upper[:, None]).max(axis=2)
        worst = float(np.max(np.where(data.active[:, None], box, 0.0), initial=0.0))
        reach = np.einsum("mhc,mhc->mh", data.reach_normal, pos) - data.reach_upper
        worst = max(worst, float(np.max(reach[data.reach_on], initial=0.0)))
        gap = -self._pair_values(data, positions)
        worst = max(worst, float(np.max(gap[data.row_on], initial=0.0)))
        return max(worst, 0.0)

    def _braking_plan(
        self, x0: np.ndarray, v0: np.ndarray, limits: HorizonLimits, active: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Decelerate each agent to rest at its limits along its current velocity."""
        m, h, d = self.n_agents, self.steps, self.dim
        amax = np.asarray(limits.max_accel, dtype=float).reshape(m)
        angular = limits.max_angular_accel
        bmax = amax if angular is None else np.asarray(angular, dtype=float).reshape(m)
        k = np.arange(1, h + 1)[None, :, None]
        velocities = np.zeros((m, h, d))
        for group, rate in ((slice(0, 3), amax), (slice(3, d), bmax)):
            v = v0[:, group]
            speed = np.linalg.norm(v, axis=1)
            direction = np.divide(v, speed[:, None], out=np.zeros_like(v), where=speed[:, None] > 0)
            remaining = np.maximum(0.0, speed[:, None, None] - k * self.dt * rate[:, None, None])
            velocities[:, :, group] = direction[:, None, :] * remaining
        velocities[~active] = 0.0
        positions = x0[:, None, :] + np.cumsum(velocities, axis=1) * self.dt
        return positions, velocities
