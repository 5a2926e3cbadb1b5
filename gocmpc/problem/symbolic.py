"""CasADi side of the expression IR: a math namespace and rigid-body helpers on SX."""

from __future__ import annotations

import casadi as ca

from gocmpc.ir.expr import Const, MathNamespace


def _const(c: Const) -> ca.SX:
    return ca.SX(ca.DM(list(c.value))) if c.shape else ca.SX(c.value[0])


def _stack(xs: list) -> ca.SX:
    return ca.vertcat(*xs)


#: m: how far a relation's norm may be off in the solver. |v| has no derivative at v = 0
#: (CasADi's is 0/0, NaN), and the solver evaluates a norm there whenever two points start
#: at one guess, inside a sum, a max or anything else that cannot be squared
#: (:func:`gocmpc.ir.lower._rows` squares the bounds). sqrt(|v|^2 + e^2) - e is within e of
#: |v| (e^2 / 2|v| off at |v|), a micrometre against millimetre tolerances, and its
#: curvature, at most 1/e, only that large within micrometres of zero.
NORM_EPS = 1e-6

CASADI = MathNamespace(
    const=_const,
    norm=lambda x: smooth_norm(x, NORM_EPS),
    dot=ca.dot,
    cross=ca.cross,
    minimum=ca.fmin,
    maximum=ca.fmax,
    stack=_stack,
    index=lambda x, i: x[i],
    sum=ca.sum1,
    abs=ca.fabs,
    sqrt=ca.sqrt,
    # clipped: the derivative of arccos is unbounded at +-1
    arccos=lambda x: ca.acos(ca.fmin(ca.fmax(x, -1.0 + 1e-9), 1.0 - 1e-9)),
    cos=ca.cos,
    sin=ca.sin,
)


def smooth_norm(v: ca.SX, eps: float = 1e-3) -> ca.SX:
    """|v| with a finite gradient at zero (sqrt(|v|^2 + eps^2) - eps)."""
    return ca.sqrt(ca.sumsqr(v) + eps * eps) - eps
