"""Per-agent angular limits: the spec sets them, the IR carries them (with the one default),
the writers keep them and a bad value is an error at its key."""

from pathlib import Path

import pytest

from gocmpc.errors import SpecError
from gocmpc.ir.compile import compile_spec
from gocmpc.ir.settings import AgentDefaults
from gocmpc.spec.format import to_goc, to_yaml
from gocmpc.spec.loader import parse_spec_text
from gocmpc.spec.schema import json_schema

STACKING = (Path(__file__).parents[2] / "specs" / "block_stacking.yaml").read_text()
LEFT = "start: [0.30, -0.35, 0.30]}"


def _spec(extra: str):
    return parse_spec_text(STACKING.replace(LEFT, LEFT[:-1] + extra + "}"), "s.yaml", "yaml")


def test_each_agent_has_its_own_angular_limits():
    goc = compile_spec(_spec(", max_angular_speed: 1.5, max_angular_accel: 3.0"))
    assert (goc.agent("left").max_angular_speed, goc.agent("left").max_angular_accel) == (1.5, 3.0)
    assert (goc.agent("right").max_angular_speed, goc.agent("right").max_angular_accel) == (
        AgentDefaults().max_angular_speed, AgentDefaults().max_angular_accel)


@pytest.mark.parametrize("write, syntax", [(to_goc, "goc"), (to_yaml, "yaml")])
def test_writers_keep_the_limits(write, syntax):
    text = write(_spec(", max_angular_speed: 1.5"))
    assert compile_spec(parse_spec_text(text, f"s.{syntax}", syntax)).agent(
        "left").max_angular_speed == 1.5
    assert "max_angular_speed" not in write(_spec(""))  # a default is not written


def test_a_non_positive_limit_is_an_error_at_its_line():
    with pytest.raises(SpecError) as e:
        _spec(", max_angular_accel: 0")
    assert "max_angular_accel" in e.value.first.message
    assert e.value.first.span.line == 8


def test_the_schema_documents_them():
    agent = json_schema()["$defs"]["AgentDecl"]["properties"]
    assert "rad/s" in agent["max_angular_speed"]["description"]
