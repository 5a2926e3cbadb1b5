"""Lowering of spec expressions into the expression IR: name resolution, types, shapes.

The vocabulary (documented in docs/spec-language.md):

values
    ``obj.kp`` keypoint (3,); ``obj`` alone means ``obj.center``; ``?a.ee`` / ``left.ee``
    end-effector (3,); ``?a.roll|pitch|yaw`` angles; ``?a.x_axis|y_axis|z_axis`` the tool
    frame's axes (3,), ``z_axis`` the way the gripper points; numbers; ``[x, y, z]`` vectors;
    ``+ - * /``, ``v[i]``; ``norm dot cross mean abs sqrt min max clip arccos cos sin``;
    ``distance(p, q)``, ``height(p)``, ``angle(u, v)``.
relations
    ``a <= b``, ``a >= b``, ``a < b``, ``a > b``, ``a == b``;
    ``at(p, q, tol=0)``, ``offset(p, q, v, tol=0)``, ``near(p, q, tol=0.01)``,
    ``above(p, q, gap=0)``, ``below(p, q, gap=0)``, ``align(v, axis, tol=0.1)``,
    ``tilt(v, angle, tol=0.1)``, ``inside(p, lower, upper)``, ``holding(?a, obj)``,
    ``gripper_open(?a)``, ``gripper_closed(?a)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from gocmpc.errors import Diagnostic
from gocmpc.ir import expr as ir
from gocmpc.ir.expr import AgentRef, Constraint, Expr
from gocmpc.ir.refs import KeypointRef
from gocmpc.operators import FUNCTIONS as SPEC_FUNCTIONS
from gocmpc.operators import INFIX
from gocmpc.rotation import AXES
from gocmpc.source import Span
from gocmpc.spec import expr as sx


class LoweringError(Exception):
    """Internal: carries one diagnostic up to the compiler, which collects them."""

    def __init__(self, diagnostic: Diagnostic):
        super().__init__(diagnostic.message)
        self.diagnostic = diagnostic


def _fail(message: str, span: Span | None, hint: str | None = None) -> LoweringError:
    return LoweringError(Diagnostic(message, span, hint))


@dataclass(frozen=True)
class ObjectValue:
    """A name that denotes an object (so ``holding``/``grasp`` can take it)."""

    name: str


@dataclass(frozen=True)
class Binding:
    """What a schema parameter is bound to in one plan step."""

    kind: str  # agent | object | keypoint | vector | number
    agent: AgentRef | None = None
    object: str | None = None
    keypoint: str | None = None  # "obj.kp"
    value: tuple[float, ...] | None = None
    #: a vector argument written as an expression over keypoints (``bin.center + [0, 0,
    #: 0.03]``), lowered in the plan's scope; its value follows the keypoints it names
    expr: Expr | None = None


@dataclass
class Scope:
    """Names visible in one constraint: parameters, agents, objects and their keypoints."""

    params: Mapping[str, Binding]
    agents: Mapping[str, object]
    objects: Mapping[str, Mapping[str, object]]  # object -> keypoint names

    def keypoint(self, obj: str, kp: str, span: Span) -> Expr:
        kps = self.objects[obj]
        if kp not in kps:
            raise _fail(f"object '{obj}' has no keypoint '{kp}'", span,
                        hint="keypoints: " + ", ".join(sorted(kps)))
        return ir.keypoint(obj, kp)

    def object_center(self, obj: str, span: Span) -> Expr:
        if "center" not in self.objects[obj]:
            raise _fail(f"'{obj}' stands for {obj}.center, but it has no keypoint 'center'", span,
                        hint="name a keypoint: " + ", ".join(f"{obj}.{k}" for k in self.objects[obj]))
        return ir.keypoint(obj, "center")


Value = Expr | AgentRef | ObjectValue


def lower_value(node: sx.ExprNode, scope: Scope) -> Value:
    """Resolve names and build IR for an expression (not a relation)."""
    match node:
        case sx.Num(value=v):
            return ir.const(v)
        case sx.Vec(items=items):
            vals = [_expr(lower_value(i, scope), i.span) for i in items]
            if all(isinstance(v, ir.Const) and v.shape == () for v in vals):
                return ir.const([v.value[0] for v in vals])
            return _op("stack", vals, node.span)
        case sx.Ref(parts=parts):
            return _ref(parts, node.span, scope)
        case sx.BinOp(op=o, left=left, right=right):
            name = INFIX[o].name
            a = _expr(lower_value(left, scope), left.span)
            b = _expr(lower_value(right, scope), right.span)
            return _op(name, [a, b], node.span)
        case sx.Neg(arg=arg):
            return _op("neg", [_expr(lower_value(arg, scope), arg.span)], node.span)
        case sx.Index(base=base, index=index):
            b = _expr(lower_value(base, scope), base.span)
            if not isinstance(index, sx.Num) or not float(index.value).is_integer():
                raise _fail("an index must be a whole number", index.span)
            try:
                return ir.op("index", b, index=int(index.value))
            except ValueError as e:
                raise _fail(str(e), node.span) from None
        case sx.Call():
            if node.name in RELATIONS:
                raise _fail(f"'{node.name}' is a relation, not a value", node.span,
                            hint="relations stand alone as constraints")
            fn = FUNCTIONS.get(node.name)
            if fn is None:
                raise _fail(f"unknown function '{node.name}'", node.span,
                            hint="functions: " + ", ".join(sorted(FUNCTIONS)))
            return fn(node, scope)
        case sx.Compare():
            raise _fail("a comparison cannot be used as a value", node.span)
    raise _fail("unsupported expression", node.span)  # pragma: no cover


def _expr(v: Value, span: Span) -> Expr:
    if isinstance(v, AgentRef):
        raise _fail(f"agent {v} is not a value here; write {v}.ee for its position", span)
    if isinstance(v, ObjectValue):  # pragma: no cover - _ref turns objects into centres
        raise _fail(f"object {v.name} is not a value here", span)
    return v


def _op(name: str, args: list[Expr], span: Span, index: int | None = None) -> Expr:
    try:
        return ir.op(name, *args, index=index)
    except ValueError as e:
        raise _fail(f"{_OP_LABEL.get(name, name)}: {e}", span) from None


#: how an error names an operation: its infix symbol, "vector" for a literal, else its name
_OP_LABEL = {o.name: f"'{s}'" for s, o in INFIX.items()} | {"stack": "vector"}


def _ref(parts: tuple[str, ...], span: Span, scope: Scope) -> Value:
    head, rest = parts[0], parts[1:]
    binding = scope.params.get(head)
    if head.startswith("?") and binding is None:
        raise _fail(f"unknown agent variable '{head}'", span,
                    hint="declare it as a parameter: (" + head + ": agent, ...)")
    if binding is not None:
        if binding.kind == "agent":
            return _agent_attr(binding.agent, rest, span, head)
        if binding.kind == "object":
            return _object_attr(binding.object, rest, span, scope)
        if rest:
            raise _fail(f"'{head}' is a {binding.kind}; it has no '.{rest[0]}'", span)
        if binding.kind == "keypoint":
            ref = KeypointRef.parse(binding.keypoint)
            return scope.keypoint(ref.object, ref.keypoint, span)
        if binding.expr is not None:
            return binding.expr
        return ir.const(binding.value if binding.kind == "vector" else binding.value[0])
    if head in scope.agents:
        return _agent_attr(AgentRef(head), rest, span, head)
    if head in scope.objects:
        return _object_attr(head, rest, span, scope)
    known = sorted(set(scope.params) | set(scope.agents) | set(scope.objects))
    raise _fail(f"unknown name '{head}'", span, hint="known: " + ", ".join(known) if known else None)


def _agent_attr(agent: AgentRef, rest: tuple[str, ...], span: Span, head: str) -> Value:
    if not rest:
        return agent
    if len(rest) == 1 and rest[0] == "ee":
        return ir.agent_pos(agent)
    if len(rest) == 1 and rest[0] in AXES:
        return ir.agent_angle(agent, rest[0])
    if len(rest) == 1 and rest[0] in TOOL_AXES:
        return tool_axis(agent, rest[0])
    raise _fail(f"agent '{head}' has no attribute '{'.'.join(rest)}'", span,
                hint="agents have .ee, .roll, .pitch, .yaw, .x_axis, .y_axis, .z_axis")


#: the tool frame's axes in the world, as unit 3-vectors: ``z_axis`` points from the flange
#: through the fingers (straight down, [0, 0, -1], at zero angles), ``x_axis`` is [1, 0, 0]
#: and ``y_axis`` [0, -1, 0] at zero angles (the UR5e tool frame: x along the world x, the
#: gripper closing along y)
TOOL_AXES = ("x_axis", "y_axis", "z_axis")


def tool_axis(agent: AgentRef, name: str) -> Expr:
    """A column of R(roll, pitch, yaw) @ diag(1, -1, -1): the tool frame at the agent's
    angles, R = Rz(yaw) Ry(pitch) Rx(roll) (:func:`gocmpc.ir.scene.rotation_matrix`). It is
    built from the agent's angle symbols, so NumPy and CasADi evaluate it alike; angles the
    agent's ``dof`` does not control are 0 there."""
    r, p, y = (ir.agent_angle(agent, a) for a in AXES)
    cr, sr = ir.op("cos", r), ir.op("sin", r)
    cp, sp = ir.op("cos", p), ir.op("sin", p)
    cy, sy = ir.op("cos", y), ir.op("sin", y)

    def mul(*xs: Expr) -> Expr:
        out = xs[0]
        for x in xs[1:]:
            out = ir.op("mul", out, x)
        return out

    add, sub, neg = (lambda a, b: ir.op("add", a, b)), (lambda a, b: ir.op("sub", a, b)), \
        (lambda a: ir.op("neg", a))
    if name == "x_axis":  # R e_x
        col = [mul(cy, cp), mul(sy, cp), neg(sp)]
    elif name == "y_axis":  # -R e_y
        col = [neg(sub(mul(cy, sp, sr), mul(sy, cr))), neg(add(mul(sy, sp, sr), mul(cy, cr))),
               neg(mul(cp, sr))]
    else:  # -R e_z
        col = [neg(add(mul(cy, sp, cr), mul(sy, sr))), neg(sub(mul(sy, sp, cr), mul(cy, sr))),
               neg(mul(cp, cr))]
    return ir.op("stack", *col)


