"""Shared pytest options: ``--update-golden`` rewrites the golden files instead of failing.

Golden files (tests/golden/*.json) are regenerated only through this flag, never by hand:
``pytest tests/test_golden.py --update-golden``, then review the diff before committing.
"""

from __future__ import annotations

import os
from pathlib import Path

# single-threaded BLAS, as the CLI runs it (gocmpc_cli/__init__.py): closed-loop runs are
# then bit-for-bit reproducible
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# the CLI's and benchmarks' default clock is the honest one, on which a run depends on how
# fast the machine is; the suite runs frozen unless a test asks for a clock itself
os.environ["GOCMPC_CLOCK"] = "frozen"

import pytest  # noqa: E402

# Closed-loop episodes, PyBullet runs and long randomized searches (fuzzing, round trips of
# random specs): most of the suite's time. `-m "not slow"` leaves them out for a fast
# development loop (under 2 minutes on 2 cores); CI (the README's command) runs everything.
# A test elsewhere that runs an episode or a long search carries @pytest.mark.slow itself.
SLOW_MODULES = {
    "test_task_families.py", "test_pybullet_episode.py", "test_pybullet_pour.py",
    "test_pybullet_cloth.py", "test_ur5e_lab_run.py", "test_rekep_pybullet.py",
}


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "slow: closed-loop episodes, PyBullet runs, long "
                                       "randomized searches "
                                       "(deselect with -m 'not slow')")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.name in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--update-golden", action="store_true", default=False,
                     help="rewrite tests/golden/*.json from the current compiler output")


@pytest.fixture
def update_golden(request: pytest.FixtureRequest) -> bool:
    """True when the run was asked to rewrite golden files."""
    return bool(request.config.getoption("--update-golden"))


_EPISODES: dict[tuple[str, int, float], object] = {}


@pytest.fixture(scope="session")
def kinematic_episode():
    """``episode(spec, seed, time_limit=40.0)``: the run of the spec file ``spec`` in a fresh
    kinematic world (frozen clock, synchronous planners, the spec's own settings), made once
    per session. Several files check different things of the same run (a paper task's
    success and its completions, a std action alone and its one-stage hand-over); each
    such run costs 2-10 s. The result is shared: read it, never change it."""
    from gocmpc.backends.kinematic import KinematicWorld
    from gocmpc.ir.compile import compile_spec
    from gocmpc.mpc.runner import run_episode
    from gocmpc.spec.loader import load_spec

    def episode(spec: Path, seed: int, time_limit: float = 40.0):
        key = (str(Path(spec).resolve()), seed, time_limit)
        if key not in _EPISODES:
            goc = compile_spec(load_spec(Path(spec)))
            _EPISODES[key] = (goc, run_episode(goc, KinematicWorld(), seed=seed,
                                               time_limit=time_limit))
        return _EPISODES[key]

    return episode
