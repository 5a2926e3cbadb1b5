"""What validate says to the mistakes of trial 15's user, each once, at its own line: a
rigid object grasped by two agents in one stage (refused at the second grasp, with no
release error after it; a cloth's keypoints may be), and no error that only follows from
an earlier one."""

from __future__ import annotations

from pathlib import Path

import pytest

from gocmpc.errors import SpecError
from gocmpc.ir.compile import compile_spec
from gocmpc.spec.loader import parse_spec_text

ROOT = Path(__file__).resolve().parents[2]

BEAM = """\
task: beam
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
objects:
  beam:
    shape: SHAPE
    size: [0.04, 0.40, 0.04]
    position: [0.40, 0.0, 0.02]
    keypoints: {center: [0, 0, 0], end_l: [0, -0.16, 0], end_r: [0, 0.16, 0]}
actions:
  - name: co_carry
    params: ['?a: agent', '?b: agent', 'o: object', 'ka: keypoint', 'kb: keypoint']
    stages:
      - name: grasp
        agents: ['?a', '?b']
        waypoint: ['at(?a.ee, ka)', 'at(?b.ee, kb)']
        grasp: GRASP
      - name: put
        agents: ['?a', '?b']
        waypoint: ['offset(o.center, [0.55, 0, 0.02], [0, 0, 0], 0.01)']
        release: RELEASE
plan:
  - {id: carry, action: co_carry, args: [left, right, beam, beam.end_l, beam.end_r]}
"""


def _beam(grasp: str, release: str, shape: str = "box") -> str:
    return BEAM.replace("GRASP", grasp).replace("RELEASE", release).replace("SHAPE", shape)


def errors(text: str, name: str = "b.yaml") -> list[tuple[str, int, int, str | None]]:
    syntax = "goc" if name.endswith(".goc") else "yaml"
    with pytest.raises(SpecError) as info:
        compile_spec(parse_spec_text(text, name, syntax), sources={name: text})
    return [(d.message, d.span.line, d.span.column, d.hint) for d in info.value.diagnostics]


@pytest.mark.parametrize("release", ["['?a: o', '?b: o']", "['?a: o']", "['?b: o']"])
def test_a_rigid_object_grasped_by_two_agents_is_refused_at_the_second_grasp(release):
    text = _beam("['?a: o', '?b: o']", release)
    errs = errors(text)
    assert len(errs) == 1, errs
    message, line, column, hint = errs[0]
    assert "'beam' would be held by left and right at once" in message
    assert "two agents cannot carry one rigid object together" in message
    grasp = text.splitlines()[line - 1]
    assert "grasp:" in grasp and grasp[column - 1:].startswith("?b: o")
    assert "hand-over passes it in one synchronised stage" in hint


def test_two_agents_may_hold_two_keypoints_of_one_cloth():
    text = _beam("['?a: ka', '?b: kb']", "['?a: ka', '?b: kb']", shape="cloth") \
        .replace("size: [0.04, 0.40, 0.04]", "size: [0.04, 0.40]")
    goc = compile_spec(parse_spec_text(text, "b.yaml", "yaml"))
    assert {m.agents[0].name for m in goc.manipulations} == {"left", "right"}


@pytest.mark.parametrize("spec", ["specs/cloth_folding.yaml", "specs/examples/mat_carry.yaml",
                                  "specs/handover.yaml", "specs/examples/relay3.yaml"])
def test_cloth_held_by_two_agents_and_one_stage_hand_overs_stay_valid(spec):
    path = ROOT / spec
    compile_spec(parse_spec_text(path.read_text(), str(path), "yaml"))


LOOK_GOC = """\
task look
agent left {kind ur5e base [0, -0.5, 0] start [0.3, -0.35, 0.3]}
object part {position [0.45, 0, 0.02] keypoint top [0, 0, 0.03]}
action inspect(?a: agent, k: keypoint, hold: number = 0.5) {
  stage look {
    agents ?a
    waypoint offset(?a.ee, k, [0, 0, 0.1])
    dwell DWELL
  }
}
plan {
  first: inspect(?a, part.top)
  second: inspect(?a, part.top, HOLD) after first
}
"""


def _look(dwell: str, hold: str = "1.5", syntax: str = "goc") -> str:
    text = LOOK_GOC.replace("DWELL", dwell).replace("HOLD", hold)
    if syntax == "yaml":
        from gocmpc.spec.format import to_yaml
        text = to_yaml(parse_spec_text(text, "l.goc", "goc"))
    return text


@pytest.mark.parametrize("syntax", ["goc", "yaml"])
def test_a_dwell_may_be_a_number_parameter_of_the_action(syntax):
    name = f"l.{syntax}"
    goc = compile_spec(parse_spec_text(_look("hold", syntax=syntax), name, syntax))
    assert goc.node("first.look").dwell == 0.5  # the default
    assert goc.node("second.look").dwell == 1.5  # what the step binds


@pytest.mark.parametrize("syntax", ["goc", "yaml"])
def test_a_dwell_naming_no_number_parameter_is_refused_at_the_dwell_once(syntax):
    text = _look("pause", syntax=syntax)
    errs = errors(text, f"l.{syntax}")
    assert len(errs) == 1, errs  # two steps use the action: one error
    message, line, column, hint = errs[0]
    assert message == "dwell pause: inspect() has no number parameter 'pause'"
    assert text.splitlines()[line - 1][column - 1:].startswith("pause")
    assert "its number parameters: hold" in hint


def test_a_dwell_parameter_bound_out_of_range_is_refused():
    errs = errors(_look("hold", hold="-1"), "l.goc")
    assert [m for m, *_ in errs] == ["dwell hold = -1 s in step second: a dwell is a time "
                                     "within 0..600 s"]


TOWER = """\
task: tower
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0]}
objects:
  blue:  {position: [0.40, 0.2, 0.025]}
  green: {position: [0.40, -0.2, 0.025]}
plan:
  - {id: floor1, action: pick_place, args: ['?x', blue, TARGET]}
  - {id: floor2, action: stack, args: ['?y', green, blue]}
order:
  - floor1.retreat < floor2.carry
distinct: [['?x', '?y']]
disturbances:
  - {kind: push, target: blue, "on": complete floor1.put, delay: 0.2, delta: [0.03, 0, 0]}
"""


def test_a_step_that_fails_to_bind_leaves_no_error_about_its_variable():
    # trial 15, finding 6: a range inside a target vector (the user's mistake), and then a
    # false "distinct: '?x' is not a plan variable" because ?x left with the failed step
    text = TOWER.replace("TARGET", "[[0.40, 0.44], [0.18, 0.22], 0.025]")
    errs = errors(text)
    assert [m.split(",")[0] for m, *_ in errs] == ["parameter target takes a vector [x"]
    assert errs[0][1] == text.splitlines().index(
        next(line for line in text.splitlines() if "floor1, action" in line)) + 1
    # a variable no step names at all is still an error
    errs = errors(TOWER.replace("TARGET", "[0.4, 0.0, 0.025]").replace("'?x', '?y'",
                                                                         "'?q', '?y'"))
    assert [m for m, *_ in errs] == ["distinct: '?q' is not a plan variable"]
