"""Angles that stay continuous past a pitch of pi/2, and stages that must be held a while."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.errors import SpecError
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.controller import Controller
from gocmpc.mpc.runner import run_episode
from gocmpc.rotation import matrix_to_rpy, nearest_rpy, rotation_matrices
from gocmpc.spec.loader import parse_spec_text


def test_nearest_rpy_picks_the_triple_next_to_the_reference():
    rng = np.random.default_rng(3)
    for _ in range(500):
        rpy = rng.uniform(-3.0, 3.0, 3)
        if rng.random() < 0.25:
            rpy[1] = rng.choice([-1.0, 1.0]) * math.pi / 2  # gimbal lock
        r = rotation_matrices(rpy)
        near = rpy + rng.normal(0.0, 0.05, 3)
        got = nearest_rpy(r, near)
        np.testing.assert_allclose(rotation_matrices(got), r, atol=1e-7)
        if abs(math.cos(rpy[1])) > 1e-3:
            np.testing.assert_allclose(got, rpy, atol=1e-6)
        else:  # only roll - yaw (or + yaw) is fixed: the split nearest the reference
            assert np.abs(got - near).max() < 0.2


def test_a_tool_tipped_past_a_quarter_turn_reads_back_continuously():
    # matrix_to_rpy answers |pitch| <= pi/2: tipped to 1.9 rad it gives the other triple
    tipped = np.array([0.0, 1.9, 0.0])
    raw = matrix_to_rpy(rotation_matrices(tipped))
    assert abs(raw[0]) > 3.0 and raw[1] == pytest.approx(math.pi - 1.9)
    np.testing.assert_allclose(nearest_rpy(rotation_matrices(tipped), [0.0, 1.8, 0.0]),
                               tipped, atol=1e-9)


SPEC = """
task: hold_still
agents:
  a: {kind: point, dof: xyz, start: [0.3, 0.0, 0.3]}
objects:
  block: {shape: box, size: [0.04, 0.04, 0.04], position: [0.4, 0.0, 0.02]}
plan:
  - id: go
    action: visit
    args: [a]
actions:
  - name: visit
    params: ['?x: agent']
    stages:
      - name: there
        agents: ['?x']
        waypoint: ['at(?x.ee, [0.4, 0.1, 0.2])']
        dwell: DWELL
      - name: back
        agents: ['?x']
        waypoint: ['at(?x.ee, [0.3, -0.1, 0.25])']
"""


def _spec(dwell: str):
    return parse_spec_text(SPEC.replace("DWELL", dwell), "<dwell test>", "yaml")


def _run(dwell: float):
    goc = compile_spec(_spec(str(dwell)))
    done: dict[str, float] = {}
    trace: list[tuple[float, float]] = []

    def watch(obs, res):
        for e in res.events:
            if e.kind == "complete":
                done.setdefault(e.node, obs.time)
        trace.append((obs.time, float(np.linalg.norm(obs.agents["a"].position
                                                     - [0.4, 0.1, 0.2]))))

    result = run_episode(goc, KinematicWorld(), seed=0, time_limit=20, on_cycle=watch)
    return result, done, trace, goc.settings.epsilon


def test_a_dwell_keeps_the_agent_at_the_stage_that_long():
    quick, done0, _, _ = _run(0.0)
    held, done1, trace, eps = _run(1.5)
    assert quick.success and held.success
    # both runs are the same until the stage's relation first holds (when the run without
    # a dwell completes it); with the dwell it completes 1.5 s later, and meanwhile the agent
    # stays there instead of setting off for the next stage
    assert done1["go.there"] - done0["go.there"] == pytest.approx(1.5, abs=0.051)
    window = [d for t, d in trace if done0["go.there"] <= t <= done1["go.there"]]
    assert max(window) <= window[0] + 1e-3 and min(window) < eps
    assert done1["go.back"] - done0["go.back"] >= 1.0


@pytest.mark.parametrize("bad", ["-1", ".nan", "1e9"])
def test_dwell_must_be_a_finite_non_negative_time(bad):
    with pytest.raises(SpecError, match="dwell"):
        _spec(bad)


def test_observed_angles_are_made_continuous_by_the_controller():
    ctl = Controller(compile_spec(_spec("0")))
    world = KinematicWorld()
    obs = world.start(ctl.goc.sample_scene(0))
    ctl.step(obs)
    ctl._seen_angles["a"] = np.array([0.0, 1.8, 0.0])
    st = obs.agents["a"]
    flipped = dataclasses.replace(st, angles=matrix_to_rpy(rotation_matrices([0.0, 1.85, 0.0])))
    seen = ctl._continuous(dataclasses.replace(obs, agents={"a": flipped}))
    np.testing.assert_allclose(seen.agents["a"].angles, [0.0, 1.85, 0.0], atol=1e-9)
