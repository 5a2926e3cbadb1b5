"""``gocmpc check-robots``: read each arm's state without moving anything.

Only the receive interface is opened (constructing ur_rtde's control interface uploads a
script and takes the arm over, which a check must not do). Each row says whether the arm
answers, its robot and safety modes, where its TCP is in the base and world frames, and
whether that is inside the arm's workspace box - the things to look at before a run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gocmpc.backends.ur5e.backend import SAFETY_MODES, RTDEFactory, default_factory
from gocmpc.backends.ur5e.frames import BaseFrame
from gocmpc.backends.ur5e.robots import RobotsConfig

ROBOT_MODES = {-1: "no controller", 0: "disconnected", 1: "confirm safety", 2: "booting",
               3: "power off", 4: "power on", 5: "idle", 6: "backdrive", 7: "running",
               8: "updating firmware"}


@dataclass(frozen=True)
class ArmStatus:
    """One arm's state. Poses: ``tcp_base`` (6,) UR style; ``tcp_world`` (3,) m and
    ``angles`` (3,) rpy relative to the neutral tool-down orientation; ``q`` (6,) rad."""

    name: str
    ip: str
    connected: bool
    error: str | None = None
    robot_mode: str | None = None
    safety_mode: str | None = None
    protective_stopped: bool | None = None
    emergency_stopped: bool | None = None
    tcp_base: tuple[float, ...] | None = None
    tcp_world: tuple[float, ...] | None = None
    angles: tuple[float, ...] | None = None
    q: tuple[float, ...] | None = None
    inside_workspace: bool | None = None

    @property
    def ready(self) -> bool:
        """True when a run could start: connected, normal/reduced, TCP inside its box."""
        return (self.connected and self.error is None and not self.protective_stopped
                and not self.emergency_stopped and self.safety_mode in ("normal", "reduced")
                and bool(self.inside_workspace))


def check_robots(config: RobotsConfig, factory: RTDEFactory | None = None) -> list[ArmStatus]:
    """One :class:`ArmStatus` per arm of the lab file, in file order; never raises for an arm
    that does not answer (its row has ``connected=False`` and the ``error``)."""
    factory = factory if factory is not None else default_factory(config)
    rows = []
    for name, arm in config.agents.items():
        try:
            rcv = factory.receive(arm.ip)
        except RuntimeError as e:
            rows.append(ArmStatus(name, arm.ip, False, f"cannot connect: {e}"))
            continue
        try:
            frame = BaseFrame.from_pose(arm.base, arm.neutral)
            pose = [float(x) for x in rcv.getActualTCPPose()]
            world, angles = frame.base_pose_to_world(pose)
            lower, upper = np.asarray(arm.workspace.lower), np.asarray(arm.workspace.upper)
            mode = int(rcv.getRobotMode())
            safety = int(rcv.getSafetyMode())
            rows.append(ArmStatus(
                name, arm.ip, bool(rcv.isConnected()), None,
                ROBOT_MODES.get(mode, str(mode)), SAFETY_MODES.get(safety, str(safety)),
                bool(rcv.isProtectiveStopped()), bool(rcv.isEmergencyStopped()),
                tuple(pose), tuple(float(x) for x in world), tuple(float(x) for x in angles),
                tuple(float(x) for x in rcv.getActualQ()),
                bool(np.all(world >= lower) and np.all(world <= upper))))
        except RuntimeError as e:
            rows.append(ArmStatus(name, arm.ip, False, f"read failed: {e}"))
        finally:
            try:
                rcv.disconnect()
            except RuntimeError:
                pass
    return rows
