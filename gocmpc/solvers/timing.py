"""Solving the agent-spline timing problem (:mod:`gocmpc.problem.timing`, which states it)
by sequential quadratic programming on its reduced cost.

Each round solves one proxsuite QP in delta (linear cost + the reduced cost's quadratic
model with its Hessian clipped to be positive definite, the timing constraints, and a ratio
trust region ``[delta/2, 2 delta]``) followed by a backtracking line search, so every
iterate satisfies the linear constraints exactly (to the QP tolerance).

The problem's lower bounds on delta are necessary conditions only. After the rounds the
splines are checked against the exact per-segment speed and acceleration maxima; violating
segments get a raised lower bound and the solve is repeated (the equality constraints stay
exact because every repeat goes through the same constrained QP).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse

from gocmpc.ir.settings import TimingSettings

# the value types are the problem's; re-exported so that callers of the solver need one import
from gocmpc.problem.timing import (  # noqa: F401
    AgentPath,
    SegmentBatch,
    TimingAgent,
    TimingConstraint,
    constraint_rows,
    knot_velocities,
    lower_bounds,
    objective,
    timing_agents,
)
from gocmpc.solvers.qp import QpProblem, QpSettings, QpWorkspaces
from gocmpc.solvers.spline import (
    CubicHermiteSpline,
    hermite_coefficients,
    segment_max_accel,
    segment_max_speed,
)
from gocmpc.solvers.status import SolveStatus

log = logging.getLogger(__name__)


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


def _stop_spline(ag: TimingAgent, min_delta: float) -> CubicHermiteSpline:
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

    # ----------------------------------------------------------------- warm start
    def _initial_guess(
        self, agents: list[TimingAgent], lb: np.ndarray, warm: TimingResult | None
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
    def _objective(self, batch: SegmentBatch, h: np.ndarray) -> float:
        return objective(batch, h, self.settings)

    def _model(self, batch: SegmentBatch, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
        batch: SegmentBatch,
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
    def _limit_ratios(batch: SegmentBatch, h: np.ndarray) -> np.ndarray:
        """Per real segment (S,), the factor by which its exact peak speed or acceleration
        exceeds the agent's limit (a start faster than the limit is not chased)."""
        padded = batch.pad(h)
        vel, _ = batch.velocities(padded)
        r, c = batch.rows, batch.cols
        hv = padded[r, c]
        b0, b1 = vel[r, c], vel[r, c + 1]
        quad, cubic = hermite_coefficients(batch.dp[r, c], b0, b1, hv)
        r_speed = segment_max_speed(b0, quad, cubic, hv) / batch.vmax[r]
        r_accel = np.sqrt(segment_max_accel(quad, cubic, hv) / batch.amax[r])
        return np.maximum(r_speed, r_accel)

    @staticmethod
    def _spline(ag: TimingAgent, h: np.ndarray) -> CubicHermiteSpline:
        vel, _ = knot_velocities(ag, h)
        times = np.concatenate([[0.0], np.cumsum(h)])
        return CubicHermiteSpline(times, ag.points, vel)

    def _run(
        self,
        agents: list[TimingAgent],
        eq: np.ndarray,
        le: np.ndarray,
        warm: TimingResult | None,
    ) -> tuple[np.ndarray | None, int, bool, np.ndarray]:
        """Feasible, optimised deltas (or None if infeasible), rounds, limits met, stretch."""
        s = self.settings
        batch = SegmentBatch(agents)
        base = lower_bounds(agents, self.settings)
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

    def _warm_stretch(self, agents: list[TimingAgent], warm: TimingResult | None) -> np.ndarray:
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
        agents: list[TimingAgent],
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
        cost = self._objective(SegmentBatch(agents), h) if h.size else 0.0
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
        agents = timing_agents(paths)
        total = sum(ag.n for ag in agents)
        eq, le = constraint_rows(agents, constraints, total)
        if total == 0:
            return self._result(agents, np.zeros(0), SolveStatus.SOLVED, t_start, 0, True, "")
        h, rounds, limits_ok, stretch = self._run(agents, eq, le, warm)
        if h is None:
            log.debug("timing constraints infeasible; returning unconstrained per-agent timing")
            empty = np.zeros((0, total))
            h, more, limits_ok, stretch = self._run(agents, empty, empty, warm)
            rounds += more
            if h is None:
                lb = lower_bounds(agents, self.settings)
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
