"""The standard library (grammars/std.goc) as a user uses it, closed-loop (issue 15).

Every action runs alone and in a two-arm plan in the kinematic world (seeds 0-1); the
one-stage handover and the two-arm plans also run in PyBullet (tests/backends/
test_pybullet_std.py; more seeds: benchmarks/std_library.py). The tasks are specs/std/*.yaml. Beside them: what "constraints that really hold" means for a run - a
path relation broken beyond its tolerance fails the run (a wipe held 1 cm too high), a badly
released block falls in the kinematic world (a tower that would fall in PyBullet fails here
too), and re-opening a node is bounded (no livelock between completing and re-opening).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import load_spec, parse_spec_text

pytestmark = pytest.mark.slow

SPECS = Path(__file__).resolve().parents[2] / "specs"

ONE_ARM = """
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], dof: pose, start: [0.30, -0.35, 0.30]}
"""
STD = SPECS / "std"
#: specs/std/*.yaml: each std action alone (one arm, or the two a two-agent action needs)
#: and in two-arm plans where another step runs beside it
TASKS = sorted(p.stem for p in STD.glob("*.yaml"))

_GOCS: dict[str, object] = {}


def path_of(name: str) -> Path:
    """specs/std/``name``.yaml, or specs/``name``.yaml."""
    path = STD / f"{name}.yaml"
    return path if path.exists() else SPECS / f"{name}.yaml"


def goc_of(name: str):
    """The compiled task :func:`path_of` ``name``."""
    if name not in _GOCS:
        _GOCS[name] = compile_spec(load_spec(path_of(name)))
    return _GOCS[name]


def completed(r, node: str) -> int:
    return sum(e.kind == "complete" and e.node == node for e in r.events)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("task", [*TASKS, "cloth_folding"])  # cloth_folding: std's fold
def test_std_action_closed_loop_kinematic(task: str, seed: int, kinematic_episode):
    assert len(TASKS) >= 8
    goc, r = kinematic_episode(path_of(task), seed)
    assert r.success, f"{task} seed {seed}: {r.reason}"
    assert r.path_violations == []
    for n in goc.graph.nodes:
        assert completed(r, n) >= 1, n


@pytest.mark.parametrize(("task", "giver", "taker"), [("handover", "left", "right"),
                                                      ("handover_mirrored", "right", "left")])
def test_one_stage_handover_exchanges_in_one_completion(task: str, giver: str, taker: str,
                                                       kinematic_episode):
    """The exchange stage completes once, with the giver's release and the taker's grasp at
    that instant, and the bar never touches the table between them."""
    _, r = kinematic_episode(path_of(task), 0)
    assert r.success, r.reason
    done = [e.time for e in r.events if e.kind == "complete" and e.node == "give.exchange"]
    assert len(done) == 1
    at = done[0]
    assert any(e.kind == "release" and e.agent == giver and e.time == at for e in r.events)
    assert any(e.kind == "grasp" and e.agent == taker and e.time == at for e in r.events)
    assert not any(e.kind == "reopen" for e in r.events)


@pytest.mark.parametrize("task", ["handover", "handover_mirrored"])
def test_handover_in_one_stage_compiles(task: str):
    """The checker orders a stage's releases before its grasps: std's handover is legal."""
    goc = goc_of(task)
    ms = sorted(goc.manipulations, key=lambda m: m.grasp)
    assert [(m.grasp, m.release) for m in ms] == [("give.exchange", "put_down.put"),
                                                   ("give.grasp", "give.exchange")]


# ---------------------------------------------------------------- paths that really hold
WIPE = """
task: wipe
agents:
  arm: {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.40, -0.25, 0.20]}
actions:
  - name: wipe
    params: ['?a: agent', 'from: vector', 'to: vector']
    stages:
      - name: down
        agents: ['?a']
        waypoint: ['at(?a.ee, from)']
      - name: stroke
        agents: ['?a']
        path: ['height(?a.ee) <= 0.03']
        waypoint: ['at(?a.ee, to)']
plan:
  - {id: w, action: wipe, args: [arm, [0.45, -0.25, 0.025], [0.45, 0.15, 0.025]]}