def _object_attr(obj: str, rest: tuple[str, ...], span: Span, scope: Scope) -> Value:
    if not rest:
        return scope.object_center(obj, span)
    if len(rest) > 1:
        raise _fail(f"'{obj}.{'.'.join(rest)}' is not a keypoint", span)
    return scope.keypoint(obj, rest[0], span)


# ----------------------------------------------------------------------------- functions

def _args(node: sx.Call, scope: Scope, names: list[str], defaults: dict[str, float] | None = None
          ) -> list[Expr]:
    """Positional/keyword arguments of a call as IR, in the order of ``names``."""
    defaults = defaults or {}
    given: dict[str, sx.ExprNode] = {}
    if len(node.args) > len(names):
        raise _fail(f"{node.name}() takes {len(names)} argument{'s' * (len(names) != 1)}, "
                    f"got {len(node.args) + len(node.kwargs)}", node.span,
                    hint=f"{node.name}({', '.join(names)})")
    for n, a in zip(names, node.args, strict=False):
        given[n] = a
    for k, v in node.kwargs:
        if k not in names:
            raise _fail(f"{node.name}() has no argument '{k}'", v.span,
                        hint=f"{node.name}({', '.join(names)})")
        if k in given:
            raise _fail(f"{node.name}() got '{k}' twice", v.span)
        given[k] = v
    out = []
    for n in names:
        if n in given:
            out.append(_expr(lower_value(given[n], scope), given[n].span))
        elif n in defaults:
            out.append(ir.const(defaults[n]))
        else:
            raise _fail(f"{node.name}() is missing argument '{n}'", node.span,
                        hint=f"{node.name}({', '.join(names)})")
    return out


