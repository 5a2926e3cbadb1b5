"""Fakes of ur_rtde's interfaces, for tests and for rehearsing a run without robots.

:class:`FakeRTDEReceiveInterface`, :class:`FakeRTDEControlInterface` and
:class:`FakeRTDEIOInterface` have the same names and signatures as ur_rtde's classes for every
method the backend uses (a test checks this against the real classes); ``servoL`` and the
other methods that ur_rtde binds without argument names take positional arguments only.

Each IP address is one :class:`FakeArm` in a :class:`FakeLab`; the three interfaces of one
address share it. Motion is kinematic and evaluated lazily on the wall clock: ``servoL`` moves
the TCP linearly to its target over the call's ``time``; ``servoStop(a)`` decelerates from the
current velocity at ``a``. ``getActualQ`` is the closed-form IK of the current TCP pose (less
the ``setTcp`` offset), each reading nearest the previous one, as a real arm's joints would be. Faults can be injected per arm: :meth:`FakeArm.protective_stop`,
:meth:`FakeArm.emergency_stop`, :meth:`FakeArm.disconnect` and :attr:`FakeArm.latency`
(late replies). As on a real controller, a missed ``setWatchdog`` deadline stops the script.
Constructing an interface for an address that is not in the lab raises RuntimeError, as
ur_rtde does when no robot answers.
"""

from __future__ import annotations

import datetime
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import ur_analytic_ik

from gocmpc.backends.ur5e.frames import BaseFrame, matrix_to_rotvec, rotvec_to_matrix
from gocmpc.geometry.ur5e import HOME, nearest_solution, pose_matrix

#: UR safety modes (getSafetyMode) and robot modes (getRobotMode) the fake reports
SAFETY_NORMAL, SAFETY_PROTECTIVE_STOP, SAFETY_ROBOT_EMERGENCY_STOP = 1, 3, 7
ROBOT_MODE_RUNNING = 7

#: calls that make the arm move or change outputs (what dry-run must never send)
MOTION_CALLS = frozenset({"servoL", "servoStop", "speedStop", "stopScript", "setTcp",
                          "setStandardDigitalOut", "setToolDigitalOut",
                          "setConfigurableDigitalOut", "robotiq"})


@dataclass
class _Segment:
    """Motion since ``t0`` (monotonic s): linear to ``p1`` over ``duration``, or braking."""

    t0: float
    p0: np.ndarray
    r0: np.ndarray
    p1: np.ndarray
    r1: np.ndarray
    duration: float
    decel: float | None = None  # braking at this rate from velocity v0 when set
    v0: np.ndarray = field(default_factory=lambda: np.zeros(3))


