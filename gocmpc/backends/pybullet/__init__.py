"""PyBullet simulation backend: UR5e arms and point grippers, grasping, camera keypoints, cloth."""

from gocmpc.backends.pybullet.backend import PyBulletBackend

__all__ = ["PyBulletBackend"]
