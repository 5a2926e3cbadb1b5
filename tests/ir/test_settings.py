"""The settings tree: compiled from the spec's ``settings:`` with the spec's names and
defaults, one default per value, and what the compiled task carries."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from gocmpc.errors import SolverError
from gocmpc.ir.compile import compile_spec
from gocmpc.ir.settings import ControllerSettings, HorizonSettings, compile_settings
from gocmpc.spec.ast import Settings
from gocmpc.spec.loader import parse_spec_text

STACKING = (Path(__file__).parents[2] / "specs" / "block_stacking.yaml").read_text()


def test_the_spec_defaults_are_the_trees_defaults():
    # the spec's pydantic defaults (its JSON Schema) and the tree's must not drift apart
    assert compile_settings(Settings()) == ControllerSettings()


def test_every_spec_setting_reaches_its_place_in_the_tree():
    spec = Settings(planner="sequence", tau=0.3, epsilon=0.01, hold_tolerance=0.04, horizon=12,
                    dt=0.04, min_agent_distance=0.1, collision_avoidance=False,
                    collision_margin=0.02, close_margin=0.004, max_penetration=0.006,
                    path_grace=0.7, max_reopens=2, candidates=5, hysteresis=0.2,
                    time_limit=60.0, max_infeasible_cycles=7,
                    weights={"makespan": 1.5, "centre": 3.0, "time": 2.0, "acceleration": 0.02,
                             "tracking": 0.5, "smoothness": 1e-5})
    s = compile_settings(spec)
    assert (s.planner, s.tau, s.epsilon, s.dt, s.path_grace, s.max_reopens) == (
        "sequence", 0.3, 0.01, 0.04, 0.7, 2)
    assert s.grasp.hold_tolerance == 0.04
    assert (s.horizon.steps, s.horizon.tracking, s.horizon.smoothness) == (12, 0.5, 1e-5)
    assert (s.collision.avoidance, s.collision.min_agent_distance, s.collision.margin,
            s.collision.close_margin) == (False, 0.1, 0.02, 0.004)
    assert (s.assignment.candidates, s.assignment.hysteresis, s.assignment.makespan) == (
        5, 0.2, 1.5)
    assert (s.timing.time_weight, s.timing.accel_weight) == (2.0, 0.02)
    assert s.waypoints.centre == 3.0
    assert (s.run.time_limit, s.run.max_infeasible_cycles, s.run.max_penetration) == (
        60.0, 7, 0.006)
    # what the spec does not expose keeps its default
    assert s.horizon.max_iter == HorizonSettings().max_iter
    assert s.estimation == ControllerSettings().estimation


def test_a_zero_acceleration_weight_keeps_the_timing_problem_definite():
    s = compile_settings(Settings(weights={"acceleration": 0.0}))
    assert 0.0 < s.timing.accel_weight < 1e-5


def test_the_compiled_task_carries_the_tree():
    text = STACKING + "settings: {epsilon: 0.015, weights: {makespan: 1.0}}\n"
    goc = compile_spec(parse_spec_text(text, "s.yaml", "yaml"))
    assert isinstance(goc.settings, ControllerSettings)
    assert goc.settings.epsilon == 0.015 and goc.settings.assignment.makespan == 1.0


def test_sections_are_frozen_and_checked():
    s = ControllerSettings()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.horizon.steps = 3  # type: ignore[misc]
    with pytest.raises(SolverError):
        HorizonSettings(dense_max=-1)
    with pytest.raises(SolverError, match="catch_up"):
        HorizonSettings(catch_up=-0.1)
