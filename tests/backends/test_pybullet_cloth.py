"""PyBullet cloth: a mass-spring soft body that settles flat and is handled by corner anchors."""

from __future__ import annotations

import numpy as np
import pytest

from gocmpc.backends.pybullet import PyBulletBackend
from gocmpc.backends.pybullet.cloth import NODES, grid_obj
from gocmpc.ir.scene import AgentInfo, ObjectInfo, Scene, SceneObject
from gocmpc.mpc.interface import AgentCommand, DisturbanceAction

HALF = 0.15
CORNERS = {"c1": (-HALF, -HALF, 0.0), "c2": (HALF, -HALF, 0.0), "c3": (HALF, HALF, 0.0),
           "c4": (-HALF, HALF, 0.0)}


def cloth_scene(start=(-HALF, -HALF, 0.1)) -> Scene:
    info = ObjectInfo("cloth", "cloth", (2 * HALF, 2 * HALF), (0.0, 0.0, 0.005), (0, 0, 0),
                      CORNERS, mass=0.05)
    agent = AgentInfo("a", "point", (0.0, 0.0, 0.0), "xyz", start, 0.5, 2.0, 1.0)
    return Scene((agent,), (SceneObject(info, np.array([0.0, 0.0, 0.005]), np.zeros(3)),), 0)


def move(b: PyBulletBackend, end, duration: float, gripper=None) -> None:
    start = b.observe().agents["a"].position
    n = max(1, int(round(duration / 0.1)))
    s = (np.arange(1, n + 1) / n)[:, None]
    b.command({"a": AgentCommand(start + (np.asarray(end) - start) * s, np.zeros((n, 3)),
                                 np.zeros((n, 3)), duration / n, gripper)})
    b.advance(duration + 0.1)


@pytest.fixture
def backend():
    b = PyBulletBackend()
    yield b
    b.close()


def test_grid_mesh_has_the_requested_nodes():
    text = grid_obj(0.3, 0.2, 5)
    assert sum(line.startswith("v ") for line in text.splitlines()) == 25
    assert sum(line.startswith("f ") for line in text.splitlines()) == 2 * 16


def test_cloth_loads_and_settles_flat(backend):
    obs = backend.start(cloth_scene())
    assert set(obs.keypoints) == {f"cloth.{k}" for k in CORNERS}
    for k, v in CORNERS.items():  # keypoints are the corner nodes
        assert np.linalg.norm(obs.keypoints[f"cloth.{k}"][:2] - v[:2]) < 1e-6
    backend.advance(0.5)
    nodes = backend.cloth_nodes("cloth")
    assert nodes.shape == (NODES * NODES, 3)
    assert np.all(np.isfinite(nodes))
    assert nodes[:, 2].min() > -0.003 and nodes[:, 2].max() < 0.01
    kps = backend.observe().keypoints
    for k, v in CORNERS.items():
        assert np.linalg.norm(kps[f"cloth.{k}"][:2] - v[:2]) < 0.01


def test_anchored_corner_is_lifted_moved_and_dropped(backend):
    backend.start(cloth_scene())
    backend.advance(0.2)
    move(backend, [-HALF, -HALF, 0.02], 0.4)
    move(backend, [-HALF, -HALF, 0.02], 0.1, gripper="close")
    assert backend.observe().attached == {"cloth.c1": "a"}
    move(backend, [-HALF, -HALF, 0.2], 0.8)
    move(backend, [0.05, 0.05, 0.15], 0.8)
    obs = backend.observe()
    nodes = backend.cloth_nodes("cloth")
    assert np.all(np.isfinite(nodes))
    assert np.abs(nodes).max() < 1.0  # no blow-up
    corner = obs.keypoints["cloth.c1"]
    assert np.linalg.norm(corner - obs.agents["a"].position) < 0.04
    assert obs.keypoints["cloth.c3"][2] < 0.02  # the far corner still lies on the table
    move(backend, [0.05, 0.05, 0.15], 0.1, gripper="open")
    backend.advance(1.0)
    obs = backend.observe()
    assert obs.attached == {}
    assert obs.keypoints["cloth.c1"][2] < 0.03  # let go, the corner fell
    assert np.all(np.isfinite(backend.cloth_nodes("cloth")))


def test_push_translates_the_cloth(backend):
    backend.start(cloth_scene(start=(0.4, 0.4, 0.3)))
    backend.advance(0.2)
    before = backend.observe().keypoints
    backend.disturb(DisturbanceAction("push", "cloth", delta=np.array([0.05, 0.0, 0.0])))
    backend.advance(0.1)
    after = backend.observe().keypoints
    for k in before:
        assert np.linalg.norm(after[k] - before[k] - [0.05, 0.0, 0.0]) < 0.01


def test_camera_finds_flat_cloth_corners():
    b = PyBulletBackend(camera=True)
    try:
        b.start(cloth_scene(start=(0.5, 0.5, 0.4)))
        b.advance(0.3)
        obs = b.observe()
        truth = b.true_keypoints()
        for k, v in truth.items():
            assert np.linalg.norm(obs.keypoints[k] - v) < 0.01, k
    finally:
        b.close()
