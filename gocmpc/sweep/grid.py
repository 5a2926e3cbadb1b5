"""Sweep files: a grid of trials over specs, family sizes, planners, settings and seeds.

::

    name: scalability            # optional, shown in tables
    world: kinematic             # or pybullet
    time_limit: 90               # simulated seconds (default: each spec's)
    planners: [goc]              # default [goc]
    clock: frozen                # or honest (planner processes beside the tracker)
    seeds: 0-4                   # "0-4", "0,3,5", an integer or a list of integers
    specs:
      - ../specs/block_stacking.yaml        # a spec file, relative to the sweep file
      - family: stacking                    # a family, with a grid of parameters
        grid: {arms: [2, 3], blocks: [5, 8]}   # cartesian, the last key varying fastest
      - family: stacking
        params: [{blocks: 5, arms: 2}, {blocks: 11, arms: 4}]   # or an explicit list
    settings:                    # optional: a grid (mapping of lists) ...
      hysteresis: [0.0, 0.1]
    # ... or a list of variants, each a mapping of overrides ({} = the spec's own)
    # settings: [{}, {hysteresis: 0.0}, {candidates: 1}]

Trials are numbered in the order spec -> variant -> planner -> seed. Every spec is compiled
here, once per variant, so a wrong sweep file fails before any trial runs, naming the file
and the key at fault.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from gocmpc.backends import registry
from gocmpc.errors import GocmpcError, SpecError, SweepError
from gocmpc.sweep.trial import CLOCKS, PLANNERS, Trial, build_goc, check_choice, family_label

KEYS = ("name", "world", "time_limit", "planners", "seeds", "specs", "settings", "clock")


def parse_seeds(value: Any, where: str = "seeds") -> list[int]:
    """``"0-4"``, ``"0,3,5"``, ``7`` or ``[0, 1]`` as a list of seeds."""
    if isinstance(value, bool):
        raise SweepError(f"{where}: expected seeds like 0-9, got {value!r}")
    if isinstance(value, int):
        return [value]
    if isinstance(value, list) and all(isinstance(v, int) and not isinstance(v, bool)
                                       for v in value):
        return list(value)
    out: list[int] = []
    try:
        for part in str(value).split(","):
            lo, _, hi = part.strip().partition("-")
            out.extend(range(int(lo), int(hi) + 1) if hi else [int(lo)])
    except ValueError:
        raise SweepError(f"{where}: bad seed list '{value}' (e.g. 0-9 or 0,3,5)") from None
    return out


def _list(value: Any, where: str) -> list:
    if not isinstance(value, list) or not value:
        raise SweepError(f"{where}: expected a non-empty list")
    return value


def _grid(mapping: Any, where: str) -> list[dict[str, Any]]:
    if not isinstance(mapping, Mapping) or not mapping:
        raise SweepError(f"{where}: expected a mapping of lists")
    keys = list(mapping)
    values = [_list(mapping[k] if isinstance(mapping[k], list) else [mapping[k]],
                    f"{where}.{k}") for k in keys]
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*values)]


def _variants(value: Any, where: str) -> list[dict[str, Any]]:
    if value is None:
        return [{}]
    if isinstance(value, list):
        for i, v in enumerate(value):
            if not isinstance(v, Mapping):
                raise SweepError(f"{where}[{i}]: expected a mapping of setting overrides")
        return [dict(v) for v in value] or [{}]
    return _grid(value, where)


def _specs(entries: list, base: Path, where: str) -> list[tuple[str, str, str | None,
                                                                  dict[str, int]]]:
    """``(label, source, text, family params)`` for every spec entry."""
    out = []
    for i, entry in enumerate(entries):
        at = f"{where}[{i}]"
        if isinstance(entry, str):
            path = (base / entry) if not Path(entry).is_absolute() else Path(entry)
            try:
                text = path.read_text()
            except OSError as e:
                raise SweepError(f"{at}: cannot read spec '{entry}': {e.strerror or e}") \
                    from None
            out.append((path.stem, str(path), text, {}))
        elif isinstance(entry, Mapping) and "family" in entry:
            unknown = sorted(set(entry) - {"family", "grid", "params"})
            if unknown:
                raise SweepError(f"{at}: unknown key '{unknown[0]}' (family, grid, params)")
            family = str(entry["family"])
            if "grid" in entry and "params" in entry:
                raise SweepError(f"{at}: give grid or params, not both")
            if "params" in entry:
                combos = _list(entry["params"], f"{at}.params")
            else:
                combos = _grid(entry["grid"], f"{at}.grid") if "grid" in entry else [{}]
            for j, p in enumerate(combos):
                if not isinstance(p, Mapping) or not all(
                        isinstance(v, int) and not isinstance(v, bool) for v in p.values()):
                    raise SweepError(f"{at}.params[{j}]: expected integer parameters")
                label = family_label(family, p)
                out.append((label, family, None, dict(p)))
        else:
            raise SweepError(f"{at}: expected a spec file or {{family: ...}}")
    return out


def load_sweep(path: Path) -> tuple[str, list[Trial]]:
    """The sweep file's name and its trials (module docstring); SweepError or SpecError if
    the file or a spec in it is wrong."""
    try:
        text = path.read_text()
    except OSError as e:
        raise SweepError(f"{path}: cannot read: {e.strerror or e}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark else str(path)
        raise SweepError(f"{where}: not valid YAML: {getattr(e, 'problem', e)}") from None
    if not isinstance(data, Mapping):
        raise SweepError(f"{path}: expected a mapping with specs, seeds, planners ...")
    try:
        return _trials(data, path)
    except SweepError as e:
        if str(e).startswith(str(path)):
            raise
        raise SweepError(f"{path}: {e}") from None


def _trials(data: Mapping[str, Any], path: Path) -> tuple[str, list[Trial]]:
    unknown = sorted(set(data) - set(KEYS))
    if unknown:
        raise SweepError(f"unknown key '{unknown[0]}' (keys: {', '.join(KEYS)})")
    if "specs" not in data:
        raise SweepError("no 'specs' to sweep")
    world = check_choice(str(data.get("world", "kinematic")), registry.names(hardware=False),
                         "world")
    planners = [check_choice(str(p), PLANNERS, "planner")
                for p in _list(data.get("planners", ["goc"]), "planners")]
    seeds = parse_seeds(data.get("seeds", 0))
    clock = check_choice(str(data.get("clock", "frozen")), CLOCKS, "clock")
    limit = data.get("time_limit")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, (int, float))
                              or limit <= 0):
        raise SweepError(f"time_limit: expected a positive number of seconds, got {limit!r}")
    specs = _specs(_list(data["specs"], "specs"), path.parent, "specs")
    variants = _variants(data.get("settings"), "settings")
    trials: list[Trial] = []
    for label, source, text, params in specs:
        for variant in variants:
            probe = Trial(-1, label, source, planners[0], world, seeds[0], text, params,
                          variant, limit)
            try:
                build_goc(probe)  # fail now, not in every trial
            except SpecError as e:
                if e.first.span is not None:
                    raise  # file:line:col with the source line, as `gocmpc validate` shows
                raise SweepError(f"spec {label}: {e.first.message}"
                                 + (f" ({e.first.hint})" if e.first.hint else "")) from None
            except SweepError:
                raise
            except GocmpcError as e:
                raise SweepError(f"spec {label}: {e}") from None
            for planner in planners:
                for seed in seeds:
                    trials.append(Trial(len(trials), label, source, planner, world, seed,
                                        text, params, variant, limit, clock=clock))
    return str(data.get("name", path.stem)), trials
