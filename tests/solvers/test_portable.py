"""proxsuite's build: the portable one, whose results do not depend on memory layout."""

from __future__ import annotations

import numpy as np

from gocmpc.solvers import portable
from gocmpc.solvers.horizon import _PROXQP


def _shifted(a: np.ndarray, off: int) -> np.ndarray:
    """A copy of ``a`` starting ``off`` floats into a fresh buffer (another alignment)."""
    buf = np.empty(a.size + 8)
    v = buf[off:off + a.size].reshape(a.shape)
    v[...] = a
    return v


def test_the_portable_build_is_loaded():
    assert portable.build() == portable.PORTABLE and portable.reproducible()


def test_dense_qp_results_do_not_depend_on_where_the_data_is():
    # with the AVX2 build, 60 solves of this QP gave two different bit patterns of x
    rng = np.random.default_rng(0)
    n, m = 37, 20
    a = rng.standard_normal((n, n))
    h, g = a @ a.T + np.eye(n), rng.standard_normal(n)
    c, lo, hi = rng.standard_normal((m, n)), -np.ones(m), np.ones(m)
    results, keep = set(), []
    for trial in range(60):
        off = trial % 4
        keep.append(np.empty(trial * 7 + 1))  # move later allocations around the heap
        qp = _PROXQP.dense.QP(n, 0, m)
        qp.settings.eps_abs = 1e-9
        qp.settings.verbose = False
        qp.init(_shifted(h, off), _shifted(g, off), None, None, _shifted(c, off), lo, hi)
        qp.solve()
        results.add(np.asarray(qp.results.x).tobytes())
    assert len(results) == 1