def _fn(opname: str, names: list[str]) -> Callable[[sx.Call, Scope], Expr]:
    def f(node: sx.Call, scope: Scope) -> Expr:
        return _op(opname, _args(node, scope, names), node.span)
    return f


def _distance(node: sx.Call, scope: Scope) -> Expr:
    p, q = _args(node, scope, ["p", "q"])
    return _op("norm", [_op("sub", [p, q], node.span)], node.span)


def _height(node: sx.Call, scope: Scope) -> Expr:
    (p,) = _args(node, scope, ["p"])
    if p.shape != (3,):
        raise _fail("height() takes a 3-vector", node.span)
    return ir.op("index", p, index=2)


def _angle_between(u: Expr, v: Expr, span: Span) -> Expr:
    if u.shape != (3,) or v.shape != (3,):
        raise _fail("angles are between two 3-vectors", span)
    # a small epsilon keeps the derivative finite for a zero-length vector
    nu = ir.op("sqrt", ir.op("add", ir.op("sumsq", u), ir.const(1e-12)))
    nv = ir.op("sqrt", ir.op("add", ir.op("sumsq", v), ir.const(1e-12)))
    c = ir.op("div", ir.op("dot", u, v), ir.op("mul", nu, nv))
    return ir.op("arccos", ir.op("clip", c, ir.const(-1.0), ir.const(1.0)))


