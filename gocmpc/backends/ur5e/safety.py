"""The safety layer between the controller's plans and the arms.

Three checks, each with one job:

* :func:`check_plan` runs once per MPC cycle on every :class:`AgentCommand`: the plan must be
  finite and well-shaped (else it is refused with :class:`SafetyError`); points outside the
  arm's workspace box are clamped onto it or refused (``on_workspace_violation``); tilt is
  clamped to ``max_tilt``; planned velocities are scaled down to ``max_speed``.
* :class:`MotionLimiter` runs at the servo rate on the interpolated target: it limits the
  step (speed), the change of step (acceleration, with braking distance so it does not
  overshoot) and the angular speed, and clamps into the box again; it is what actually
  reaches ``servoL``, so no plan can ask for more than the limits.
* :class:`Watchdog` says whether an arm may move: no fresh plan within ``plan_deadline`` or a
  watched keypoint older than ``max_age`` -> stop (decelerate) until both are fresh again.
* :class:`ClearanceGuard` runs once per MPC cycle on all plans together: every arm's body
  (capsules of :mod:`gocmpc.geometry.bodies` at its lab-file base, joints from the measured
  ``getActualQ`` and closed-form IK along the plan) must stay ``min_clearance`` away from
  every other arm's at every sampled time; otherwise the plans are refused
  (:class:`ClearanceError`) and the backend halts every arm.

Every intervention is a :class:`SafetyEvent`, logged and kept in an :class:`EventLog`.
Units: m, s, rad, world frame.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, replace

import numpy as np

from gocmpc.backends.ur5e.frames import BaseFrame, rotvec_to_matrix
from gocmpc.backends.ur5e.robots import ArmConfig, SafetyConfig
from gocmpc.errors import SafetyError
from gocmpc.geometry.bodies import TOOL, Capsules, UR5eBody
from gocmpc.geometry.clearance import Clearance, pair_distances, pairwise_clearance
from gocmpc.geometry.ur5e import pose_matrices, pose_matrix, rotation_matrices
from gocmpc.ir.scene import AgentInfo
from gocmpc.mpc.interface import AgentCommand

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SafetyEvent:
    """One intervention: ``kind`` in refused, clamped_workspace, clamped_tilt, clamped_speed,
    limited_motion, stopped_stale_plan, stopped_stale_keypoints, stopped_workspace,
    stopped_clearance (every arm held after a refused plan), resumed,
    fault, emergency_stop, handover (a giver's open held back until the taker holds)."""

    arm: str
    kind: str
    detail: str
    time: float


class EventLog:
    """Thread-safe record of safety events; repeated kinds per arm are logged once a second."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._events: list[SafetyEvent] = []
        self._last_logged: dict[tuple[str, str], float] = {}

    def add(self, arm: str, kind: str, detail: str, level: int = logging.WARNING) -> SafetyEvent:
        now = time.time()
        ev = SafetyEvent(arm, kind, detail, now)
        with self._lock:
            self._events.append(ev)
            last = self._last_logged.get((arm, kind), -np.inf)
            loud = now - last >= 1.0
            if loud:
                self._last_logged[(arm, kind)] = now
        if loud:
            log.log(level, "safety: arm '%s' %s: %s", arm, kind, detail)
        return ev

    def events(self, arm: str | None = None, kind: str | None = None) -> list[SafetyEvent]:
        with self._lock:
            return [e for e in self._events
                    if (arm is None or e.arm == arm) and (kind is None or e.kind == kind)]


def check_plan(arm_name: str, cmd: AgentCommand, arm: ArmConfig, safety: SafetyConfig,
               events: EventLog) -> AgentCommand:
    """Validate one plan; returns the (possibly clamped) plan or raises :class:`SafetyError`.

    ``cmd.positions``/``velocities``/``angles`` must be (H, 3) with H >= 1 and ``dt`` > 0.
    """
    pos = np.asarray(cmd.positions, dtype=float)
    vel = np.asarray(cmd.velocities, dtype=float)
    ang = np.asarray(cmd.angles, dtype=float)

    def refuse(why: str) -> SafetyError:
        events.add(arm_name, "refused", why, logging.ERROR)
        return SafetyError(f"arm '{arm_name}': plan refused: {why}")

    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 1:
        raise refuse(f"positions must be (H, 3), got {pos.shape}")
    if vel.shape != pos.shape or ang.shape != pos.shape:
        raise refuse(f"positions {pos.shape}, velocities {vel.shape} and angles {ang.shape} "
                     "must have the same shape")
    if not (np.isfinite(cmd.dt) and cmd.dt > 0.0):
        raise refuse(f"dt must be a positive finite number, got {cmd.dt}")
    for label, a in (("positions", pos), ("velocities", vel), ("angles", ang)):
        if not np.all(np.isfinite(a)):
            row = int(np.argwhere(~np.isfinite(a))[0, 0])
            raise refuse(f"{label} has a non-finite value at step {row}")

    lower = np.asarray(arm.workspace.lower)
    upper = np.asarray(arm.workspace.upper)
    outside = np.any((pos < lower) | (pos > upper), axis=1)
    if np.any(outside):
        k = int(np.argmax(outside))
        where = f"step {k} at {np.round(pos[k], 3).tolist()} is outside the workspace box " \
                f"{list(arm.workspace.lower)}..{list(arm.workspace.upper)}"
        if safety.on_workspace_violation == "stop":
            events.add(arm_name, "stopped_workspace", where, logging.ERROR)
            raise SafetyError(f"arm '{arm_name}': plan refused: {where}")
        events.add(arm_name, "clamped_workspace", where)
        pos = np.clip(pos, lower, upper)

    tilt = np.abs(ang[:, :2]) > arm.max_tilt
    if np.any(tilt):
        events.add(arm_name, "clamped_tilt", f"roll/pitch beyond max_tilt {arm.max_tilt} rad")
        ang = ang.copy()
        ang[:, :2] = np.clip(ang[:, :2], -arm.max_tilt, arm.max_tilt)

    speed = np.linalg.norm(vel, axis=1)
    if np.any(speed > arm.max_speed):
        events.add(arm_name, "clamped_speed",
                   f"planned speed {speed.max():.3f} m/s above max_speed {arm.max_speed}")
        scale = np.minimum(1.0, arm.max_speed / np.maximum(speed, 1e-12))
        vel = vel * scale[:, None]
    return replace(cmd, positions=pos, velocities=vel, angles=ang)


class MotionLimiter:
    """Servo-rate limiter: position (3,) and angles (3,) follow targets within the limits.

    Speed is capped at ``max_speed``; the change of velocity per tick at ``max_accel *
    period``; the correction towards a target that jumped away is shaped so the arm can brake
    at it (no overshoot). Angles move at most ``max_angular_speed`` per axis.
    """

    def __init__(self, arm_name: str, arm: ArmConfig, events: EventLog):
        self.arm_name = arm_name
        self.max_speed = arm.max_speed
        self.max_accel = arm.max_accel
        self.max_angular_speed = arm.max_angular_speed
        self.lower = np.asarray(arm.workspace.lower, dtype=float)
        self.upper = np.asarray(arm.workspace.upper, dtype=float)
        self.events = events
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        self.angles = np.zeros(3)
        self.limited_ticks = 0
        self._last_target: np.ndarray | None = None
        self._last_target_time = 0.0

    def reset(self, position: np.ndarray, angles: np.ndarray) -> None:
        """Start from rest at a measured pose (after a stop, or at start-up)."""
        # no clamping here: a pose outside the box is left at limited speed, never jumped from
        self.position = np.asarray(position, dtype=float).copy()
        self.velocity = np.zeros(3)
        self.angles = np.asarray(angles, dtype=float).copy()
        self._last_target = None

    def _braking_speed(self, distance, period: float):
        """Highest speed from which braking by ``max_accel * period`` per tick stops within
        ``distance`` (the discrete-time form of sqrt(2 a d), which would overshoot a little)."""
        a_t = self.max_accel * period
        return a_t * (np.sqrt(0.25 + 2.0 * np.asarray(distance) / (a_t * period)) - 0.5)

    def step(self, target: np.ndarray, target_angles: np.ndarray, period: float,
             at: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Advance one tick of ``period`` s towards the target; returns (position, angles).

        The wanted velocity is the target's own velocity (feed-forward, from consecutive
        targets) plus a correction towards it that is capped so ``max_accel`` can still brake
        at the target; the sum is then limited in speed and acceleration. ``at`` (s, any
        clock): when the target is due; the feed-forward divides by the time between two
        targets' ``at``, which is not ``period`` when ticks come late and unevenly (None:
        every target ``period`` after the last).
        """
        target = np.clip(np.asarray(target, dtype=float), self.lower, self.upper)
        at = self._last_target_time + period if at is None else float(at)
        feed = np.zeros(3)
        if self._last_target is not None and at - self._last_target_time > 1e-6:
            # a late tick steps over more of the plan, and the tick after it over less:
            # per tick period that was 1.7x, then a negative feed, and the arm fell cm behind
            feed = (target - self._last_target) / (at - self._last_target_time)
        self._last_target, self._last_target_time = target, at
        error = target - self.position
        dist = float(np.linalg.norm(error))
        correction = np.zeros(3)
        if dist > 1e-12:
            correction = error / dist * min(dist / (4.0 * period),
                                            self._braking_speed(dist, period))
        wanted = feed + correction
        limited = False
        speed = float(np.linalg.norm(wanted))
        if speed > self.max_speed:
            wanted *= self.max_speed / speed
            limited = True
        # never head for a wall of the box faster than max_accel can stop before it
        brake_up = self._braking_speed(np.maximum(self.upper - self.position, 0.0), period)
        brake_low = self._braking_speed(np.maximum(self.position - self.lower, 0.0), period)
        walled = np.clip(wanted, -brake_low, brake_up)
        if np.any(walled != wanted):
            wanted = walled
            limited = True
        dv = wanted - self.velocity
        dv_max = self.max_accel * period
        dv_norm = float(np.linalg.norm(dv))
        if dv_norm > dv_max:
            dv *= dv_max / dv_norm
            limited = True
        self.velocity = self.velocity + dv
        moved = self.position + self.velocity * period
        # last resort, for a pose that started inside: never step out of the box
        inside = (self.position >= self.lower) & (self.position <= self.upper)
        self.position = np.where(inside, np.clip(moved, self.lower, self.upper), moved)
        da = np.asarray(target_angles, dtype=float) - self.angles
        da = (da + np.pi) % (2.0 * np.pi) - np.pi  # the short way round
        da_max = self.max_angular_speed * period
        if np.any(np.abs(da) > da_max):
            da = np.clip(da, -da_max, da_max)
            limited = True
        self.angles = self.angles + da
        if limited:
            self.limited_ticks += 1
        return self.position.copy(), self.angles.copy()


class Watchdog:
    """Decides whether motion may continue; ``reason`` is None when all inputs are fresh."""

    def __init__(self, safety: SafetyConfig, keypoint_max_age: float):
        self.plan_deadline = safety.plan_deadline
        self.keypoint_max_age = keypoint_max_age

    def reason(self, now: float, plan_time: float | None,
               keypoint_ages: dict[str, float]) -> str | None:
        """``now``/``plan_time`` on one monotonic clock (s); ages in s (inf: never seen)."""
        if plan_time is None:
            return "no plan yet"
        if now - plan_time > self.plan_deadline:
            return f"stale plan: none for {now - plan_time:.3f} s (deadline {self.plan_deadline} s)"
        stale = sorted(k for k, age in keypoint_ages.items() if age > self.keypoint_max_age)
        if stale:
            shown = ", ".join(stale[:4]) + (" ..." if len(stale) > 4 else "")
            return f"stale keypoints: {shown} older than {self.keypoint_max_age} s"
        return None


class ClearanceError(SafetyError):
    """Plans refused because two arms' bodies would come closer than ``min_clearance``
    (or a planned pose has no joint solution, so its clearance cannot be known)."""

    def __init__(self, message: str, arms: tuple[str, str], clearance: Clearance):
        super().__init__(message)
        self.arms = arms
        self.clearance = clearance


@dataclass(frozen=True)
class ClearanceCheck:
    """The outcome of one :meth:`ClearanceGuard.check`.

    ``clearance``: the closest pair over the sampled times, ``at`` (s after the plans'
    origin) when; ``now``: the closest pair of the measured postures; ``violation``: the
    closest capsule pair that the plans bring below ``min_clearance`` *and* closer than it is
    now (None if there is none), ``violation_at`` when; ``unreachable``: (arm, time) of poses
    without a joint solution.
    """

    clearance: Clearance
    at: float
    now: Clearance
    violation: Clearance | None = None
    violation_at: float = 0.0
    unreachable: tuple[tuple[str, float], ...] = ()


#: a lab TCP offset this far (m, rad) off the flange's z axis is not one the controller's
#: body model can take (its TCP lies on that axis)
_OFF_AXIS = 1e-3


def lab_agent(info: AgentInfo, cfg: ArmConfig) -> AgentInfo:
    """Agent ``info`` as arm ``cfg`` of the lab file really is: its calibrated base, its
    ``tcp_offset`` (m along the flange z) and its ``tool_radius`` (the capsule from the
    flange to the TCP standing for the real gripper, :class:`ClearanceGuard`). The body
    :func:`gocmpc.geometry.bodies.make_body` makes of it is the one the guard checks.

    A TCP off the flange's z axis (x, y or a rotation) is taken as its depth along that axis
    (the body model's TCP lies on it); :func:`off_axis` says whether that is the case."""
    off = np.asarray(cfg.tcp_offset, dtype=float)
    return replace(info, base=tuple(float(v) for v in cfg.base), tcp_offset=float(off[2]),
                   tool_radius=float(cfg.tool_radius))


def off_axis(cfg: ArmConfig) -> bool:
    """Whether the lab's TCP is off the flange's z axis (:func:`lab_agent`)."""
    off = np.asarray(cfg.tcp_offset, dtype=float)
    return bool(np.any(np.abs(off[[0, 1, 3, 4, 5]]) > _OFF_AXIS))


class ClearanceGuard:
    """Arm-to-arm clearance of commanded plans, from the measured joints and the lab file.

    Each arm is the :class:`~gocmpc.geometry.bodies.UR5eBody` of :func:`lab_agent` (its
    lab-file base, TCP offset and ``tool`` capsule from the flange to the TCP, radius
    ``tool_radius``, for the real gripper): the body the controller plans with through this
    backend (:meth:`UR5eBackend.describe_agents`). A TCP off the flange's axis
    (:func:`off_axis`) has its tool capsule end at the TCP itself here.
    Plans are sampled at ``substeps`` points per plan step (linear in position and angles, as
    the servo thread interpolates them) from now (the measured joints) to the longest plan's
    end; an arm without a plan this cycle holds its measured posture. Joints along a plan come
    from closed-form IK, each sample nearest the previous one, starting at ``getActualQ``.
    """

    def __init__(self, arms: dict[str, ArmConfig], min_clearance: float, substeps: int = 2):
        self.min_clearance = float(min_clearance)
        self.substeps = int(substeps)
        self.bodies: dict[str, UR5eBody] = {}
        self.frames: dict[str, BaseFrame] = {}
        self._tcp_to_flange: dict[str, np.ndarray] = {}
        self._tool_local: dict[str, np.ndarray] = {}  # only TCPs off the flange's axis
        for name, cfg in arms.items():
            info = lab_agent(AgentInfo(name, "ur5e", tuple(cfg.base), "pose", (0.0, 0.0, 0.0),
                                       cfg.max_speed, cfg.max_accel, 1.0), cfg)
            self.bodies[name] = UR5eBody(info)
            self.frames[name] = BaseFrame.from_pose(cfg.base, cfg.neutral)
            off = np.asarray(cfg.tcp_offset, dtype=float)
            flange_to_tcp = pose_matrix(off[:3], rotvec_to_matrix(off[3:]))
            self._tcp_to_flange[name] = np.linalg.inv(flange_to_tcp)
            if off_axis(cfg):
                self._tool_local[name] = off[:3]

    def capsules(self, name: str, q: np.ndarray) -> Capsules:
        """Arm ``name``'s capsules (N, K, 3) at joints q (N, 6), the tool capsule last."""
        body = self.bodies[name]
        caps = body.at_joints(q)
        local = self._tool_local.get(name)
        if local is not None:  # the TCP off the flange's axis: the tool capsule ends at it
            flange = body.kinematics.joint_frames(np.nan_to_num(q))[:, 6]
            tip = np.einsum("nij,j->ni", flange[:, :3, :3], local) + flange[:, :3, 3]
            tip[~np.isfinite(q).all(axis=1)] = np.nan
            caps.b[:, caps.index(TOOL)] = tip
        return caps

    def joints_along(self, name: str, positions: np.ndarray, angles: np.ndarray,
                     seed: np.ndarray) -> np.ndarray:
        """Joints (N, 6) for world TCP ``positions``/``angles`` (N, 3) (lab-file conventions:
        angles relative to the arm's ``neutral``, the lab ``tcp_offset``); NaN rows unreachable."""
        frame = self.frames[name]
        rot_world = rotation_matrices(angles) @ frame.neutral
        rot_base = frame.rotation.T @ rot_world
        pos_base = (positions - frame.translation) @ frame.rotation
        tcp_base = pose_matrices(pos_base, rot_base)
        return self.bodies[name].joints_for_flange(tcp_base @ self._tcp_to_flange[name], seed)

    def check(self, plans: dict[str, AgentCommand], joints: dict[str, np.ndarray],
              poses: dict[str, tuple[np.ndarray, np.ndarray]]) -> ClearanceCheck:
        """Clearance of all arms along ``plans`` (arm -> checked plan; missing: holding).

        ``joints`` (6,) and ``poses`` (world position (3,), angles (3,)) are every arm's
        measured state now, the start of each plan (its point k is due at ``dt * (k + 1)``).
        """
        names = [n for n in self.bodies if n in joints]
        steps = [c.dt / self.substeps for c in plans.values()]
        step = min(steps) if steps else 1.0
        end = max((c.dt * c.positions.shape[0] for c in plans.values()), default=0.0)
        times = np.arange(0.0, end + 0.5 * step, step)  # (T,), times[0] = now
        bodies: dict[str, Capsules] = {}
        unreachable: list[tuple[str, float]] = []
        for name in names:
            q_now = np.asarray(joints[name], dtype=float)
            cmd = plans.get(name)
            if cmd is None:
                q = np.tile(q_now, (len(times), 1))
            else:
                pos0, ang0 = poses[name]
                knot_t = cmd.dt * np.arange(0, cmd.positions.shape[0] + 1)
                kp = np.vstack([pos0, cmd.positions])
                ka = np.vstack([ang0, cmd.angles])
                later = times[1:]
                pos = np.stack([np.interp(later, knot_t, kp[:, i]) for i in range(3)], axis=1)
                ang = np.stack([np.interp(later, knot_t, ka[:, i]) for i in range(3)], axis=1)
                q = np.vstack([q_now, self.joints_along(name, pos, ang, q_now)])
                for k in np.flatnonzero(~np.isfinite(q).all(axis=1)):
                    unreachable.append((name, float(times[k])))
            bodies[name] = self.capsules(name, q)
        clearance = pairwise_clearance(bodies)
        at = float(times[clearance.index[0]]) if clearance.index else 0.0
        now = pairwise_clearance({n: _rows(c, slice(0, 1)) for n, c in bodies.items()})
        violation, violation_at = self._violation(bodies, times)
        return ClearanceCheck(clearance, at, now, violation, violation_at, tuple(unreachable))

    def _violation(self, bodies: dict[str, Capsules],
                   times: np.ndarray) -> tuple[Clearance | None, float]:
        """The closest capsule pair ahead (t > 0) that is below ``min_clearance`` and closer
        than the same pair is now. A pair already that close may keep its distance or open
        it: that is how two arms that start (or were left) too close are moved apart again."""
        worst: Clearance | None = None
        worst_at = 0.0
        names = list(bodies)
        for i, n1 in enumerate(names):
            for n2 in names[i + 1:]:
                d = pair_distances(bodies[n1], bodies[n2])  # (T, K1, K2)
                ahead, now = d[1:], d[:1]
                bad = np.isnan(ahead) | ((ahead < self.min_clearance)
                                         & (ahead < now - _CLEARANCE_SLACK))
                if not bad.any():
                    continue
                value = np.where(bad, np.nan_to_num(ahead, nan=-np.inf), np.inf)
                t, k1, k2 = np.unravel_index(int(np.argmin(value)), value.shape)
                if worst is None or value[t, k1, k2] < worst.distance:
                    worst = Clearance(float(ahead[t, k1, k2]), (n1, bodies[n1].names[k1]),
                                      (n2, bodies[n2].names[k2]), (int(t) + 1,))
                    worst_at = float(times[t + 1])
        return worst, worst_at

    def refusal(self, result: ClearanceCheck) -> ClearanceError | None:
        """The error refusing these plans, or None when they keep ``min_clearance``."""
        if result.unreachable:
            arm, t = result.unreachable[0]
            other = next((n for n in self.bodies if n != arm), arm)
            return ClearanceError(
                f"arm '{arm}': plan refused: the pose at +{t:.2f} s has no joint solution, "
                f"so its clearance to the other arms cannot be checked", (arm, other),
                result.clearance)
        v = result.violation
        if v is None:
            return None
        a, b = v.first[0], v.second[0]
        already = f", {result.now.distance:.3f} m now" \
            if result.now.distance < self.min_clearance else ""
        return ClearanceError(
            f"arms '{a}' and '{b}': plan refused: {a}/{v.first[1]} and {b}/{v.second[1]} "
            f"would be {v.distance:.3f} m apart at +{result.violation_at:.2f} s "
            f"(min_clearance {self.min_clearance} m{already})", (a, b), v)


#: how much closer than now (m) a plan may bring arms that are already below min_clearance
_CLEARANCE_SLACK = 1e-4


def _rows(caps: Capsules, rows: slice) -> Capsules:
    """The configurations ``rows`` of capsules (T, K, 3)."""
    return Capsules(caps.a[rows], caps.b[rows], caps.radius, caps.names)
