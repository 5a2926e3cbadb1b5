"""The worlds a task can run in, by name: one registry that the CLI (``gocmpc run``, ``gocmpc
bench``, ``gocmpc sweep``), :mod:`gocmpc.sweep` and ``benchmarks/`` all read.

A world is registered once with :func:`register` as a :class:`World`: its name, a factory
from :class:`BackendOptions`, which options it honours, which it needs, and whether it is
hardware (real arms: wall-clock, never swept or benchmarked). Adding a world is one
``register(World(...))`` call; no command-line code names worlds. Factories import their
backend when called, so listing worlds imports neither PyBullet nor ur_rtde.

Capabilities beyond the :class:`~gocmpc.mpc.interface.Backend` protocol are protocols too
(:class:`~gocmpc.mpc.interface.SimulatedBackend`): the runner asks the backend, not its name.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gocmpc.errors import UsageError


@dataclass(frozen=True)
class BackendOptions:
    """What a caller may ask of a world; each world honours some (:attr:`World.options`).

    ``seed`` draws the scene's random parts and any simulator noise; ``gui`` opens a window;
    ``camera`` observes keypoints through a simulated camera instead of ground truth;
    ``agent_collisions`` False lets agents pass through each other (debugging); ``robots`` is
    a lab file; ``dry_run`` connects and plans but moves nothing.
    """

    seed: int = 0
    gui: bool = False
    camera: bool = False
    agent_collisions: bool = True
    robots: Path | None = None
    dry_run: bool = False


_DEFAULTS = BackendOptions()


@dataclass(frozen=True)
class World:
    """One registered world: ``factory(options)`` makes a fresh backend for one episode."""

    name: str
    factory: Callable[[BackendOptions], Any]
    description: str
    #: option names (fields of BackendOptions) it honours beyond ``seed``
    options: frozenset[str] = frozenset()
    #: option names it cannot run without (a lab file)
    requires: frozenset[str] = frozenset()
    #: real arms: runs in wall-clock time; never swept or benchmarked
    hardware: bool = False
    #: its backends draw frames (``render_frame``) for ``gocmpc run --record``
    renders: bool = False

    def unsupported(self, options: BackendOptions) -> tuple[str, ...]:
        """Options set away from their default that this world would ignore."""
        return tuple(f.name for f in dataclasses.fields(options)
                     if f.name != "seed" and f.name not in self.options
                     and getattr(options, f.name) != getattr(_DEFAULTS, f.name))

    def missing(self, options: BackendOptions) -> tuple[str, ...]:
        """Required options left at their default."""
        return tuple(n for n in sorted(self.requires)
                     if getattr(options, n) == getattr(_DEFAULTS, n))

    def create(self, options: BackendOptions = _DEFAULTS) -> Any:
        """A fresh backend; :class:`~gocmpc.errors.UsageError` for an option it ignores or
        one it needs and lacks."""
        if bad := self.unsupported(options):
            raise UsageError(f"world '{self.name}' does not take {', '.join(bad)}")
        if lacking := self.missing(options):
            raise UsageError(f"world '{self.name}' needs {', '.join(lacking)}")
        return self.factory(options)


_WORLDS: dict[str, World] = {}


def register(world: World) -> World:
    """Add ``world`` (a name registered twice is an error: worlds are not overridden)."""
    if world.name in _WORLDS:
        raise UsageError(f"world '{world.name}' is already registered")
    _WORLDS[world.name] = world
    return world


def names(hardware: bool | None = None) -> tuple[str, ...]:
    """Registered world names in registration order; ``hardware`` False: simulated only."""
    return tuple(n for n, w in _WORLDS.items() if hardware is None or w.hardware == hardware)


def get(name: str) -> World:
    """The world called ``name``; :class:`~gocmpc.errors.UsageError` naming the others."""
    try:
        return _WORLDS[name]
    except KeyError:
        raise UsageError(f"unknown world '{name}' (worlds: {', '.join(_WORLDS)})") from None


def supporting(option: str) -> tuple[str, ...]:
    """The worlds that honour ``option`` (a field of :class:`BackendOptions`)."""
    return tuple(n for n, w in _WORLDS.items() if option in w.options)


def create(name: str, options: BackendOptions = _DEFAULTS) -> Any:
    """A fresh backend of world ``name`` (see :meth:`World.create`)."""
    return get(name).create(options)


# ----------------------------------------------------------------------------- built-ins

def _kinematic(options: BackendOptions) -> Any:
    from gocmpc.backends.kinematic import KinematicWorld

    return KinematicWorld(seed=options.seed)


def _pybullet(options: BackendOptions) -> Any:
    from gocmpc.backends.pybullet.backend import PyBulletBackend

    return PyBulletBackend(gui=options.gui, camera=options.camera, seed=options.seed,
                           agent_collisions=options.agent_collisions)


def _ur5e(options: BackendOptions) -> Any:
    from gocmpc.backends.ur5e import UR5eBackend, load_robots

    return UR5eBackend(load_robots(options.robots), dry_run=options.dry_run)


register(World("kinematic", _kinematic, "point end-effectors that follow their plans exactly"))
register(World("pybullet", _pybullet, "PyBullet physics: UR5e arms, rigid bodies, cloth, liquid",
               options=frozenset({"gui", "camera", "agent_collisions"}), renders=True))
register(World("ur5e", _ur5e, "real UR5e arms over ur_rtde (GOCMPC_FAKE_RTDE=1: fakes)",
               options=frozenset({"robots", "dry_run"}), requires=frozenset({"robots"}),
               hardware=True))
