"""PyBullet camera keypoints: depth + segmentation estimates against simulation truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gocmpc.backends.pybullet import PyBulletBackend
from gocmpc.backends.pybullet.camera import fit_sphere, min_area_rectangle
from gocmpc.ir.scene import AgentInfo, ObjectInfo, Scene, SceneObject
from gocmpc.mpc.interface import AgentCommand, DisturbanceAction

PARK = AgentInfo("a", "point", (0.0, 0.0, 0.0), "xyz", (0.6, 0.6, 0.5), 0.5, 2.0, 1.0)


def obj(name, shape, size, pos, yaw, keypoints) -> SceneObject:
    info = ObjectInfo(name, shape, size, pos, (0.0, 0.0, yaw), keypoints)
    return SceneObject(info, np.array(pos, dtype=float), np.array([0.0, 0.0, yaw]))


def three_blocks() -> tuple[SceneObject, ...]:
    return (
        obj("b1", "box", (0.05, 0.05, 0.05), (0.1, 0.0, 0.025), 0.3,
            {"top": (0, 0, 0.025), "corner": (0.025, 0.025, 0.025)}),
        obj("b2", "box", (0.07, 0.04, 0.05), (-0.2, 0.15, 0.025), -0.7,
            {"top": (0, 0, 0.025), "end": (0.035, 0.0, 0.0)}),
        obj("b3", "box", (0.05, 0.05, 0.05), (0.25, -0.2, 0.025), 0.0,
            {"top": (0, 0, 0.025), "corner": (0.025, -0.025, 0.025)}),
    )


@pytest.fixture
def camera_backend():
    b = PyBulletBackend(camera=True)
    yield b
    b.close()


def errors(obs, truth) -> dict[str, float]:
    return {k: float(np.linalg.norm(obs.keypoints[k] - v)) for k, v in truth.items()}


def test_three_blocks_match_ground_truth(camera_backend):
    camera_backend.start(Scene((PARK,), three_blocks(), 0))
    camera_backend.advance(0.3)  # settle on the table
    obs = camera_backend.observe()
    truth = camera_backend.true_keypoints()
    assert set(obs.keypoints) == set(truth)
    err = errors(obs, truth)
    assert max(err.values()) < 0.01, err
    assert obs.extraction_time > 0.0


def test_round_objects_match_ground_truth(camera_backend):
    objs = (obj("cup", "cup", (0.04, 0.1), (-0.1, -0.2, 0.05), 0.0,
                {"rim": (0.0, 0.04, 0.05), "bottom": (0.0, 0.0, -0.05)}),
            obj("ball", "sphere", (0.03,), (0.0, 0.25, 0.03), 0.0, {"c": (0, 0, 0)}),
            obj("can", "cylinder", (0.03, 0.08), (-0.3, -0.05, 0.04), 0.0,
                {"top": (0, 0, 0.04)}))
    camera_backend.start(Scene((PARK,), objs, 0))
    camera_backend.advance(0.3)
    err = errors(camera_backend.observe(), camera_backend.true_keypoints())
    assert max(err.values()) < 0.01, err


def test_camera_tracks_a_moved_block(camera_backend):
    camera_backend.start(Scene((PARK,), three_blocks(), 0))
    before = camera_backend.observe().keypoints["b3.top"]
    camera_backend.disturb(DisturbanceAction("move", "b3", to=np.array([0.0, -0.25, 0.025])))
    camera_backend.advance(0.3)
    obs = camera_backend.observe()
    truth = camera_backend.true_keypoints()
    assert np.linalg.norm(obs.keypoints["b3.top"] - before) > 0.2
    assert np.linalg.norm(obs.keypoints["b3.top"] - truth["b3.top"]) < 0.01


def test_hidden_block_keeps_its_last_estimate(camera_backend):
    blocks = three_blocks()
    camera_backend.start(Scene((PARK,), blocks, 0))
    camera_backend.advance(0.2)
    seen = camera_backend.observe().keypoints["b3.top"]
    # park the gripper right over b3: its palm (7 cm above the TCP) hides the block's top
    # face; the open finger tips reach down beside it
    start = camera_backend.observe().agents["a"].position
    end = np.array([0.25, -0.2, 0.07])
    n = 15
    s = (np.arange(1, n + 1) / n)[:, None]
    camera_backend.command({"a": AgentCommand(start + (end - start) * s, np.zeros((n, 3)),
                                              np.zeros((n, 3)), 0.1)})
    camera_backend.advance(1.8)
    camera_backend.disturb(DisturbanceAction("push", "b3", delta=np.array([0.01, 0.0, 0.0])))
    camera_backend.advance(0.1)
    obs = camera_backend.observe()
    assert "b3.top" in obs.keypoints
    assert np.allclose(obs.keypoints["b3.top"], seen)  # stale: the block moved 1 cm unseen


def test_min_area_rectangle_recovers_angle_and_sides():
    rng = np.random.default_rng(5)
    u, v = np.meshgrid(np.linspace(-0.04, 0.04, 30), np.linspace(-0.02, 0.02, 15))
    pts = np.stack([u.ravel(), v.ravel()], axis=1) + rng.normal(0, 1e-4, (450, 2))
    a = 0.5
    r = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    centre, angle, sides = min_area_rectangle(pts @ r.T + [0.3, -0.1])
    assert np.linalg.norm(centre - [0.3, -0.1]) < 1e-3
    assert abs(angle - a) < 0.02
    assert np.allclose(sides, [0.08, 0.04], atol=2e-3)


def test_fit_sphere_recovers_centre():
    rng = np.random.default_rng(6)
    d = rng.normal(size=(200, 3))
    d[:, 2] = np.abs(d[:, 2])  # upper half only, as a camera sees it
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = np.array([0.1, 0.2, 0.03])
    got = fit_sphere(c + 0.03 * d, 0.03, c + [0.01, -0.01, 0.02])
    assert np.linalg.norm(got - c) < 1e-6
