"""The symbolic expression IR of constraints: typed, shaped, hashable, evaluable.

The compiler lowers every named relation (``above``, ``offset``, ``align``...) into these few
operations (one table, :mod:`gocmpc.operators`: arity, shape rule, evaluation, printing), so
later stages need only one evaluator. :func:`evaluate` runs an expression
with a *math namespace*: :data:`NUMPY` for checks against observations, or the CasADi one in
:mod:`gocmpc.problem.symbolic` for building solvers. User text is never ``eval``-ed.

Shapes are ``()`` for scalars and ``(n,)`` for vectors (keypoints and end-effectors are
``(3,)``, in metres, world frame).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from gocmpc.operators import OPERATORS, Shape, operator
from gocmpc.source import Span


@dataclass(frozen=True)
class AgentRef:
    """Who a constraint is about: a named agent, or an assignable subtask's slot."""

    name: str  # agent name, or subtask id when ``slot`` is true
    slot: bool = False

    def __str__(self) -> str:
        return f"<{self.name}>" if self.slot else self.name

    def resolve(self, assignment: Mapping[str, str]) -> str:
        """The concrete agent under ``assignment`` (subtask id -> agent name)."""
        return assignment[self.name] if self.slot else self.name

    def resolved(self, assignment: Mapping[str, str]) -> str | None:
        """:meth:`resolve`, or None while ``assignment`` leaves this slot open."""
        return assignment.get(self.name) if self.slot else self.name


@dataclass(frozen=True)
class Expr:
    shape: Shape

    def children(self) -> tuple[Expr, ...]:
        return ()

    def walk(self) -> Iterator[Expr]:
        yield self
        for c in self.children():
            yield from c.walk()


@dataclass(frozen=True)
class Const(Expr):
    value: tuple[float, ...]  # flattened; () shape -> one element


@dataclass(frozen=True)
class KeypointPos(Expr):
    """World position of ``object.keypoint`` at the time the constraint is evaluated."""

    object: str
    keypoint: str

    @property
    def key(self) -> str:
        return f"{self.object}.{self.keypoint}"


@dataclass(frozen=True)
class AgentPos(Expr):
    """End-effector position of an agent, (3,)."""

    agent: AgentRef


@dataclass(frozen=True)
class AgentAngle(Expr):
    """End-effector roll, pitch or yaw, rad (only those the agent's ``dof`` controls vary)."""

    agent: AgentRef
    axis: Literal["roll", "pitch", "yaw"]


@dataclass(frozen=True)
class Op(Expr):
    """An operation of :data:`gocmpc.operators.OPERATORS` applied to arguments."""

    name: str
    args: tuple[Expr, ...]
    index: int | None = None  # for "index"

    def children(self) -> tuple[Expr, ...]:
        return self.args


ConstraintKind = Literal["le", "eq", "holding", "gripper"]


@dataclass(frozen=True)
class Constraint:
    """A relation lowered to ``residual <= 0`` (``le``) or ``|residual| <= tol`` (``eq``).

    ``holding`` constraints say ``agent`` keeps ``keypoints`` rigidly attached (checked from
    observations against the grasp offset; structural in the waypoint problem). ``gripper``
    constraints say the agent's gripper is ``closed`` (``tol`` 1) or open (``tol`` 0).

    A relation with a tolerance band (``at``/``offset`` with ``tol``, ``near``, ``align``,
    ``tilt``) also has ``aim``, an expression that is zero in the middle of the band, and
    ``band`` > 0, the band's half-width in ``aim``'s units: the waypoint problem pulls
    ``aim`` towards zero, so a waypoint lies in the middle of what the relation accepts, not
    on the edge nearest the agent, where tracking error and noise put it outside. Neither
    takes part in the relation's checks.
    """

    kind: ConstraintKind
    label: str
    span: Span | None = field(compare=False, repr=False)
    residual: Expr | None = None
    tol: float = 0.0
    agent: AgentRef | None = None
    keypoints: tuple[str, ...] = ()
    aim: Expr | None = field(default=None, compare=False, repr=False)
    band: float = field(default=0.0, compare=False, repr=False)

    def symbols(self) -> Iterator[Expr]:
        if self.residual is not None:
            for e in self.residual.walk():
                if isinstance(e, (KeypointPos, AgentPos, AgentAngle)):
                    yield e

    def agents(self) -> set[AgentRef]:
        out = {e.agent for e in self.symbols() if isinstance(e, (AgentPos, AgentAngle))}
        if self.agent is not None:
            out.add(self.agent)
        return out

    def keypoint_keys(self) -> set[str]:
        out = {e.key for e in self.symbols() if isinstance(e, KeypointPos)}
        out.update(self.keypoints)
        return out


