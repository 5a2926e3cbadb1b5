"""UR5eBackend against the fake arms, with keypoints over a real UDP socket on 127.0.0.1."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from gocmpc.backends.ur5e import FAKE_ENV, UR5eBackend, check_robots, parse_robots
from gocmpc.backends.ur5e.backend import RealRTDEFactory, default_factory
from gocmpc.backends.ur5e.fake import FakeLab, FakeRTDEFactory
from gocmpc.backends.ur5e.stream import KeypointPublisher
from gocmpc.errors import BackendError, SafetyError
from gocmpc.ir.scene import AgentInfo, ObjectInfo, sample_scene
from gocmpc.mpc.interface import AgentCommand, Backend, DisturbanceAction

LAB = """
agents:
  left:
    ip: 10.0.0.1
    base: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    gripper: {{kind: digital_output, close_pins: [0], open_pins: [1], close_time: {do_close}}}
    max_speed: 0.25
    max_accel: 2.0
    workspace: {{lower: [0.3, -0.2, 0.05], upper: [0.6, 0.2, 0.4]}}
    servo: {{frequency: 500}}
  right:
    ip: 10.0.0.2
    base: [1.0, 0.0, 0.0, 0.0, 0.0, 3.14159265358979]
    gripper: {{kind: robotiq, close_time: {robotiq_close}}}
    max_speed: 0.25
    max_accel: 2.0
    workspace: {{lower: [0.4, -0.2, 0.05], upper: [0.7, 0.2, 0.4]}}
    servo: {{frequency: 125}}
keypoints: {{host: 127.0.0.1, port: 0, max_age: {max_age}, startup_timeout: 1.0,
            silence_timeout: {silence}}}
safety: {{plan_deadline: {deadline}, on_workspace_violation: {violation}, max_servo_gap: 0.2,
         watchdog_frequency: 2.0, min_clearance: {clearance}}}
"""

KEY = "red.center"


def make_config(max_age: float = 0.3, deadline: float = 0.3, violation: str = "clamp",
                clearance: str = "null", silence: float = 2.0, do_close: float = 1.0,
                robotiq_close: float = 2.0):
    # The two arms' TCPs start 0.1 m apart and share their workspace boxes: a rig for the servo
    # path, not a physical layout, so the arm-to-arm clearance check is off unless asked for
    # (tests/backends/test_ur5e_clearance.py tests it on a layout where it can pass).
    return parse_robots(LAB.format(max_age=max_age, deadline=deadline, violation=violation,
                                   clearance=clearance, silence=silence, do_close=do_close,
                                   robotiq_close=robotiq_close), "lab.yaml")


def make_scene(agents=("left", "right")):
    infos = {"left": AgentInfo("left", "ur5e", (0, 0, 0, 0, 0, 0), "xyz", (0.45, 0, 0.2),
                               0.25, 1.0, 0.85),
             "right": AgentInfo("right", "ur5e", (1, 0, 0, 0, 0, np.pi), "xyz", (0.55, 0, 0.2),
                                0.25, 1.0, 0.85)}
    red = ObjectInfo("red", "box", (0.04, 0.04, 0.04), (0.5, 0.1, 0.02), (0, 0, 0),
                     {"center": (0.0, 0.0, 0.0)})
    return sample_scene(tuple(infos[a] for a in agents), (red,), seed=0)


class Publisher:
    """Sends red.center at 100 Hz over UDP until paused or stopped."""

    def __init__(self, port: int):
        self.pub = KeypointPublisher("127.0.0.1", port)
        self.running = threading.Event()
        self.running.set()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stop.wait(0.01):
            if self.running.is_set():
                self.pub.send({KEY: [0.5, 0.1, 0.02]})

    def close(self):
        self.stop.set()
        self.thread.join()
        self.pub.close()


class FakeClock:
    """The backend's gripper clock (s): moves only when a test says, so close_time is
    counted in steps, never on a loaded machine's wall clock."""

    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


class Rig:
    def __init__(self, agents=("left", "right"), dry_run=False, **cfg):
        self.config = make_config(**cfg)
        self.lab = FakeLab.for_config(self.config)
        self.clock = FakeClock()
        self.backend = UR5eBackend(self.config, factory=FakeRTDEFactory(self.lab), dry_run=dry_run,
                                   clock=self.clock)
        self.backend.receiver.start()  # bind the ephemeral port so the publisher knows it
        self.publisher = Publisher(self.backend.keypoint_port)
        self.scene = make_scene(agents)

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


