"""The worlds a task runs in, behind the :class:`~gocmpc.mpc.interface.Backend` protocol:
the kinematic world (:mod:`.kinematic`), PyBullet (:mod:`.pybullet`) and real UR5e arms
(:mod:`.ur5e`), found by name in :mod:`.registry` (``registry.create("pybullet", options)``).
The shared keypoint-grasp model of the worlds without contact physics is :mod:`.grasps`.
"""

from gocmpc.exports import lazy_exports

_EXPORTS = {
    "BackendOptions": "registry",
    "World": "registry",
    "KinematicWorld": "kinematic",
    "KeypointGrasps": "grasps",
    "PyBulletBackend": "pybullet",
    "UR5eBackend": "ur5e",
}
__all__, __getattr__ = lazy_exports(__name__, _EXPORTS)
