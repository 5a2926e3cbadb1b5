"""Give-ways between two arms that block each other (Controller._give_way), cycle by cycle
on a synthetic deadlock: both arms stand touching at the collision margin, each with a
reference that leads somewhere, and the one let pass never gets its node done. Counted in
cycles of the controller's ``dt``; no episode is run."""

from __future__ import annotations

import dataclasses

import numpy as np

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.controller import Controller
from gocmpc.mpc.interface import Observation
from gocmpc.problem.collision import Clearance
from gocmpc.spec.loader import parse_spec_text

#: each arm has its own block (fixed agents: neither can be taken off its subtask)
TWO_ARMS = """
task: two_arms
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
objects:
  red:  {shape: box, size: [0.05, 0.05, 0.05], position: [0.37, -0.26, 0.025]}
  blue: {shape: box, size: [0.05, 0.05, 0.05], position: [0.37, 0.26, 0.025]}
plan:
  - {id: red_down, action: pick_place, args: [left, red, [0.42, -0.07, 0.025]]}
  - {id: blue_down, action: pick_place, args: [right, blue, [0.42, 0.07, 0.025]]}
"""


def _deadlocked(spec: str = TWO_ARMS):
    """A controller after one cycle, a still observation of both arms at their start poses
    and the stand-still state; both arms' references lead 10 cm on."""
    goc = compile_spec(parse_spec_text(spec, "two_arms.yaml", "yaml"))
    obs = KinematicWorld().start(goc.sample_scene(0))
    c = Controller(goc)
    c.step(obs)
    c._pending.clear()
    names = goc.agent_names
    x0 = np.array([[*obs.agents[a].position, *obs.agents[a].angles] for a in names])
    still = Observation(obs.time, {a: dataclasses.replace(s, velocity=np.zeros(3))
                                   for a, s in obs.agents.items()}, obs.keypoints)
    c.clearance = Clearance({(0, 1): c.settings.collision.margin})
    return c, still, x0


def _cycles(c: Controller, obs: Observation, x0: np.ndarray, n: int,
            done: tuple[str, ...] = (), lead: float = 0.1) -> Observation:
    """``n`` cycles of ``_give_way`` on the deadlock, the clock running on by ``dt``; the
    nodes ``done`` are taken off the remaining ones first; both references end ``lead`` (m)
    from the arms."""
    c.remaining.difference_update(done)
    for _ in range(n):
        ref = np.repeat(x0[:, None, :], c.settings.horizon.steps, axis=1)
        ref[:, -1, 1] += lead
        c._give_way(obs, x0, ref)
        obs = dataclasses.replace(obs, time=obs.time + c.settings.dt)
    return obs


def _yields(c: Controller) -> list[tuple[str, str, str]]:
    return [(e.agent, e.detail, e.node) for e in c._pending if e.kind == "yield"]


def test_an_arm_that_keeps_giving_way_in_vain_is_let_pass_in_turn():
    """Left's node comes first, so right gives way - but left's node never gets done. After
    ``yielding.tries`` such give-ways, and left cannot be taken off its subtask, left gives
    way to right instead (the old order had right park in vain until the time limit). Once
    left's give-ways are as fruitless, the graph's order holds again: no flip-flop per
    encounter."""
    c, obs, x0 = _deadlocked()
    y = c.settings.yielding
    per_give_way = int(np.ceil(y.duration / c.settings.dt)) + 1
    _cycles(c, obs, x0, y.after + 6 * per_give_way)
    order = _yields(c)
    assert len(order) >= 6
    right_first = ("right", "gives way to left", "red_down.approach")
    left_turned = ("left", "gives way to right", "blue_down.approach")
    assert order[:6] == [right_first] * y.tries + [left_turned] * y.tries + [right_first] * 2
    assert c._fruitless[("right", "left", "red_down.approach")] >= y.tries
    assert c._fruitless[("left", "right", "blue_down.approach")] == y.tries


