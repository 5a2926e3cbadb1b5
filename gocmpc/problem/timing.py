"""The agent-spline timing problem: time deltas and waypoint velocities for per-agent cubic
Hermite splines.

Each agent j starts at ``x0_j`` with velocity ``v0_j`` and passes through its ordered waypoints
``W_j(0..n_j-1)``; segment i (from the previous point to waypoint i) lasts ``delta_j(i)`` s and
the spline has velocity ``V_j(i)`` at waypoint i (``V_j(n_j - 1) = 0``: every agent ends at rest).
A waypoint may also be a *rest* knot in some coordinates (``AgentPath.rest``): the velocity is
zero there in those, as at the last one (a grasp is made at rest; a rotation stops where a
path relation that the rotation moves starts to hold, so that it does not swing through it).
The problem (paper, "Agent Splines Problem") is

    min  time_weight * sum(delta) + accel_weight * sum_j integral |xi_j''|^2 dt
    s.t. min_delta <= delta <= max_delta, delta >= speed/acceleration lower bounds,
         arrival(a, i) <= arrival(b, k)  (kind "le"),  arrival(a, i) == arrival(b, k)  ("eq"),

with ``arrival(j, i) = sum_{m <= i} delta_j(m)``. For one cubic Hermite segment of duration h
from p0 to p1 (``dp = p1 - p0``) with end velocities a, b,

    integral |p''|^2 = 4 (|a|^2 + a.b + |b|^2) / h - 12 (a + b).dp / h^2 + 12 |dp|^2 / h^3,

which is quadratic in the velocities but has 1/h^3 terms, so the problem is not one QP. Its
*reduced* cost ``g(delta) = min_V cost`` is what a solver works on: for fixed deltas the
optimal velocities solve a tridiagonal linear system per coordinate (:func:`knot_velocities`;
the velocity QP has only equality constraints; a rest knot splits its coordinate's system), the envelope theorem gives the gradient of g,
and the Schur complement gives its Hessian (:meth:`SegmentBatch.derivatives`). The arrival
constraints are linear rows on the stacked deltas (:func:`constraint_rows`).

The lower bounds on delta (:func:`lower_bounds`) are necessary conditions only
(``|dp| / v_max`` always, and ``sqrt(2 |dp_R| / a_max)`` over the coordinates R in which a
segment starts or ends at rest); the exact per-segment speed and acceleration maxima are the solver's check
(:mod:`gocmpc.solvers.timing`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from gocmpc.errors import SolverError
from gocmpc.ir.goc import Goc
from gocmpc.ir.settings import TimingSettings
from gocmpc.ir.traversal import node_agents


@dataclass(frozen=True)
class AgentPath:
    """One agent's current state, ordered waypoints (n, d) and limits (m/s, m/s^2).

    ``n = 0`` is allowed: that agent brakes to a stop along its current velocity. ``rest``
    (n, d) or (n,) bool, optional: the coordinates in which the spline is at rest at each
    waypoint (the last waypoint is at rest in all of them whatever it says).
    """

    agent: str
    start_position: np.ndarray
    start_velocity: np.ndarray
    waypoints: np.ndarray
    max_speed: float
    max_accel: float
    rest: np.ndarray | None = None


@dataclass(frozen=True)
class TimingConstraint:
    """``arrival(agent_a, index_a) <= arrival(agent_b, index_b)`` ("le") or ``==`` ("eq")."""

    kind: Literal["le", "eq"]
    agent_a: str
    index_a: int
    agent_b: str
    index_b: int


@dataclass
class TimingAgent:
    """One AgentPath as the problem sees it, with its slice of the stacked delta vector."""

    name: str
    points: np.ndarray  # (n+1, d): start then waypoints
    dp: np.ndarray  # (n, d)
    dist: np.ndarray  # (n,)
    v0: np.ndarray  # (d,)
    vmax: float
    amax: float
    offset: int
    rest: np.ndarray | None = None  # (n, d) bool, the last row all True; None: the last only

    def rest_mask(self) -> np.ndarray:
        """(n, d) bool: the coordinates at rest at each waypoint."""
        if self.rest is not None:
            return self.rest
        mask = np.zeros(self.dp.shape, dtype=bool)
        mask[-1:] = True
        return mask

    @property
    def n(self) -> int:
        return self.dp.shape[0]

    @property
    def slice(self) -> slice:
        return slice(self.offset, self.offset + self.n)


def _solve_knots(inv: np.ndarray, dp: np.ndarray, v0: np.ndarray, free: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The inner knot velocities (M, N - 1, D) of padded inverse durations inv (M, N),
    segments dp (M, N, D) and start velocities v0 (M, D), with ``free`` (M, N - 1, D) the
    knots' free coordinates, and the systems (M, D, N - 1, N - 1), one per coordinate.

    Stationarity in a free V_i gives ``4/h_{i-1} V_{i-1} + (8/h_{i-1} + 8/h_i) V_i + 4/h_i
    V_{i+1} = 12 dp_{i-1}/h_{i-1}^2 + 12 dp_i/h_i^2``; a fixed one (a rest coordinate, a
    padding knot) has an identity row and V_i = 0, which is also why its column can be
    zeroed: it adds nothing to its neighbours' rows."""
    m, n, d = dp.shape
    fr = free.transpose(0, 2, 1)  # (M, D, N - 1)
    both = fr[:, :, :-1] & fr[:, :, 1:]
    system = np.zeros((m, d, n - 1, n - 1))
    k = np.arange(n - 1)
    system[:, :, k, k] = np.where(fr, (8.0 * (inv[:, :-1] + inv[:, 1:]))[:, None, :], 1.0)
    off = np.where(both, 4.0 * inv[:, None, 1:-1], 0.0)
    system[:, :, k[:-1], k[1:]] = off
    system[:, :, k[1:], k[:-1]] = off
    rhs = 12.0 * (dp[:, :-1] * inv[:, :-1, None] ** 2 + dp[:, 1:] * inv[:, 1:, None] ** 2)
    rhs[:, 0] -= 4.0 * inv[:, :1] * v0
    rhs = np.where(free, rhs, 0.0)
    vel = np.linalg.solve(system, rhs.transpose(0, 2, 1)[..., None])[..., 0]
    return vel.transpose(0, 2, 1), system