"""


class BumpWorld(KinematicWorld):
    """A kinematic world whose tool cannot go below ``floor`` where ``y`` is in ``band``: a
    stroke across it is held higher than commanded (as PyBullet's tool floor holds a tool
    that carries something)."""

    def __init__(self, floor: float, band: tuple[float, float], **kw):
        super().__init__(**kw)
        self.floor, self.band = floor, band

    def _move(self, name, a, h):
        super()._move(name, a, h)
        if self.band[0] <= a.position[1] <= self.band[1] and a.position[2] < self.floor:
            a.position = np.array([a.position[0], a.position[1], self.floor])


def test_wipe_held_one_cm_too_high_fails():
    """``height(?a.ee) <= 0.03`` on the stroke; a ridge holds the tool at 4 cm over 30 cm of
    the 40 cm stroke (1 cm beyond the bound, under the 2 cm ``epsilon``): the run is done but
    not a success, and its summary names the relation and the edge."""
    goc = compile_spec(parse_spec_text(WIPE, "wipe.yaml", "yaml"))
    r = run_episode(goc, BumpWorld(0.04, (-0.15, 0.14)), seed=0, time_limit=30)
    assert not r.success
    assert "path" in r.reason and "height(?a.ee) <= 0.03" in r.reason
    (v,) = r.path_violations
    assert v["edge"] == "w.down->w.stroke"
    assert v["location"].startswith("wipe.yaml:")
    assert 0.004 < v["worst"] < 0.006  # 1 cm beyond the bound, less the 5 mm slack
    assert r.summary()["path_violations"] == r.path_violations
    # the same stroke on a flat table keeps its path
    ok = run_episode(goc, KinematicWorld(), seed=0, time_limit=30)
    assert ok.success, ok.reason
    assert ok.path_violations == []


def test_path_breach_shorter_than_the_grace_is_kept():
    goc = compile_spec(parse_spec_text(WIPE + "settings: {path_grace: 25.0}\n", "wipe.yaml",
                                       "yaml"))
    r = run_episode(goc, BumpWorld(0.04, (-0.15, 0.14)), seed=0, time_limit=30)
    assert r.success, r.reason


TOWER = ONE_ARM + """
objects:
  blue: {shape: box, size: [0.05, 0.05, 0.05], position: [0.40, 0.0, 0.025]}
  red:  {shape: box, size: [0.05, 0.05, 0.05], position: [0.40, -0.25, 0.025]}
actions:
  - name: stack_off
    doc: std's stack, released shift off the base's centre along x.
    params: ['?a: agent', 'o: object', 'base: object', 'shift: number',
             'height: number = 0.05', 'clearance: number = 0.08']
    stages:
      - {name: approach, agents: ['?a'], waypoint: ['offset(?a.ee, o.center, [0, 0, clearance])']}
      - {name: grasp, agents: ['?a'], waypoint: ['at(?a.ee, o.center)'], grasp: [o]}
      - name: carry
        agents: ['?a']
        path: ['holding(?a, o)']
        waypoint: ['offset(o.center, base.center, [shift, 0, height + clearance])']
      - name: put
        agents: ['?a']
        path: ['holding(?a, o)']
        waypoint: ['offset(o.center, base.center, [shift, 0, height])']
        release: [o]
      - {name: retreat, agents: ['?a'], waypoint: ['offset(?a.ee, o.center, [0, 0, clearance])']}
plan:
  - {id: top, action: stack_off, args: [left, red, blue, SHIFT]}
success:
  - above(red.center, blue.center, 0.04)
"""


@pytest.mark.parametrize(("target", "stands"), [("0.0", True), ("0.04", False)],
                         ids=["centred", "released_off_its_base"])
def test_tower_with_a_badly_released_block_fails_in_the_kinematic_world(target, stands):
    """Released 4 cm off its base's centre (more than half its 5 cm width), red falls to
    the table as it would in PyBullet; centred it rests on blue."""
    goc = compile_spec(parse_spec_text("task: tower\n" + TOWER.replace("SHIFT", target),
                                       "tower.yaml", "yaml"))
    world = KinematicWorld()
    r = run_episode(goc, world, seed=0, time_limit=30)
    assert r.success is stands, r.reason
    assert world.grasps.keypoints["red.center"][2] == pytest.approx(0.075 if stands else 0.025,
                                                             abs=1e-3)


def test_released_block_drops_onto_its_support():
    """A put that completes high (within epsilon) leaves the block resting on what is under
    it, not floating where it was let go."""
    goc = compile_spec(parse_spec_text("task: tower\n" + TOWER.replace(
        "SHIFT", "0.0"), "tower.yaml", "yaml"))
    world = KinematicWorld()
    r = run_episode(goc, world, seed=0, time_limit=30)
    assert r.success, r.reason
    assert world.grasps.keypoints["red.center"][2] - world.grasps.keypoints["blue.center"][2] == \
        pytest.approx(0.05, abs=1e-3)


# ---------------------------------------------------------------- stable progress
DETOUR = """
task: detour
agents:
  arm: {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.40, -0.25, 0.15]}
actions:
  - name: pass
    params: ['?a: agent', 'from: vector', 'to: vector', 'keep_out: vector']
    stages:
      - name: start
        agents: ['?a']
        waypoint: ['at(?a.ee, from)']
      - name: cross
        agents: ['?a']
        path: ['distance(?a.ee, keep_out) >= 0.08']
        waypoint: ['at(?a.ee, to)']
