"""Result tables that fit an 80-column terminal, and the progress bar of long commands.

Tables use short headers with the units in the caption, and a column whose value is the same
in every row (the world, a single planner) moves into the caption too, so a table stays
narrow whatever it holds. Long spec names fold onto a second line instead of being cut.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import numpy as np
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table
from rich.text import Text

from .common import console

Record = Mapping[str, Any]
UNITS = "mean, max: cycle time (ms); path: end-effector path (m); done: completion (s)"


def _table(title: str, caption: str) -> Table:
    # no box: a column costs its width plus one space either side, nothing more
    return Table(title=title, caption=caption, box=None, pad_edge=False, padding=(0, 1),
                 header_style="bold underline", caption_justify="left",
                 title_justify="left")


def _ms(v: Any) -> str:
    return "-" if v is None else f"{1e3 * v:.1f}"


def _num(v: Any, digits: int) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _constant(records: Sequence[Record], keys: Sequence[str]) -> dict[str, Any]:
    """The keys whose value is the same in every record (and there is more than none)."""
    return {k: records[0].get(k) for k in keys
            if records and all(r.get(k) == records[0].get(k) for r in records)}


def _caption(fixed: Mapping[str, Any], units: str) -> str:
    parts = [f"{k}: {v}" for k, v in fixed.items() if v not in (None, "-")]
    return "; ".join(parts + [units])


def _spec_cell(r: Record, show_variant: bool) -> Text:
    """The spec's name, and under it the settings variant (a column of its own would leave
    no room for the numbers)."""
    cell = Text(str(r["spec"]))
    if show_variant and r.get("variant", "-") != "-":
        cell.append("\n" + str(r["variant"]), style="dim")
    return cell


def results_table(records: Sequence[Record], title: str = "gocmpc results") -> Table:
    """One row per trial (``EpisodeResult.summary()`` or sweep records)."""
    fixed = _constant(records, ("world", "planner", "variant")) if len(records) > 1 else \
        _constant(records, ("world",))
    variants = "variant" not in fixed and any(r.get("variant", "-") != "-" for r in records)
    t = _table(title, _caption(fixed, UNITS))
    t.add_column("spec" + (" (settings)" if variants else ""), overflow="fold")
    if "planner" not in fixed:
        t.add_column("planner", no_wrap=True)
    for head in ("seed", "ok", "cyc", "mean", "max", "path", "done"):
        t.add_column(head, justify="right", no_wrap=True)
    for r in records:
        row: list[Any] = [_spec_cell(r, variants)]
        if "planner" not in fixed:
            row.append(str(r.get("planner", "-")))
        ok = Text("yes", style="green") if r["success"] else Text("no", style="red")
        row += [str(r["seed"]), ok, str(r["cycles"]), _ms(r.get("cycle_mean_s")),
                _ms(r.get("cycle_max_s")), _num(r.get("path_length_m"), 2),
                _num(r.get("completion_time_s"), 1)]
        t.add_row(*row)
    return t


def _short(v: float) -> str:
    """Three significant digits, at most two decimals: 1626, 121, 26.1, 2.99, 0.27."""
    a = abs(v)
    digits = 0 if a >= 100 else 1 if a >= 10 else 2
    return f"{v:.{digits}f}"


def _mean_std(values: list[float], scale: float = 1.0, digits: int | None = None) -> str:
    if not values:
        return "-"
    a = scale * np.asarray(values, float)
    mean = a.mean()
    if digits is None:
        digits = 0 if abs(mean) >= 100 else 1 if abs(mean) >= 10 else 2
    return f"{mean:.{digits}f}±{a.std():.{digits}f}"


def aggregate_table(records: Sequence[Record], title: str) -> Table:
    """One row per (spec, variant, planner): success, then mean ± std over seeds of the mean
    and the slowest cycle and of the path length, and the mean completion time (path and
    completion over successful trials only, as in the paper)."""
    groups: dict[tuple[str, str, str], list[Record]] = {}
    for r in records:
        groups.setdefault((r["spec"], r.get("variant", "-"), r["planner"]), []).append(r)
    fixed = _constant(records, ("world", "planner", "variant"))
    variants = "variant" not in fixed and any(r.get("variant", "-") != "-" for r in records)
    t = _table(title, _caption(fixed, UNITS + "; mean ± std over seeds"))
    t.add_column("spec" + (" (settings)" if variants else ""), overflow="fold")
    if "planner" not in fixed:
        t.add_column("planner", no_wrap=True)
    for head in ("ok", "mean", "max", "path", "done"):
        t.add_column(head, justify="right", no_wrap=True)
    for (spec, variant, planner), rs in groups.items():
        ran = [r for r in rs if r.get("error") is None]
        ok = [r for r in rs if r["success"]]
        row: list[Any] = [_spec_cell({"spec": spec, "variant": variant}, variants)]
        if "planner" not in fixed:
            row.append(planner)
        row += [f"{len(ok)}/{len(rs)}",
                _mean_std([r["cycle_mean_s"] for r in ran], 1e3),
                _mean_std([r["cycle_max_s"] for r in ran], 1e3),
                _mean_std([r["path_length_m"] for r in ok], digits=2),
                _short(float(np.mean([r["completion_time_s"] for r in ok]))) if ok else "-"]
        t.add_row(*row)
    return t


def print_failures(records: Sequence[Record]) -> None:
    """One line per failed trial with its reason (the table has no room for reasons)."""
    for r in records:
        if not r["success"]:
            console.print(Text(f"trial {r.get('trial', '-')} {r['spec']} "
                               f"{r.get('variant', '-')} {r['planner']} seed {r['seed']}: "
                               f"{r['reason']}", style="yellow"), soft_wrap=False)


def print_collisions(records: Sequence[Record]) -> None:
    """One line per trial that touched something or came closest (worlds that measure it)."""
    for r in records:
        if r.get("contacts"):
            console.print(Text(f"trial {r.get('trial', '-')} {r['spec']} seed {r['seed']}: "
                               f"{r['contacts']} cycles with contact, deepest "
                               f"{1e3 * (r.get('max_penetration_m') or 0.0):.1f} mm "
                               f"({r.get('deepest_contact')})", style="yellow"))
    clear = [r for r in records if r.get("min_clearance_m") is not None]
    if clear:
        c = min(clear, key=lambda r: r["min_clearance_m"])
        console.print(f"closest approach between agents: {1e3 * c['min_clearance_m']:.1f} mm "
                      f"({c.get('closest_bodies')}, {c['spec']} seed {c['seed']})")


@contextlib.contextmanager
def progress_bar(total: int, what: str, enabled: bool = True
                 ) -> Iterator[Callable[[str], None]]:
    """A rich progress bar with an ETA on the terminal; yields ``advance(description)``.

    Disabled (and a no-op) when ``enabled`` is false or stdout is not a terminal."""
    if not enabled or not console.is_terminal or total <= 0:
        yield lambda _description="": None
        return
    progress = Progress(TextColumn("{task.description}"), BarColumn(bar_width=24),
                        MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("eta"),
                        TimeRemainingColumn(), console=console, transient=True)
    with progress:
        task = progress.add_task(what, total=total)

        def advance(description: str = "") -> None:
            progress.update(task, advance=1, description=description or what)

        yield advance


def robots_table(rows: Sequence[Any], title: str) -> Table:
    """``gocmpc check-robots``: one row per arm (:class:`~gocmpc.backends.ur5e.check.ArmStatus`)."""
    t = _table(title, "conn: connected; tcp: TCP position in the world (m); ws: inside its "
                      "workspace box")
    for head in ("arm", "ip", "conn", "robot", "safety", "tcp x, y, z", "ws"):
        t.add_column(head, no_wrap=head != "arm")
    t.add_column("error", overflow="fold")
    for r in rows:
        tcp = " ".join(f"{v:6.3f}" for v in r.tcp_world[:3]) if r.tcp_world else "-"
        ws = "-" if r.inside_workspace is None else ("yes" if r.inside_workspace else "no")
        t.add_row(Text(r.name), r.ip, "yes" if r.connected else "no", r.robot_mode or "-",
                  r.safety_mode or "-", tcp, ws, Text(r.error or ""))
    return t