class FakeArm:
    """The simulated state of one arm (base frame), shared by its three interfaces."""

    def __init__(self, ip: str, pose: list[float] | np.ndarray):
        p = np.asarray(pose, dtype=float)
        self.ip = ip
        self._lock = threading.RLock()
        self._seg = _Segment(time.monotonic(), p[:3].copy(), rotvec_to_matrix(p[3:]),
                             p[:3].copy(), rotvec_to_matrix(p[3:]), 0.0)
        self.safety_mode = SAFETY_NORMAL
        self.connected = True
        self.program_running = True
        self.latency = 0.0
        self.tcp_offset = [0.0] * 6
        self.digital_out: dict[tuple[str, int], bool] = {}
        self.gripper_position: int | None = None
        # the fake Robotiq's status: after a move, OBJ reads "moving" (0) this many times,
        # then "stopped on an object" (2) after a close if gripper_finds_object, else "at
        # the requested position" (3)
        self.gripper_polls_to_stop = 0
        self.gripper_finds_object = True
        self.gripper_moving_polls = 0  # readings left that report the move under way
        self.calls: list[tuple[str, tuple[Any, ...]]] = []
        self.max_commanded_speed = 0.0
        self.watchdog_period: float | None = None
        self.last_kick = time.monotonic()
        self.boot = time.monotonic()
        self.control_count = 0
        self._q: np.ndarray | None = None  # the last joints reported (IK seed)
        self._q_key: tuple | None = None  # the pose they were computed for

    # --- fault injection -------------------------------------------------------------------
    def protective_stop(self) -> None:
        """Freeze the arm and enter a protective stop, as after a collision."""
        with self._lock:
            self._freeze()
            self.safety_mode = SAFETY_PROTECTIVE_STOP
            self.program_running = False

    def emergency_stop(self) -> None:
        with self._lock:
            self._freeze()
            self.safety_mode = SAFETY_ROBOT_EMERGENCY_STOP
            self.program_running = False

    def disconnect(self) -> None:
        """Lose the network: isConnected() turns False, commands raise RuntimeError."""
        with self._lock:
            self.connected = False

    # --- kinematics --------------------------------------------------------------------------
    def _state(self, now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position (3,), rotation (3, 3), velocity (3,)) at ``now``."""
        s = self._seg
        dt = max(0.0, now - s.t0)
        if s.decel is not None:
            speed = float(np.linalg.norm(s.v0))
            if speed < 1e-12:
                return s.p0.copy(), s.r0.copy(), np.zeros(3)
            direction = s.v0 / speed
            t_stop = speed / s.decel
            tau = min(dt, t_stop)
            p = s.p0 + direction * (speed * tau - 0.5 * s.decel * tau * tau)
            v = direction * max(0.0, speed - s.decel * dt)
            return p, s.r0.copy(), v
        if s.duration <= 0.0 or dt >= 2.0 * s.duration:
            return s.p1.copy(), s.r1.copy(), np.zeros(3)
        if dt >= s.duration:  # between two streamed servo targets the arm is still moving
            return s.p1.copy(), s.r1.copy(), (s.p1 - s.p0) / s.duration
        f = dt / s.duration
        p = s.p0 + f * (s.p1 - s.p0)
        r = s.r0 @ rotvec_to_matrix(f * matrix_to_rotvec(s.r0.T @ s.r1))
        return p, r, (s.p1 - s.p0) / s.duration

    def _freeze(self) -> None:
        now = time.monotonic()
        p, r, _ = self._state(now)
        self._seg = _Segment(now, p, r, p, r, 0.0)

    def _check_watchdog(self, now: float) -> None:
        if (self.watchdog_period is not None and self.program_running
                and now - self.last_kick > self.watchdog_period):
            self._freeze()
            self.program_running = False

    def _call(self, name: str, args: tuple[Any, ...]) -> float:
        """Common entry of every interface call: latency, record, watchdog; returns now."""
        if self.latency > 0.0:
            time.sleep(self.latency)
        now = time.monotonic()
        with self._lock:
            self.calls.append((name, args))
            self._check_watchdog(now)
        return now

    def _require_connection(self, name: str) -> None:
        if not self.connected:
            raise RuntimeError(f"{name}: RTDE connection to {self.ip} lost")

    def pose(self) -> list[float]:
        """Current TCP pose, base frame, UR style [x, y, z, rx, ry, rz]."""
        with self._lock:
            p, r, _ = self._state(time.monotonic())
        return [*map(float, p), *map(float, matrix_to_rotvec(r))]

    def joints(self) -> list[float]:
        """Joints (6,) for the current TCP pose: IK nearest the last reading (the first one
        nearest UR's home posture turned towards the TCP); the last reading if unreachable."""
        with self._lock:
            p, r, _ = self._state(time.monotonic())
            key = (p.tobytes(), r.tobytes(), tuple(self.tcp_offset))
            if self._q is not None and key == self._q_key:  # not moved since the last reading
                return [float(v) for v in self._q]
            self._q_key = key
            off = np.asarray(self.tcp_offset, dtype=float)
            flange = pose_matrix(p, r) @ np.linalg.inv(pose_matrix(off[:3],
                                                                   rotvec_to_matrix(off[3:])))
            if self._q is None:
                seed = HOME.copy()
                seed[0] = np.arctan2(-p[1], -p[0])  # at q1 = 0 the arm stretches along -x
            else:
                seed = self._q
            sols = ur_analytic_ik.ur5e.inverse_kinematics(np.ascontiguousarray(flange))
            q = nearest_solution(np.array(sols), seed) if len(sols) else None
            if q is not None:
                self._q = q
            return [float(v) for v in (self._q if self._q is not None else seed)]

    def motion_calls(self) -> list[str]:
        with self._lock:
            return [n for n, _ in self.calls if n in MOTION_CALLS]

    def call_names(self) -> list[str]:
        with self._lock:
            return [n for n, _ in self.calls]


class FakeLab:
    """A set of fake arms keyed by IP; hands out interface classes bound to itself."""

    def __init__(self) -> None:
        self.arms: dict[str, FakeArm] = {}

    def add(self, ip: str, pose: list[float] | np.ndarray) -> FakeArm:
        """Add an arm at ``ip`` whose TCP starts at ``pose`` (base frame, [x,y,z,rx,ry,rz])."""
        arm = FakeArm(ip, pose)
        self.arms[ip] = arm
        return arm

    @classmethod
    def for_config(cls, config: Any) -> FakeLab:
        """One arm per agent of a RobotsConfig, its tool down at the centre of its box."""
        lab = cls()
        for arm in config.agents.values():
            frame = BaseFrame.from_pose(arm.base, arm.neutral)
            centre = (np.asarray(arm.workspace.lower) + np.asarray(arm.workspace.upper)) / 2.0
            lab.add(arm.ip, frame.world_to_base_pose(centre, np.zeros(3)))
        return lab

    def arm(self, ip: str) -> FakeArm:
        if ip not in self.arms:
            raise RuntimeError(f"connection refused: no robot at {ip}")
        return self.arms[ip]


class FakeRTDEReceiveInterface:
    """Fake of ``rtde_receive.RTDEReceiveInterface`` (the methods the backend uses)."""

    lab: FakeLab = FakeLab()

    def __init__(self, hostname: str, frequency: float = -1.0, variables: list[str] = [],  # noqa: B006 - mirrors ur_rtde
                 verbose: bool = False, use_upper_range_registers: bool = False,
                 rt_priority: int = 0) -> None:
        self._arm = self.lab.arm(hostname)

    def getActualTCPPose(self) -> list[float]:
        self._arm._call("getActualTCPPose", ())
        return self._arm.pose()

    def getActualTCPSpeed(self) -> list[float]:
        now = self._arm._call("getActualTCPSpeed", ())
        with self._arm._lock:
            _, _, v = self._arm._state(now)
        return [*map(float, v), 0.0, 0.0, 0.0]

    def getActualQ(self) -> list[float]:
        self._arm._call("getActualQ", ())
        return self._arm.joints()

    def isProtectiveStopped(self) -> bool:
        self._arm._call("isProtectiveStopped", ())
        return self._arm.safety_mode == SAFETY_PROTECTIVE_STOP

    def isEmergencyStopped(self) -> bool:
        self._arm._call("isEmergencyStopped", ())
        return self._arm.safety_mode == SAFETY_ROBOT_EMERGENCY_STOP

    def getSafetyMode(self) -> int:
        self._arm._call("getSafetyMode", ())
        return self._arm.safety_mode

    def getRobotMode(self) -> int:
        self._arm._call("getRobotMode", ())
        return ROBOT_MODE_RUNNING

    def getTimestamp(self) -> float:
        now = self._arm._call("getTimestamp", ())
        return now - self._arm.boot

    def isConnected(self) -> bool:
        self._arm._call("isConnected", ())
        return self._arm.connected

    def disconnect(self) -> None:
        self._arm._call("receive.disconnect", ())


class FakeRTDEControlInterface:
    """Fake of ``rtde_control.RTDEControlInterface`` (the methods the backend uses)."""

    lab: FakeLab = FakeLab()

    def __init__(self, hostname: str, frequency: float = -1.0, flags: int = 1,
                 ur_cap_port: int = 50002, rt_priority: int = 0) -> None:
        self._arm = self.lab.arm(hostname)
        self._period = 1.0 / (frequency if frequency > 0 else 500.0)
        with self._arm._lock:
            self._arm.control_count += 1
            self._arm.program_running = self._arm.safety_mode == SAFETY_NORMAL

    def servoL(self, arg0: list[float], arg1: float, arg2: float, arg3: float,
               arg4: float, arg5: float, /) -> bool:
        """Servo the TCP to pose ``arg0`` (base frame) over ``arg3`` s (lookahead/gain unused)."""
        arm = self._arm
        now = arm._call("servoL", (list(arg0), arg1, arg2, arg3, arg4, arg5))
        arm._require_connection("servoL")
        target = np.asarray(arg0, dtype=float)
        if target.shape != (6,) or not np.all(np.isfinite(target)):
            raise RuntimeError("servoL: pose must be 6 finite numbers")
        with arm._lock:
            if not arm.program_running:
                return False
            p, r, _ = arm._state(now)
            duration = max(float(arg3), 1e-4)
            # the speed the controller is asked for: from the previous target to this one
            previous = arm._seg.p1 if arm._seg.decel is None else p
            arm.max_commanded_speed = max(arm.max_commanded_speed,
                                          float(np.linalg.norm(target[:3] - previous)) / duration)
            arm._seg = _Segment(now, p, r, target[:3].copy(), rotvec_to_matrix(target[3:]), duration)
        return True

    def servoStop(self, a: float = 10.0) -> bool:
        arm = self._arm
        now = arm._call("servoStop", (a,))
        arm._require_connection("servoStop")
        with arm._lock:
            p, r, v = arm._state(now)
            arm._seg = _Segment(now, p, r, p, r, 0.0, decel=float(a), v0=v)
        return True

    def speedStop(self, a: float = 10.0) -> bool:
        return self.servoStop(a)

    def stopScript(self) -> None:
        arm = self._arm
        arm._call("stopScript", ())
        with arm._lock:
            arm._freeze()
            arm.program_running = False

    def initPeriod(self) -> datetime.timedelta:
        return datetime.timedelta(seconds=time.monotonic())

    def waitPeriod(self, arg0: datetime.timedelta, /) -> None:
        remaining = arg0.total_seconds() + self._period - time.monotonic()
        if remaining > 0.0:
            time.sleep(remaining)

    def setTcp(self, arg0: list[float], /) -> bool:
        self._arm._call("setTcp", (list(arg0),))
        self._arm._require_connection("setTcp")
        self._arm.tcp_offset = [float(x) for x in arg0]
        return True

    def getTCPOffset(self) -> list[float]:
        self._arm._call("getTCPOffset", ())
        return list(self._arm.tcp_offset)

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:
        arm = self._arm
        arm._call("setWatchdog", (min_frequency,))
        with arm._lock:
            arm.watchdog_period = 1.0 / float(min_frequency)
            arm.last_kick = time.monotonic()
        return True

    def kickWatchdog(self) -> bool:
        arm = self._arm
        now = arm._call("kickWatchdog", ())
        with arm._lock:
            arm.last_kick = now
        return True

    def isProgramRunning(self) -> bool:
        self._arm._call("isProgramRunning", ())
        return self._arm.program_running

    def isConnected(self) -> bool:
        self._arm._call("isConnected", ())
        return self._arm.connected

    def disconnect(self) -> None:
        self._arm._call("control.disconnect", ())


class FakeRTDEIOInterface:
    """Fake of ``rtde_io.RTDEIOInterface`` (digital outputs)."""

    lab: FakeLab = FakeLab()

    def __init__(self, hostname: str, verbose: bool = False,
                 use_upper_range_registers: bool = False) -> None:
        self._arm = self.lab.arm(hostname)

    def _set(self, bank: str, pin: int, level: bool) -> bool:
        self._arm._require_connection(f"set{bank}DigitalOut")
        self._arm.digital_out[(bank, int(pin))] = bool(level)
        return True

    def setStandardDigitalOut(self, arg0: int, arg1: bool, /) -> bool:
        self._arm._call("setStandardDigitalOut", (arg0, arg1))
        return self._set("standard", arg0, arg1)

    def setConfigurableDigitalOut(self, arg0: int, arg1: bool, /) -> bool:
        self._arm._call("setConfigurableDigitalOut", (arg0, arg1))
        return self._set("configurable", arg0, arg1)

    def setToolDigitalOut(self, arg0: int, arg1: bool, /) -> bool:
        self._arm._call("setToolDigitalOut", (arg0, arg1))
        return self._set("tool", arg0, arg1)

    def disconnect(self) -> None:
        self._arm._call("io.disconnect", ())


class FakeRobotiq:
    """Fake of the Robotiq socket client: records positions (0 open .. 255 closed) and
    answers ``GET`` for STA, PRE, POS and OBJ (see :attr:`FakeArm.gripper_polls_to_stop`).
    Status readings are counted in the arm's calls as ``("robotiq.get", (var,))``."""

    def __init__(self, arm: FakeArm):
        self._arm = arm

    def activate(self) -> None:
        self._arm._call("robotiq.activate", ())

    def move(self, position: int, speed: int, force: int) -> None:
        self._arm._call("robotiq", (position, speed, force))
        self._arm._require_connection("robotiq")
        with self._arm._lock:
            self._arm.gripper_position = int(position)
            self._arm.gripper_moving_polls = self._arm.gripper_polls_to_stop

    def get(self, var: str) -> int:
        arm = self._arm
        arm._call("robotiq.get", (var,))
        arm._require_connection("robotiq")
        with arm._lock:
            position = arm.gripper_position if arm.gripper_position is not None else 0
            if var == "STA":
                return 3
            if var in ("PRE", "POS"):
                return position
            if var == "OBJ":
                if arm.gripper_moving_polls > 0:
                    arm.gripper_moving_polls -= 1
                    return 0
                return 2 if position > 127 and arm.gripper_finds_object else 3
        raise RuntimeError(f"robotiq gripper: unexpected reply '?' to GET {var}")

    def close(self) -> None:
        pass


class FakeRTDEFactory:
    """The backend's connection factory, backed by a :class:`FakeLab`."""

    def __init__(self, lab: FakeLab):
        self.lab = lab
        bound = {"lab": lab}
        self._receive = type("FakeRTDEReceiveInterface", (FakeRTDEReceiveInterface,), bound)
        self._control = type("FakeRTDEControlInterface", (FakeRTDEControlInterface,), bound)
        self._io = type("FakeRTDEIOInterface", (FakeRTDEIOInterface,), bound)

    def receive(self, ip: str) -> FakeRTDEReceiveInterface:
        return self._receive(ip)

    def control(self, ip: str, frequency: float) -> FakeRTDEControlInterface:
        return self._control(ip, frequency)

    def io(self, ip: str) -> FakeRTDEIOInterface:
        return self._io(ip)

    def robotiq(self, ip: str, host: str, port: int) -> FakeRobotiq:
        return FakeRobotiq(self.lab.arm(ip))
