"""Simulated agents: a UR5e arm driven through closed-form IK, and a floating point gripper.

Both turn an :class:`~gocmpc.mpc.interface.AgentCommand` into a *plan*: knots at times
``dt * (0..H)`` after the command (knot 0 is where the agent is now) that are linearly
interpolated while the simulation steps. The UR5e plans in joint space (IK at every knot,
each solution the one closest to the previous knot) and tracks it with velocity motors that
reach the plan's joint target at the end of every simulation step (dead-beat, within UR's joint
speed and torque limits), as a stiff industrial position servo does. PyBullet's
POSITION_CONTROL was used first: its joints lagged the plan unequally, which left the tool
rotation 7 % *ahead* of a commanded roll ramp; the controller, which starts every cycle from
the measured angular rate, then sped the roll up cycle after cycle (a pour overshot by a
radian). The point gripper is a free
body pulled along its Cartesian plan by a fixed constraint to the world.

A knot the arm cannot reach (no IK solution within the joint limits, or one that would need a
jump of more than ``MAX_KNOT_JUMP`` in some joint, i.e. a configuration flip) ends the plan:
the arm holds the last reachable knot and the command is reported as unreachable.

Two things are enforced on every command before planning, as a real arm's driver would:

* angles the agent's ``dof`` does not control are held at neutral (gripper down, yaw 0). The
  controller sends back the measured angles for those axes, so without this every tracking
  error would be re-commanded and the tool orientation would drift without bound;
* the tool never goes below ``floor``, the lowest TCP height at which nothing the agent
  carries (its finger tips, a held object) is pushed into the table top (z = 0). The backend
  sets ``floor`` on grasp and release; a command that needed it is counted in
  ``floor_clamps``.
"""

from __future__ import annotations

import logging
import math
from importlib import resources

import numpy as np

from gocmpc.backends.pybullet.kinematics import (
    JOINT_SPEED,
    NEUTRAL,
    TCP_OFFSET,
    UR5eKinematics,
    matrix_to_rpy,
    relative_angles,
    tool_rotation,
)
from gocmpc.errors import BackendError
from gocmpc.geometry.bodies import tool_floor
from gocmpc.ir.scene import AgentInfo
from gocmpc.mpc.interface import AgentCommand, AgentState
from gocmpc.rotation import AXES, nearest_rpy

log = logging.getLogger(__name__)

#: largest joint change between two successive plan knots accepted as continuous motion, rad
MAX_KNOT_JUMP = 1.0
#: finger joint positions (m): each inner finger face sits this far from the tool axis. Open,
#: the fingers clear the widest cup we grasp (radius 0.045 m) by 1.7 cm, a 124 mm stroke like
#: a Robotiq 2F-140's; the palm is 2 cm thick, so with the TCP at a 10 cm cup's centre it stays
#: 2 cm above the rim. (With 45 mm and a 4 cm palm the open fingers and the palm landed on the
#: rim of a cup grasped at its centre, which is why cups once did not collide with agents.)
FINGER_OPEN = 0.062
FINGER_CLOSED = 0.0
FINGER_FORCE = 20.0  # N; small, so closed fingers rest on a held object without crushing it
FINGER_SPEED = 0.2  # m/s
#: UR5e joint torque limits, N m
JOINT_EFFORT = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
#: force of the constraint that carries a point gripper, N
POINT_FORCE = 500.0


def data_path(name: str) -> str:
    """Filesystem path of a file shipped in ``gocmpc/data/ur5e``."""
    return str(resources.files("gocmpc") / "data" / "ur5e" / name)


def _matrix_to_quat(pb, r: np.ndarray) -> tuple[float, ...]:
    return pb.getQuaternionFromEuler(matrix_to_rpy(r).tolist())