def line_plan(start, goal, speed=0.2, horizon=10, dt=0.05, gripper=None, accel=1.0, v0=0.0):
    """A straight line from ``start`` to ``goal``: a trapezoidal speed profile (limits
    ``speed``, ``accel``) from initial speed ``v0``, sampled at dt * (1..H); (H, 3) arrays."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    d = goal - start
    dist = float(np.linalg.norm(d))
    u = d / dist if dist > 1e-9 else np.zeros(3)
    s, v, sub = 0.0, float(v0), dt / 50
    pos, vel = [], []
    for _ in range(horizon):
        for _ in range(50):
            v = min(speed, v + accel * sub, float(np.sqrt(2.0 * accel * max(dist - s, 0.0))))
            s = min(s + v * sub, dist)
        pos.append(start + s * u)
        vel.append(v * u)
    return AgentCommand(np.array(pos), np.array(vel), np.zeros((horizon, 3)), dt, gripper)


def run_loop(backend, goals, seconds, speed=0.2, gripper=None):
    obs = None
    for _ in range(int(seconds / 0.05)):
        obs = backend.observe()
        plans = {}
        for n, g in goals.items():
            a = obs.agents[n]
            d = g - a.position
            v0 = float(a.velocity @ d / max(np.linalg.norm(d), 1e-9))
            plans[n] = line_plan(a.position, g, speed, gripper=gripper, v0=max(v0, 0.0))
        backend.command(plans)
        backend.advance(0.05)
    return obs


def run_until(backend, goals, tol=2e-3, timeout=5.0):
    """Run cycles until every agent is within ``tol`` of its goal (or ``timeout`` s pass);
    a bounded wait, so a loaded machine makes the test slower, not red."""
    deadline = time.monotonic() + timeout
    settled = 0
    while time.monotonic() < deadline and settled < 3:  # settled: 3 windows in a row
        obs = run_loop(backend, goals, 0.1)
        near = all(np.linalg.norm(obs.agents[n].position - g) < tol for n, g in goals.items())
        settled = settled + 1 if near else 0
    return backend.observe()


def wait_for(predicate, timeout=1.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


def test_backend_satisfies_protocol(rig):
    assert isinstance(rig().backend, Backend)


def test_straight_line_motion_reaches_goal_with_udp_keypoints(rig):
    r = rig()
    obs = r.backend.start(r.scene)
    assert KEY in obs.keypoints
    np.testing.assert_allclose(obs.keypoints[KEY], [0.5, 0.1, 0.02])
    np.testing.assert_allclose(obs.agents["left"].position, [0.45, 0.0, 0.225], atol=1e-9)
    np.testing.assert_allclose(obs.agents["right"].position, [0.55, 0.0, 0.225], atol=1e-9)
    goals = {"left": np.array([0.5, 0.08, 0.15]), "right": np.array([0.6, -0.05, 0.3])}
    obs = run_until(r.backend, goals)
    for name, goal in goals.items():
        np.testing.assert_allclose(obs.agents[name].position, goal, atol=3e-3)
        np.testing.assert_allclose(obs.agents[name].angles, 0.0, atol=1e-6)
    # the right arm's base is turned by pi and shifted: its base-frame pose is not the world one
    right_base = np.array(r.arm("right").pose()[:3])
    np.testing.assert_allclose(right_base, [1.0 - 0.6, 0.05, 0.3], atol=3e-3)
    # the fake TCP never moved faster than the limit (small slack for timer jitter)
    for name in goals:
        assert r.arm(name).max_commanded_speed <= 0.25 * 1.05
    assert not r.backend.events.events(kind="fault")


def test_angles_are_applied_tool_down(rig):
    r = rig(agents=("left",))
    r.backend.start(r.scene)
    for _ in range(16):
        obs = r.backend.observe()
        p = obs.agents["left"].position
        cmd = AgentCommand(np.tile(p, (5, 1)), np.zeros((5, 3)),
                           np.tile([0.0, 0.0, 0.3], (5, 1)), 0.05)
        r.backend.command({"left": cmd})
        r.backend.advance(0.05)
    obs = r.backend.observe()
    np.testing.assert_allclose(obs.agents["left"].angles, [0.0, 0.0, 0.3], atol=2e-3)
    # tool z still points straight down in the world
    from gocmpc.backends.ur5e.frames import rotvec_to_matrix
    rot = rotvec_to_matrix(np.array(r.arm("left").pose()[3:]))
    np.testing.assert_allclose(rot[:, 2], [0, 0, -1], atol=1e-6)


def still(position, gripper):
    return line_plan(position, position, gripper=gripper)


def closed_left(r):
    """Whether the left arm's digital-output gripper is closed (DO0 high, DO1 low)."""
    return r.arm("left").digital_out == {("standard", 0): True, ("standard", 1): False}