def _angle(node: sx.Call, scope: Scope) -> Expr:
    u, v = _args(node, scope, ["u", "v"])
    return _angle_between(u, v, node.span)


def _mean(node: sx.Call, scope: Scope) -> Expr:
    if node.kwargs or not node.args:
        raise _fail("mean() takes one or more values", node.span)
    return _op("mean", [_expr(lower_value(a, scope), a.span) for a in node.args], node.span)


#: the spec's functions: every operation the table offers as one, then those lowered to several
FUNCTIONS: dict[str, Callable[[sx.Call, Scope], Expr]] = {
    **{name: _fn(name, list(o.params)) for name, o in SPEC_FUNCTIONS.items()},
    "mean": _mean,
    "distance": _distance,
    "height": _height,
    "angle": _angle,
}


# ----------------------------------------------------------------------------- relations

def lower_relation(node: sx.ExprNode, scope: Scope, label: str) -> Constraint:
    """Lower one constraint (a comparison or a named relation) to an IR constraint."""
    span = node.span
    if isinstance(node, sx.Compare):
        a = _expr(lower_value(node.left, scope), node.left.span)
        b = _expr(lower_value(node.right, scope), node.right.span)
        if node.op == "==":
            return Constraint("eq", label, span, _op("sub", [a, b], span))
        if node.op in ("<=", "<"):
            return Constraint("le", label, span, _smooth(_op("sub", [a, b], span)))
        return Constraint("le", label, span, _smooth(_op("sub", [b, a], span)))
    if isinstance(node, sx.Call) and node.name in RELATIONS:
        return RELATIONS[node.name](node, scope, label)
    if isinstance(node, sx.Call) and node.name in FUNCTIONS:
        raise _fail(f"'{node.name}(...)' is a value, not a constraint", span,
                    hint=f"compare it: {node.name}(...) <= 0.01")
    if isinstance(node, sx.Call):
        raise _fail(f"unknown relation '{node.name}'", span,
                    hint="relations: " + ", ".join(sorted(RELATIONS)))
    raise _fail("a constraint must be a comparison (a <= b) or a relation like above(p, q)", span)


