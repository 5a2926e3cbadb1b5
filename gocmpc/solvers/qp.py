"""One QP layer for the cycle's two QP families: the horizon blocks and the timing steps.

:meth:`QpWorkspaces.solve` solves

    min  0.5 x'Hx + g'x   s.t.   eq x = eq_rhs,   lo <= rows x <= hi,   box_lo <= x <= box_hi

(:class:`QpProblem`) with the proxsuite settings of a :class:`QpSettings` and returns a
:class:`QpResult`: proxsuite's status as a :class:`~gocmpc.solvers.status.SolveStatus`, its
iterations (all inner ones, ``results.info.iter``), and the solution only if it passes the
acceptance check.

- **Workspaces.** One proxsuite QP object per caller key (the caller knows which QPs repeat:
  a horizon block, a timing problem size), kept while its sizes (n, n_eq, n_in, backend, box)
  stay the same; at most ``max_workspaces`` of them (all are dropped when a new one would
  exceed that, so a long run with ever new blocks does not grow without bound).
- **Dense or sparse.** Dense: ``init`` on a workspace's first solve, ``update`` after (the
  storage is reused). Sparse: ``init`` on every solve, because proxsuite's sparse ``update``
  keeps the sparsity pattern, which the callers' linearised rows do not; the sparse backend
  has no separate box, so finite box bounds become rows (``hess`` is then the upper
  triangle, as that backend reads it).
- **Warm start.** Always from the caller's primal guess; from the key's last accepted duals
  only with ``QpSettings.warm_duals`` (otherwise proxsuite starts its duals at zero:
  ``init``/``update`` clear them). A dense QP with a box takes no guess for the box duals.
- **Acceptance.** proxsuite's status SOLVED (unless ``require_solved`` is off), a finite
  solution, and every equality, row and box bound met within a tolerance.
- **Active set.** With ``QpSettings.solver`` ``"daqp"`` a dense QP goes to DAQP, a dual
  active-set solver made for the small dense QPs of MPC, warm-started from the same primal
  guess (its first active set is the bounds that guess meets), with no workspace to keep;
  a sparse QP still goes to proxsuite. Same acceptance check, status mapped as
  proxsuite's (its "iterations" are active-set changes). Why the horizon uses it:
  :class:`gocmpc.ir.settings.HorizonSettings`. With ``QpSettings.warm_active_set`` a key's
  next DAQP solve of the same sizes starts instead from the active set of its last accepted
  one (the horizon's blocks change little from one cycle to the next), and again from the
  primal guess if that start ends neither solved nor infeasible or is not accepted.

Numerical failure never raises: an unaccepted solve returns ``x = None`` and the caller
decides (the horizon relaxes or brakes, the timing SQP stops its rounds).
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any

import daqp
import numpy as np
import proxsuite
import scipy.sparse as sparse

from gocmpc.errors import SolverError
from gocmpc.solvers.status import SolveStatus, from_proxqp

_PROXQP = proxsuite.proxqp
_DENSE_BACKENDS = {
    "automatic": _PROXQP.dense.DenseBackend.Automatic,
    "primal_dual": _PROXQP.dense.DenseBackend.PrimalDualLDLT,
    "primal": _PROXQP.dense.DenseBackend.PrimalLDLT,
}
_SOLVERS = ("proxsuite", "daqp")
#: DAQP's exit flags: 1 optimal, 2 optimal with soft constraints broken (none are soft
#: here), -1 primal infeasible, -4 its iteration limit; anything else is a failure
_FROM_DAQP = {1: SolveStatus.SOLVED, 2: SolveStatus.SOLVED_INACCURATE,
              -1: SolveStatus.INFEASIBLE, -4: SolveStatus.MAX_ITER}
_DAQP_EQUALITY = 5  # DAQP's "sense" code of an equality row
_DAQP_ACTIVE, _DAQP_LOWER = 1, 2  # its state bits: in the working set, at the lower bound
_DAQP_SOFT = 8  # and: may be broken at a price


@dataclass(frozen=True)
class QpSettings:
    """proxsuite settings and the acceptance rule of one QP family.

    ``eps_abs`` (the problem's units; ``eps_rel`` relative) is proxsuite's stopping
    tolerance; ``max_iter`` caps its outer iterations and ``max_iter_in`` each outer
    iteration's inner ones (default: proxsuite's 1500). ``eps_primal_inf`` is its primal
    infeasibility test (default: proxsuite's 1e-4). ``duality_gap`` adds the duality-gap
    stopping test at ``eps_abs`` (relative 0). ``warm_duals`` starts the duals from the
    key's last accepted solve. A solve is accepted when its status is SOLVED (or any status,
    without ``require_solved``) and no bound is off by more than ``accept_tol``.
    ``dense_backend`` is the factorisation of a dense QP (fixed when its workspace is made):
    ``"automatic"`` (proxsuite's choice by size), ``"primal_dual"`` (the LDLT of the KKT
    matrix over primal and dual variables) or ``"primal"`` (of the primal Hessian with the
    constraints folded in). ``solver`` ``"daqp"`` solves dense QPs with DAQP instead (module
    docstring), its primal tolerance ``eps_abs``, at most ``active_set_max_iter`` active-set
    changes; the proxsuite fields then apply to the sparse ones only. ``warm_active_set``
    starts a DAQP solve from the key's last accepted active set (module docstring).
    """

    eps_abs: float
    max_iter: int
    eps_rel: float = 0.0
    max_iter_in: int = 1500
    eps_primal_inf: float = 1e-4
    duality_gap: bool = False
    warm_duals: bool = False
    accept_tol: float = 1e-6
    require_solved: bool = True
    dense_backend: str = "automatic"
    solver: str = "proxsuite"
    active_set_max_iter: int = 2000
    warm_active_set: bool = False

    def __post_init__(self) -> None:
        if not (self.eps_abs > 0.0 and self.eps_rel >= 0.0 and self.eps_primal_inf > 0.0):
            raise SolverError("QP settings need eps_abs > 0, eps_rel >= 0, eps_primal_inf > 0")
        if self.max_iter < 1 or self.max_iter_in < 1 or not self.accept_tol >= 0.0:
            raise SolverError("QP settings need max_iter, max_iter_in >= 1 and accept_tol >= 0")
        if self.dense_backend not in _DENSE_BACKENDS:
            raise SolverError(f"QP dense_backend must be one of {sorted(_DENSE_BACKENDS)}, "
                              f"got {self.dense_backend!r}")
        if self.solver not in _SOLVERS:
            raise SolverError(f"QP solver must be one of {list(_SOLVERS)}, got {self.solver!r}")
        if self.active_set_max_iter < 1:
            raise SolverError("QP settings need active_set_max_iter >= 1")

    def apply(self, qp: Any) -> None:
        """Write these settings into a proxsuite QP object."""
        s = qp.settings
        s.eps_abs, s.eps_rel = self.eps_abs, self.eps_rel
        s.eps_primal_inf = self.eps_primal_inf
        s.check_duality_gap = self.duality_gap
        if self.duality_gap:
            s.eps_duality_gap_abs, s.eps_duality_gap_rel = self.eps_abs, 0.0
        s.max_iter, s.max_iter_in = self.max_iter, self.max_iter_in
        s.initial_guess = _PROXQP.InitialGuess.WARM_START
        s.verbose = False


@dataclass(frozen=True)
class QpProblem:
    """One QP's data (module docstring). Shapes: hess (n, n), grad (n,), rows (n_in, n),
    lo, hi (n_in,), eq (n_eq, n), eq_rhs (n_eq,), box_lo, box_hi (n,); ``eq``/``box_*`` may
    be None (none). Dense: NumPy arrays; ``is_sparse``: scipy sparse matrices, ``hess`` its
    upper triangle. ``soft_box`` (n,) and ``soft_rows`` (n_in,) bool mark bounds that may be
    broken at a cost of ``0.5 soft_weight s^2`` for a breach ``s`` (dense DAQP only: the
    same QP as one with a slack per soft bound, without the slack variables); the
    acceptance check leaves them out."""

    hess: Any
    grad: np.ndarray
    rows: Any
    lo: np.ndarray
    hi: np.ndarray
    eq: Any = None
    eq_rhs: np.ndarray | None = None
    box_lo: np.ndarray | None = None
    box_hi: np.ndarray | None = None
    is_sparse: bool = False
    soft_box: np.ndarray | None = None
    soft_rows: np.ndarray | None = None
    soft_weight: float = 0.0

    def __post_init__(self) -> None:
        if self.is_soft and not self.soft_weight > 0.0:
            raise SolverError(f"soft bounds need soft_weight > 0, got {self.soft_weight}")

    @property
    def is_soft(self) -> bool:
        return self.soft_box is not None or self.soft_rows is not None

    @property
    def sizes(self) -> tuple[int, int, int, bool, bool]:
        """(n, n_eq, n_in, sparse, has box): what a workspace is built for."""
        n_eq = 0 if self.eq is None else self.eq.shape[0]
        return self.grad.size, n_eq, self.lo.size, self.is_sparse, self.box_lo is not None

    def with_box_as_rows(self) -> QpProblem:
        """The same QP with the finite box bounds as extra rows and no box (sparse only)."""
        if self.box_lo is None:
            return self
        n = self.grad.size
        boxed = np.flatnonzero(np.isfinite(self.box_lo) | np.isfinite(self.box_hi))
        rows, lo, hi = self.rows, self.lo, self.hi
        if boxed.size:
            pick = sparse.csc_matrix(
                (np.ones(boxed.size), (np.arange(boxed.size), boxed)), shape=(boxed.size, n)
            )
            rows = sparse.vstack([rows, pick], format="csc")
            lo = np.concatenate([lo, self.box_lo[boxed]])
            hi = np.concatenate([hi, self.box_hi[boxed]])
        return QpProblem(self.hess, self.grad, rows, lo, hi, self.eq, self.eq_rhs,
                         is_sparse=self.is_sparse)

    def violation(self, x: np.ndarray) -> float:
        """Largest amount by which ``x`` (n,) breaks an equality, row or box bound (the
        problem's units); inf if x is not finite."""
        if not np.all(np.isfinite(x)):
            return float("inf")
        worst = 0.0
        if self.eq is not None and self.eq.shape[0]:
            rhs = 0.0 if self.eq_rhs is None else self.eq_rhs
            worst = float(np.max(np.abs(self.eq @ x - rhs)))
        cx = self.rows @ x
        off = np.maximum(self.lo - cx, cx - self.hi)
        if self.soft_rows is not None:
            off = off[~self.soft_rows]
        worst = max(worst, float(np.max(off, initial=0.0)))
        if self.box_lo is not None:
            box = np.maximum(self.box_lo - x, x - self.box_hi)
            if self.soft_box is not None:
                box = box[~self.soft_box]
            worst = max(worst, float(np.max(box, initial=0.0)))
        return worst


@dataclass(frozen=True)
class QpResult:
    """One solve: proxsuite's status, its ``iterations`` (inner, summed over the outer
    ones: ``results.info.iter``), the largest bound ``violation`` of its answer (inf if not
    finite) and ``x`` (n,), the answer if it was accepted, else None."""

    status: SolveStatus
    x: np.ndarray | None
    iterations: int
    violation: float

    @property
    def accepted(self) -> bool:
        return self.x is not None


@dataclass
class _Workspace:
    """A proxsuite QP kept between solves of one key, with its last accepted duals."""

    qp: Any
    sizes: tuple[int, int, int, bool, bool]
    settings: QpSettings
    initialised: bool = False
    y: np.ndarray | None = None  # (n_eq,) equality duals
    z: np.ndarray | None = None  # (n_in,) row duals, then (n,) box duals for a dense box


class QpWorkspaces:
    """proxsuite QP objects by caller key (module docstring); one per solver instance.

    ``solves`` and ``iterations`` count the QPs solved and their (inner) iterations over the
    instance's life: the work a change saves or costs, counted rather than timed.
    """

    def __init__(self, max_workspaces: int = 256):
        if max_workspaces < 1:
            raise SolverError(f"max_workspaces must be >= 1, got {max_workspaces}")
        self.max_workspaces = max_workspaces
        self._spaces: dict[Hashable, _Workspace] = {}
        # DAQP's last accepted constraint states by key (its "sense" codes: module docstring)
        self._active_sets: dict[Hashable, np.ndarray] = {}
        self.solves = 0
        self.iterations = 0

    def __len__(self) -> int:
        return len(self._spaces)

    def clear(self) -> None:
        """Drop every workspace and active set (the next solve of each key starts afresh)."""
        self._spaces.clear()
        self._active_sets.clear()

    def solve(self, key: Hashable, problem: QpProblem, settings: QpSettings,
              start: np.ndarray, *, tol: float | None = None) -> QpResult:
        """Solve ``problem`` in the workspace of ``key`` from the primal guess ``start``
        (n,); ``tol`` overrides ``settings.accept_tol`` for this solve (a caller whose
        bounds set the scale)."""
        limit = settings.accept_tol if tol is None else tol
        if settings.solver == "daqp" and not problem.is_sparse:
            if not settings.warm_active_set:  # (the horizon's every column: kept lean)
                status, iters, x, _ = _solve_daqp(problem, settings, start, None)
                return self._accept(problem, settings, limit, status, iters, x)
            return self._solve_daqp(key, problem, settings, start, limit)
        if problem.is_soft:
            raise SolverError("soft bounds need a dense QP and the DAQP solver")
        if problem.is_sparse:
            problem = problem.with_box_as_rows()  # checked as rows below, exactly (1.0 x)
        ws = self._workspace(key, problem, settings)
        _load(ws, problem)
        y0, z0 = _dual_guess(ws, problem, settings)
        ws.qp.solve(start, y0, z0)
        out = ws.qp.results
        result = self._accept(problem, settings, limit, from_proxqp(out.info.status),
                              int(out.info.iter), np.asarray(out.x, dtype=float))
        if result.x is not None and settings.warm_duals:
            ws.y = np.asarray(out.y, dtype=float).copy()
            ws.z = np.asarray(out.z, dtype=float).copy()
        return result

    def _solve_daqp(self, key: Hashable, problem: QpProblem, settings: QpSettings,
                    start: np.ndarray, limit: float) -> QpResult:
        """One DAQP solve, from the key's last active set if it has one of these sizes
        (and ``settings.warm_active_set``), else, or if that start fails, from ``start``."""
        last = self._active_sets.get(key) if settings.warm_active_set else None
        result = None
        if last is not None and last.size == _daqp_size(problem):
            status, iters, x, lam = _solve_daqp(problem, settings, None, last)
            result = self._accept(problem, settings, limit, status, iters, x)
            if not (result.accepted or status is SolveStatus.INFEASIBLE):
                result = None  # counted, and its iterations too: they were spent
        if result is None:
            status, iters, x, lam = _solve_daqp(problem, settings, start, None)
            result = self._accept(problem, settings, limit, status, iters, x)
        if settings.warm_active_set:
            if result.accepted:
                if key not in self._active_sets and \
                        len(self._active_sets) >= self.max_workspaces:
                    self._active_sets.clear()
                self._active_sets[key] = _active_sense(problem, lam)
            else:
                self._active_sets.pop(key, None)
        return result

    def _accept(self, problem: QpProblem, settings: QpSettings, limit: float,
                status: SolveStatus, iters: int, x: np.ndarray) -> QpResult:
        """Count the solve and check its answer (module docstring: acceptance)."""
        self.solves += 1
        self.iterations += iters
        violation = problem.violation(x)
        ok = (status is SolveStatus.SOLVED or not settings.require_solved) and violation <= limit
        if not ok:
            return QpResult(status, None, iters, violation)
        return QpResult(status, x.copy(), iters, violation)

    def _workspace(self, key: Hashable, problem: QpProblem, settings: QpSettings) -> _Workspace:
        sizes = problem.sizes
        ws = self._spaces.get(key)
        if ws is None or ws.sizes != sizes or \
                ws.settings.dense_backend != settings.dense_backend:
            if len(self._spaces) >= self.max_workspaces:
                self._spaces.clear()
            n, n_eq, n_in, is_sparse, box = sizes
            if is_sparse:
                qp = _PROXQP.sparse.QP(n, n_eq, n_in)
            else:
                qp = _PROXQP.dense.QP(n, n_eq, n_in, box, _PROXQP.dense.HessianType.Dense,
                                      _DENSE_BACKENDS[settings.dense_backend])
            settings.apply(qp)
            ws = _Workspace(qp, sizes, settings)
            self._spaces[key] = ws
        elif ws.settings is not settings and ws.settings != settings:
            settings.apply(ws.qp)
            ws.settings = settings
        return ws


def _dual_guess(ws: _Workspace, p: QpProblem, settings: QpSettings
                ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The duals to pass to ``solve`` (None: proxsuite's, zero after ``init``/``update``).

    A dense QP with a box holds (n_in + n,) duals, but proxsuite 0.8's ``solve`` takes only
    (n_in,) and then loses the box part, so those are written into its results instead.
    """
    if not settings.warm_duals:
        return None, None
    n_eq, n_in = p.sizes[1:3]
    if p.box_lo is not None and not p.is_sparse:
        if ws.z is not None:
            ws.qp.results.z[:] = ws.z
            if n_eq:
                ws.qp.results.y[:] = ws.y
        return None, None
    return (ws.y if ws.y is not None else np.zeros(n_eq),
            ws.z if ws.z is not None else np.zeros(n_in))


def _daqp_size(p: QpProblem) -> int:
    """DAQP's number of constraints for ``p``: the simple bounds, the rows, the equalities."""
    n_eq = 0 if p.eq is None else p.eq.shape[0]
    return p.grad.size + p.lo.size + n_eq


def _active_sense(p: QpProblem, lam: np.ndarray) -> np.ndarray:
    """DAQP's constraint states that start a solve from the active set of multipliers
    ``lam`` (one per constraint): active where nonzero, at the lower bound where negative,
    the equalities as such."""
    sense = _base_sense(p)
    on = (lam != 0.0) & (sense != _DAQP_EQUALITY)
    sense[on] |= _DAQP_ACTIVE | np.where(lam[on] < 0.0, _DAQP_LOWER, 0)
    return sense


def _base_sense(p: QpProblem) -> np.ndarray:
    """DAQP's constraint states of ``p`` before a solve: inequality, soft or equality."""
    n, n_in = p.grad.size, p.lo.size
    sense = np.zeros(_daqp_size(p), dtype=np.intc)
    if p.soft_box is not None:
        sense[:n][p.soft_box] = _DAQP_SOFT
    if p.soft_rows is not None:
        sense[n:n + n_in][p.soft_rows] = _DAQP_SOFT
    sense[n + n_in:] = _DAQP_EQUALITY
    return sense


def _solve_daqp(p: QpProblem, settings: QpSettings, start: np.ndarray | None,
                sense: np.ndarray | None) -> tuple[SolveStatus, int, np.ndarray, np.ndarray]:
    """One dense QP by DAQP: its box as simple bounds, then the rows, then the equalities
    (``lo = hi``, sense "equality"), from the primal guess ``start`` (the constraints it
    meets) or from the constraint states ``sense`` (:func:`_active_sense`); returns status,
    active-set iterations, x (n,) and the multipliers (one per constraint)."""
    n = p.grad.size
    blocks = [p.rows]
    upper = [p.hi]
    lower = [p.lo]
    if p.eq is not None and p.eq.shape[0]:
        rhs = np.zeros(p.eq.shape[0]) if p.eq_rhs is None else p.eq_rhs
        blocks.append(p.eq)
        upper.append(rhs)
        lower.append(rhs)
    box_hi = np.full(n, np.inf) if p.box_hi is None else p.box_hi
    box_lo = np.full(n, -np.inf) if p.box_lo is None else p.box_lo
    rows = np.ascontiguousarray(np.vstack(blocks), dtype=float)
    upper = np.concatenate([box_hi, *upper])
    lower = np.concatenate([box_lo, *lower])
    # (a given one is copied: DAQP writes its final states into it)
    sense = sense.copy() if sense is not None else _base_sense(p)
    guess = None if start is None else np.asarray(start, dtype=float)
    hess, grad = np.ascontiguousarray(p.hess, dtype=float), np.asarray(p.grad, dtype=float)
    if not p.is_soft:
        x, _, flag, info = daqp.solve(
            hess, grad, rows, upper, lower, sense, primal_tol=settings.eps_abs,
            iter_limit=settings.active_set_max_iter, primal_start=guess)
        status = _FROM_DAQP.get(int(flag), SolveStatus.FAILED)
    else:
        # The model's own weights per bound act on the bound as given; daqp.solve's one
        # rho_soft acts on DAQP's normalised rows, so a breach would cost by its row's scale
        model = daqp.Model()
        model.setup(hess, grad, rows, upper, lower, sense, primal_start=guess)
        model.settings = {"primal_tol": settings.eps_abs,
                          "iter_limit": settings.active_set_max_iter}
        rho = np.full(upper.size, 1.0 / p.soft_weight)
        model.soft_weights(rho_l=rho, rho_u=rho)
        x, _, flag, info = model.solve()
        # 2: optimal with soft bounds broken, what a soft QP is for
        status = SolveStatus.SOLVED if int(flag) == 2 else \
            _FROM_DAQP.get(int(flag), SolveStatus.FAILED)
    return status, int(info["iterations"]), np.asarray(x, dtype=float), \
        np.asarray(info["lam"], dtype=float)


def _load(ws: _Workspace, p: QpProblem) -> None:
    """Give the workspace this solve's data: ``init`` or ``update`` (module docstring)."""
    args = [p.hess, p.grad, p.eq, p.eq_rhs, p.rows, p.lo, p.hi]
    if p.box_lo is not None:
        args += [p.box_lo, p.box_hi]
    if p.is_sparse or not ws.initialised:
        ws.qp.init(*args)
        ws.initialised = True
    else:
        ws.qp.update(*args)
