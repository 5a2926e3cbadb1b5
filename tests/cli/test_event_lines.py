"""The plain ``gocmpc run`` output prints an event that comes back every cycle or two once,
then one line saying how often it came back (a transiently infeasible waypoint problem
printed 14 lines in a row in a user's two-pour task)."""

from __future__ import annotations

from rich.console import Console

from gocmpc.mpc.events import Event, EventKind
from gocmpc_cli.run_commands import _EventPrinter


def _printed(cycles) -> list[str]:
    console = Console(record=True, width=200)
    printer = _EventPrinter(console, window=1.0)
    for now, events in cycles:
        printer.cycle(now, events)
    printer.cycle(None, [])
    return [line for line in console.export_text().splitlines() if line.strip()]


def test_an_event_repeated_within_the_window_is_printed_once_then_counted():
    fail = Event(0.0, EventKind.SOLVER_FAILURE, detail="waypoint problem: no feasible waypoints")
    done = Event(0.0, EventKind.COMPLETE, "a.grasp", "left")
    cycles = [(round(0.05 * k, 2), [fail] if k % 2 == 0 else []) for k in range(20)]
    cycles += [(1.5, [done]), (3.0, [])]
    lines = _printed(cycles)
    assert sum("solver_failure" in line and "came back" not in line for line in lines) == 1
    assert any("came back 9 times, until 0.90 s" in line for line in lines), lines
    assert any("complete" in line and "a.grasp" in line for line in lines)


def test_distinct_events_and_returns_after_the_window_are_each_printed():
    knock = Event(0.0, EventKind.DISTURBANCE, detail="knock red")
    lines = _printed([(0.0, [knock]), (2.0, [knock]), (2.05, []), (5.0, [])])
    assert sum("knock red" in line for line in lines) == 2
    assert not any("came back" in line for line in lines)
