"""Plots and recordings of a run, made from its JSON-lines log (one record per cycle, see
:func:`gocmpc.mpc.runner.record`) and the wall-clock ``timing.jsonl`` beside it
(:func:`gocmpc.mpc.runner.wall_record`; older run directories kept ``times`` in the log).

:func:`write_report` draws three PNG files into a run directory:

* ``paths.png`` - every agent's measured end-effector path seen from above (x, y), with its
  height over time beside it; grasps and releases are marked;
* ``timeline.png`` - a Gantt chart, one row per agent: each completed node is a bar from the
  agent's previous completion (or the start) to the node's completion; re-opened nodes are
  marked where they were re-opened;
* ``cycle_times.png`` - a histogram of the controller's cycle times (ms) with mean and max.

:func:`save_frames` writes camera frames as a video (imageio with its ffmpeg plugin, when
installed), else as an animated GIF (Pillow, which matplotlib already needs), else as a PNG
sequence. Drawing uses matplotlib's object API with the Agg canvas: no pyplot state and no
display is touched, so it works headless and from threads.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gocmpc.errors import GocmpcError
from gocmpc.ir.refs import NodeRef, step_of
from gocmpc.mpc.events import EventKind

if TYPE_CHECKING:
    from matplotlib.figure import Figure

log = logging.getLogger(__name__)

DPI = 110


class ReportError(GocmpcError):
    """A log that cannot be read or a file that cannot be written."""


def read_log(path: Path) -> list[dict[str, Any]]:
    """The cycle records of a JSON-lines log; a torn last line (a crash) is skipped."""
    records = []
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as e:
        raise ReportError(f"cannot read the run log {path}: {e}") from None
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            if i == len(lines) - 1:
                log.warning("%s: last line is incomplete; ignored", path)
                continue
            raise ReportError(f"{path}:{i + 1}: not a JSON record") from None
    return records


@dataclass(frozen=True)
class Bar:
    """One completed node on an agent's timeline, times in s."""

    agent: str
    node: str
    start: float
    end: float


def timeline(records: Sequence[dict[str, Any]]) -> tuple[list[Bar], list[tuple[float, str]]]:
    """Completed-node bars per agent and the (time, node) of every re-opening."""
    bars: list[Bar] = []
    reopened: list[tuple[float, str]] = []
    last: dict[str, float] = {}
    for r in records:
        for e in r.get("events", []):
            if e["kind"] == EventKind.COMPLETE and e.get("node"):
                for agent in (e.get("agent") or "").split(","):
                    if agent:
                        bars.append(Bar(agent, e["node"], last.get(agent, 0.0), r["t"]))
                        last[agent] = r["t"]
            elif e["kind"] == EventKind.REOPEN and e.get("node"):
                reopened.append((r["t"], e["node"]))
    return bars, reopened


def _agents(records: Sequence[dict[str, Any]]) -> list[str]:
    names: dict[str, None] = {}
    for r in records:
        names.update(dict.fromkeys(r.get("measured", {})))
    return list(names)


def _figure(**kwargs: Any) -> Figure:
    # matplotlib takes ~0.6 s to import: only a command that draws pays for it, not every
    # start of the CLI (`gocmpc validate`, `--help`)
    from matplotlib.figure import Figure

    return Figure(**kwargs)


def _save(fig: Figure, path: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    try:
        fig.savefig(path, dpi=DPI)
    except OSError as e:
        raise ReportError(f"cannot write {path}: {e}") from None
    return path


def plot_paths(records: Sequence[dict[str, Any]], path: Path) -> Path:
    """End-effector paths from above and heights over time (see the module docstring)."""
    fig = _figure(figsize=(10, 4.5))
    top, side = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.1, 1.4]})
    times = np.array([r["t"] for r in records])
    for agent in _agents(records):
        xyz = np.array([r["measured"][agent] for r in records if agent in r["measured"]])
        t = np.array([r["t"] for r in records if agent in r["measured"]])
        (line,) = top.plot(xyz[:, 0], xyz[:, 1], lw=1.5, label=agent)
        top.plot(*xyz[0, :2], "o", color=line.get_color(), ms=5)
        side.plot(t, xyz[:, 2], lw=1.5, color=line.get_color(), label=agent)
        for r in records:
            for e in r.get("events", []):
                if e["kind"] in (EventKind.GRASP, EventKind.RELEASE) and e.get("agent") == agent and \
                        agent in r["measured"]:
                    p = r["measured"][agent]
                    mark = "v" if e["kind"] == EventKind.GRASP else "^"
                    top.plot(p[0], p[1], mark, color=line.get_color(), ms=7)
                    side.plot(r["t"], p[2], mark, color=line.get_color(), ms=7)
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    top.set_aspect("equal", adjustable="datalim")
    top.set_title("end-effector paths from above (o start, v grasp, ^ release)")
    top.legend(loc="best", fontsize=8)
    side.set_xlabel("time (s)")
    side.set_ylabel("height z (m)")
    side.set_title("end-effector height")
    if len(times):
        side.set_xlim(0.0, max(float(times[-1]), 1e-3))
    fig.tight_layout()
    return _save(fig, path)


