"""The QP layer: proxsuite workspaces by key, dense and sparse, warm starts, acceptance; DAQP."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sparse

from gocmpc.errors import SolverError
from gocmpc.solvers.qp import QpProblem, QpSettings, QpWorkspaces
from gocmpc.solvers.status import SolveStatus

SETTINGS = QpSettings(eps_abs=1e-9, max_iter=200, accept_tol=1e-7)


def _problem(seed: int, n: int = 12, m: int = 8, box: float = 0.3) -> QpProblem:
    """A strictly convex QP whose box binds (the unconstrained optimum lies outside it)."""
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((n, n))
    rows = rng.standard_normal((m, n))
    return QpProblem(a @ a.T + np.eye(n), 3.0 * rng.standard_normal(n), rows,
                     -np.ones(m), np.ones(m), box_lo=np.full(n, -box), box_hi=np.full(n, box))


def _as_sparse(p: QpProblem) -> QpProblem:
    return QpProblem(sparse.csc_matrix(np.triu(p.hess)), p.grad, sparse.csc_matrix(p.rows),
                     p.lo, p.hi, box_lo=p.box_lo, box_hi=p.box_hi, is_sparse=True)


def test_a_solve_meets_its_bounds_and_reports_its_work():
    qps = QpWorkspaces()
    p = _problem(0)
    r = qps.solve("a", p, SETTINGS, np.zeros(12))
    assert r.accepted and r.status is SolveStatus.SOLVED and r.iterations > 0
    assert r.violation <= 1e-7 and np.max(np.abs(r.x)) == pytest.approx(0.3)  # the box binds
    assert (qps.solves, qps.iterations, len(qps)) == (1, r.iterations, 1)


def test_sparse_with_its_box_as_rows_matches_dense():
    p = _problem(1)
    dense = QpWorkspaces().solve("a", p, SETTINGS, np.zeros(12))
    sparse_ = QpWorkspaces().solve("a", _as_sparse(p), SETTINGS, np.zeros(12))
    np.testing.assert_allclose(sparse_.x, dense.x, atol=1e-6)
    assert _as_sparse(p).with_box_as_rows().lo.size == 8 + 12


def test_an_updated_workspace_answers_as_a_fresh_one():
    qps = QpWorkspaces()
    qps.solve("a", _problem(2), SETTINGS, np.zeros(12))
    again = qps.solve("a", _problem(3), SETTINGS, np.zeros(12))  # update, same sizes
    fresh = QpWorkspaces().solve("a", _problem(3), SETTINGS, np.zeros(12))
    # (not bit for bit: an update keeps the first data's preconditioner)
    assert again.accepted and again.violation <= 1e-7
    np.testing.assert_allclose(again.x, fresh.x, atol=1e-7)


def test_new_sizes_rebuild_the_workspace_and_the_bound_drops_all():
    qps = QpWorkspaces(max_workspaces=2)
    qps.solve("a", _problem(0), SETTINGS, np.zeros(12))
    r = qps.solve("a", _problem(0, n=7, m=3), SETTINGS, np.zeros(7))  # same key, new sizes
    assert r.accepted and r.x.shape == (7,)
    qps.solve("b", _problem(0), SETTINGS, np.zeros(12))
    assert len(qps) == 2
    qps.solve("c", _problem(0), SETTINGS, np.zeros(12))
    assert len(qps) == 1  # full: the others were dropped before "c" was added


def test_warm_duals_save_iterations_on_a_repeated_qp_with_a_box():
    # proxsuite's solve() would lose a dense box's duals; the layer writes them back itself
    p = _problem(4)
    work = {}
    for warm in (False, True):
        qps = QpWorkspaces()
        settings = QpSettings(eps_abs=1e-9, max_iter=200, accept_tol=1e-7, warm_duals=warm)
        first = qps.solve("a", p, settings, np.zeros(12))
        second = qps.solve("a", p, settings, first.x)
        np.testing.assert_allclose(second.x, first.x, atol=1e-7)
        work[warm] = second.iterations
    assert work[True] < work[False]


def test_an_unsolved_or_violating_answer_is_not_accepted():
    p = _problem(5)
    capped = QpSettings(eps_abs=1e-12, max_iter=1, max_iter_in=1, accept_tol=1e-7)
    r = QpWorkspaces().solve("a", p, capped, np.zeros(12))
    assert r.status is SolveStatus.MAX_ITER and not r.accepted and r.x is None
    # the same answer passes when any status is accepted and the tolerance is loose enough
    loose = QpSettings(eps_abs=1e-12, max_iter=1, max_iter_in=1, accept_tol=1e-7,
                       require_solved=False)
    r2 = QpWorkspaces().solve("a", p, loose, np.zeros(12), tol=r.violation + 1.0)
    assert r2.accepted and r2.status is SolveStatus.MAX_ITER
    assert not QpWorkspaces().solve("a", p, loose, np.zeros(12), tol=r.violation / 2).accepted


def test_equality_rows_hold():
    p = _problem(6)
    eq = np.ones((1, 12))
    with_eq = QpProblem(p.hess, p.grad, p.rows, p.lo, p.hi, eq, np.array([0.5]),
                        p.box_lo, p.box_hi)
    r = QpWorkspaces().solve("a", with_eq, SETTINGS, np.zeros(12))
    assert r.accepted and abs(float(np.sum(r.x)) - 0.5) <= 1e-7


def test_bad_settings_raise_solver_error():
    with pytest.raises(SolverError):
        QpSettings(eps_abs=0.0, max_iter=10)
    with pytest.raises(SolverError):
        QpSettings(eps_abs=1e-9, max_iter=0)
    with pytest.raises(SolverError):
        QpWorkspaces(max_workspaces=0)
    with pytest.raises(SolverError, match="dense_backend"):
        QpSettings(eps_abs=1e-9, max_iter=10, dense_backend="cholesky")


@pytest.mark.parametrize("backend", ["primal_dual", "primal"])
def test_each_dense_factorisation_gives_the_same_answer(backend: str):
    import dataclasses

    p = _problem(5, n=10, m=40)  # many rows per variable, like a horizon block
    reference = QpWorkspaces().solve("a", p, SETTINGS, np.zeros(10))
    qps = QpWorkspaces()
    chosen = dataclasses.replace(SETTINGS, dense_backend=backend)
    r = qps.solve("a", p, chosen, np.zeros(10))
    assert r.accepted and r.violation <= 1e-7
    np.testing.assert_allclose(r.x, reference.x, atol=1e-6)
    # a key solved with another factorisation gets a new workspace, not the old one
    again = qps.solve("a", p, SETTINGS, np.zeros(10))
    assert again.accepted and len(qps) == 1
    assert qps._spaces["a"].settings.dense_backend == "automatic"
    np.testing.assert_allclose(again.x, reference.x, atol=1e-6)


DAQP = dataclasses.replace(SETTINGS, solver="daqp")


@pytest.mark.parametrize("seed", range(4))
def test_daqp_answers_as_proxsuite_and_keeps_no_workspace(seed):
    p = _problem(seed)
    ref = QpWorkspaces().solve("a", p, SETTINGS, np.zeros(12))
    qps = QpWorkspaces()
    r = qps.solve("a", p, DAQP, np.zeros(12))
    assert r.accepted and r.status is SolveStatus.SOLVED and r.violation <= 1e-7
    np.testing.assert_allclose(r.x, ref.x, atol=1e-6)
    assert (qps.solves, len(qps)) == (1, 0)
    # warm from its own answer the active set is right at once
    again = qps.solve("a", p, DAQP, r.x)
    assert again.iterations <= 1 and np.allclose(again.x, r.x, atol=1e-9)


def test_daqp_holds_equalities_and_reports_an_infeasible_qp():
    p = _problem(5)
    eq = np.ones((1, 12))
    r = QpWorkspaces().solve("a", dataclasses.replace(p, eq=eq, eq_rhs=np.array([0.4])),
                             DAQP, np.zeros(12))
    assert r.accepted and float((eq @ r.x)[0]) == pytest.approx(0.4, abs=1e-9)
    # the first row forced above 2 inside a box that keeps it below 0.3 * sum |row|
    bad = dataclasses.replace(p, lo=np.concatenate([[10.0], p.lo[1:]]),
                              hi=np.concatenate([[np.inf], p.hi[1:]]))
    r = QpWorkspaces().solve("a", bad, DAQP, np.zeros(12))
    assert not r.accepted and r.status is SolveStatus.INFEASIBLE


def test_a_sparse_qp_goes_to_proxsuite_whatever_the_dense_solver():
    p = _as_sparse(_problem(6))
    qps = QpWorkspaces()
    r = qps.solve("a", p, DAQP, np.zeros(12))
    assert r.accepted and len(qps) == 1  # a proxsuite workspace was made


def test_an_unknown_solver_is_refused():
    with pytest.raises(SolverError, match="solver"):
        QpSettings(eps_abs=1e-9, max_iter=10, solver="osqp")


WARM = dataclasses.replace(DAQP, warm_active_set=True)


def _nearby(p: QpProblem, seed: int, scale: float = 0.02) -> QpProblem:
    """``p`` with its gradient and row bounds moved a little, as from one cycle to the next."""
    rng = np.random.default_rng(seed)
    return dataclasses.replace(p, grad=p.grad + scale * rng.standard_normal(p.grad.size),
                               lo=p.lo + scale * rng.standard_normal(p.lo.size),
                               hi=p.hi + scale * rng.standard_normal(p.hi.size))


@pytest.mark.parametrize("seed", range(4))
def test_a_warm_active_set_gives_the_cold_answer_in_fewer_iterations(seed):
    p = _problem(seed, n=20, m=60, box=0.2)  # many active bounds and rows
    qps = QpWorkspaces()
    first = qps.solve("a", p, WARM, np.zeros(20))
    assert first.accepted
    nxt = _nearby(p, seed + 10)
    cold = QpWorkspaces().solve("a", nxt, WARM, np.zeros(20))  # no active set for "a" yet
    warm = qps.solve("a", nxt, WARM, np.zeros(20))
    assert cold.accepted and warm.accepted
    np.testing.assert_allclose(warm.x, cold.x, atol=1e-10)
    assert warm.iterations < cold.iterations
    # without the setting the same workspaces solve it from the guess, as the cold one
    again = qps.solve("a", nxt, DAQP, np.zeros(20))
    assert again.iterations == cold.iterations


def test_a_warm_active_set_is_kept_by_key_and_sizes():
    p = _problem(1, n=20, m=60, box=0.2)
    qps = QpWorkspaces()
    assert qps.solve("a", p, WARM, np.zeros(20)).accepted
    assert len(qps) == 0 and set(qps._active_sets) == {"a"}  # no proxsuite workspace
    # another key, or other sizes under the same key, start from the guess
    cold = QpWorkspaces().solve("b", p, WARM, np.zeros(20))
    assert qps.solve("b", p, WARM, np.zeros(20)).iterations == cold.iterations
    bigger = _problem(1, n=20, m=61, box=0.2)
    fresh = QpWorkspaces().solve("a", bigger, WARM, np.zeros(20))
    assert qps.solve("a", bigger, WARM, np.zeros(20)).iterations == fresh.iterations
    qps.clear()
    assert not qps._active_sets


def test_an_infeasible_solve_forgets_the_active_set():
    p = _problem(5)
    qps = QpWorkspaces()
    assert qps.solve("a", p, WARM, np.zeros(12)).accepted
    bad = dataclasses.replace(p, lo=np.concatenate([[10.0], p.lo[1:]]),
                              hi=np.concatenate([[np.inf], p.hi[1:]]))
    r = qps.solve("a", bad, WARM, np.zeros(12))
    assert not r.accepted and r.status is SolveStatus.INFEASIBLE and "a" not in qps._active_sets


def test_equalities_stay_equalities_in_a_warm_start():
    p = dataclasses.replace(_problem(5, n=20, m=60, box=0.2), eq=np.ones((1, 20)),
                            eq_rhs=np.array([0.4]))
    qps = QpWorkspaces()
    assert qps.solve("a", p, WARM, np.zeros(20)).accepted
    nxt = dataclasses.replace(_nearby(p, 3), eq_rhs=np.array([-0.3]))
    r = qps.solve("a", nxt, WARM, np.zeros(20))
    assert r.accepted and float(np.sum(r.x)) == pytest.approx(-0.3, abs=1e-9)
    np.testing.assert_allclose(r.x, QpWorkspaces().solve("a", nxt, DAQP, np.zeros(20)).x,
                               atol=1e-10)


def _recorded(data, tag: str) -> tuple[QpProblem, np.ndarray]:
    shape = tuple(data[f"{tag}_shape"])
    rows = np.zeros(shape)
    rows[data[f"{tag}_rows_r"], data[f"{tag}_rows_c"]] = data[f"{tag}_rows_v"]
    p = QpProblem(data[f"{tag}_hess"], data[f"{tag}_grad"], rows, data[f"{tag}_lo"],
                  data[f"{tag}_hi"], box_lo=data[f"{tag}_box_lo"], box_hi=data[f"{tag}_box_hi"])
    return p, data[f"{tag}_start"]


def test_a_recorded_horizon_block_warm_from_the_last_cycle_gives_the_cold_answer():
    """Two consecutive cycles' QPs of one three-arm block (90 variables, 430 rows) of
    kinematic 11-block four-arm stacking, seed 0: from the first's active set the second
    takes 13 DAQP iterations instead of 104, to the same plan."""
    from pathlib import Path

    data = np.load(Path(__file__).parent / "data" / "stacking_11x4_block_pair.npz")
    first, start_1 = _recorded(data, "first")
    second, start_2 = _recorded(data, "second")
    settings = dataclasses.replace(DAQP, eps_abs=float(data["eps_abs"]),
                                   accept_tol=float(data["accept_tol"]), warm_active_set=True)
    cold = QpWorkspaces().solve("block", second, settings, start_2)
    qps = QpWorkspaces()
    assert qps.solve("block", first, settings, start_1).accepted
    warm = qps.solve("block", second, settings, start_2)
    assert cold.accepted and warm.accepted
    np.testing.assert_allclose(warm.x, cold.x, atol=1e-12)
    assert warm.iterations < cold.iterations / 4


def test_soft_bounds_give_the_optimum_of_the_qp_with_a_slack_per_bound():
    rng = np.random.default_rng(1)
    n, m, w = 20, 40, 1e4
    a = rng.standard_normal((n, n))
    hess, grad, rows = a @ a.T + np.eye(n), 5.0 * rng.standard_normal(n), \
        rng.standard_normal((m, n))
    lo, hi = rng.standard_normal(m) + 1.5, np.full(m, np.inf)  # no x meets them all
    lo[:5] = -5.0
    soft_rows = np.arange(m) >= 5
    soft_box = np.arange(n) < 12
    box = np.full(n, 0.3)
    soft = QpProblem(hess, grad, rows, lo, hi, box_lo=-box, box_hi=box, soft_box=soft_box,
                     soft_rows=soft_rows, soft_weight=w)
    # the same with the slacks as variables: x, box slacks, row slacks
    nb, nr = int(soft_box.sum()), int(soft_rows.sum())
    big = np.zeros((n + nb + nr, n + nb + nr))
    big[:n, :n] = hess
    big[n:, n:] = w * np.eye(nb + nr)
    cons = np.zeros((m + nb, n + nb + nr))
    cons[:m, :n] = rows
    cons[np.flatnonzero(soft_rows), n + nb + np.arange(nr)] = 1.0
    cons[m + np.arange(nb), np.flatnonzero(soft_box)] = 1.0
    cons[m + np.arange(nb), n + np.arange(nb)] = 1.0
    free = np.full(nb + nr, np.inf)
    v_hi = np.concatenate([np.where(soft_box, np.inf, box), free])
    slack = QpProblem(big, np.concatenate([grad, np.zeros(nb + nr)]), cons,
                      np.concatenate([lo, -box[soft_box]]), np.concatenate([hi, box[soft_box]]),
                      box_lo=-v_hi, box_hi=v_hi)
    ref = QpWorkspaces().solve("a", slack, DAQP, np.zeros(n + nb + nr))
    qps = QpWorkspaces()
    r = qps.solve("a", soft, WARM, np.zeros(n))
    assert ref.accepted and r.accepted and r.status is SolveStatus.SOLVED
    np.testing.assert_allclose(r.x, ref.x[:n], atol=1e-9)
    assert np.max(np.abs(r.x[~soft_box])) <= 0.3 + 1e-9  # the hard bounds hold
    assert np.any(rows[soft_rows] @ r.x < lo[soft_rows] - 1e-3)  # soft ones are broken
    # warm from its own active set (soft states kept) the same answer at once
    again = qps.solve("a", soft, WARM, np.zeros(n))
    assert again.iterations <= 1
    np.testing.assert_allclose(again.x, r.x, atol=1e-10)
    with pytest.raises(SolverError, match="DAQP"):
        QpWorkspaces().solve("a", soft, SETTINGS, np.zeros(n))
    with pytest.raises(SolverError, match="soft_weight"):
        dataclasses.replace(soft, soft_weight=0.0)