def status_polls(arm):
    return sum(1 for name, args in arm.calls if name == "robotiq.get" and args == ("OBJ",))


def test_a_digital_output_gripper_is_observed_closed_close_time_after_the_close(rig):
    r = rig(agents=("left",), do_close=0.18)  # off the 0.05 s steps: no rounding at the edge
    obs = r.backend.start(r.scene)
    p = obs.agents["left"].position
    r.backend.command({"left": still(p, "close")})
    assert closed_left(r)  # sent at once
    shown = []
    for _ in range(6):  # the outputs cannot tell: closed is reported close_time later
        shown.append(r.backend.observe().agents["left"].gripper_closed)
        r.backend.command({"left": still(p, "close")})  # repeated, as the controller does
        r.clock.t += 0.05
    assert shown == [False, False, False, False, True, True]
    r.backend.command({"left": still(p, "open")})
    assert r.arm("left").digital_out == {("standard", 0): False, ("standard", 1): True}
    shown = []
    for _ in range(6):  # and it opens close_time after the open, till then it holds
        shown.append(r.backend.observe().agents["left"].gripper_closed)
        r.clock.t += 0.05
    assert shown == [True, True, True, True, False, False]


def test_a_robotiq_is_observed_closed_once_it_reports_the_object_and_open_once_opened(rig):
    r = rig(agents=("right",))
    obs = r.backend.start(r.scene)
    p = obs.agents["right"].position
    right = r.arm("right")
    right.gripper_polls_to_stop = 3  # OBJ reads "moving" three times after each move
    r.backend.command({"right": still(p, "close")})
    assert right.gripper_position == 255
    assert "robotiq.activate" in right.call_names()
    shown = []
    for _ in range(6):  # no time passes: only the Robotiq's report counts
        shown.append(r.backend.observe().agents["right"].gripper_closed)
        r.backend.command({"right": still(p, "close")})
    assert shown == [False, False, False, True, True, True]
    assert status_polls(right) == 4  # it is not asked once it reported the hold
    r.backend.command({"right": still(p, "open")})
    assert right.gripper_position == 0
    shown = [r.backend.observe().agents["right"].gripper_closed for _ in range(6)]
    assert shown == [True, True, True, False, False, False]
    assert status_polls(right) == 8
    assert not r.backend.events.events(kind="fault")


def test_a_lone_robotiq_close_that_never_holds_halts_the_run(rig):
    r = rig(agents=("right",), robotiq_close=0.52)
    obs = r.backend.start(r.scene)
    p = obs.agents["right"].position
    right = r.arm("right")
    right.gripper_finds_object = False  # a missed grasp: the fingers close on nothing
    r.backend.command({"right": still(p, "close")})
    cycles = 0
    with pytest.raises(BackendError) as raised:
        while cycles < 100:
            cycles += 1
            assert not r.backend.observe().agents["right"].gripper_closed
            r.backend.command({"right": still(p, "close")})
            r.clock.t += 0.05
    assert str(raised.value) == ("arm 'right': gripper reported no hold within its close_time "
                                 "0.52 s (fingers at the requested position: no object)")
    assert cycles == 12  # the poll 0.55 s after the close: past close_time
    assert "servoStop" in right.call_names()


