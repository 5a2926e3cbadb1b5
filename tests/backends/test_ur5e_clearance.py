"""The UR5e safety layer's arm-to-arm clearance check, against the fake arms."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest
from test_ur5e_backend import Publisher, line_plan  # same directory (pytest puts it on sys.path)

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.backends.ur5e import UR5eBackend, parse_robots
from gocmpc.backends.ur5e.fake import FakeLab, FakeRTDEFactory
from gocmpc.backends.ur5e.safety import ClearanceError, ClearanceGuard, lab_agent
from gocmpc.errors import BackendError
from gocmpc.geometry.bodies import PointBody, UR5eBody, make_body
from gocmpc.geometry.clearance import pairwise_clearance
from gocmpc.geometry.ur5e import relative_angles
from gocmpc.ir.scene import AgentInfo, ObjectInfo, sample_scene
from gocmpc.mpc.interface import AgentCommand
from gocmpc.mpc.runner import run_episode

ROOT = Path(__file__).resolve().parents[2]

# Two arms facing each other across the table (as in specs/block_stacking.yaml), with
# workspace boxes that meet in the middle: they start 0.3 m apart and can be driven together.
LAB = """
agents:
  left:
    ip: 10.0.0.1
    base: [0.0, -0.5, 0.0, 0.0, 0.0, 1.5708]
    tcp_offset: [0.0, 0.0, 0.09, 0.0, 0.0, 0.0]
    max_speed: 0.5
    max_accel: 4.0
    workspace: {{lower: [-0.3, -0.4, 0.05], upper: [0.3, 0.1, 0.4]}}
    servo: {{frequency: 125}}
  right:
    ip: 10.0.0.2
    base: [0.0, 0.5, 0.0, 0.0, 0.0, -1.5708]
    tcp_offset: [0.0, 0.0, 0.09, 0.0, 0.0, 0.0]
    max_speed: 0.5
    max_accel: 4.0
    workspace: {{lower: [-0.3, -0.1, 0.05], upper: [0.3, 0.4, 0.4]}}
    servo: {{frequency: 125}}
keypoints: {{host: 127.0.0.1, port: 0, max_age: 1.0, startup_timeout: 1.0}}
safety: {{plan_deadline: 0.5, max_servo_gap: 0.5, watchdog_frequency: 2.0,
         min_clearance: {clearance}, on_clearance_violation: {policy},
         max_refusals: {refusals}}}
