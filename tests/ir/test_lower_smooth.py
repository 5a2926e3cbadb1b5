"""Comparisons held in smooth rows (``gocmpc.ir.lower._rows``): ``max(a, b) + k <= 0`` one
row per argument, ``|x| <= R`` two half-spaces, ``norm(v) <= R`` and ``>= R`` squared; the rows hold
exactly when the comparison does (max and abs: their largest row *is* the residual; norms:
equal to first order at the boundary), and none has a kink or a point without a gradient
inside its set, where the waypoint solver (interior point) is drawn to."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gocmpc.ir.compile import compile_spec
from gocmpc.ir.expr import KeypointPos, Op, evaluate
from gocmpc.spec.loader import parse_spec_text

SPECS = Path(__file__).resolve().parents[2] / "specs"
D = "(cloth.c3 - cloth.c1)"

CASES = {  # relation -> (rows, the residual as a function of d = c3 - c1, exact max?)
    f"max(norm([{D}[0], {D}[1]]) - 0.01, abs({D}[2] - 0.05) - 0.01) <= 0.0125":
        (3, lambda d: max(np.hypot(d[0], d[1]) - 0.0225, abs(d[2] - 0.05) - 0.0225), False),
    f"abs({D}[2]) <= 0.03": (2, lambda d: abs(d[2]) - 0.03, True),
    f"max({D}[0], {D}[1]) <= 0.02": (2, lambda d: max(d[0], d[1]) - 0.02, True),
    f"0.01 + abs({D}[0]) <= 0.05": (2, lambda d: abs(d[0]) - 0.04, True),
    f"norm({D}) <= 0.1": (1, lambda d: np.linalg.norm(d) - 0.1, False),
    f"sqrt(dot({D}, {D})) - 0.02 <= 0.08": (1, lambda d: np.linalg.norm(d) - 0.1, False),
    "distance(cloth.c1, cloth.c3) <= 0.1": (1, lambda d: np.linalg.norm(d) - 0.1, False),
    # norm >= R squared too: its kink is outside the set, but the solver starts there
    f"norm({D}) >= 0.1": (1, lambda d: 0.1 - np.linalg.norm(d), False),
    "distance(cloth.c1, cloth.c3) >= 0.1": (1, lambda d: 0.1 - np.linalg.norm(d), False),
    # left as it is: min (a disjunction)
    f"min({D}[0], {D}[1]) <= 0.02": (1, lambda d: min(d[0], d[1]) - 0.02, True),
}


def _success(relation: str):
    text = (SPECS / "cloth_folding.yaml").read_text()
    text = text.replace("- distance(cloth.c2, cloth.c3) <= 0.03", f"- {relation}")
    return compile_spec(parse_spec_text(text, "smooth.yaml", "yaml")).success[-1]


def _value(c, d: np.ndarray) -> np.ndarray:
    c1 = np.array([0.4, 0.0, 0.1])
    pos = {"cloth.c1": c1, "cloth.c3": c1 + d}

    def lookup(sym):
        assert isinstance(sym, KeypointPos)
        return pos[sym.key]

    return np.atleast_1d(np.asarray(evaluate(c.residual, lookup), float))


@pytest.mark.parametrize("relation", list(CASES))
def test_a_comparison_is_held_in_rows_that_hold_exactly_when_it_does(relation: str) -> None:
    rows, truth, exact = CASES[relation]
    c = _success(relation)
    assert c.kind == "le" and c.residual.shape == (() if rows == 1 else (rows,))
    rng = np.random.default_rng(7)
    for d in rng.uniform(-0.12, 0.12, (300, 3)):
        r, t = _value(c, d).max(), truth(d)
        if abs(t) > 1e-9:
            assert (r <= 0.0) == (t <= 0.0), (d, r, t)
        if exact:
            assert r == pytest.approx(t, abs=1e-12)
        elif abs(t) < 1e-3:  # first order at the boundary: metres
            assert r == pytest.approx(t, abs=0.1 * abs(t) + 1e-9)


def test_no_row_keeps_a_norm_or_abs_that_the_split_removed() -> None:
    c = _success(f"max(norm([{D}[0], {D}[1]]) - 0.01, abs({D}[2] - 0.05) - 0.01) <= 0.0125")
    names = {e.name for e in c.residual.walk() if isinstance(e, Op)}
    assert not names & {"max", "abs", "norm", "sqrt"}