def knot_velocities(ag: TimingAgent, h: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Acceleration-optimal knot velocities (n+1, d) for durations h (n,), and the systems
    (d, n-1, n-1), one per coordinate (None without inner knots).

    V_0 = v0 and the rest coordinates (the last knot's all) are fixed; the free ones solve
    the tridiagonal system of :func:`_solve_knots`.
    """
    n, d = ag.dp.shape
    vel = np.zeros((n + 1, d))
    vel[0] = ag.v0
    if n < 2:
        return vel, None
    free = ~ag.rest_mask()[:-1]
    inner, system = _solve_knots((1.0 / h)[None], ag.dp[None], ag.v0[None], free[None])
    vel[1:n] = inner[0]
    return vel, system[0]


class SegmentBatch:
    """All agents' segments padded to a common count N and dimension D, for vectorised work.

    Padding segments have dp = 0, h = 1 and zero knot velocities, so they add nothing to the
    cost or its derivatives; padding knots get identity rows in the velocity system.
    ``valid`` (M, N) marks real segments, ``free`` (M, N - 1, D) the free coordinates of the
    real inner knots V_1..V_{n-1} (a rest coordinate is not free);
    ``rows, cols = np.nonzero(valid)`` map the stacked delta vector (agent-major, as the
    agents' offsets) to padded positions.
    """

    def __init__(self, agents: list[TimingAgent]):
        m = len(agents)
        self.counts = np.array([ag.n for ag in agents], dtype=int)
        n = int(self.counts.max(initial=0))
        d = max((ag.dp.shape[1] for ag in agents), default=0)
        self.size = (m, n, d)
        self.valid = np.arange(n)[None, :] < self.counts[:, None]
        self.free = np.zeros((m, max(n - 1, 0), d), dtype=bool)
        self.dp = np.zeros((m, n, d))
        self.v0 = np.zeros((m, d))
        for j, ag in enumerate(agents):
            self.dp[j, : ag.n, : ag.dp.shape[1]] = ag.dp
            self.v0[j, : ag.v0.size] = ag.v0
            if ag.n > 1:
                self.free[j, : ag.n - 1, : ag.dp.shape[1]] = ~ag.rest_mask()[:-1]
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
        (M, D, N - 1, N - 1), one per coordinate (None when no agent has a free knot); see
        ``knot_velocities``."""
        m, n, d = self.size
        vel = np.zeros((m, n + 1, d))
        vel[:, 0] = self.v0
        if n < 2 or not np.any(self.free):
            return vel, None
        vel[:, 1:n], system = _solve_knots(1.0 / h, self.dp, self.v0, self.free)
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
            cross[:, k, k - 1] = np.where(self.free, f_ha[:, 1:], 0.0)
            k = np.arange(0, n - 1)
            cross[:, k, k] = np.where(self.free, f_hb[:, :-1], 0.0)
            # The velocity Hessian is block diagonal per coordinate, so its inverse acts on
            # each coordinate with that coordinate's T^-1.
            solved = np.linalg.solve(system, cross.transpose(0, 3, 2, 1))  # (M, D, N-1, N)
            hess = hess - np.einsum("mkia,mail->mkl", cross, solved)
        return grad, hess


def timing_agents(paths: Sequence[AgentPath]) -> list[TimingAgent]:
    """The agents of a timing problem, their segments numbered in order (SolverError for
    malformed paths)."""
    agents: list[TimingAgent] = []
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
        rest = None
        if path.rest is not None:
            given = np.asarray(path.rest, dtype=bool)
            if given.ndim == 1:
                given = given[:, None]
            try:
                rest = np.broadcast_to(given, dp.shape).copy()
            except ValueError:
                raise SolverError(f"agent {path.agent!r}: rest {given.shape} does not fit "
                                  f"waypoints {wps.shape}") from None
            rest[-1:] = True
        agents.append(
            TimingAgent(path.agent, points, dp, np.linalg.norm(dp, axis=1), v0, vmax, amax, offset,
                        rest)
        )
        offset += dp.shape[0]
    return agents


def constraint_rows(
    agents: list[TimingAgent], constraints: Sequence[TimingConstraint], total: int
) -> tuple[np.ndarray, np.ndarray]:
    """The equality rows (``eq x = 0``) and inequality rows (``le x <= 0``) on the stacked
    deltas (``total`` of them) of the arrival constraints."""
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


def lower_bounds(agents: list[TimingAgent], settings: TimingSettings) -> np.ndarray:
    """The necessary lower bounds on the stacked deltas (module docstring), at most
    ``max_delta``."""
    s = settings
    parts = []
    for ag in agents:
        lb = np.maximum(s.min_delta, ag.dist / ag.vmax)
        if ag.n:
            # over the coordinates at rest at one end, |dp| <= a_max h^2 / 2 (from or to rest)
            end = ag.rest_mask()
            start = np.vstack([np.full((1, ag.dp.shape[1]), bool(np.linalg.norm(ag.v0) <= 1e-9)),
                               end[:-1]])
            reach = np.maximum(np.linalg.norm(np.where(end, ag.dp, 0.0), axis=1),
                               np.linalg.norm(np.where(start, ag.dp, 0.0), axis=1))
            lb = np.maximum(lb, np.sqrt(2.0 * reach / ag.amax))
        parts.append(lb)
    lb = np.concatenate(parts) if parts else np.zeros(0)
    return np.minimum(lb, s.max_delta)


def objective(batch: SegmentBatch, h: np.ndarray, settings: TimingSettings) -> float:
    """The timing cost of the stacked deltas h."""
    s = settings
    padded = batch.pad(h)
    vel, _ = batch.velocities(padded)
    return s.time_weight * float(np.sum(h)) + s.accel_weight * batch.cost(padded, vel)


# --------------------------------------------------- arrival constraints of a plan
# Graph edges between nodes of different agents become ``<=`` arrival constraints; a node with
# several agents becomes ``=`` constraints (they arrive together), and so does a group of nodes
# of different steps that ``order: a = b`` synchronises.

@dataclass(frozen=True)
class ArrivalConstraint:
    """arrival(agent_a, index_a) <= (``le``) or == (``eq``) arrival(agent_b, index_b)."""

    kind: str
    agent_a: str
    index_a: int
    agent_b: str
    index_b: int


def arrival_constraints(goc: Goc, remaining: Iterable[str], assignment: Mapping[str, str],
                        sequences: Mapping[str, list[str]]) -> list[ArrivalConstraint]:
    """The ``<=`` and ``=`` timing constraints among the agents' waypoints.

    ``sequences`` may be shorter than the agents' full paths (a plan up to the next grasp);
    constraints on nodes outside them are left out."""
    rem = set(remaining)
    index = {(a, n): i for a, seq in sequences.items() for i, n in enumerate(seq)}
    out: list[ArrivalConstraint] = []
    sub = goc.graph.subgraph(rem)
    # Same-agent edges are implied by the agent's own (topological) order; every other edge
    # is a constraint, so orderings through a third agent's nodes follow by transitivity.
    for a, b in sub.edges:
        for ja in node_agents(goc, a, assignment):
            for jb in node_agents(goc, b, assignment):
                if ja != jb and (ja, a) in index and (jb, b) in index:
                    out.append(ArrivalConstraint("le", ja, index[ja, a], jb, index[jb, b]))
    for n in sorted(rem):
        agents = [j for j in node_agents(goc, n, assignment) if (j, n) in index]
        for j in agents[1:]:
            out.append(ArrivalConstraint("eq", agents[0], index[agents[0], n], j, index[j, n]))
    # `order: a.x = b.y`: the first agent of each member arrives with the first agent of the
    # group's first member (the members' own agents are tied together above)
    for group in goc.synchronise:
        heads = [(n, j) for n in group if n in rem
                 for j in node_agents(goc, n, assignment)[:1] if (j, n) in index]
        for n, j in heads[1:]:
            n0, j0 = heads[0]
            if j != j0:
                out.append(ArrivalConstraint("eq", j0, index[j0, n0], j, index[j, n]))
    return _dedupe(out)


def _dedupe(cs: list[ArrivalConstraint]) -> list[ArrivalConstraint]:
    seen, out = set(), []
    for c in cs:
        k = (c.kind, c.agent_a, c.index_a, c.agent_b, c.index_b)
        if k not in seen:
            seen.add(k)
            out.append(c)
    return out