plan:
  - {id: p, action: pass, args: [arm, [0.40, -0.25, 0.15], [0.40, 0.10, 0.15],
                                  [0.42, -0.06, 0.16]]}
settings: {path_grace: 0.0, max_reopens: 3}
"""


def test_reopening_a_node_is_bounded_no_livelock():
    """The straight stroke cuts the keep-out sphere the path relation forbids, so
    every attempt breaks it and re-opens ``start``: at most ``max_reopens`` times, then the
    run finishes and reports the broken relation instead of looping. (An 8 cm sphere: since
    the tracker's rows of a `distance >= R` relation are exact, a 6 cm one is broken by only
    2 cm, too little to re-open the node, and the run fails on the recorded breach alone.)"""
    goc = compile_spec(parse_spec_text(DETOUR, "detour.yaml", "yaml"))
    r = run_episode(goc, KinematicWorld(), seed=0, time_limit=30)
    reopens = [e for e in r.events if e.kind == "reopen" and e.node == "p.start"]
    assert 1 <= len(reopens) <= 3
    assert completed(r, "p.cross") == 1
    assert not r.success
    assert r.completion_time < 30
    assert any("distance(?a.ee, keep_out) >= 0.08" in v["relation"] for v in r.path_violations)


def test_a_left_approach_is_done_again():
    """The arm completes red's approach, must then move blue (the order says so) and comes
    back to red: its approach is done again before the grasp, so the gripper comes down on
    red from above instead of sliding to it at table height."""
    spec = ONE_ARM + """
objects:
  red:  {shape: box, size: [0.05, 0.05, 0.05], position: [0.40, -0.25, 0.025]}
  blue: {shape: box, size: [0.05, 0.05, 0.05], position: [0.45, -0.10, 0.025]}
plan:
  - {id: r, action: pick_place, args: [left, red, [0.33, 0.0, 0.025]]}
  - {id: b, action: pick_place, args: [left, blue, [0.45, 0.05, 0.025]]}
order:
  - r.approach < b.approach
  - b.retreat < r.grasp
success:
  - near(red.center, [0.33, 0.0, 0.025], 0.02)
  - near(blue.center, [0.45, 0.05, 0.025], 0.02)
"""
    goc = compile_spec(parse_spec_text("task: left\n" + spec, "left.yaml", "yaml"))
    r = run_episode(goc, KinematicWorld(), seed=0, time_limit=40)
    assert r.success, r.reason
    assert completed(r, "r.approach") == 2
    (reopen,) = [e for e in r.events if e.kind == "reopen" and e.node == "r.approach"]
    assert "before r.grasp" in reopen.detail
    again = [e.time for e in r.events if e.kind == "complete" and e.node == "r.approach"][1]
    blue_done = next(e.time for e in r.events if e.kind == "complete"
                     and e.node == "b.retreat")
    grasp = next(e.time for e in r.events if e.kind == "complete" and e.node == "r.grasp")
    assert blue_done <= again < grasp


def test_a_left_two_agent_stage_is_done_again():
    """A stage of two agents (the hand-over's ``meet``: the giver holds the bar at the
    meeting point, the taker waits above its grip) that the taker leaves to move a cube (the
    order says so) is done again when the taker comes back: it comes down on the bar from
    above instead of sliding to it sideways, and the giver, still at ``meet``, stays."""
    spec = (STD / "handover.yaml").read_text().replace("""plan:""", """  cube:
    shape: box
    size: [0.05, 0.05, 0.05]
    position: [0.25, 0.40, 0.025]
plan:
  - {id: move, action: pick_place, args: [right, cube, [0.35, 0.45, 0.025]]}""")
    spec = spec.replace("success:", """order:
  - give.meet < move.approach
  - move.retreat < give.exchange
success:
  - near(cube.center, [0.35, 0.45, 0.025], 0.02)""")
    goc = compile_spec(parse_spec_text(spec, "detour.yaml", "yaml"))
    r = run_episode(goc, KinematicWorld(), seed=0, time_limit=60)
    assert r.success, r.reason
    (reopen,) = [e for e in r.events if e.kind == "reopen" and e.node == "give.meet"]
    assert reopen.agent == "right" and "before give.exchange" in reopen.detail
    assert completed(r, "give.meet") == 2
    again = [e.time for e in r.events if e.kind == "complete" and e.node == "give.meet"][1]
    moved = next(e.time for e in r.events if e.kind == "complete" and e.node == "move.retreat")
    exchange = next(e.time for e in r.events if e.kind == "complete"
                    and e.node == "give.exchange")
    assert moved <= again < exchange