def test_a_turned_give_way_that_helps_keeps_the_turned_order():
    """Right, let pass after its own give-ways were in vain, gets its node done: left's
    give-way ends as having helped, and at the next encounter (right at its next node) left
    gives way again rather than right parking once more in vain."""
    c, obs, x0 = _deadlocked()
    y = c.settings.yielding
    per_give_way = int(np.ceil(y.duration / c.settings.dt)) + 1
    obs = _cycles(c, obs, x0, y.after + y.tries * per_give_way + 1)
    assert _yields(c)[-1] == ("left", "gives way to right", "blue_down.approach")
    obs = _cycles(c, obs, x0, y.after + 1, done=("blue_down.approach",))
    assert c._fruitless.get(("left", "right", "blue_down.approach"), 0) == 0
    assert _yields(c)[-1] == ("left", "gives way to right", "blue_down.grasp")


def test_arms_held_short_of_their_nodes_by_less_than_pending_give_way():
    """Each reference ends 2.1 cm from its arm: more than the 2 cm node tolerance, so
    neither node can complete there, but less than ``yielding.pending`` (3 cm), which the
    blocked test used to ask for (stacking_5x4 seed 4 stood so for 10 s until the stall
    diagnosis). Now the arm of lower priority gives way after ``yielding.after`` cycles."""
    c, obs, x0 = _deadlocked()
    y = c.settings.yielding
    assert y.short < c.settings.epsilon < 0.021 < y.pending
    _cycles(c, obs, x0, y.after - 1, lead=0.021)
    assert _yields(c) == []
    _cycles(c, obs, x0, 1, lead=0.021)
    assert _yields(c) == [("right", "gives way to left", "red_down.approach")]


def test_arms_rocking_against_each_other_without_getting_nearer_give_way():
    """Pressed together on the honest clock, two arms rock at 4-12 cm/s (the separation
    rows of each cycle are made for where they were a latency ago) and neither gets nearer
    to its next node: they are as blocked as standing ones. The speed test alone never saw
    them stand, and neither gave way (stacking_8x4 seed 0: three arms rocking at the middle
    tower for 12 s, then two sliding along each other until the time limit); now the one of
    lower priority gives way after ``yielding.after`` cycles."""
    c, obs, x0 = _deadlocked()
    y = c.settings.yielding
    speeds = [0.04, 0.12, 0.08]  # every one above still_speed
    for n in range(y.after):
        rocking = Observation(obs.time, {a: dataclasses.replace(
            s, velocity=np.array([0.0, 0.0, speeds[n % 3] * (-1) ** n]))
            for a, s in obs.agents.items()}, obs.keypoints)
        assert min(speeds) > y.still_speed
        obs = _cycles(c, rocking, x0, 1)
        assert _yields(c) == ([] if n < y.after - 1 else
                              [("right", "gives way to left", "red_down.approach")])


def test_arms_touching_but_getting_nearer_their_nodes_do_not_give_way():
    """Two touching arms that move on and come nearer their nodes, however slowly (a third
    of ``yielding.progress`` a cycle), are not held: no give-way, as before."""
    c, obs, x0 = _deadlocked()
    y = c.settings.yielding
    moving = Observation(obs.time, {a: dataclasses.replace(s, velocity=np.array([0, 0, 0.1]))
                                    for a, s in obs.agents.items()}, obs.keypoints)
    wp = c._last_wp.waypoints
    step = np.zeros_like(x0)
    for i, a in enumerate(c.goc.agent_names):
        to = np.asarray(wp[(c._next_node(a), a)], float)[:3] - x0[i, :3]
        step[i, :3] = to / np.linalg.norm(to) * y.progress / 3
    for n in range(4 * y.after):
        obs = _cycles(c, moving, x0 + n * step, 1)
    assert _yields(c) == []


#: one block between the arms that either may put down: the tracker can take one off it
EITHER_ARM = """
task: either_arm
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
objects:
  red:  {shape: box, size: [0.05, 0.05, 0.05], position: [0.37, -0.05, 0.025]}
plan:
  - {id: red_down, action: pick_place, args: ["?a", red, [0.42, 0.05, 0.025]]}
"""


