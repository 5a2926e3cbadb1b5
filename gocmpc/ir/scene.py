"""The physical set-up of a task: agents and objects, as plain frozen data.

:class:`AgentInfo` and :class:`ObjectInfo` are what the compiler keeps of the spec's
declarations; :func:`sample_scene` draws one concrete :class:`Scene` (every ranged coordinate
fixed) from a seed, the same way for every backend, so a seed names one trial.
Units: metres and radians, world frame (z up, table top at z = 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from gocmpc.ir.settings import AgentDefaults
from gocmpc.rotation import AXES, rotation_matrix

__all__ = ["AXES", "DOF_ANGLES", "AgentInfo", "ObjectInfo", "Scene", "SceneObject",
           "rotation_matrix", "sample_scene"]

Axis = Literal["roll", "pitch", "yaw"]

_DEFAULTS = AgentDefaults()

#: which end-effector angles each ``dof`` setting lets the planner change
DOF_ANGLES: dict[str, tuple[Axis, ...]] = {
    "xyz": (),
    "xyz_yaw": ("yaw",),
    "xyz_tilt": ("roll",),
    "pose": AXES,
}


@dataclass(frozen=True)
class AgentInfo:
    """An agent: a UR5e arm or a free point end-effector.

    ``base`` is ``(6,)`` [x, y, z, roll, pitch, yaw]; ``start`` the initial end-effector
    position ``(3,)``; linear limits in m/s and m/s^2, angular ones (each of roll, pitch,
    yaw the agent controls) in rad/s and rad/s^2; ``reach`` in m around the base.

    The body a world really has, when it is not the simulated one (a world tells it, see
    :class:`gocmpc.mpc.interface.DescribesAgents`): ``tcp_offset`` m from the flange to the
    TCP along the tool axis (None: the simulated gripper's); ``tool_radius`` m, a capsule of
    that radius from the flange to the TCP standing for the real gripper between arms (None:
    none).
    """

    name: str
    kind: str
    base: tuple[float, ...]
    dof: str
    start: tuple[float, float, float]
    max_speed: float
    max_accel: float
    reach: float
    gripper: str = "parallel"
    max_angular_speed: float = _DEFAULTS.max_angular_speed
    max_angular_accel: float = _DEFAULTS.max_angular_accel
    tcp_offset: float | None = None
    tool_radius: float | None = None

    @property
    def angles(self) -> tuple[Axis, ...]:
        return DOF_ANGLES[self.dof]

    @property
    def base_position(self) -> np.ndarray:
        return np.array(self.base[:3], dtype=float)


@dataclass(frozen=True)
class LiquidInfo:
    """Liquid a cup starts filled with (``liquid:`` of the spec): ``particles`` spheres of
    ``radius`` m, poured ``into`` a cup (None: the scene's other cup), of which ``fraction``
    must end there for a success. Only simulators with liquid (PyBullet) use it."""

    particles: int
    radius: float
    into: str | None
    fraction: float


@dataclass(frozen=True)
class ObjectInfo:
    """A tracked object. ``position`` entries are floats or ``(low, high)`` ranges.

    ``keypoints`` are in the object frame. ``deformable`` objects (cloth) move each keypoint
    on its own: grasping one keypoint does not carry the others.
    """

    name: str
    shape: str
    size: tuple[float, ...]
    position: tuple[float | tuple[float, float], ...]
    orientation: tuple[float, float, float]
    keypoints: dict[str, tuple[float, float, float]] = field(hash=False)
    mass: float = 0.1
    color: str | None = None
    fixed: bool = False
    #: simulation properties: lateral friction (None: the simulator's default) and liquid
    friction: float | None = None
    liquid: LiquidInfo | None = None

    @property
    def deformable(self) -> bool:
        return self.shape == "cloth"

    def keypoint_keys(self) -> list[str]:
        return [f"{self.name}.{k}" for k in self.keypoints]


@dataclass(frozen=True)
class SceneObject:
    """One object placed in a concrete scene: ``position`` (3,), ``orientation`` rpy (3,)."""

    info: ObjectInfo
    position: np.ndarray = field(hash=False, compare=False)
    orientation: np.ndarray = field(hash=False, compare=False)

    @property
    def name(self) -> str:
        return self.info.name

    def rotation(self) -> np.ndarray:
        return rotation_matrix(self.orientation)

    def keypoint_world(self) -> dict[str, np.ndarray]:
        """World positions of every keypoint, keyed ``object.keypoint``."""
        r = self.rotation()
        return {f"{self.name}.{k}": self.position + r @ np.asarray(v, dtype=float)
                for k, v in self.info.keypoints.items()}


@dataclass(frozen=True)
class Scene:
    """A concrete trial: agents, placed objects, and the seed that drew them."""

    agents: tuple[AgentInfo, ...]
    objects: tuple[SceneObject, ...]
    seed: int

    def keypoints(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for o in self.objects:
            out.update(o.keypoint_world())
        return out

    def object(self, name: str) -> SceneObject:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(name)


def sample_scene(agents: tuple[AgentInfo, ...], objects: tuple[ObjectInfo, ...],
                 seed: int) -> Scene:
    """Draw every ranged coordinate uniformly with ``numpy.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    placed = []
    for o in objects:
        pos = np.array([rng.uniform(c[0], c[1]) if isinstance(c, tuple) else float(c)
                        for c in o.position])
        placed.append(SceneObject(o, pos, np.array(o.orientation, dtype=float)))
    return Scene(tuple(agents), tuple(placed), seed)
