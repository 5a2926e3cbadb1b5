"""The words issue 15 added to the language, compiled (no episode): vector arguments that are
expressions over keypoints, ``order: a = b``, ``distinct:``, the tool axes, an object's
liquid and friction, and the validate-time check of agents required closer than
``min_agent_distance``."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from gocmpc.errors import SpecError
from gocmpc.geometry.ur5e import tool_rotation
from gocmpc.ir.compile import compile_spec
from gocmpc.ir.expr import AgentAngle, AgentRef, evaluate
from gocmpc.ir.goc import Goc
from gocmpc.ir.lower import tool_axis
from gocmpc.problem.symbolic import CASADI
from gocmpc.spec.format import to_goc, to_yaml
from gocmpc.spec.loader import parse_spec_text

HEAD = """\
task: words
agents:
  left:  {kind: point, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: point, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
objects:
  red:  {position: [0.35, -0.20, 0.025]}
  blue: {position: [0.35, 0.20, 0.025]}
  bin:  {size: [0.15, 0.3, 0.01], position: [0.50, 0.0, 0.005], fixed: true}
"""

PLAN = """\
plan:
  - {id: r, action: pick_place, args: ['?a', red, 'bin.center + [0, -0.1, 0.03]']}
  - {id: b, action: pick_place, args: ['?b', blue, 'bin.center + [0, 0.1, 0.03]']}
"""


def compile_text(text: str, syntax: str = "yaml") -> Goc:
    name = f"w.{syntax}"
    try:
        return compile_spec(parse_spec_text(text, name, syntax), sources={name: text})
    except SpecError as e:
        raise SpecError(e.diagnostics, {name: text, **e.sources}) from None


def errors(text: str, syntax: str = "yaml") -> list[tuple[str, int, int]]:
    with pytest.raises(SpecError) as info:
        compile_text(text, syntax)
    return [(d.message, d.span.line, d.span.column) for d in info.value.diagnostics]


def line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


# ------------------------------------------------------------------ vector expressions

def test_a_vector_argument_may_be_an_expression_over_keypoints():
    goc = compile_text(HEAD + PLAN)
    carry = goc.node("r.carry").waypoint[0]
    assert "bin.center" in carry.keypoint_keys()
    # the target follows the bin: where it is now, plus the offset
    kp = {"red.center": np.array([0.5, -0.1, 0.115]), "bin.center": np.array([0.5, 0.0, 0.005])}
    r = evaluate(carry.residual, lambda s: kp[s.key])
    assert np.allclose(np.atleast_1d(r), 0.0)
    # a constant expression is a constant
    const = compile_text(HEAD + PLAN.replace("'bin.center + [0, -0.1, 0.03]'",
                                             "'[0.5, 0, 0] + [0, -0.1, 0.035]'"))
    assert "bin.center" not in const.node("r.carry").waypoint[0].keypoint_keys()


def test_the_goc_syntax_writes_a_vector_expression_bare_and_both_syntaxes_agree():
    goc_text = """\
task words
agent left { base [0, -0.5, 0] }
agent right { base [0, 0.5, 0] }
object red { position [0.35, -0.2, 0.025] }
object bin { size [0.15, 0.3, 0.01]  position [0.5, 0, 0.005]  fixed true }
plan {
  r: pick_place(?a, red, bin.center + [0, -0.1, 0.03])
  s: pick_place(a=?b, o=red, target=bin.center - [0, 0.1, 0.0]) after r
}
"""
    goc = compile_text(goc_text, "goc")
    assert "bin.center" in goc.node("s.put").waypoint[0].keypoint_keys()
    spec = parse_spec_text(goc_text, "w.goc", "goc")
    again = parse_spec_text(to_yaml(spec), "w.yaml", "yaml")
    assert again.model_dump() == spec.model_dump()
    assert parse_spec_text(to_goc(spec), "x.goc", "goc").model_dump() == spec.model_dump()


@pytest.mark.parametrize("arg, message", [
    ("'bin.center[0]'", "takes a 3-vector"),
    ("'?x.ee'", "unknown agent variable '?x'"),
    ("'left.ee + [0, 0, 0.1]'", "may name keypoints, not agents"),
    ("'mean(bin.center, red.center)'", None),
    ("'bin.nowhere'", "has no keypoint 'nowhere'"),
    ("'bin.center +'", ""),
    ("{x: 1}", "takes a vector [x, y, z] or an expression"),
])
def test_a_bad_vector_argument_is_located_at_the_argument(arg, message):
    text = HEAD + PLAN.replace("'bin.center + [0, -0.1, 0.03]'", arg)
    if message is None:  # valid
        assert "bin.center" in compile_text(text).node("r.put").waypoint[0].keypoint_keys()
        return
    errs = errors(text)
    assert errs and errs[0][1] == line_of(text, "id: r,")
    assert message in errs[0][0]


# ------------------------------------------------------------------ order: a = b

def test_order_equals_synchronises_two_stages_of_different_steps():
    goc = compile_text(HEAD + PLAN + "order:\n  - r.grasp = b.grasp\n")
    assert goc.synchronise == (("r.grasp", "b.grasp"),)
    # each member has the predecessors of both, so neither can be reached first
    assert set(goc.graph.predecessors("r.grasp")) == {"r.approach", "b.approach"}
    assert set(goc.graph.predecessors("b.grasp")) == {"r.approach", "b.approach"}
    # they are done by different agents
    assert ("?a", "?b") in goc.distinct
    assert goc.to_dict()["synchronise"] == [["r.grasp", "b.grasp"]]
    # a chain mixes both
    chain = compile_text(HEAD + PLAN + "order:\n  - r.approach < b.approach = r.grasp\n")
    assert chain.graph.has_edge("r.approach", "b.approach")
    assert chain.synchronise == (("r.grasp", "b.approach"),)


def test_the_timing_problem_ties_synchronised_stages_together():
    from gocmpc.ir.traversal import agent_sequences
    from gocmpc.problem.timing import arrival_constraints

    goc = compile_text(HEAD + PLAN + "order:\n  - r.put = b.put\n")
    asg = {"?a": "left", "?b": "right"}
    seqs = agent_sequences(goc, goc.nodes, asg)
    eq = [c for c in arrival_constraints(goc, goc.nodes, asg, seqs) if c.kind == "eq"]
    assert [(c.agent_a, seqs[c.agent_a][c.index_a], c.agent_b, seqs[c.agent_b][c.index_b])
            for c in eq] == [("left", "r.put", "right", "b.put")]


@pytest.mark.parametrize("order, message", [
    ("r.grasp <= b.grasp", "'<=' is not an ordering of stages"),
    ("r.grasp = r.put", "stages of one step"),
    ("r.grasp = r.grasp", "synchronised with itself"),
    ("r.grasp = b.nope", "has no stage 'nope'"),
])
def test_a_bad_synchronisation_is_located_at_its_order_entry(order, message):
    text = HEAD + PLAN + f"order:\n  - {order}\n"
    errs = errors(text)
    assert errs[0][1] == line_of(text, order) and message in errs[0][0], errs


def test_synchronised_stages_that_are_also_ordered_or_share_an_agent_are_refused():
    text = HEAD + PLAN + "order:\n  - r.put < b.grasp\n  - r.grasp = b.put\n"
    errs = errors(text)
    assert "cannot be reached together" in errs[0][0]
    assert errs[0][1] == line_of(text, "r.grasp = b.put")
    same = HEAD + PLAN.replace("'?b'", "'?a'") + "order:\n  - r.grasp = b.grasp\n"
    errs = errors(same)
    assert any("cannot be at two stages at once" in m for m, _, _ in errs)


def test_a_bad_ordering_in_the_goc_syntax_is_located_at_its_line():
    text = """\
task words
agent left { base [0, -0.5, 0] }
agent right { base [0, 0.5, 0] }
object red { position [0.35, -0.2, 0.025] }
plan {
  r: pick(?a, red)
  b: pick(?b, red)
}
order r.grasp <= b.approach
"""
    errs = errors(text, "goc")
    assert errs[0][:2] == ("'<=' is not an ordering of stages", 9)


def test_order_equals_in_the_goc_syntax_round_trips():
    spec = parse_spec_text(HEAD + PLAN + "order:\n  - r.grasp = b.grasp\ndistinct: ['?a', '?b']\n",
                           "w.yaml", "yaml")
    text = to_goc(spec)
    assert "order r.grasp = b.grasp" in text and "distinct ?a, ?b" in text
    assert parse_spec_text(text, "w.goc", "goc").model_dump() == spec.model_dump()


# ------------------------------------------------------------------ distinct

def test_the_json_schema_takes_both_forms_of_distinct():
    import jsonschema
    import yaml

    from gocmpc.spec.schema import json_schema

    validator = jsonschema.Draft202012Validator(json_schema())
    for form in ("['?a', '?b']", "[['?a', '?b'], ['?a', left]]"):
        validator.validate(yaml.safe_load(HEAD + PLAN + f"distinct: {form}\n"))
    with pytest.raises(jsonschema.ValidationError):
        validator.validate(yaml.safe_load(HEAD + PLAN + "distinct: 3\n"))
    validator.validate(yaml.safe_load(CUPS))


def test_distinct_makes_two_plan_variables_different_agents():
    goc = compile_text(HEAD + PLAN + "distinct: ['?a', '?b']\n")
    assert goc.distinct == (("?a", "?b"),)
    assert compile_text(HEAD + PLAN).distinct == ()
    # an agent name in a group: the variable may not be that agent
    goc = compile_text(HEAD + PLAN + "distinct: [['?a', left]]\n")
    assert goc.subtask("?a").eligible == ("right",)


@pytest.mark.parametrize("distinct, message", [
    ("['?a', '?z']", "'?z' is not a plan variable"),
    ("['?a', '?a']", "listed twice"),
    ("['?a', nobody]", "neither a plan variable nor an agent"),
    ("[['?a', left], ['?a', right]]", "no other agent is eligible"),
])
def test_a_bad_distinct_entry_is_located(distinct, message):
    text = HEAD + PLAN + f"distinct: {distinct}\n"
    errs = errors(text)
    assert errs[0][1] == line_of(text, "distinct:") and message in errs[0][0], errs


def test_distinct_demands_no_assignment_can_meet_are_refused():
    text = HEAD + PLAN + ("  - {id: c, action: pick_place, args: ['?c', red, [0.3, 0, 0.03]],"
                          " after: [r]}\n") + "distinct: ['?a', '?b', '?c']\n"
    errs = errors(text)
    assert "no assignment makes ?a, ?b, ?c different agents" in errs[0][0]
    assert errs[0][1] == line_of(text, "distinct:")


# ------------------------------------------------------------------ tool axes

@pytest.mark.parametrize("seed", range(4))
def test_tool_axes_are_the_columns_of_the_tool_rotation_in_numpy_and_casadi(seed):
    angles = np.random.default_rng(seed).uniform(-3, 3, 3)
    axes = ("roll", "pitch", "yaw")
    sym = ca.SX.sym("rpy", 3)
    for i, name in enumerate(("x_axis", "y_axis", "z_axis")):
        e = tool_axis(AgentRef("left"), name)
        assert e.shape == (3,)
        num = np.asarray(evaluate(e, lambda s: float(angles[axes.index(s.axis)])), float)
        assert np.allclose(num, tool_rotation(angles)[:, i])
        cas = ca.Function("f", [sym], [ca.vec(evaluate(e, lambda s: sym[axes.index(s.axis)],
                                                      CASADI))])
        assert np.allclose(np.asarray(cas(angles)).ravel(), num)
    # at zero angles the gripper points straight down
    z = evaluate(tool_axis(AgentRef("left"), "z_axis"), lambda s: 0.0)
    assert np.allclose(np.asarray(z, float), [0, 0, -1])


def test_the_tool_axis_is_a_word_of_relations():
    text = HEAD + PLAN + "success:\n  - align(left.z_axis, [0, 0, -1], 0.1)\n"
    goc = compile_text(text)
    assert any(isinstance(s, AgentAngle) for s in goc.success[0].symbols())
    errs = errors(HEAD + PLAN + "success:\n  - align(left.w_axis, [0, 0, -1], 0.1)\n")
    assert "has no attribute 'w_axis'" in errs[0][0]


# ------------------------------------------------------------------ liquid, friction

CUPS = """\
task: pour
agents:
  left: {kind: ur5e, base: [0.0, -0.5, 0.0]}
objects:
  cup:  {shape: cup, size: [0.03, 0.1], position: [0.4, -0.2, 0.05], friction: 1.2,
         keypoints: {center: [0, 0, 0], rim: [0, 0, 0.05], base: [0, 0, -0.05]},
         liquid: {particles: 12, radius: 0.005, fraction: 0.5}}
  bowl: {shape: cup, size: [0.05, 0.1], position: [0.4, 0.1, 0.05],
         keypoints: {center: [0, 0, 0], rim: [0, 0, 0.05], base: [0, 0, -0.05]}}
plan:
  - {id: p, action: pour, args: [left, cup, bowl]}
"""


def test_liquid_and_friction_are_object_properties_of_the_spec():
    goc = compile_text(CUPS)
    cup = next(o for o in goc.objects if o.name == "cup")
    assert cup.friction == 1.2
    assert (cup.liquid.particles, cup.liquid.radius, cup.liquid.into, cup.liquid.fraction) == \
        (12, 0.005, None, 0.5)
    assert next(o for o in goc.objects if o.name == "bowl").liquid is None
    spec = parse_spec_text(CUPS, "w.yaml", "yaml")
    assert parse_spec_text(to_goc(spec), "w.goc", "goc").model_dump() == spec.model_dump()


@pytest.mark.parametrize("change, message", [
    (("shape: cup, size: [0.03, 0.1]", "shape: box, size: [0.03, 0.03, 0.1]"),
     "only a cup can hold liquid"),
    (("fraction: 0.5}", "fraction: 0.5, into: nowhere}"), "'nowhere', which is not an object"),
    (("fraction: 0.5}", "fraction: 0.5, into: cup}"), "must go into another cup"),
    (("fraction: 0.5}", "fraction: 1.5}"), "less than or equal to 1"),
])
def test_bad_liquid_is_located(change, message):
    text = CUPS.replace(*change)
    errs = errors(text)
    assert any(message in m for m, _, _ in errs), errs
    assert errs[0][1] in (line_of(text, "cup:  {"), line_of(text, "liquid:"))


def test_liquid_without_a_target_in_a_scene_of_three_cups_needs_into():
    text = CUPS + "  # \n"
    text = text.replace("plan:", "  mug: {shape: cup, size: [0.04, 0.1], position: [0.3, 0.2, 0.05]}\nplan:")
    errs = errors(text)
    assert "needs `into:`" in errs[0][0]


# ------------------------------------------------------------------ min_agent_distance

HANDOVER = """\
task: hand
agents:
  left:  {kind: ur5e, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: ur5e, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
objects:
  block: {size: [0.04, 0.04, 0.04], position: [0.4, -0.2, 0.02]}
actions:
  - name: give
    params: ['?a: agent', '?b: agent', 'o: object', 'meet: vector']
    stages:
      - name: grasp
        agents: ['?a']
        waypoint: ['at(?a.ee, o.center)']
        grasp: [o]
      - name: meet
        agents: ['?a', '?b']
        path: ['holding(?a, o)']
        waypoint: ['at(o.center, meet)', 'at(?b.ee, o.center)']
plan:
  - {id: g, action: give, args: [right, left, block, [0.35, 0.0, 0.25]]}
"""


def test_a_stage_that_puts_two_agents_at_one_point_is_refused_at_validate_time():
    errs = errors(HANDOVER)
    assert len(errs) == 1
    message, line, _ = errs[0]
    assert line == line_of(HANDOVER, "name: meet")
    assert "g.meet needs left and right within 0.070 m" in message
    assert "min_agent_distance" in message
    # a smaller separation setting makes it possible
    compile_text(HANDOVER + "settings: {min_agent_distance: 0.05}\n")
    # so does a taker coming to a point 20 cm from where the giver holds the block
    compile_text(HANDOVER.replace("'at(?b.ee, o.center)'",
                                  "'offset(?b.ee, o.center, [0, 0.2, 0])'"))


def test_two_agents_on_one_rigid_object_are_as_far_apart_as_its_keypoints():
    text = """\
task: lift
agents:
  left:  {kind: point, base: [0.0, -0.5, 0.0]}
  right: {kind: point, base: [0.0, 0.5, 0.0]}
objects:
  bar: {size: [0.2, 0.04, 0.04], position: [0.4, 0, 0.02],
        keypoints: {center: [0, 0, 0], l: [0, -HALF, 0], r: [0, HALF, 0]}}
actions:
  - name: lift
    params: ['?a: agent', '?b: agent', 'o: object']
    stages:
      - name: grasp
        agents: ['?a', '?b']
        waypoint: ['at(?a.ee, o.l)', 'at(?b.ee, o.r)']
plan:
  - {id: s, action: lift, args: ['?a', '?b', bar]}
"""
    compile_text(text.replace("HALF", "0.05"))  # 10 cm apart, within 2 epsilon of 12 cm
    errs = errors(text.replace("HALF", "0.03"))
    assert "s.grasp needs" in errs[0][0] and errs[0][1] == line_of(text, "name: grasp")
    # the same stages reached together by `order: =` are checked as well
    split = text.replace("HALF", "0.03").replace("""      - name: grasp
        agents: ['?a', '?b']
        waypoint: ['at(?a.ee, o.l)', 'at(?b.ee, o.r)']""", """      - name: at_l
        agents: ['?a']
        waypoint: ['at(?a.ee, o.l)']
      - name: at_r
        agents: ['?b']
        waypoint: ['at(?b.ee, o.r)']""").replace(
        "  - {id: s, action: lift, args: ['?a', '?b', bar]}",
        "  - {id: s, action: lift, args: ['?a', '?b', bar]}\n"
        "  - {id: t, action: lift, args: ['?c', '?d', bar]}\n"
        "order:\n  - s.at_l = t.at_r\n")
    errs = errors(split)
    assert any("needs" in m and "min_agent_distance" in m for m, _, _ in errs), errs
