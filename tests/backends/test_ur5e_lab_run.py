"""The controller through the UR5e backend against a simulated lab (fake arms + FakeScene).

Objects follow the fake grippers (:class:`~gocmpc.backends.ur5e.fake_scene.FakeScene`) and
their keypoints reach the backend over the real UDP stream on 127.0.0.1, in the lab file's
``camera`` frame, as a user's tracker would send them.
"""

from __future__ import annotations

import itertools
import time
from pathlib import Path

import numpy as np
import pytest

from gocmpc.backends.ur5e import UR5eBackend, parse_robots
from gocmpc.backends.ur5e.fake import FakeLab, FakeRTDEFactory
from gocmpc.backends.ur5e.fake_scene import FakeScene, gripper_closed
from gocmpc.backends.ur5e.frames import BaseFrame
from gocmpc.backends.ur5e.stream import KeypointReceiver
from gocmpc.errors import BackendError
from gocmpc.ir.scene import AgentInfo, ObjectInfo, sample_scene
from gocmpc.mpc.runner import run_episode
from gocmpc_cli.common import load_goc

ROOT = Path(__file__).resolve().parents[2]

# block_stacking.yaml's agents' bases; one gripper of each kind. The workspace boxes are the
# controller's own (reach 0.85 m around the base, z >= 0): the controller does not know the
# lab's boxes, and a smaller box clamps its plans, which it then chases round the walls
# (docs/real-robot.md, known limitations). Servo watchdogs loose enough for a loaded 2-core
# CI machine (the controller shares the interpreter with the servo threads). TCP offsets and
# tool capsules as robots/lab.yaml's (a Hand-E 0.15 m, a Robotiq 2F 0.16 m, 5 cm capsules):
# the controller plans with them (UR5eBackend.describe_agents), and a TCP on the flange
# would put the wrist at the table at every grasp.
LAB = """
agents:
  left:
    ip: 10.0.0.1
    base: [0.0, -0.5, 0.0, 0.0, 0.0, 0.0]
    tcp_offset: [0.0, 0.0, 0.15, 0.0, 0.0, 0.0]
    tool_radius: 0.05
    gripper: {kind: digital_output, close_pins: [0], open_pins: [1]}
    max_speed: 0.5
    max_accel: 2.0
    workspace: {lower: [-0.85, -1.35, 0.0], upper: [0.85, 0.35, 0.85]}
    servo: {frequency: 125}
  right:
    ip: 10.0.0.2
    base: [0.0, 0.5, 0.0, 0.0, 0.0, 0.0]
    tcp_offset: [0.0, 0.0, 0.16, 0.0, 0.0, 0.0]
    tool_radius: 0.05
    gripper: {kind: robotiq}
    max_speed: 0.5
    max_accel: 2.0
    workspace: {lower: [-0.85, -0.35, 0.0], upper: [0.85, 1.35, 0.85]}
    servo: {frequency: 125}
keypoints:
  host: 127.0.0.1
  port: 0
  max_age: 0.5
  startup_timeout: 3.0
  frames: {camera: [0.6, 0.0, 0.9, 3.14159265, 0.0, 1.5708]}
safety: {plan_deadline: 0.5, max_servo_gap: 0.5, watchdog_frequency: 2.0}
"""


def make_lab(config, scene) -> FakeLab:
    """Fake arms with their TCPs at the scene's start positions, tool down."""
    lab = FakeLab()
    for agent in scene.agents:
        cfg = config.agents[agent.name]
        frame = BaseFrame.from_pose(cfg.base, cfg.neutral)
        lab.add(cfg.ip, frame.world_to_base_pose(np.array(agent.start), np.zeros(3)))
    return lab


