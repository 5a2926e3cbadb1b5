"""The agent-pair and table rows made before the observation (``Controller.prepare_next``)
are the rows the cycle would make itself: same rows, same bounds, and the rows against the
objects are still made from the new observation."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc import controller as control
from gocmpc.spec.loader import load_spec

SPECS = Path(__file__).resolve().parents[2] / "specs"


def _sorted(rows) -> np.ndarray:
    lower = np.where(np.isfinite(rows.lower), rows.lower, -1e9)
    n, width = len(lower), rows.coef_i.shape[1] * 3
    table = np.concatenate([rows.agent_i[:, None], rows.agent_j[:, None],
                            rows.coef_i.reshape(n, width), rows.coef_j.reshape(n, width),
                            lower], axis=1)
    return table[np.lexsort(table.T[::-1])]


@pytest.mark.parametrize("spec", ["block_stacking", "handover"])
def test_prepared_rows_are_the_rows_the_cycle_would_make(spec, monkeypatch):
    goc = compile_spec(load_spec(SPECS / f"{spec}.yaml"))
    made = control.Controller._collision_rows
    compared = []

    def both(self, obs, x0, active):
        prepared = self._prepared
        # (a cycle that grasps or releases uses the rows of before by design: the next test)
        used = prepared is not None and prepared.rows is not None and not self._effected
        rows = made(self, obs, x0, active)
        if used:
            self._prepared = None  # the same cycle without the preparation
            again = made(self, obs, x0, active)
            np.testing.assert_allclose(_sorted(rows), _sorted(again), atol=1e-9)
            compared.append(len(rows.agent_i))
        return rows

    monkeypatch.setattr(control.Controller, "_collision_rows", both)
    world = KinematicWorld()
    obs = world.start(goc.sample_scene(0))
    controller = control.Controller(goc)
    controller.prepare(obs)
    for _ in range(80):
        result = controller.step(obs)
        world.command(result.commands)
        controller.prepare_next()
        world.advance(goc.settings.dt)
        obs = world.observe()
    assert len(compared) > 60  # most cycles used the preparation
    assert sum(compared) > 0  # with rows in them


def test_rows_prepared_for_a_carrying_arm_are_used_when_the_tracker_plans_ahead(monkeypatch):
    """On the honest clock the tracker plans from the poses the arms will have when its
    command lands (a latency lead). The held block's offset in the tool is measured at the
    observed pose, where the keypoint estimates are: measured at the predicted one it moved
    with the arm's speed, and the rows prepared before each observation were thrown away in
    most cycles of a carry."""
    goc = compile_spec(load_spec(SPECS / "block_stacking.yaml"))
    lead = 0.02  # s, as if every cycle took 20 ms: the honest clock's charge, made fixed
    monkeypatch.setattr(control.Controller, "_expected_latency", lambda self: lead)
    made = control.Controller._collision_rows
    carrying = []

    def counted(self, obs, x0, active):
        prepared = self._prepared
        ready = prepared is not None and prepared.rows is not None and \
            np.array_equal(prepared.plan, self._linearisation_plan(x0))
        rows = made(self, obs, x0, active)
        held = self._last_rows_inputs[0]
        if ready and held and prepared.held and held.keys() == prepared.held.keys():
            carrying.append(control._same_held(prepared.held, held))
        return rows

    monkeypatch.setattr(control.Controller, "_collision_rows", counted)
    world = KinematicWorld()
    obs = world.start(goc.sample_scene(0))
    controller = control.Controller(goc)
    controller.compensate = True
    controller.prepare(obs)
    for _ in range(100):
        result = controller.step(obs)
        world.advance(lead)  # the last command runs on while the cycle computes
        world.command(result.commands)
        controller.prepare_next()
        world.advance(goc.settings.dt - lead)
        obs = world.observe()
    assert len(carrying) > 20  # cycles with a block in the hand and rows prepared for it
    assert np.mean(carrying) > 0.9


def test_a_grasp_or_release_enters_the_rows_at_the_next_preparation(monkeypatch):
    """The cycle that closes or opens a gripper uses the rows prepared before it (at the
    observation nothing was held differently yet); the preparation after its command makes
    the rows of the new holds, which the next cycle then uses without making any."""
    from gocmpc.problem.collision import CollisionModel

    goc = compile_spec(load_spec(SPECS / "block_stacking.yaml"))
    made = CollisionModel.rows
    calls = []
    def counted(self, *args, **kwargs):
        calls.append(kwargs.get("parts", frozenset({"agents", "objects", "table"})))
        return made(self, *args, **kwargs)

    monkeypatch.setattr(CollisionModel, "rows", counted)
    world = KinematicWorld()
    obs = world.start(goc.sample_scene(0))
    controller = control.Controller(goc)
    controller.prepare(obs)
    effects, after = [], []
    previous_effect = False
    for _ in range(130):
        calls.clear()
        result = controller.step(obs)
        in_step = len(calls)
        agent_rows = sum("agents" in parts for parts in calls)
        effect = any(e.kind in (control.EventKind.GRASP, control.EventKind.RELEASE)
                     for e in result.events)
        if effect:
            effects.append(in_step)
        elif previous_effect:
            after.append(agent_rows)
        world.command({a: c if c.time is not None else dataclasses.replace(c, time=obs.time)
                       for a, c in result.commands.items()})
        calls.clear()
        controller.prepare_next()
        if effect:
            held = controller._prepared.held
            holders = {h.agent for h in controller.holds.values()}
            assert set(held) == {a for a in holders if controller.gripper[a]}
        previous_effect = effect
        world.advance(goc.settings.dt)
        obs = world.observe()
    assert len(effects) >= 3  # grasps and releases of the first blocks
    assert effects == [0] * len(effects)  # no rows made inside an effect's cycle
    # nor, for the agents and the table, in the next one: the preparation's rows fit (the
    # objects' may be made again, as a released block settles)
    assert after == [0] * len(after)
