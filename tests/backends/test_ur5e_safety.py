"""The safety layer on its own: plan checks, the servo-rate limiter, the watchdog."""

from __future__ import annotations

import numpy as np
import pytest

from gocmpc.backends.ur5e.robots import parse_robots
from gocmpc.backends.ur5e.safety import EventLog, MotionLimiter, Watchdog, check_plan
from gocmpc.errors import SafetyError
from gocmpc.mpc.interface import AgentCommand

LAB = """agents:
  left:
    ip: 10.0.0.1
    base: [0, 0, 0, 0, 0, 0]
    max_speed: 0.25
    max_accel: 1.0
    max_tilt: 0.5
    workspace: {lower: [0.0, -0.5, 0.05], upper: [0.8, 0.5, 0.6]}
safety: {on_workspace_violation: VIOLATION, plan_deadline: 0.2}
"""


def config(violation="clamp"):
    c = parse_robots(LAB.replace("VIOLATION", violation))
    return c.agents["left"], c.safety


def plan(pos, vel=None, ang=None, dt=0.05):
    pos = np.asarray(pos, float)
    return AgentCommand(pos, np.zeros_like(pos) if vel is None else np.asarray(vel, float),
                        np.zeros_like(pos) if ang is None else np.asarray(ang, float), dt)


def test_good_plan_passes_unchanged():
    arm, safety = config()
    cmd = plan([[0.4, 0, 0.3], [0.41, 0, 0.3]], [[0.2, 0, 0], [0.2, 0, 0]])
    events = EventLog()
    out = check_plan("left", cmd, arm, safety, events)
    np.testing.assert_array_equal(out.positions, cmd.positions)
    assert events.events() == []


@pytest.mark.parametrize("cmd, why", [
    (plan([[0.4, 0, np.inf]]), "positions has a non-finite value at step 0"),
    (plan([[0.4, 0, 0.3]], vel=[[np.nan, 0, 0]]), "velocities has a non-finite"),
    (plan([[0.4, 0, 0.3]], ang=[[0, 0, np.nan]]), "angles has a non-finite"),
    (plan([[0.4, 0, 0.3]], dt=0.0), "dt must be a positive"),
    (plan([[0.4, 0, 0.3]], dt=float("nan")), "dt must be a positive"),
    (AgentCommand(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)), 0.05), "must be (H, 3)"),
    (AgentCommand(np.zeros((2, 3)), np.zeros((3, 3)), np.zeros((2, 3)), 0.05), "same shape"),
])
def test_bad_plans_are_refused(cmd, why):
    arm, safety = config()
    events = EventLog()
    with pytest.raises(SafetyError, match="arm 'left': plan refused") as info:
        check_plan("left", cmd, arm, safety, events)
    assert why in str(info.value)
    assert [e.kind for e in events.events()] == ["refused"]


def test_workspace_clamp_or_stop():
    arm, safety = config("clamp")
    events = EventLog()
    out = check_plan("left", plan([[0.4, 0, 0.3], [0.9, 0.7, 0.0]]), arm, safety, events)
    np.testing.assert_allclose(out.positions[1], [0.8, 0.5, 0.05])
    assert events.events("left", "clamped_workspace")
    arm, safety = config("stop")
    with pytest.raises(SafetyError, match="step 1 at .* outside the workspace box"):
        check_plan("left", plan([[0.4, 0, 0.3], [0.9, 0.7, 0.0]]), arm, safety, EventLog())


def test_speed_and_tilt_clamped():
    arm, safety = config()
    events = EventLog()
    out = check_plan("left", plan([[0.4, 0, 0.3]], vel=[[3.0, 4.0, 0.0]], ang=[[0.9, -0.9, 2.0]]),
                     arm, safety, events)
    np.testing.assert_allclose(out.velocities[0], [0.15, 0.2, 0.0])
    np.testing.assert_allclose(out.angles[0], [0.5, -0.5, 2.0])  # yaw is not tilt
    assert {e.kind for e in events.events()} == {"clamped_speed", "clamped_tilt"}


