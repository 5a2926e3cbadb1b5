"""Safe translation of ReKep constraint functions (Python text) into gocmpc expressions.

A ReKep constraint is a Python function ``def stageN_subgoal_constraintM(end_effector,
keypoints)`` returning a cost that is satisfied when ``<= 0``. This module never executes
it: it parses the file with :mod:`ast` and translates a documented subset (docs/rekep.md)
into the spec expression tree of :mod:`gocmpc.spec.expr`, whose text is what the emitted spec
holds. Anything outside the subset is refused with a :class:`SpecError` pointing at the
construct (file, line, column).

The mapping of a cost ``c`` is ``c <= T`` with the import's tolerance ``T`` (default
0.01, in the cost's units; 0 gives ReKep's literal ``c <= 0``). Written literally
(``Context.squared = False``) the relation is ``<c> <= T``, whose compiled residual is
exactly ``c - T``. By default a cost that is a *ball* - ``c = r + k`` where ``r`` is
``norm(v)``, ``sqrt(e)``, ``abs(x)`` or a ``max`` of them, and ``k`` a number
(``np.linalg.norm(a - b) - 0.02``) - is written in the equivalent squared form ``r^2 / 2R <= R / 2`` with ``R = T - k > 0``
(``dot(v, v)``, ``e`` or ``x * x`` for ``r^2``): the residual ``(r^2 - R^2) / 2R`` has the
sign of ``r - R`` and equals it to first order at the boundary. Why: an interior-point
solver keeps its iterates strictly inside the ball, drawn towards its centre, and at the
centre a norm has no gradient and an unbounded Hessian; the waypoint NLP (IPOPT) then
wanders around the centre until its iteration limit. The squared form is smooth
everywhere. ``TranslatedFunction.ball`` records ``(k, 2R, R/2)`` as written, so the residual
is ``(c - k)^2 / 2R - R/2`` exactly.
The grasping helper ``return get_grasping_cost_by_keypoint_idx(i)`` becomes
``holding(?a, <object of keypoint i>)``.

Values are tracked with their shape: scalars ``()``, vectors ``(n,)`` (keypoints and the
end-effector are ``(3,)``, metres) and *point sets* (several keypoints, ``(k, 3)``), which
exist only to be averaged by ``np.mean(..., axis=0)``.
"""

from __future__ import annotations

import ast
import math
import re
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

from gocmpc.errors import Diagnostic, SpecError
from gocmpc.operators import FUNCTIONS as SPEC_FUNCTIONS
from gocmpc.source import Span
from gocmpc.spec import expr as sx
from gocmpc.spec import limits

#: the ReKep helper that means "the robot still grasps keypoint i"
GRASP_HELPER = "get_grasping_cost_by_keypoint_idx"
#: numpy constants the translator knows
NUMPY_CONSTANTS = {"pi": math.pi, "e": math.e}

_NOWHERE = Span("<rekep>", 1, 1)
_FUNCTION_NAME = re.compile(r"^stage(\d+)_(subgoal|path)_constraint(\d+)$")


@dataclass(frozen=True)
class Value:
    """A translated Python value: an array expression, a point set, or a grasp test.

    ``node`` is the expression of an array value with ``shape`` ``()`` or ``(n,)``;
    ``points`` holds the (3,) expressions of a point set; ``holding`` the keypoint index of
    a grasping-helper call.
    """

    shape: tuple[int, ...] = ()
    node: sx.ExprNode | None = None
    points: tuple[sx.ExprNode, ...] | None = None
    holding: int | None = None
    #: a NumPy view of ``keypoints`` or ``end_effector``: ``+=`` on it would write through
    view: bool = False

    @property
    def kind(self) -> str:
        if self.holding is not None:
            return "grasp test"
        if self.points is not None:
            return f"set of {len(self.points)} points"
        return "number" if self.shape == () else f"{self.shape[0]}-vector"


@dataclass(frozen=True)
class TranslatedFunction:
    """One constraint function, translated.

    ``relation`` is spec relation text: ``<cost> <= T``, its squared form (``ball`` is then
    ``(k, 2R, R/2)``: the compiled residual is ``(cost - k)^2 / 2R - R/2``; module
    docstring) or
    ``holding(?a, obj)`` (then ``holding`` is the keypoint index). ``cost`` is the text of
    the translated cost expression itself. ``keypoints`` lists the ReKep keypoint indices the
    cost reads; ``uses_end_effector`` says whether it reads ``end_effector``.
    """

    name: str
    stage: int
    kind: str  # subgoal | path
    index: int
    relation: str
    keypoints: frozenset[int]
    uses_end_effector: bool
    holding: int | None
    doc: str | None
    span: Span = field(compare=False)
    cost: str = ""
    ball: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Context:
    """What the translator needs to know about the task.

    ``keypoint`` gives the spec reference (e.g. ``('kp3',)`` or ``('pen', 'kp0')``) of a
    ReKep keypoint index; ``holder`` the object name that contains it (for ``holding``);
    ``end_effector`` is the spec reference of the stage agent's end-effector; a cost ``c``
    becomes ``c <= tolerance``, a ball cost in its squared form unless ``squared`` is False
    (module docstring).
    """

    num_keypoints: int
    keypoint: Callable[[int], tuple[str, ...]]
    holder: Callable[[int], str]
    end_effector: tuple[str, ...] = ("?a", "ee")
    agent: str = "?a"
    tolerance: float = 0.0
    squared: bool = True


