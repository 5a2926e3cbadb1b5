"""The live terminal view of ``gocmpc run``: the graph's nodes (done / active / pending), the
current assignment, cycle times, a progress bar of completed nodes, the unplanned contacts
so far (in a world that reports them) and the latest events.

A node is *done* when the controller no longer lists it as remaining, *active* when it is
remaining and every node before it is done (an agent is working towards it), *pending*
otherwise. The view is a rich renderable updated once per cycle from the cycle's record and
redrawn by :class:`rich.live.Live` at its own rate.
"""

from __future__ import annotations

from collections import deque

from rich.console import Group
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

from gocmpc.ir.goc import Goc
from gocmpc.mpc.events import SHOWN_LIVE
from gocmpc.mpc.interface import CollisionSummary

MARKS = {"done": ("✔", "green"), "active": ("▶", "yellow bold"), "pending": ("·", "dim")}


class LiveView:
    """Rich renderable of a running episode; call :meth:`update` every cycle."""

    def __init__(self, goc: Goc, world: str):
        self.goc = goc
        self.world = world
        self.steps: dict[str, list[str]] = {}
        for n in goc.graph.nodes:  # insertion order: the plan's order
            self.steps.setdefault(goc.node(n).step, []).append(n)
        self.remaining = frozenset(goc.graph.nodes)
        self.assignment: dict[str, str] = {}
        self.time = 0.0
        self.cycles = 0
        self.last_ms = 0.0
        self.max_ms = 0.0
        self.sum_ms = 0.0
        self.keypoint_ms = 0.0
        self.events: deque[str] = deque(maxlen=6)
        self.reports: list = []  # CollisionReport of every cycle, if the world measures them

    def update(self, obs, result) -> None:
        """Take one cycle: ``obs`` (Observation) and ``result`` (CycleResult)."""
        self.time = obs.time
        self.cycles += 1
        self.remaining = result.remaining
        self.assignment = dict(result.assignment)
        self.last_ms = 1e3 * result.times.get("total", 0.0)
        self.max_ms = max(self.max_ms, self.last_ms)
        self.sum_ms += self.last_ms
        self.keypoint_ms = 1e3 * obs.extraction_time
        if obs.collisions is not None:
            self.reports.append(obs.collisions)
        for e in result.events:
            if e.kind in SHOWN_LIVE:
                who = e.agent or ""
                self.events.append(f"{obs.time:7.2f}s {e.kind:<14} {e.node or ''} {who} "
                                   f"{e.detail}".rstrip())

    def state(self, node: str) -> str:
        if node not in self.remaining:
            return "done"
        if all(p not in self.remaining for p in self.goc.graph.predecessors(node)):
            return "active"
        return "pending"

    def __rich__(self) -> Group:
        nodes = Table(show_header=True, header_style="bold", box=None, padding=(0, 1))
        nodes.add_column("step")
        nodes.add_column("agent")
        nodes.add_column("stages")
        for step, members in self.steps.items():
            stages = Text()
            for n in members:
                mark, style = MARKS[self.state(n)]
                stages.append(f"{mark} {self.goc.node(n).stage}  ", style=style)
            agents = {a.resolve(self.assignment) if not a.slot or a.name in self.assignment
                      else a.name for a in self.goc.node(members[0]).agents}
            nodes.add_row(step, ",".join(sorted(agents)), stages)
        total = len(self.goc.graph)
        done = total - len(self.remaining)
        bar = Table.grid(padding=(0, 1))
        bar.add_row(ProgressBar(total=total, completed=done, width=40),
                    Text(f"{done}/{total} nodes"))
        mean = self.sum_ms / self.cycles if self.cycles else 0.0
        info = Text(f"{self.goc.name} on {self.world}   t = {self.time:6.2f} s   "
                    f"cycle {self.last_ms:6.1f} ms (mean {mean:.1f}, max {self.max_ms:.1f})   "
                    f"keypoints {self.keypoint_ms:.1f} ms", style="bold")
        assignment = Text("assignment: " + (", ".join(
            f"{s} → {a}" for s, a in sorted(self.assignment.items())) or "-"))
        events = Text("\n".join(self.events), style="dim")
        parts = [info, bar, nodes, assignment]
        if self.reports:
            parts.append(self._collisions())
        return Group(*parts, events)

    def _collisions(self) -> Text:
        c = CollisionSummary.of(self.reports)
        now = self.reports[-1]
        clear = f"{now.min_clearance * 1e3:.0f} mm" if now.min_clearance is not None else "-"
        text = f"contacts: {c.contacts} cycles"
        if c.deepest is not None:
            text += f", deepest {c.max_penetration * 1e3:.1f} mm ({c.deepest})"
        style = "red" if c.contacts else ""
        return Text(f"{text}   arm clearance now {clear}", style=style)
