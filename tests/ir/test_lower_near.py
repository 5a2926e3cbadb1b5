"""``near(p, q, tol)``: its residual is in metres (|d| - tol to first order), so the MPC's
epsilon (m) is added to a distance, not to a squared distance."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gocmpc.errors import SpecError
from gocmpc.ir.compile import compile_spec
from gocmpc.ir.expr import KeypointPos, evaluate
from gocmpc.spec.loader import load_spec, parse_spec_text

SPECS = Path(__file__).resolve().parents[2] / "specs"


def _red_on_blue():
    goc = compile_spec(load_spec(SPECS / "block_stacking.yaml"))
    (c,) = [c for c in goc.success if c.label.startswith("near(red.center")]
    return c


@pytest.mark.parametrize("gap", [0.0, 0.01, 0.015, 0.02, 0.05, 0.14])
def test_near_residual_is_a_distance_in_metres(gap: float) -> None:
    c = _red_on_blue()  # near(red.center, blue.center + [0, 0, 0.05], 0.015)
    blue = np.array([0.33, 0.0, 0.025])
    red = blue + [0.0, 0.0, 0.05] + [gap, 0.0, 0.0]
    pos = {"red.center": red, "blue.center": blue}

    def lookup(sym):
        assert isinstance(sym, KeypointPos)
        return pos[sym.key]

    r = float(np.max(evaluate(c.residual, lookup)))
    assert (r <= 1e-12) == (gap <= 0.015)
    # (|d|^2 - t^2) / 2t: exact at the boundary, within (|d| - t)^2 / 2t of |d| - t elsewhere
    assert r == pytest.approx(gap - 0.015, abs=(gap - 0.015) ** 2 / 0.03 + 1e-12)
    # with the controller's 2 cm epsilon a block 14 cm off no longer passes
    if gap >= 0.05:
        assert r > 0.02


def test_near_needs_a_positive_tolerance() -> None:
    text = (SPECS / "block_stacking.yaml").read_text().replace(
        "near(blue.center, [0.33, 0.0, 0.025], 0.02)", "near(blue.center, [0.33, 0.0, 0.025], 0)")
    with pytest.raises(SpecError) as e:
        compile_spec(parse_spec_text(text, "stack.yaml", "yaml"))
    assert "tolerance > 0" in str(e.value)
    assert "stack.yaml:" in str(e.value)