class _Refuse(Exception):
    def __init__(self, message: str, node: ast.AST | None, hint: str | None = None):
        super().__init__(message)
        self.message, self.node, self.hint = message, node, hint


def _span(file: str, node: ast.AST | None) -> Span:
    if node is None or not hasattr(node, "lineno"):
        return Span(file, 1, 1)
    end_line = getattr(node, "end_lineno", None)
    end_col = getattr(node, "end_col_offset", None)
    return Span(file, node.lineno, node.col_offset + 1, end_line,
                end_col + 1 if end_col is not None else None)


def _deepest_bracket(text: str) -> tuple[int, int]:
    """Line and column (1-based) of the most deeply nested opening bracket of ``text``."""
    depth, best, where = 0, -1, (1, 1)
    for line_no, line in enumerate(text.splitlines(), 1):
        for col, ch in enumerate(line, 1):
            if ch in "([{":
                depth += 1
                if depth > best:
                    best, where = depth, (line_no, col)
            elif ch in ")]}":
                depth = max(depth - 1, 0)
    return where


def translate_file(text: str, file: str, stage: int, kind: str, ctx: Context
                   ) -> list[TranslatedFunction]:
    """Translate every function of one ``stage{N}_{kind}_constraints.txt`` file.

    Raises :class:`SpecError` (with ``file``'s text as its source) at the first construct
    outside the supported subset, or at a Python syntax error.
    """
    try:
        # the program is only read, never run: CPython's warnings about it ("invalid decimal
        # literal", "invalid escape sequence") would reach the user's terminal as if gocmpc
        # had a bug
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SyntaxWarning)
            warnings.simplefilter("ignore", DeprecationWarning)
            tree = ast.parse(text, filename=file)
    except SyntaxError as e:
        col = e.offset or 1
        raise SpecError([Diagnostic(f"Python syntax error: {e.msg}",
                                    Span(file, e.lineno or 1, col))], {file: text}) from None
    except (MemoryError, RecursionError):
        # CPython's parser gives up on a few hundred nested brackets with a MemoryError
        # (found by benchmarks/fuzz.py), not a SyntaxError
        line, col = _deepest_bracket(text)
        raise SpecError([Diagnostic("Python nested too deeply to parse",
                                    Span(file, line, col))], {file: text}) from None
    out = []
    try:
        for stmt in tree.body:
            if _is_docstring(stmt):
                continue
            if not isinstance(stmt, ast.FunctionDef):
                raise _Refuse(f"{_describe(stmt)} at the top level of a constraint file", stmt,
                              "a constraint file holds only `def stageN_..._constraintM(end_"
                              "effector, keypoints):` functions")
            out.append(_function(stmt, file, stage, kind, ctx))
    except _Refuse as r:
        raise SpecError([Diagnostic(r.message, _span(file, r.node), r.hint)],
                        {file: text}) from None
    except RecursionError:
        # the translation recurses over the expression; a few thousand nested arrays that
        # CPython's parser still accepts exhaust the stack (found by benchmarks/fuzz.py)
        raise SpecError([Diagnostic("Python nested too deeply to translate",
                                    _span(file, stmt))], {file: text}) from None
    names = [f.name for f in out]
    for i, f in enumerate(out):
        if f.name in names[:i]:
            raise SpecError([Diagnostic(f"function '{f.name}' is defined twice", f.span)],
                            {file: text})
    return out


def _is_docstring(stmt: ast.stmt) -> bool:
    return (isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant)
            and isinstance(stmt.value.value, str))