def test_handover_opens_the_giver_only_once_the_taker_reports_holding(rig):
    r = rig()
    obs = r.backend.start(r.scene)
    pl, pr = obs.agents["left"].position, obs.agents["right"].position
    r.backend.command({"left": still(pl, "close"), "right": still(pr, "open")})
    assert closed_left(r)
    r.clock.t += 1.0  # left's close_time: it holds
    assert r.backend.observe().agents["left"].gripper_closed
    right = r.arm("right")
    right.gripper_polls_to_stop = 3  # the Robotiq reads "moving" three times, then holds
    goal = pl + np.array([0.0, 0.0, 0.02])
    # the one-stage hand-over: left opens and right closes in one command (right first
    # in the gripper order would not matter: closes are sent before opens)
    handover = {"left": line_plan(pl, goal, gripper="open"), "right": still(pr, "close")}
    r.backend.command(handover)
    assert right.gripper_position == 255
    assert closed_left(r), "the giver opened while the taker was still closing"
    polls, shown = [], []
    while len(polls) < 10:
        obs = r.backend.observe()
        polls.append(status_polls(right))
        shown.append((obs.agents["left"].gripper_closed, obs.agents["right"].gripper_closed))
        if not closed_left(r):
            break
        # the giver keeps its plan while it waits (the controller holds it still meanwhile)
        np.testing.assert_allclose(r.backend.arms["left"].plan.positions[-1], goal)
        r.backend.command(handover)  # the controller repeats the grippers every cycle
    assert polls == [1, 2, 3, 4]  # released at the fourth cycle, the poll that saw the object
    # the giver is reported closed while it waits, and the taker only once it holds
    assert shown == [(True, False)] * 3 + [(True, True)]
    assert r.arm("left").digital_out == {("standard", 0): False, ("standard", 1): True}
    r.backend.command(handover)
    assert r.backend.observe().agents["left"].gripper_closed  # opening: close_time 1.0 s
    r.clock.t += 1.0
    obs = r.backend.observe()
    assert not obs.agents["left"].gripper_closed and obs.agents["right"].gripper_closed
    assert status_polls(right) == 4  # done: nothing is polled any more
    kinds = [e.detail for e in r.backend.events.events("left", "handover")]
    assert len(kinds) == 2 and "until arm 'right' holds" in kinds[0]
    assert not r.backend.events.events(kind="fault")


def test_handover_to_a_digital_output_gripper_waits_its_close_time(rig):
    r = rig(do_close=0.18)
    obs = r.backend.start(r.scene)
    pl, pr = obs.agents["left"].position, obs.agents["right"].position
    right = r.arm("right")
    r.backend.command({"left": still(pl, "open"), "right": still(pr, "close")})
    assert r.backend.observe().agents["right"].gripper_closed
    right.gripper_polls_to_stop = 2  # the giver's open is reported at its third poll
    handover = {"left": still(pl, "close"), "right": still(pr, "open")}
    r.backend.command(handover)
    assert closed_left(r) and right.gripper_position == 255  # command() never waits
    shown = []
    for _ in range(10):  # the outputs cannot tell: the taker is given close_time
        obs = r.backend.observe()
        shown.append((obs.agents["left"].gripper_closed, obs.agents["right"].gripper_closed,
                      right.gripper_position))
        r.backend.command(handover)
        r.clock.t += 0.05
    # left holds at 0.2 s, past its 0.18 (the fifth cycle), right is opened then and reports it at its
    # third poll after that
    assert shown == ([(False, True, 255)] * 4 + [(True, True, 0)] * 3
                     + [(True, False, 0)] * 3)
    assert status_polls(right) == 4  # its close at the start, then three polls of the open


def test_a_lone_open_is_sent_at_once(rig):
    r = rig()
    obs = r.backend.start(r.scene)
    pl, pr = obs.agents["left"].position, obs.agents["right"].position
    right = r.arm("right")
    right.gripper_polls_to_stop = 5
    r.backend.command({"left": still(pl, "close"), "right": still(pr, "close")})
    assert closed_left(r) and right.gripper_position == 255
    # right's "close" is the one it already has (the controller sends the gripper every
    # cycle): no close in this command, so left's open is a lone one
    r.backend.command({"left": still(pl, "open"), "right": still(pr, "close")})
    assert r.arm("left").digital_out == {("standard", 0): False, ("standard", 1): True}
    r.backend.command({"left": still(pl, "open"), "right": still(pr, "open")})
    assert right.gripper_position == 0
    # not open until the Robotiq says so: reported closed (not open) while it moves
    shown = [r.backend.observe().agents["right"].gripper_closed for _ in range(7)]
    assert shown == [True] * 5 + [False] * 2
    assert not r.backend.events.events(kind="handover")


