"""A path relation right after a fast rotation holds between the knots: the spline stops
turning at the ends of an edge whose path relation the rotation moves (a held cup's tilt),
and the node there completes once the agent has stopped turning, so the next plan does not
start with the rotation's momentum and swing the cup through its band."""

from __future__ import annotations

import numpy as np

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import load_spec

# std's pour (stand the cup up out of a 1.85 rad tip at ~1.8 rad/s), then a carry on which the
# cup must stay within 0.2 rad of vertical: the geometry of pour_coaster (session 11), where
# the cup swung 0.23 rad past vertical on that carry
SPEC = """
task: upright_carry
agents:
  left: {kind: ur5e, base: [0.0, -0.5, 0.0], dof: pose, start: [0.30, -0.35, 0.30]}
objects:
  cup:
    shape: cup
    size: [0.035, 0.10]
    position: [0.38, -0.26, 0.05]
    keypoints: {base: [0, 0, -0.05], center: [0, 0, 0], rim: [0, 0, 0.05]}
  bowl:
    shape: cup
    size: [0.045, 0.10]
    position: [0.36, 0.03, 0.05]
    keypoints: {base: [0, 0, -0.05], center: [0, 0, 0], rim: [0, 0, 0.05]}
actions:
  - name: carry_upright
    params: ['?a: agent', 'cup: object', 'on: vector']
    stages:
      - name: carry
        agents: ['?a']
        path: ['holding(?a, cup)', 'tilt(cup.rim - cup.base, 0, 0.2)']
        waypoint: ['offset(cup.base, on, [0, 0, 0.08])']
plan:
  - {id: pour, action: pour, args: [left, cup, bowl]}
  - {id: back, action: carry_upright, args: [left, cup, [0.42, -0.26, 0.01]], after: [pour]}
success:
  - near(cup.base, [0.42, -0.26, 0.09], 0.03)
"""


def _tilts(tmp_path) -> tuple[bool, list[float]]:
    path = tmp_path / "upright_carry.yaml"
    path.write_text(SPEC)
    goc = compile_spec(load_spec(path))
    tilts: list[float] = []
    done: set[str] = set()

    def on_cycle(obs, res):
        done.update(e.node for e in res.events if e.kind == "complete")
        if "pour.upright" in done and "back.carry" not in done:
            ax = np.asarray(obs.keypoints["cup.rim"]) - np.asarray(obs.keypoints["cup.base"])
            tilts.append(float(np.arccos(ax[2] / np.linalg.norm(ax))))

    r = run_episode(goc, KinematicWorld(), seed=0, on_cycle=on_cycle)
    return r.success, tilts


def test_a_cup_stood_up_out_of_a_pour_stays_upright_on_the_carry_after(tmp_path):
    ok, tilts = _tilts(tmp_path)
    assert ok
    assert tilts and max(tilts) < 0.05, max(tilts)