def test_fake_scene_carries_a_block_and_publishes_it_in_the_camera_frame():
    config = parse_robots(LAB, "lab.yaml")
    agent = AgentInfo("left", "ur5e", (0.0, -0.5, 0, 0, 0, 0), "xyz", (0.4, -0.2, 0.05),
                      0.5, 2.0, 0.85)
    red = ObjectInfo("red", "box", (0.05,) * 3, (0.4, -0.2, 0.03), (0, 0, 0),
                     {"center": (0, 0, 0), "top": (0, 0, 0.025)})
    scene = sample_scene((agent,), (red,), seed=0)
    lab = make_lab(config, scene)
    factory = FakeRTDEFactory(lab)
    control, io = factory.control("10.0.0.1", 125.0), factory.io("10.0.0.1")
    frame = BaseFrame.from_pose(config.agents["left"].base)
    receiver = KeypointReceiver(config.keypoints)
    receiver.start()
    world = FakeScene(lab, config, scene, receiver.port, frame="camera")
    try:
        world.update()
        assert world.attached == {}
        io.setStandardDigitalOut(0, True)  # close, 2 cm from the centre: grasped
        io.setStandardDigitalOut(1, False)
        assert gripper_closed(lab.arms["10.0.0.1"], config.agents["left"])
        world.update()
        assert set(world.attached) == {"red.center", "red.top"}
        goal = np.array([0.5, 0.0, 0.2])
        control.servoL(frame.world_to_base_pose(goal, [0.0, 0.0, 0.5]), 0.5, 1.0, 1e-4, 0.1, 300)
        time.sleep(0.01)  # the fake's servo segment is over
        world.update()
        np.testing.assert_allclose(world.snapshot()["red.center"], goal + [0, 0, -0.02],
                                   atol=1e-9)  # rigid, including the tool's yaw
        io.setStandardDigitalOut(0, False)
        world.update()
        assert world.attached == {}
        control.servoL(frame.world_to_base_pose(goal + [0, 0, 0.1], np.zeros(3)), 0.5, 1.0, 1e-4,
                       0.1, 300)
        time.sleep(0.01)
        world.update()
        world.publish()
        assert receiver.wait_for(["red.center", "red.top"], 2.0) == []
        got = receiver.fresh()
        np.testing.assert_allclose(got["red.center"], goal + [0, 0, -0.02], atol=1e-6)
        np.testing.assert_allclose(got["red.top"], goal + [0, 0, 0.005], atol=1e-6)
        assert world.grasps == [("left", "red")]
    finally:
        world.stop()
        receiver.stop()


def _bar_between_two_arms():
    """A fake lab with left (digital outputs) and right (Robotiq) at the two ends of a bar;
    returns left's IO interface, right's fake arm and the scene (never started: nothing is
    sent, each test polls it with ``update``)."""
    config = parse_robots(LAB, "lab.yaml")
    agents = tuple(AgentInfo(n, "ur5e", (0.0, y, 0, 0, 0, 0), "xyz", (x, 0.0, 0.02), 0.5, 2.0,
                             0.85) for n, y, x in (("left", -0.5, 0.28), ("right", 0.5, 0.52)))
    bar = ObjectInfo("bar", "box", (0.3, 0.04, 0.04), (0.4, 0.0, 0.02), (0, 0, 0),
                     {"near_end": (-0.12, 0, 0), "far_end": (0.12, 0, 0)})
    scene = sample_scene(agents, (bar,), seed=0)
    lab = make_lab(config, scene)
    left_io = FakeRTDEFactory(lab).io("10.0.0.1")
    right = lab.arms["10.0.0.2"]
    world = FakeScene(lab, config, scene, 9, frame="camera")  # never started: nothing sent
    return left_io, right, world


def test_fake_scene_hands_a_bar_over_seen_in_one_poll():
    """Right opens and left closes between two polls: left, listed first, takes the bar."""
    left_io, right, world = _bar_between_two_arms()
    try:
        right.gripper_position = 255
        world.update()
        assert {a for a, _ in world.attached.values()} == {"right"}
        right.gripper_position = 0
        left_io.setStandardDigitalOut(1, False)
        left_io.setStandardDigitalOut(0, True)
        world.update()
        assert {k: a for k, (a, _) in world.attached.items()} == {"bar.near_end": "left",
                                                                  "bar.far_end": "left"}
        assert world.grasps == [("right", "bar"), ("left", "bar")]
    finally:
        world.stop()


