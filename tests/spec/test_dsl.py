"""The .goc front-end: plain data like the YAML's, positions, friendly syntax errors, and
robustness (mutated .goc and YAML text gives a TaskSpec or a located SpecError, nothing else).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gocmpc.errors import SpecError
from gocmpc.source import Span
from gocmpc.spec.ast import TaskSpec
from gocmpc.spec.document import validate_document
from gocmpc.spec.dsl import read_goc
from gocmpc.spec.expr import Call, Ref, parse_expression
from gocmpc.spec.format import to_goc
from gocmpc.spec.loader import load_document, load_spec, parse_spec_text
from gocmpc.spec.yaml_loader import read_yaml

FIXTURES = Path(__file__).parent / "fixtures"
STACK_GOC = (FIXTURES / "block_stacking.goc").read_text()
STACK_YAML = (FIXTURES / "block_stacking.yaml").read_text()

MINIMAL = "task t\nagent a { }\nplan { s: pick(a, o) }\n"


def text_at(source: str, span: Span) -> str:
    """The source text a one-line span covers."""
    assert span.end_line == span.line
    return source.splitlines()[span.line - 1][span.column - 1:span.end_column - 1]


def spec_error(source: str) -> SpecError:
    with pytest.raises(SpecError) as info:
        validate_document(read_goc(source, "t.goc"))
    return info.value


# ---- plain data ------------------------------------------------------------------------

def test_goc_and_yaml_twins_give_the_same_plain_data_and_spec():
    goc = read_goc(STACK_GOC, "s.goc")
    yml = read_yaml(STACK_YAML, "s.yaml")
    assert goc.data == yml.data
    assert validate_document(goc).model_dump() == validate_document(yml).model_dump()


def test_the_brief_example_maps_to_the_documented_data():
    data = read_goc(STACK_GOC, "s.goc").data
    assert data["uses"] == ["std"]
    assert data["objects"]["red"]["position"] == [[0.30, 0.45], [-0.25, -0.10], 0.025]
    assert data["objects"]["red"]["keypoints"] == {"center": [0, 0, 0], "top": [0, 0, 0.025]}
    assert data["actions"][0]["params"][3] == {"name": "height", "type": "number",
                                               "default": 0.05}
    stage = data["actions"][0]["stages"][1]
    assert stage == {"name": "put", "agents": ["?a"], "path": ["holding(?a, o)"],
                     "waypoint": ["offset(o.center, base.center, [0, 0, height])"],
                     "release": ["o"]}
    assert data["plan"][0] == {"id": "red_on_blue", "action": "stack",
                               "args": ["?r", "red", "blue"]}
    assert data["plan"][1]["args"] == {"o": "green", "base": "red"}
    assert data["plan"][1]["after"] == ["red_on_blue.put", "x"]
    assert data["plan"][2]["agents"] == ["left", "right"]
    assert data["plan"][2]["args"][2] == [0.5, 0, 0.025]
    assert data["order"] == ["red_on_blue.put < green_on_red.put"]
    assert data["disturbances"][0] == {"kind": "knock", "target": "red", "on": "grasp red",
                                       "delay": 0.5}


def test_scalar_types_match_yaml():
    src = ('task t\nagent a { max_speed 1  reach 0.5 }\nobject o { fixed true color "x y" '
           "mass 2e-1 }\nplan { s: p }\nsettings { horizon 10  planner goc }\n")
    data = read_goc(src, "t.goc").data
    assert data["agents"]["a"] == {"max_speed": 1, "reach": 0.5}
    assert type(data["agents"]["a"]["max_speed"]) is int
    assert data["objects"]["o"] == {"fixed": True, "color": "x y", "mass": 0.2}
    assert data["settings"] == {"horizon": 10, "planner": "goc"}
    assert type(data["settings"]["horizon"]) is int


def test_use_lines_append_and_absent_use_leaves_the_default():
    assert read_goc("use std\nuse a, b\n", "t.goc").data["uses"] == ["std", "a", "b"]
    assert "uses" not in read_goc(MINIMAL, "t.goc").data
    assert validate_document(read_goc(MINIMAL, "t.goc")).uses == ["std"]


def test_step_arguments_forms():
    data = read_goc("plan { a: x  b: x()  c: x(cloth.c1, -2, [1, [2, 3]], true, \"s t\") }",
                    "t.goc").data
    a, b, c = data["plan"]
    assert "args" not in a
    assert b["args"] == []
    assert c["args"] == ["cloth.c1", -2, [1, [2, 3]], True, "s t"]


def test_who_grasps_items_keep_their_text():
    src = "action h { stage s { agents ?a, ?b  release ?a: o  grasp ?b:o, c.k } }"
    stage = read_goc(src, "t.goc").data["actions"][0]["stages"][0]
    assert stage["release"] == ["?a: o"]
    assert stage["grasp"] == ["?b:o", "c.k"]


def test_relations_end_where_the_expression_ends():
    src = ("success { a.x - b.x < 1, -c.z <= 0, (d.p)[2] > 0  near(e, [0, 0, 1] * 2, 0.1) }\n"
           "order a.s<b.s order c.s < d.s")
    data = read_goc(src, "t.goc").data
    assert data["success"] == ["a.x - b.x < 1", "-c.z <= 0", "(d.p)[2] > 0",
                               "near(e, [0, 0, 1] * 2, 0.1)"]
    assert data["order"] == ["a.s<b.s", "c.s < d.s"]
    # without the comma, '- c.z' continues the relation before it
    with pytest.raises(SpecError, match="unexpected '<='"):
        read_goc("success { a < 1  -c.z <= 0 }", "t.goc")


def test_free_form_layout_and_comments():
    one_line = ("task t agent a {kind ur5e} plan {s: pick(a, o) after x.y agents a} "
                "success {near(o.center, [0, 0, 0], 0.1)}")
    spread = "task\n t # name\nagent\na\n{\nkind # k\nur5e\n}\nplan {\n s\n :\n pick(a,\n o)\n" \
             " after x\n.y agents\n a }\nsuccess {\nnear(o.center,\n [0, 0, 0], 0.1)\n}\n"
    a, b = read_goc(one_line, "a.goc").data, read_goc(spread, "b.goc").data
    assert a["plan"] == b["plan"] and a["agents"] == b["agents"]
    assert b["success"] == ["near(o.center,\n [0, 0, 0], 0.1)"]


def test_keywords_are_names_where_only_a_name_can_stand():
    src = "task plan\nobject stage { }\nplan { path: at(plan, after.x) }\n"
    data = read_goc(src, "t.goc").data
    assert data["task"] == "plan"
    assert "stage" in data["objects"]
    assert data["plan"][0] == {"id": "path", "action": "at", "args": ["plan", "after.x"]}


def test_the_standard_library_parses():
    source = resources.files("gocmpc.grammars").joinpath("std.goc").read_text()
    actions = read_goc(source, "<std>").data["actions"]
    assert {"pick", "place", "stack"} <= {a["name"] for a in actions}


# ---- positions -------------------------------------------------------------------------

def test_positions_use_the_yaml_paths():
    doc = read_goc(STACK_GOC, "s.goc")
    assert text_at(STACK_GOC, doc.positions[("plan", 1, "after", 0)]) == "red_on_blue.put"
    assert text_at(STACK_GOC, doc.positions[("plan", 1, "args", "base")]) == "red"
    assert text_at(STACK_GOC, doc.key_positions[("plan", 1, "args", "base")]) == "base"
    assert text_at(STACK_GOC, doc.positions[("agents", "left", "base", 1)]) == "-0.6"
    assert text_at(STACK_GOC, doc.key_positions[("agents", "left", "dof")]) == "dof"
    assert text_at(STACK_GOC, doc.key_positions[("objects", "red")]) == "red"
    assert text_at(STACK_GOC, doc.positions[("objects", "red", "position", 0)]) == "0.30..0.45"
    assert text_at(STACK_GOC, doc.key_positions[("objects", "red", "keypoints", "top")]) == "top"
    assert text_at(STACK_GOC, doc.positions[("actions", 0, "params", 3, "default")]) == "0.05"
    assert text_at(STACK_GOC, doc.positions[("disturbances", 2, "to")]) == "[0.4, 0.1, 0.025]"


def test_relation_spans_point_into_the_file():
    spec = load_spec(FIXTURES / "block_stacking.goc")
    stage = spec.actions[0].stages[1]
    text = stage.waypoint[0]
    tree = parse_expression(text, stage.field_span(("waypoint", 0)))
    assert isinstance(tree, Call) and isinstance(tree.args[1], Ref)
    assert text_at(STACK_GOC, tree.args[1].span) == "base.center"


def test_validation_errors_are_located_at_keys_and_values():
    src = "task t\nagent a {\n  kind ur6\n  colour red\n}\nplan { s: p }\n"
    err = spec_error(src)
    by_message = {d.message.split(":")[0]: d.span for d in err.diagnostics}
    unknown = next(d for d in err.diagnostics if "unknown field 'colour'" in d.message)
    assert (unknown.span.line, unknown.span.column) == (4, 3)
    kind = next(d for d in err.diagnostics if "ur6" in d.message)
    assert (kind.span.line, kind.span.column) == (3, 8), by_message


def test_missing_required_field_points_at_its_block():
    err = spec_error("task t\nagent a { }\naction x(?a: agent) { doc \"d\" }\nplan { s: p }\n")
    d = next(d for d in err.diagnostics if "stages" in d.message)
    assert d.span.line == 3


# ---- syntax errors ---------------------------------------------------------------------

@pytest.mark.parametrize(("source", "message", "line", "column"), [
    ("task t\nagent a {\n  kind ur5e\n", "missing '}'", 3, 12),
    ("task t\nagent a {\n  kind ur5e\nobject o { }\n", "line 2, column 9 is never closed", 4, 1),
    ("task t\nplan {\n  a stack(x)\n}\n", "missing ':' after 'a' in a plan step", 3, 5),
    ("task t\nagnet a { }\n", "unknown keyword 'agnet'", 2, 1),
    ('task t\ndescription "no end\n', "unterminated string", 2, 13),
    ("task t\nplan { a: b(x, y=1) }\n", "all positional or all 'name=value'", 2, 16),
    ("task t\ntask u\n", "duplicate key 'task'", 2, 1),
    ("agent a { kind x  kind y }", "duplicate key 'kind'", 1, 19),
    ("agent a { }\nagent a { }", "duplicate agent 'a'", 2, 7),
    ("object o { keypoint c [0, 0, 0]  keypoint c [1, 1, 1] }", "duplicate key 'c'", 1, 43),
    ('task "a\\qb"', "invalid escape", 1, 6),
    ("agent a { kind $ }", "unexpected character '$'", 1, 16),
    ("action a { stage s { waypoint at(x,) } }", "unexpected ')'", 1, 36),
    ("settings { tau 1e999 }", "out of range", 1, 16),
])
def test_syntax_errors_are_friendly_and_located(source, message, line, column):
    with pytest.raises(SpecError) as info:
        read_goc(source, "t.goc")
    d = info.value.first
    assert message in d.message
    assert (d.span.file, d.span.line, d.span.column) == ("t.goc", line, column)


def test_unknown_keyword_suggests_the_close_one():
    with pytest.raises(SpecError) as info:
        read_goc("task t\nsucess { a < b }\n", "t.goc")
    assert info.value.first.hint == "did you mean 'success'?"
    assert "t.goc:2:1: error: unknown keyword 'sucess'" in str(info.value)


# ---- loader ----------------------------------------------------------------------------

def test_loader_picks_the_front_end_by_extension(tmp_path):
    yml = tmp_path / "a.yml"
    yml.write_text(STACK_YAML)
    assert load_document(yml).data == load_document(FIXTURES / "block_stacking.goc").data
    assert parse_spec_text(MINIMAL, "m.goc", "goc").plan[0].action == "pick"


@pytest.mark.parametrize("name", ["spec.txt", "missing.goc"])
def test_loader_errors_name_the_file(tmp_path, name):
    path = tmp_path / name
    if name.endswith(".txt"):
        path.write_text(MINIMAL)
    with pytest.raises(SpecError) as info:
        load_spec(path)
    assert str(path) in info.value.first.message
    assert info.value.first.span.file == str(path)


def test_loader_drops_a_byte_order_mark(tmp_path):
    path = tmp_path / "bom.goc"
    path.write_bytes(b"\xef\xbb\xbf" + MINIMAL.encode())
    assert load_spec(path).task == "t"


def test_loader_rejects_non_utf8(tmp_path):
    path = tmp_path / "bad.goc"
    path.write_bytes(b"task \xff\xfe\n")
    with pytest.raises(SpecError, match="not UTF-8"):
        load_document(path)


def test_yaml_keys_are_taken_as_written():
    src = "task: t\nagents: {a: {}}\nplan: [{id: s, action: p}]\n" \
          "disturbances: [{kind: push, target: o, on: grasp o}]\n"
    spec = validate_document(read_yaml(src, "t.yaml"))
    assert spec.disturbances[0].on == "grasp o"


@pytest.mark.parametrize("source", ["task: !foo bar", "task: 2001-13-45", "a: &x [*x]",
                                    "task: !!int abc"])
def test_odd_yaml_never_escapes_as_a_non_spec_error(source):
    try:
        validate_document(read_yaml(source, "t.yaml"))
    except SpecError as e:
        assert all(d.span is not None and d.span.line >= 1 for d in e.diagnostics)


# ---- robustness under mutation ---------------------------------------------------------

TOKENS = ["{", "}", "[", "]", "(", ")", ",", ":", ".", "..", "=", '"', "#", "?", "-", "<",
          "\n", " ", "agent", "plan", "stage", "waypoint", "after", "agents", "true", "0.5",
          "1e999", "x", "@", "\\", "keypoint", "'", "&", "*", "!", "|", ">", "%", "\t", "\x00"]


@st.composite
def mutated(draw, source: str) -> str:
    text = source
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["delete", "insert", "swap", "duplicate"]))
        i = draw(st.integers(0, max(len(text) - 1, 0)))
        if op == "delete":
            text = text[:i] + text[i + draw(st.integers(1, 12)):]
        elif op == "insert":
            tok = draw(st.one_of(st.sampled_from(TOKENS), st.characters()))
            text = text[:i] + tok + text[i:]
        elif op == "swap":
            j = draw(st.integers(0, max(len(text) - 1, 0)))
            if i != j and max(i, j) < len(text):
                a, b = sorted((i, j))
                text = text[:a] + text[b] + text[a + 1:b] + text[a] + text[b + 1:]
        else:
            lines = text.split("\n")
            k = draw(st.integers(0, len(lines) - 1))
            text = "\n".join(lines[:k + 1] + lines[k:])
    return text


def check_outcome(read, text: str, file: str) -> TaskSpec | None:
    try:
        return validate_document(read(text, file))
    except SpecError as e:
        assert e.diagnostics
        for d in e.diagnostics:
            assert d.span is not None and d.span.line >= 1 and d.span.column >= 1, d
        assert e.render()
        return None


@pytest.mark.slow
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated(STACK_GOC))
def test_mutated_goc_gives_a_spec_or_a_located_spec_error(text):
    spec = check_outcome(read_goc, text, "m.goc")
    if spec is not None:
        # whatever reads must also write back to the same spec (or refuse with SpecError)
        try:
            written = to_goc(spec)
        except SpecError:
            return
        assert validate_document(read_goc(written, "w.goc")).model_dump() == spec.model_dump()


@pytest.mark.slow
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated(STACK_YAML))
def test_mutated_yaml_gives_a_spec_or_a_located_spec_error(text):
    check_outcome(read_yaml, text, "m.yaml")


def test_collision_settings_default_parse_and_round_trip():
    assert parse_spec_text(MINIMAL, "t.goc", "goc").settings.collision_avoidance is True
    text = MINIMAL + "settings {\n  collision_avoidance false\n  max_penetration 0.01\n}\n"
    spec = parse_spec_text(text, "t.goc", "goc")
    assert spec.settings.collision_avoidance is False
    assert spec.settings.max_penetration == 0.01
    again = parse_spec_text(to_goc(spec), "t.goc", "goc")
    assert again.settings.model_dump() == spec.settings.model_dump()
    yaml_spec = parse_spec_text("task: t\nagents: {a: {}}\nplan: [{id: s, action: pick, "
                                "args: [a, o]}]\nsettings: {collision_avoidance: false}\n",
                                "t.yaml", "yaml")
    assert yaml_spec.settings.collision_avoidance is False
    with pytest.raises(SpecError, match="max_penetration"):
        parse_spec_text(MINIMAL + "settings {\n  max_penetration -1\n}\n", "t.goc", "goc")
