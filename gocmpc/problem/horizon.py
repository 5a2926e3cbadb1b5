"""The short receding-horizon QP: track the agents' reference splines over H steps of dt.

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
(the ball's supporting plane there). The pair normal ``n_ij`` at step k is taken from the
previous plan's step k (not shifted: one step behind the warm start, :func:`shifted_plan`;
the current positions on a cold start), not from the reference: crossing references flip
their normal at the crossing, which would demand that the agents swap sides within one step;
the plan's geometry is always consistent with the state, and ``n . (x_i - x_j) >= d``
implies ``|x_i - x_j| >= d`` (the pair constraint is conservative).

Separation rows (:class:`SeparationRows`) are linearised signed-distance constraints that a
caller builds (whole-arm collision avoidance, :mod:`gocmpc.problem.collision`): row r couples
agent i with agent j (two agents, like a pair) or with nothing (``j = -1``: a static obstacle,
like a pinned agent). Internally the end-effector pairs are rows of the same kind (g = n,
h = -n, l = min_distance), so the decomposition below treats both alike.

Blocks. The cost is a sum over *columns* (one agent, one axis, all H steps) with the same
H x H Hessian ``Q`` for every column, and every constraint except reach (the three position
axes of one agent) and pairs (two agents) acts on one column. So the QP splits exactly into
blocks (:class:`Block`): each agent's angle axes, and the position axes of each group of
agents joined by pair rows (:meth:`HorizonQp.position_blocks`; a pair with an inactive
(pinned) agent becomes a half-space of the active one). :meth:`HorizonQp.build` gives one
block's QP matrices; which blocks a solve needs, and in what order, is the solver's
(:mod:`gocmpc.solvers.horizon`).

A start that already violates a pair or separation row (agents or an arm and an object
closer than their margin) does not make the hard QP infeasible: the row's bound is lowered
by what the start owes, less ``HorizonSettings.recovery`` of it per step and never more than half of what
the agents' limits can give back by then (``HorizonQp._recovering``), so every plan
moves away and the closed loop recovers geometrically.

Inactive agents are held at x0 exactly (their limits are not imposed; other agents still keep
their distance from them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sparse
from networkx.utils import UnionFind

from gocmpc.errors import SolverError
from gocmpc.ir.settings import HorizonSettings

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



@dataclass
class HorizonData:
    """Everything one solve needs, as arrays over (agent, step, axis); what the solver reads.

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
    held_values: np.ndarray | None = None  # (R, H) pair_values with every agent held at x0


