"""Behaviour of the GoC-MPC cycle in the kinematic world, and of the assignment search."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.ir.goc import Disturbance
from gocmpc.mpc.assignment import AssignmentProblem, candidates
from gocmpc.mpc.controller import Controller
from gocmpc.mpc.interface import Observation
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import load_spec

SPECS = Path(__file__).resolve().parents[2] / "specs"


@pytest.fixture(scope="module")
def stacking():
    return compile_spec(load_spec(SPECS / "block_stacking.yaml"))


@pytest.fixture(scope="module")
def shared(stacking):
    """Block stacking with a makespan weight (the default since session 12, set here all the
    same): seed 0 then gives blocks to both arms (the behaviour tests below need two arms at
    work)."""
    assignment = dataclasses.replace(stacking.settings.assignment, makespan=1.0)
    return dataclasses.replace(
        stacking, settings=dataclasses.replace(stacking.settings, assignment=assignment))


@pytest.fixture(scope="module")
def cloth():
    return compile_spec(load_spec(SPECS / "cloth_folding.yaml"))


@pytest.mark.slow
def test_block_stacking_succeeds_and_a_makespan_weight_shares_the_work(stacking, shared,
                                                                    kinematic_episode):
    # seed 0: the shortest total path alone (makespan 0, the paper's cost) gives all three
    # blocks to the left arm
    alone = dataclasses.replace(stacking.settings.assignment, makespan=0.0)
    paper = dataclasses.replace(stacking,
                                settings=dataclasses.replace(stacking.settings, assignment=alone))
    r = run_episode(paper, KinematicWorld(), seed=0, time_limit=60)
    assert r.success, r.reason
    done = [e for e in r.events if e.kind == "complete"]
    assert len(done) == len(stacking.graph)
    assert all(np.isfinite(r.cycle_times))
    # `shared` is the spec as written, whose run tests/mpc/test_task_families.py checks too
    assert shared.settings == stacking.settings
    _, s = kinematic_episode(SPECS / "block_stacking.yaml", 0)
    assert s.success, s.reason
    assert {e.agent for e in s.events if e.kind == "complete"} == {"left", "right"}
    assert s.completion_time < r.completion_time  # sharing finishes sooner
    assert s.path_length > r.path_length  # and walks more


def test_cloth_fold_nodes_complete_for_both_agents_at_once(kinematic_episode):
    _, r = kinematic_episode(SPECS / "cloth_folding.yaml", 1)
    assert r.success, r.reason
    done = [e for e in r.events if e.kind == "complete"]
    assert [e.node for e in done] == ["fold.grasp", "fold.lift", "fold.lay"]
    assert all(e.agent == "left,right" for e in done)


def test_a_disturbance_is_recorded_when_it_hits_the_world(stacking):
    """A fired disturbance is an event (in log.jsonl and the printed run), with its kind,
    target and amount, at the time it hit: a user sees what was done to the scene."""
    push = Disturbance("push", "green", 0.3, None, 0.0, (0.05, 0.0, 0.0), None)
    late = Disturbance("push", "blue", 50.0, None, 0.0, (0.0, 0.05, 0.0), None)
    r = run_episode(stacking, KinematicWorld(), seed=0, time_limit=0.6,
                    extra_disturbances=(push, late))
    (fired,) = [e for e in r.events if e.kind == "disturbance"]
    assert fired.detail == "push green by [0.05, 0.0, 0.0] m"
    assert 0.3 <= fired.time < 0.3 + 2 * stacking.settings.dt
    # a knock's delta is the velocity PyBullet throws at, not a displacement
    knock = Disturbance("knock", "green", 0.3, None, 0.0, (-0.8, 0.0, 0.2), None)
    r = run_episode(stacking, KinematicWorld(), seed=0, time_limit=0.6,
                    extra_disturbances=(knock,))
    (fired,) = [e for e in r.events if e.kind == "disturbance"]
    assert fired.detail == "knock green at [-0.8, 0.0, 0.2] m/s"


@pytest.mark.slow
def test_knocked_block_reopens_only_that_arms_grasp(shared):
    knock = Disturbance("knock", "red", None, ("grasp", "red"), 0.5, None, None)
    r = run_episode(shared, KinematicWorld(), seed=0, time_limit=80,
                    extra_disturbances=(knock,))
    assert r.success, r.reason
    reopened = [e for e in r.events if e.kind == "reopen"]
    assert reopened and all(e.node == "red_on_blue.grasp" for e in reopened)
    # the broken relation with the step's arguments (stack's `holding(?a, o)`)
    assert reopened[0].detail == "edge red_on_blue.grasp->red_on_blue.carry: holding(?r, red) " \
                                 "(red.center)"
    grasps = [e for e in r.events if e.kind == "grasp" and e.detail == "red"]
    assert len(grasps) >= 2  # grasped, knocked out, grasped again
    # the other arm was not sent back: none of its nodes re-opened, and it went on working
    holder = grasps[0].agent
    after = [e for e in r.events if e.kind == "complete" and e.time >= reopened[0].time
             and e.agent != holder]
    assert after


@pytest.mark.slow
def test_disabled_agent_work_is_taken_over(shared):
    # Disabled as it sets off towards red. (Disabled later, at 0.5 s, its frozen arm stands
    # over the blocks the other arm must reach, whose whole-body clearance keeps it out: the
    # run then ends with the stall diagnosis, as a real cell would stop.)
    disable = Disturbance("disable", "right", 0.15, None, 0.0, None, None)
    r = run_episode(shared, KinematicWorld(), seed=0, time_limit=60,
                    extra_disturbances=(disable,))
    assert r.success, r.reason  # every block is within the left arm's reach in seed 0
    assert any(e.kind == "disabled" and e.agent == "right" for e in r.events)
    first = {e.detail: e.agent for e in r.events if e.kind == "assign" and e.time < 0.15}
    taken = [s for s, a in first.items() if a == "right"]
    assert taken  # right had work when it was disabled
    later = {e.detail: e.agent for e in r.events if e.kind == "assign" and e.time >= 0.15}
    assert all(later.get(s) == "left" for s in taken)
    late = [e for e in r.events if e.kind == "complete" and e.time > 1.0]
    assert late and all(e.agent == "left" for e in late)


ONE_BLOCK = """
task: one_block
agents:
  left:  {kind: point, base: [0.0, -0.5, 0.0], start: [0.3, -0.35, 0.3]}
  right: {kind: point, base: [0.0, 0.5, 0.0], start: [0.3, 0.35, 0.3]}
