"""When a run has stalled: agents that stand, for long enough, not holding a dwell, and, with
planners beside the tracker, across enough new plans. Counted in cycles and plans, never in
seconds of the machine."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import load_spec

SPECS = Path(__file__).resolve().parents[2] / "specs"


class CreepingWorld(KinematicWorld):
    """Arms that are jammed: between two commands (one cycle, however long it lasts) an
    agent moves at most ``creep`` m towards where it is sent, and never turns."""

    def __init__(self, creep: float = 0.0):
        super().__init__()
        self.creep = creep

    def start(self, scene):
        obs = super().start(scene)
        self._hold()
        return obs

    def command(self, commands) -> None:
        self._hold()
        super().command(commands)

    def _hold(self) -> None:
        self._anchor = {n: (a.position.copy(), a.angles.copy()) for n, a in self.agents.items()}

    def advance(self, duration: float) -> None:
        super().advance(duration)
        for n, a in self.agents.items():
            p, q = self._anchor[n]
            step = a.position - p
            dist = float(np.linalg.norm(step))
            if dist > self.creep:
                a.position = p + step * (self.creep / dist)
            a.angles = q.copy()


@pytest.fixture(scope="module")
def stacking():
    goc = compile_spec(load_spec(SPECS / "block_stacking.yaml"))
    run = dataclasses.replace(goc.settings.run, stall_factor=2, max_infeasible_cycles=20)
    return dataclasses.replace(goc, settings=dataclasses.replace(goc.settings, run=run))


@pytest.mark.slow
def test_a_stall_waits_for_new_plans_when_the_planners_are_slow(stacking):
    # the planners starved (a loaded machine): a jammed run still stalls, but only after
    # `stall_plans` new plans came and none helped, not after 40 cycles of a plan that a
    # planner has not had time to replace (a slowed pass takes 3 s: 40 cycles of the honest
    # clock hold one or two of them, and the two fast passes of the start)
    def slow():
        slow.calls += 1
        if slow.calls > 2:
            time.sleep(3.0)
    slow.calls = 0
    run = dataclasses.replace(stacking.settings.run, stall_plans=5)
    goc = dataclasses.replace(stacking, settings=dataclasses.replace(stacking.settings, run=run))
    adopted = []
    r = run_episode(goc, CreepingWorld(), time_limit=40.0, clock="honest",
                    planners="thread", plan_hook=slow,
                    on_cycle=lambda o, c: adopted.append(bool(c.adopted)))
    assert r.reason.startswith("no progress for 40 cycles"), r.reason
    # nothing ever completes, and the arms never move: the stretch is the run
    assert sum(adopted) >= 5


@pytest.mark.slow
def test_a_dwell_longer_than_the_stall_window_is_not_a_stall(tmp_path):
    # a pour held tipped for 3 s stands still for 60 cycles on purpose: the stall test's 40
    # cycles ended it (in PyBullet a 2 s dwell already, with the cycles before it began)
    text = (SPECS / "pick_and_pour.yaml").read_text()
    assert "dwell: 2.0" in text
    path = tmp_path / "long_pour.yaml"
    path.write_text(text.replace("dwell: 2.0", "dwell: 3.0"))
    goc = compile_spec(load_spec(path))
    run = dataclasses.replace(goc.settings.run, stall_factor=2, max_infeasible_cycles=20)
    goc = dataclasses.replace(goc, settings=dataclasses.replace(goc.settings, run=run))
    r = run_episode(goc, KinematicWorld(), time_limit=30.0)
    assert r.success, r.reason


# Trial 13's probe p2c: far is disabled 1 s in, with its TCP over blue, and stays there; the
# arm that takes its block over is held off far's wrist by collision avoidance, and dithered
# on the spot until the time limit.
BLOCKED_BY_DISABLED = """
task: tower_blocked_by_a_disabled_arm
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
  far:   {kind: ur5e, base: [1.0, 0.0, 0.0, 0.0, 0.0, 3.14159], start: [0.75, 0.0, 0.30]}
objects:
  red:   {shape: box, size: [0.05, 0.05, 0.05], position: [[0.36, 0.42], [-0.32, -0.26], 0.025]}
  green: {shape: box, size: [0.05, 0.05, 0.05], position: [[0.36, 0.42], [0.26, 0.32], 0.025]}
  blue:  {shape: box, size: [0.05, 0.05, 0.05], position: [[0.60, 0.62], [-0.04, 0.04], 0.025]}
plan:
  - {id: bottom, action: pick_place, args: ['?a', red, [0.52, 0.0, 0.025]]}
  - {id: middle, action: stack, args: ['?b', green, red]}
  - {id: top,    action: stack, args: ['?c', blue, green]}
order:
  - bottom.retreat < middle.carry
  - middle.retreat < top.carry
disturbances:
  - {kind: disable, target: far, at: 1.0}
"""


@pytest.mark.slow
def test_an_arm_held_off_by_a_disabled_one_stalls_naming_it(tmp_path):
    path = tmp_path / "blocked.yaml"
    path.write_text(BLOCKED_BY_DISABLED)
    r = run_episode(compile_spec(load_spec(path)), KinematicWorld(), time_limit=60.0)
    assert r.reason.startswith("no progress for 40 cycles"), r.reason
    assert "far is disabled" in r.reason
    assert r.completion_time < 30.0  # it dithered until the 120 s limit


def _obs(positions: dict[str, np.ndarray]):
    from gocmpc.mpc.interface import AgentState, Observation
    return Observation(0.0, {a: AgentState(p, np.zeros(3)) for a, p in positions.items()}, {})


def test_dither_around_one_point_is_standing_and_a_slow_creep_is_not():
    """An arm held off another dithered 0.03-0.15 mm a cycle around one point (trial 13, F5)
    and each cycle above 0.1 mm counted as moving; a wipe held up by a ridge creeps on."""
    from gocmpc.ir.settings import RunSettings
    from gocmpc.mpc.runner import _Standing

    rng = np.random.default_rng(0)
    still = RunSettings().still
    dither, creep = _Standing(still), _Standing(still)
    for k in range(200):
        at = np.array([0.5, 0.0, 0.13])
        dither.add(_obs({"right": at + rng.uniform(-1.5e-4, 1.5e-4, 3)}), adopted=True)
        creep.add(_obs({"right": at + [5e-5 * k, 0.0, 0.0]}), adopted=True)
    assert dither.cycles == 200 and dither.plans == 200
    assert creep.cycles < 40  # it left its anchor by a millimetre every 20 cycles