def test_fake_scene_hands_a_bar_over_when_the_giver_opens_after_the_taker_holds():
    """Left closes on the bar right holds; right opens a poll later: left then holds it."""
    left_io, right, world = _bar_between_two_arms()
    try:
        right.gripper_position = 255
        world.update()
        left_io.setStandardDigitalOut(1, False)
        left_io.setStandardDigitalOut(0, True)
        world.update()
        assert {a for a, _ in world.attached.values()} == {"right"}  # both hold: right's
        right.gripper_position = 0
        world.update()
        assert {a for a, _ in world.attached.values()} == {"left"}
        assert world.grasps == [("right", "bar"), ("left", "bar")]
        left_io.setStandardDigitalOut(0, False)
        world.update()
        assert world.attached == {}  # let go by both: the bar lies where it was
        right.gripper_position = 255  # right, still at the bar's end, closes on it again
        world.update()
        assert {a for a, _ in world.attached.values()} == {"right"}
        assert world.grasps == [("right", "bar"), ("left", "bar"), ("right", "bar")]
    finally:
        world.stop()


def block_stacking_rig():
    config = parse_robots(LAB, "lab.yaml")
    _, goc = load_goc(ROOT / "specs" / "block_stacking.yaml")
    scene = goc.sample_scene(0)
    lab = make_lab(config, scene)
    backend = UR5eBackend(config, factory=FakeRTDEFactory(lab))
    backend.receiver.start()  # bind the ephemeral port so the fake tracker knows it
    world = FakeScene(lab, config, scene, backend.keypoint_port, frame="camera")
    return config, goc, lab, backend, world


def test_protective_stop_mid_run_halts_block_stacking_naming_the_arm():
    config, goc, lab, backend, world = block_stacking_rig()
    left, right = lab.arms["10.0.0.1"], lab.arms["10.0.0.2"]
    start = np.array(left.pose()[:3])
    cycles = []

    def on_cycle(obs, result):
        cycles.append(obs)
        if len(cycles) == 30:  # 1.5 s into the run, both arms under way
            right.protective_stop()

    with world:
        with pytest.raises(BackendError, match="arm 'right': protective stop"):
            run_episode(goc, backend, seed=0, on_cycle=on_cycle, time_limit=30.0)
    assert len(cycles) >= 30
    assert set(cycles[-1].keypoints) == {"blue.center", "green.center", "red.center"}
    assert backend.receiver.received > 10  # the keypoints came over the UDP stream
    assert np.linalg.norm(np.array(left.pose()[:3]) - start) > 0.02  # the arms had moved
    assert backend.events.events("right", "fault")
    for arm in (left, right):  # both stopped; nothing retried motion
        calls = arm.call_names()
        assert "stopScript" in calls
        last_stop = max(i for i, c in enumerate(calls) if c in ("servoStop", "stopScript"))
        assert "servoL" not in calls[last_stop + 1:]
    assert "servoStop" in left.call_names()


def test_block_stacking_succeeds_through_the_ur5e_backend():
    config, goc, lab, backend, world = block_stacking_rig()
    with world:
        result = run_episode(goc, backend, seed=0, time_limit=50.0)
    assert result.success, result.reason
    assert {obj for _, obj in world.grasps} == {"blue", "red", "green"}
    truth = world.snapshot()  # where the fake scene really has the blocks
    np.testing.assert_allclose(truth["blue.center"][:2], [0.33, 0.0], atol=0.02)
    for lower, upper in (("blue", "red"), ("red", "green")):
        np.testing.assert_allclose(truth[f"{upper}.center"],
                                   truth[f"{lower}.center"] + [0, 0, 0.05], atol=0.02)
    assert world.attached == {}  # every block released
    assert backend.receiver.received > 100  # keypoints arrived over the UDP stream
    assert not backend.events.events(kind="fault")
    # planned with the guard's bodies, no plan comes within its min_clearance
    assert not backend.events.events(kind="refused")
    for arm in lab.arms.values():
        assert arm.call_names().count("stopScript") == 1  # closed cleanly at the end


class _Recorded:
    """A gripper driver that appends every call and answer to ``calls`` (shared by the arms,
    so it is the order the backend made them in: all on the controller thread)."""

    def __init__(self, arm: str, driver, calls: list):
        self._arm, self._driver, self._calls = arm, driver, calls

    def set_closed(self, closed: bool) -> None:
        self._driver.set_closed(closed)
        self._calls.append((self._arm, "close" if closed else "open", None))

    def holding(self):
        got = self._driver.holding()
        self._calls.append((self._arm, "holding", got))
        return got

    def opened(self):
        got = self._driver.opened()
        self._calls.append((self._arm, "opened", got))
        return got

    def __getattr__(self, name):  # status, close
        return getattr(self._driver, name)


