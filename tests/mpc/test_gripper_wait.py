"""An agent waits for its gripper: after a close (or open) is sent it holds where it is
until the observation says the gripper got there, as a real gripper that takes several
cycles to close needs (the UR5e backend). The simulated worlds report the new state at
once, so there nothing waits (benchmarks/compare_commits.py: identical runs)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import load_spec

pytestmark = pytest.mark.slow

SPEC = Path(__file__).resolve().parents[2] / "specs" / "std" / "pick_place.yaml"
LAG = 6  # observations before a gripper reports its new state


class SlowGripperWorld(KinematicWorld):
    """The kinematic world whose grippers report a change only ``LAG`` observations after
    it was commanded (the object is attached at once: only the report lags)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._reported: dict[str, bool] = {}
        self._since: dict[str, int] = {}

    def observe(self):
        obs = super().observe()
        agents = dict(obs.agents)
        for name, st in obs.agents.items():
            real = bool(st.gripper_closed)
            shown = self._reported.setdefault(name, real)
            if real != shown:
                self._since[name] = self._since.get(name, 0) + 1
                if self._since[name] > LAG:
                    self._reported[name], self._since[name] = real, 0
            agents[name] = dataclasses.replace(st, gripper_closed=self._reported[name])
        return dataclasses.replace(obs, agents=agents)


def test_an_arm_holds_still_until_its_gripper_reports_the_close():
    goc = compile_spec(load_spec(SPEC))
    tool: list[np.ndarray] = []
    grasp_cycle: list[int] = []
    shown: list[bool] = []

    def on_cycle(obs, res):
        tool.append(np.array(obs.agents["left"].position))
        shown.append(bool(obs.agents["left"].gripper_closed))
        if any(e.kind == "grasp" for e in res.events):
            grasp_cycle.append(len(tool) - 1)

    r = run_episode(goc, SlowGripperWorld(), seed=0, on_cycle=on_cycle)
    assert r.success, r.reason
    (k,) = grasp_cycle
    # the close goes out at cycle k; the report comes LAG + 1 observations later, and until
    # then the arm does not follow its plan sideways (the carry to the target). Vertically
    # the block's clearance rows lift what it now holds off the table, as they do at once
    # in a run without the wait.
    first = next(i for i in range(k, len(shown)) if shown[i])
    assert first - k >= LAG
    drift = max(np.linalg.norm(tool[i][:2] - tool[k + 1][:2]) for i in range(k + 1, first + 1))
    assert drift < 0.001, f"moved {drift * 1e3:.1f} mm sideways while the gripper was closing"
    # and once the gripper reports it holds, the arm carries the block on
    assert np.linalg.norm(tool[min(first + 10, len(tool) - 1)][:2] - tool[first][:2]) > 0.02
