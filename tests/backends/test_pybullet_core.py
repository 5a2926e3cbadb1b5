"""PyBullet backend core: URDF vs closed-form kinematics, IK, tracking, grasping, disturbances."""

from __future__ import annotations

import math

import numpy as np
import pytest
import ur_analytic_ik

from gocmpc.backends.pybullet import PyBulletBackend
from gocmpc.backends.pybullet.agents import data_path
from gocmpc.backends.pybullet.kinematics import (
    NEUTRAL,
    UR5eKinematics,
    matrix_to_rpy,
    relative_angles,
    tool_rotation,
)
from gocmpc.errors import BackendError
from gocmpc.ir.scene import AgentInfo, ObjectInfo, Scene, SceneObject, rotation_matrix
from gocmpc.mpc.interface import AgentCommand, Backend, DisturbanceAction

ARM_BASE = (0.0, -0.5, 0.0, 0.0, 0.0, math.pi / 2)


def agent(kind: str, start=(0.0, 0.05, 0.2), base=ARM_BASE, name="a") -> AgentInfo:
    return AgentInfo(name, kind, base, "xyz", start, 0.5, 2.0, 0.85)


def block(name="b1", pos=(0.0, 0.05, 0.025), yaw=0.0, size=0.05) -> SceneObject:
    info = ObjectInfo(name, "box", (size, size, size), pos, (0.0, 0.0, yaw),
                      {"top": (0.0, 0.0, size / 2), "corner": (size / 2, size / 2, size / 2)})
    return SceneObject(info, np.array(pos, dtype=float), np.array([0.0, 0.0, yaw]))


@pytest.fixture
def backend():
    b = PyBulletBackend()
    yield b
    b.close()


def line_command(start: np.ndarray, end: np.ndarray, duration: float, dt: float = 0.1,
                 gripper=None) -> AgentCommand:
    n = int(round(duration / dt))
    s = (dt * np.arange(1, n + 1) / duration)[:, None]
    return AgentCommand(start + (end - start) * s, np.tile((end - start) / duration, (n, 1)),
                        np.zeros((n, 3)), dt, gripper)


def move(b: PyBulletBackend, name: str, end, duration: float = 1.0, gripper=None,
         settle: float = 0.2) -> None:
    start = b.observe().agents[name].position
    b.command({name: line_command(start, np.asarray(end, dtype=float), duration,
                                  gripper=gripper)})
    b.advance(duration + settle)


def test_backend_satisfies_protocol():
    assert isinstance(PyBulletBackend(), Backend)


def test_urdf_flange_matches_closed_form_fk():
    import pybullet
    from pybullet_utils import bullet_client

    pb = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    try:
        base = np.array([0.3, -0.2, 0.05, 0.1, -0.2, 0.7])
        body = pb.loadURDF(data_path("ur5e.urdf"), base[:3].tolist(),
                           pb.getQuaternionFromEuler(base[3:].tolist()), useFixedBase=True)
        names = {pb.getJointInfo(body, j)[12].decode(): j for j in range(pb.getNumJoints(body))}
        arm = [j for j in range(pb.getNumJoints(body))
               if pb.getJointInfo(body, j)[2] == pb.JOINT_REVOLUTE]
        assert len(arm) == 6
        base_t = np.eye(4)
        base_t[:3, :3] = rotation_matrix(base[3:])
        base_t[:3, 3] = base[:3]
        rng = np.random.default_rng(1)
        for _ in range(50):
            q = rng.uniform(-math.pi, math.pi, 6)
            for j, v in zip(arm, q, strict=True):
                pb.resetJointState(body, j, float(v))
            ls = pb.getLinkState(body, names["flange"], computeForwardKinematics=True)
            want = base_t @ ur_analytic_ik.ur5e.forward_kinematics(*q)
            got_r = np.array(pb.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
            assert np.linalg.norm(np.array(ls[4]) - want[:3, 3]) < 1e-5
            assert np.abs(got_r - want[:3, :3]).max() < 1e-5
    finally:
        pb.disconnect()


def test_ik_reaches_random_reachable_poses():
    kin = UR5eKinematics((0.1, 0.2, 0.0, 0.0, 0.0, 1.0))
    rng = np.random.default_rng(2)
    for _ in range(200):
        q = rng.uniform(-math.pi, math.pi, 6)
        # away from the elbow singularity at 0, where the two elbow branches meet
        q[2] = rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 2.8)
        pose = kin.tcp(q)
        near = q + rng.normal(0.0, 0.05, 6)
        sol = kin.inverse(pose[:3, 3], pose[:3, :3], near)
        assert sol is not None
        got = kin.tcp(sol)
        assert np.linalg.norm(got[:3, 3] - pose[:3, 3]) < 1e-6
        assert np.abs(got[:3, :3] - pose[:3, :3]).max() < 1e-6
        # the solution nearest the seed is the configuration the pose came from
        assert np.abs(sol - q).max() < 1e-4


