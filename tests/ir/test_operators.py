"""The operator table: every operation evaluates the same in NumPy and CasADi, shape rules
refuse what does not fit, and the spec's functions and infix symbols come from the table."""

import casadi as ca
import numpy as np
import pytest

from gocmpc.ir import expr as ir
from gocmpc.ir.lower import FUNCTIONS as LOWERED
from gocmpc.operators import FUNCTIONS, INFIX, OPERATORS
from gocmpc.problem.symbolic import CASADI

U = ir.const([0.3, -0.2, 0.5])
V = ir.const([0.1, 0.4, -0.3])
X = ir.const(0.25)
#: arguments for each operation, valid for its shape rule
ARGS = {
    "add": (U, V), "sub": (U, V), "mul": (U, X), "div": (U, X), "neg": (U,), "square": (X,),
    "norm": (U,), "dot": (U, V), "cross": (U, V), "abs": (V,), "sqrt": (X,), "min": (U, V),
    "max": (U, V), "clip": (U, ir.const(-0.1), ir.const(0.2)), "arccos": (X,), "cos": (X,),
    "sin": (X,), "mean": (U, V, U), "stack": (X, X), "sum": (U,), "sumsq": (U,),
    "index": (U,),
}


@pytest.mark.parametrize("name", sorted(OPERATORS))
def test_numpy_and_casadi_agree(name):
    e = ir.op(name, *ARGS[name], index=1) if name == "index" else ir.op(name, *ARGS[name])
    numeric = np.asarray(ir.evaluate(e, lambda s: None), float).ravel()
    symbolic = np.asarray(ca.DM(ir.evaluate(e, lambda s: None, CASADI)).full(), float).ravel()
    assert numeric.size == max(1, int(np.prod(e.shape)))
    assert np.allclose(numeric, symbolic, atol=1e-12)


def test_shape_rules_refuse_what_does_not_fit():
    with pytest.raises(ValueError, match="3-vectors"):
        ir.op("cross", U, X)
    with pytest.raises(ValueError, match="takes 2 arguments"):
        ir.op("dot", U)
    with pytest.raises(ValueError, match="unknown operation"):
        ir.op("tan", X)


def test_the_spec_language_reads_its_functions_and_symbols_from_the_table():
    assert set(FUNCTIONS) <= set(LOWERED)
    assert set(INFIX) == {"+", "-", "*", "/"}
    text = ir.to_text(ir.op("sub", X, ir.op("mul", X, X)))
    assert text == "(0.25 - (0.25 * 0.25))"