class RecordingBackend(UR5eBackend):
    """The UR5e backend that records its gripper calls, and with each observation how many
    there were by then."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.gripper_calls: list[tuple[str, str, bool | None]] = []
        self.seen: list[tuple[int, object]] = []

    def start(self, scene):
        obs = super().start(scene)
        for name, arm in self.arms.items():
            arm.gripper = _Recorded(name, arm.gripper, self.gripper_calls)
        return obs

    def observe(self):
        obs = super().observe()
        self.seen.append((len(self.gripper_calls), obs))
        return obs


ROBOTIQ_POLLS = 8  # the Robotiq taker reads "moving" this many times after each move


@pytest.mark.parametrize(("task", "giver", "taker"), [("handover", "left", "right"),
                                                      ("handover_mirrored", "right", "left")])
def test_std_handover_waits_for_the_taker_to_hold_through_the_ur5e_backend(task, giver, taker):
    """std's one-stage hand-over on the fake lab, with a taker whose close takes a while to
    take hold (handover: right, a Robotiq that reads "moving" ROBOTIQ_POLLS times;
    mirrored: left, digital outputs with close_time 1.0 s): the giver opens only once the
    taker holds, both arms hold still meanwhile, and the taker carries the bar to its place.
    """
    config = parse_robots(LAB, "lab.yaml")
    _, goc = load_goc(ROOT / "specs" / "std" / f"{task}.yaml")
    scene = goc.sample_scene(0)
    lab = make_lab(config, scene)
    lab.arms[config.agents["right"].ip].gripper_polls_to_stop = ROBOTIQ_POLLS
    backend = RecordingBackend(config, factory=FakeRTDEFactory(lab))
    backend.receiver.start()
    world = FakeScene(lab, config, scene, backend.keypoint_port, frame="camera")
    with world:
        result = run_episode(goc, backend, seed=0, time_limit=40.0)
    assert result.success, result.reason
    assert not backend.events.events(kind="fault")
    assert not backend.events.events(kind="refused")
    assert world.grasps == [(giver, "bar"), (taker, "bar")]  # taken once, never dropped
    calls = backend.gripper_calls
    close = calls.index((taker, "close", None))
    opens = [i for i, c in enumerate(calls) if c == (giver, "open", None)]
    assert len(opens) == 1  # the giver let go once, in the hand-over
    (release,) = opens
    assert close < release
    asked = [got for arm, what, got in calls[close:release] if arm == taker and what == "holding"]
    if taker == "right":  # the Robotiq: released at the poll that saw the object
        assert asked == [False] * ROBOTIQ_POLLS + [True]
    else:  # digital outputs cannot tell: the giver waited close_time
        assert asked and set(asked) == {None}
        (done,) = [e.detail for e in backend.events.events(giver, "handover")
                   if e.detail.startswith("opened")]
        assert float(done.split()[1]) >= config.agents[taker].gripper.close_time - 0.005
    # from the taker's close until it reports holding, the controller holds both arms where
    # they are (before the observations reported the grippers as they are, the arms went
    # 4-24 cm in the second after the exchange, pulling the bar between them, and the run
    # ended in a fault). What is left is an arm's braking if it still moved when the
    # exchange fired.
    window = list(itertools.takewhile(lambda o: not o.agents[taker].gripper_closed,
                                      [obs for n, obs in backend.seen if n > close]))
    if taker == "right":  # one poll per observation
        assert len(window) >= ROBOTIQ_POLLS
    else:  # the close takes close_time of the fake lab's clock, however many cycles fit in
        # it on this machine: the window spans it but for the cycle before and after it
        times = [o.time for _, o in backend.seen]
        gap = max(b - a for a, b in itertools.pairwise(times))
        close_time = config.agents[taker].gripper.close_time
        assert len(window) >= 3 and window[-1].time - window[0].time >= close_time - 2 * gap
    for arm in (giver, taker):
        start = window[0].agents[arm].position
        moved = max(float(np.linalg.norm(o.agents[arm].position - start)) for o in window)
        assert moved < 0.02, f"{arm} moved {moved * 1e3:.0f} mm during the exchange"