def test_ik_refuses_a_pose_out_of_reach():
    kin = UR5eKinematics((0.0, 0.0, 0.0))
    assert kin.inverse(np.array([2.0, 0.0, 0.3]), NEUTRAL, np.zeros(6)) is None


def test_angle_convention_round_trips():
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = rng.uniform(-1.0, 1.0, 3)
        assert np.allclose(relative_angles(tool_rotation(a)), a, atol=1e-9)
        assert np.allclose(matrix_to_rpy(rotation_matrix(a)), a, atol=1e-9)
    # neutral: the tool z axis points down
    assert np.allclose(tool_rotation(np.zeros(3))[:, 2], [0.0, 0.0, -1.0])


@pytest.mark.parametrize("kind", ["point", "ur5e"])
def test_agent_follows_straight_line(backend, kind):
    scene = Scene((agent(kind, start=(0.0, 0.0, 0.25)),), (), 0)
    obs = backend.start(scene)
    start = obs.agents["a"].position
    assert np.linalg.norm(start - [0.0, 0.0, 0.25]) < 1e-3
    end = start + np.array([0.2, 0.1, -0.1])
    backend.command({"a": line_command(start, end, 1.0)})
    worst = 0.0
    for k in range(1, 11):
        backend.advance(0.1)
        o = backend.observe()
        want = start + (end - start) * k / 10
        worst = max(worst, float(np.linalg.norm(o.agents["a"].position - want)))
        assert np.all(np.isfinite(o.agents["a"].velocity))
    assert worst < 0.01
    backend.advance(0.3)
    final = backend.observe().agents["a"]
    assert np.linalg.norm(final.position - end) < 0.005
    assert np.abs(final.angles).max() < 0.02
    assert backend.unreachable_count["a"] == 0


def test_ur5e_follows_yaw_command(backend):
    info = AgentInfo("a", "ur5e", ARM_BASE, "xyz_yaw", (0.0, 0.0, 0.25), 0.5, 2.0, 0.85)
    backend.start(Scene((info,), (), 0))
    start = backend.observe().agents["a"].position
    n = 10
    angles = np.zeros((n, 3))
    angles[:, 2] = np.linspace(0.06, 0.6, n)
    backend.command({"a": AgentCommand(np.tile(start, (n, 1)), np.zeros((n, 3)), angles, 0.1)})
    backend.advance(1.3)
    got = backend.observe().agents["a"]
    assert abs(got.angles[2] - 0.6) < 0.02
    assert np.linalg.norm(got.position - start) < 0.005


def test_unreachable_target_is_counted_and_held(backend):
    backend.start(Scene((agent("ur5e", start=(0.0, 0.0, 0.25)),), (), 0))
    start = backend.observe().agents["a"].position
    backend.command({"a": line_command(start, np.array([0.0, 2.5, 0.25]), 1.0)})
    backend.advance(1.2)
    assert backend.unreachable_count["a"] == 1
    got = backend.observe().agents["a"].position
    assert np.all(np.isfinite(got))
    assert np.linalg.norm(got[:2] - [0.0, 0.0]) < 1.0  # it stopped short, it did not fly off


@pytest.mark.parametrize("kind", ["point", "ur5e"])
def test_block_grasp_lift_release(backend, kind):
    backend.start(Scene((agent(kind),), (block(),), 0))
    assert backend.observe().attached == {}
    move(backend, "a", [0.0, 0.05, 0.03])
    move(backend, "a", [0.0, 0.05, 0.03], 0.3, gripper="close")
    obs = backend.observe()
    assert obs.attached == {"b1.top": "a", "b1.corner": "a"}
    assert obs.agents["a"].gripper_closed
    move(backend, "a", [0.1, 0.05, 0.25])
    lifted = backend.observe().keypoints["b1.top"]
    assert lifted[2] > 0.25  # carried up with the gripper (top face above the TCP)
    assert np.linalg.norm(lifted[:2] - [0.1, 0.05]) < 0.01
    move(backend, "a", [0.1, 0.05, 0.25], 0.3, gripper="open")
    backend.advance(1.0)
    obs = backend.observe()
    assert obs.attached == {}
    assert not obs.agents["a"].gripper_closed
    assert abs(obs.keypoints["b1.top"][2] - 0.05) < 0.005  # back on the table
    assert np.linalg.norm(obs.keypoints["b1.top"][:2] - [0.1, 0.05]) < 0.03


