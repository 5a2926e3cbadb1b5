"""The worlds a task runs in, behind the :class:`~gocmpc.mpc.interface.Backend` protocol:
the kinematic world (:mod:`.kinematic`), PyBullet (:mod:`.pybullet`) and real UR5e arms
(:mod:`.ur5e`), found by name in :mod:`.registry` (``registry.create("pybullet", options)``).
The shared keypoint-grasp model of the worlds without contact physics is :mod:`.grasps`.
"""

_EXPORTS = {
    "BackendOptions": "registry",
    "World": "registry",
    "KinematicWorld": "kinematic",
    "KeypointGrasps": "grasps",
    "PyBulletBackend": "pybullet",
    "UR5eBackend": "ur5e",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    # lazy (PEP 562): importing the package loads no submodule, so no import cycle and no
    # heavy dependency comes with ``from gocmpc.backends import ...`` of one name
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'gocmpc.backends' has no attribute '{name}'")
    import importlib

    return getattr(importlib.import_module(f"gocmpc.backends.{module}"), name)