def test_a_taker_that_never_holds_keeps_the_giver_closed_and_halts_the_run(rig):
    r = rig(robotiq_close=0.52)
    obs = r.backend.start(r.scene)
    pl, pr = obs.agents["left"].position, obs.agents["right"].position
    right = r.arm("right")
    right.gripper_finds_object = False  # it closes on nothing: fingers fully closed
    r.backend.command({"left": still(pl, "close"), "right": still(pr, "open")})
    r.clock.t += 1.0
    r.backend.observe()
    opens = status_polls(right)  # right's open, reported at once
    handover = {"left": still(pl, "open"), "right": still(pr, "close")}
    r.backend.command(handover)
    cycles = 0
    with pytest.raises(BackendError) as raised:
        while cycles < 100:
            cycles += 1
            assert r.backend.observe().agents["left"].gripper_closed
            assert closed_left(r)
            r.backend.command(handover)
            r.clock.t += 0.05
    message = str(raised.value)
    assert message == ("arm 'left': hand-over to arm 'right' failed: arm 'right' "
                       "reported no hold within its close_time 0.52 s (fingers at the "
                       "requested position: no object); arm 'left' keeps its gripper "
                       "closed")
    assert cycles == 12 and status_polls(right) - opens == cycles  # it waited close_time
    assert closed_left(r)  # never opened
    assert r.backend.events.events("left", "fault")
    for name in ("left", "right"):  # every arm halted, as for any fault
        assert "servoStop" in r.arm(name).call_names()
    with pytest.raises(BackendError, match="hand-over to arm 'right' failed"):
        r.backend.observe()


def test_a_taker_told_to_open_before_it_holds_fails_the_handover(rig):
    r = rig()
    obs = r.backend.start(r.scene)
    pl, pr = obs.agents["left"].position, obs.agents["right"].position
    r.arm("right").gripper_polls_to_stop = 100
    r.backend.command({"left": still(pl, "close"), "right": still(pr, "open")})
    r.backend.command({"left": still(pl, "open"), "right": still(pr, "close")})
    r.backend.observe()
    r.backend.command({"left": still(pl, "open"), "right": still(pr, "open")})
    with pytest.raises(BackendError, match="arm 'left': hand-over to arm 'right' failed: arm "
                                           "'right' was told to open before it held"):
        r.backend.observe()
    assert closed_left(r)


def test_a_giver_told_to_close_again_stops_waiting(rig):
    r = rig()
    obs = r.backend.start(r.scene)
    pl, pr = obs.agents["left"].position, obs.agents["right"].position
    right = r.arm("right")
    right.gripper_polls_to_stop = 2
    r.backend.command({"left": still(pl, "close"), "right": still(pr, "open")})
    r.clock.t += 1.0
    r.backend.observe()
    opens = status_polls(right)
    r.backend.command({"left": still(pl, "open"), "right": still(pr, "close")})
    r.backend.observe()
    r.backend.command({"left": still(pl, "close"), "right": still(pr, "close")})
    for _ in range(4):  # right reports holding meanwhile: left has nothing left to open
        assert r.backend.observe().agents["left"].gripper_closed
        r.backend.command({"left": still(pl, "close"), "right": still(pr, "close")})
    assert closed_left(r) and status_polls(right) - opens == 3  # polled until it held


def test_non_finite_command_is_refused_and_arms_stop(rig):
    r = rig(agents=("left",))
    r.backend.start(r.scene)
    p = r.backend.observe().agents["left"].position
    cmd = line_plan(p, p + [0.05, 0, 0])
    bad = AgentCommand(cmd.positions.copy(), cmd.velocities, cmd.angles, cmd.dt)
    bad.positions[3, 1] = np.nan
    with pytest.raises(SafetyError, match="arm 'left'.*non-finite value at step 3"):
        r.backend.command({"left": bad})
    assert r.backend.events.events("left", "refused")
    sent = [a[0] for n, a in r.arm("left").calls if n == "servoL"]
    assert all(np.all(np.isfinite(pose)) for pose in sent)
    with pytest.raises(SafetyError):  # the run stays halted
        r.backend.observe()


def test_out_of_box_plan_is_clamped(rig):
    r = rig(agents=("left",))
    r.backend.start(r.scene)
    obs = r.backend.observe()
    goal = np.array([0.45, 0.0, -0.2])  # through the table: only the box floor is reachable
    deadline = time.monotonic() + 5.0
    while obs.agents["left"].position[2] > 0.0505 and time.monotonic() < deadline:
        obs = run_loop(r.backend, {"left": goal}, 0.1)
    run_loop(r.backend, {"left": goal}, 0.2)
    z = r.backend.observe().agents["left"].position[2]
    assert z == pytest.approx(0.05, abs=1e-3)
    assert r.backend.events.events("left", "clamped_workspace")
    assert min(args[0][2] for n, args in r.arm("left").calls if n == "servoL") >= 0.05 - 1e-9