class SimAgent:
    """What the backend needs of every simulated agent (see the two subclasses)."""

    def __init__(self, pb, info: AgentInfo):
        self.pb = pb
        self.info = info
        self.enabled = True
        self.gripper_closed = False
        self.body = -1
        self.tcp_link = -1
        self.fingers: tuple[int, ...] = ()
        self.floor = tool_floor()
        self.floor_clamps = 0
        free = [i for i, axis in enumerate(AXES) if axis not in info.angles]
        self._fixed_axes = np.array(free, dtype=int)

    def _sanitise(self, command: AgentCommand) -> tuple[np.ndarray, np.ndarray]:
        """Checked (H, 3) positions and angles with the uncontrolled angles held at neutral
        and the TCP kept at or above ``floor`` (see the module docstring)."""
        pos, ang = _check_command(self.info.name, command)
        ang = ang.copy()
        ang[:, self._fixed_axes] = 0.0
        if np.any(pos[:, 2] < self.floor):
            pos = pos.copy()
            pos[:, 2] = np.maximum(pos[:, 2], self.floor)
            self.floor_clamps += 1
        return pos, ang

    def _find_joints(self) -> None:
        names = {self.pb.getJointInfo(self.body, j)[1].decode(): j
                 for j in range(self.pb.getNumJoints(self.body))}
        self.tcp_link = names["tcp_joint"]
        self.fingers = (names["finger_left"], names["finger_right"])
        self.joint_names = names

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation (3, 3) of the tool centre point."""
        ls = self.pb.getLinkState(self.body, self.tcp_link, computeForwardKinematics=True)
        return np.array(ls[4]), np.array(self.pb.getMatrixFromQuaternion(ls[5])).reshape(3, 3)

    def state(self) -> AgentState:
        ls = self.pb.getLinkState(self.body, self.tcp_link, computeLinkVelocity=1,
                                  computeForwardKinematics=True)
        rot = np.array(self.pb.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
        return AgentState(position=np.array(ls[4]), velocity=np.array(ls[6]),
                          angles=relative_angles(rot), gripper_closed=self.gripper_closed,
                          enabled=self.enabled)

    def set_gripper(self, closed: bool) -> None:
        self.gripper_closed = closed
        target = FINGER_CLOSED if closed else FINGER_OPEN
        for j in self.fingers:
            self.pb.setJointMotorControl2(self.body, j, self.pb.POSITION_CONTROL,
                                          targetPosition=target, force=FINGER_FORCE,
                                          maxVelocity=FINGER_SPEED)

    def open_fingers_now(self) -> None:
        """Open the fingers instantly (a disturbance took the object out of the hand)."""
        for j in self.fingers:
            self.pb.resetJointState(self.body, j, FINGER_OPEN)
        self.set_gripper(False)

    # subclasses
    def plan(self, command: AgentCommand, now: float, origin: float | None = None) -> bool:
        """Adopt a command received at sim time ``now`` whose targets count from ``origin``
        (the observation it answers; None: ``now``); False if part of it is unreachable."""
        raise NotImplementedError

    def hold(self, now: float) -> None:
        """Stay where the agent is now."""
        raise NotImplementedError

    def apply(self, now: float) -> None:
        """Set motor / constraint targets for sim time ``now`` (before a simulation step)."""
        raise NotImplementedError


def _check_command(name: str, c: AgentCommand) -> tuple[np.ndarray, np.ndarray]:
    pos = np.asarray(c.positions, dtype=float)
    ang = np.asarray(c.angles, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 1:
        raise BackendError(f"agent {name!r}: positions must be (H, 3), got {pos.shape}")
    if ang.shape != pos.shape:
        raise BackendError(f"agent {name!r}: angles must be (H, 3) like positions, "
                           f"got {ang.shape}")
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(ang))):
        raise BackendError(f"agent {name!r}: command contains non-finite values")
    if not (math.isfinite(c.dt) and c.dt > 0):
        raise BackendError(f"agent {name!r}: command dt must be positive, got {c.dt}")
    return pos, ang


def _hermite_start(times: np.ndarray, knots: np.ndarray, tau: float,
                   v0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    h = times[1] - times[0]
    v1 = (knots[2] - knots[1]) / (times[2] - times[1]) if len(times) > 2 else \
        np.zeros(knots.shape[1])
    s = (tau - times[0]) / h
    p0, p1, m0, m1 = knots[0], knots[1], v0 * h, v1 * h
    s2, s3 = s * s, s * s * s
    value = ((2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1
             + (s3 - s2) * m1)
    slope = ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * p1
             + (3 * s2 - 2 * s) * m1) / h
    return value, slope


def _timed(now: float, origin: float | None, dt: float,
           knots: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Plan clock start, knot times (K',) and knots (K', n) for ``knots`` (K, n) whose first is
    where the agent is at ``now`` and whose k-th is due ``dt * k`` after ``origin``. A command
    received late (``now > origin``) starts from here at ``now`` and keeps only the targets not
    yet due (the last one if all are), as a servo given a late plan would."""
    times = dt * np.arange(len(knots))
    if origin is None or origin >= now:
        return now, times, knots
    late = now - origin
    keep = np.concatenate([[True], times[1:] > late + 1e-9])
    if keep.sum() == 1:
        keep[-1] = True
    times = np.concatenate([[late], times[keep][1:]])
    if len(times) > 1 and times[1] <= times[0]:  # only the last target, already due
        times[1] = times[0] + 1e-6
    return origin, times, knots[keep]


