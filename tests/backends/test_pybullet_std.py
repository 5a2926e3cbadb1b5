"""The standard library in PyBullet, collisions on (issue 15): the one-stage handover (both
ways round), the two-arm block plan and a pour beside a pick-and-place (motion only: no liquid), seeds 0-1 (the mirrored hand-over and the pour: seed 0; more seeds: ``python benchmarks/std_library.py --world
pybullet``). The kinematic twins are tests/mpc/test_std_library.py."""

from __future__ import annotations

from pathlib import Path

import pytest

from gocmpc.backends.pybullet import PyBulletBackend
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import load_spec

pytestmark = pytest.mark.slow

STD = Path(__file__).resolve().parents[2] / "specs" / "std"


#: the one-stage hand-overs and their (giver, taker): left to right, and right to left, where
#: the taker is the arm declared first (PyBullet's grippers once acted in that order)
HANDOVERS = {"handover": ("left", "right"), "handover_mirrored": ("right", "left")}


#: the mirrored hand-over (it dropped the bar at every seed before the fix) and the pour
#: (13 s an episode) at seed 0 only, for the suite's time budget; seeds 0-4:
#: benchmarks/std_library.py --world pybullet
CASES = [(t, s) for t in ("handover", "two_arm_blocks") for s in (0, 1)] + \
    [("handover_mirrored", 0), ("two_arm_pour", 0)]


@pytest.mark.parametrize(("task", "seed"), CASES)
def test_std_plan_succeeds_in_pybullet(task: str, seed: int):
    goc = compile_spec(load_spec(STD / f"{task}.yaml"))
    r = run_episode(goc, PyBulletBackend(), seed=seed, time_limit=40.0)
    assert r.success, f"{task} seed {seed}: {r.reason}"
    assert r.path_violations == []
    if task in HANDOVERS:
        giver, taker = HANDOVERS[task]
        # one stage: the giver's release and the taker's grasp at the same instant, and the
        # taker keeps the bar (a dropped bar re-opens the hand-over)
        (at,) = [e.time for e in r.events if e.kind == "complete" and e.node == "give.exchange"]
        kinds = {(e.kind, e.agent) for e in r.events if e.time == at}
        assert {("release", giver), ("grasp", taker)} <= kinds
        assert not any(e.kind == "reopen" for e in r.events)