"""


def make_config(clearance: str = "0.02", policy: str = "hold", refusals: int = 20):
    return parse_robots(LAB.format(clearance=clearance, policy=policy, refusals=refusals),
                        "lab.yaml")


def make_scene():
    agents = tuple(AgentInfo(n, "ur5e", b, "xyz", s, 0.5, 1.0, 0.85) for n, b, s in (
        ("left", (0.0, -0.5, 0.0, 0.0, 0.0, 1.5708), (0.0, -0.15, 0.225)),
        ("right", (0.0, 0.5, 0.0, 0.0, 0.0, -1.5708), (0.0, 0.15, 0.225))))
    red = ObjectInfo("red", "box", (0.04, 0.04, 0.04), (0.5, 0.1, 0.02), (0, 0, 0),
                     {"center": (0.0, 0.0, 0.0)})
    return sample_scene(agents, (red,), seed=0)


class Rig:
    def __init__(self, dry_run: bool = False, clearance: str = "0.02", policy: str = "hold",
                 refusals: int = 20):
        self.config = make_config(clearance, policy, refusals)
        self.lab = FakeLab.for_config(self.config)
        self.backend = UR5eBackend(self.config, factory=FakeRTDEFactory(self.lab),
                                   dry_run=dry_run)
        self.backend.receiver.start()
        self.publisher = Publisher(self.backend.keypoint_port)

    def arm(self, name):
        return self.lab.arms[self.config.agents[name].ip]

    def close(self):
        self.backend.close()
        self.publisher.close()


@pytest.fixture
def rig():
    made = []

    def make(**kw):
        r = Rig(**kw)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def _plans(obs, goals, speed=0.4):
    return {n: line_plan(obs.agents[n].position, g, speed, accel=4.0) for n, g in goals.items()}


def test_arms_report_joints_from_getactualq_that_reach_the_tcp(rig):
    r = rig()
    obs = r.backend.start(make_scene())
    for name in ("left", "right"):
        state = obs.agents[name]
        assert state.joints is not None and state.joints.shape == (6,)
        cfg = r.config.agents[name]
        body = UR5eBody(AgentInfo(name, "ur5e", cfg.base, "xyz", (0, 0, 0), 1, 1, 1))
        # lab tcp_offset 0.09 m along the flange z = the body model's TCP
        np.testing.assert_allclose(body.tool_poses(state.joints[None])[0, :3, 3],
                                   state.position, atol=1e-6)


def test_clear_commands_pass_and_their_clearance_is_recorded(rig):
    r = rig()
    obs = r.backend.start(make_scene())
    goals = {"left": np.array([0.1, -0.2, 0.2]), "right": np.array([-0.1, 0.2, 0.2])}
    for _ in range(4):
        r.backend.command(_plans(obs, goals))
        r.backend.advance(0.05)
        obs = r.backend.observe()
    check = r.backend.last_clearance
    assert check is not None and not check.unreachable
    assert check.clearance.distance > 0.1
    assert {check.clearance.first[0], check.clearance.second[0]} == {"left", "right"}
    assert r.arm("left").motion_calls().count("servoL") > 0


def test_arms_commanded_into_each_other_are_halted_naming_both(rig):
    r = rig()
    obs = r.backend.start(make_scene())
    # both TCPs head for the same point in the middle of the table
    goals = {"left": np.array([0.0, 0.02, 0.225]), "right": np.array([0.0, -0.02, 0.225])}
    with pytest.raises(ClearanceError) as info:
        for _ in range(40):
            r.backend.command(_plans(obs, goals))
            r.backend.advance(0.05)
            obs = r.backend.observe()
    err = info.value
    assert isinstance(err, BackendError)  # the CLI maps it to exit code 3
    assert set(err.arms) == {"left", "right"}
    assert "'left'" in str(err) and "'right'" in str(err) and "min_clearance" in str(err)
    assert err.clearance.distance < 0.02
    # refused before the bodies met: the measured arms are still apart
    joints = {n: r.backend.arms[n].joints for n in ("left", "right")}
    now = pairwise_clearance({n: r.backend.guard.capsules(n, q[None])
                              for n, q in joints.items()})
    assert now.distance > 0.0
    # every arm was stopped and the run cannot go on
    for name in ("left", "right"):
        assert "servoStop" in r.arm(name).motion_calls()
    with pytest.raises(BackendError):
        r.backend.observe()
    assert any(e.kind == "refused" for e in r.backend.events.events())


def test_dry_run_logs_the_clearance_it_would_have_had(rig):
    r = rig(dry_run=True)
    obs = r.backend.start(make_scene())
    goals = {"left": np.array([0.0, 0.02, 0.225]), "right": np.array([0.0, -0.02, 0.225])}
    # in a dry run nothing moves, so the plan always starts at the measured pose
    r.backend.command(_plans(obs, {"left": np.array([0.1, -0.2, 0.2])}))
    clear = r.backend.events.events(kind="clearance")
    assert clear and "would refuse" not in clear[-1].detail and " m at +" in clear[-1].detail
    plans = {n: AgentCommand(np.tile(g, (10, 1)), np.zeros((10, 3)), np.zeros((10, 3)), 0.05)
             for n, g in goals.items()}
    r.backend.command(plans)  # no exception: a dry run only logs
    last = r.backend.events.events(kind="clearance")[-1]
    assert "would refuse" in last.detail and "'left'" in last.detail and "'right'" in last.detail
    assert r.arm("left").motion_calls() == [] and r.arm("right").motion_calls() == []


def test_guard_matches_the_body_model_and_checks_between_knots():
    config = make_config()
    guard = ClearanceGuard(dict(config.agents), 0.02)
    bodies = {n: UR5eBody(AgentInfo(n, "ur5e", config.agents[n].base, "xyz", (0, 0, 0), 1, 1, 1))
              for n in ("left", "right")}
    start = {"left": np.array([0.0, -0.15, 0.225]), "right": np.array([0.0, 0.15, 0.225])}
    joints = {n: bodies[n].at_pose(start[n][None], np.zeros((1, 3)))[1][0] for n in start}
    poses = {n: (start[n], np.zeros(3)) for n in start}
    # between two knots far to either side the left gripper sweeps right under the right one:
    # only samples between the knots see it
    plan = AgentCommand(np.array([[-0.3, 0.0, 0.225], [0.3, 0.0, 0.225]]),
                        np.zeros((2, 3)), np.zeros((2, 3)), 0.4)
    sparse = ClearanceGuard(dict(config.agents), 0.02, substeps=1).check({"left": plan},
                                                                        joints, poses)
    dense = ClearanceGuard(dict(config.agents), 0.02, substeps=2).check({"left": plan},
                                                                       joints, poses)
    assert sparse.clearance.distance > 0.05
    assert dense.clearance.distance < 0.0 and dense.at == pytest.approx(0.6)
    # at the measured posture the guard's arm capsules are the body model's
    result = guard.check({}, joints, poses)
    caps = {n: bodies[n].at_joints(joints[n][None]) for n in joints}
    want = pairwise_clearance(caps).distance
    tool_free = pairwise_clearance({n: guard.capsules(n, joints[n][None]).select(
        range(len(caps[n]))) for n in joints}).distance
    assert tool_free == pytest.approx(want)
    assert result.clearance.distance <= want


def test_arms_left_too_close_may_move_apart_but_not_closer(rig):
    from gocmpc.backends.ur5e.frames import BaseFrame

    r = rig()
    # restart both fake arms with their grippers' capsules 1 cm apart, below the 2 cm limit
    starts = {"left": np.array([0.0, -0.105, 0.225]), "right": np.array([0.0, 0.105, 0.225])}
    for name, p in starts.items():
        cfg = r.config.agents[name]
        r.lab.add(cfg.ip, BaseFrame.from_pose(cfg.base, cfg.neutral).world_to_base_pose(
            p, np.zeros(3)))
    obs = r.backend.start(make_scene())
    apart = {"left": np.array([0.0, -0.25, 0.225]), "right": np.array([0.0, 0.25, 0.225])}
    r.backend.command(_plans(obs, apart))  # opens the gap: accepted
    check = r.backend.last_clearance
    assert 0.0 < check.now.distance < 0.02 and check.violation is None
    r.backend.advance(0.05)
    obs = r.backend.observe()
    r.backend.command(_plans(obs, {"left": np.array([0.0, -0.05, 0.225])}))  # closer: held
    assert r.backend.last_clearance.violation is not None
    refused = [e for e in r.backend.events.events() if e.kind == "refused"]
    assert len(refused) == 1 and "holding every arm" in refused[0].detail
    for name in ("left", "right"):
        assert r.arm(name).motion_calls()[-1] == "servoStop"
        assert r.backend.arms[name].plan is None  # nothing left to resume
    before = {n: obs.agents[n].position for n in ("left", "right")}
    time.sleep(0.1)  # the servo threads tick ~12 times meanwhile and send nothing
    obs = r.backend.observe()
    for name in ("left", "right"):
        assert r.arm(name).motion_calls()[-1] == "servoStop"
    gap = np.linalg.norm(obs.agents["left"].position - obs.agents["right"].position)
    assert gap >= np.linalg.norm(before["left"] - before["right"]) - 1e-3
    r.backend.command(_plans(obs, apart))  # opening the gap again is accepted, and resumes
    assert r.backend.last_clearance.violation is None
    deadline = time.monotonic() + 5.0  # the next servo tick, however late it comes
    while r.arm("left").motion_calls()[-1] != "servoL" and time.monotonic() < deadline:
        time.sleep(0.01)
    assert r.arm("left").motion_calls()[-1] == "servoL"
    assert not r.backend.events.events(kind="fault")


def test_persistent_refusals_halt_every_arm_and_the_run(rig):
    r = rig(refusals=3)
    obs = r.backend.start(make_scene())
    goals = {"left": np.array([0.0, 0.02, 0.225]), "right": np.array([0.0, -0.02, 0.225])}
    refused = 0
    with pytest.raises(ClearanceError, match="left.*right.*would be"):
        for _ in range(40):
            r.backend.command(_plans(obs, goals))
            refused += r.backend.last_clearance.violation is not None
            r.backend.advance(0.05)
            obs = r.backend.observe()
    assert refused == 2  # two held, the third halts
    kinds = [e.kind for e in r.backend.events.events()]
    assert kinds.count("refused") == 3 and "fault" in kinds
    with pytest.raises(BackendError):
        r.backend.observe()


def test_halt_policy_halts_at_the_first_refusal(rig):
    r = rig(policy="halt")
    obs = r.backend.start(make_scene())
    goals = {"left": np.array([0.0, 0.02, 0.225]), "right": np.array([0.0, -0.02, 0.225])}
    with pytest.raises(ClearanceError):
        for _ in range(40):
            r.backend.command(_plans(obs, goals))
            r.backend.advance(0.05)
            obs = r.backend.observe()
    assert [e.kind for e in r.backend.events.events()].count("refused") == 1


# robots/lab.yaml's tools: TCPs 0.15 m and 0.16 m from the flange (a Hand-E, a Robotiq 2F),
# 5 cm tool capsules; bases as specs/swap_blocks.yaml's
LAB_TOOLS = """
agents:
  left:
    ip: 10.0.0.1
    base: [0.0, -0.5, 0.0, 0.0, 0.0, 0.0]
    tcp_offset: [0.0, 0.0, 0.15, 0.0, 0.0, 0.0]
    tool_radius: 0.05
    workspace: {lower: [-0.85, -1.35, 0.0], upper: [0.85, 0.35, 0.85]}
  right:
    ip: 10.0.0.2
    base: [0.0, 0.5, 0.0, 0.0, 0.0, 0.0]
    tcp_offset: [0.0, 0.0, 0.16, 0.0, 0.0, 0.0]
    tool_radius: 0.05
    workspace: {lower: [-0.85, -0.35, 0.0], upper: [0.85, 1.35, 0.85]}