def _interpolate(times: np.ndarray, knots: np.ndarray, tau: float,
                 start_velocity: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Piecewise-linear value (n,) and slope (n,) of ``knots`` (K, n) at ``tau``.

    With ``start_velocity`` (n,) (a plan received late, see :func:`_timed`) the first segment
    is a cubic Hermite from that velocity into the slope of the next segment: joined to
    the motion under way, the servo does not jerk to catch the first target up."""
    if start_velocity is not None and len(times) > 1 and times[0] <= tau < times[1]:
        return _hermite_start(times, knots, tau, start_velocity)
    if tau >= times[-1]:
        return knots[-1], np.zeros(knots.shape[1])
    k = int(np.searchsorted(times, tau, side="right")) - 1
    k = max(k, 0)
    span = times[k + 1] - times[k]
    w = (tau - times[k]) / span
    return knots[k] + w * (knots[k + 1] - knots[k]), (knots[k + 1] - knots[k]) / span


class UR5eAgent(SimAgent):
    """A UR5e with the parallel gripper, base at ``info.base``, TCP starting at ``info.start``."""

    def __init__(self, pb, info: AgentInfo, time_step: float = 1 / 240):
        super().__init__(pb, info)
        self.time_step = time_step
        self.kin = UR5eKinematics(info.base)
        base = np.zeros(6)
        base[: len(info.base)] = info.base
        self.body = pb.loadURDF(data_path("ur5e.urdf"), base[:3].tolist(),
                                pb.getQuaternionFromEuler(base[3:].tolist()),
                                useFixedBase=True)
        self._find_joints()
        self.arm = tuple(self.joint_names[n] for n in (
            "shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"))
        start = np.asarray(info.start, dtype=float)
        q0 = self.kin.inverse(start, NEUTRAL, self.kin.home_seed(start))
        if q0 is None:
            raise BackendError(f"agent {info.name!r}: start {start.tolist()} is out of the "
                               f"UR5e's reach from its base {list(info.base)}")
        for j, v in zip(self.arm, q0, strict=True):
            pb.resetJointState(self.body, j, float(v))
        self.open_fingers_now()
        self._times = np.array([0.0])
        self._knots = q0[None, :]
        self._t0 = 0.0
        self._v0: np.ndarray | None = None

    def joints(self) -> np.ndarray:
        """Measured joint positions (6,), rad."""
        return np.array([s[0] for s in self.pb.getJointStates(self.body, self.arm)])

    def joint_velocities(self) -> np.ndarray:
        """Measured joint velocities (6,), rad/s."""
        return np.array([s[1] for s in self.pb.getJointStates(self.body, self.arm)])

    def plan(self, command: AgentCommand, now: float, origin: float | None = None) -> bool:
        pos, ang = self._sanitise(command)
        q = self.joints()
        knots = [q]
        reachable = True
        for p, a in zip(pos, ang, strict=True):
            sol = self.kin.inverse(p, tool_rotation(a), knots[-1])
            if sol is None or np.max(np.abs(sol - knots[-1])) > MAX_KNOT_JUMP:
                reachable = False
                break
            knots.append(sol)
        self._t0, self._times, self._knots = _timed(now, origin, command.dt, np.array(knots))
        self._v0 = self.joint_velocities() if self._t0 < now else None
        return reachable

    def hold(self, now: float) -> None:
        self._t0 = now
        self._v0 = None
        self._times = np.array([0.0])
        self._knots = self.joints()[None, :]

    def apply(self, now: float) -> None:
        q, _ = _interpolate(self._times, self._knots, now - self._t0, self._v0)
        # the velocity that lands on the target at the end of this step (``now``)
        velocity = np.clip((q - self.joints()) / self.time_step, -JOINT_SPEED, JOINT_SPEED)
        for i, j in enumerate(self.arm):
            self.pb.setJointMotorControl2(self.body, j, self.pb.VELOCITY_CONTROL,
                                          targetVelocity=float(velocity[i]),
                                          force=JOINT_EFFORT[i])


class PointAgent(SimAgent):
    """A free-floating parallel gripper whose TCP follows the plan through a constraint."""

    def __init__(self, pb, info: AgentInfo):
        super().__init__(pb, info)
        start = np.asarray(info.start, dtype=float)
        flange = start - NEUTRAL[:, 2] * TCP_OFFSET  # the flange sits above the TCP
        self.body = pb.loadURDF(data_path("point_gripper.urdf"), flange.tolist(),
                                _matrix_to_quat(pb, NEUTRAL))
        self._find_joints()
        # the base's frame for constraints is its centre of mass, not its URDF link frame
        com = np.array(pb.getDynamicsInfo(self.body, -1)[3])
        pivot = np.array([0.0, 0.0, TCP_OFFSET]) - com
        self.constraint = pb.createConstraint(
            self.body, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0], pivot.tolist(), start.tolist(),
            childFrameOrientation=_matrix_to_quat(pb, NEUTRAL))
        pb.changeConstraint(self.constraint, maxForce=POINT_FORCE)
        self.open_fingers_now()
        self._t0 = 0.0
        self._v0: np.ndarray | None = None
        self._times = np.array([0.0])
        self._knots = np.concatenate([start, np.zeros(3)])[None, :]

    def plan(self, command: AgentCommand, now: float, origin: float | None = None) -> bool:
        pos, ang = self._sanitise(command)
        p, r = self.tcp_pose()
        # the current angles in the rpy triple nearest the command, and the commanded ones
        # unwrapped next to them, so that interpolation is short
        first = np.concatenate([p, nearest_rpy(r @ NEUTRAL.T, ang[0])])
        ang = first[3:] + np.unwrap(np.vstack([np.zeros(3), ang - first[3:]]), axis=0)[1:]
        self._t0, self._times, self._knots = _timed(now, origin, command.dt,
                                                    np.vstack([first, np.hstack([pos, ang])]))
        if self._t0 < now:  # late: join the motion under way (angles from rest: not measured)
            linear = np.asarray(self.pb.getBaseVelocity(self.body)[0], dtype=float)
            self._v0 = np.concatenate([linear, np.zeros(3)])
        else:
            self._v0 = None
        return True

    def hold(self, now: float) -> None:
        p, r = self.tcp_pose()
        self._t0 = now
        self._v0 = None
        self._times = np.array([0.0])
        self._knots = np.concatenate([p, relative_angles(r)])[None, :]

    def apply(self, now: float) -> None:
        x, _ = _interpolate(self._times, self._knots, now - self._t0, self._v0)
        self.pb.changeConstraint(self.constraint, jointChildPivot=x[:3].tolist(),
                                 jointChildFrameOrientation=_matrix_to_quat(
                                     self.pb, tool_rotation(x[3:])),
                                 maxForce=POINT_FORCE)


def make_agent(pb, info: AgentInfo, time_step: float = 1 / 240) -> SimAgent:
    """The simulated agent for ``info.kind`` (``ur5e`` or ``point``); ``time_step`` is the
    simulation step (s) the arm's servo works at."""
    if info.kind == "ur5e":
        return UR5eAgent(pb, info, time_step)
    if info.kind == "point":
        return PointAgent(pb, info)
    raise BackendError(f"agent {info.name!r}: kind {info.kind!r} is not simulated "
                       f"(expected 'ur5e' or 'point')")