def test_an_agent_the_tracker_takes_off_a_subtask_is_off_it_in_the_planners_plans():
    """With the planners beside the tracker (the honest clock), the tracker takes an agent
    off a subtask (``_bar``: its give-ways did not end a deadlock) and the next plan gives
    the subtask to the other agent. The bar stayed in the tracker before: every plan gave the
    subtask back, and the tracker barred the same agent again every ``yielding.after``
    cycles, with neither giving way."""
    goc = compile_spec(parse_spec_text(EITHER_ARM, "either_arm.yaml", "yaml"))
    world = KinematicWorld()
    obs = world.start(goc.sample_scene(0))
    tracker = Controller(goc, external=True)
    planner = Controller(goc)
    planner.prepare(obs)
    plan = planner.plan(tracker.request(obs))
    assert tracker.adopt(plan)
    tracker.step(obs)
    first = plan.assignment["?a"]
    assert tracker._bar(first, "red_down.approach", obs)
    again = planner.plan(tracker.request(world.observe()))
    assert again.assignment["?a"] != first
    assert tracker.adopt(again) and tracker.assignment["?a"] != first


def test_an_idle_arm_rocking_by_its_start_gives_way_to_one_it_holds_up():
    """Left has nothing left to do and rocks by its start pose, touching right, whose node
    it holds up (stacking_8x4 seed 0: idle arm0 by its start, 3 cm from arm1 held under
    block5's approach, for 50 s). Left comes no nearer its start either: it is held like
    right, and gives way (the one with nothing left to do gives way first)."""
    c, obs, x0 = _deadlocked()
    y = c.settings.yielding
    c.remaining.difference_update({n for n in c.remaining if n.startswith("red_down")})
    assert c._next_node("left") is None
    # one cycle more than after: the first one sets left's start as the mark to beat
    for n in range(y.after + 1):
        rocking = Observation(obs.time, {a: dataclasses.replace(
            s, velocity=np.array([0.0, 0.0, 0.08 * (-1) ** n]))
            for a, s in obs.agents.items()}, obs.keypoints)
        obs = _cycles(c, rocking, x0, 1)
    assert _yields(c) == [("left", "gives way to right", "blue_down.approach")]


def test_the_order_is_not_turned_for_an_agent_whose_node_waits_for_the_other():
    """Right's block goes on after left's put (an ``order``): however fruitless right's
    give-ways to left, left never gives way to right, whose approach could not be done
    before left's put (stacking_8x4 seed 1 on the honest clock: arm1 gave way to arm0 at
    block2's carry, which waited for arm1's retreat from block1)."""
    c, obs, x0 = _deadlocked(TWO_ARMS + "order:\n  - red_down.put < blue_down.approach\n")
    y = c.settings.yielding
    per_give_way = int(np.ceil(y.duration / c.settings.dt)) + 1
    _cycles(c, obs, x0, y.after + 6 * per_give_way)
    order = _yields(c)
    assert len(order) >= 4
    assert set(order) == {("right", "gives way to left", "red_down.approach")}


