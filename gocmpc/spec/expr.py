"""Parsing of constraint expressions into a small syntax tree with source spans.

Expressions are the same language in YAML (a string per constraint) and in ``.goc`` files.
The grammar is ``grammars/expr.lark``; this module turns lark's tree into frozen dataclasses
that the compiler (:mod:`gocmpc.ir.compile`) resolves and type-checks. Nothing here ever
evaluates user text.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from functools import lru_cache
from importlib import resources

from lark import Lark, Token, Transformer, Tree, v_args
from lark.exceptions import (
    UnexpectedCharacters,
    UnexpectedEOF,
    UnexpectedInput,
    UnexpectedToken,
    VisitError,
)

from gocmpc.errors import Diagnostic, SpecError
from gocmpc.operators import INFIX, PRECEDENCE
from gocmpc.source import Span
from gocmpc.spec import limits


@dataclass(frozen=True)
class ExprNode:
    span: Span = field(compare=False, repr=False)


@dataclass(frozen=True)
class Num(ExprNode):
    value: float


@dataclass(frozen=True)
class Vec(ExprNode):
    items: tuple[ExprNode, ...]


@dataclass(frozen=True)
class Ref(ExprNode):
    """A dotted name: ``red.center``, ``?a.ee``, ``left.ee``, ``o`` (parts[0] may be ``?x``)."""

    parts: tuple[str, ...]

    @property
    def text(self) -> str:
        return ".".join(self.parts)


@dataclass(frozen=True)
class Call(ExprNode):
    name: str
    args: tuple[ExprNode, ...]
    kwargs: tuple[tuple[str, ExprNode], ...] = ()


@dataclass(frozen=True)
class BinOp(ExprNode):
    op: str  # + - * /
    left: ExprNode
    right: ExprNode


@dataclass(frozen=True)
class Neg(ExprNode):
    arg: ExprNode


@dataclass(frozen=True)
class Index(ExprNode):
    base: ExprNode
    index: ExprNode


@dataclass(frozen=True)
class Compare(ExprNode):
    op: str  # <= >= == < >
    left: ExprNode
    right: ExprNode


def children(node: ExprNode) -> tuple[ExprNode, ...]:
    """The sub-expressions of ``node`` in source order (a call's keyword values last)."""
    match node:
        case Vec(items=items):
            return items
        case Call(args=args, kwargs=kwargs):
            return args + tuple(v for _, v in kwargs)
        case BinOp(left=a, right=b) | Compare(left=a, right=b):
            return (a, b)
        case Neg(arg=a):
            return (a,)
        case Index(base=a, index=b):
            return (a, b)
    return ()


def walk(node: ExprNode) -> Iterator[ExprNode]:
    """``node`` and every sub-expression, depth first, parents before children."""
    yield node
    for c in children(node):
        yield from walk(c)


def map_children(node: ExprNode, fn: Callable[[ExprNode], ExprNode]) -> ExprNode:
    """``node`` with ``fn`` applied to each of its sub-expressions (leaves unchanged)."""
    match node:
        case Vec(items=items):
            return replace(node, items=tuple(fn(i) for i in items))
        case Call(args=args, kwargs=kwargs):
            return replace(node, args=tuple(fn(a) for a in args),
                           kwargs=tuple((k, fn(v)) for k, v in kwargs))
        case BinOp(left=a, right=b) | Compare(left=a, right=b):
            return replace(node, left=fn(a), right=fn(b))
        case Neg(arg=a):
            return replace(node, arg=fn(a))
        case Index(base=a, index=b):
            return replace(node, base=fn(a), index=fn(b))
    return node


def to_text(node: ExprNode) -> str:
    """Canonical source text of an expression (used by the formatters and labels)."""
    match node:
        case Num(value=v):
            return _num(v)
        case Vec(items=items):
            return "[" + ", ".join(to_text(i) for i in items) + "]"
        case Ref():
            return node.text
        case Call(name=name, args=args, kwargs=kwargs):
            parts = [to_text(a) for a in args] + [f"{k}={to_text(v)}" for k, v in kwargs]
            return f"{name}({', '.join(parts)})"
        case BinOp(op=op, left=left, right=right):
            return f"{_wrap(left, op, False)} {op} {_wrap(right, op, True)}"
        case Neg(arg=arg):
            inner = to_text(arg)
            return f"-({inner})" if isinstance(arg, BinOp) else f"-{inner}"
        case Index(base=base, index=index):
            b = to_text(base)
            if isinstance(base, (BinOp, Neg, Compare)):
                b = f"({b})"
            return f"{b}[{to_text(index)}]"
        case Compare(op=op, left=left, right=right):
            return f"{to_text(left)} {op} {to_text(right)}"
    raise TypeError(f"not an expression node: {node!r}")


def _wrap(node: ExprNode, parent_op: str, right: bool) -> str:
    text = to_text(node)
    if isinstance(node, BinOp):
        p, c = PRECEDENCE[parent_op], PRECEDENCE[node.op]
        if c < p or (right and c == p and not INFIX[parent_op].associative):
            return f"({text})"
    return text


def _num(v: float) -> str:
    if float(v).is_integer() and abs(v) < 1e15:
        return str(int(v))
    return repr(float(v))


@lru_cache(maxsize=1)
def _parser() -> Lark:
    grammar = resources.files("gocmpc.grammars").joinpath("expr.lark").read_text()
    return Lark(grammar, start="relation", parser="lalr", propagate_positions=True,
                maybe_placeholders=False)


class _Build(Transformer):
    """Lark tree -> ExprNode, with spans relative to the expression text."""

    def __init__(self, base: Span):
        super().__init__()
        self.base = base

    def _span(self, meta_or_tok) -> Span:
        m = meta_or_tok
        if isinstance(m, Token):
            return self.base.shifted(m.line, m.column, m.end_line, m.end_column)
        if getattr(m, "empty", False):
            return self.base
        return self.base.shifted(m.line, m.column, m.end_line, m.end_column)

    @v_args(meta=True)
    def compare(self, meta, children):
        left, op, right = children
        return Compare(self._span(meta), str(op), left, right)

    @v_args(meta=True)
    def binop(self, meta, children):
        left, op, right = children
        return BinOp(self._span(meta), str(op), left, right)

    @v_args(meta=True)
    def neg(self, meta, children):
        (arg,) = children
        if isinstance(arg, Num):
            return Num(self._span(meta), -arg.value)
        return Neg(self._span(meta), arg)

    @v_args(meta=True)
    def index(self, meta, children):
        base, idx = children
        return Index(self._span(meta), base, idx)

    @v_args(meta=True)
    def number(self, meta, children):
        (tok,) = children
        value = float(tok)
        if not math.isfinite(value):  # 1e999: a constant no solver can use
            raise SpecError([Diagnostic(f"the number {tok} is too large (not finite)",
                                        self._span(tok))])
        return Num(self._span(tok), value)

    @v_args(meta=True)
    def vector(self, meta, children):
        return Vec(self._span(meta), tuple(c for c in children if c is not None))

    @v_args(meta=True)
    def call(self, meta, children):
        name, *rest = children
        args, kwargs = [], []
        for r in rest:
            if r is None:
                continue
            if isinstance(r, tuple):
                kwargs.append(r)
            else:
                args.append(r)
        return Call(self._span(meta), str(name), tuple(args), tuple(kwargs))

    def kwarg(self, children):
        name, value = children
        return (str(name), value)

    @v_args(meta=True)
    def ref(self, meta, children):
        return Ref(self._span(meta), tuple(str(c) for c in children))


def parse_expression(text: str, span: Span) -> ExprNode:
    """Parse one relation or expression; ``span`` is where ``text`` starts in its file.

    Raises :class:`SpecError` with the exact position of a syntax error.
    """
    if len(text) > limits.MAX_LINE_LENGTH:
        raise SpecError([Diagnostic(f"an expression of {len(text):,} characters; at most "
                                    f"{limits.MAX_LINE_LENGTH:,}", span)])
    try:
        tree = _parser().parse(text)
    except UnexpectedInput as e:
        raise SpecError([_syntax_diagnostic(e, text, span)]) from None
    _check_depth(tree, span)
    try:
        return _Build(span).transform(tree)
    except VisitError as e:  # lark wraps what a transformer raises
        if isinstance(e.orig_exc, SpecError):
            raise e.orig_exc from None
        raise


def _check_depth(tree: Tree, span: Span) -> None:
    """Refuse a tree deeper than :data:`limits.MAX_EXPR_DEPTH` (5,000 unary minuses) before
    the recursive transform and compiler see it; measured without recursion."""
    stack = [(tree, 1)]
    while stack:
        node, depth = stack.pop()
        if depth > limits.MAX_EXPR_DEPTH:
            where = span
            meta = node.meta
            if not getattr(meta, "empty", True):
                where = span.shifted(meta.line, meta.column)
            raise SpecError([Diagnostic(f"the expression is nested more than "
                                        f"{limits.MAX_EXPR_DEPTH} levels deep", where)])
        stack.extend((c, depth + 1) for c in node.children if isinstance(c, Tree))


def _syntax_diagnostic(e: UnexpectedInput, text: str, span: Span) -> Diagnostic:
    line = getattr(e, "line", 1) or 1
    col = getattr(e, "column", 1) or 1
    if isinstance(e, UnexpectedEOF) or line < 1:
        lines = limits.source_lines(text) or [""]
        line, col = len(lines), len(lines[-1]) + 1
        msg = "expression ends too early"
    elif isinstance(e, UnexpectedCharacters):
        pos = getattr(e, "pos_in_stream", None)
        ch = text[pos] if isinstance(pos, int) and 0 <= pos < len(text) else "?"
        msg = f"unexpected character {ch!r} in expression"
    elif isinstance(e, UnexpectedToken):
        tok = e.token
        shown = "end of expression" if tok.type == "$END" else repr(str(tok))
        msg = f"unexpected {shown} in expression"
    else:  # pragma: no cover - lark has no other UnexpectedInput kinds today
        msg = "syntax error in expression"
    return Diagnostic(msg, span.shifted(line, col))