def plot_timeline(records: Sequence[dict[str, Any]], path: Path) -> Path:
    """A per-agent Gantt chart of completed nodes (see the module docstring)."""
    bars, reopened = timeline(records)
    agents = _agents(records) or sorted({b.agent for b in bars})
    steps = list(dict.fromkeys(step_of(b.node) for b in bars))
    colours = {s: f"C{i % 10}" for i, s in enumerate(steps)}
    fig = _figure(figsize=(10, 1.0 + 0.8 * max(len(agents), 1)))
    ax = fig.subplots()
    row = {a: i for i, a in enumerate(agents)}
    for b in bars:
        y = row.get(b.agent, 0)
        ref = NodeRef.parse(b.node)
        step, stage = ref.step, ref.stage
        ax.barh(y, max(b.end - b.start, 1e-3), left=b.start, height=0.6,
                color=colours[step], edgecolor="white", linewidth=0.8)
        if b.end - b.start > 0.35:
            ax.text((b.start + b.end) / 2, y, stage or step, ha="center", va="center",
                    fontsize=7, color="white")
    for t, node in reopened:
        ax.axvline(t, color="red", lw=0.8, ls="--")
        ax.text(t, len(agents) - 0.45, f"reopen {node}", color="red", fontsize=7,
                rotation=90, va="top", ha="right")
    ax.set_yticks(range(len(agents)), agents)
    ax.set_ylim(-0.6, max(len(agents), 1) + 0.2)  # room for the legend above the bars
    ax.set_xlabel("time (s)")
    ax.set_title("completed nodes per agent")
    handles = [ax.barh(0, 0, color=c, label=s) for s, c in colours.items()]
    if handles:
        ax.legend(loc="upper left", fontsize=7, ncols=min(len(handles), 4))
    if records:
        ax.set_xlim(0.0, max(float(records[-1]["t"]), 1e-3))
    fig.tight_layout()
    return _save(fig, path)


def plot_cycle_times(records: Sequence[dict[str, Any]], path: Path) -> Path:
    """Histogram of cycle times in ms, with the mean and the maximum."""
    total = np.array([r["times"]["total"] for r in records if "total" in r.get("times", {})])
    ms = 1e3 * total
    fig = _figure(figsize=(7, 4))
    ax = fig.subplots()
    if ms.size:
        ax.hist(ms, bins=min(60, max(10, ms.size // 20)), color="C0", alpha=0.85)
        ax.axvline(float(ms.mean()), color="k", ls="--", lw=1,
                   label=f"mean {ms.mean():.1f} ms")
        ax.axvline(float(ms.max()), color="red", ls=":", lw=1, label=f"max {ms.max():.1f} ms")
        ax.legend()
    ax.set_xlabel("cycle time (ms)")
    ax.set_ylabel("cycles")
    ax.set_title(f"controller cycle times ({ms.size} cycles)")
    fig.tight_layout()
    return _save(fig, path)


def write_report(log_path: Path, out_dir: Path | None = None) -> list[Path]:
    """Draw ``paths.png``, ``timeline.png`` and ``cycle_times.png`` from a run log into
    ``out_dir`` (default: the log's directory); returns the files written."""
    records = read_log(log_path)
    if not records:
        raise ReportError(f"{log_path}: the log has no cycles to plot")
    out = Path(out_dir) if out_dir is not None else Path(log_path).parent
    timing = Path(log_path).with_name("timing.jsonl")
    wall = read_log(timing) if timing.exists() else records
    return [plot_paths(records, out / "paths.png"),
            plot_timeline(records, out / "timeline.png"),
            plot_cycle_times(wall, out / "cycle_times.png")]


def save_frames(frames: Iterable[np.ndarray], path: Path, fps: float = 10.0) -> Path:
    """Write RGB frames (H, W, 3) uint8 as a video at ``path`` (.mp4 needs imageio's ffmpeg
    plugin); without it an animated GIF, or else a PNG sequence, goes beside it. Returns
    the file (or directory) actually written."""
    frames = [np.asarray(f, dtype=np.uint8) for f in frames]
    if not frames:
        raise ReportError("no frames to save")
    path = Path(path)
    try:
        import imageio.v2 as imageio

        if path.suffix.lower() == ".gif":
            imageio.mimsave(path, frames, duration=1.0 / fps)
        else:
            imageio.mimsave(path, frames, fps=fps, macro_block_size=1)
        return path
    except ImportError:
        log.info("imageio is not installed; saving a GIF instead of %s", path.name)
    except (OSError, RuntimeError, ValueError) as e:  # no ffmpeg plugin or codec
        log.info("imageio could not write %s (%s); saving a GIF instead", path.name, e)
    try:
        from PIL import Image

        gif = path.with_suffix(".gif")
        images = [Image.fromarray(f) for f in frames]
        images[0].save(gif, save_all=True, append_images=images[1:],
                       duration=int(1000 / fps), loop=0)
        return gif
    except ImportError:
        pass
    folder = path.with_suffix("")
    folder.mkdir(parents=True, exist_ok=True)
    for i, f in enumerate(frames):
        fig = _figure(figsize=(f.shape[1] / DPI, f.shape[0] / DPI))
        fig.figimage(f)
        _save(fig, folder / f"frame_{i:05d}.png")
    return folder
