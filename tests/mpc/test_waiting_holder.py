"""An agent whose next stage waits for another agent's, with an object in hand, waits where
it is. It used to be planned back to its start pose like an agent without work: a user's
wipe (session 9 trial, specs/examples/wipe_stroke.goc ordered the first way) lifted its
sponge 11 cm off the strip while the other arm cleared it, breaking the stroke's path
relation (`height(o.center) <= 0.035`) and re-opening the stage that put it down."""

from __future__ import annotations

from pathlib import Path

import pytest

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import parse_spec_text

pytestmark = pytest.mark.slow

WIPE = Path(__file__).resolve().parents[2] / "specs" / "examples" / "wipe_stroke.goc"


def test_a_holder_waiting_for_the_other_arm_keeps_its_object_where_it_put_it():
    text = WIPE.read_text()
    assert "order clear.retreat < w.down" in text
    text = text.replace("order clear.retreat < w.down", "order clear.retreat < w.stroke")
    goc = compile_spec(parse_spec_text(text, "wipe.goc", "goc"))
    heights: list[float] = []
    state = {"down": False, "stroked": False}

    def on_cycle(obs, res):
        for e in res.events:
            if e.kind == "complete" and e.node == "w.down":
                state["down"] = True
            if e.kind == "complete" and e.node == "w.stroke":
                state["stroked"] = True
        if state["down"] and not state["stroked"]:
            heights.append(float(obs.keypoints["sponge.center"][2]))

    r = run_episode(goc, KinematicWorld(), seed=0, on_cycle=on_cycle)
    assert r.success, r.reason
    assert not [e for e in r.events if e.kind == "reopen"]
    assert r.path_violations == []
    assert heights and max(heights) <= 0.035 + goc.settings.epsilon
