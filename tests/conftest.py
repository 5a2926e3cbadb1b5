"""Shared pytest options: ``--update-golden`` rewrites the golden files instead of failing.

Golden files (tests/golden/*.json) are regenerated only through this flag, never by hand:
``pytest tests/test_golden.py --update-golden``, then review the diff before committing.
"""

from __future__ import annotations

import os

# single-threaded BLAS, as the CLI runs it (gocmpc_cli/__init__.py): closed-loop runs are
# then bit-for-bit reproducible
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import pytest  # noqa: E402


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--update-golden", action="store_true", default=False,
                     help="rewrite tests/golden/*.json from the current compiler output")


@pytest.fixture
def update_golden(request: pytest.FixtureRequest) -> bool:
    """True when the run was asked to rewrite golden files."""
    return bool(request.config.getoption("--update-golden"))