def test_close_far_from_objects_grasps_nothing(backend):
    backend.start(Scene((agent("point", start=(0.3, 0.3, 0.2)),), (block(),), 0))
    move(backend, "a", [0.3, 0.3, 0.2], 0.2, gripper="close")
    obs = backend.observe()
    assert obs.attached == {}
    assert obs.agents["a"].gripper_closed


@pytest.mark.parametrize("giver", ["a", "b"])
def test_hand_over_in_one_command_keeps_the_bar_up(backend, giver):
    """One command that opens the giver and closes the taker (std's one-stage handover)
    passes the bar over whichever of the two agents was declared first; the taker declared
    first used to close on a bar still welded to the giver, which then dropped it."""
    taker = "b" if giver == "a" else "a"
    ends = {giver: (-0.1, 0.3, 0.2), taker: (0.1, 0.3, 0.2)}
    bar = ObjectInfo("bar", "box", (0.3, 0.04, 0.04), (0.0, 0.3, 0.02), (0.0, 0.0, 0.0),
                     {"center": (0.0, 0.0, 0.0)})
    agents = tuple(agent("point", start=(ends[n][0], 0.3, 0.1), name=n) for n in ("a", "b"))
    backend.start(Scene(agents, (SceneObject(bar, np.array(bar.position), np.zeros(3)),), 0))
    move(backend, giver, [ends[giver][0], 0.3, 0.03])
    move(backend, giver, [ends[giver][0], 0.3, 0.03], 0.3, gripper="close")
    move(backend, giver, ends[giver])
    move(backend, taker, [ends[taker][0], 0.3, 0.2 - 0.01])  # the bar's centre line
    assert backend.holder("bar") == giver
    here = {n: s.position for n, s in backend.observe().agents.items()}
    backend.command({n: line_command(here[n], here[n], 0.3,
                                     gripper="close" if n == taker else "open")
                     for n in ("a", "b")})
    backend.advance(0.5)
    assert backend.holder("bar") == taker
    assert backend.object_pose("bar")[0][2] > 0.15


def test_knock_detaches_and_drops_the_block(backend):
    backend.start(Scene((agent("ur5e"),), (block(),), 0))
    move(backend, "a", [0.0, 0.05, 0.03])
    move(backend, "a", [0.0, 0.05, 0.03], 0.3, gripper="close")
    move(backend, "a", [0.0, 0.05, 0.2])
    assert backend.holder("b1") == "a"
    backend.disturb(DisturbanceAction("knock", "b1.top"))
    assert backend.holder("b1") is None
    backend.advance(1.5)
    obs = backend.observe()
    assert obs.attached == {}
    top = obs.keypoints["b1.top"]
    assert top[2] < 0.08  # fell to the table
    assert np.linalg.norm(top[:2] - [0.0, 0.05]) > 0.03  # and away from under the gripper


def test_a_hand_a_disturbance_emptied_does_not_close_on_the_object_again_until_opened(
        backend):
    # the controller learns of the loss cycles later and keeps commanding "close"; closing
    # at once welded the object back, a centimetre from where it was taken
    backend.start(Scene((agent("ur5e"),), (block(),), 0))
    move(backend, "a", [0.0, 0.05, 0.03])
    move(backend, "a", [0.0, 0.05, 0.03], 0.3, gripper="close")
    assert backend.holder("b1") == "a"
    backend.disturb(DisturbanceAction("push", "b1", delta=np.array([0.01, 0.0, 0.0])))
    assert backend.holder("b1") is None
    move(backend, "a", [0.0, 0.05, 0.03], 0.3, gripper="close")
    assert backend.holder("b1") is None
    assert not backend.observe().agents["a"].gripper_closed
    # told to open, the hand grasps again as any hand does
    move(backend, "a", [0.01, 0.05, 0.03], 0.3, gripper="open")
    move(backend, "a", [0.01, 0.05, 0.03], 0.3, gripper="close")
    assert backend.holder("b1") == "a"


