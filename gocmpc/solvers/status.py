"""The status every gocmpc solver reports, and the mapping from proxsuite's status codes.

Solvers never raise on a numerical failure: they return a result carrying one of these values
and finite data, and the control loop decides what a failure means (hold, brake, backtrack).
"""

from __future__ import annotations

import enum

import proxsuite


class SolveStatus(enum.Enum):
    """Outcome of one solve.

    SOLVED: converged within tolerance. SOLVED_INACCURATE: a usable answer that relaxes
    something (slack on constraints, a limit not fully met, a loose tolerance).
    INFEASIBLE: the constraints cannot all hold; the result holds a finite fallback.
    MAX_ITER: the iteration budget ran out. FAILED: anything else (the data is a fallback).
    """

    SOLVED = "solved"
    SOLVED_INACCURATE = "solved_inaccurate"
    INFEASIBLE = "infeasible"
    MAX_ITER = "max_iter"
    FAILED = "failed"

    @property
    def usable(self) -> bool:
        """True when the returned data is an actual solution (possibly relaxed)."""
        return self in (SolveStatus.SOLVED, SolveStatus.SOLVED_INACCURATE)


_PROXQP = proxsuite.proxqp.QPSolverOutput
_FROM_PROXQP = {
    _PROXQP.PROXQP_SOLVED: SolveStatus.SOLVED,
    _PROXQP.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: SolveStatus.SOLVED_INACCURATE,
    _PROXQP.PROXQP_PRIMAL_INFEASIBLE: SolveStatus.INFEASIBLE,
    _PROXQP.PROXQP_DUAL_INFEASIBLE: SolveStatus.INFEASIBLE,
    _PROXQP.PROXQP_MAX_ITER_REACHED: SolveStatus.MAX_ITER,
    _PROXQP.PROXQP_NOT_RUN: SolveStatus.FAILED,
}


def from_proxqp(status: object) -> SolveStatus:
    """Map ``qp.results.info.status`` (a ``proxsuite.proxqp.QPSolverOutput``) to a SolveStatus.

    Unknown values (a newer proxsuite) map to FAILED rather than raising.
    """
    return _FROM_PROXQP.get(status, SolveStatus.FAILED)  # type: ignore[call-overload]
