"""One trial: an episode described by plain, picklable data, and the record it produces.

:func:`run_trial` never raises for a trial's own failure: a spec that does not compile in
the worker, a backend or solver error, anything else raised, all become a record with
``success`` false, ``error`` set and the reason in ``reason``. The record has the same keys
in the same order (:data:`FIELDS`) whether the trial ran or failed, so serial and Ray runs
write identical JSON and tables.
"""

from __future__ import annotations

import os
import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from gocmpc.backends import registry
from gocmpc.backends.registry import BackendOptions
from gocmpc.errors import SweepError

PLANNERS = ("goc", "sequence")


def _summary_keys() -> tuple[str, ...]:
    """The keys of :meth:`EpisodeResult.summary`, in order (a failed trial has them too)."""
    from gocmpc.mpc.runner import EpisodeResult

    empty = EpisodeResult("", "", "", 0, False, "", 0, [],
                          {k: [] for k in ("waypoints", "timing", "horizon")}, 0.0, 0.0)
    return tuple(empty.summary())


#: every record's keys, in order: the trial's name, the episode summary's, the trial's own
FIELDS = ("trial", "spec", "variant", *(k for k in _summary_keys() if k != "spec"),
          "params", "settings", "error", "wall_s")
#: BLAS and OpenMP pools of one thread: reproducible numbers, and trials in parallel
#: processes do not fight over the cores
SINGLE_THREADED = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass(frozen=True)
class Trial:
    """One episode to run.

    ``source`` is the spec file's name (for diagnostics) with its ``spec_text``, or a family
    name with ``family`` parameters (``spec_text`` None). ``settings`` overrides the spec's
    controller settings (dotted keys for nested ones: ``weights.makespan``). ``label`` names
    the spec in tables (``block_stacking``, ``stacking_11x4``); ``variant`` names the
    settings (``hysteresis=0``, or ``-``). ``time_limit`` is in simulated seconds (None: the
    spec's). ``clock`` is the runner's (``frozen``: results do not depend on the machine;
    ``honest``: the world runs on while the controller computes, planners beside the tracker
    in ``planners`` mode, default ``process``).
    """

    index: int
    label: str
    source: str
    planner: str
    world: str
    seed: int
    spec_text: str | None = None
    family: Mapping[str, int] = field(default_factory=dict)
    settings: Mapping[str, Any] = field(default_factory=dict)
    time_limit: float | None = None
    collisions: bool = True  # PyBullet: agents collide with each other (False: debugging)
    clock: str = "frozen"
    planners: str | None = None  # None: run_episode's default for the clock

    @property
    def variant(self) -> str:
        return " ".join(f"{k}={v}" for k, v in self.settings.items()) or "-"


def build_goc(trial: Trial):
    """Compile the trial's spec with its settings overrides (raises SpecError/SweepError)."""
    from gocmpc.ir.compile import compile_spec

    if trial.spec_text is not None:
        from gocmpc.spec.loader import parse_spec_text, syntax_of

        spec = parse_spec_text(trial.spec_text, trial.source, syntax_of(trial.source))
    else:
        from gocmpc.spec.families import family_spec

        spec = family_spec(trial.source, dict(trial.family))
    if trial.settings:
        spec = spec.model_copy(update={"settings": override_settings(spec.settings,
                                                                     trial.settings)})
    sources = {trial.source: trial.spec_text} if trial.spec_text is not None else None
    return compile_spec(spec, sources=sources)


def override_settings(settings, overrides: Mapping[str, Any]):
    """``settings`` (a spec's :class:`~gocmpc.spec.ast.Settings`) with ``overrides`` applied
    and validated; dotted keys reach nested models. Raises SweepError naming the key."""
    from pydantic import ValidationError

    data = settings.model_dump()
    for key, value in overrides.items():
        node = data
        *path, last = key.split(".")
        for part in path:
            if not isinstance(node.get(part), dict):
                raise SweepError(f"unknown setting '{key}'")
            node = node[part]
        if last not in node:
            raise SweepError(f"unknown setting '{key}'",)
        node[last] = value
    try:
        return type(settings).model_validate(data)
    except ValidationError as e:
        first = e.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise SweepError(f"setting '{where}': {first['msg']}") from None


def make_backend(world: str, seed: int, collisions: bool = True):
    """A fresh simulated world for one trial (:mod:`gocmpc.backends.registry`)."""
    worlds = registry.names(hardware=False)
    if world not in worlds:
        raise SweepError(f"unknown world '{world}' (worlds: {', '.join(worlds)})")
    options = BackendOptions(seed=seed)
    if world in registry.supporting("agent_collisions"):
        options = BackendOptions(seed=seed, agent_collisions=collisions)
    return registry.create(world, options)


def run_trial(trial: Trial) -> dict[str, Any]:
    """Run ``trial`` to its end and return its record (keys :data:`FIELDS`); never raises
    for the trial's own failure (see the module docstring)."""
    from gocmpc.mpc.runner import run_episode

    for var, value in SINGLE_THREADED.items():
        os.environ.setdefault(var, value)  # in case BLAS is loaded lazily after this
    t0 = time.perf_counter()
    try:
        goc = build_goc(trial)
        result = run_episode(goc, make_backend(trial.world, trial.seed, trial.collisions),
                             seed=trial.seed, planner=trial.planner,
                             time_limit=trial.time_limit, clock=trial.clock,
                             planners=trial.planners)
        summary = result.summary()
        error = None
    except Exception as e:  # noqa: BLE001 - a trial's failure is data, never lost
        summary = {}
        error = "".join(traceback.format_exception_only(type(e), e)).strip()
    return make_record(trial, summary, error, time.perf_counter() - t0)


def make_record(trial: Trial, summary: Mapping[str, Any], error: str | None,
                wall: float | None) -> dict[str, Any]:
    """The record of ``trial``: ``summary`` (:meth:`EpisodeResult.summary`, empty for a
    failed trial) under the trial's own names, in :data:`FIELDS` order."""
    own = {"trial": trial.index, "spec": trial.label, "variant": trial.variant,
           "planner": summary.get("planner", trial.planner), "world": trial.world,
           "seed": trial.seed, "params": dict(trial.family), "settings": dict(trial.settings),
           "error": error, "wall_s": wall}
    if error is not None:
        own |= {"success": False, "reason": f"trial failed: {error.splitlines()[-1]}",
                "cycles": 0}
    out = {}
    for key in FIELDS:
        out[key] = own[key] if key in own else summary.get(key)
    return out


def failed_record(trial: Trial, reason: str) -> dict[str, Any]:
    """The record of a trial whose worker died before it could report (Ray)."""
    return make_record(trial, {}, reason, None)


def family_label(family: str, params: Mapping[str, int]) -> str:
    """``stacking_11x4``: the family and its parameters in the family's own order (blocks
    before arms), whatever order they were given in."""
    from gocmpc.spec.families import FAMILIES

    known = FAMILIES.get(family)
    order = [k for k in (known.defaults if known else {}) if k in params]
    order += [k for k in params if k not in order]
    return family + ("_" + "x".join(str(params[k]) for k in order) if params else "")


#: the runner's clocks a trial may use (``realtime`` is for a GUI, not a sweep)
CLOCKS = ("frozen", "honest")


def check_choice(value: str, allowed: tuple[str, ...], what: str) -> str:
    if value not in allowed:
        raise SweepError(f"unknown {what} '{value}' ({what}s: {', '.join(allowed)})")
    return value