def _peel(e: Expr) -> tuple[float, Expr, float]:
    """``e`` as ``sign * core + offset`` (sign +-1, offset a number) with the constants of its
    scalar sums and differences taken off (``core`` is ``e`` itself if there are none)."""
    sign, offset = 1.0, 0.0
    while isinstance(e, ir.Op) and e.name in ("add", "sub") and e.shape == ():
        left, right = e.args
        if isinstance(right, ir.Const) and right.shape == ():
            offset += sign * right.value[0] if e.name == "add" else -sign * right.value[0]
            e = left
        elif isinstance(left, ir.Const) and left.shape == ():
            offset += sign * left.value[0]
            sign = sign if e.name == "add" else -sign
            e = right
        else:
            break
    return sign, e, offset


def _rows(residual: Expr) -> list[Expr]:
    """A scalar residual ``r <= 0`` as rows that hold together exactly when it holds, each
    smooth where the original has a kink or an unbounded slope inside its set:
    ``max(a, b) + k`` one row per argument; ``|x| - R`` the rows ``x - R`` and ``-x - R``;
    ``norm(v) - R`` and ``sqrt(e) - R`` (R > 0) their squared forms ``(|v|^2 - R^2) / 2R``
    and ``(e - R^2) / 2R``, equal to them to first order at the boundary (metres there), and
    ``R - norm(v)``, ``R - sqrt(e)`` (``>=``) likewise;
    angle bounds in cosines (:func:`_in_cosines`). Other residuals are one row as they are.
    Why: the waypoint solver (IPOPT, an interior-point method) keeps its iterates strictly
    inside a constraint and is drawn towards its middle, where a norm or abs has no gradient
    and arccos an infinite one: a ReKep pour's ``max(norm(..) - 0.01, abs(..) - 0.01) <=
    0.0125`` stopped it at its iteration cap (the ReKep importer writes whole-cost balls in
    the squared form itself; this covers what it cannot, and specs written by hand)."""
    sign, core, offset = _peel(residual)
    if sign < 0.0 and offset > 0.0 and isinstance(core, ir.Op) and \
            core.name in ("norm", "sqrt"):
        # R - |v| <= 0 (R > 0) as (R^2 - |v|^2) / 2R: the same set, but defined with a
        # gradient everywhere. The norm's kink lies outside the set, yet the solver evaluates
        # it where it starts: two held keypoints that both start at one guess made the
        # derivative of |p - q| 0/0 and every solve NaN (trial 15, `distance(p, q) >= 0.28`)
        return [_squared(core, offset, -1.0)]
    if sign < 0.0:  # -max, -|x| <= c: a disjunction, or a kink outside the set
        return [_in_cosines(residual)]
    if isinstance(core, ir.Op) and core.shape == () and core.name == "max":
        a, b = core.args
        return _rows(_shifted(a, offset)) + _rows(_shifted(b, offset))
    radius = -offset
    if isinstance(core, ir.Op) and core.shape == () and core.name == "abs":
        (x,) = core.args
        return [_shifted(x, offset), _shifted(ir.op("neg", x), offset)]
    if isinstance(core, ir.Op) and core.name in ("norm", "sqrt") and radius > 0.0:
        return [_squared(core, radius, 1.0)]
    return [_in_cosines(residual)]


def _squared(core: ir.Op, radius: float, sign: float) -> Expr:
    """``sign * (|v| - R)`` for ``core`` = norm(v) or sqrt(e) (R > 0) in its squared form
    ``sign * (|v|^2 - R^2) / 2R``: zero on the same sphere, the same sign everywhere, and
    equal to first order at the boundary (m there)."""
    (v,) = core.args
    square = v if core.name == "sqrt" else \
        ir.op("sumsq", v) if v.shape != () else ir.op("mul", v, v)
    return ir.op("mul", ir.const(sign / (2.0 * radius)),
                 ir.op("sub", square, ir.const(radius * radius)))


def _shifted(e: Expr, offset: float) -> Expr:
    return e if offset == 0.0 else ir.op("add", e, ir.const(offset))


def _smooth(residual: Expr) -> Expr:
    """A comparison's residual in smooth rows (:func:`_rows`), stacked if several."""
    if residual.shape != ():
        return residual
    rows = _rows(residual)
    return rows[0] if len(rows) == 1 else ir.op("stack", *rows)