objects:
  red: {position: [0.4, -0.3, 0.025]}
plan:
  - {id: move, action: pick_place, args: ['?x', red, [0.4, 0.0, 0.025]]}
"""


def test_assignment_flips_when_the_object_moves_to_the_other_side():
    from gocmpc.spec.loader import parse_spec_text

    goc = compile_spec(parse_spec_text(ONE_BLOCK, "one_block.yaml", "yaml"))
    w = KinematicWorld()
    obs = w.start(goc.sample_scene(0))
    c = Controller(goc)
    assert c.step(obs).assignment == {"?x": "left"}
    moved = {k: v + np.array([0.0, 0.6, 0.0]) for k, v in obs.keypoints.items()}
    seen = [c.step(Observation(obs.time, obs.agents, moved)).assignment for _ in range(12)]
    assert seen[-1] == {"?x": "right"}


def test_candidates_respect_distinct_agents(cloth):
    nodes = frozenset(cloth.nodes)
    problem = AssignmentProblem(
        cloth, nodes, ("?a", "?b"), {}, {s.id: s.eligible for s in cloth.subtasks},
        {n: np.array([0.45, 0.0, 0.0]) for n in nodes},
        {"left": np.array([0.3, -0.35, 0.3]), "right": np.array([0.3, 0.35, 0.3])})
    cands = candidates(problem, None, 4)
    assert cands and all(a["?a"] != a["?b"] for a in cands)


def test_hysteresis_keeps_incumbent_on_tiny_change(stacking):
    w = KinematicWorld()
    obs = w.start(stacking.sample_scene(0))
    c = Controller(stacking)
    first = c.step(obs).assignment
    nudged = Observation(obs.time, obs.agents,
                         {k: v + 1e-4 for k, v in obs.keypoints.items()})
    for _ in range(12):  # crosses a reassessment period
        assert c.step(nudged).assignment == first


def test_infeasible_cycle_sends_finite_commands(stacking):
    w = KinematicWorld()
    obs = w.start(stacking.sample_scene(0))
    # no estimator: it would (rightly) ignore one frame of keypoints 5 m away as an outlier
    c = Controller(stacking, estimation=None)
    c.step(obs)
    far = {k: v + np.array([5.0, 0.0, 0.0]) for k, v in obs.keypoints.items()}  # out of reach
    bad = Observation(obs.time + 0.05, obs.agents, far)
    r = c.step(bad)
    assert any(e.kind == "solver_failure" for e in r.events)
    for cmd in r.commands.values():
        assert np.all(np.isfinite(cmd.positions)) and np.all(np.isfinite(cmd.angles))
    back = c.step(Observation(obs.time + 0.1, obs.agents, obs.keypoints))
    assert back.waypoint_status is not None and back.waypoint_status.usable


def test_violation_of_holding_uses_grasp_offset(stacking):
    w = KinematicWorld()
    obs = w.start(stacking.sample_scene(0))
    c = Controller(stacking)
    c.step(obs)
    agent = "left"
    st = obs.agents[agent]
    c.gripper[agent] = True
    from gocmpc.mpc.controller import _Hold

    c.holds["red.center"] = _Hold(agent, np.array([0.0, 0.0, -0.01]))
    hold = next(cn for e in stacking.graph.edges for cn in stacking.edge(*e).path
                if cn.kind == "holding" and "red.center" in cn.keypoints)
    c.assignment[hold.agent.name] = agent
    kp = dict(obs.keypoints)
    kp["red.center"] = st.position + np.array([0.0, 0.0, -0.01])
    ok = Observation(obs.time, obs.agents, kp)
    c.keypoints.update(kp)
    assert c.violation(hold, ok) <= 0.0
    moved = dict(kp)
    moved["red.center"] = st.position + np.array([0.1, 0.0, -0.01])
    c.keypoints.update(moved)
    assert c.violation(hold, Observation(obs.time, obs.agents, moved)) > 0.0


@pytest.mark.slow
def test_a_block_knocked_out_after_its_carry_is_fetched_again_before_the_put(shared):
    # knocked out once the carry stage is done: the grasp re-opens and so does the carry
    # after it, so the arm fetches the block before it goes on to the put (before, only the
    # grasp re-opened, nothing ordered it before the put, and the arm stood at the put with
    # an empty gripper)
    knock = Disturbance("knock", "red", None, ("grasp", "red"), 1.2, None, None)
    r = run_episode(shared, KinematicWorld(), seed=0, time_limit=80,
                    extra_disturbances=(knock,))
    assert r.success, r.reason
    reopened = {e.node for e in r.events if e.kind == "reopen"}
    assert reopened == {"red_on_blue.grasp", "red_on_blue.carry"}
    grasps = [e.time for e in r.events if e.kind == "grasp" and e.detail == "red"]
    puts = [e.time for e in r.events if e.kind == "complete" and e.node == "red_on_blue.put"]
    assert len(grasps) == 2 and puts[0] > grasps[1]


def test_a_hold_must_look_broken_on_consecutive_cycles_to_reopen_its_grasp(stacking):
    """Hysteresis: one or two estimates out of the hand (noise) re-open nothing; the
    estimator's ``confirm`` cycles in a row do; without an estimator the first one does."""
    from gocmpc.mpc.controller import _Hold

    w = KinematicWorld()
    obs = w.start(stacking.sample_scene(0))
    hold = next(cn for cn in stacking.edge("red_on_blue.grasp", "red_on_blue.carry").path
                if cn.kind == "holding")
    agent = "left"
    pos = obs.agents[agent].position

    def grasped(c: Controller) -> Controller:
        c.remaining.discard("red_on_blue.grasp")
        c.assignment[hold.agent.name] = agent
        c.gripper[agent] = True
        c.holds["red.center"] = _Hold(agent, np.zeros(3))
        return c

    def cycle(c: Controller, out: bool) -> bool:
        c.keypoints["red.center"] = pos + ([0.1, 0.0, 0.0] if out else [0.0, 0.0, 0.0])
        events: list = []
        c._backtrack(obs, events)
        return any(e.kind == "reopen" and e.node == "red_on_blue.grasp" for e in events)

    c = grasped(Controller(stacking))
    assert c.settings is not None and c._persist == 3
    assert [cycle(c, out) for out in (True, True, False, True, True)] == [False] * 5
    assert cycle(c, True)  # the third in a row
    assert "red_on_blue.grasp" in c.remaining and "red.center" not in c.holds
    raw = grasped(Controller(stacking, estimation=None))
    assert cycle(raw, True)


