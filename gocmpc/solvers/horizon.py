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

If the hard QP is infeasible (a start outside the box, agents already too close), a second
QP with heavily penalised slacks on the position-type constraints (box, reach, pairs) is
solved and reported as SOLVED_INACCURATE; if that fails too, a braking plan is returned with
status FAILED. Inactive agents are held at x0 exactly (their limits are not imposed; other
agents still keep their distance from them). Results are always finite.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np
import proxsuite

from gocmpc.errors import SolverError
from gocmpc.solvers.status import SolveStatus, from_proxqp

log = logging.getLogger(__name__)

_PROXQP = proxsuite.proxqp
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


@dataclass(frozen=True)
class HorizonWeights:
    """Cost weights: tracking on |x - ref|^2 (1/m^2), smoothness on |a|^2 (s^4/m^2)."""

    tracking: float = 1.0
    smoothness: float = 1e-4


@dataclass(frozen=True)
class HorizonResult:
    """Plan for steps 1..H: positions (M, H, d) at t = k dt and velocities (M, H, d) over
    ``[(k-1) dt, k dt]``; ``max_violation`` is the largest position-type constraint
    violation of the plan (m, > 0 only when relaxed or failed)."""

    status: SolveStatus
    positions: np.ndarray
    velocities: np.ndarray
    solve_time: float
    iterations: int
    max_violation: float = 0.0
    message: str = ""


def _difference_matrix(steps: int) -> np.ndarray:
    """(H, H) first difference with x_0 removed: (D z)_k = z_k - z_{k-1}, (D z)_0 = z_0."""
    return np.eye(steps) - np.eye(steps, k=-1)


