"""Imported ReKep programs run to success in PyBullet with UR5e arms: the generated scene
(blocks standing on the table at the metadata positions, fixed markers for keypoints no
stage grasps) is graspable and reachable, and the approach/hover/retreat stages keep the
gripper from sweeping blocks off the table. Success is judged by the runner on PyBullet's
ground truth after the objects settle."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gocmpc.backends.pybullet.backend import PyBulletBackend
from gocmpc.importers.rekep import import_rekep
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode

PROGRAMS = Path(__file__).resolve().parent / "programs"


@pytest.mark.parametrize(("name", "agents"), [("sorting", 2), ("sorting", 1), ("stacking", 1)])
def test_imported_program_runs_to_success_in_pybullet(name, agents):
    result = import_rekep(PROGRAMS / name, agents=agents, robot="ur5e")
    assert not [n for n in result.notes if "cannot reach" in n]
    goc = compile_spec(result.spec)
    backend = PyBulletBackend()
    final = {}
    episode = run_episode(goc, backend, seed=0, time_limit=20.0,
                          on_cycle=lambda obs, _: final.update(obs.keypoints))
    assert episode.success, episode.reason
    done = {e.node: e.agent for e in episode.events if e.kind == "complete"}
    assert set(done) == set(goc.nodes)
    assert not [e for e in episode.events if e.kind == "reopen"]  # no block was dropped
    if name == "sorting":
        # each block ended on its bin mark (2 cm above it: the block's centre height)
        for block, mark in (("kp0.center", "kp2.center"), ("kp1.center", "kp3.center")):
            target = final[mark] + np.array([0.0, 0.0, 0.02])
            assert np.linalg.norm(final[block] - target) < 0.03
        if agents == 2:
            assert done["move_kp0.stage2"] != done["move_kp1.stage4"]


@pytest.mark.parametrize("name", ["pen_upright", "screwdriver_in_box", "two_on_one",
                                  "bin_small_arm"])
def test_program_without_a_scene_file_runs_to_success_in_pybullet(name):
    """Groups and rotation inferred (no --scene): the marker turned upright and stood in its
    holder, the screwdriver's tip in the box, two fruits on one tray, a cube in
    a bin; judged on PyBullet's ground truth after the settle."""
    result = import_rekep(PROGRAMS / name, robot="ur5e")
    goc = compile_spec(result.spec)
    final = {}
    episode = run_episode(goc, PyBulletBackend(), seed=0, time_limit=12.0,
                          on_cycle=lambda obs, _: final.update(obs.keypoints))
    assert episode.success, episode.reason
    if name == "pen_upright":
        axis = final["rigid_kp0_kp1_kp2.kp2"] - final["rigid_kp0_kp1_kp2.kp0"]
        assert axis[2] / np.linalg.norm(axis) > 0.9  # upright: the weld turned it
