"""A grasp or release happens at rest: its node completes only once each agent of its
effects is slower than ``settings.grasp.effect_speed``, not as soon as the tool is within
tolerance of a waypoint it is still decelerating into."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import load_spec

SPEC = Path(__file__).resolve().parents[2] / "specs" / "std" / "pick_place.yaml"


def _effects(effect_speed: float) -> list[tuple[str, float]]:
    """(kind, measured speed m/s) of the left arm at each grasp or release of pick_place,
    run until its release (6 simulated seconds)."""
    goc = compile_spec(load_spec(SPEC))
    grasp = dataclasses.replace(goc.settings.grasp, effect_speed=effect_speed)
    goc = dataclasses.replace(goc, settings=dataclasses.replace(goc.settings, grasp=grasp))
    out: list[tuple[str, float]] = []

    def on_cycle(obs, res):
        for e in res.events:
            if e.kind in ("grasp", "release"):
                out.append((str(e.kind), float(np.linalg.norm(obs.agents["left"].velocity))))

    run_episode(goc, KinematicWorld(), seed=0, time_limit=6.0, on_cycle=on_cycle)
    return out


def test_a_grasp_and_a_release_wait_until_the_arm_is_slower_than_the_threshold():
    limit = compile_spec(load_spec(SPEC)).settings.grasp.effect_speed
    at_rest = _effects(limit)
    assert [k for k, _ in at_rest] == ["grasp", "release"]
    assert all(v <= limit for _, v in at_rest), at_rest
    # without the rule the same nodes complete on tolerance alone, with the arm still moving
    # into them: the threshold is what holds them back
    moving = _effects(float("inf"))
    assert [k for k, _ in moving] == ["grasp", "release"]
    assert max(v for _, v in moving) > 2.0 * limit, moving
