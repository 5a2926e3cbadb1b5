"""PyBullet simulation backend: UR5e arms and point grippers, grasping, camera keypoints, cloth."""

from gocmpc.backends.pybullet.quiet import quiet_stdout

with quiet_stdout(2):  # the first import prints "pybullet build time: ..." on fd 2
    import pybullet  # noqa: F401

from gocmpc.backends.pybullet.backend import PyBulletBackend  # noqa: E402

__all__ = ["PyBulletBackend"]
