"""Real UR5e arms over ur_rtde: the :class:`UR5eBackend`.

One servo thread per arm runs at the servo frequency (125 or 500 Hz) paced by
``initPeriod``/``waitPeriod``. Each tick it reads the arm's state, checks it (connection,
protective/emergency stop, safety mode, control script running), kicks the controller-side
watchdog, and - if the watchdog of :mod:`~gocmpc.backends.ur5e.safety` allows motion -
samples the latest plan (cubic Hermite between the plan's points), passes it through the
:class:`~gocmpc.backends.ur5e.safety.MotionLimiter` and sends ``servoL`` with the pose
converted to the arm's base frame (tool down, angles applied). When the plan or the keypoints
go stale it calls ``servoStop`` (decelerating at ``safety.stop_decel``) and waits until both
are fresh again; then it resumes from the measured pose.

The controller thread calls :meth:`observe` / :meth:`command` / :meth:`advance`. Any fault
(protective stop, emergency stop, lost connection, late replies, control script stopped, a
keypoint receiver that died or went silent - checked every servo tick) stops every arm and makes the next call raise :class:`BackendError` naming the arm and the
reason; motion is never retried. :meth:`emergency_stop_all` is for Ctrl-C.

Grippers: observations report what each gripper did, not what it was told: after a close
``gripper_closed`` turns True once the gripper holds (a Robotiq reports an object; a
digital-output gripper, which cannot tell, ``close_time`` s after the close), after an open
False once it has opened (a Robotiq reports it; digital outputs: ``close_time`` s). The
controller holds an agent where it is meanwhile. :meth:`observe` asks once a cycle. A Robotiq
that does not get there within its ``close_time`` halts the run with a fault.

A command closes grippers before it opens any. An arm told to open in the same command as
another arm is told to close (a one-stage hand-over) keeps its gripper closed - and is
reported closed - until every closing gripper holds; then :meth:`observe` opens it. A taker
that has not held within its ``close_time`` fails the hand-over: the giver never opens and the
run halts with a fault naming both arms. An open with no close beside it is sent at once.

Frames: world in and out; ``frames.BaseFrame`` converts. Units: m, s, rad.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NoReturn, Protocol

import numpy as np

from gocmpc.backends.ur5e.fake import FakeLab, FakeRTDEFactory
from gocmpc.backends.ur5e.frames import BaseFrame
from gocmpc.backends.ur5e.gripper import (
    DigitalOutputDriver,
    Gripper,
    LoggingDriver,
    RobotiqClient,
    RobotiqDriver,
)
from gocmpc.backends.ur5e.robots import ArmConfig, RobotiqGripper, RobotsConfig
from gocmpc.backends.ur5e.safety import (
    ClearanceGuard,
    EventLog,
    MotionLimiter,
    Watchdog,
    check_plan,
    lab_agent,
    off_axis,
)
from gocmpc.backends.ur5e.stream import KeypointReceiver
from gocmpc.errors import BackendError, SafetyError
from gocmpc.ir.scene import AgentInfo, Scene
from gocmpc.mpc.interface import AgentCommand, AgentState, DisturbanceAction, Observation

log = logging.getLogger(__name__)

#: set to 1 to run against :mod:`~gocmpc.backends.ur5e.fake` arms instead of real ones
FAKE_ENV = "GOCMPC_FAKE_RTDE"

SAFETY_MODES = {1: "normal", 2: "reduced", 3: "protective stop", 4: "recovery",
                5: "safeguard stop", 6: "system emergency stop", 7: "robot emergency stop",
                8: "violation", 9: "fault", 10: "validate joint id", 11: "undefined",
                12: "automatic mode safeguard stop", 13: "three-position enabling stop"}
_MOVING_SAFETY_MODES = (1, 2)
#: s a second fault waits for the first one's halts (each arm's halt waits at most 0.2 s for
#: its motion lock) before it returns
FAULT_HALT_WAIT = 5.0


class RTDEFactory(Protocol):
    """Makes the ur_rtde interfaces for one arm (real, or fakes in tests)."""

    def receive(self, ip: str) -> Any: ...

    def control(self, ip: str, frequency: float) -> Any: ...

    def io(self, ip: str) -> Any: ...

    def robotiq(self, ip: str, host: str, port: int) -> Any: ...


class RealRTDEFactory:
    """The real ur_rtde interfaces; ur_rtde is imported only when first needed."""

    def _module(self, name: str) -> Any:
        try:
            return __import__(name)
        except ImportError:
            raise BackendError("ur_rtde is not installed: pip install 'gocmpc[robot]'") from None

    def receive(self, ip: str) -> Any:
        return self._module("rtde_receive").RTDEReceiveInterface(ip)

    def control(self, ip: str, frequency: float) -> Any:
        return self._module("rtde_control").RTDEControlInterface(ip, frequency)

    def io(self, ip: str) -> Any:
        return self._module("rtde_io").RTDEIOInterface(ip)

    def robotiq(self, ip: str, host: str, port: int) -> Any:
        return RobotiqClient(host, port)


def _arm_list(names: list[str] | tuple[str, ...]) -> str:
    return ", ".join(f"arm '{n}'" for n in names)


def default_factory(config: RobotsConfig) -> RTDEFactory:
    """Real ur_rtde, or fake arms when the environment sets ``GOCMPC_FAKE_RTDE=1``."""
    if os.environ.get(FAKE_ENV, "") == "1":
        log.warning("%s=1: using fake arms, nothing will move", FAKE_ENV)
        return FakeRTDEFactory(FakeLab.for_config(config))
    return RealRTDEFactory()


@dataclass(frozen=True)
class _Plan:
    """Knots of one plan on the monotonic clock: ``times`` (K,), ``positions``/``velocities``/
    ``angles`` (K, 3). Sampled with cubic Hermite (positions) and linearly (angles)."""

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    angles: np.ndarray

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        ts = self.times
        if t <= ts[0]:
            return self.positions[0].copy(), self.angles[0].copy()
        if t >= ts[-1]:
            return self.positions[-1].copy(), self.angles[-1].copy()
        i = int(np.searchsorted(ts, t, side="right")) - 1
        h = ts[i + 1] - ts[i]
        s = (t - ts[i]) / h
        p0, p1 = self.positions[i], self.positions[i + 1]
        m0, m1 = self.velocities[i] * h, self.velocities[i + 1] * h
        s2, s3 = s * s, s * s * s
        p = ((2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0
             + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * m1)
        a = self.angles[i] + s * (self.angles[i + 1] - self.angles[i])
        return p, a


@dataclass
class _HandOver:
    """``giver``'s open, waiting for ``takers`` (told to close in the same command, at
    ``since`` on the backend's gripper clock) to take hold."""

    giver: str
    takers: tuple[str, ...]
    since: float