def test_out_of_box_plan_stops_when_configured(rig):
    r = rig(agents=("left",), violation="stop")
    r.backend.start(r.scene)
    p = r.backend.observe().agents["left"].position
    with pytest.raises(SafetyError, match="arm 'left'.*outside the workspace box"):
        r.backend.command({"left": line_plan(p, [0.45, 0.0, -0.2], speed=5.0, accel=100.0)})
    assert "servoStop" in r.arm("left").call_names()


def test_speed_is_clamped(rig):
    r = rig(agents=("left",))
    r.backend.start(r.scene)
    run_loop(r.backend, {"left": np.array([0.55, 0.15, 0.3])}, 0.5, speed=3.0)
    assert r.backend.events.events("left", "clamped_speed")
    # target-to-target speed sent to the controller (the fake's velocity also shows timer jitter)
    assert r.arm("left").max_commanded_speed <= 0.25 + 1e-9


def test_stale_plan_calls_servo_stop_then_resumes(rig):
    r = rig(agents=("left",), deadline=0.15)
    r.backend.start(r.scene)
    run_loop(r.backend, {"left": np.array([0.55, 0.1, 0.2])}, 0.2)
    arm = r.arm("left")
    assert wait_for(lambda: "servoStop" in arm.call_names(), 1.0)  # controller went quiet
    assert r.backend.events.events("left", "stopped_stale_plan")
    n_servo = arm.call_names().count("servoL")
    time.sleep(0.05)
    assert arm.call_names().count("servoL") == n_servo  # no motion while stale
    run_loop(r.backend, {"left": np.array([0.55, 0.1, 0.2])}, 0.15)
    assert arm.call_names().count("servoL") > n_servo
    assert r.backend.events.events("left", "resumed")


def test_a_fault_is_reported_only_after_every_arm_is_halted(rig):
    """The right arm drops its connection while the left arm's halt is slow (its servo call
    holds the motion lock): the run's error reaches the control loop only once the left
    arm has been sent servoStop, never while it may still be moving. (Before, the error was
    published first and the loop could raise while another thread was still halting.)"""
    r = rig()
    r.backend.start(r.scene)
    goals = {"left": np.array([0.55, 0.1, 0.2]), "right": np.array([0.6, 0.1, 0.2])}
    run_loop(r.backend, goals, 0.15)
    left = r.backend.arms["left"]
    halt = left.halt

    def slow_halt(*args, **kw):
        time.sleep(0.3)
        halt(*args, **kw)

    left.halt = slow_halt
    r.arm("right").disconnect()
    with pytest.raises(BackendError, match="arm 'right': lost connection"):
        run_loop(r.backend, goals, 1.0)
    assert "servoStop" in r.arm("left").call_names()


def test_stale_keypoints_stop_the_arm_until_they_return(rig):
    r = rig(agents=("left",), max_age=0.1)
    r.backend.start(r.scene)
    run_loop(r.backend, {"left": np.array([0.55, 0.1, 0.2])}, 0.1)
    r.publisher.running.clear()
    arm = r.arm("left")
    obs = run_loop(r.backend, {"left": np.array([0.55, 0.1, 0.2])}, 0.3)
    assert KEY not in obs.keypoints  # stale values are not reported as seen
    assert "servoStop" in arm.call_names()
    assert r.backend.events.events("left", "stopped_stale_keypoints")
    n_servo = arm.call_names().count("servoL")
    run_loop(r.backend, {"left": np.array([0.55, 0.1, 0.2])}, 0.1)
    assert arm.call_names().count("servoL") == n_servo  # still stopped while plans keep coming
    r.publisher.running.set()
    obs = run_loop(r.backend, {"left": np.array([0.55, 0.1, 0.2])}, 0.2)
    assert KEY in obs.keypoints
    assert arm.call_names().count("servoL") > n_servo


