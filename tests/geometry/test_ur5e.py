"""The vectorised UR5e chain against ur_analytic_ik, PyBullet's URDF and finite differences."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest
import ur_analytic_ik

from gocmpc.geometry.ur5e import (
    UR5eKinematics,
    joint_frames,
    nearest_solution,
    rotation_matrices,
    tcp_jacobian,
    tool_rotation,
    tool_rotations,
)
from gocmpc.ir.scene import rotation_matrix

ARM = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
LINKS = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
         "wrist_3_link")


def test_joint_frames_match_ur_analytic_ik():
    q = np.random.default_rng(0).uniform(-2 * np.pi, 2 * np.pi, (40, 6))
    frames = joint_frames(q)
    assert frames.shape == (40, 7, 4, 4)
    for i in range(40):
        np.testing.assert_allclose(frames[i, 6], ur_analytic_ik.ur5e.forward_kinematics(*q[i]),
                                   atol=1e-12)
    np.testing.assert_allclose(frames[:, 0], np.broadcast_to(np.eye(4), (40, 4, 4)))


def test_joint_frames_with_base_match_kinematics():
    kin = UR5eKinematics((0.3, -0.4, 0.05, 0.1, -0.2, 2.0))
    q = np.random.default_rng(1).uniform(-3, 3, (10, 6))
    frames = kin.joint_frames(q)
    for i in range(10):
        np.testing.assert_allclose(frames[i, 6], kin.flange(q[i]), atol=1e-12)


def test_link_frames_match_pybullet_urdf():
    pybullet = pytest.importorskip("pybullet")
    base = (0.2, -0.5, 0.03, 0.0, 0.0, 0.8)
    kin = UR5eKinematics(base)
    client = pybullet.connect(pybullet.DIRECT)
    try:
        path = str(resources.files("gocmpc") / "data" / "ur5e" / "ur5e.urdf")
        body = pybullet.loadURDF(path, base[:3], pybullet.getQuaternionFromEuler(base[3:]),
                                 useFixedBase=True, physicsClientId=client)
        joints = {pybullet.getJointInfo(body, j, physicsClientId=client)[1].decode(): j
                  for j in range(pybullet.getNumJoints(body, physicsClientId=client))}
        links = {pybullet.getJointInfo(body, j, physicsClientId=client)[12].decode(): j
                 for j in range(pybullet.getNumJoints(body, physicsClientId=client))}
        rng = np.random.default_rng(2)
        for _ in range(20):
            q = rng.uniform(-np.pi, np.pi, 6)
            for name, v in zip(ARM, q, strict=True):
                pybullet.resetJointState(body, joints[name], float(v), physicsClientId=client)
            frames = kin.joint_frames(q[None])[0]
            for i, link in enumerate(LINKS + ("flange",)):
                state = pybullet.getLinkState(body, links[link], computeForwardKinematics=True,
                                              physicsClientId=client)
                pos = np.array(state[4])
                rot = np.array(pybullet.getMatrixFromQuaternion(state[5])).reshape(3, 3)
                if link == "flange":
                    want = frames[6]
                else:  # URDF link i+1 is DH frame i turned by joint i+1
                    want = frames[i] @ _rz(q[i])
                np.testing.assert_allclose(pos, want[:3, 3], atol=1e-6)
                np.testing.assert_allclose(rot, want[:3, :3], atol=1e-6)
    finally:
        pybullet.disconnect(client)


def _rz(angle: float) -> np.ndarray:
    t = np.eye(4)
    t[:2, :2] = [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]
    return t


def test_tcp_jacobian_matches_finite_differences():
    kin = UR5eKinematics((0.1, 0.2, 0.0, 0.0, 0.0, -1.0))
    q = np.random.default_rng(3).uniform(-3, 3, (8, 6))
    jac = kin.tcp_jacobian(q)
    eps = 1e-6
    for i in range(8):
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = eps
            plus, minus = kin.tcp(q[i] + dq), kin.tcp(q[i] - dq)
            np.testing.assert_allclose(jac[i, :3, j], (plus[:3, 3] - minus[:3, 3]) / (2 * eps),
                                       atol=1e-8)
            # angular velocity: skew part of dR R^T
            dr = (plus[:3, :3] - minus[:3, :3]) / (2 * eps) @ kin.tcp(q[i])[:3, :3].T
            omega = np.array([dr[2, 1], dr[0, 2], dr[1, 0]])
            np.testing.assert_allclose(jac[i, 3:, j], omega, atol=1e-7)
    np.testing.assert_allclose(tcp_jacobian(q[:1])[0, 3:, 0], [0, 0, 1])


def test_vectorised_rotations_match_scalar_ones():
    rpy = np.random.default_rng(4).uniform(-3, 3, (12, 3))
    r = rotation_matrices(rpy)
    t = tool_rotations(rpy)
    for i in range(12):
        np.testing.assert_allclose(r[i], rotation_matrix(rpy[i]), atol=1e-14)
        np.testing.assert_allclose(t[i], tool_rotation(rpy[i]), atol=1e-14)


def test_nearest_solution_unwraps_and_respects_limits():
    near = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    sols = np.array([[-5.9, 0, 0, 0, 0, 0], [np.nan] * 6, [1.0, 0, 0, 0, 0, 0]])
    best = nearest_solution(sols, near)
    # -5.9 + 2 pi = 0.383 is nearer 0.5 than 1.0 is
    assert best[0] == pytest.approx(-5.9 + 2 * np.pi)
    # the elbow is folded into +-pi
    best = nearest_solution(np.array([[0, 0, 3.5, 0, 0, 0]]), np.zeros(6))
    assert best[2] == pytest.approx(3.5 - 2 * np.pi)
    assert nearest_solution(np.array([[np.nan] * 6]), np.zeros(6)) is None


def _ik_path(q_path: np.ndarray) -> list:
    return [ur_analytic_ik.ur5e.inverse_kinematics(ur_analytic_ik.ur5e.forward_kinematics(*q))
            for q in q_path]


def test_nearest_chain_equals_row_by_row_choice():
    from gocmpc.geometry.ur5e import _chain_rows, nearest_chain

    rng = np.random.default_rng(5)
    for trial in range(30):
        start = rng.uniform(-np.pi, np.pi, 6)
        start[2] = rng.uniform(-2.5, 2.5)
        steps = rng.normal(size=(12, 6)) * 0.15
        if trial % 3 == 0:  # wind the last joint far past +-2 pi: the row-by-row rule folds
            steps[:, 5] = 1.2
        path = start + np.cumsum(steps, axis=0)
        sols = _ik_path(path)
        if trial % 4 == 1:
            sols[4] = []  # an unreachable row in the middle
        seed = path[0] + rng.normal(size=6) * 0.1 + 2 * np.pi * rng.integers(-1, 2, 6) * (
            trial % 5 == 2)
        seed = np.clip(seed, -2 * np.pi, 2 * np.pi)
        seed[2] = np.clip(seed[2], -np.pi, np.pi)
        fast, slow = nearest_chain(sols, seed), _chain_rows(sols, seed)
        np.testing.assert_allclose(fast, slow, atol=1e-9, err_msg=f"trial {trial}")
        assert np.isnan(fast).any() == (trial % 4 == 1)