def test_an_agent_whose_approach_is_done_is_taken_off_its_subtask_by_the_give_ways():
    """The idle arm rocks at its start pose, in the way of the other, whose approach to the
    block between them was done once (its subtask is locked to it) and whose grasp never
    gets done: parking the idle arm where it stands cannot help, and rocking, it never
    counts as standing (no futile give-way). Nothing is in hand, so at the encounter after
    ``yielding.tries`` give-ways the other is taken off the subtask and its approach is to
    be done again by whoever gets it; the lock made that impossible, and the idle arm gave
    way 19 times until the time limit (stacking_11x4 seed 3 on the honest clock)."""
    c, obs, x0 = _deadlocked(EITHER_ARM)
    y = c.settings.yielding
    doer = c.assignment["?a"]
    idle = next(a for a in c.goc.agent_names if a != doer)
    c._last_wp.sequences[idle] = []
    c.remaining.discard("red_down.approach")
    c.locked.add("?a")
    per_give_way = int(np.ceil(y.duration / c.settings.dt)) + 1
    for n in range((y.tries + 1) * (per_give_way + y.after + 1)):
        rocking = Observation(obs.time, {a: dataclasses.replace(
            s, velocity=np.array([0.0, 0.0, 0.08 * (-1) ** n]))
            for a, s in obs.agents.items()}, obs.keypoints)
        obs = _cycles(c, rocking, x0, 1)
    # no planner runs here, so the doer stays assigned: at the encounters that follow it
    # is barred already, with no new event
    kinds = [(e.kind, e.agent, e.node) for e in c._pending if e.kind in ("yield", "reassign")]
    assert kinds[:y.tries + 1] == [("yield", idle, "red_down.grasp")] * y.tries + \
        [("reassign", doer, "red_down.grasp")]
    assert [k for k in kinds if k[0] == "reassign"] == [("reassign", doer, "red_down.grasp")]
    assert "?a" not in c.locked and "red_down.approach" in c.remaining
    assert c._eligible()["?a"] == (idle,)


def test_an_agent_holding_its_block_is_not_taken_off_its_subtask():
    """Once the grasp is done the subtask is under way: no reassign, the lock stays."""
    c, obs, x0 = _deadlocked(EITHER_ARM)
    doer = c.assignment["?a"]
    c.remaining.difference_update({"red_down.approach", "red_down.grasp"})
    c.locked.add("?a")
    assert not c._bar(doer, "red_down.carry", obs)
    assert "?a" in c.locked and c._eligible()["?a"] == ("left", "right")


#: a block only left reaches, though the spec lets either arm put it down
LEFT_ONLY = """
task: left_only
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
objects:
  red:  {shape: box, size: [0.05, 0.05, 0.05], position: [0.45, -0.75, 0.025]}
plan:
  - {id: red_down, action: pick_place, args: ["?a", red, [0.35, -0.65, 0.025]]}
"""


def test_an_agent_taken_off_a_subtask_no_other_can_do_is_put_back_on_it():
    """Left is taken off the block's subtask (its give-ways did not end a deadlock), but
    right cannot reach the block: every plan finds no feasible assignment. After
    ``yielding.bar_plans`` such plans left is put back on it, the next plan finds
    waypoints, and left is not taken off it again (stacking_20x6 seed 3 on the honest
    clock: 20 plans without an assignment ended the run)."""
    goc = compile_spec(parse_spec_text(LEFT_ONLY, "left_only.yaml", "yaml"))
    obs = KinematicWorld().start(goc.sample_scene(0))
    c = Controller(goc)
    r = c.step(obs)
    assert c.assignment["?a"] == "left" and r.waypoint_status.usable
    assert c._bar("left", "red_down.approach", obs)
    failed = 0
    for _ in range(c.settings.yielding.bar_plans + 2):
        r = c.step(obs)
        if not r.waypoint_status or not r.waypoint_status.usable:
            failed += 1
    assert failed == c.settings.yielding.bar_plans
    assert r.waypoint_status.usable and c.assignment["?a"] == "left"
    assert c._eligible()["?a"] == ("left", "right")
    assert not c._bar("left", "red_down.approach", obs)


def test_a_bar_a_plan_found_waypoints_with_stays():
    """Once a plan made with the bar finds waypoints, later failures do not lift it; a plan
    requested before the bar says nothing about it."""
    c, obs, _ = _deadlocked(EITHER_ARM)
    doer = c.assignment["?a"]
    since = c._requests
    assert c._bar(doer, "red_down.approach", obs)
    for _ in range(3):
        c._weigh_bars(True, since, obs.time)
    assert c._on_trial
    c._weigh_bars(False, since + 1, obs.time)
    for _ in range(3):
        c._weigh_bars(True, since + 2, obs.time)
    assert doer in c._barred["?a"] and not c._on_trial
