"""Solving the short-horizon QP (:mod:`gocmpc.problem.horizon`, which states it): blocks,
proxsuite, relaxation and the braking fallback.

Decomposition (``decompose=True``, the default). The QP splits exactly into blocks (each
agent's angle axes, and the position axes of each group of agents joined by pair rows: the
problem module's docstring). Solving it:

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
3. the remaining blocks are small QPs (dense by ``dense_solver``, DAQP by default, or
   proxsuite sparse above ``dense_max`` variables; :mod:`gocmpc.solvers.qp`), warm-started
   from the shifted previous plan (the primal only, see ``HorizonProblem._run_qp``);
4. every left-out pair row is checked on the combined plan; a violated one is added (its
   blocks merge) and only the changed blocks are solved again. The final plan is optimal
   for a relaxation (fewer pair rows) and feasible for the full QP, hence optimal for it.

``decompose=False`` solves the whole QP as one block (the reference for the decomposed path).

If a block's hard QP is infeasible (a start outside the box, rows whose recoveries pull one
agent apart; the problem lowers the bounds of rows the start already violates, so those alone
do not make it so), a second QP with heavily penalised slacks on that block's position-type
constraints (box, reach, pairs) is solved (for a dense block with DAQP: the same QP with
those bounds soft, ``HorizonSettings.soft_relaxed``) and the plan is reported as
SOLVED_INACCURATE; if
that fails too, a braking plan is returned with status FAILED. Inactive agents are held at x0
exactly. Results are always finite.
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sparse

from gocmpc.errors import SolverError
from gocmpc.ir.settings import HorizonSettings

# the value types are the problem's; re-exported so that callers of the solver need one import
from gocmpc.problem.horizon import (  # noqa: F401
    Block,
    BuiltBlock,
    HorizonData,
    HorizonLimits,
    HorizonQp,
    HorizonWeights,
    SeparationRows,
    shifted_plan,
)

# (_PROXQP is re-exported: tests/solvers/test_portable.py builds its QPs from it)
from gocmpc.solvers.qp import _PROXQP, QpProblem, QpSettings, QpWorkspaces  # noqa: F401
from gocmpc.solvers.status import SolveStatus

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class HorizonResult:
    """Plan for steps 1..H: positions (M, H, d) at t = k dt and velocities (M, H, d) over
    ``[(k-1) dt, k dt]``; ``max_violation`` is the largest position-type constraint
    violation of the plan (m, > 0 only when relaxed or failed), measured when first read
    (the controller does not: the measurement is for tests and tools, not the cycle).
    ``qp_solves`` counts the QPs solved (blocks whose unconstrained optimum was feasible
    need none)."""

    status: SolveStatus
    positions: np.ndarray
    velocities: np.ndarray
    solve_time: float
    iterations: int
    message: str = ""
    qp_solves: int = 0
    _violation: Callable[[], float] | None = field(default=None, repr=False, compare=False)

    @cached_property
    def max_violation(self) -> float:
        return 0.0 if self._violation is None else self._violation()


class HorizonProblem:
    """The horizon QP's solver for a fixed number of agents, axes, steps and dt; build once.

    It holds the problem (``qp``, a :class:`~gocmpc.problem.horizon.HorizonQp`, whose
    size-only matrices are built once and cached) and the last plan; proxsuite workspaces
    are cached per block (:class:`~gocmpc.solvers.qp.QpWorkspaces`), so consecutive cycles
    with the same blocks only update the data of a dense block and warm-start from the
    shifted plan.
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
        self.qp = HorizonQp(n_agents, dim, steps, dt, settings)
        self.settings = s = self.qp.settings
        self.n_agents, self.dim, self.steps, self.dt = n_agents, dim, steps, self.qp.dt
        self.n_z, self.pairs = self.qp.n_z, self.qp.pairs
        self._previous: np.ndarray | None = None  # (M, H, d) last plan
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
        return shifted_plan(self._previous, x0, self.steps)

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
        x0 = self.qp.check("x0", x0, (m, d))
        v0 = self.qp.check("v0", v0, (m, d))
        reference = self.qp.check("reference", reference, (m, h, d))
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
        data = self.qp.prepare(x0, v0, reference, limits, weights, active, self._previous)

        if self.settings.decompose:
            z, status, iters, solves = self._solve_decomposed(data)
        else:
            on = data.row_on
            block = Block(
                tuple(range(m)), tuple(range(d)),
                tuple(np.flatnonzero(on & (data.row_j >= 0)).tolist()),
                tuple(np.flatnonzero(on & (data.row_j < 0)).tolist()),
            )
            z = data.free.copy()
            status, iters, solves = self._solve_block(data, block, z, use_free=False)
        message = ""
        if status is SolveStatus.FAILED:
            # the caller reports it (the controller: a solver-failure event), not stderr
            log.debug("horizon QP failed; returning a braking plan")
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
            _violation=functools.partial(self.qp.violation, data, positions),
            message=message,
            qp_solves=solves,
        )

    def _solve_decomposed(self, data: HorizonData) -> tuple[np.ndarray, SolveStatus, int, int]:
        """Blocks as in the module docstring; returns the plan (M, H, d), status, QP
        iterations and QP count. FAILED as soon as any block fails."""
        active = data.active
        z = np.where(active[:, None, None], data.free, data.x0[:, None, :])
        data.free_columns = self.qp.column_ok(data, data.free)
        data.free_reach = self.qp.reach_ok(data, data.free)
        iters = solves = 0
        outcome: dict[Block, SolveStatus] = {}

        def run(block: Block) -> bool:
            nonlocal iters, solves
            status, used, count = self._solve_block(data, block, z, use_free=True)
            iters, solves = iters + used, solves + count
            outcome[block] = status
            return status is not SolveStatus.FAILED

        # Every column on its own first: speed, acceleration and (positions) the box. Not the
        # position columns of an agent that a close row already puts in a three-axis block:
        # that block solves them again from the same data (its warm start is the shifted
        # plan, not z), so alone they were wasted QPs, 1.2-2.2 per block solve in block
        # stacking and swap_blocks, in exactly the cycles that make the latency's tail.
        included = self.qp.close_pairs(data)
        blocked = np.zeros(self.n_agents, dtype=bool)
        blocked[data.row_i[included]] = True
        blocked[data.row_j[included & (data.row_j >= 0)]] = True
        broken = ~data.free_columns & active[:, None]
        broken[:, :3] &= ~(blocked & active)[:, None]
        columns = [Block((int(i),), (int(a),)) for i, a in np.argwhere(broken)]
        for block in columns:
            if not run(block):
                return z, SolveStatus.FAILED, iters, solves
        # Then three-axis blocks for agents whose reach rows fail and for groups joined by
        # close pairs, adding violated left-out rows until there are none.
        coupled = np.zeros(self.n_agents, dtype=bool)
        blocks: list[Block] = []
        for _ in range(len(data.row_i) + self.n_agents + 1):
            coupled |= active & ~self.qp.reach_ok(data, z)
            blocks = self.qp.position_blocks(data, included, coupled)
            for block in blocks:
                if block not in outcome and not run(block):
                    return z, SolveStatus.FAILED, iters, solves
            values = self.qp.pair_values(data, z)
            violated = data.row_on & ~included & np.any(values < -self.settings.pair_tol, axis=1)
            reach_broken = active & ~coupled & ~self.qp.reach_ok(data, z)
            if not (np.any(violated) or np.any(reach_broken)):
                break
            included |= violated
        in_blocks = {i for b in blocks for i in b.agents}
        final = blocks + [b for b in columns if b.axes[0] >= 3 or b.agents[0] not in in_blocks]
        relaxed = any(outcome[b] is SolveStatus.SOLVED_INACCURATE for b in final)
        return z, SolveStatus.SOLVED_INACCURATE if relaxed else SolveStatus.SOLVED, iters, solves

    # ------------------------------------------------------------------ one block
    def _solve_block(
        self, data: HorizonData, block: Block, z: np.ndarray, *, use_free: bool
    ) -> tuple[SolveStatus, int, int]:
        """Solve one block and write its plan into z (M, H, d); returns status, QP
        iterations and the number of QPs solved."""
        if use_free and self.qp.free_feasible(data, block):
            var = self.qp.variables(block)
            z.reshape(-1)[var] = data.free.reshape(-1)[var]
            return SolveStatus.SOLVED, 0, 0
        built = self.qp.build(data, block)
        warm = data.warm.reshape(-1)[built.var]
        status, iters, solves, x = SolveStatus.FAILED, 0, 0, None
        if self.qp.start_feasible(data, block, built):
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

        The factorisation (``settings.dense_backend``): for these blocks (many more rows
        than variables) proxsuite's automatic choice is the primal one. On the dense horizon
        QPs of five kinematic episodes (block stacking, pick-and-pour, cloth folding, swap,
        shared tower, seed 0: 1,460 QPs) the primal-dual one took 15-28 % fewer iterations
        and 34-56 % less CPU time, answers within 1e-4 m, none rejected either way
        (``python benchmarks/bench_qp.py --factorisation block_stacking ...``), and the
        paper's tasks kept succeeding with it (70/70 kinematic). Its largest blocks gain
        most: the two-arm 60-variable blocks of swap_blocks took up to 31 ms with the
        automatic choice and 10 ms with it. (It was held back once: the ReKep program
        pen_upright stalled in PyBullet with it. The cause was the program's arccos angle
        bound, which kept IPOPT at its iteration cap whichever plans it was given, and is
        lowered in cosines now: :func:`gocmpc.ir.lower._in_cosines`.)
        """
        key = (relaxed, cap)
        settings = self._qp_settings_made.get(key)
        if settings is None:
            settings = QpSettings(
                eps_abs=self.settings.eps_abs, max_iter=cap,
                max_iter_in=self.settings.max_iter_in,
                eps_primal_inf=(self.settings.relaxed_eps_primal_inf if relaxed
                                else self.settings.eps_primal_inf), duality_gap=True,
                accept_tol=self.settings.accept_tol, dense_backend=self.settings.dense_backend,
                solver=self.settings.dense_solver,
                warm_active_set=self.settings.warm_active_set,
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

    def _solve_hard(self, built: BuiltBlock, warm: np.ndarray) -> tuple[np.ndarray | None, int]:
        return self._run_qp(
            ("hard",) + built.key, built.hess, built.grad, built.rows, built.lo, built.hi,
            built.box_lo, built.box_hi, warm, built.is_sparse, self.settings.max_iter,
        )  # fmt: skip

    def _solve_relaxed(self, built: BuiltBlock, warm: np.ndarray) -> tuple[np.ndarray | None, int]:
        """Slacks on the box of the active positions and on the reach and pair rows."""
        if not built.is_sparse and self.settings.dense_solver == "daqp" and \
                self.settings.soft_relaxed:
            return self._solve_soft(built, warm)
        n = built.var.size
        box_idx = np.flatnonzero(built.position)
        n_box, n_r, n_p = box_idx.size, built.n_reach, built.n_pair
        n_s = n_box + n_r + n_p
        # the slacks more than double a block's size, and what they add is diagonal: the
        # size rule is the relaxed QP's own (a 250-variable relaxed QP of the swap task took
        # 30-140 ms dense, 3-9 ms sparse: benchmarks/bench_qp.py --relaxed)
        is_sparse = built.is_sparse or n + n_s > self.settings.relaxed_dense_max
        hess, rows = _relaxed_matrices(built, box_idx, self.settings.slack_weight, is_sparse)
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
        key = ("relaxed",) + built.key
        x, iters = self._run_qp(
            key, hess, grad, rows, lo, hi, v_lo, v_hi, start, is_sparse,
            self.settings.relaxed_max_iter,
        )  # fmt: skip
        return (None if x is None else x[:n]), iters

    def _solve_soft(self, built: BuiltBlock, warm: np.ndarray) -> tuple[np.ndarray | None, int]:
        """The relaxed QP of a dense block as the hard QP with those bounds soft (DAQP):
        the same optimum as with a slack variable per bound, in the hard QP's size (a
        three-arm block: 90 variables instead of ~300, which went to proxsuite sparse)."""
        soft_rows = np.zeros(built.lo.size, dtype=bool)
        soft_rows[2 * built.var.size:] = True  # the reach and pair rows: not speed, accel
        problem = QpProblem(built.hess, built.grad, built.rows, built.lo, built.hi,
                            box_lo=built.box_lo, box_hi=built.box_hi, soft_box=built.position,
                            soft_rows=soft_rows, soft_weight=self.settings.slack_weight)
        settings = self._qp_settings(True, self.settings.relaxed_max_iter)
        result = self._qps.solve(("soft",) + built.key, problem, settings, warm)
        return result.x, result.iterations

    # ------------------------------------------------------------------ outputs
    def _velocities(self, x0: np.ndarray, positions: np.ndarray) -> np.ndarray:
        full = np.concatenate([x0[:, None], positions], axis=1)
        return np.diff(full, axis=1) / self.dt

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


def _relaxed_matrices(built: BuiltBlock, box_idx: np.ndarray, slack_weight: float,
                      is_sparse: bool) -> tuple:
    """The relaxed QP's Hessian and rows for ``built`` with slacks on the box of the
    positions ``box_idx`` (n_box,) and on the reach and pair rows: variables (x, box slacks,
    row slacks); rows (speed, accel, reach + s, pairs + s, x[box_idx] + s in the box).
    Sparse: CSC, the Hessian its upper triangle, only the nonzero entries, indices sorted;
    dense: full arrays. Assembled from the entries directly: through scipy's block_diag,
    hstack, vstack and a sum the same matrices took ~2.5 ms of a 7 ms relaxed solve of a
    three-arm block (11-block four-arm stacking), in the cycles that make the tail."""
    n = built.var.size
    n_box, n_r, n_p = box_idx.size, built.n_reach, built.n_pair
    n_s = n_box + n_r + n_p
    n_rows = built.lo.size
    n_vel = 2 * n
    # slack columns: the box slacks, then one per reach and pair row
    s_rows = np.arange(n_vel, n_rows)
    box_rows = n_rows + np.arange(n_box)
    shape_r, shape_h = (n_rows + n_box, n + n_s), (n + n_s, n + n_s)
    if not is_sparse:
        hess = np.zeros(shape_h)
        hess[:n, :n] = built.hess
        diag = np.arange(n, n + n_s)
        hess[diag, diag] = slack_weight
        rows = np.zeros(shape_r)
        rows[:n_rows, :n] = built.rows
        rows[box_rows, box_idx] = 1.0
        rows[box_rows, n + np.arange(n_box)] = 1.0
        rows[s_rows, n + n_box + np.arange(n_r + n_p)] = 1.0
        return hess + 0.0, rows + 0.0  # (no negative zeros: the sparse sum had none)
    if built.is_sparse:
        b = built.rows.tocoo()
        br, bc, bv = b.row, b.col, b.data
        h = built.hess.tocoo()  # already the upper triangle
        hr, hc, hv = h.row, h.col, h.data
    else:
        br, bc = np.nonzero(built.rows)
        bv = built.rows[br, bc]
        hr, hc = np.nonzero(np.triu(built.hess))
        hv = built.hess[hr, hc]
    keep = bv != 0.0
    r = np.concatenate([br[keep], box_rows, box_rows, s_rows])
    c = np.concatenate([bc[keep], box_idx, n + np.arange(n_box), n + n_box + np.arange(n_r + n_p)])
    v = np.concatenate([bv[keep], np.ones(2 * n_box + n_r + n_p)])
    keep = hv != 0.0
    diag = np.arange(n, n + n_s)
    hr = np.concatenate([hr[keep], diag])
    hc = np.concatenate([hc[keep], diag])
    hv = np.concatenate([hv[keep], np.full(n_s, float(slack_weight))])
    return _csc(hr, hc, hv, shape_h), _csc(r, c, v, shape_r)


def _csc(r: np.ndarray, c: np.ndarray, v: np.ndarray, shape: tuple[int, int]
         ) -> sparse.csc_matrix:
    """A CSC matrix of distinct entries, row indices sorted within each column."""
    order = np.lexsort((r, c))
    r, c, v = r[order], c[order], v[order]
    indptr = np.zeros(shape[1] + 1, dtype=np.int32)
    np.cumsum(np.bincount(c, minlength=shape[1]), out=indptr[1:])
    return sparse.csc_matrix((v, r.astype(np.int32), indptr), shape=shape)