@pytest.mark.parametrize("fault, message", [
    ("protective_stop", "arm 'right': protective stop"),
    ("emergency_stop", "arm 'right': emergency stop"),
    ("disconnect", "arm 'right': lost connection"),
])
def test_robot_faults_halt_the_run_naming_the_arm(rig, fault, message):
    r = rig()
    r.backend.start(r.scene)
    goals = {"left": np.array([0.55, 0.1, 0.2]), "right": np.array([0.6, 0.1, 0.2])}
    run_loop(r.backend, goals, 0.15)
    getattr(r.arm("right"), fault)()
    with pytest.raises(BackendError, match=message):
        run_loop(r.backend, goals, 0.5)
    # the healthy arm was stopped too, and nothing retried motion on either arm
    left = r.arm("left").call_names()
    assert "servoStop" in left
    for name in ("left", "right"):
        calls = r.arm(name).call_names()
        stops = max(i for i, c in enumerate(calls) if c == "servoStop")
        assert "servoL" not in calls[stops + 1:]
    with pytest.raises(BackendError, match=message):
        r.backend.observe()


def _ends_within(backend, goals, seconds):
    """Run the loop until it raises; the BackendError and how long it took (s)."""
    start = time.monotonic()
    with pytest.raises(BackendError) as e:
        run_loop(backend, goals, 5.0)
    return e.value, time.monotonic() - start


@pytest.mark.parametrize("how", ["dead", "silent"])
def test_dead_or_silent_keypoint_stream_ends_the_run_within_a_second(rig, how):
    r = rig(silence=0.3)
    r.backend.start(r.scene)
    goals = {"left": np.array([0.55, 0.1, 0.2]), "right": np.array([0.6, 0.1, 0.2])}
    run_loop(r.backend, goals, 0.15)
    if how == "dead":
        r.backend.receiver._sock.close()  # the socket fails under the receiver thread
    else:
        r.publisher.running.clear()  # the tracker went quiet
    error, took = _ends_within(r.backend, goals, 5.0)
    assert f"keypoint stream udp 127.0.0.1:{r.backend.keypoint_port}" in str(error)
    assert ("receiver stopped" if how == "dead" else "silent") in str(error)
    assert took < 1.0
    for name in ("left", "right"):  # both arms stopped, and nothing moved them afterwards
        calls = r.arm(name).call_names()
        stops = max(i for i, c in enumerate(calls) if c == "servoStop")
        assert "servoL" not in calls[stops + 1:]
    assert r.backend.events.events("keypoint stream", "fault")


def test_hostile_keypoint_messages_are_counted_in_the_stream_stats(rig):
    r = rig(agents=("left",))
    r.backend.start(r.scene)
    pub = KeypointPublisher("127.0.0.1", r.backend.keypoint_port)
    pub.send({KEY: [9.0, 9.0, 9.0]}, t=time.time() + 1e6)
    pub._sock.sendto(b'{"t": 1, "frame": [], "keypoints": {}}', pub.address)
    pub.send({"other.thing": [0, 0, 0]})
    assert wait_for(lambda: r.backend.stream_stats()["dropped"] == 3, 1.0)
    stats = r.backend.stream_stats()
    assert stats["drops"] == {"future": 1, "unknown_frame": 1, "unexpected_keypoint": 1}
    obs = run_loop(r.backend, {"left": np.array([0.55, 0.1, 0.2])}, 0.1)
    np.testing.assert_allclose(obs.keypoints[KEY], [0.5, 0.1, 0.02])  # not the future one
    pub.close()


def test_late_replies_halt_the_run(rig):
    r = rig(agents=("left",))
    r.backend.start(r.scene)
    run_loop(r.backend, {"left": np.array([0.55, 0.1, 0.2])}, 0.1)
    r.arm("left").latency = 0.05
    with pytest.raises(BackendError, match="arm 'left': late replies"):
        run_loop(r.backend, {"left": np.array([0.55, 0.1, 0.2])}, 1.0)
    r.arm("left").latency = 0.0


def test_close_twice_stops_arms(rig):
    r = rig()
    r.backend.start(r.scene)
    run_loop(r.backend, {"left": np.array([0.55, 0.1, 0.2])}, 0.1)
    r.backend.close()
    r.backend.close()
    for name in ("left", "right"):
        calls = r.arm(name).call_names()
        assert calls.count("stopScript") == 1
        assert "servoStop" in calls
        assert calls.index("servoStop") < calls.index("stopScript")
    with pytest.raises(BackendError, match="closed"):
        r.backend.observe()