def _function(fn: ast.FunctionDef, file: str, stage: int, kind: str, ctx: Context
              ) -> TranslatedFunction:
    m = _FUNCTION_NAME.match(fn.name)
    # the stage number compared as text: int() of a 50,000-digit one raises ValueError
    if m is None or m.group(1).lstrip("0") != str(stage) or m.group(2) != kind:
        raise _Refuse(f"function '{fn.name}' in a stage {stage} {kind} file", fn,
                      f"name it stage{stage}_{kind}_constraint<M>")
    if fn.decorator_list:
        raise _Refuse("decorators are not supported", fn.decorator_list[0])
    a = fn.args
    params = [p.arg for p in a.args]
    if (params != ["end_effector", "keypoints"] or a.posonlyargs or a.kwonlyargs or a.vararg
            or a.kwarg or a.defaults or a.kw_defaults):
        raise _Refuse(f"'{fn.name}' must take exactly (end_effector, keypoints)", fn)
    if fn.returns is not None or any(p.annotation is not None for p in a.args):
        raise _Refuse("type annotations are not supported", fn.returns or fn)
    body = list(fn.body)
    doc = None
    if body and _is_docstring(body[0]):
        doc = " ".join(body.pop(0).value.value.split())
    tr = _Translator(ctx)
    result: Value | None = None
    ret: ast.Return | None = None
    for stmt in body:
        if ret is not None:
            raise _Refuse("statements after `return` are not supported", stmt)
        if isinstance(stmt, ast.Return):
            if stmt.value is None:
                raise _Refuse("`return` needs a cost", stmt)
            ret = stmt
            result = _bounded(tr.value(stmt.value), stmt)
        elif isinstance(stmt, ast.Assign):
            if len(stmt.targets) != 1 or not isinstance(stmt.targets[0], ast.Name):
                raise _Refuse("only `name = expression` assignments are supported", stmt,
                              "no tuple unpacking, chained or subscript assignment")
            tr.assign(stmt.targets[0], _bounded(tr.value(stmt.value), stmt))
        elif isinstance(stmt, ast.AugAssign):
            if not isinstance(stmt.target, ast.Name):
                raise _Refuse("only `name op= expression` is supported", stmt)
            left = tr.load(stmt.target.id, stmt.target)
            if left.view:
                raise _Refuse(f"'{stmt.target.id} {_AUG.get(type(stmt.op), '?=')}' would "
                              "change the keypoints (or end_effector) array in place", stmt,
                              f"write {stmt.target.id} = {stmt.target.id} + ... instead")
            tr.assign(stmt.target, _bounded(tr.binop(stmt.op, left, tr.value(stmt.value),
                                                     stmt), stmt))
        elif _is_docstring(stmt):
            continue
        else:
            raise _Refuse(f"{_describe(stmt)} is not supported in a constraint", stmt,
                          "supported: assignments and one final `return`")
    if ret is None or result is None:
        raise _Refuse(f"'{fn.name}' has no `return`", fn)
    span = _span(file, fn)
    base = dict(name=fn.name, stage=stage, kind=kind, index=int(m.group(3)), doc=doc,
                span=span)
    if result.holding is not None:
        if kind != "path" or not _is_grasp_call(ret.value):
            raise _Refuse(f"{GRASP_HELPER}() is supported only as a whole path constraint: "
                          f"`return {GRASP_HELPER}(i)`", ret)
        i = result.holding
        return TranslatedFunction(relation=f"holding({ctx.agent}, {ctx.holder(i)})",
                                  keypoints=frozenset({i}), uses_end_effector=False,
                                  holding=i, **base)
    if result.points is not None or result.shape != ():
        raise _Refuse(f"a cost must be a number; this returns a {result.kind}", ret.value,
                      "reduce it, e.g. np.linalg.norm(...)")
    ball = _ball(result.node, ctx.tolerance) if ctx.squared else None
    if ball is None:
        relation: sx.ExprNode = sx.Compare(_NOWHERE, "<=", result.node, _num(ctx.tolerance))
        form = None
    else:
        relation, form = ball
    return TranslatedFunction(relation=sx.to_text(relation), cost=sx.to_text(result.node),
                              ball=form, keypoints=frozenset(tr.keypoints_used),
                              uses_end_effector=tr.uses_end_effector, holding=None, **base)


def _ball(cost: sx.ExprNode, tolerance: float
          ) -> tuple[sx.ExprNode, tuple[float, float, float]] | None:
    """The squared form of ``cost <= tolerance`` for a ball cost ``r + k`` (module
    docstring): (relation, (k, 2R, R/2)); None when the cost is no ball or ``R <= 0`` (one
    point or nothing: squaring would not help).

    ``max(r1, r2, ...) + k`` of balls becomes one row per ball, ``[r1^2 / 2R, ...] <= R/2``:
    the max of the residuals is still ``(c - k)^2 / 2R - R/2`` (the square is increasing for
    ``r >= 0``), and no row has the max's kink."""
    k = 0.0
    if isinstance(cost, sx.BinOp) and cost.op in "+-" and isinstance(cost.right, sx.Num):
        k = cost.right.value if cost.op == "+" else -cost.right.value
        cost = cost.left
    elif isinstance(cost, sx.BinOp) and cost.op == "+" and isinstance(cost.left, sx.Num):
        k, cost = cost.left.value, cost.right
    radii = _maxima(cost)
    squares = [_square(r) for r in radii]
    if any(s is None for s in squares):
        return None
    # 12 significant digits: 0.01 + 0.02 is written 0.03 (the residual moves by ~1e-18)
    radius = float(f"{tolerance - k:.12g}")
    if not (radius > 0 and math.isfinite(radius)):
        return None
    # divided by 2R, the residual is r - R to first order at the boundary: still metres
    # there, so the controller's completion tolerance keeps its meaning
    two_r, half_r = float(f"{2 * radius:.12g}"), float(f"{radius / 2:.12g}")
    rows = [_bin("/", s, _num(two_r)) for s in squares]
    left = rows[0] if len(rows) == 1 else sx.Vec(_NOWHERE, tuple(rows))
    return sx.Compare(_NOWHERE, "<=", left, _num(half_r)), (k, two_r, half_r)


