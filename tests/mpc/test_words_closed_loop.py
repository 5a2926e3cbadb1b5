"""The new words of issue 15 at work in the kinematic world: two stages of different steps
reached together (``order: a = b``), ``distinct`` agents where the search would pick one, a
stage that aims the tool axis, and a failed success test that names its relations."""

from __future__ import annotations

import numpy as np
import pytest

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.geometry.ur5e import tool_rotation
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.controller import Controller
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import parse_spec_text

pytestmark = pytest.mark.slow

HEAD = """\
task: words
agents:
  left:  {kind: point, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: point, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
"""


def compile_text(text: str):
    return compile_spec(parse_spec_text(text, "w.yaml", "yaml"), sources={"w.yaml": text})


def completions(result) -> dict[str, tuple[float, str]]:
    return {e.node: (e.time, e.agent) for e in result.events if e.kind == "complete"}


def test_order_equals_completes_both_stages_in_one_cycle():
    text = HEAD + """\
objects:
  red:  {position: [0.40, -0.25, 0.025]}
  blue: {position: [0.25, 0.35, 0.025]}
  bin:  {size: [0.15, 0.3, 0.01], position: [0.50, 0.0, 0.005], fixed: true}
plan:
  - {id: r, action: pick_place, args: ['?a', red, 'bin.center + [0, -0.1, 0.03]']}
  - {id: b, action: pick_place, args: ['?b', blue, 'bin.center + [0, 0.1, 0.03]']}
order:
  - r.put = b.put
success:
  - near(red.center, bin.center + [0, -0.1, 0.03], 0.02)
  - near(blue.center, bin.center + [0, 0.1, 0.03], 0.02)
"""
    goc = compile_text(text)
    r = run_episode(goc, KinematicWorld(), seed=0, time_limit=30)
    assert r.success, r.reason
    done = completions(r)
    # both puts in the same cycle, by the two arms (the '=' makes them different agents)
    assert done["r.put"][0] == done["b.put"][0]
    assert {done["r.put"][1], done["b.put"][1]} == {"left", "right"}
    # the sequence baseline keeps the two stages in one place of its total order
    seq = run_episode(goc, KinematicWorld(), seed=0, time_limit=40, planner="sequence")
    assert seq.success, seq.reason
    assert completions(seq)["r.put"][0] == completions(seq)["b.put"][0]
    # without the "=" red, nearer its spot, is put down cycles before blue
    free = run_episode(compile_text(text.replace("order:\n  - r.put = b.put\n", "")),
                       KinematicWorld(), seed=0, time_limit=30)
    assert free.success, free.reason
    assert completions(free)["b.put"][0] - completions(free)["r.put"][0] > 3 * goc.settings.dt


DISTINCT = HEAD + """\
objects:
  red:  {position: [0.35, -0.25, 0.025]}
  blue: {position: [0.45, -0.15, 0.025]}
plan:
  - {id: r, action: pick_place, args: ['?a', red, [0.30, -0.10, 0.025]]}
  - {id: b, action: pick_place, args: ['?b', blue, [0.45, 0.05, 0.025]]}
success:
  - near(red.center, [0.30, -0.10, 0.025], 0.02)
  - near(blue.center, [0.45, 0.05, 0.025], 0.02)
settings: {weights: {makespan: 0}}
"""


def test_distinct_gives_the_steps_to_two_agents_where_the_search_picks_one():
    plain = compile_text(DISTINCT)
    world = KinematicWorld()
    obs = world.start(plain.sample_scene(0))
    c = Controller(plain)
    c.prepare(obs)
    # on the total path alone (makespan 0) both blocks go to the arm on their side
    assert c.assignment["?a"] == c.assignment["?b"] == "left"
    goc = compile_text(DISTINCT + "distinct: ['?a', '?b']\n")
    r = run_episode(goc, KinematicWorld(), seed=0, time_limit=40)
    assert r.success, r.reason
    done = completions(r)
    assert done["r.put"][1] != done["b.put"][1]
    assert {e.agent for e in r.events if e.kind == "assign"} == {"left", "right"}


def test_a_stage_aims_the_tool_axis():
    text = """\
task: aim
agents:
  left: {kind: point, dof: pose, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
actions:
  - name: point_along
    params: ['?a: agent', 'where: vector', 'axis: vector']
    stages:
      - name: aim
        agents: ['?a']
        waypoint: ['at(?a.ee, where)', 'align(?a.z_axis, axis, 0.05)']
plan:
  - {id: p, action: point_along, args: [left, [0.3, -0.2, 0.3], [0.0, 0.7071, -0.7071]]}
success:
  - align(left.z_axis, [0.0, 0.7071, -0.7071], 0.05)
"""
    world = KinematicWorld()
    r = run_episode(compile_text(text), world, seed=0, time_limit=20)
    assert r.success, r.reason
    z = tool_rotation(world.observe().agents["left"].angles)[:, 2]
    angle = float(np.arccos(np.clip(z @ np.array([0.0, 0.7071, -0.7071]) / 0.99999, -1, 1)))
    # align holds within epsilon in its own units, cosines: cos(angle) >= cos(0.05) - 0.02
    assert np.cos(angle) >= np.cos(0.05) - 0.02 - 1e-9
    assert angle < 0.25  # far from the gripper's start, straight down (0.785 rad away)


def test_a_failed_success_test_names_each_failing_relation_at_its_line():
    text = HEAD + """\
objects:
  red:  {position: [0.35, -0.20, 0.025]}
plan:
  - {id: r, action: pick_place, args: [left, red, [0.35, 0.0, 0.025]]}
success:
  - near(red.center, [0.35, 0.0, 0.025], 0.02)
  - height(red.center) >= 0.1
  - near(red.center, [0.35, 0.1, 0.025])
"""
    r = run_episode(compile_text(text), KinematicWorld(), seed=0, time_limit=20)
    assert not r.success
    lines = {f.location: f for f in r.failed_success}
    assert set(lines) == {"w.yaml:11:5", "w.yaml:12:5"}  # not the first, which holds
    height = lines["w.yaml:11:5"]
    assert height.label == "height(red.center) >= 0.1"
    assert 0.05 < height.residual < 0.08 and height.limit == pytest.approx(0.02)
    assert "w.yaml:11:5: error: success `height(red.center) >= 0.1` fails" in r.reason
    summary = r.summary()["success_failures"]
    assert [f["location"] for f in summary] == ["w.yaml:11:5", "w.yaml:12:5"]
    assert all(f["residual"] > f["limit"] for f in summary)
