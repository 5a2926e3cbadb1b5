"""Real UR5e arms over ur_rtde: lab file, safety layer, keypoint stream, fakes, backend.

``UR5eBackend(load_robots("robots/lab.yaml"))`` runs a task on the arms the lab file
describes; ``GOCMPC_FAKE_RTDE=1`` (or ``factory=FakeRTDEFactory(...)``) runs it on fakes.
See docs/real-robot.md before connecting to a real arm.
"""

from gocmpc.backends.ur5e.backend import FAKE_ENV, UR5eBackend, default_factory
from gocmpc.backends.ur5e.check import ArmStatus, check_robots
from gocmpc.backends.ur5e.robots import RobotsConfig, load_robots, parse_robots

__all__ = ["FAKE_ENV", "ArmStatus", "RobotsConfig", "UR5eBackend", "check_robots",
           "default_factory", "load_robots", "parse_robots"]
