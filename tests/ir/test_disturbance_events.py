"""A disturbance's `on: complete ...` names a stage or a whole step (its last stage)."""

from __future__ import annotations

from pathlib import Path

import pytest

from gocmpc.errors import SpecError
from gocmpc.ir.compile import compile_spec
from gocmpc.spec.loader import parse_spec_text

SPEC = Path(__file__).resolve().parents[2] / "specs" / "examples" / "carry_over_wall.yaml"


def _compiled(on: str):
    text = SPEC.read_text().replace("on: complete over_wall.lift", f"on: {on}")
    assert f"on: {on}" in text
    return compile_spec(parse_spec_text(text, str(SPEC), "yaml"))


def test_complete_on_a_whole_step_waits_for_its_last_stage():
    goc = _compiled("complete over_wall")
    (push,) = goc.disturbances
    kind, node = push.on
    assert kind == "complete" and node.startswith("over_wall.")
    inside = [n for n in goc.graph.nodes if n.startswith("over_wall.")]
    assert node in inside and not any(m in inside for m in goc.graph.successors(node))
    assert _compiled("complete over_wall.lift").disturbances[0].on == ("complete",
                                                                        "over_wall.lift")


def test_complete_on_an_unknown_step_names_it():
    with pytest.raises(SpecError, match="no node or step 'over_the_wall'"):
        _compiled("complete over_the_wall")
