"""The one table of expression operations: arity, shape rule, evaluation, printing.

Every operation an expression can hold is one :class:`Operator` in :data:`OPERATORS`:

- ``arity``: how many arguments (None: one or more);
- ``shape``: the result shape from the argument shapes (``()`` scalar, ``(n,)`` vector), or
  ValueError naming the mismatch;
- ``apply``: the value from the argument values and a *math namespace* (NumPy for checks
  against observations, CasADi for solvers: :data:`gocmpc.ir.expr.NUMPY`,
  :data:`gocmpc.problem.symbolic.CASADI`);
- printing: ``symbol`` and ``precedence`` for an infix operator of the spec language, else a
  call ``name(args)``;
- ``params``: for an operation the spec language offers as a function, its parameter names.

The IR (:mod:`gocmpc.ir.expr`) builds, checks and evaluates with it, the lowering
(:mod:`gocmpc.ir.lower`) reads the spec's functions and infix operators from it, the spec's
printer (:func:`gocmpc.spec.expr.to_text`) its precedences, and the ReKep importer the names it
may emit. A new function is one entry here. A base module: it imports nothing of gocmpc.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

Shape = tuple[int, ...]


def _same(shapes: Sequence[Shape], index: int | None) -> Shape:
    a, b = shapes
    if a == b or b == ():
        return a
    if a == ():
        return b
    raise ValueError(f"shapes {a} and {b} do not match")


def _first(shapes: Sequence[Shape], index: int | None) -> Shape:
    return shapes[0]


def _scalar(shapes: Sequence[Shape], index: int | None) -> Shape:
    return ()


def _vec(shape: Shape, what: str) -> None:
    if len(shape) != 1:
        raise ValueError(f"{what} needs a vector, got a scalar")


def _clip(shapes: Sequence[Shape], index: int | None) -> Shape:
    for s in shapes[1:]:
        if s != ():
            raise ValueError("clip bounds must be scalars")
    return shapes[0]


def _norm(shapes: Sequence[Shape], index: int | None) -> Shape:
    _vec(shapes[0], "norm")
    return ()


def _dot(shapes: Sequence[Shape], index: int | None) -> Shape:
    _vec(shapes[0], "dot")
    if shapes[0] != shapes[1]:
        raise ValueError(f"dot of shapes {shapes[0]} and {shapes[1]}")
    return ()


def _cross(shapes: Sequence[Shape], index: int | None) -> Shape:
    if shapes[0] != (3,) or shapes[1] != (3,):
        raise ValueError("cross needs two 3-vectors")
    return (3,)


def _mean_shape(shapes: Sequence[Shape], index: int | None) -> Shape:
    first = shapes[0]
    for s in shapes[1:]:
        if s != first:
            raise ValueError("mean of values with different shapes")
    return first


def _stack_shape(shapes: Sequence[Shape], index: int | None) -> Shape:
    for s in shapes:
        if s != ():
            raise ValueError("a vector literal holds scalars")
    return (len(shapes),)


def _index_shape(shapes: Sequence[Shape], index: int | None) -> Shape:
    _vec(shapes[0], "indexing")
    if index is None or not 0 <= index < shapes[0][0]:
        raise ValueError(f"index {index} out of range for a {shapes[0][0]}-vector")
    return ()


def _mean(a: list[Any], m: Any, index: int | None, shapes: Sequence[Shape]) -> Any:
    total = a[0]
    for x in a[1:]:
        total = total + x
    return total / len(a)


def _sumsq(a: list[Any], m: Any, index: int | None, shapes: Sequence[Shape]) -> Any:
    return m.dot(a[0], a[0]) if shapes[0] else a[0] * a[0]


#: ``apply(values, namespace, index, argument shapes) -> value``
Apply = Callable[[list[Any], Any, "int | None", Sequence[Shape]], Any]


@dataclass(frozen=True)
class Operator:
    """One operation (see the module docstring)."""

    name: str
    arity: int | None
    shape: Callable[[Sequence[Shape], int | None], Shape]
    apply: Apply
    symbol: str | None = None  # infix spelling in the spec language ("+")
    precedence: int = 0  # of the infix symbol: higher binds tighter
    associative: bool = False  # a op (b op c) == (a op b) op c, so printing may drop brackets
    params: tuple[str, ...] | None = None  # spec function parameters, if it is one

    def check(self, shapes: Sequence[Shape], index: int | None = None) -> Shape:
        """The result shape for arguments of ``shapes``; ValueError if they do not fit."""
        if self.arity is not None and len(shapes) != self.arity:
            raise ValueError(f"{self.name} takes {self.arity} argument"
                             f"{'s' if self.arity != 1 else ''}, got {len(shapes)}")
        if self.arity is None and not shapes:
            raise ValueError(f"{self.name} takes one or more arguments")
        return self.shape(shapes, index)


def _unary(fn: str) -> Apply:
    return lambda a, m, index, shapes: getattr(m, fn)(a[0])


def _binary(fn: str) -> Apply:
    return lambda a, m, index, shapes: getattr(m, fn)(a[0], a[1])


OPERATORS: dict[str, Operator] = {o.name: o for o in (
    Operator("add", 2, _same, lambda a, m, i, s: a[0] + a[1], "+", 1, associative=True),
    Operator("sub", 2, _same, lambda a, m, i, s: a[0] - a[1], "-", 1),
    Operator("mul", 2, _same, lambda a, m, i, s: a[0] * a[1], "*", 2, associative=True),
    Operator("div", 2, _same, lambda a, m, i, s: a[0] / a[1], "/", 2),
    Operator("neg", 1, _first, lambda a, m, i, s: -a[0]),
    Operator("square", 1, _first, lambda a, m, i, s: a[0] * a[0]),
    Operator("norm", 1, _norm, _unary("norm"), params=("v",)),
    Operator("dot", 2, _dot, _binary("dot"), params=("u", "v")),
    Operator("cross", 2, _cross, _binary("cross"), params=("u", "v")),
    Operator("abs", 1, _first, _unary("abs"), params=("x",)),
    Operator("sqrt", 1, _first, _unary("sqrt"), params=("x",)),
    Operator("min", 2, _same, _binary("minimum"), params=("a", "b")),
    Operator("max", 2, _same, _binary("maximum"), params=("a", "b")),
    Operator("clip", 3, _clip, lambda a, m, i, s: m.minimum(m.maximum(a[0], a[1]), a[2]),
             params=("x", "low", "high")),
    Operator("arccos", 1, _first, _unary("arccos"), params=("x",)),
    Operator("cos", 1, _first, _unary("cos"), params=("x",)),
    Operator("sin", 1, _first, _unary("sin"), params=("x",)),
    Operator("mean", None, _mean_shape, _mean),
    Operator("stack", None, _stack_shape, lambda a, m, i, s: m.stack(a)),
    Operator("index", 1, _index_shape, lambda a, m, i, s: m.index(a[0], i)),
    Operator("sum", 1, _scalar, _unary("sum")),
    Operator("sumsq", 1, _scalar, _sumsq),
)}

#: infix symbol of the spec language -> its operator ("+" -> add)
INFIX: dict[str, Operator] = {o.symbol: o for o in OPERATORS.values() if o.symbol}
#: precedence of each infix symbol (for printing with the fewest parentheses)
PRECEDENCE: dict[str, int] = {s: o.precedence for s, o in INFIX.items()}
#: the operations the spec language offers as functions, by name
FUNCTIONS: dict[str, Operator] = {n: o for n, o in OPERATORS.items() if o.params is not None}


def operator(name: str) -> Operator:
    """The operator called ``name``; ValueError for an unknown one."""
    try:
        return OPERATORS[name]
    except KeyError:
        raise ValueError(f"unknown operation {name}") from None