@dataclass(frozen=True)
class Block:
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
class BuiltBlock:
    """One block's QP data (rows ordered speed, accel, reach, pairs); what the solver reads.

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


def shifted_plan(previous: np.ndarray | None, x0: np.ndarray, steps: int) -> np.ndarray:
    """(M, H, d) the plan a solve linearises about: ``previous`` (M, H, d) shifted by one
    step (its last step repeated), or x0 (M, d) held when there is no finite previous plan."""
    x0 = np.asarray(x0, dtype=float)
    if previous is None or not np.all(np.isfinite(previous)):
        return np.repeat(x0[:, None], steps, 1)
    return np.concatenate([previous[:, 1:], previous[:, -1:]], axis=1)


class HorizonQp:
    """The horizon QP for a fixed number of agents, axes, steps and dt; build once.

    Matrices that depend only on the sizes (difference operators, block Hessians, the
    speed/acceleration rows) are built once and cached. :meth:`prepare` turns one solve's
    inputs into :class:`HorizonData`; the feasibility tests on arrays, the block choice and
    :meth:`build` read it. ``settings`` (:class:`~gocmpc.ir.settings.HorizonSettings`)
    gives the tolerances and the sparse threshold.
    """

    def __init__(self, n_agents: int, dim: int, steps: int, dt: float,
                 settings: HorizonSettings | None = None):
        if n_agents < 1 or dim < 3 or steps < 1 or not dt > 0.0:
            raise SolverError(
                f"horizon needs n_agents >= 1, dim >= 3, steps >= 1, dt > 0; got "
                f"{n_agents}, {dim}, {steps}, {dt}"
            )
        self.settings = settings or HorizonSettings()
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
        self._weights: HorizonWeights | None = None
        self._q: np.ndarray | None = None  # (H, H) per-column Hessian
        self._q_inv: np.ndarray | None = None
        self._cache: dict[tuple, object] = {}  # size-only matrices

    # ------------------------------------------------------------------ checks
    def check(self, name: str, value: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
        arr = np.asarray(value, dtype=float)
        if arr.shape != shape:
            raise SolverError(f"horizon {name} has shape {arr.shape}, expected {shape}")
        if np.isnan(arr).any():  # (the method: np.any's dispatch costs more than the test)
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
        vmax = self.check("max_speed", limits.max_speed, (m,))
        amax = self.check("max_accel", limits.max_accel, (m,))
        speed[:, :, :3] = (vmax / _SQRT3)[:, None, None]
        accel[:, :, :3] = (amax / _SQRT3)[:, None, None]
        if d > 3 and limits.max_angular_speed is not None:
            wmax = self.check("max_angular_speed", limits.max_angular_speed, (m,))
            speed[:, :, 3:] = wmax[:, None, None]
        if d > 3 and limits.max_angular_accel is not None:
            bmax = self.check("max_angular_accel", limits.max_angular_accel, (m,))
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
        # (the sum np.linalg.norm computes, without its dispatch: same bits)
        norm = np.sqrt((vectors * vectors).sum(axis=-1, keepdims=True))
        fb_norm = np.sqrt((fallback * fallback).sum(axis=-1, keepdims=True))
        fb = np.where(fb_norm > 1e-9, fallback / np.maximum(fb_norm, 1e-300), 0.0)
        return np.where(norm > 1e-9, vectors / np.maximum(norm, 1e-300), fb)

    def _normals(self, x0, reference, limits, active, previous):
        """Reach normals (M, H, 3), bounds (M, H), flags (M, H); pair normals (P, H, 3)."""
        m, h = self.n_agents, self.steps
        plan = previous if previous is not None else np.repeat(x0[:, None], h, 1)
        plan_pos = plan[:, :, :3]
        ref_pos = reference[:, :, :3]
        reach_n = np.zeros((m, h, 3))
        reach_u = np.full((m, h), np.inf)
        reach_on = np.zeros((m, h), dtype=bool)
        if limits.reach_centres is not None and limits.reach_radii is not None:
            centres = self.check("reach_centres", limits.reach_centres, (m, 3))
            radii = self.check("reach_radii", limits.reach_radii, (m,))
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

    def prepare(self, x0, v0, reference, limits, weights, active,
                previous: np.ndarray | None = None) -> HorizonData:
        """The data of one solve from its inputs (checked by the caller) and the previous
        plan (M, H, d; None or not finite: a cold start), which gives the pair normals and,
        shifted by one step, the warm start."""
        m, h, d = self.n_agents, self.steps, self.dim
        lower = self.check("lower", limits.lower, (m, 3))
        upper = self.check("upper", limits.upper, (m, 3))
        if np.any(lower > upper):
            raise SolverError("horizon workspace box has lower > upper")
        # Inactive agents track and are pinned to their start.
        reference = np.where(active[:, None, None], reference, x0[:, None, :])
        if previous is not None and not np.all(np.isfinite(previous)):
            previous = None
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
        warm = shifted_plan(previous, x0, h)
        reach_n, reach_u, reach_on, pair_n, pair_on = self._normals(
            x0, reference, limits, active, previous)
        pairs = SeparationRows(self._pair_i, self._pair_j, pair_n, -pair_n,
                               np.full((len(self.pairs), h), float(limits.min_distance)))
        rows = SeparationRows.concatenate([pairs, self._check_rows(limits.separation)], h)
        row_on = np.concatenate([pair_on, self._rows_on(rows, active)[len(self.pairs):]])
        row_lower, inside = self._recovering(rows, x0, v0, speed, accel, active)
        return HorizonData(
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
        if ((agent_i < 0) | (agent_i >= m) | (agent_j < -1) | (agent_j >= m)).any() or \
                (agent_i == agent_j).any():
            raise SolverError("horizon separation rows name agents out of range or twice")
        coef_i = self.check("separation coef_i", rows.coef_i, (r, h, 3))
        coef_j = self.check("separation coef_j", rows.coef_j, (r, h, 3))
        lower = np.asarray(rows.lower, dtype=float)
        if lower.shape != (r, h) or np.isnan(lower).any() or (lower == np.inf).any():
            raise SolverError("horizon separation lower must be (R, H), finite or -inf")
        if not (np.isfinite(coef_i).all() and np.isfinite(coef_j).all()):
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
    def column_ok(self, data: HorizonData, z: np.ndarray) -> np.ndarray:
        """(M, d): speed, acceleration and box rows of each column hold for plan z (M, H, d)."""
        vel = np.diff(np.concatenate([data.x0[:, None], z], axis=1), axis=1) / self.dt
        acc = np.diff(np.concatenate([data.v0[:, None], vel], axis=1), axis=1) / self.dt
        tol = self.settings.free_tol
        ok = (np.abs(vel) <= data.speed + tol) & (np.abs(acc) <= data.accel + tol)
        pos = z[:, :, :3]
        ok[:, :, :3] &= (pos >= data.lower[:, None] - tol) & (pos <= data.upper[:, None] + tol)
        return np.all(ok, axis=1)

    def reach_ok(self, data: HorizonData, z: np.ndarray) -> np.ndarray:
        """(M,): the agent's reach rows hold for plan z."""
        value = np.einsum("mhc,mhc->mh", data.reach_normal, z[:, :, :3])
        return np.all(value <= data.reach_upper + self.settings.free_tol, axis=1)

    def pair_values(self, data: HorizonData, z: np.ndarray) -> np.ndarray:
        """(R, H) left-hand sides of the separation rows for plan z, minus their lower
        bound (>= 0: the row holds; a row's steps without a bound give +inf)."""
        value = np.einsum("rhc,rhc->rh", data.coef_i, z[data.row_i, :, :3])
        value += np.einsum("rhc,rhc->rh", data.coef_j, z[np.maximum(data.row_j, 0), :, :3])
        return value - data.row_lower

    # ------------------------------------------------------------------ blocks
    def close_pairs(self, data: HorizonData) -> np.ndarray:
        """(R,) rows within ``pair_margin`` of their bound at the start, on the warm start or
        on the unconstrained optimum."""
        if not np.any(data.row_on):
            return np.zeros(len(data.row_i), dtype=bool)
        close = np.any(self.held_values(data) < self.settings.pair_margin, axis=1)
        for plan in (data.warm, data.free):
            close |= np.any(self.pair_values(data, plan) < self.settings.pair_margin, axis=1)
        return close & data.row_on

    def held_values(self, data: HorizonData) -> np.ndarray:
        """:meth:`pair_values` (R, H) with every agent held at x0, made once per solve:
        the screen above and every block's :meth:`start_feasible` read it (each made it
        again: with four to six arms, three to five times a cycle over ~30 rows)."""
        if data.held_values is None:
            data.held_values = self.pair_values(data, np.repeat(data.x0[:, None], self.steps, 1))
        return data.held_values

    def position_blocks(
        self, data: HorizonData, included: np.ndarray, coupled: np.ndarray
    ) -> list[Block]:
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
                blocks.append(Block(tuple(agents), (0, 1, 2), pairs, obstacles))
        return blocks

    def free_feasible(self, data: HorizonData, block: Block) -> bool:
        """The block's part of the unconstrained optimum satisfies all its rows (it is then
        the block's constrained optimum)."""
        agents = list(block.agents)
        free = data.free
        if data.free_columns is None:
            data.free_columns = self.column_ok(data, free)
            data.free_reach = self.reach_ok(data, free)
        if not data.free_columns[agents][:, list(block.axes)].all():
            return False
        if not block.has_positions:
            return True
        if not np.all(data.free_reach[agents]):
            return False
        rows = list(block.pairs) + list(block.obstacles)
        if not rows:
            return True
        plan = np.where(data.active[:, None, None], free, data.x0[:, None, :])
        values = self.pair_values(data, plan)[rows]
        return bool(np.all(values >= -self.settings.free_tol))

    def start_feasible(self, data: HorizonData, block: Block, built: BuiltBlock) -> bool:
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
        values = self.held_values(data)[rows, 0]
        return not np.any(values < -tol)

    # ------------------------------------------------------------------ block matrices
    def _sizes(self, n_agents: int, n_axes: int, is_sparse: bool):
        """Block Hessian (n, n) and speed+accel rows (2n, n) for a block shape (cached)."""
        key = ("hess", n_agents, n_axes, is_sparse)
        cached = self._cache.get(key)
        if cached is None:
            eye_a, eye_x = np.eye(n_agents), np.eye(n_axes)
            hess = np.kron(eye_a, np.kron(self._q, eye_x))
            ops = (self._dv * self.dt, self._da * self.dt**2)  # differences, see build
            chain = np.vstack([np.kron(eye_a, np.kron(op, eye_x)) for op in ops])
            if is_sparse:
                hess, chain = sparse.csc_matrix(np.triu(hess)), sparse.csr_matrix(chain)
            h = self.steps
            n = n_agents * h * n_axes
            local = np.arange(n).reshape(n_agents, h, n_axes)
            cached = (hess, chain, local)
            self._cache[key] = cached
        return cached

    def variables(self, block: Block) -> np.ndarray:
        """(n,) the block's entries of z, agent-major then step then axis (cached: the
        same few blocks come back every cycle)."""
        key = ("var", block.agents, block.axes)
        var = self._cache.get(key)
        if var is None:
            var = self._index[np.ix_(list(block.agents), range(self.steps),
                                     list(block.axes))].reshape(-1)
            self._cache[key] = var
        return var

    def build(self, data: HorizonData, block: Block) -> BuiltBlock:
        h = self.steps
        agents, axes = list(block.agents), list(block.axes)
        n_a, n_x = len(agents), len(axes)
        n = n_a * h * n_x
        is_sparse = n > self.settings.dense_max
        hess, chain, local = self._sizes(n_a, n_x, is_sparse)
        var = self.variables(block)
        # Speed rows are scaled by dt and acceleration rows by dt^2 (differences of
        # positions with O(1) coefficients): unscaled, proxsuite needed up to ~600 iterations
        # on blocks that take ~15 once scaled.
        speed, accel = data.speed.reshape(-1)[var], data.accel.reshape(-1)[var]
        v_off, a_off = data.v_off.reshape(-1)[var], data.a_off.reshape(-1)[var]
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
        return BuiltBlock(
            key=key, var=var, hess=hess, grad=data.grad.reshape(-1)[var], rows=rows_mat,
            lo=lo, hi=hi, box_lo=box_lo.reshape(-1), box_hi=box_hi.reshape(-1),
            n_reach=n_reach, n_pair=n_pair, position=position.reshape(-1),
            is_sparse=is_sparse,
        )  # fmt: skip

    def _position_rows(self, data: HorizonData, block: Block, local: np.ndarray, base: int,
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
        # the pair and obstacle rows, h per separation row, all at once (a loop over them
        # made this the larger part of a block's build: ~30 rows in four-arm stacking)
        picked = np.array(list(block.pairs) + list(block.obstacles), dtype=int)
        n_pair = picked.size * h
        if n_pair:
            slot_of = np.full(self.n_agents, -1)
            slot_of[agents] = np.arange(n_a)
            rows = base + np.arange(n_pair).reshape(picked.size, h)
            bound = data.row_lower[picked]  # (P, H), a copy
            for side, coef in ((data.row_i[picked], data.coef_i[picked]),
                               (data.row_j[picked], data.coef_j[picked])):  # coef (P, H, 3)
                slot = np.where(side >= 0, slot_of[np.maximum(side, 0)], -1)
                inside = slot >= 0
                r_rows.append(np.repeat(rows[inside], 3, axis=-1))
                r_cols.append(local[slot[inside], :, :3])
                r_vals.append(coef[inside])
                # a pinned agent's part of the row is a constant (the same product per row
                # as before, bit for bit)
                for q in np.flatnonzero((side >= 0) & ~inside):
                    bound[q] = bound[q] - coef[q] @ data.x0[side[q], :3]
            lo.append(bound.reshape(-1))
            hi.append(np.full(n_pair, np.inf))
        return (np.concatenate([np.reshape(r, -1) for r in r_rows]),
                np.concatenate([np.reshape(c, -1) for c in r_cols]),
                np.concatenate([np.reshape(v, -1) for v in r_vals]), n_reach, n_pair)

    # ------------------------------------------------------------------ outputs
    def violation(self, data: HorizonData, positions: np.ndarray) -> float:
        """The largest position-type violation (box, reach, separation rows) of a plan
        (M, H, d), m."""
        pos = positions[:, :, :3]
        box = np.maximum(data.lower[:, None] - pos, pos - data.upper[:, None]).max(axis=2)
        worst = float(np.max(np.where(data.active[:, None], box, 0.0), initial=0.0))
        reach = np.einsum("mhc,mhc->mh", data.reach_normal, pos) - data.reach_upper
        worst = max(worst, float(np.max(reach[data.reach_on], initial=0.0)))
        gap = -self.pair_values(data, positions)
        worst = max(worst, float(np.max(gap[data.row_on], initial=0.0)))
        return max(worst, 0.0)