def test_keyboard_interrupt_stops_all_arms(rig):
    r = rig()
    with pytest.raises(KeyboardInterrupt):
        with r.backend as backend:
            backend.start(r.scene)
            run_loop(backend, {"left": np.array([0.55, 0.1, 0.2])}, 0.1)
            raise KeyboardInterrupt
    for name in ("left", "right"):
        calls = r.arm(name).call_names()
        assert "servoStop" in calls and "stopScript" in calls
        stop = calls.index("servoStop")
        assert "servoL" not in calls[stop + 1:]


def test_emergency_stop_all_is_callable_from_another_thread(rig):
    r = rig(agents=("left",))
    r.backend.start(r.scene)
    run_loop(r.backend, {"left": np.array([0.55, 0.1, 0.2])}, 0.1)
    t = threading.Thread(target=r.backend.emergency_stop_all)
    t.start()
    t.join()
    calls = r.arm("left").call_names()
    assert "stopScript" in calls
    assert "servoL" not in calls[calls.index("servoStop") + 1:]


def test_dry_run_sends_no_motion(rig):
    r = rig(dry_run=True)
    obs = r.backend.start(r.scene)
    start = obs.agents["left"].position.copy()
    run_loop(r.backend, {"left": np.array([0.55, 0.1, 0.2]), "right": np.array([0.6, 0, 0.3])},
             0.3, gripper="close")
    r.backend.close()
    for name in ("left", "right"):
        assert r.arm(name).motion_calls() == []
        assert r.arm(name).control_count == 0  # the control script was never uploaded
    np.testing.assert_allclose(r.arm("left").pose()[:3], start, atol=1e-12)
    would = np.array(r.backend.arms["left"].would_send)  # what it logged instead
    assert len(would) > 10 and np.all(np.isfinite(would))


def test_disturb_raises(rig):
    r = rig(agents=("left",))
    with pytest.raises(BackendError, match="by hand"):
        r.backend.disturb(DisturbanceAction("push", "red", np.array([0.1, 0, 0])))


def test_missing_keypoints_at_start_is_an_error(rig):
    r = rig(agents=("left",))
    r.publisher.running.clear()
    time.sleep(0.35)
    with pytest.raises(BackendError, match=r"no fresh keypoints.*red\.center"):
        r.backend.start(r.scene)
    assert "stopScript" in r.arm("left").call_names()  # cleaned up what it had connected


def test_unknown_agent_and_unreachable_arm(rig):
    r = rig(agents=("left",))
    scene = sample_scene((AgentInfo("third", "ur5e", (0,) * 6, "xyz", (0.4, 0, 0.2), 0.2, 1, 1),),
                         (), seed=0)
    with pytest.raises(BackendError, match=r"agents \['third'\] are not in lab.yaml"):
        r.backend.start(scene)
    config = make_config()
    backend = UR5eBackend(config, factory=FakeRTDEFactory(FakeLab()))
    with pytest.raises(BackendError, match="arm 'left' at 10.0.0.1: cannot connect"):
        backend.start(make_scene(("left",)))


def test_arm_outside_its_box_refuses_to_start(rig):
    r = rig(agents=("left",))
    r.lab.add("10.0.0.1", [0.45, 0.0, 0.5, np.pi, 0.0, 0.0])  # above the box
    with pytest.raises(BackendError, match="outside its workspace box"):
        r.backend.start(r.scene)


def test_check_robots_rows():
    config = make_config()
    lab = FakeLab.for_config(config)
    del lab.arms["10.0.0.2"]
    rows = check_robots(config, FakeRTDEFactory(lab))
    assert [row.name for row in rows] == ["left", "right"]
    left, right = rows
    assert left.connected and left.ready and left.safety_mode == "normal"
    np.testing.assert_allclose(left.tcp_world, [0.45, 0.0, 0.225], atol=1e-9)
    assert not right.connected and "cannot connect" in right.error and not right.ready
    lab.arms["10.0.0.1"].protective_stop()
    assert not check_robots(config, FakeRTDEFactory(lab))[0].ready
    assert lab.arms["10.0.0.1"].motion_calls() == []


def test_factory_selection(monkeypatch):
    config = make_config()
    monkeypatch.setenv(FAKE_ENV, "1")
    assert isinstance(default_factory(config), FakeRTDEFactory)
    monkeypatch.delenv(FAKE_ENV)
    factory = default_factory(config)
    assert isinstance(factory, RealRTDEFactory)
    with pytest.raises(RuntimeError):  # ur_rtde refuses at once when no robot answers
        factory.receive("127.0.0.1")