class HorizonProblem:
    """The horizon QP for a fixed number of agents, axes, steps and dt; build once.

    The proxsuite workspaces (hard and relaxed) are allocated here; every ``solve`` only
    updates vectors and the linearised rows, and warm-starts from the previous plan.
    ``slack_weight`` (1/m^2) prices the relaxed QP's slacks: 1e4 keeps proxsuite well
    conditioned (1e6 often failed to converge) while a 1 cm violation still costs as much
    as 1 m of tracking error. ``max_iter`` caps the hard QP (an infeasible one that the
    start screen misses runs to the cap before the relaxed QP is tried).
    """

    def __init__(
        self,
        n_agents: int,
        dim: int,
        steps: int,
        dt: float,
        *,
        slack_weight: float = 1e4,
        max_iter: int = 200,
        relaxed_max_iter: int = 1000,
        eps_abs: float = 1e-7,
    ):
        if n_agents < 1 or dim < 3 or steps < 1 or not dt > 0.0:
            raise SolverError(
                f"horizon needs n_agents >= 1, dim >= 3, steps >= 1, dt > 0; got "
                f"{n_agents}, {dim}, {steps}, {dt}"
            )
        self.n_agents, self.dim, self.steps, self.dt = n_agents, dim, steps, float(dt)
        self.slack_weight = float(slack_weight)
        m, h, d = n_agents, steps, dim
        self.n_z = m * h * d
        self.pairs = [(i, j) for i in range(m) for j in range(i + 1, m)]
        self.n_reach = m * h
        self.n_pair = len(self.pairs) * h
        self.n_box = m * h * 3
        diff = _difference_matrix(h)
        # Velocity and acceleration as linear maps of z (plus offsets from x0, v0).
        self._vel = np.kron(np.eye(m), np.kron(diff, np.eye(d))) / self.dt
        self._acc = np.kron(np.eye(m), np.kron(diff @ diff, np.eye(d))) / self.dt**2
        idx = np.arange(self.n_z).reshape(m, h, d)
        self._pos_index = idx[:, :, :3].reshape(-1)  # z entries that are Cartesian positions
        n_rows = 2 * self.n_z + self.n_reach + self.n_pair
        self._hard = _PROXQP.dense.QP(self.n_z, 0, n_rows, True)
        n_relaxed = self.n_z + self.n_box + self.n_reach + self.n_pair
        self._relaxed = _PROXQP.dense.QP(n_relaxed, 0, n_rows + self.n_box, True)
        for qp, cap in ((self._hard, max_iter), (self._relaxed, relaxed_max_iter)):
            qp.settings.eps_abs = eps_abs
            qp.settings.eps_rel = 0.0
            qp.settings.max_iter = cap
            qp.settings.initial_guess = _PROXQP.InitialGuess.WARM_START
            qp.settings.verbose = False
        self._initialised = {"hard": False, "relaxed": False}
        self._previous: np.ndarray | None = None  # (M, H, d) last plan
        self._weights: HorizonWeights | None = None
        self._hess: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the previous plan (next solve is cold)."""
        self._previous = None

    # ------------------------------------------------------------------ checks
    def _check(self, name: str, value: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
        arr = np.asarray(value, dtype=float)
        if arr.shape != shape:
            raise SolverError(f"horizon {name} has shape {arr.shape}, expected {shape}")
        if np.any(np.isnan(arr)):
            raise SolverError(f"horizon {name} contains NaN")
        return arr

    # ------------------------------------------------------------------ building blocks
    def _hessian(self, weights: HorizonWeights) -> np.ndarray:
        if self._hess is None or weights != self._weights:
            self._hess = 2.0 * weights.tracking * np.eye(self.n_z) + 2.0 * (
                weights.smoothness * (self._acc.T @ self._acc)
            )
            self._weights = weights
        return self._hess

    def _offsets(self, x0: np.ndarray, v0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Constant parts of velocity and acceleration (both (n_z,)) from x0 and v0."""
        m, h, d = self.n_agents, self.steps, self.dim
        v_off = np.zeros((m, h, d))
        v_off[:, 0] = -x0 / self.dt
        a_off = np.zeros((m, h, d))
        a_off[:, 0] = -x0 / self.dt**2 - v0 / self.dt
        if h > 1:
            a_off[:, 1] = x0 / self.dt**2
        return v_off.reshape(-1), a_off.reshape(-1)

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

    def _linear_rows(
        self,
        x0: np.ndarray,
        reference: np.ndarray,
        limits: HorizonLimits,
        active: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Reach rows (n_reach, n_z) with upper bounds, pair rows (n_pair, n_z) with lower
        bounds, and the per-row flags saying which rows are in force."""
        m, h, d = self.n_agents, self.steps, self.dim
        plan = self._previous if self._previous is not None else np.repeat(x0[:, None], h, 1)
        plan_pos = plan[:, :, :3]
        ref_pos = reference[:, :, :3]
        idx = np.arange(self.n_z).reshape(m, h, d)

        reach = np.zeros((self.n_reach, self.n_z))
        reach_u = np.full(self.n_reach, np.inf)
        reach_on = np.zeros(self.n_reach, dtype=bool)
        if limits.reach_centres is not None and limits.reach_radii is not None:
            centres = self._check("reach_centres", limits.reach_centres, (m, 3))
            radii = self._check("reach_radii", limits.reach_radii, (m,))
            normal = self._unit(ref_pos - centres[:, None], plan_pos - centres[:, None])
            for i in range(m):
                if not active[i] or not math.isfinite(radii[i]):
                    continue
                for k in range(h):
                    nk = normal[i, k]
                    if not np.any(nk):
                        continue
                    row = i * h + k
                    reach[row, idx[i, k, :3]] = nk
                    reach_u[row] = radii[i] + nk @ centres[i]
                    reach_on[row] = True

        pair = np.zeros((self.n_pair, self.n_z))
        pair_l = np.full(self.n_pair, -np.inf)
        pair_on = np.zeros(self.n_pair, dtype=bool)
        dmin = float(limits.min_distance)
        if dmin > 0.0:
            for p, (i, j) in enumerate(self.pairs):
                if not (active[i] or active[j]):
                    continue
                sep = plan_pos[i] - plan_pos[j]
                fallback = np.broadcast_to(x0[i, :3] - x0[j, :3], sep.shape)
                normal = self._unit(sep, self._unit(ref_pos[i] - ref_pos[j], fallback))
                normal = np.where(np.any(normal, axis=1, keepdims=True), normal, [1.0, 0, 0])
                for k in range(h):
                    row = p * h + k
                    pair[row, idx[i, k, :3]] = normal[k]
                    pair[row, idx[j, k, :3]] = -normal[k]
                    pair_l[row] = dmin
                    pair_on[row] = True
        return reach, reach_u, reach_on, pair, pair_l, pair_on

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
        lower = self._check("lower", limits.lower, (m, 3))
        upper = self._check("upper", limits.upper, (m, 3))
        if np.any(lower > upper):
            raise SolverError("horizon workspace box has lower > upper")

        # Inactive agents track and are pinned to their start.
        reference = np.where(active[:, None, None], reference, x0[:, None, :])
        if self._previous is not None and not np.all(np.isfinite(self._previous)):
            self._previous = None

        hess = self._hessian(weights)
        v_off, a_off = self._offsets(x0, v0)
        grad = -2.0 * weights.tracking * reference.reshape(-1) + 2.0 * weights.smoothness * (
            self._acc.T @ a_off
        )
        speed, accel = self._axis_limits(limits, v0, active)
        speed, accel = speed.reshape(-1), accel.reshape(-1)
        reach, reach_u, reach_on, pair, pair_l, pair_on = self._linear_rows(
            x0, reference, limits, active
        )

        # Box on z: workspace for active positions, x0 for inactive agents, free angles.
        box_lo = np.full((m, h, d), -np.inf)
        box_hi = np.full((m, h, d), np.inf)
        box_lo[:, :, :3] = lower[:, None]
        box_hi[:, :, :3] = upper[:, None]
        pinned = np.broadcast_to(x0[:, None, :], (m, h, d))
        box_lo[~active] = pinned[~active]
        box_hi[~active] = pinned[~active]
        box_lo, box_hi = box_lo.reshape(-1), box_hi.reshape(-1)

        c_rows = np.vstack([self._vel, self._acc, reach, pair])
        c_lo = np.concatenate(
            [-speed - v_off, -accel - a_off, np.full(self.n_reach, -np.inf), pair_l]
        )
        c_hi = np.concatenate([speed - v_off, accel - a_off, reach_u, np.full(self.n_pair, np.inf)])

        warm = self._warm_start(x0)
        start_ok = self._start_feasible(
            x0, v0, limits, lower, upper, active, reach, reach_u, pair, pair_l
        )
        status, z, iters, message = SolveStatus.FAILED, None, 0, ""
        if start_ok:
            z, iters = self._solve_hard(hess, grad, c_rows, c_lo, c_hi, box_lo, box_hi, warm)
            if z is not None:
                status = SolveStatus.SOLVED
        if z is None:
            z, more = self._solve_relaxed(
                hess, grad, c_rows, c_lo, c_hi, box_lo, box_hi, active, warm
            )
            iters += more
            if z is not None:
                status = SolveStatus.SOLVED_INACCURATE
                message = "position-type constraints relaxed with slack"
        if z is None:
            log.warning("horizon QP failed; returning a braking plan")
            positions, velocities = self._braking_plan(x0, v0, limits, active)
            self._previous = None
            status, message = SolveStatus.FAILED, "QP failed; braking plan"
        else:
            positions = z.reshape(m, h, d)
            positions = np.where(active[:, None, None], positions, x0[:, None, :])
            velocities = self._velocities(x0, positions)
            self._previous = positions.copy()
        violation = self._violation(positions, lower, upper, active, reach, reach_u, pair, pair_l)
        return HorizonResult(
            status=status,
            positions=positions,
            velocities=velocities,
            solve_time=time.perf_counter() - t_start,
            iterations=iters,
            max_violation=violation,
            message=message,
        )

    def _warm_start(self, x0: np.ndarray) -> np.ndarray:
        if self._previous is None:
            return np.repeat(x0[:, None], self.steps, 1).reshape(-1)
        shifted = np.concatenate([self._previous[:, 1:], self._previous[:, -1:]], axis=1)
        return shifted.reshape(-1)

    def _start_feasible(
        self, x0, v0, limits, lower, upper, active, reach, reach_u, pair, pair_l
    ) -> bool:
        """Cheap screen for the common infeasible cases, which would burn the iteration cap.

        The box test is exact: box, speed and acceleration bounds separate per axis, and
        braking each axis at its full per-axis deceleration minimises its excursion, so if
        that brake leaves the box within the horizon nothing stays inside.
        """
        held = np.repeat(x0[:, None], self.steps, 1).reshape(-1)
        first = slice(0, None, self.steps)  # rows of step 1 of each agent / pair
        pos = x0[:, :3]
        k = np.arange(1, self.steps + 1)[None, :, None]
        decel = (np.asarray(limits.max_accel, dtype=float) / _SQRT3)[:, None, None]
        speed = np.maximum(0.0, np.abs(v0[:, None, :3]) - k * self.dt * decel)
        brake = pos[:, None] + np.sign(v0[:, None, :3]) * np.cumsum(speed, axis=1) * self.dt
        reach_pts = np.concatenate([pos[:, None], brake], axis=1)
        outside = (reach_pts < lower[:, None] - 1e-9) | (reach_pts > upper[:, None] + 1e-9)
        if np.any(active[:, None, None] & outside):
            return False
        if np.any(reach[first] @ held > reach_u[first] + 1e-9):
            return False
        return not np.any(pair[first] @ held < pair_l[first] - 1e-9)

    def _accept(self, qp, c_rows, c_lo, c_hi, box_lo, box_hi, n_z) -> np.ndarray | None:
        status = from_proxqp(qp.results.info.status)
        x = np.asarray(qp.results.x, dtype=float)
        if status is not SolveStatus.SOLVED or not np.all(np.isfinite(x)):
            return None
        cx = c_rows @ x
        tol = 1e-5
        if np.any(cx < c_lo - tol) or np.any(cx > c_hi + tol):
            return None
        if np.any(x < box_lo - tol) or np.any(x > box_hi + tol):
            return None
        return x[:n_z].copy()

    def _solve_hard(self, hess, grad, c_rows, c_lo, c_hi, box_lo, box_hi, warm):
        qp = self._hard
        if not self._initialised["hard"]:
            qp.init(hess, grad, None, None, c_rows, c_lo, c_hi, box_lo, box_hi)
            self._initialised["hard"] = True
        else:
            qp.update(hess, grad, None, None, c_rows, c_lo, c_hi, box_lo, box_hi)
        qp.solve(warm, None, None)
        z = self._accept(qp, c_rows, c_lo, c_hi, box_lo, box_hi, self.n_z)
        return z, int(qp.results.info.iter)

    def _solve_relaxed(self, hess, grad, c_rows, c_lo, c_hi, box_lo, box_hi, active, warm):
        n_z, n_box, n_r, n_p = self.n_z, self.n_box, self.n_reach, self.n_pair
        n_s = n_box + n_r + n_p
        n = n_z + n_s
        big_h = np.zeros((n, n))
        big_h[:n_z, :n_z] = hess
        big_h[n_z:, n_z:] = self.slack_weight * np.eye(n_s)
        big_g = np.concatenate([grad, np.zeros(n_s)])
        n_vel = 2 * n_z
        # Rows: speed and accel (hard), reach + s, pair + s, workspace box + s.
        rows = np.zeros((n_vel + n_r + n_p + n_box, n))
        rows[: n_vel + n_r + n_p, :n_z] = c_rows
        rows[n_vel : n_vel + n_r, n_z + n_box : n_z + n_box + n_r] = np.eye(n_r)
        rows[n_vel + n_r : n_vel + n_r + n_p, n_z + n_box + n_r :] = np.eye(n_p)
        box_rows = rows[n_vel + n_r + n_p :]
        box_rows[np.arange(n_box), self._pos_index] = 1.0
        box_rows[:, n_z : n_z + n_box] = np.eye(n_box)
        pos_lo, pos_hi = box_lo[self._pos_index], box_hi[self._pos_index]
        moving = np.repeat(active, self.steps * 3)
        lo = np.concatenate([c_lo, np.where(moving, pos_lo, -np.inf)])
        hi = np.concatenate([c_hi, np.where(moving, pos_hi, np.inf)])
        # Box on variables: the active agents' positions moved into rows above; what is left
        # is the pinned inactive agents (kept exact) and free angles and slacks.
        relaxed = np.zeros(n_z, dtype=bool)
        relaxed[self._pos_index] = True
        relaxed &= np.repeat(active, self.steps * self.dim)
        v_lo = np.concatenate([np.where(relaxed, -np.inf, box_lo), np.full(n_s, -np.inf)])
        v_hi = np.concatenate([np.where(relaxed, np.inf, box_hi), np.full(n_s, np.inf)])
        qp = self._relaxed
        if not self._initialised["relaxed"]:
            qp.init(big_h, big_g, None, None, rows, lo, hi, v_lo, v_hi)
            self._initialised["relaxed"] = True
        else:
            qp.update(big_h, big_g, None, None, rows, lo, hi, v_lo, v_hi)
        qp.solve(np.concatenate([warm, np.zeros(n_s)]), None, None)
        z = self._accept(qp, rows, lo, hi, v_lo, v_hi, n_z)
        return z, int(qp.results.info.iter)

    def _velocities(self, x0: np.ndarray, positions: np.ndarray) -> np.ndarray:
        full = np.concatenate([x0[:, None], positions], axis=1)
        return np.diff(full, axis=1) / self.dt

    def _violation(self, positions, lower, upper, active, reach, reach_u, pair, pair_l) -> float:
        z = positions.reshape(-1)
        pos = positions[:, :, :3]
        box = np.maximum(lower[:, None] - pos, pos - upper[:, None]).max(axis=2)
        worst = float(np.max(np.where(active[:, None], box, 0.0), initial=0.0))
        worst = max(worst, float(np.max(reach @ z - reach_u, initial=0.0)))
        worst = max(worst, float(np.max(pair_l - pair @ z, initial=0.0)))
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