def test_limiter_respects_speed_and_accel_and_does_not_overshoot():
    arm, _ = config()
    lim = MotionLimiter("left", arm, EventLog())
    lim.reset(np.array([0.2, 0.0, 0.3]), np.zeros(3))
    period, goal = 0.002, np.array([0.5, 0.0, 0.3])  # the target jumps 0.3 m
    prev_p, prev_v, xs = lim.position.copy(), np.zeros(3), []
    for _ in range(2000):
        p, _ = lim.step(goal, np.zeros(3), period)
        v = (p - prev_p) / period
        assert np.linalg.norm(v) <= arm.max_speed + 1e-9
        assert np.linalg.norm(v - prev_v) / period <= arm.max_accel + 1e-6
        prev_p, prev_v = p, v
        xs.append(p[0])
    assert max(xs) <= 0.5 + 1e-4
    assert xs[-1] == pytest.approx(0.5, abs=1e-6)


def test_limiter_follows_a_moving_target_through_uneven_ticks():
    """Ticks 8 ms and then 24 ms apart, as a busy process makes them, each aiming one tick
    ahead on a target moving at 0.2 m/s (as the servo thread samples its plan): the arm stays
    within a centimetre of the target. It leads the target by about one tick's travel (1.6 mm
    with even 8 ms ticks, up to 7.8 mm here); a feed-forward per tick period ran 17-21 mm
    ahead."""
    arm, _ = config()
    lim = MotionLimiter("left", arm, EventLog())
    lim.reset(np.array([0.4, -0.4, 0.3]), np.zeros(3))
    now, gaps = 0.0, []
    for k in range(200):
        step = 0.008 if k % 2 == 0 else 0.024
        now += step  # this tick comes `step` after the last
        due = now + step
        target = np.array([0.4, -0.4 + 0.2 * due, 0.3])
        p, _ = lim.step(target, np.zeros(3), step, at=due)
        if k > 100:  # once it has come up to speed
            gaps.append(abs(target[1] - p[1]))
    assert max(gaps) < 0.01


def test_limiter_brakes_before_the_box_wall():
    arm, _ = config()
    lim = MotionLimiter("left", arm, EventLog())
    lim.reset(np.array([0.4, 0.0, 0.3]), np.zeros(3))
    lim.velocity = np.array([0.0, 0.0, -0.25])  # heading down at full speed
    zs = [lim.step(np.array([0.4, 0.0, 0.3 - 0.25 * 0.002 * (k + 1)]), np.zeros(3), 0.002)[0][2]
          for k in range(1000)]
    assert min(zs) >= 0.05 - 1e-9
    assert zs[-1] == pytest.approx(0.05, abs=1e-3)


def test_limiter_turns_the_short_way_at_angular_speed():
    arm, _ = config()
    lim = MotionLimiter("left", arm, EventLog())
    lim.reset(np.array([0.4, 0.0, 0.3]), np.array([0.0, 0.0, 3.0]))
    _, a = lim.step(np.array([0.4, 0.0, 0.3]), np.array([0.0, 0.0, -3.0]), 0.01)
    assert a[2] == pytest.approx(3.0 + arm.max_angular_speed * 0.01)  # through pi, not back


def test_watchdog_reasons():
    _, safety = config()
    w = Watchdog(safety, keypoint_max_age=0.3)
    assert w.reason(10.0, None, {}) == "no plan yet"
    assert w.reason(10.0, 9.9, {"a.p": 0.1}) is None
    assert w.reason(10.0, 9.7, {"a.p": 0.1}).startswith("stale plan")
    assert w.reason(10.0, 9.9, {"a.p": 0.5, "b.p": np.inf}) == \
        "stale keypoints: a.p, b.p older than 0.3 s"