def _affine_arccos(e: Expr) -> tuple[float, Expr, float] | None:
    """``e`` as ``sign * arccos(u) + offset`` (:func:`_peel`): (sign, u, offset), u without
    a clip to [-1, 1]; None if ``e`` is not of that form."""
    sign, core, offset = _peel(e)
    if not (isinstance(core, ir.Op) and core.name == "arccos" and core.shape == ()):
        return None
    (u,) = core.args
    if isinstance(u, ir.Op) and u.name == "clip" and all(
            isinstance(c, ir.Const) and c.value == (v,)
            for c, v in zip(u.args[1:], (-1.0, 1.0), strict=True)):
        u = u.args[0]
    return sign, u, offset


def _in_cosines(residual: Expr) -> Expr:
    """A residual ``arccos(u) - theta`` (or ``theta - arccos(u)``), 0 < theta < pi, as
    ``(cos theta - u) / sin theta`` (or its negative): the same set, and the same value to
    first order at its boundary (radians there), but smooth where the angle is zero. An
    interior-point solver keeps its iterates strictly inside and is drawn to the middle,
    where arccos's slope is unbounded: a ReKep program's "upright within 0.05 rad" left IPOPT
    at its iteration cap in most cycles (the pen_upright program). Other residuals are
    returned as they are."""
    form = _affine_arccos(residual)
    if form is None:
        return residual
    sign, u, offset = form
    theta = -offset * sign  # sign * (arccos(u) - theta) <= 0
    if not 0.0 < theta < math.pi:
        return residual
    s = ir.const(sign / math.sin(theta))
    return ir.op("mul", s, ir.op("sub", ir.const(math.cos(theta)), u))


def _const_arg(e: Expr, what: str, span: Span, lo: float = 0.0,
               hi: float = math.inf) -> float:
    """A constant scalar argument within [lo, hi] (a tolerance: >= 0; an angle: 0..pi)."""
    if not isinstance(e, ir.Const) or e.shape != ():
        raise _fail(f"{what} must be a number", span)
    value = float(e.value[0])
    if not (math.isfinite(value) and lo <= value <= hi):
        bound = f"at least {lo:g}" if hi == math.inf else f"within {lo:g}..{hi:g}"
        raise _fail(f"{what} must be a finite number {bound}, got {value:g}", span)
    return value


def _at(node: sx.Call, scope: Scope, label: str) -> Constraint:
    p, q, tol = _args(node, scope, ["p", "q", "tol"], {"tol": 0.0})
    return _banded_eq(label, node.span, _op("sub", [p, q], node.span),
                      _const_arg(tol, "tol", node.span))


def _banded_eq(label: str, span: Span, r: Expr, tol: float) -> Constraint:
    """``|r| <= tol``, aimed at ``r = 0`` when ``tol`` leaves a band."""
    return Constraint("eq", label, span, r, tol, aim=r if tol > 0 else None, band=tol)


def _offset(node: sx.Call, scope: Scope, label: str) -> Constraint:
    p, q, v, tol = _args(node, scope, ["p", "q", "v", "tol"], {"tol": 0.0})
    r = _op("sub", [_op("sub", [p, q], node.span), v], node.span)
    return _banded_eq(label, node.span, r, _const_arg(tol, "tol", node.span))


def _near(node: sx.Call, scope: Scope, label: str) -> Constraint:
    p, q, tol = _args(node, scope, ["p", "q", "tol"], {"tol": 0.01})
    d = _op("sub", [p, q], node.span)
    t = _const_arg(tol, "tol", node.span)
    if not t > 0.0:
        raise _fail(f"near() needs a tolerance > 0, got {t:g}", node.span,
                    hint="at(p, q) asks for equality")
    # (|d|^2 - t^2) / (2 t): smooth at zero distance, unlike the norm, and equal to |d| - t
    # to first order at the boundary, so the residual is in metres like every other (the
    # MPC's epsilon is added to it; a plain |d|^2 - t^2 in m^2 let 14 cm pass for 1.5 cm)
    r = ir.op("sub", ir.op("sumsq", d), ir.const(t * t))
    return Constraint("le", label, node.span, ir.op("div", r, ir.const(2.0 * t)), aim=d, band=t)