def _maxima(node: sx.ExprNode) -> list[sx.ExprNode]:
    """The arguments of a (nested) scalar ``max``, or ``[node]``."""
    if isinstance(node, sx.Call) and node.name == "max" and len(node.args) == 2 \
            and not node.kwargs:
        return _maxima(node.args[0]) + _maxima(node.args[1])
    return [node]


def _square(r: sx.ExprNode) -> sx.ExprNode | None:
    """``r^2`` for ``r`` = ``norm(v)``, ``sqrt(e)`` or ``abs(x)``: ``dot(v, v)``, ``e``,
    ``x * x``; None for anything else."""
    if not (isinstance(r, sx.Call) and len(r.args) == 1 and not r.kwargs):
        return None
    (arg,) = r.args
    if r.name == "norm":
        return _call("dot", arg, arg)
    if r.name == "sqrt":
        return arg
    if r.name == "abs":
        return _bin("*", arg, arg)
    return None


def _is_grasp_call(node: ast.AST) -> bool:
    return (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
            and node.func.id == GRASP_HELPER)


_STATEMENTS = {
    ast.For: "a `for` loop", ast.AsyncFor: "a `for` loop", ast.While: "a `while` loop",
    ast.If: "an `if` statement", ast.Import: "an import", ast.ImportFrom: "an import",
    ast.With: "a `with` block", ast.AsyncWith: "a `with` block", ast.Try: "a `try` block",
    ast.Raise: "`raise`", ast.Assert: "`assert`", ast.Delete: "`del`",
    ast.Global: "`global`", ast.Nonlocal: "`nonlocal`", ast.ClassDef: "a class",
    ast.FunctionDef: "a nested function", ast.AsyncFunctionDef: "an async function",
    ast.Expr: "an expression statement", ast.Pass: "`pass`", ast.AnnAssign:
    "an annotated assignment", ast.Return: "`return`", ast.Assign: "an assignment",
}
_EXPRESSIONS = {
    ast.Lambda: "a lambda", ast.ListComp: "a list comprehension",
    ast.SetComp: "a set comprehension", ast.DictComp: "a dict comprehension",
    ast.GeneratorExp: "a generator expression", ast.IfExp: "a conditional expression",
    ast.Compare: "a comparison", ast.BoolOp: "`and`/`or`", ast.NamedExpr: "`:=`",
    ast.Await: "`await`", ast.Yield: "`yield`", ast.YieldFrom: "`yield`",
    ast.Dict: "a dict", ast.Set: "a set", ast.JoinedStr: "an f-string",
    ast.Starred: "`*` unpacking", ast.Slice: "a slice",
}


def _describe(node: ast.AST) -> str:
    for cls, text in {**_STATEMENTS, **_EXPRESSIONS}.items():
        if isinstance(node, cls):
            if isinstance(node, ast.Try) or type(node).__name__ == "TryStar":
                return "a `try` block"
            return text
    return f"`{type(node).__name__}`"


def _num(v: float) -> sx.Num:
    return sx.Num(_NOWHERE, float(v))


def _bin(op: str, a: sx.ExprNode, b: sx.ExprNode) -> sx.BinOp:
    return sx.BinOp(_NOWHERE, op, a, b)


def _call(name: str, *args: sx.ExprNode) -> sx.Call:
    """A call of ``name``, a function of the operator table (:data:`gocmpc.operators.FUNCTIONS`):
    the translation emits only what the spec language defines, with its arity."""
    fn = SPEC_FUNCTIONS[name]
    if fn.arity is not None and len(args) != fn.arity:  # pragma: no cover - a translation bug
        raise ValueError(f"{name} takes {fn.arity} arguments, not {len(args)}")
    return sx.Call(_NOWHERE, name, tuple(args))


def _index(v: Value, i: int) -> sx.ExprNode:
    if isinstance(v.node, sx.Vec):
        return v.node.items[i]
    return sx.Index(_NOWHERE, v.node, _num(i))