def _parked_give_way(wants_to_move: bool):
    """A controller whose right arm gives way to left at ``move.approach`` from its own start
    pose, both standing still and touching at the collision margin; ``_give_way`` run for
    ``yielding.after`` cycles. Left's reference still leads somewhere, or not."""
    from gocmpc.problem.collision import Clearance
    from gocmpc.spec.loader import parse_spec_text

    goc = compile_spec(parse_spec_text(ONE_BLOCK, "one_block.yaml", "yaml"))
    obs = KinematicWorld().start(goc.sample_scene(0))
    c = Controller(goc)
    assert c.step(obs).assignment == {"?x": "left"}
    names = goc.agent_names
    x0 = np.array([[*obs.agents[a].position, *obs.agents[a].angles] for a in names])
    still = Observation(obs.time, {a: dataclasses.replace(s, velocity=np.zeros(3))
                                   for a, s in obs.agents.items()}, obs.keypoints)
    c._yielding["right"] = ("left", "move.approach", obs.time)
    c.clearance = Clearance({(0, 1): c.settings.collision.margin})
    for _ in range(c.settings.yielding.after):
        ref = np.repeat(x0[:, None, :], c.settings.horizon.steps, axis=1)
        if wants_to_move:
            ref[names.index("left"), -1, :3] += [0.0, 0.1, 0.0]
        c._give_way(still, x0, ref)
    return c