def _vertical(sign: float) -> Callable[[sx.Call, Scope, str], Constraint]:
    def f(node: sx.Call, scope: Scope, label: str) -> Constraint:
        p, q, gap = _args(node, scope, ["p", "q", "gap"], {"gap": 0.0})
        if p.shape != (3,) or q.shape != (3,):
            raise _fail(f"{node.name}() compares two 3-vectors", node.span)
        dz = ir.op("sub", ir.op("index", p, index=2), ir.op("index", q, index=2))
        if sign > 0:  # above: dz >= gap  ->  gap - dz <= 0
            return Constraint("le", label, node.span, ir.op("sub", gap, dz)) \
                if gap.shape == () else _bad_gap(node)
        return Constraint("le", label, node.span, ir.op("add", dz, gap)) \
            if gap.shape == () else _bad_gap(node)
    return f


def _bad_gap(node: sx.Call) -> Constraint:
    raise _fail(f"{node.name}(): gap must be a number", node.span)


def _align(node: sx.Call, scope: Scope, label: str) -> Constraint:
    v, axis, tol = _args(node, scope, ["v", "axis", "tol"], {"tol": 0.1})
    t = _const_arg(tol, "tol", node.span)
    # 1 - cos(angle) <= 1 - cos(tol): smooth where the angle is zero, unlike arccos
    if v.shape != (3,) or axis.shape != (3,):
        raise _fail("align() takes two 3-vectors", node.span)
    nv = ir.op("sqrt", ir.op("add", ir.op("sumsq", v), ir.const(1e-12)))
    na = ir.op("sqrt", ir.op("add", ir.op("sumsq", axis), ir.const(1e-12)))
    c = ir.op("div", ir.op("dot", v, axis), ir.op("mul", nv, na))
    # aimed at the axis itself: 1 - cos(angle) is zero there, 1 - cos(tol) at the edge
    return Constraint("le", label, node.span, ir.op("sub", ir.const(math.cos(t)), c),
                      aim=ir.op("sub", ir.const(1.0), c), band=1.0 - math.cos(t) if t else 0.0)


def _tilt(node: sx.Call, scope: Scope, label: str) -> Constraint:
    v, angle, tol = _args(node, scope, ["v", "angle", "tol"], {"tol": 0.1})
    theta = _const_arg(angle, "angle", node.span, 0.0, math.pi)
    t = _const_arg(tol, "tol", node.span)
    if v.shape != (3,):
        raise _fail("tilt() takes a 3-vector", node.span)
    # In cosines, not angles: arccos has an infinite slope at 0 and pi, which stalls IPOPT.
    # cos(theta + tol) <= cos(phi) <= cos(theta - tol), phi the angle of v from vertical.
    nv = ir.op("sqrt", ir.op("add", ir.op("sumsq", v), ir.const(1e-12)))
    c = ir.op("div", ir.op("index", v, index=2), nv)
    hi = math.cos(max(theta - t, 0.0))
    lo = math.cos(min(theta + t, math.pi))
    # A band that reaches the vertical (theta <= tol) has no upper row: cos <= 1 always
    # holds, and at the vertical, the band's middle, that row is active with a zero
    # gradient (the cosine is at its maximum), which kept IPOPT at its iteration cap
    # whenever a held cup was stood upright; likewise no lower row at pi.
    rows = ([ir.op("sub", c, ir.const(hi))] if theta - t > 0.0 else []) + \
        ([ir.op("sub", ir.const(lo), c)] if theta + t < math.pi else [])
    if not rows:
        raise _fail(f"tilt(): angle {theta:g} with tol {t:g} allows every direction", node.span)
    residual = rows[0] if len(rows) == 1 else ir.op("stack", *rows)
    # aimed at the angle itself (in cosines; an upright 0 +- tol at the vertical), the
    # band's half-width in cosines (at 1.85 +- 0.1 rad, 0.096: about the 0.1 rad)
    return Constraint("le", label, node.span, residual,
                      aim=ir.op("sub", c, ir.const(math.cos(theta))), band=(hi - lo) / 2.0)