def _monotone_tangents(times: np.ndarray, positions: np.ndarray,
                       velocities: np.ndarray) -> np.ndarray:
    """Clamp knot velocities (K, 3) so the Hermite curve never overshoots between knots.

    Per axis and segment (Fritsch-Carlson): a tangent against the segment's direction
    becomes 0 and one steeper than 3x the secant is cut to 3x; a plan whose velocities agree
    with its positions is unchanged.
    """
    v = velocities.astype(float).copy()
    for k in range(len(times) - 1):
        h = times[k + 1] - times[k]
        secant = (positions[k + 1] - positions[k]) / h
        for end in (k, k + 1):
            m = v[end]
            flat = np.abs(secant) < 1e-12
            m[flat] = 0.0
            ratio = np.divide(m, secant, out=np.zeros(3), where=~flat)
            m[~flat & (ratio < 0.0)] = 0.0
            steep = ~flat & (ratio > 3.0)
            m[steep] = 3.0 * secant[steep]
    return v


class _Arm:
    """One connected arm: its interfaces, servo thread, limiter and latest measurements."""

    def __init__(self, name: str, config: ArmConfig, backend: UR5eBackend):
        self.name = name
        self.config = config
        self.backend = backend
        self.frame = BaseFrame.from_pose(config.base, config.neutral)
        self.period = 1.0 / config.servo.frequency
        self.receive: Any = None
        self.control: Any = None
        self.io: Any = None
        self.gripper: Gripper | None = None
        self.gripper_sent = False  # closed: the last state sent to the gripper
        # the backend's gripper clock when that state was sent, until the gripper reports it
        # got there (None: it has)
        self.gripper_since: float | None = None
        self.limiter = MotionLimiter(name, config, backend.events)
        self.lock = threading.Lock()          # plan and measurements
        self.motion_lock = threading.Lock()   # serialises motion calls with halting
        self.plan: _Plan | None = None
        self.plan_time: float | None = None
        self.state = "idle"                   # idle | servo | stopped | halted | fault
        self.halted = False
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        self.angles = np.zeros(3)
        self.joints = np.zeros(6)             # getActualQ, rad
        self.last_tick = time.monotonic()
        self.thread: threading.Thread | None = None
        self.last_step: float | None = None  # monotonic time of the last servo step
        self.sent = 0
        self.would_send: list[list[float]] = []  # dry run: the last poses it would have sent

    # --- connection ----------------------------------------------------------------------
    def connect(self, factory: RTDEFactory, dry_run: bool, safety_freq: float) -> None:
        ip = self.config.ip
        try:
            self.receive = factory.receive(ip)
            if not dry_run:
                self.control = factory.control(ip, float(self.config.servo.frequency))
                self.io = factory.io(ip)
        except RuntimeError as e:
            raise BackendError(f"arm '{self.name}' at {ip}: cannot connect: {e}") from None
        self.read_state()
        self.read_joints()
        problem = self.health()
        if problem:
            raise BackendError(f"arm '{self.name}' at {ip}: not ready: {problem}")
        lower, upper = np.asarray(self.config.workspace.lower), np.asarray(self.config.workspace.upper)
        if np.any(self.position < lower) or np.any(self.position > upper):
            raise BackendError(f"arm '{self.name}': TCP at {np.round(self.position, 3).tolist()} "
                               f"is outside its workspace box {list(lower)}..{list(upper)}; "
                               "jog it inside before starting")
        tilt = float(np.max(np.abs(self.angles[:2])))
        if tilt > self.config.max_tilt:
            raise BackendError(f"arm '{self.name}': tool is tilted {tilt:.2f} rad from pointing "
                               f"down (max_tilt {self.config.max_tilt}); jog it upright first")
        gcfg = self.config.gripper
        if dry_run:
            self.gripper = LoggingDriver(self.name) if gcfg else None
            return
        try:
            if not self.control.setTcp(list(self.config.tcp_offset)):
                raise BackendError(f"arm '{self.name}': setTcp was refused")
            self.control.setWatchdog(safety_freq)
            if isinstance(gcfg, RobotiqGripper):
                client = factory.robotiq(ip, gcfg.host or ip, gcfg.port)
                client.activate()
                self.gripper = RobotiqDriver(self.name, client, gcfg)
            elif gcfg is not None:
                self.gripper = DigitalOutputDriver(self.name, self.io, gcfg)
        except RuntimeError as e:
            raise BackendError(f"arm '{self.name}' at {ip}: set-up failed: {e}") from None
        self.read_state()  # the TCP moved with the new offset

    def read_state(self) -> None:
        pose = self.receive.getActualTCPPose()
        speed = self.receive.getActualTCPSpeed()
        position, angles = self.frame.base_pose_to_world(pose)
        velocity = self.frame.base_vector_to_world(np.asarray(speed[:3], dtype=float))
        with self.lock:
            self.position, self.angles, self.velocity = position, angles, velocity

    def read_joints(self) -> None:
        """``getActualQ`` (rad), read when the controller observes (not every servo tick: the
        body model needs the joints once per cycle, at the plans' origin)."""
        joints = np.asarray(self.receive.getActualQ(), dtype=float)
        with self.lock:
            self.joints = joints

    def health(self) -> str | None:
        """Why this arm must not move (None: fine). Reads only the receive/control state."""
        if not self.receive.isConnected():
            return "lost connection (receive interface)"
        if self.control is not None and not self.control.isConnected():
            return "lost connection (control interface)"
        if self.receive.isEmergencyStopped():
            return "emergency stop"
        if self.receive.isProtectiveStopped():
            return "protective stop"
        mode = int(self.receive.getSafetyMode())
        if mode not in _MOVING_SAFETY_MODES:
            return f"safety mode {SAFETY_MODES.get(mode, mode)}"
        if self.control is not None and not self.control.isProgramRunning():
            return "the control script is not running (stopped on the pendant, or watchdog)"
        return None

    # --- plans ---------------------------------------------------------------------------
    def install(self, cmd: AgentCommand, origin: float) -> None:
        """Replace the plan; its point k is due at ``origin + dt * (k + 1)``."""
        now = time.monotonic()
        times = origin + cmd.dt * np.arange(1, cmd.positions.shape[0] + 1)
        keep = times > now + 1e-4
        if not np.any(keep):  # the whole plan is already due: aim at its end
            keep[-1] = True
            times = times.copy()
            times[-1] = now + cmd.dt
        with self.lock:
            if self.state == "servo":
                p0, v0, a0 = self.limiter.position, self.limiter.velocity, self.limiter.angles
            else:
                p0, v0, a0 = self.position, np.zeros(3), self.angles
            knot_times = np.concatenate([[now], times[keep]])
            knots = np.vstack([p0, cmd.positions[keep]])
            self.plan = _Plan(knot_times, knots,
                              _monotone_tangents(knot_times, knots,
                                                 np.vstack([v0, cmd.velocities[keep]])),
                              np.vstack([a0, cmd.angles[keep]]))
            self.plan_time = now

    def hold(self) -> None:
        """A plan that stays where the arm is heading now (agents not commanded this cycle)."""
        with self.lock:
            p = self.limiter.position if self.state == "servo" else self.position
            a = self.limiter.angles if self.state == "servo" else self.angles
        self.install(AgentCommand(p[None, :].copy(), np.zeros((1, 3)), a[None, :].copy(), 0.05),
                     time.monotonic())

    # --- the servo thread --------------------------------------------------------------------
    def start_thread(self) -> None:
        self.last_tick = time.monotonic()
        self.thread = threading.Thread(target=self._run, name=f"gocmpc-servo-{self.name}",
                                       daemon=True)
        self.thread.start()

    def _pace_start(self) -> Any:
        return self.control.initPeriod() if self.control is not None else time.monotonic()

    def _pace_wait(self, start: Any) -> None:
        if self.control is not None:
            self.control.waitPeriod(start)
        else:
            remaining = start + self.period - time.monotonic()
            if remaining > 0:
                time.sleep(remaining)

    def _run(self) -> None:
        watchdog = Watchdog(self.backend.config.safety, self.backend.config.keypoints.max_age)
        gap_limit = self.backend.config.safety.max_servo_gap
        while not self.halted:
            tick_start = time.monotonic()
            pace = self._pace_start()
            try:
                self._tick(watchdog)
            except (RuntimeError, BackendError) as e:
                self.backend._on_fault(self.name, self._explain(e))
            if self.state == "fault" or self.halted:
                return
            took = time.monotonic() - tick_start
            if took > gap_limit:
                self.backend._on_fault(self.name, f"late replies: one servo tick took {took:.3f} s "
                                                  f"(limit {gap_limit} s)")
                return
            self._pace_wait(pace)
            self.last_tick = time.monotonic()

    def _explain(self, error: Exception) -> str:
        """The robot's own reason for a failed call (a stop races the call), else the error."""
        try:
            problem = self.health()
        except RuntimeError:
            problem = None
        detail = f"RTDE error: {error}" if isinstance(error, RuntimeError) else str(error)
        return f"{problem} ({detail})" if problem else detail

    def _tick(self, watchdog: Watchdog) -> None:
        stream = self.backend.receiver.fault()
        if stream is not None:  # a dead or silent tracker: nothing we see can be trusted
            self.backend._on_fault(self.backend.STREAM, stream)
            return
        self.read_state()
        problem = self.health()
        if problem:
            self.backend._on_fault(self.name, problem)
            return
        if self.control is not None:
            self.control.kickWatchdog()
        now = time.monotonic()
        with self.lock:
            plan, plan_time = self.plan, self.plan_time
        reason = watchdog.reason(now, plan_time, self.backend._keypoint_ages())
        if reason is not None:
            if self.state == "servo":
                self._stop_motion(reason)
            return
        if self.state != "servo":
            if self.state == "stopped":
                self.backend.events.add(self.name, "resumed", "plan and keypoints fresh again",
                                        logging.INFO)
            with self.lock:
                self.limiter.reset(self.position, self.angles)
                self.state = "servo"
                self.last_step = None
        if plan is None:  # unreachable: the watchdog refuses a missing plan
            return
        # A late tick (a busy Python process) steps by the time that really passed, so the
        # arm keeps to the plan's clock instead of falling behind and then being hurried by
        # the limiter's correction; bounded so one long stall is never one big step.
        step = self.period if self.last_step is None else \
            min(max(now - self.last_step, self.period), 4.0 * self.period)
        self.last_step = now
        target, target_angles = plan.sample(now + step)
        with self.lock:
            position, angles = self.limiter.step(target, target_angles, step, at=now + step)
        pose = self.frame.world_to_base_pose(position, angles)
        self._send(pose, step)

    def _send(self, pose: list[float], step: float) -> None:
        servo = self.config.servo
        if self.control is None:
            self.would_send = (self.would_send + [pose])[-100:]
            self.sent += 1
            if self.sent % int(servo.frequency) == 1:  # about once a second
                log.info("dry run: arm '%s' would servoL to %s", self.name,
                         [round(x, 4) for x in pose])
            return
        with self.motion_lock:
            if self.halted or self.state != "servo":  # stopped meanwhile (clearance hold)
                return
            ok = self.control.servoL(pose, self.config.max_speed, self.config.max_accel,
                                     step, servo.lookahead, servo.gain)
        self.sent += 1
        if ok is False:
            raise BackendError("servoL was refused by the controller")

    def stop_for_clearance(self, reason: str) -> None:
        """Stop where the arm is and drop its plan, so that the servo thread waits (stopped)
        until :meth:`install` brings one the clearance guard accepted."""
        with self.lock:
            self.plan, self.plan_time = None, None
        if self.state == "servo":
            self._stop_motion(reason, "stopped_clearance")

    def _stop_motion(self, reason: str, kind: str | None = None) -> None:
        if kind is None:
            kind = "stopped_stale_keypoints" if reason.startswith("stale keypoints") \
                else "stopped_stale_plan"
        self.backend.events.add(self.name, kind, reason)
        if self.control is not None:
            with self.motion_lock:
                if not self.halted:
                    self.control.servoStop(self.backend.config.safety.stop_decel)
        else:
            log.info("dry run: arm '%s' would servoStop (%s)", self.name, reason)
        with self.lock:
            self.state = "stopped"

    # --- halting -------------------------------------------------------------------------
    def halt(self, stop_script: bool = False) -> None:
        """Stop sending motion, decelerate, optionally end the control script; never raises."""
        got = self.motion_lock.acquire(timeout=0.2)  # a stuck call must not block an e-stop
        try:
            first = not self.halted
            self.halted = True
            if self.state != "fault":
                self.state = "halted"
            if self.control is not None and first:
                try:
                    self.control.servoStop(self.backend.config.safety.stop_decel)
                except RuntimeError as e:
                    log.warning("arm '%s': servoStop failed: %s", self.name, e)
        finally:
            if got:
                self.motion_lock.release()
        if stop_script and self.control is not None:
            try:
                self.control.stopScript()
            except RuntimeError as e:
                log.warning("arm '%s': stopScript failed: %s", self.name, e)

    def _wait_still(self) -> None:
        decel = self.backend.config.safety.stop_decel
        deadline = time.monotonic() + self.config.max_speed / decel + 0.5
        while time.monotonic() < deadline:
            try:
                speed = np.linalg.norm(self.receive.getActualTCPSpeed()[:3])
                if speed < 1e-3 or not self.receive.isConnected():
                    return
            except RuntimeError:
                return
            time.sleep(0.01)

    def join(self) -> None:
        if self.thread is not None and self.thread is not threading.current_thread():
            self.thread.join(timeout=2.0)

    def disconnect(self) -> None:
        if self.gripper is not None:
            try:
                self.gripper.close()
            except (RuntimeError, OSError) as e:
                log.warning("arm '%s': closing the gripper failed: %s", self.name, e)
        for iface in (self.io, self.control, self.receive):
            if iface is not None:
                try:
                    iface.disconnect()
                except RuntimeError as e:
                    log.warning("arm '%s': disconnect failed: %s", self.name, e)

    @property
    def gripper_closed(self) -> bool:
        """The gripper as observed: the state last sent once the gripper got there, the
        other one while it is on its way (closing: not yet holding; opening: still closed)."""
        return self.gripper_sent if self.gripper_since is None else not self.gripper_sent

    def agent_state(self) -> AgentState:
        with self.lock:
            return AgentState(self.position.copy(), self.velocity.copy(), self.angles.copy(),
                              self.gripper_closed, enabled=self.state != "fault",
                              joints=self.joints.copy())