#: nodes of one translated expression once written out as text (locals are substituted, so
#: ``x = x + x`` sixteen times would write 65,536 copies); far beyond any real constraint
MAX_EXPANDED_TERMS = 5_000


def _expanded(node: sx.ExprNode) -> tuple[int, int]:
    """(nodes, depth) of ``node`` written out as a tree. The translation shares a local's
    subexpression wherever it is used (a DAG), so this is computed once per shared node,
    without recursion, in time linear in the DAG rather than in the text."""
    memo: dict[int, tuple[int, int]] = {}
    stack: list[tuple[sx.ExprNode, bool]] = [(node, False)]
    while stack:
        n, ready = stack.pop()
        if id(n) in memo:
            continue
        kids = sx.children(n)
        if not ready:
            stack.append((n, True))
            stack.extend((k, False) for k in kids if id(k) not in memo)
            continue
        sizes = [memo[id(k)] for k in kids]
        memo[id(n)] = (1 + sum(a for a, _ in sizes), 1 + max((d for _, d in sizes), default=0))
    return memo[id(node)]


def _bounded(v: Value, node: ast.AST) -> Value:
    """``v`` unless writing it out would exceed the expression limits (refused there)."""
    roots = [v.node] if v.node is not None else list(v.points or ())
    for root in roots:
        size, depth = _expanded(root)
        if size > MAX_EXPANDED_TERMS:
            raise _Refuse(f"this expression expands to {size:,} terms once its locals are "
                          f"substituted (at most {MAX_EXPANDED_TERMS:,})", node,
                          "a constraint that big is not a ReKep constraint")
        if depth > limits.MAX_EXPR_DEPTH:
            raise _Refuse(f"this expression is nested {depth} levels deep once its locals "
                          f"are substituted (at most {limits.MAX_EXPR_DEPTH})", node)
    return v


