"""Issue 10's acceptance test: the swap task (specs/swap_blocks.yaml, the two carries cross in
the middle of the table) collides in PyBullet without whole-arm avoidance
(``settings.collision_avoidance: false``) and is collision-free with it."""

from __future__ import annotations

from pathlib import Path

import pytest

from gocmpc.backends.pybullet.backend import PyBulletBackend
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import load_spec

SPEC = Path(__file__).resolve().parents[2] / "specs" / "swap_blocks.yaml"


def swap(avoidance: bool):
    spec = load_spec(SPEC)
    spec = spec.model_copy(update={"settings": spec.settings.model_copy(
        update={"collision_avoidance": avoidance})})
    return run_episode(compile_spec(spec), PyBulletBackend(seed=0), seed=0, time_limit=15.0)


@pytest.mark.slow
def test_swap_without_avoidance_collides():
    r = swap(False)
    assert not r.success
    assert r.collisions.contacts > 0
    assert r.collisions.min_clearance < 0.0


@pytest.mark.slow
def test_swap_with_avoidance_is_collision_free():
    r = swap(True)
    assert r.success, r.reason
    assert r.collisions.contacts == 0
    assert r.collisions.min_clearance > 0.0