def test_a_give_way_from_a_start_pose_that_still_blocks_hands_the_subtask_on():
    """The parked arm's start pose is in the way itself (11 blocks / 4 arms, seed 1): waiting
    longer cannot help, so the blocked arm is taken off the subtask and the task level
    chooses again - the parked arm stops giving way."""
    c = _parked_give_way(wants_to_move=True)
    assert "right" not in c._yielding
    assert c._barred == {"?x": {"left"}}
    assert [e.kind for e in c._pending] == ["reassign"]


def test_a_give_way_to_an_agent_that_waits_for_something_else_ends():
    """The arm given way to stands still with nothing to move to (it waits, perhaps for the
    parked one): the give-way ends, without a reassignment, so both do not stand until the
    run stalls (11 blocks / 4 arms, seed 2)."""
    c = _parked_give_way(wants_to_move=False)
    assert "right" not in c._yielding
    assert c._barred == {} and c._pending == []


def test_a_braking_plan_is_an_event_not_a_log_line(stacking, monkeypatch, caplog):
    # A horizon QP with no answer, even relaxed: the arms brake, the run's events say so
    # (gocmpc run prints them), and nothing goes to the log's warnings (stderr).
    from gocmpc.solvers import horizon
    from gocmpc.solvers.status import SolveStatus

    monkeypatch.setattr(horizon.HorizonProblem, "_solve_decomposed",
                        lambda self, data: (data.free, SolveStatus.FAILED, 0, 0))
    w = KinematicWorld()
    obs = w.start(stacking.sample_scene(0))
    c = Controller(stacking, estimation=None)
    with caplog.at_level("WARNING"):
        r = c.step(obs)
    assert r.horizon_status is SolveStatus.FAILED
    assert [e.detail for e in r.events if e.kind == "solver_failure"] == [
        "horizon QP: no plan within the limits, even relaxed; the arms brake"]
    assert not [rec for rec in caplog.records if rec.name.startswith("gocmpc.solvers")]
    for cmd in r.commands.values():
        assert np.all(np.isfinite(cmd.positions))