class UR5eBackend:
    """Backend for UR5e arms described by a lab file (:class:`RobotsConfig`).

    ``factory`` makes the ur_rtde interfaces (default: real ones, or fakes with
    ``GOCMPC_FAKE_RTDE=1``); ``receiver`` can replace the UDP keypoint receiver;
    ``dry_run`` connects and reads (receive interface only) but sends nothing that moves,
    logging the ``servoL`` targets it would send. ``clock`` (s, monotonic) times the
    grippers' ``close_time``; tests pass a fake one.
    """

    name = "ur5e"
    #: the name faults of the keypoint stream are recorded under (in place of an arm's)
    STREAM = "keypoint stream"
    #: the world runs on its own clock: :meth:`advance` paces the wall clock
    realtime = True

    def __init__(self, config: RobotsConfig, *, factory: RTDEFactory | None = None,
                 dry_run: bool = False, receiver: KeypointReceiver | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.config = config
        self._clock = clock
        self.factory = factory if factory is not None else default_factory(config)
        self.dry_run = dry_run
        self.events = EventLog()
        self.receiver = receiver if receiver is not None else KeypointReceiver(config.keypoints)
        self.arms: dict[str, _Arm] = {}
        self.guard: ClearanceGuard | None = None
        self.last_clearance = None  # the last ClearanceCheck (for logs and tests)
        self.scene: Scene | None = None
        self._watch: list[str] = []
        self._keys: list[str] = []
        self._handovers: dict[str, _HandOver] = {}  # giver -> its open, waiting
        self._fault: BackendError | None = None
        self._faulting = False  # the first fault is halting the arms (its error comes after)
        self._fault_event = threading.Event()
        self._fault_lock = threading.Lock()
        self._t0 = time.monotonic()
        self._observe_time: float | None = None
        self._deadline: float | None = None
        self._closed = False
        self._started = False
        self._refusals = 0  # clearance refusals in a row (on_clearance_violation: hold)

    # --- Backend protocol ------------------------------------------------------------------
    def describe_agents(self, agents: tuple[AgentInfo, ...]) -> tuple[AgentInfo, ...]:
        """The spec's agents as the lab file has them (:func:`lab_agent`: calibrated base,
        TCP offset, the tool capsule the clearance guard checks), so the controller plans
        with the bodies the guard sees (:class:`gocmpc.mpc.interface.DescribesAgents`).
        Agents the lab file does not have are left as they are (:meth:`start` refuses them)."""
        out = []
        for agent in agents:
            cfg = self.config.agents.get(agent.name)
            if cfg is None:
                out.append(agent)
                continue
            self._warn_base(agent, cfg)
            if off_axis(cfg):
                log.warning("agent '%s': tcp_offset %s in %s is off the flange's z axis; the "
                            "controller models the tool along that axis, %.3f m deep, where "
                            "the clearance check ends it at the TCP", agent.name,
                            list(cfg.tcp_offset), self.config.source, cfg.tcp_offset[2])
            out.append(lab_agent(agent, cfg))
        return tuple(out)

    def _warn_base(self, agent: AgentInfo, cfg: ArmConfig) -> None:
        if np.linalg.norm(np.asarray(agent.base[:3]) - np.asarray(cfg.base[:3])) > 0.01:
            log.warning("agent '%s': the spec's base %s differs from the calibrated base "
                        "%s in %s; using the calibrated one", agent.name,
                        list(agent.base), list(cfg.base), self.config.source)

    def start(self, scene: Scene) -> Observation:
        """Connect to every arm the scene uses, wait for its keypoints, start servoing."""
        if self._started:
            raise BackendError("ur5e backend: start() was already called")
        self._started = True
        missing = [a.name for a in scene.agents if a.name not in self.config.agents]
        if missing:
            raise BackendError(f"agents {missing} are not in {self.config.source} "
                               f"(it has {sorted(self.config.agents)})")
        self.scene = scene
        self._keys = sorted(scene.keypoints())
        self._watch = list(self.config.keypoints.watch) if self.config.keypoints.watch \
            is not None else self._keys
        self.receiver.expect(sorted(set(self._keys) | set(self._watch)) if self._keys else None)
        try:
            self.receiver.start()
            for agent in scene.agents:
                cfg = self.config.agents[agent.name]
                self._warn_base(agent, cfg)
                arm = _Arm(agent.name, cfg, self)
                self.arms[agent.name] = arm
                arm.connect(self.factory, self.dry_run, self.config.safety.watchdog_frequency)
            late = self.receiver.wait_for(self._watch, self.config.keypoints.startup_timeout)
            if late:
                raise BackendError(f"no fresh keypoints after "
                                   f"{self.config.keypoints.startup_timeout} s for {late} on udp "
                                   f"{self.config.keypoints.host}:{self.receiver.port}")
        except BaseException:
            self.close()
            raise
        if len(self.arms) >= 2 and self.config.safety.min_clearance is not None:
            self.guard = ClearanceGuard({n: a.config for n, a in self.arms.items()},
                                        self.config.safety.min_clearance)
        self._t0 = time.monotonic()
        for arm in self.arms.values():
            arm.start_thread()
        return self.observe()

    def observe(self) -> Observation:
        self._check()
        now = time.monotonic()
        self._observe_time = now
        fresh = self.receiver.fresh()
        keypoints = {k: fresh[k] for k in self._keys if k in fresh} if self._keys else fresh
        for arm in self.arms.values():
            try:
                arm.read_joints()
            except RuntimeError as e:
                self._on_fault(arm.name, arm._explain(e))
                self._check()
        late = self._poll_grippers()
        self._release_handovers(late)
        for name, why in late.items():  # not a hand-over's taker: a lone close or open
            self._gripper_fault(name, BackendError(f"arm '{name}': gripper {why}"))
        return Observation(now - self._t0, {n: a.agent_state() for n, a in self.arms.items()},
                           keypoints)

    def command(self, commands: dict[str, AgentCommand]) -> None:
        self._check()
        unknown = sorted(set(commands) - set(self.arms))
        if unknown:
            raise BackendError(f"commands for unknown agents {unknown}")
        origin = self._observe_time if self._observe_time is not None else time.monotonic()
        checked: dict[str, AgentCommand] = {}
        for name, cmd in commands.items():
            try:
                checked[name] = check_plan(name, cmd, self.arms[name].config,
                                           self.config.safety, self.events)
            except SafetyError as e:
                self._on_fault(name, str(e).removeprefix(f"arm '{name}': "), error=e)
                raise
        accepted = self._check_clearance(checked)
        self._set_grippers(checked)  # also when refused: a gripper moves no link towards an arm
        if not accepted:
            return
        for name, arm in self.arms.items():
            cmd = checked.get(name)
            if cmd is None:
                arm.hold()
            else:
                arm.install(cmd, origin)

    def advance(self, duration: float) -> None:
        """Pace the wall clock: return ``duration`` s after the previous advance ended."""
        self._check()
        now = time.monotonic()
        if self._deadline is None or self._deadline + duration < now:
            self._deadline = now  # first call, or far behind: do not try to catch up
        self._deadline += duration
        remaining = self._deadline - now
        if remaining > 0:
            self._fault_event.wait(remaining)
        self._check()

    def disturb(self, action: DisturbanceAction) -> None:
        raise BackendError(f"ur5e backend: cannot apply a '{action.kind}' disturbance to real "
                           "objects; move them by hand")

    def close(self) -> None:
        """Stop every arm (servoStop, then stopScript), disconnect, stop the receiver."""
        if self._closed:
            return
        self._closed = True
        for arm in self.arms.values():
            arm.halt()
        for arm in self.arms.values():
            arm.join()
            if arm.control is not None:
                arm._wait_still()
                arm.halt(stop_script=True)
            arm.disconnect()
        self.receiver.stop()

    def emergency_stop_all(self) -> None:
        """Stop every arm now (servoStop, stopScript) without waiting; for Ctrl-C handlers.

        It is recorded as the backend's fault, so the control loop's next call raises even if
        the interrupt that asked for it never reaches the loop (CasADi swallows one that lands
        in an IPOPT solve), and a loop waiting in :meth:`advance` wakes at once."""
        for arm in self.arms.values():
            arm.halt()
        for arm in self.arms.values():
            arm.halt(stop_script=True)
            self.events.add(arm.name, "emergency_stop", "servoStop and stopScript sent",
                            logging.ERROR)
        with self._fault_lock:
            if self._fault is None:
                self._fault = BackendError("emergency stop: every arm was stopped")
        self._fault_event.set()
        log.warning("emergency stop: all arms stopped")

    def __enter__(self) -> UR5eBackend:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is not None and issubclass(exc_type, KeyboardInterrupt):
            self.emergency_stop_all()
        self.close()

    # --- grippers ----------------------------------------------------------------------------
    def _set_grippers(self, commands: dict[str, AgentCommand]) -> None:
        """Send the grippers' changes: closes first, then opens. An open beside a close is a
        hand-over: it waits (:meth:`_release_handovers`) so the giver never lets go before
        the taker holds; this call never waits for a gripper."""
        closing, opening = [], []
        for name, cmd in commands.items():
            if cmd.gripper is None:
                continue
            close = cmd.gripper == "close"
            if name in self._handovers:  # its gripper is still closed
                if close:
                    del self._handovers[name]
                    self.events.add(name, "handover", "told to close again: stays closed, "
                                    "no longer waits to open", logging.INFO)
                continue  # "open" again: still waiting for the taker
            arm = self.arms[name]
            if close == arm.gripper_sent:
                continue
            if arm.gripper is None:
                raise BackendError(f"arm '{name}' has no gripper in {self.config.source}")
            (closing if close else opening).append(name)
        now = self._clock()
        for name in closing:
            self._send_gripper(self.arms[name], True, now)
        for name in opening:
            if closing:
                self._handovers[name] = _HandOver(name, tuple(closing), now)
                self.events.add(name, "handover", "keeps its gripper closed until "
                                f"{_arm_list(closing)} {'holds' if len(closing) == 1 else 'hold'}",
                                logging.INFO)
                continue
            self._send_gripper(self.arms[name], False, now)

    @staticmethod
    def _send_gripper(arm: _Arm, closed: bool, now: float) -> None:
        assert arm.gripper is not None
        arm.gripper.set_closed(closed)
        arm.gripper_sent, arm.gripper_since = closed, now

    def _poll_grippers(self) -> dict[str, str]:
        """Ask every gripper on its way whether it got there (Robotiq: its report; digital
        outputs and dry runs: ``close_time`` s after it was sent), so the observation says
        what it did; returns why each one that did not within ``close_time`` is late.

        Called once a cycle from :meth:`observe`, never from a servo tick: asking a Robotiq
        is a socket round trip, too slow for a 2 ms tick, and a cycle late is only a later
        report."""
        now = self._clock()
        late: dict[str, str] = {}
        for name, arm in self.arms.items():
            if arm.gripper_since is None:
                continue
            gcfg = arm.config.gripper
            assert arm.gripper is not None and gcfg is not None  # it was sent a change
            try:
                done = arm.gripper.holding() if arm.gripper_sent else arm.gripper.opened()
            except BackendError as e:
                self._gripper_fault(name, e)
            waited = now - arm.gripper_since
            if done or (done is None and waited >= gcfg.close_time):
                arm.gripper_since = None
            elif done is False and waited > gcfg.close_time:
                status = getattr(arm.gripper, "status", "")
                late[name] = (f"reported no {'hold' if arm.gripper_sent else 'open'} within its "
                              f"close_time {gcfg.close_time} s"
                              + (f" ({status})" if status else ""))
        return late

    def _release_handovers(self, late: dict[str, str]) -> None:
        """Open each waiting giver whose takers all hold (:meth:`_poll_grippers` saw them get
        there); fail a hand-over whose taker is ``late`` (no hold within its ``close_time``)
        or was told to open first: the giver stays closed, every arm halts and the error
        names both arms. The giver goes on reporting closed until its own open is seen."""
        for giver, h in list(self._handovers.items()):
            for taker in h.takers:
                arm = self.arms[taker]
                if not arm.gripper_sent:
                    self._fail_handover(h, f"arm '{taker}' was told to open before it held")
                if taker in late:
                    self._fail_handover(h, f"arm '{taker}' {late.pop(taker)}")
            if not all(self.arms[t].gripper_closed for t in h.takers):
                continue
            del self._handovers[giver]
            now = self._clock()
            try:
                self._send_gripper(self.arms[giver], False, now)
            except BackendError as e:
                self._gripper_fault(giver, e)
            self.events.add(giver, "handover", f"opened {now - h.since:.2f} s after "
                            f"{_arm_list(h.takers)} closed, once "
                            f"{'it' if len(h.takers) == 1 else 'they'} held", logging.INFO)

    def _fail_handover(self, h: _HandOver, why: str) -> NoReturn:
        del self._handovers[h.giver]
        reason = (f"hand-over to {_arm_list(h.takers)} failed: {why}; arm '{h.giver}' keeps "
                  "its gripper closed")
        self._on_fault(h.giver, reason)
        raise self._fault or BackendError(f"arm '{h.giver}': {reason}")

    def _gripper_fault(self, arm: str, error: BackendError) -> NoReturn:
        """A gripper call failed outside :meth:`command`: halt every arm like any fault."""
        self._on_fault(arm, str(error).removeprefix(f"arm '{arm}': "), error=error)
        raise self._fault or error

    # --- helpers -----------------------------------------------------------------------------
    def _check_clearance(self, plans: dict[str, AgentCommand]) -> bool:
        """Whether ``plans`` keep ``safety.min_clearance`` between the arms. Refused plans
        are never installed: under ``on_clearance_violation: hold`` every arm stops where it
        is (False), until ``max_refusals`` refusals in a row, or the first under ``halt``,
        halt every arm and raise :class:`ClearanceError` naming both. A dry run logs the
        clearance instead (True).

        Holding is what keeps a cell running: the controller keeps its margin (3 cm) in its
        own model, but the arms follow their plans only to within about a centimetre when
        the computer is busy (late servo ticks), which brings a pair passing close below the
        2 cm limit now and then; stopping both and re-planning from where they stand opens
        the gap again, where a halt ended the run."""
        if self.guard is None:
            return True
        joints, poses = {}, {}
        for name, arm in self.arms.items():
            with arm.lock:
                joints[name] = arm.joints.copy()
                if arm.state == "servo":  # where the servo is heading from, as install() does
                    poses[name] = (arm.limiter.position.copy(), arm.limiter.angles.copy())
                else:
                    poses[name] = (arm.position.copy(), arm.angles.copy())
        result = self.guard.check(plans, joints, poses)
        self.last_clearance = result
        error = self.guard.refusal(result)
        c = result.clearance
        if self.dry_run:
            detail = (f"would refuse: {error}" if error is not None else
                      f"{c.describe()} at +{result.at:.2f} s")
            self.events.add(c.first[0] or next(iter(self.arms)), "clearance", detail,
                            logging.WARNING if error is not None else logging.INFO)
            return True
        if error is None:
            self._refusals = 0
            return True
        self._refusals += 1
        safety = self.config.safety
        if safety.on_clearance_violation == "hold" and self._refusals < safety.max_refusals:
            self.events.add(error.arms[0], "refused",
                            f"{error}; holding every arm ({self._refusals} in a row, "
                            f"max_refusals {safety.max_refusals})", logging.WARNING)
            for arm in self.arms.values():
                arm.stop_for_clearance(str(error))
            return False
        self.events.add(error.arms[0], "refused", str(error), logging.ERROR)
        self._on_fault(error.arms[0], str(error), error=error)
        raise error

    @property
    def keypoint_port(self) -> int:
        """The UDP port keypoints are received on (useful when the lab file says 0)."""
        return self.receiver.port

    def stream_stats(self) -> dict[str, Any]:
        """The keypoint stream's counts (messages kept, drops by reason) for the summary."""
        return self.receiver.stats()

    def _keypoint_ages(self) -> dict[str, float]:
        return self.receiver.ages(self._watch)

    def _on_fault(self, arm: str, reason: str, error: BackendError | None = None) -> None:
        """Stop every arm, then record the first fault as the backend's error; called from
        any thread. The error is published only once every arm is halted, so the control
        loop never reports a fault while an arm is still moving; a later fault (another
        thread) waits for the first one's halts. On return the error is set."""
        with self._fault_lock:
            first = not self._faulting and self._fault is None
            self._faulting = True
        if arm in self.arms:
            self.arms[arm].state = "fault"
        if not first:
            self._fault_event.wait(FAULT_HALT_WAIT)
            return
        self.events.add(arm, "fault", reason, logging.ERROR)
        for other in self.arms.values():
            other.halt()
        with self._fault_lock:
            if self._fault is None:
                self._fault = error or BackendError(
                    reason if arm == self.STREAM else f"arm '{arm}': {reason}")
        self._fault_event.set()

    def _check(self) -> None:
        if self._fault is not None:
            raise self._fault
        if self._closed:
            raise BackendError("ur5e backend is closed")
        if self.arms and any(a.thread is not None for a in self.arms.values()):
            stream = self.receiver.fault()
            if stream is not None:
                self._on_fault(self.STREAM, stream)
                raise self._fault or BackendError(stream)
        now = time.monotonic()
        limit = self.config.safety.max_servo_gap
        for arm in self.arms.values():
            gap = now - arm.last_tick
            if arm.thread is not None and arm.state != "halted" and gap > limit:
                reason = f"late replies: no servo tick for {gap:.3f} s (limit {limit} s)"
                self._on_fault(arm.name, reason)
                raise self._fault or BackendError(f"arm '{arm.name}': {reason}")