class _Translator:
    """Translates the expressions of one function body (its locals are its own).

    A local is kept as the expression it was assigned and shared, not copied, wherever it is
    used; every assignment and the return are checked with :func:`_bounded`, so the text
    written out stays small however the locals are combined.
    """

    def __init__(self, ctx: Context):
        self.ctx = ctx
        self.locals: dict[str, Value] = {}
        self.keypoints_used: set[int] = set()
        self.uses_end_effector = False

    # ------------------------------------------------------------------ names
    def assign(self, target: ast.Name, v: Value) -> None:
        if target.id in ("end_effector", "keypoints", "np", "numpy", GRASP_HELPER):
            raise _Refuse(f"assigning to '{target.id}' is not supported", target)
        self.locals[target.id] = v

    def load(self, name: str, node: ast.AST) -> Value:
        if name in self.locals:
            return self.locals[name]
        if name == "end_effector":
            self.uses_end_effector = True
            return Value((3,), sx.Ref(_NOWHERE, self.ctx.end_effector), view=True)
        if name == "keypoints":
            raise _Refuse("`keypoints` must be indexed: keypoints[i], keypoints[i, 2], "
                          "keypoints[[i, j]] or keypoints[i:j]", node)
        if name in ("np", "numpy"):
            raise _Refuse("numpy is only usable through its supported functions", node)
        raise _Refuse(f"unknown name '{name}'", node,
                      "names: end_effector, keypoints, np, locals assigned above")

    # ------------------------------------------------------------------ expressions
    def value(self, node: ast.expr) -> Value:
        match node:
            case ast.Constant(value=v):
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise _Refuse(f"constant {v!r} is not supported (only numbers)", node)
                if not math.isfinite(v):
                    raise _Refuse("non-finite constants are not supported", node)
                return Value((), _num(v))
            case ast.Name(id=name):
                return self.load(name, node)
            case ast.UnaryOp(op=ast.USub(), operand=operand):
                v = self.array(operand)
                if isinstance(v.node, sx.Num):
                    return Value((), _num(-v.node.value))
                return Value(v.shape, sx.Neg(_NOWHERE, v.node))
            case ast.UnaryOp(op=ast.UAdd(), operand=operand):
                return self.array(operand)
            case ast.BinOp(left=left, op=op, right=right):
                return self.binop(op, self.array(left), self.array(right), node)
            case ast.List(elts=elts) | ast.Tuple(elts=elts):
                return self.sequence(elts, node)
            case ast.Subscript():
                return self.subscript(node)
            case ast.Call():
                return self.call(node)
            case ast.Attribute():
                if self._dotted(node) in (f"np.{c}" for c in NUMPY_CONSTANTS):
                    return Value((), _num(NUMPY_CONSTANTS[node.attr]))
                raise _Refuse(f"attribute access '{ast.unparse(node)}' is not supported", node,
                              "only np.<function>(...), np.linalg.norm and np.pi")
        raise _Refuse(f"{_describe(node)} is not supported in a constraint", node)

    def array(self, node: ast.expr) -> Value:
        """A value that must be a number or a vector."""
        return self._array(self.value(node), node)

    def _array(self, v: Value, node: ast.AST) -> Value:
        if v.holding is not None:
            raise _Refuse(f"{GRASP_HELPER}() is supported only as a whole path constraint: "
                          f"`return {GRASP_HELPER}(i)`", node)
        if v.points is not None:
            raise _Refuse(f"a {v.kind} cannot be used here; average it with "
                          "np.mean(..., axis=0)", node)
        return v

    def sequence(self, elts: Sequence[ast.expr], node: ast.AST) -> Value:
        if not elts:
            raise _Refuse("an empty list is not supported", node)
        vals = [self.array(e) for e in elts]
        if all(v.shape == () for v in vals):
            return Value((len(vals),), sx.Vec(_NOWHERE, tuple(v.node for v in vals)))
        if all(v.shape == (3,) for v in vals):
            return Value((len(vals), 3), points=tuple(v.node for v in vals))
        raise _Refuse("a list holds numbers (a vector) or 3-vectors (a point set), not a mix",
                      node)

    def binop(self, op: ast.operator, a: Value, b: Value, node: ast.AST) -> Value:
        a, b = self._array(a, node), self._array(b, node)
        if isinstance(op, ast.Pow):
            return self.power(a, b, node)
        if isinstance(op, ast.MatMult):
            return self.dot(a, b, node)
        sym = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}.get(type(op))
        if sym is None:
            raise _Refuse(f"operator '{_OPERATORS.get(type(op), type(op).__name__)}' is not "
                          "supported", node, "operators: + - * / ** @")
        shape = self._broadcast(a, b, node)
        return Value(shape, _bin(sym, a.node, b.node))

    def _broadcast(self, a: Value, b: Value, node: ast.AST) -> tuple[int, ...]:
        if a.shape == b.shape or b.shape == ():
            return a.shape
        if a.shape == ():
            return b.shape
        raise _Refuse(f"shapes do not match: a {a.kind} and a {b.kind}", node)

    def power(self, a: Value, b: Value, node: ast.AST) -> Value:
        if not isinstance(b.node, sx.Num):
            raise _Refuse("only constant exponents are supported", node)
        e = b.node.value
        if e == 0.5:
            return Value(a.shape, _call("sqrt", a.node))
        if e == 1:
            return a
        if e == 2:
            return Value(a.shape, _bin("*", a.node, a.node))
        raise _Refuse(f"exponent {b.node.value:g} is not supported", node,
                      "supported exponents: 0.5, 1, 2")

    def dot(self, a: Value, b: Value, node: ast.AST) -> Value:
        if a.shape == () or b.shape == ():
            return Value(self._broadcast(a, b, node), _bin("*", a.node, b.node))
        if a.shape != b.shape:
            raise _Refuse(f"dot of a {a.kind} and a {b.kind}", node)
        return Value((), _call("dot", a.node, b.node))

    # ------------------------------------------------------------------ indexing
    def subscript(self, node: ast.Subscript) -> Value:
        if isinstance(node.value, ast.Name) and node.value.id == "keypoints" \
                and "keypoints" not in self.locals:
            return self.keypoints_subscript(node)
        base = self.array(node.value)
        if base.shape == ():
            raise _Refuse("a number cannot be indexed", node)
        return self.vector_subscript(base, node.slice, node)

    def _keypoint(self, i: int) -> sx.ExprNode:
        self.keypoints_used.add(i)
        return sx.Ref(_NOWHERE, self.ctx.keypoint(i))

    def _int(self, node: ast.AST, what: str) -> int:
        v = node
        sign = 1
        if isinstance(v, ast.UnaryOp) and isinstance(v.op, ast.USub):
            sign, v = -1, v.operand
        if isinstance(v, ast.Constant) and isinstance(v.value, int) \
                and not isinstance(v.value, bool):
            return sign * v.value
        raise _Refuse(f"{what} must be a whole-number constant", node)

    def _keypoint_index(self, node: ast.AST) -> int:
        i = self._int(node, "a keypoint index")
        k = self.ctx.num_keypoints
        if not -k <= i < k:
            raise _Refuse(f"keypoint index {i} is out of range (the task has {k} keypoints)",
                          node)
        return i % k

    def _range(self, s: ast.Slice, n: int) -> range:
        lo = self._int(s.lower, "a slice bound") if s.lower is not None else None
        hi = self._int(s.upper, "a slice bound") if s.upper is not None else None
        st = self._int(s.step, "a slice step") if s.step is not None else None
        if st == 0:
            raise _Refuse("a slice step cannot be zero", s)
        return range(n)[slice(lo, hi, st)]

    def keypoints_subscript(self, node: ast.Subscript) -> Value:
        sl = node.slice
        col: ast.AST | None = None
        if isinstance(sl, ast.Tuple):
            if len(sl.elts) != 2:
                raise _Refuse("keypoints has two axes: keypoints[i] or keypoints[i, axis]",
                              sl)
            sl, col = sl.elts
        if isinstance(sl, ast.Slice):
            rows = self._range(sl, self.ctx.num_keypoints)
            points = Value((len(rows), 3), points=tuple(self._keypoint(i) for i in rows))
        elif isinstance(sl, (ast.List, ast.Tuple)):
            rows = [self._keypoint_index(e) for e in sl.elts]
            points = Value((len(rows), 3), points=tuple(self._keypoint(i) for i in rows))
        else:
            point = Value((3,), self._keypoint(self._keypoint_index(sl)), view=True)
            return point if col is None else self.vector_subscript(point, col, node)
        if not points.points:
            raise _Refuse("this selects no keypoints", node)
        if col is None or (isinstance(col, ast.Slice) and col.lower is None
                           and col.upper is None and col.step is None):
            return points
        raise _Refuse("columns of a keypoint set are not supported", col,
                      "index each keypoint: keypoints[i, 2]")

    def vector_subscript(self, base: Value, sl: ast.AST, node: ast.AST) -> Value:
        n = base.shape[0]
        if isinstance(sl, ast.Slice):
            idx = list(self._range(sl, n))
            if not idx:
                raise _Refuse("this slice is empty", sl)
            return Value((len(idx),), sx.Vec(_NOWHERE, tuple(_index(base, i) for i in idx)),
                         view=base.view)
        i = self._int(sl, "an index")
        if not -n <= i < n:
            raise _Refuse(f"index {i} is out of range for a {n}-vector", sl)
        return Value((), _index(base, i % n))

    # ------------------------------------------------------------------ calls
    def _dotted(self, node: ast.AST) -> str | None:
        parts = []
        while isinstance(node, ast.Attribute):
            parts.append(node.attr)
            node = node.value
        if isinstance(node, ast.Name):
            parts.append(node.id)
            name = ".".join(reversed(parts))
            return "np" + name[5:] if name.startswith("numpy.") else name
        return None

    def call(self, node: ast.Call) -> Value:
        name = self._dotted(node.func)
        if name is None:
            raise _Refuse("only calls of named functions are supported", node)
        if any(isinstance(a, ast.Starred) for a in node.args) or any(
                k.arg is None for k in node.keywords):
            raise _Refuse("`*`/`**` arguments are not supported", node)
        handler = _CALLS.get(name)
        if handler is None:
            if name in self.locals:
                raise _Refuse(f"'{name}' is a value, not a function", node.func)
            raise _Refuse(f"call to unknown function '{name}'", node.func,
                          "supported: " + ", ".join(sorted(_CALLS)))
        kwargs = {k.arg: k.value for k in node.keywords}
        allowed = _KWARGS.get(name, set())
        for k in node.keywords:
            if k.arg not in allowed:
                raise _Refuse(f"{name}() keyword '{k.arg}' is not supported", k)
        arity = _ARITY[name]
        if len(node.args) not in arity:
            want = " or ".join(str(a) for a in sorted(arity))
            raise _Refuse(f"{name}() takes {want} argument(s) here, got {len(node.args)}",
                          node)
        return handler(self, node, list(node.args), kwargs)

    def _grasp(self, node: ast.Call, args: list[ast.expr], kw: dict) -> Value:
        return Value(holding=self._keypoint_index(args[0]))

    def _norm(self, node: ast.Call, args: list[ast.expr], kw: dict) -> Value:
        v = self.array(args[0])
        return Value((), _call("norm" if v.shape else "abs", v.node))

    def _np_dot(self, node: ast.Call, args: list[ast.expr], kw: dict) -> Value:
        return self.dot(self.array(args[0]), self.array(args[1]), node)

    def _cross(self, node: ast.Call, args: list[ast.expr], kw: dict) -> Value:
        a, b = self.array(args[0]), self.array(args[1])
        if a.shape != (3,) or b.shape != (3,):
            raise _Refuse(f"np.cross needs two 3-vectors, got a {a.kind} and a {b.kind}", node)
        return Value((3,), _call("cross", a.node, b.node))

    def _mean(self, node: ast.Call, args: list[ast.expr], kw: dict) -> Value:
        v = self.value(args[0])
        axis = kw.get("axis")
        if v.points is not None:
            if axis is None or self._int(axis, "axis") != 0:
                raise _Refuse("np.mean over keypoints needs axis=0 (the mean point)", node,
                              "np.mean(keypoints[[1, 2]], axis=0)")
            return Value((3,), sx.Call(_NOWHERE, "mean", v.points))
        v = self._array(v, args[0])
        if axis is not None:
            raise _Refuse("axis= is supported only for a set of keypoints", axis)
        if v.shape == ():
            return v
        return Value((), _bin("/", self._sum(v), _num(v.shape[0])))

    def _sum(self, v: Value) -> sx.ExprNode:
        out = _index(v, 0)
        for i in range(1, v.shape[0]):
            out = _bin("+", out, _index(v, i))
        return out

    def _np_sum(self, node: ast.Call, args: list[ast.expr], kw: dict) -> Value:
        v = self.array(args[0])
        return v if v.shape == () else Value((), self._sum(v))

    def _np_array(self, node: ast.Call, args: list[ast.expr], kw: dict) -> Value:
        v = self.value(args[0])
        # np.array copies (a fresh array); np.asarray of an array is the array itself
        return replace(v, view=False) if node.func.attr == "array" else v

    def _unary(fn: str) -> Callable:  # noqa: N805 - a factory used in the class body
        def f(self: _Translator, node: ast.Call, args: list[ast.expr], kw: dict) -> Value:
            v = self.array(args[0])
            return Value(v.shape, _call(fn, v.node))
        return f

    def _square(self, node: ast.Call, args: list[ast.expr], kw: dict) -> Value:
        v = self.array(args[0])
        return Value(v.shape, _bin("*", v.node, v.node))

    def _clip(self, node: ast.Call, args: list[ast.expr], kw: dict) -> Value:
        x, lo, hi = (self.array(a) for a in args)
        if lo.shape != () or hi.shape != ():
            raise _Refuse("np.clip bounds must be numbers", node)
        return Value(x.shape, _call("clip", x.node, lo.node, hi.node))

    def _binary(fn: str) -> Callable:  # noqa: N805 - a factory used in the class body
        def f(self: _Translator, node: ast.Call, args: list[ast.expr], kw: dict) -> Value:
            a, b = self.array(args[0]), self.array(args[1])
            return Value(self._broadcast(a, b, node), _call(fn, a.node, b.node))
        return f

    def _builtin_minmax(fn: str) -> Callable:  # noqa: N805 - a factory used in the class body
        def f(self: _Translator, node: ast.Call, args: list[ast.expr], kw: dict) -> Value:
            vals = [self.array(a) for a in args]
            if len(vals) == 1:
                v = vals[0]
                if v.shape == ():
                    raise _Refuse(f"{fn}() of a single number", node)
                out = _index(v, 0)
                for i in range(1, v.shape[0]):
                    out = _call(fn, out, _index(v, i))
                return Value((), out)
            if any(v.shape != () for v in vals):
                raise _Refuse(f"{node.func.id}() of vectors is ambiguous; use "
                              f"np.{'maximum' if fn == 'max' else 'minimum'}", node)
            out = vals[0].node
            for v in vals[1:]:
                out = _call(fn, out, v.node)
            return Value((), out)
        return f

    _abs = _unary("abs")
    _sqrt = _unary("sqrt")
    _arccos = _unary("arccos")
    _cos = _unary("cos")
    _sin = _unary("sin")
    _maximum = _binary("max")
    _minimum = _binary("min")
    _max = _builtin_minmax("max")
    _min = _builtin_minmax("min")