def test_push_and_move_displace_the_block(backend):
    backend.start(Scene((agent("point", start=(0.4, 0.4, 0.3)),), (block(),), 0))
    backend.disturb(DisturbanceAction("push", "b1", delta=np.array([0.1, 0.0, 0.0])))
    backend.advance(0.3)
    pos, _ = backend.object_pose("b1")
    assert np.linalg.norm(pos - [0.1, 0.05, 0.025]) < 0.005
    backend.disturb(DisturbanceAction("move", "b1", to=np.array([-0.2, 0.1, 0.025])))
    backend.advance(0.3)
    assert np.linalg.norm(backend.observe().keypoints["b1.top"] - [-0.2, 0.1, 0.05]) < 0.005
    with pytest.raises(BackendError):
        backend.disturb(DisturbanceAction("push", "nothing", delta=np.zeros(3)))


def test_disabled_agent_ignores_commands(backend):
    backend.start(Scene((agent("ur5e"),), (), 0))
    backend.disturb(DisturbanceAction("disable", "a"))
    before = backend.observe().agents["a"]
    assert not before.enabled
    move(backend, "a", before.position + [0.2, 0.0, 0.0])
    after = backend.observe().agents["a"]
    assert np.linalg.norm(after.position - before.position) < 0.003


def test_ground_truth_keypoints_follow_the_scene(backend):
    objs = (block("b1", (0.1, 0.0, 0.025), yaw=0.4), block("b2", (-0.1, 0.1, 0.025)))
    obs = backend.start(Scene((agent("point", start=(0.4, 0.4, 0.3)),), objs, 0))
    want = Scene((), objs, 0).keypoints()
    assert set(obs.keypoints) == set(want)
    for k, v in want.items():
        assert np.linalg.norm(obs.keypoints[k] - v) < 1e-6
    assert obs.extraction_time >= 0.0


def test_noise_and_dropout(backend):
    objs = tuple(block(f"b{i}", (0.1 * i, 0.0, 0.025)) for i in range(4))
    noisy = PyBulletBackend(noise_std=0.01, dropout=0.5, seed=4)
    try:
        obs = noisy.start(Scene((agent("point", start=(0.4, 0.4, 0.3)),), objs, 0))
        truth = noisy.true_keypoints()
        seen = [len(noisy.observe().keypoints) for _ in range(20)]
        assert 0 < np.mean(seen) < len(truth)
        errs = [np.linalg.norm(v - truth[k]) for k, v in obs.keypoints.items()]
        assert max(errs) > 1e-4
    finally:
        noisy.close()


def test_invalid_settings_and_commands_raise(backend):
    with pytest.raises(BackendError):
        PyBulletBackend(time_step=0.0)
    with pytest.raises(BackendError):
        PyBulletBackend(dropout=1.5)
    with pytest.raises(BackendError):
        backend.observe()  # not started
    backend.start(Scene((agent("point"),), (), 0))
    bad = AgentCommand(np.full((2, 3), np.nan), np.zeros((2, 3)), np.zeros((2, 3)), 0.1)
    with pytest.raises(BackendError):
        backend.command({"a": bad})
    with pytest.raises(BackendError):
        backend.command({"ghost": line_command(np.zeros(3), np.ones(3), 0.2)})
    with pytest.raises(BackendError):
        backend.start(Scene((agent("ur5e", start=(0.0, 3.0, 0.2)),), (), 0))
    backend.close()
    backend.close()  # safe twice


def test_start_again_rebuilds_the_world(backend):
    backend.start(Scene((agent("ur5e"),), (block(),), 0))
    move(backend, "a", [0.1, 0.1, 0.3], 0.5)
    obs = backend.start(Scene((agent("point", start=(0.2, 0.2, 0.2)),),
                              (block("b9", (0.3, 0.0, 0.025)),), 1))
    assert set(obs.keypoints) == {"b9.top", "b9.corner"}
    assert obs.time == 0.0
    assert np.linalg.norm(obs.agents["a"].position - [0.2, 0.2, 0.2]) < 1e-3


def test_importing_the_backend_prints_no_pybullet_banner():
    # `gocmpc run --quiet` promises only an exit code; pybullet's first import printed its
    # build time on fd 2 (trial 14, F8)
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", "import gocmpc.backends.pybullet"],
                          capture_output=True, text=True, check=True)
    assert done.stdout == "" and done.stderr == ""