BOUND_AND_FREE = """
task: bound_and_free
agents:
  left:  {kind: point, base: [0.0, -0.5, 0.0], start: [0.3, -0.35, 0.3]}
  right: {kind: point, base: [0.0, 0.5, 0.0], start: [0.3, 0.35, 0.3]}
objects:
  red: {position: [0.4, 0.3, 0.025]}
  blue: {position: [0.4, 0.2, 0.025]}
  green: {position: [0.4, -0.3, 0.025]}
plan:
  - {id: mine, action: pick_place, args: [right, red, [0.4, 0.1, 0.025]]}
  - {id: only, action: pick_place, args: ['?o', blue, [0.5, 0.1, 0.025]], agents: [right]}
  - {id: either, action: pick_place, args: ['?e', green, [0.4, 0.0, 0.025]]}
order:
  - mine.retreat < either.approach
"""


def test_a_disabled_agents_own_stages_are_abandoned_not_left_to_wait_for():
    from gocmpc.spec.loader import parse_spec_text

    goc = compile_spec(parse_spec_text(BOUND_AND_FREE, "bound.yaml", "yaml"))
    obs = KinematicWorld().start(goc.sample_scene(0))
    c = Controller(goc)
    c.step(obs)
    off = dict(obs.agents)
    off["right"] = dataclasses.replace(off["right"], enabled=False)
    events = c.step(Observation(obs.time + 0.05, off, obs.keypoints)).events
    # right's step bound by name, and the subtask only right may do, are dropped (the order
    # on mine.retreat no longer holds either.approach back); the free subtask is not
    mine = {n for n in goc.nodes if n.startswith(("mine.", "only."))}
    assert mine & c.remaining == set()
    assert {e.node for e in events if e.kind == "abandon"} == mine
    assert all(e.agent == "right" for e in events if e.kind == "abandon")
    assert {n for n in goc.nodes if n.startswith("either.")} <= c.remaining
    assert c.assignment["?e"] == "left" or c.step(
        Observation(obs.time + 0.1, off, obs.keypoints)).assignment["?e"] == "left"


def test_an_approach_left_to_give_way_is_done_again_once_the_way_is_clear():
    from types import SimpleNamespace

    from gocmpc.mpc.events import Event, EventKind
    from gocmpc.spec.loader import parse_spec_text

    goc = compile_spec(parse_spec_text(ONE_BLOCK, "one_block.yaml", "yaml"))
    obs = KinematicWorld().start(goc.sample_scene(0))
    c = Controller(goc)
    c.step(obs)
    agent = c.assignment["?x"]
    # its approach done, the agent gives way (to its start, where it stands now): coming back
    # it must not go straight down from there to the grasp
    c.remaining.discard("move.approach")
    c._awaiting = {agent: {"move.approach"}}
    wp = SimpleNamespace(sequences={agent: ["move.grasp", "move.carry"]})
    c._yielding = {agent: ("other", "elsewhere", obs.time)}
    events = [Event(obs.time, EventKind.YIELD, "elsewhere", agent, "gives way to other")]
    c._left_behind(wp, obs, events)
    assert "move.approach" not in c.remaining  # not while it still gives way
    c._yielding = {}
    events = []
    c._left_behind(wp, obs, events)
    assert "move.approach" in c.remaining
    assert [(e.kind, e.node) for e in events] == [(EventKind.REOPEN, "move.approach")]