_AUG = {ast.Add: "+=", ast.Sub: "-=", ast.Mult: "*=", ast.Div: "/="}
_OPERATORS = {ast.Mod: "%", ast.FloorDiv: "//", ast.LShift: "<<", ast.RShift: ">>",
              ast.BitOr: "|", ast.BitAnd: "&", ast.BitXor: "^"}

T = _Translator
_CALLS: dict[str, Callable] = {
    GRASP_HELPER: T._grasp,
    "np.linalg.norm": T._norm,
    "np.dot": T._np_dot,
    "np.cross": T._cross,
    "np.mean": T._mean,
    "np.sum": T._np_sum,
    "np.array": T._np_array,
    "np.asarray": T._np_array,
    "np.abs": T._abs,
    "np.absolute": T._abs,
    "abs": T._abs,
    "np.sqrt": T._sqrt,
    "np.square": T._square,
    "np.arccos": T._arccos,
    "np.cos": T._cos,
    "np.sin": T._sin,
    "np.clip": T._clip,
    "np.maximum": T._maximum,
    "np.minimum": T._minimum,
    "np.max": T._max,
    "np.min": T._min,
    "max": T._max,
    "min": T._min,
}
_ARITY: dict[str, set[int]] = {name: {1} for name in _CALLS}
_ARITY.update({"np.dot": {2}, "np.cross": {2}, "np.clip": {3}, "np.maximum": {2},
               "np.minimum": {2}, "max": set(range(1, 9)), "min": set(range(1, 9))})
_KWARGS: dict[str, set[str]] = {"np.mean": {"axis"}}