def _inside(node: sx.Call, scope: Scope, label: str) -> Constraint:
    p, lo, hi = _args(node, scope, ["p", "lower", "upper"])
    a = _op("sub", [lo, p], node.span)
    b = _op("sub", [p, hi], node.span)
    if a.shape != (3,):
        raise _fail("inside() takes a 3-vector and [x,y,z] bounds", node.span)
    rows = [ir.op("index", a, index=i) for i in range(3)] + [ir.op("index", b, index=i)
                                                              for i in range(3)]
    return Constraint("le", label, node.span, ir.op("stack", *rows))


def _agent_arg(node: sx.Call, scope: Scope, i: int) -> AgentRef:
    if len(node.args) <= i:
        raise _fail(f"{node.name}() needs an agent as argument {i + 1}", node.span)
    v = lower_value(node.args[i], scope) if not isinstance(node.args[i], sx.Ref) else \
        _ref(node.args[i].parts, node.args[i].span, scope)
    if not isinstance(v, AgentRef):
        raise _fail(f"{node.name}(): argument {i + 1} must be an agent (?a or a name)",
                    node.args[i].span)
    return v


def _holding(node: sx.Call, scope: Scope, label: str) -> Constraint:
    if len(node.args) != 2 or node.kwargs:
        raise _fail("holding() takes an agent and an object or keypoint", node.span,
                    hint="holding(?a, red)")
    agent = _agent_arg(node, scope, 0)
    keys = target_keypoints(node.args[1], scope)
    return Constraint("holding", label, node.span, agent=agent, keypoints=keys)


def target_keypoints(node: sx.ExprNode, scope: Scope) -> tuple[str, ...]:
    """The keypoints an object or keypoint name covers (``red`` -> every keypoint of red)."""
    if not isinstance(node, sx.Ref):
        raise _fail("expected an object or a keypoint name", node.span)
    head, rest = node.parts[0], node.parts[1:]
    b = scope.params.get(head)
    if b is not None and b.kind == "object" and not rest:
        head = b.object
    elif b is not None and b.kind == "object":
        head = b.object
    elif b is not None and b.kind == "keypoint" and not rest:
        return (b.keypoint,)
    elif b is not None:
        raise _fail(f"'{head}' is a {b.kind}, not an object or keypoint", node.span)
    if head not in scope.objects:
        raise _fail(f"unknown object '{head}'", node.span,
                    hint="objects: " + ", ".join(sorted(scope.objects)))
    if rest:
        if len(rest) > 1 or rest[0] not in scope.objects[head]:
            raise _fail(f"object '{head}' has no keypoint '{'.'.join(rest)}'", node.span,
                        hint="keypoints: " + ", ".join(sorted(scope.objects[head])))
        return (f"{head}.{rest[0]}",)
    return tuple(f"{head}.{k}" for k in scope.objects[head])


def _gripper(closed: bool) -> Callable[[sx.Call, Scope, str], Constraint]:
    def f(node: sx.Call, scope: Scope, label: str) -> Constraint:
        if len(node.args) != 1 or node.kwargs:
            raise _fail(f"{node.name}() takes one agent", node.span)
        return Constraint("gripper", label, node.span, agent=_agent_arg(node, scope, 0),
                          tol=1.0 if closed else 0.0)
    return f


RELATIONS: dict[str, Callable[[sx.Call, Scope, str], Constraint]] = {
    "at": _at,
    "offset": _offset,
    "near": _near,
    "above": _vertical(+1.0),
    "below": _vertical(-1.0),
    "align": _align,
    "tilt": _tilt,
    "inside": _inside,
    "holding": _holding,
    "gripper_open": _gripper(False),
    "gripper_closed": _gripper(True),
}