# ----------------------------------------------------------------------------- operations

def op(name: str, *args: Expr, index: int | None = None) -> Op:
    """Build an operation, checking shapes (ValueError on mismatch)."""
    shape = operator(name).check([a.shape for a in args], index)
    return Op(shape, name, tuple(args), index)


def const(value: Any) -> Const:
    arr = np.asarray(value, dtype=float)
    if arr.ndim > 1:
        raise ValueError("constants are scalars or vectors")
    return Const(tuple(arr.shape), tuple(float(x) for x in arr.ravel()))


def keypoint(obj: str, kp: str) -> KeypointPos:
    return KeypointPos((3,), obj, kp)


def agent_pos(agent: AgentRef) -> AgentPos:
    return AgentPos((3,), agent)


def agent_angle(agent: AgentRef, axis: Literal["roll", "pitch", "yaw"]) -> AgentAngle:
    return AgentAngle((), agent, axis)


# ----------------------------------------------------------------------------- evaluation

@dataclass(frozen=True)
class MathNamespace:
    """The primitive functions an evaluator needs; NumPy and CasADi each provide one."""

    const: Callable[[Const], Any]
    norm: Callable[[Any], Any]
    dot: Callable[[Any, Any], Any]
    cross: Callable[[Any, Any], Any]
    minimum: Callable[[Any, Any], Any]
    maximum: Callable[[Any, Any], Any]
    stack: Callable[[list[Any]], Any]
    index: Callable[[Any, int], Any]
    sum: Callable[[Any], Any]
    abs: Callable[[Any], Any]
    sqrt: Callable[[Any], Any]
    arccos: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    sin: Callable[[Any], Any]


def _np_const(c: Const) -> Any:
    return np.array(c.value, dtype=float).reshape(c.shape) if c.shape else c.value[0]


NUMPY = MathNamespace(
    const=_np_const,
    norm=lambda x: float(np.linalg.norm(x)),
    dot=lambda a, b: float(np.dot(a, b)),
    cross=lambda a, b: np.cross(a, b),
    minimum=np.minimum,
    maximum=np.maximum,
    stack=lambda xs: np.array([float(x) for x in xs]),
    index=lambda x, i: x[i],
    sum=lambda x: float(np.sum(x)),
    abs=np.abs,
    sqrt=np.sqrt,
    arccos=lambda x: np.arccos(np.clip(x, -1.0, 1.0)),
    cos=np.cos,
    sin=np.sin,
)


def evaluate(expr: Expr, lookup: Callable[[Expr], Any], m: MathNamespace = NUMPY) -> Any:
    """Evaluate ``expr``; ``lookup`` gives the value of each symbol (keypoint, agent pose)."""
    cache: dict[int, Any] = {}

    def ev(e: Expr) -> Any:
        k = id(e)
        if k in cache:
            return cache[k]
        if isinstance(e, Const):
            r = m.const(e)
        elif isinstance(e, (KeypointPos, AgentPos, AgentAngle)):
            r = lookup(e)
        elif isinstance(e, Op):
            a = [ev(x) for x in e.args]
            r = _apply(e, a, m)
        else:  # pragma: no cover - closed hierarchy
            raise TypeError(e)
        cache[k] = r
        return r

    return ev(expr)


def _apply(e: Op, a: list[Any], m: MathNamespace) -> Any:
    return OPERATORS[e.name].apply(a, m, e.index, [x.shape for x in e.args])


def to_text(expr: Expr) -> str:
    """A readable rendering of an IR expression (for graphs and logs)."""
    if isinstance(expr, Const):
        vals = [f"{v:g}" for v in expr.value]
        return vals[0] if not expr.shape else "[" + ", ".join(vals) + "]"
    if isinstance(expr, KeypointPos):
        return expr.key
    if isinstance(expr, AgentPos):
        return f"{expr.agent}.ee"
    if isinstance(expr, AgentAngle):
        return f"{expr.agent}.{expr.axis}"
    assert isinstance(expr, Op)
    symbol = OPERATORS[expr.name].symbol
    if symbol is not None:
        return f"({to_text(expr.args[0])} {symbol} {to_text(expr.args[1])})"
    if expr.name == "neg":
        return f"-{to_text(expr.args[0])}"
    if expr.name == "index":
        return f"{to_text(expr.args[0])}[{expr.index}]"
    if expr.name == "stack":
        return "[" + ", ".join(to_text(a) for a in expr.args) + "]"
    return f"{expr.name}({', '.join(to_text(a) for a in expr.args)})"
