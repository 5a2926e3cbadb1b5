"""Plans that reach the tracker later than an agent takes for its next leg (planners beside
the tracker on a loaded machine: 0.5-1.5 s old in stacking_8x4 at load 8 on two cores).
Driven cycle by cycle on the kinematic world, with each plan handed over a fixed number of
cycles after its request; counted in cycles, never in wall-clock time."""

from __future__ import annotations

import dataclasses
from collections import deque

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.controller import Controller
from gocmpc.spec.loader import parse_spec_text

#: the block is put 10 cm from where it lies: the carry and the put are short legs
SHORT_MOVE = """
task: short_move
agents:
  arm: {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.35, -0.2, 0.25]}
objects:
  red: {shape: box, size: [0.05, 0.05, 0.05], position: [0.4, -0.1, 0.025]}
plan:
  - {id: red_over, action: pick_place, args: [arm, red, [0.4, 0.0, 0.025]]}
"""


def _cycles_to_done(lag: int, every: int = 4, limit: int = 600) -> int | None:
    """Cycles until the task is done when each plan is followed from ``lag`` cycles after
    the state it was made for (a request every ``every`` cycles); None within ``limit``."""
    goc = compile_spec(parse_spec_text(SHORT_MOVE, "short_move.yaml", "yaml"))
    world = KinematicWorld()
    obs = world.start(goc.sample_scene(0))
    tracker = Controller(goc, external=True)
    planner = Controller(goc)
    planner.prepare(obs)
    assert tracker.adopt(planner.plan(tracker.request(obs)))
    requests: deque = deque()
    dt = goc.settings.dt
    for n in range(limit):
        obs = world.observe()
        result = tracker.step(obs)
        if result.done:
            return n
        world.command({a: dataclasses.replace(c, time=obs.time)
                       for a, c in result.commands.items()})
        if n % every == 0:
            requests.append((n, tracker.request(obs)))
        while requests and n - requests[0][0] >= lag:
            tracker.adopt(planner.plan(requests.popleft()[1]))
        world.advance(dt)
    return None


def test_a_plan_older_than_the_next_leg_still_leads_through_its_node():
    """Plans 0.8 s old when they are followed: past the knot of the arm's next node, the
    reference used to run on towards the one after, and the arm cut the corner below the
    carry, plan after plan, without ever completing it. Now the reference holds at the open
    node and the task gets done, if more slowly than with fresh plans."""
    fresh = _cycles_to_done(lag=1)
    late = _cycles_to_done(lag=16)
    assert fresh is not None
    assert late is not None and late < 2 * fresh
