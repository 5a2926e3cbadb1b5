"""Every task family runs to success in the kinematic world, seeds 0-1 (the generated
stacking family seed 0; seeds 0-9 of the
paper's tasks are the benchmark's: `benchmarks/paper_tasks.py --world kinematic --seeds 0-9`,
and `benchmarks/compare_commits.py` checks them run for run; two here keep the suite within
its ten minutes: it took 11.3 min with five (session 9) and 12 with three (session 10))."""

from __future__ import annotations

from pathlib import Path

import pytest

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.families import family_spec

SPECS = Path(__file__).resolve().parents[2] / "specs"
SEEDS = range(2)
_GOCS: dict[str, object] = {}


def _goc(name: str):
    if name not in _GOCS:
        _GOCS[name] = compile_spec(family_spec("stacking", {"blocks": 4, "arms": 2}))
    return _GOCS[name]


# the generated family at one seed: benchmarks/paper_tasks.py --family runs its sizes at 0-4
CASES = [(task, seed) for task in ("block_stacking", "pick_and_pour", "cloth_folding")
         for seed in SEEDS] + [("stacking_4x2", 0)]


@pytest.mark.parametrize(("task", "seed"), CASES)
def test_task_succeeds(task: str, seed: int, kinematic_episode):
    if task == "stacking_4x2":
        goc = _goc(task)
        r = run_episode(goc, KinematicWorld(), seed=seed, time_limit=40)
    else:  # the same runs as other files' (tests/conftest.py)
        goc, r = kinematic_episode(SPECS / f"{task}.yaml", seed)
    assert r.success, f"{task} seed {seed}: {r.reason}"
    assert sum(e.kind == "complete" for e in r.events) >= len(goc.graph)