keypoints: {host: 127.0.0.1, port: 0}
"""


def test_the_backend_describes_the_bodies_its_guard_checks():
    config = parse_robots(LAB_TOOLS, "lab.yaml")
    backend = UR5eBackend(config, factory=FakeRTDEFactory(FakeLab.for_config(config)))
    spec_agents = make_scene().agents  # the spec's bases differ from the lab's
    described = backend.describe_agents(spec_agents)
    assert [a.name for a in described] == ["left", "right"]
    guard = ClearanceGuard(dict(config.agents), 0.02)
    rng = np.random.default_rng(3)
    q = rng.uniform(-2.0, 2.0, (4, 6))
    for info in described:
        cfg = config.agents[info.name]
        assert info.base == tuple(cfg.base) and info.tcp_offset == cfg.tcp_offset[2]
        ours = make_body(info).at_joints(q)  # what the controller's collision model builds
        theirs = guard.capsules(info.name, q)
        assert ours.names == theirs.names and ours.names[-1] == "tool"
        np.testing.assert_array_equal(ours.a, theirs.a)
        np.testing.assert_array_equal(ours.b, theirs.b)
        np.testing.assert_array_equal(ours.radius, theirs.radius)
        # the tool capsule runs from the flange to the lab's TCP
        tcp = make_body(info).tool_poses(q)[:, :3, 3]
        np.testing.assert_allclose(ours.b[:, -1], tcp, atol=1e-12)
        assert ours.radius[-1] == cfg.tool_radius
    # the palm and fingers stand at the TCP as on the simulated arm (the floating gripper
    # at the same TCP pose): a grasp sees the same gripper
    body = make_body(described[0])
    tool = body.tool_poses(q)
    angles = np.array([relative_angles(t[:3, :3]) for t in tool])
    sim, _ = PointBody(described[0]).at_pose(tool[:, :3, 3], angles)
    lab = body.at_joints(q)
    for name in sim.names:
        i, j = lab.index(name), sim.index(name)
        np.testing.assert_allclose(lab.a[:, i], sim.a[:, j], atol=1e-12)
        np.testing.assert_allclose(lab.b[:, i], sim.b[:, j], atol=1e-12)


class _LabWorld(KinematicWorld):
    """The kinematic world with the lab's arms (LAB_TOOLS): its joints are those of arms with
    the lab's TCPs, as the fake lab's getActualQ; the controller is not told of them."""

    config = parse_robots(LAB_TOOLS, "lab.yaml")

    def start(self, scene):
        agents = tuple(lab_agent(a, self.config.agents[a.name]) for a in scene.agents)
        return super().start(dataclasses.replace(scene, agents=agents))


class _DescribedLabWorld(_LabWorld):
    """... and the controller is told (as by UR5eBackend.describe_agents)."""

    def describe_agents(self, agents):
        return tuple(lab_agent(a, self.config.agents[a.name]) for a in agents)


@pytest.mark.slow
def test_crossing_carries_are_planned_clear_of_the_guard_with_the_lab_bodies():
    """swap_blocks' two carries cross in the middle of the table. Planned with the simulated
    gripper (TCP 9 cm from the flange, no tool capsule), the plans the guard checks on the
    lab's arms come within min_clearance of a 5 cm tool capsule in most cycles of the
    crossing; planned with the bodies the backend describes, never. (Frozen clock, sync
    planners: the same run every time; the guard checks every cycle's commands at the
    measured joints, as the backend would before sending them.)"""
    from gocmpc_cli.common import load_goc

    _, goc = load_goc(ROOT / "specs" / "swap_blocks.yaml")
    refused: dict[str, list[str]] = {}
    for world in (_LabWorld(), _DescribedLabWorld()):
        guard = ClearanceGuard(dict(world.config.agents), 0.02)
        out = refused.setdefault(type(world).__name__, [])

        def on_cycle(obs, result, guard=guard, out=out):
            check = guard.check(result.commands, {a: s.joints for a, s in obs.agents.items()},
                                {a: (s.position, s.angles) for a, s in obs.agents.items()})
            if (err := guard.refusal(check)) is not None:
                out.append(str(err))

        r = run_episode(goc, world, seed=0, on_cycle=on_cycle, time_limit=30.0)
        assert r.success, r.reason
        out.append(f"cycles {r.cycles}")
    old, new = refused["_LabWorld"], refused["_DescribedLabWorld"]
    assert len(old) > 20 and sum("/tool " in e for e in old) > 20, old[:3]
    assert not any("/tool " in e for e in new), new
