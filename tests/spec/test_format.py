"""The canonical writers (round trips through both syntaxes, stable text) and the JSON Schema."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gocmpc.errors import SpecError
from gocmpc.spec.ast import TaskSpec
from gocmpc.spec.dsl import KEYWORDS
from gocmpc.spec.format import to_goc, to_yaml
from gocmpc.spec.loader import load_spec, parse_spec_text
from gocmpc.spec.schema import json_schema
from gocmpc.spec.yaml_loader import read_yaml

FIXTURES = Path(__file__).parent / "fixtures"
REPO_SPECS = sorted((Path(__file__).parents[2] / "specs").glob("*.yaml"))
CORPUS = sorted(FIXTURES.glob("*.goc")) + sorted(FIXTURES.glob("*.yaml")) + REPO_SPECS
VALIDATOR = jsonschema.Draft202012Validator(json_schema())


def round_trip(spec: TaskSpec) -> None:
    """Both writers read back to ``spec``, and writing again gives the same text."""
    y, g = to_yaml(spec), to_goc(spec)
    from_yaml = parse_spec_text(y, "w.yaml", "yaml")
    from_goc = parse_spec_text(g, "w.goc", "goc")
    assert from_yaml.model_dump() == spec.model_dump(), y
    assert from_goc.model_dump() == spec.model_dump(), g
    assert to_yaml(from_yaml) == y
    assert to_goc(from_goc) == g


@pytest.mark.parametrize("path", CORPUS, ids=lambda p: p.name)
def test_corpus_round_trips(path):
    round_trip(load_spec(path))


def test_goc_formatting_is_idempotent_on_fixture_text():
    text = (FIXTURES / "pour_handover.goc").read_text()
    once = to_goc(parse_spec_text(text, "a.goc", "goc"))
    assert to_goc(parse_spec_text(once, "b.goc", "goc")) == once


def test_goc_and_yaml_fixtures_give_equal_specs():
    assert load_spec(FIXTURES / "block_stacking.goc").model_dump() == \
        load_spec(FIXTURES / "block_stacking.yaml").model_dump()


# ---- what the text looks like ----------------------------------------------------------

SMALL = """task t
agent a { base [0, -0.6, 0] max_speed 0.5 }
object o { position [0.3..0.4, 0, 0.025] mass 1e-05 color "true" }
action act(?a: agent, h: number = 2) { stage s { agents ?a waypoint near(?a.ee, o.center, 0.1) } }
plan { x: act(?a, o) }
disturbance push o at 1.0 on "on" delta [0.1, 0, 0]
"""


def test_yaml_is_short_and_canonical():
    y = to_yaml(parse_spec_text(SMALL, "s.goc", "goc"))
    assert "base: [0, -0.6, 0]\n" in y          # flow list, integers without .0
    assert "max_speed" not in y                 # the default is left out
    assert "settings" not in y and "uses" not in y
    assert "mass: 1.0e-05\n" in y               # YAML 1.1 would read 1e-05 as a string
    assert 'color: "true"\n' in y               # a string that YAML would read as a bool
    assert 'params: ["?a: agent", "h: number = 2"]' in y
    assert 'agents: ["?a"]' in y
    assert "      - near(?a.ee, o.center, 0.1)\n" in y
    assert "at: 1\n" in y and 'on: "on"\n' in y
    assert y.index("task:") < y.index("agents:") < y.index("objects:") < y.index("plan:")


def test_goc_is_short_and_canonical():
    g = to_goc(parse_spec_text(SMALL, "s.goc", "goc"))
    assert g.startswith("task t\n\nagent a {\n  base [0, -0.6, 0]\n}\n")
    assert "  position [0.3..0.4, 0, 0.025]\n" in g
    assert '  color "true"\n' in g
    assert "action act(?a: agent, h: number = 2) {\n" in g
    assert "disturbance push o at 1 on on delta [0.1, 0, 0]\n" in g


def test_success_relations_that_would_run_together_get_a_comma():
    src = "task t agent a {} plan { x: y } success { a < 1, -b < 2, (c)[0] > 0  d > 1 }"
    g = to_goc(parse_spec_text(src, "s.goc", "goc"))
    assert "  a < 1,\n  -b < 2,\n  (c)[0] > 0\n  d > 1\n" in g


@pytest.mark.parametrize(("change", "message"), [
    ({"uses": []}, "empty 'uses'"),
    ({"plan": [{"id": "x", "action": "y", "agents": []}]}, "empty 'agents'"),
    ({"plan": [{"id": "x", "action": "y", "args": [None]}]}, "null value"),
    ({"plan": [{"id": "x-1", "action": "y"}]}, "not a name"),
    ({"success": ["a <"]}, "not a relation"),
])
def test_specs_goc_cannot_express_are_refused(change, message):
    spec = TaskSpec.model_validate({"task": "t", "agents": {"a": {}},
                                    "plan": [{"id": "x", "action": "y"}], **change})
    with pytest.raises(SpecError, match=message):
        to_goc(spec)
    # YAML can write all of them
    assert parse_spec_text(to_yaml(spec), "w.yaml", "yaml").model_dump() == spec.model_dump()


# ---- random specs ----------------------------------------------------------------------

names = st.from_regex(r"[a-z][a-z0-9_]{0,5}", fullmatch=True).filter(lambda s: s not in KEYWORDS)
small = st.floats(-3, 3, allow_nan=False).map(lambda v: round(v, 4)) | st.integers(-3, 3)
positive = st.floats(0.001, 5, allow_nan=False) | st.integers(1, 5)
vec3 = st.lists(small, min_size=3, max_size=3)
text = st.text(st.characters(exclude_categories=("Cs",)), max_size=12)
relations = st.sampled_from([
    "at(?a.ee, o.center)", "near(a.center, b.center + [0, 0, 0.05], 0.02)", "a.s < b.s",
    "-height(o.base) <= -0.1", "(o.rim - o.base)[2] > 0.05", "[1, 2, 3] == x",
    "tilt(c.rim - c.base, 2.0, 0.1)", "dist(?a.ee,?b.ee)>=0.1", "holding(?a, o)", "x"])
var = names.map(lambda s: "?" + s)
dotted = st.lists(names, min_size=1, max_size=3).map(".".join)
arg_values = st.recursive(
    st.one_of(small, var, dotted, st.booleans(), text),
    lambda inner: st.lists(inner, max_size=3), max_leaves=6)


@st.composite
def agents(draw):
    out = {}
    if draw(st.booleans()):
        out["kind"] = draw(st.sampled_from(["ur5e", "point"]))
    if draw(st.booleans()):
        out["base"] = draw(st.lists(small, min_size=3, max_size=3) |
                           st.lists(small, min_size=6, max_size=6))
    if draw(st.booleans()):
        out["start"] = draw(vec3)
    for key in ("max_speed", "reach"):
        if draw(st.booleans()):
            out[key] = draw(positive)
    if draw(st.booleans()):
        out["dof"] = draw(st.sampled_from(["xyz", "xyz_yaw", "xyz_tilt", "pose"]))
    return out


@st.composite
def coordinate(draw):
    if draw(st.booleans()):
        return draw(small)
    return sorted(draw(st.lists(small, min_size=2, max_size=2)))


@st.composite
def objects(draw):
    out = {}
    if draw(st.booleans()):
        out["shape"] = draw(st.sampled_from(["box", "cup", "cloth"]))
    if draw(st.booleans()):
        out["size"] = draw(st.lists(positive, min_size=1, max_size=3))
    if draw(st.booleans()):
        out["position"] = [draw(coordinate()) for _ in range(3)]
    if draw(st.booleans()):
        out["keypoints"] = draw(st.dictionaries(names | text.filter(bool), vec3,
                                                min_size=1, max_size=3))
    if draw(st.booleans()):
        out["color"] = draw(text | names)
    if draw(st.booleans()):
        out["fixed"] = draw(st.booleans())
    return out


@st.composite
def actions(draw):
    params = []
    for name in draw(st.lists(names | var, max_size=3, unique=True)):
        p = {"name": name, "type": draw(st.sampled_from(["agent", "object", "number",
                                                          "vector", "keypoint"]))}
        if draw(st.booleans()):
            p["default"] = draw(small | vec3 | dotted)
        params.append(p)
    stages = []
    for name in draw(st.lists(names, min_size=1, max_size=2, unique=True)):
        stage = {"name": name}
        for key, values in (("agents", var | names), ("waypoint", relations),
                            ("path", relations), ("grasp", dotted | var.map(lambda v: v + ": o")),
                            ("release", dotted)):
            if draw(st.booleans()):
                stage[key] = draw(st.lists(values, min_size=1, max_size=2))
        stages.append(stage)
    out = {"name": draw(names), "params": params, "stages": stages}
    if draw(st.booleans()):
        out["doc"] = draw(text)
    return out


@st.composite
def steps(draw):
    step = {"id": draw(names), "action": draw(names)}
    form = draw(st.sampled_from(["none", "list", "dict"]))
    if form == "list":
        step["args"] = draw(st.lists(arg_values, max_size=3))
    elif form == "dict":
        step["args"] = draw(st.dictionaries(names, arg_values, max_size=3))
    if draw(st.booleans()):
        step["after"] = draw(st.lists(dotted, min_size=1, max_size=2))
    if draw(st.booleans()):
        step["agents"] = draw(st.lists(names, min_size=1, max_size=2))
    return step


@st.composite
def disturbances(draw):
    d = {"kind": draw(st.sampled_from(["push", "move", "knock", "disable"])),
         "target": draw(names | text)}
    if draw(st.booleans()):
        d["at"] = draw(positive)
    if draw(st.booleans()):
        d["on"] = draw(text)
    if draw(st.booleans()):
        d["delta"] = draw(vec3)
    if draw(st.booleans()):
        d["delay"] = draw(positive)
    return d


@st.composite
def settings_blocks(draw):
    choices = {"planner": st.sampled_from(["goc", "sequence"]), "tau": positive,
               "horizon": st.integers(2, 200), "dt": st.floats(0.001, 1.0),
               "candidates": st.integers(1, 64), "epsilon": positive}
    out = {k: draw(v) for k, v in choices.items() if draw(st.booleans())}
    if draw(st.booleans()):
        out["weights"] = {k: draw(positive) for k in ("time", "tracking") if draw(st.booleans())}
    return out


@st.composite
def task_specs(draw):
    data = {
        "task": draw(names | text.filter(bool)),
        "agents": draw(st.dictionaries(names | text.filter(bool), agents(),
                                       min_size=1, max_size=2)),
        "objects": draw(st.dictionaries(names, objects(), max_size=2)),
        "actions": draw(st.lists(actions(), max_size=2)),
        "plan": draw(st.lists(steps(), min_size=1, max_size=3)),
        "order": draw(st.lists(relations, max_size=2)),
        "success": draw(st.lists(relations, max_size=3)),
        "disturbances": draw(st.lists(disturbances(), max_size=2)),
        "settings": draw(settings_blocks()),
    }
    if draw(st.booleans()):
        data["description"] = draw(text)
    if draw(st.booleans()):
        data["uses"] = draw(st.lists(names, min_size=1, max_size=2))
    return TaskSpec.model_validate(data)


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(task_specs())
def test_random_specs_round_trip_through_both_syntaxes(spec):
    round_trip(spec)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(task_specs())
def test_written_yaml_satisfies_the_schema(spec):
    VALIDATOR.validate(read_yaml(to_yaml(spec), "w.yaml").data)


# ---- JSON Schema -----------------------------------------------------------------------

def test_schema_is_a_valid_draft_2020_12_schema_without_spans():
    schema = json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["title"] == "gocmpc task spec"
    assert '"span"' not in json.dumps(schema)


@pytest.mark.parametrize("path", sorted(FIXTURES.glob("*.yaml")) + REPO_SPECS,
                         ids=lambda p: p.name)
def test_schema_accepts_the_yaml_specs(path):
    VALIDATOR.validate(read_yaml(path.read_text(), str(path)).data)


@pytest.mark.parametrize("where", [(), ("agents", "left"), ("actions", 0, "stages", 0),
                                   ("settings", "weights")])
def test_schema_rejects_an_unknown_key(where):
    data = read_yaml((FIXTURES / "block_stacking.yaml").read_text(), "s.yaml").data
    target = data
    for key in where:
        target = target[key]
    target["colour"] = "red"
    with pytest.raises(jsonschema.ValidationError, match="colour"):
        VALIDATOR.validate(data)


def test_schema_accepts_the_one_string_parameter_form_only_with_a_known_type():
    base = {"task": "t", "agents": {"a": {}}, "plan": [{"id": "x", "action": "y"}]}
    validator = VALIDATOR
    good = {**base, "actions": [{"name": "n", "params": ["?a: agent", "h: number = 0.05"],
                                 "stages": [{"name": "s"}]}]}
    bad = {**base, "actions": [{"name": "n", "params": ["h: colour"], "stages": [{"name": "s"}]}]}
    assert not list(validator.iter_errors(good))
    assert list(validator.iter_errors(bad))


ALL_SPECS = sorted({*CORPUS, *(Path(__file__).parents[2] / "specs").rglob("*.yaml"),
                    *(Path(__file__).parents[2] / "specs").rglob("*.goc")})


@pytest.mark.parametrize("path", ALL_SPECS, ids=lambda p: str(p.relative_to(p.parents[1])))
def test_comments_are_kept_in_place_and_the_result_is_stable(path):
    from gocmpc.spec.format import comments
    from gocmpc.spec.loader import syntax_of

    text, syntax = path.read_text(), syntax_of(path)
    kept = comments(text, syntax)
    for target, write in (("yaml", to_yaml), ("goc", to_goc)):
        out = write(load_spec(path), kept)
        again = parse_spec_text(out, f"w.{target}", target)
        assert again.model_dump() == load_spec(path).model_dump()
        written = comments(out, target)
        # all of them (entries may move, a spec's success before its disturbances: their
        # comments move with them)
        assert sorted(c.text for c in written) == sorted(c.text for c in kept)
        assert write(again, written) == out  # canonical: formatting it again changes nothing


def test_comments_go_before_the_entry_they_preceded():
    from gocmpc.spec.format import comments

    text = """# header
task t  # the name
agent a {
  # where it starts
  start [0.3, 0.0, 0.3]
  kind point  # the default: left out, its comment moves on
}
plan {
  # first
  s: pick(a, o)
}
object o { shape box }
# at the end
"""
    spec = parse_spec_text(text, "w.goc", "goc")
    out = to_goc(spec, comments(text, "goc"))
    assert out.startswith("# header\ntask t  # the name\n")
    assert "agent a {\n  # where it starts\n  start [0.3, 0, 0.3]\n" in out
    assert "plan {\n  # first\n  s: pick(a, o)\n}" in out
    assert out.rstrip().endswith("# at the end")
    as_yaml = to_yaml(spec, comments(text, "goc"))
    assert "agents:\n  a:\n    # where it starts\n    start: [0.3, 0, 0.3]\n" in as_yaml
    assert "plan:\n  # first\n  - id: s\n" in as_yaml
