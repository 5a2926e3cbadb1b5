"""A run directory as written by ``gocmpc run``: the spec, ``log.jsonl``, ``summary.json``.

Replay and export read the log's records (:func:`gocmpc.mpc.runner.record`); a run that was
cut short may end in a half-written line, which is dropped, while a bad line anywhere else
is an error naming the file and line.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gocmpc.errors import ExportError
from gocmpc.ir.goc import Goc


@dataclass(frozen=True)
class RunDir:
    """A loaded run: its directory, compiled graph, cycle records and summary (may be {})."""

    path: Path
    goc: Goc
    records: list[dict[str, Any]]
    summary: dict[str, Any]


def spec_file(path: Path) -> Path:
    """The copy of the spec ``gocmpc run`` leaves in the run directory."""
    for name in ("spec.yaml", "spec.yml", "spec.goc"):
        if (path / name).is_file():
            return path / name
    raise ExportError(f"{path}: no spec.yaml or spec.goc (not a gocmpc run directory?)")


def read_log(log: Path) -> list[dict[str, Any]]:
    """The records of ``log.jsonl``, in order (module docstring)."""
    try:
        lines = log.read_text().splitlines()
    except OSError as e:
        raise ExportError(f"cannot read '{log}': {e.strerror or e}") from None
    records = []
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as e:
            if i == len(lines):
                break  # the last line of a run that died while writing it
            raise ExportError(f"{log}:{i}:{e.colno}: not a JSON record: {e.msg}") from None
    return records


def load_run(path: Path) -> RunDir:
    """Read a run directory; ExportError (or SpecError from its spec) naming what is wrong."""
    from gocmpc.ir.compile import compile_spec
    from gocmpc.spec.loader import load_spec

    if not path.is_dir():
        raise ExportError(f"'{path}' is not a directory")
    log = path / "log.jsonl"
    if not log.is_file():
        raise ExportError(f"{path}: no log.jsonl (not a gocmpc run directory?)")
    goc = compile_spec(load_spec(spec_file(path)))
    records = read_log(log)
    if not records:
        raise ExportError(f"{log}: no cycles logged")
    # the wall-clock side of each cycle (solver times, latency) is in timing.jsonl, line by
    # line beside log.jsonl, so that the log itself is the same in every run of a seed
    if (path / "timing.jsonl").is_file():
        for rec, wall in zip(records, read_log(path / "timing.jsonl"), strict=False):
            rec.update({k: v for k, v in wall.items() if k not in rec})
    summary: dict[str, Any] = {}
    if (path / "summary.json").is_file():
        try:
            summary = json.loads((path / "summary.json").read_text())
        except (OSError, json.JSONDecodeError):
            summary = {}  # a run that died before its summary still replays
    return RunDir(path, goc, records, summary)
