"""``Controller.warm_up`` (the tracker's solvers run once during set-up, on throwaway
copies) changes nothing of a run: the same seed gives the same commands with and without it,
and it leaves the controller's horizon, preparation and collision state as they were."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc import controller as control
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import load_spec

SPECS = Path(__file__).resolve().parents[2] / "specs"


def _commands_hash(goc, seed: int) -> tuple[str, int, str]:
    digest = hashlib.sha256()
    cycles = [0]

    def on_cycle(obs, result):
        cycles[0] += 1
        for agent in sorted(result.commands):
            c = result.commands[agent]
            digest.update(agent.encode())
            digest.update(np.ascontiguousarray(c.positions).tobytes())
            digest.update(np.ascontiguousarray(c.angles).tobytes())

    # 3 s: the first grasps and a stretch of carrying, with collision rows all the way
    out = run_episode(goc, KinematicWorld(), seed=seed, time_limit=3.0, on_cycle=on_cycle)
    return digest.hexdigest(), cycles[0], out.reason


def test_a_run_is_the_same_with_and_without_the_warm_up(monkeypatch):
    goc = compile_spec(load_spec(SPECS / "block_stacking.yaml"))
    calls = []
    real = control.Controller.warm_up

    def counted(self, obs):
        seconds = real(self, obs)
        calls.append(seconds)
        return seconds

    monkeypatch.setattr(control.Controller, "warm_up", counted)
    with_it = _commands_hash(goc, seed=1)
    assert len(calls) == 1 and calls[0] > 0.0
    monkeypatch.setattr(control.Controller, "warm_up", lambda self, obs: 0.0)
    without = _commands_hash(goc, seed=1)
    assert with_it[1] > 50
    assert with_it == without


def test_the_warm_up_leaves_the_controller_as_it_was():
    goc = compile_spec(load_spec(SPECS / "handover.yaml"))
    ctrl = control.Controller(goc)
    obs = KinematicWorld().start(goc.sample_scene(0))
    ctrl.prepare(obs)

    def state():
        return (ctrl.horizon.cold, ctrl._prepared, dict(ctrl._joints), ctrl.clearance,
                set(ctrl.collisions._poses), set(ctrl.collisions._seeds))

    before = state()
    assert ctrl.warm_up(obs) > 0.0
    after = state()
    assert before[0] and after[0]  # the horizon still has no plan to warm-start from
    assert after[1] is None and after[2] == before[2] and after[3] is before[3]
    assert after[4:] == before[4:]
