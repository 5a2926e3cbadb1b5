"""A simulated lab around the fake arms: objects that follow their grippers, and a tracker.

The fakes of :mod:`~gocmpc.backends.ur5e.fake` move a TCP but hold no objects. A
:class:`FakeScene` puts a task's objects (a :class:`~gocmpc.ir.scene.Scene`) next to them: a
thread polls every arm's fake state (TCP pose, digital outputs or Robotiq position), and when
a gripper closes, every object with a keypoint within ``grasp_radius`` of the TCP is attached
and then moves rigidly with the tool, rotation included, until the gripper opens again: the
keypoint-grasp model the kinematic world uses too (:class:`gocmpc.backends.grasps.KeypointGrasps`;
released objects stay where they are). A gripper that closes on an object another gripper
holds (a hand-over whose giver opens only once the taker holds, as the backend does) takes it
over when that gripper opens.
At ``rate`` Hz it publishes every keypoint over the real UDP message stream, as a user's
tracker would, so a test exercises the whole path from socket to servoL.

Frames: keypoints are kept in the world frame and published in ``world`` or in one of the
lab file's ``keypoints.frames`` (then converted with that frame's inverse). Units: m, s, rad.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from gocmpc.backends.grasps import KeypointGrasps
from gocmpc.backends.ur5e.fake import FakeArm, FakeLab
from gocmpc.backends.ur5e.frames import BaseFrame
from gocmpc.backends.ur5e.robots import ArmConfig, DigitalOutputGripper, RobotsConfig
from gocmpc.backends.ur5e.stream import KeypointPublisher
from gocmpc.errors import BackendError
from gocmpc.ir.scene import Scene, rotation_matrix

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class _Tool:
    """One agent's fake arm and how to read its gripper."""

    agent: str
    arm: FakeArm
    config: ArmConfig
    frame: BaseFrame


def gripper_closed(arm: FakeArm, config: ArmConfig) -> bool:
    """Whether the fake arm's gripper is closed, read from what the driver set on it.

    Digital outputs: every ``close_pins`` output at its active level. Robotiq: a commanded
    position past half way. No gripper: never closed.
    """
    g = config.gripper
    if g is None:
        return False
    if isinstance(g, DigitalOutputGripper):
        active = g.active == "high"
        return all(arm.digital_out.get((g.bank, p)) == active for p in g.close_pins)
    return arm.gripper_position is not None and arm.gripper_position > 127


class FakeScene:
    """The objects of ``scene`` beside the arms of ``lab`` (configured by ``config``).

    ``port``/``host`` is where keypoints are sent (the backend's receiver); ``rate`` the
    publishing rate (Hz); ``poll`` the rate (Hz) at which grippers and attached objects are
    updated; ``frame`` the frame messages are sent in (``world`` or a name from
    ``config.keypoints.frames``). Use as a context manager, or :meth:`start`/:meth:`stop`.
    """

    def __init__(self, lab: FakeLab, config: RobotsConfig, scene: Scene, port: int,
                 host: str = "127.0.0.1", rate: float = 30.0, poll: float = 200.0,
                 grasp_radius: float = 0.03, frame: str = "world"):
        if frame != "world" and frame not in config.keypoints.frames:
            raise BackendError(f"fake scene: unknown frame '{frame}' (not in the lab file)")
        self.config = config
        self.rate = rate
        self.poll = poll
        self.grasp_radius = grasp_radius
        self.frame = frame
        self.tools: dict[str, _Tool] = {}
        for agent in scene.agents:
            cfg = config.agents.get(agent.name)
            if cfg is None:
                raise BackendError(f"fake scene: agent '{agent.name}' is not in {config.source}")
            self.tools[agent.name] = _Tool(agent.name, lab.arm(cfg.ip), cfg,
                                           BaseFrame.from_pose(cfg.base, cfg.neutral))
        self.model = KeypointGrasps(scene, grasp_radius)
        self.grasps: list[tuple[str, str]] = []  # (agent, object) in the order they happened
        self.published = 0
        self.paused = threading.Event()  # set: stop publishing (a tracker that lost sight)
        self._closed = {name: False for name in self.tools}
        # agent -> objects another gripper held when this one closed on them
        self._sharing: dict[str, set[str]] = {name: set() for name in self.tools}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._publisher = KeypointPublisher(host, port)
        if frame == "world":
            self._to_frame = (np.eye(3), np.zeros(3))
        else:
            pose = np.asarray(config.keypoints.frames[frame], dtype=float)
            self._to_frame = (rotation_matrix(pose[3:]).T, pose[:3].copy())

    # --- life cycle ------------------------------------------------------------------------
    def start(self) -> FakeScene:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="gocmpc-fake-scene",
                                            daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        self._publisher.close()

    def __enter__(self) -> FakeScene:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # --- state -----------------------------------------------------------------------------
    @property
    def keypoints(self) -> dict[str, np.ndarray]:
        """World positions (3,) of every keypoint, live (see :meth:`snapshot`)."""
        return self.model.keypoints

    @property
    def attached(self) -> dict[str, tuple[str, np.ndarray]]:
        """Held keypoint -> (agent, its offset (3,) in the tool frame)."""
        return self.model.attached

    def snapshot(self) -> dict[str, np.ndarray]:
        """World positions (3,) of every keypoint now."""
        with self._lock:
            return {k: v.copy() for k, v in self.keypoints.items()}

    def update(self) -> None:
        """Read the arms once: grasp or release on gripper changes, move attached objects."""
        with self._lock:
            now = {}
            for name, tool in self.tools.items():
                position, angles = tool.frame.base_pose_to_world(tool.arm.pose())
                now[name] = (position, rotation_matrix(angles),
                             gripper_closed(tool.arm, tool.config))
            # grippers that opened let go before those that closed take hold: a hand-over
            # seen in one poll passes the object on whichever arm is listed first
            for name, (_, _, closed) in now.items():
                if not closed and self._closed[name]:
                    self.model.release(name)
                    self._sharing[name] = set()
            for name, (position, rot, closed) in now.items():
                taken = []
                if closed and not self._closed[name]:
                    taken = self.model.grasp(name, position, rot)
                    self._sharing[name] = self.model.held_in_reach(name, position)
                elif closed and self._sharing[name]:  # has the other gripper let go yet?
                    taken = self.model.grasp(name, position, rot, only=self._sharing[name])
                    self._sharing[name] -= set(taken)
                for obj in taken:
                    self.grasps.append((name, obj))
                    log.info("fake scene: '%s' grasped %s", name, obj)
                self._closed[name] = closed
                self.model.carry(name, position, rot)

    def publish(self) -> None:
        """Send every keypoint once (one datagram, stamped now)."""
        rot, origin = self._to_frame
        points = {k: rot @ (p - origin) for k, p in self.snapshot().items()}
        self._publisher.send(points, frame=self.frame)
        self.published += 1

    def _run(self) -> None:
        next_publish = time.monotonic()
        while not self._stop.wait(1.0 / self.poll):
            try:
                self.update()
                now = time.monotonic()
                if now >= next_publish:
                    next_publish = max(next_publish + 1.0 / self.rate, now)
                    if not self.paused.is_set():
                        self.publish()
            except (RuntimeError, OSError) as e:  # a fake that lost its network, a closed socket
                log.warning("fake scene: %s", e)
