"""Agent-spline timing: time deltas and waypoint velocities for per-agent cubic Hermite splines.

Each agent j starts at ``x0_j`` with velocity ``v0_j`` and passes through its ordered waypoints
``W_j(0..n_j-1)``; segment i (from the previous point to waypoint i) lasts ``delta_j(i)`` s and
the spline has velocity ``V_j(i)`` at waypoint i (``V_j(n_j - 1) = 0``: every agent ends at rest).
The problem (paper, "Agent Splines Problem") is

    min  time_weight * sum(delta) + accel_weight * sum_j integral |xi_j''|^2 dt
    s.t. min_delta <= delta <= max_delta, delta >= speed/acceleration lower bounds,
         arrival(a, i) <= arrival(b, k)  (kind "le"),  arrival(a, i) == arrival(b, k)  ("eq"),

with ``arrival(j, i) = sum_{m <= i} delta_j(m)``. For one cubic Hermite segment of duration h
from p0 to p1 (``dp = p1 - p0``) with end velocities a, b,

    integral |p''|^2 = 4 (|a|^2 + a.b + |b|^2) / h - 12 (a + b).dp / h^2 + 12 |dp|^2 / h^3,

which is quadratic in the velocities but has 1/h^3 terms, so the problem is not one QP. We
solve it by sequential quadratic programming on the *reduced* cost ``g(delta) = min_V cost``:
for fixed deltas the optimal velocities solve a block-tridiagonal linear system (the
velocity QP has only equality constraints), the envelope theorem gives the gradient of g,
and the Schur complement gives its Hessian (clipped to be positive definite). Each round
solves one proxsuite QP in delta (linear cost + that quadratic model, the timing constraints,
and a ratio trust region ``[delta/2, 2 delta]``) followed by a backtracking line search, so
every iterate satisfies the linear constraints exactly (to the QP tolerance).

The lower bounds on delta are necessary conditions only (``|dp| / v_max`` always, and
``sqrt(2 |dp| / a_max)`` on segments that start or end at rest). After the rounds the
splines are checked against the exact per-segment speed and acceleration maxima; violating
segments get a raised lower bound and the solve is repeated (the equality constraints stay
exact because every repeat goes through the same constrained QP).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.sparse

from gocmpc.errors import SolverError
from gocmpc.ir.settings import TimingSettings
from gocmpc.solvers.qp import QpProblem, QpSettings, QpWorkspaces
from gocmpc.solvers.spline import (
    CubicHermiteSpline,
    hermite_coefficients,
    segment_max_accel,
    segment_max_speed,
)
from gocmpc.solvers.status import SolveStatus

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AgentPath:
    """One agent's current state, ordered waypoints (n, d) and limits (m/s, m/s^2).

    ``n = 0`` is allowed: that agent brakes to a stop along its current velocity.
    """

    agent: str
    start_position: np.ndarray
    start_velocity: np.ndarray
    waypoints: np.ndarray
    max_speed: float
    max_accel: float


@dataclass(frozen=True)
class TimingConstraint:
    """``arrival(agent_a, index_a) <= arrival(agent_b, index_b)`` ("le") or ``==`` ("eq")."""

    kind: Literal["le", "eq"]
    agent_a: str
    index_a: int
    agent_b: str
    index_b: int


def _qp_settings(settings: TimingSettings) -> QpSettings:
    """The timing QP's proxsuite settings: ``qp_eps_abs`` s, ``qp_max_iter`` outer
    iterations, proxsuite's defaults otherwise, duals warm-started.
    Any status is accepted if the answer meets the constraints (``_solve_qp``'s tolerance):
    a feasible step is all the SQP needs, its line search checks the cost decreases.

    The duals are kept for unchanged plans, though the primal alone measured better: over
    13 kinematic episodes (block stacking 0-2, pick-and-pour 0-1, shared tower 0, 1, 8,
    swap 0-1, handover 0-1, cloth folding 0) 72 131 timing-QP iterations in 15 875 QPs
    against 86 392 in 17 548, the worst QP 26 iterations against 2000 (a stall accepted at
    the cap), the same successes, but other plans (swap seed 1: 149 cycles against 184).
    """
    return QpSettings(eps_abs=settings.qp_eps_abs, max_iter=settings.qp_max_iter,
                      warm_duals=True, accept_tol=settings.qp_accept_tol, require_solved=False)


@dataclass(frozen=True)
class TimingResult:
    """Timing of every agent.

    deltas[agent]: (n,) segment durations, s. velocities[agent]: (n, d) velocity at each
    waypoint (the last is 0). arrival[agent]: (n,) cumulative arrival times, s.
    splines[agent]: the agent's spline from t = 0 (start position and velocity); for an agent
    without waypoints it is a constant-deceleration stop (or a constant if already at rest).
    ``iterations`` counts SQP rounds over all passes; ``cost`` is the objective value.
    ``limits_ok`` says whether every spline met its speed and acceleration limits;
    ``stretch[agent]`` (n,) are the lower-bound factors the limit passes needed (reused by a
    warm solve).
    """

    status: SolveStatus
    deltas: dict[str, np.ndarray]
    velocities: dict[str, np.ndarray]
    arrival: dict[str, np.ndarray]
    splines: dict[str, CubicHermiteSpline]
    solve_time: float
    iterations: int
    cost: float = float("nan")
    limits_ok: bool = True
    message: str = ""
    stretch: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class _Agent:
    """Solver-internal view of one AgentPath with its slice of the stacked delta vector."""

    name: str
    points: np.ndarray  # (n+1, d): start then waypoints
    dp: np.ndarray  # (n, d)
    dist: np.ndarray  # (n,)
    v0: np.ndarray  # (d,)
    vmax: float
    amax: float
    offset: int

    @property
    def n(self) -> int:
        return self.dp.shape[0]

    @property
    def slice(self) -> slice:
        return slice(self.offset, self.offset + self.n)


def _velocities(ag: _Agent, h: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Acceleration-optimal knot velocities (n+1, d) for durations h (n,), and the system T.

    Stationarity in the free velocities V_1..V_{n-1} gives, per axis, the tridiagonal system
    ``4/h_{i-1} V_{i-1} + (8/h_{i-1} + 8/h_i) V_i + 4/h_i V_{i+1}
    = 12 dp_{i-1}/h_{i-1}^2 + 12 dp_i/h_i^2``; V_0 = v0 and V_n = 0 are fixed.
    """
    n, d = ag.dp.shape
    vel = np.zeros((n + 1, d))
    vel[0] = ag.v0
    if n < 2:
        return vel, None
    inv = 1.0 / h
    system = np.diag(8.0 * (inv[:-1] + inv[1:]))
    off = 4.0 * inv[1:-1]
    system[np.arange(n - 2), np.arange(1, n - 1)] = off
    system[np.arange(1, n - 1), np.arange(n - 2)] = off
    rhs = 12.0 * (ag.dp[:-1] * inv[:-1, None] ** 2 + ag.dp[1:] * inv[1:, None] ** 2)
    rhs[0] -= 4.0 * inv[0] * ag.v0
    vel[1:n] = np.linalg.solve(system, rhs)
    return vel, system


class _Batch:
    """All agents' segments padded to a common count N and dimension D, for vectorised work.

    Padding segments have dp = 0, h = 1 and zero knot velocities, so they add nothing to the
    cost or its derivatives; padding knots get identity rows in the velocity system.
    ``valid`` (M, N) marks real segments, ``free`` (M, N - 1) real free knots V_1..V_{n-1};
    ``rows, cols = np.nonzero(valid)`` map the stacked delta vector (agent-major, as the
    agents' offsets) to padded positions.
    """

    def __init__(self, agents: list[_Agent]):
        m = len(agents)
        self.counts = np.array([ag.n for ag in agents], dtype=int)
        n = int(self.counts.max(initial=0))
        d = max((ag.dp.shape[1] for ag in agents), default=0)
        self.size = (m, n, d)
        self.valid = np.arange(n)[None, :] < self.counts[:, None]
        self.free = np.arange(max(n - 1, 0))[None, :] < (self.counts - 1)[:, None]
        self.dp = np.zeros((m, n, d))
        self.v0 = np.zeros((m, d))
        for j, ag in enumerate(agents):
            self.dp[j, : ag.n, : ag.dp.shape[1]] = ag.dp
            self.v0[j, : ag.v0.size] = ag.v0
        self.rows, self.cols = np.nonzero(self.valid)
        self.offsets = np.concatenate([[0], np.cumsum(self.counts)[:-1]]).astype(int)
        self.s3 = np.sum(self.dp * self.dp, axis=2)  # (M, N)
        self.vmax = np.array([max(ag.vmax, float(np.linalg.norm(ag.v0))) for ag in agents])
        self.amax = np.array([ag.amax for ag in agents])

    def pad(self, h: np.ndarray) -> np.ndarray:
        """Stacked deltas (S,) -> (M, N), padding 1."""
        out = np.ones(self.valid.shape)
        out[self.rows, self.cols] = h
        return out

    def velocities(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Knot velocities (M, N + 1, D) for padded durations h (M, N), and the systems T
        (M, N - 1, N - 1) (None when no agent has a free knot); see ``_velocities``."""
        m, n, d = self.size
        vel = np.zeros((m, n + 1, d))
        vel[:, 0] = self.v0
        if n < 2 or not np.any(self.free):
            return vel, None
        inv = 1.0 / h
        free = self.free
        diag = np.where(free, 8.0 * (inv[:, :-1] + inv[:, 1:]), 1.0)
        off = np.where(free[:, :-1] & free[:, 1:], 4.0 * inv[:, 1:-1], 0.0)
        system = np.zeros((m, n - 1, n - 1))
        k = np.arange(n - 1)
        system[:, k, k] = diag
        system[:, k[:-1], k[1:]] = off
        system[:, k[1:], k[:-1]] = off
        rhs = 12.0 * (
            self.dp[:, :-1] * inv[:, :-1, None] ** 2 + self.dp[:, 1:] * inv[:, 1:, None] ** 2
        )
        rhs[:, 0] -= 4.0 * inv[:, :1] * self.v0
        rhs = np.where(free[:, :, None], rhs, 0.0)
        vel[:, 1:n] = np.linalg.solve(system, rhs)
        return vel, system

    def _terms(self, vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, b = vel[:, :-1], vel[:, 1:]
        s1 = np.sum(a * a + a * b + b * b, axis=2)
        s2 = np.sum((a + b) * self.dp, axis=2)
        return s1, s2

    def cost(self, h: np.ndarray, vel: np.ndarray) -> float:
        """Sum over agents of the integral of |accel|^2 (padded h (M, N))."""
        s1, s2 = self._terms(vel)
        return float(np.sum(4.0 * s1 / h - 12.0 * s2 / h**2 + 12.0 * self.s3 / h**3))

    def derivatives(
        self, h: np.ndarray, vel: np.ndarray, system: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Gradient (M, N) and per-agent Hessians (M, N, N) in h of ``min_V cost``."""
        m, n, d = self.size
        s1, s2 = self._terms(vel)
        s3 = self.s3
        grad = -4.0 * s1 / h**2 + 24.0 * s2 / h**3 - 36.0 * s3 / h**4
        hess = np.zeros((m, n, n))
        k = np.arange(n)
        hess[:, k, k] = 8.0 * s1 / h**3 - 72.0 * s2 / h**4 + 144.0 * s3 / h**5
        if system is not None:
            a, b = vel[:, :-1], vel[:, 1:]
            h2, h3 = (h**2)[:, :, None], (h**3)[:, :, None]
            f_ha = -4.0 * (2.0 * a + b) / h2 + 24.0 * self.dp / h3  # d2/dh_k dV_k
            f_hb = -4.0 * (a + 2.0 * b) / h2 + 24.0 * self.dp / h3  # d2/dh_k dV_{k+1}
            cross = np.zeros((m, n, n - 1, d))
            k = np.arange(1, n)
            cross[:, k, k - 1] = np.where(self.free[:, :, None], f_ha[:, 1:], 0.0)
            k = np.arange(0, n - 1)
            cross[:, k, k] = np.where(self.free[:, :, None], f_hb[:, :-1], 0.0)
            # The velocity Hessian is T (x) I_d, so its inverse acts per axis with T^-1.
            solved = np.linalg.solve(system, cross.transpose(0, 2, 1, 3).reshape(m, n - 1, -1))
            solved = solved.reshape(m, n - 1, n, d)
            hess = hess - np.einsum("mkia,mila->mkl", cross, solved)
        return grad, hess

    def limit_ratios(self, h: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """Per real segment (S,), the factor by which its exact peak speed or acceleration
        exceeds the agent's limit (a start faster than the limit is not chased)."""
        r, c = self.rows, self.cols
        hv = h[r, c]
        b0, b1 = vel[r, c], vel[r, c + 1]
        quad, cubic = hermite_coefficients(self.dp[r, c], b0, b1, hv)
        r_speed = segment_max_speed(b0, quad, cubic, hv) / self.vmax[r]
        r_accel = np.sqrt(segment_max_accel(quad, cubic, hv) / self.amax[r])
        return np.maximum(r_speed, r_accel)


def _stop_spline(ag: _Agent, min_delta: float) -> CubicHermiteSpline:
    """Constant deceleration at a_max from (x0, v0) to rest (a constant spline if at rest)."""
    speed = float(np.linalg.norm(ag.v0))
    x0 = ag.points[0]
    if speed <= 1e-12:
        return CubicHermiteSpline(np.zeros(1), x0[None], np.zeros((1, x0.size)))
    duration = max(speed / ag.amax, min_delta)
    # A Hermite segment to x0 + v0 T / 2 with end velocity 0 has constant acceleration -v0/T.
    end = x0 + 0.5 * duration * ag.v0
    return CubicHermiteSpline(
        np.array([0.0, duration]), np.stack([x0, end]), np.stack([ag.v0, np.zeros_like(ag.v0)])
    )


class TimingSolver:
    """Solves the agent-spline timing problem; build once and call ``solve`` every cycle.

    proxsuite QP objects are cached by problem size (:class:`~gocmpc.solvers.qp.QpWorkspaces`)
    so consecutive cycles of the same shape reuse the solver workspace and warm-start from
    the previous primal-dual solution.
    """

    def __init__(self, settings: TimingSettings | None = None):
        self.settings = settings or TimingSettings()
        # proxsuite QPs by (deltas, equalities, rows)
        self._qps = QpWorkspaces(self.settings.qp_workspaces)
        self._qp_settings = _qp_settings(self.settings)
        self._row_cache: list | None = None

    # ----------------------------------------------------------------- input handling
    def _prepare(self, paths: Sequence[AgentPath]) -> list[_Agent]:
        agents: list[_Agent] = []
        seen: set[str] = set()
        offset = 0
        for path in paths:
            if path.agent in seen:
                raise SolverError(f"agent {path.agent!r} appears twice in the timing problem")
            seen.add(path.agent)
            x0 = np.asarray(path.start_position, dtype=float).reshape(-1)
            v0 = np.asarray(path.start_velocity, dtype=float).reshape(-1)
            wps = np.asarray(path.waypoints, dtype=float)
            if wps.size == 0:
                wps = np.zeros((0, x0.size))
            if wps.ndim != 2 or wps.shape[1] != x0.size or v0.shape != x0.shape:
                raise SolverError(
                    f"agent {path.agent!r}: start_position {x0.shape}, start_velocity "
                    f"{v0.shape} and waypoints {wps.shape} do not agree on a dimension"
                )
            if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(v0))):
                raise SolverError(f"agent {path.agent!r}: start state is not finite")
            if not np.all(np.isfinite(wps)):
                raise SolverError(f"agent {path.agent!r}: waypoints are not finite")
            vmax, amax = float(path.max_speed), float(path.max_accel)
            if not (vmax > 0.0 and amax > 0.0 and math.isfinite(vmax) and math.isfinite(amax)):
                raise SolverError(f"agent {path.agent!r}: max_speed and max_accel must be > 0")
            points = np.vstack([x0[None], wps])
            dp = np.diff(points, axis=0)
            agents.append(
                _Agent(path.agent, points, dp, np.linalg.norm(dp, axis=1), v0, vmax, amax, offset)
            )
            offset += dp.shape[0]
        return agents

    def _constraint_rows(
        self, agents: list[_Agent], constraints: Sequence[TimingConstraint], total: int
    ) -> tuple[np.ndarray, np.ndarray]:
        by_name = {ag.name: ag for ag in agents}
        eq_rows, le_rows = [], []
        for con in constraints:
            if con.kind not in ("le", "eq"):
                raise SolverError(f"timing constraint kind must be 'le' or 'eq', got {con.kind!r}")
            row = np.zeros(total)
            for name, index, sign in (
                (con.agent_a, con.index_a, 1.0),
                (con.agent_b, con.index_b, -1.0),
            ):
                ag = by_name.get(name)
                if ag is None:
                    raise SolverError(f"timing constraint names unknown agent {name!r}")
                if not 0 <= index < ag.n:
                    raise SolverError(
                        f"timing constraint index {index} out of range for agent {name!r} "
                        f"with {ag.n} waypoints"
                    )
                row[ag.offset : ag.offset + index + 1] += sign
            (eq_rows if con.kind == "eq" else le_rows).append(row)
        # (np.array([]).reshape(-1, 0) raises: agents without waypoints give total = 0.)
        eq = np.array(eq_rows).reshape(len(eq_rows), total)
        le = np.array(le_rows).reshape(len(le_rows), total)
        return eq, le

    def _lower_bounds(self, agents: list[_Agent]) -> np.ndarray:
        s = self.settings
        parts = []
        for ag in agents:
            lb = np.maximum(s.min_delta, ag.dist / ag.vmax)
            rest_end = np.zeros(ag.n, dtype=bool)
            if ag.n:
                rest_end[-1] = True
                rest_end[0] |= bool(np.linalg.norm(ag.v0) <= 1e-9)
            lb = np.where(rest_end, np.maximum(lb, np.sqrt(2.0 * ag.dist / ag.amax)), lb)
            parts.append(lb)
        lb = np.concatenate(parts) if parts else np.zeros(0)
        return np.minimum(lb, s.max_delta)

    def _initial_guess(
        self, agents: list[_Agent], lb: np.ndarray, warm: TimingResult | None
    ) -> np.ndarray:
        s = self.settings
        guess = np.empty(lb.size)
        for ag in agents:
            prev = warm.deltas.get(ag.name) if warm is not None else None
            if prev is not None and prev.shape == (ag.n,) and np.all(np.isfinite(prev)):
                guess[ag.slice] = prev
            elif s.time_weight > 0.0:
                # Minimiser of w_t h + w_a 12 |dp|^2 / h^3 (one segment, rest to rest).
                guess[ag.slice] = (36.0 * s.accel_weight * ag.dist**2 / s.time_weight) ** 0.25
            else:
                guess[ag.slice] = s.max_delta
        return np.clip(guess, lb, s.max_delta)

    # ----------------------------------------------------------------- QP plumbing
    def _rows(self, eq: np.ndarray, le: np.ndarray, sparse_rows: bool) -> tuple:
        """The inequality matrix [le; I] (and sparse copies) for this constraint structure,
        rebuilt only when the structure changes (it is the same for every QP of a solve and
        usually across cycles)."""
        cached = self._row_cache
        if (
            cached is None
            or cached[0].shape != eq.shape
            or cached[1].shape != le.shape
            or not np.array_equal(cached[0], eq)
            or not np.array_equal(cached[1], le)
        ):
            total = le.shape[1]
            cmat = np.vstack([le, np.eye(total)])
            cached = [eq.copy(), le.copy(), cmat, None, None]
            self._row_cache = cached
        if sparse_rows and cached[3] is None:
            cached[3] = scipy.sparse.csc_matrix(cached[2])
            cached[4] = scipy.sparse.csc_matrix(cached[0]) if eq.shape[0] else None
        return cached[2], cached[3], cached[4]

    def _solve_qp(
        self,
        hess: np.ndarray,
        grad: np.ndarray,
        eq: np.ndarray,
        le: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        start: np.ndarray,
    ) -> np.ndarray | None:
        """min 0.5 x'Hx + g'x s.t. eq x = 0, le x <= 0, lo <= x <= hi; None if unusable.

        The box is given to proxsuite as rows ([le; I] x, as it always was here). Above
        ``sparse_above`` deltas proxsuite's sparse backend is used: the Hessian is block
        diagonal per agent, and at 120 deltas a dense solve took ~16 ms against ~3 ms. The
        workspace is keyed by the sizes, so consecutive cycles of one shape reuse it and
        start from its last primal-dual solution. An answer is accepted within 1e-7 times
        the largest finite upper bound (at least 1 s).
        """
        total = grad.size
        n_eq, n_le = eq.shape[0], le.shape[0]
        key = (total, n_eq, n_le + total)
        use_sparse = total > self.settings.sparse_above
        cmat, cmat_sparse, eq_sparse = self._rows(eq, le, use_sparse)
        lower = np.concatenate([np.full(n_le, -np.inf), lo])
        upper = np.concatenate([np.zeros(n_le), hi])
        bvec = np.zeros(n_eq) if n_eq else None
        if use_sparse:
            hess_sparse = scipy.sparse.csc_matrix(np.triu(hess))
            problem = QpProblem(hess_sparse, grad, cmat_sparse, lower, upper, eq_sparse, bvec,
                                is_sparse=True)
        else:
            problem = QpProblem(hess, grad, cmat, lower, upper, eq if n_eq else None, bvec)
        tol = 1e-7 * max(1.0, float(np.max(np.abs(hi[np.isfinite(hi)]), initial=1.0)))
        return self._qps.solve(key, problem, self._qp_settings, start, tol=tol).x

    # ----------------------------------------------------------------- main loop
    def _objective(self, batch: _Batch, h: np.ndarray) -> float:
        s = self.settings
        padded = batch.pad(h)
        vel, _ = batch.velocities(padded)
        return s.time_weight * float(np.sum(h)) + s.accel_weight * batch.cost(padded, vel)

    def _model(self, batch: _Batch, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = self.settings
        padded = batch.pad(h)
        vel, system = batch.velocities(padded)
        g, hm = batch.derivatives(padded, vel, system)
        grad = s.time_weight + s.accel_weight * g[batch.rows, batch.cols]
        # g(delta) need not be convex; clip the model's curvature to stay a convex QP. The
        # Hessian is block diagonal per agent, so this is one batched eigh of (M, N, N).
        hm = s.accel_weight * 0.5 * (hm + hm.transpose(0, 2, 1))
        hm[~batch.valid] = 0.0
        hm.transpose(0, 2, 1)[~batch.valid] = 0.0
        evals, evecs = np.linalg.eigh(hm)
        floor = max(1e-9, 1e-6 * float(np.max(np.abs(evals), initial=0.0)))
        hm = (evecs * np.maximum(evals, floor)[:, None, :]) @ evecs.transpose(0, 2, 1)
        hess = np.zeros((h.size, h.size))
        for j, (lo, n) in enumerate(zip(batch.offsets, batch.counts, strict=True)):
            hess[lo : lo + n, lo : lo + n] = hm[j, :n, :n]
        return grad, 0.5 * (hess + hess.T)

    def _optimise(
        self,
        batch: _Batch,
        eq: np.ndarray,
        le: np.ndarray,
        lb: np.ndarray,
        h: np.ndarray,
    ) -> tuple[np.ndarray, int]:
        """SQP rounds from a feasible h; returns the final h and the rounds used."""
        s = self.settings
        ub = np.full(h.size, s.max_delta)
        value = self._objective(batch, h)
        rounds = 0
        for _ in range(s.iterations):
            rounds += 1
            grad, hess = self._model(batch, h)
            lo = np.maximum(lb, 0.5 * h)
            hi = np.minimum(ub, 2.0 * h)
            cand = self._solve_qp(hess, grad - hess @ h, eq, le, lo, hi, h)
            if cand is None:
                break
            step = cand - h
            predicted = -float(grad @ step + 0.5 * step @ hess @ step)
            tiny_step = float(np.max(np.abs(step), initial=0.0)) < s.tolerance
            if tiny_step or predicted <= 1e-10 * max(1.0, abs(value)):
                break  # converged: the model promises nothing measurable
            accepted = False
            for _ in range(8):
                trial = h + step
                trial_value = self._objective(batch, trial)
                if trial_value <= value + 1e-12 * max(1.0, abs(value)):
                    accepted = True
                    break
                step = 0.5 * step
            if not accepted:
                break
            h, value = trial, trial_value
            if float(np.max(np.abs(step), initial=0.0)) < s.tolerance:
                break
        return h, rounds

    @staticmethod
    def _limit_ratios(batch: _Batch, h: np.ndarray) -> np.ndarray:
        """Per segment, the factor by which its speed or acceleration exceeds the limits."""
        padded = batch.pad(h)
        vel, _ = batch.velocities(padded)
        return batch.limit_ratios(padded, vel)

    @staticmethod
    def _spline(ag: _Agent, h: np.ndarray) -> CubicHermiteSpline:
        vel, _ = _velocities(ag, h)
        times = np.concatenate([[0.0], np.cumsum(h)])
        return CubicHermiteSpline(times, ag.points, vel)

    def _run(
        self,
        agents: list[_Agent],
        eq: np.ndarray,
        le: np.ndarray,
        warm: TimingResult | None,
    ) -> tuple[np.ndarray | None, int, bool, np.ndarray]:
        """Feasible, optimised deltas (or None if infeasible), rounds, limits met, stretch."""
        s = self.settings
        batch = _Batch(agents)
        base = self._lower_bounds(agents)
        ub = np.full(base.size, s.max_delta)
        lb = np.minimum(ub, base * self._warm_stretch(agents, warm))
        guess = self._initial_guess(agents, lb, warm)
        rounds = 0
        limits_ok = False
        h = None
        for _ in range(s.limit_passes + 1):
            # Project the guess onto the feasible set (relative distance, so long and short
            # segments weigh alike); this is also the infeasibility test.
            scale = 1.0 / np.maximum(guess, s.min_delta) ** 2
            start = np.clip(guess, lb, ub)
            proj = self._solve_qp(np.diag(scale), -scale * guess, eq, le, lb, ub, start)
            if proj is None:
                return h, rounds, False, lb / base
            h, used = self._optimise(batch, eq, le, lb, proj)
            rounds += used
            ratio = self._limit_ratios(batch, h)
            if np.all(ratio <= 1.0 + s.limit_tolerance):
                limits_ok = True
                break
            bad = ratio > 1.0 + s.limit_tolerance
            if np.all(lb[bad] >= ub[bad]):
                break
            lb = np.where(bad, np.minimum(ub, np.maximum(lb, h * ratio * 1.005)), lb)
            guess = np.maximum(h, lb)
        return h, rounds, limits_ok, lb / base

    def _warm_stretch(self, agents: list[_Agent], warm: TimingResult | None) -> np.ndarray:
        """Per-segment lower-bound factors learnt by the previous solve's limit passes.

        Reusing them saves the passes in steady state; the slow decay lets a factor relax
        again once the geometry no longer needs it.
        """
        parts = []
        for ag in agents:
            prev = warm.stretch.get(ag.name) if warm is not None else None
            if prev is not None and prev.shape == (ag.n,) and np.all(np.isfinite(prev)):
                parts.append(np.maximum(1.0, self.settings.stretch_decay * prev))
            else:
                parts.append(np.ones(ag.n))
        return np.concatenate(parts) if parts else np.zeros(0)

    def _result(
        self,
        agents: list[_Agent],
        h: np.ndarray,
        status: SolveStatus,
        t_start: float,
        rounds: int,
        limits_ok: bool,
        message: str,
        stretch: np.ndarray | None = None,
    ) -> TimingResult:
        deltas, velocities, arrival, splines, stretches = {}, {}, {}, {}, {}
        for ag in agents:
            hj = h[ag.slice].copy()
            stretches[ag.name] = np.ones(ag.n) if stretch is None else stretch[ag.slice].copy()
            deltas[ag.name] = hj
            arrival[ag.name] = np.cumsum(hj)
            if ag.n:
                spline = self._spline(ag, hj)
                velocities[ag.name] = spline.velocities[1:].copy()
            else:
                spline = _stop_spline(ag, self.settings.min_delta)
                velocities[ag.name] = np.zeros((0, ag.points.shape[1]))
            splines[ag.name] = spline
        cost = self._objective(_Batch(agents), h) if h.size else 0.0
        return TimingResult(
            status=status,
            deltas=deltas,
            velocities=velocities,
            arrival=arrival,
            splines=splines,
            solve_time=time.perf_counter() - t_start,
            iterations=rounds,
            cost=cost,
            limits_ok=limits_ok,
            message=message,
            stretch=stretches,
        )

    def solve(
        self,
        paths: Sequence[AgentPath],
        constraints: Sequence[TimingConstraint] = (),
        warm: TimingResult | None = None,
    ) -> TimingResult:
        """Time every agent's path; see the module docstring for the method.

        Raises SolverError only for malformed input (unknown agent, index out of range,
        inconsistent shapes). Infeasible constraints give status INFEASIBLE with the timing
        each agent would have on its own (finite, limits respected, inter-agent constraints
        ignored).
        """
        t_start = time.perf_counter()
        agents = self._prepare(paths)
        total = sum(ag.n for ag in agents)
        eq, le = self._constraint_rows(agents, constraints, total)
        if total == 0:
            return self._result(agents, np.zeros(0), SolveStatus.SOLVED, t_start, 0, True, "")
        h, rounds, limits_ok, stretch = self._run(agents, eq, le, warm)
        if h is None:
            log.debug("timing constraints infeasible; returning unconstrained per-agent timing")
            empty = np.zeros((0, total))
            h, more, limits_ok, stretch = self._run(agents, empty, empty, warm)
            rounds += more
            if h is None:
                lb = self._lower_bounds(agents)
                return self._result(
                    agents, lb, SolveStatus.FAILED, t_start, rounds, False, "QP failed"
                )
            return self._result(
                agents,
                h,
                SolveStatus.INFEASIBLE,
                t_start,
                rounds,
                limits_ok,
                "timing constraints are infeasible; inter-agent constraints ignored",
                stretch,
            )
        status = SolveStatus.SOLVED if limits_ok else SolveStatus.SOLVED_INACCURATE
        message = "" if limits_ok else "speed/acceleration limits not met within limit_passes"
        return self._result(agents, h, status, t_start, rounds, limits_ok, message, stretch)
