"""``.goc`` front-end: task-spec text -> :class:`~gocmpc.spec.document.Document` with positions.

The grammar is ``grammars/goc.lark``; it imports the relation rules of ``expr.lark`` so that
a relation (``waypoint at(?a.ee, o.center)``) ends where the expression language says it
does. The reader produces exactly the plain data the equivalent YAML would give, with the
same paths in ``positions``/``key_positions``, so :func:`validate_document` reports errors
at the right place for both syntaxes. Mapping:

========================================  =================================================
``task n`` / ``description "..."``          ``task: n`` / ``description: ...``
``use a, b`` (repeatable)                   ``uses: [a, b]``
``agent n { k v ... }``                     ``agents: {n: {k: v}}`` (same for ``object``)
``keypoint c [x, y, z]``                    ``keypoints: {c: [x, y, z]}``
``[0.3..0.45, 0, 0]``                       ``[[0.3, 0.45], 0, 0]`` (a coordinate range)
``action n(?a: agent, h: number = 1) {}``   ``actions: [{name: n, params: [{name, type, default}]}]``
``stage s { agents ?a  waypoint r  ... }``  ``stages: [{name: s, agents: [?a], waypoint: [r]}]``
``grasp o, ?b: p`` (who grasps, optional)   ``grasp: [o, "?b: p"]``
``plan { id: act(x, k=v) after a.s }``      ``plan: [{id, action, args, after}]``
``order r`` / ``success { r ... }``          ``order: [r]`` / ``success: [r, ...]``
``distinct ?a, ?b`` (repeatable)            ``distinct: [[?a, ?b], ...]``
``disturbance push o at 1 delta [...]``     ``disturbances: [{kind: push, target: o, ...}]``
``settings { k v  weights { ... } }``       ``settings: {...}``
========================================  =================================================

Relations are kept as the verbatim source slice; ``step()`` gives ``args: []`` and a bare
``step`` leaves ``args`` out. Keys the AST does not know are passed through so that the
validator names them at their position.
"""

from __future__ import annotations

import difflib
import json
import math
import re
from functools import lru_cache
from importlib import resources
from typing import Any

from lark import Lark, Token, Tree
from lark.exceptions import (
    LarkError,
    UnexpectedCharacters,
    UnexpectedEOF,
    UnexpectedInput,
    UnexpectedToken,
)

from gocmpc.errors import Diagnostic, SpecError
from gocmpc.source import Span
from gocmpc.spec import limits
from gocmpc.spec.document import Document, Path

#: top-level keywords, in the order a spec usually lists them (also used in messages)
TOP_KEYWORDS = ("task", "description", "use", "agent", "object", "action", "plan", "order",
                "distinct", "success", "disturbance", "settings")
#: every reserved word of the syntax (a bare value equal to one of these must be quoted)
KEYWORDS = frozenset(TOP_KEYWORDS + ("keypoint", "waypoint", "path", "agents", "grasp",
                                     "release", "stage", "after", "true", "false"))

_INT = re.compile(r"[-+]?\d+")

#: how terminals are named in error messages
_TERMINAL_NAMES = {
    "NAME": "a name", "VAR": "a variable like ?a", "NUM": "a number", "RANGE": "a range a..b",
    "STRING": 'a "string"', "$END": "the end of the file", "expr__NUMBER": "a number",
    "expr__CMP": "a comparison", "expr__ADDOP": "'+' or '-'", "expr__MULOP": "'*' or '/'",
}


def _load_import(base_path: str | None, grammar_path: str) -> tuple[str, str]:
    """Lark import hook: ``%import expr (...)`` reads ``expr.lark`` from the package data."""
    name = grammar_path.removesuffix(".lark") + ".lark"
    text = resources.files("gocmpc.grammars").joinpath(name).read_text(encoding="utf-8")
    return name, text


@lru_cache(maxsize=1)
def _parser() -> Lark:
    grammar = resources.files("gocmpc.grammars").joinpath("goc.lark").read_text(encoding="utf-8")
    return Lark(grammar, start="start", parser="lalr", propagate_positions=True,
                maybe_placeholders=False, import_paths=[_load_import])


def comment_tokens(source: str) -> list[tuple[int, int, str]]:
    """The comments of ``.goc`` text as the grammar's lexer finds them (a '#' in a string is
    not one): (line, column, text from the '#'), 1-based; [] for text that does not lex."""
    try:
        return [(t.line, t.column, str(t).rstrip("\r\n"))
                for t in _parser().lex(source, dont_ignore=True) if t.type == "SH_COMMENT"]
    except LarkError:
        return []


def read_goc(source: str, file: str) -> Document:
    """Parse ``.goc`` text into a positioned document; syntax errors become :class:`SpecError`."""
    try:
        limits.check_source(source, file)
        _check_nesting(source, file)
    except SpecError as e:
        raise SpecError(e.diagnostics, {file: source}) from None
    try:
        tree = _parser().parse(source)
    except UnexpectedInput as e:
        raise SpecError([_syntax_diagnostic(e, source, file)], {file: source}) from None
    except (LarkError, RecursionError):  # defensive: lark raises nothing else on bad input
        raise SpecError([Diagnostic("cannot parse this file", Span(file, 1, 1))],
                        {file: source}) from None
    reader = _Reader(Document({}, file, source))
    try:
        reader.document(tree)
    except RecursionError:
        reader.diags.append(Diagnostic("the spec is nested too deeply", Span(file, 1, 1)))
    if reader.diags:
        raise SpecError(reader.diags, {file: source})
    return reader.doc


def _check_nesting(source: str, file: str) -> None:
    """Brackets and braces nested deeper than :data:`limits.MAX_NESTING` (outside strings and
    comments), located at the first bracket too many; the reader is recursive."""
    depth = 0
    i, n = 0, len(source)
    while i < n:
        c = source[i]
        if c == "#":
            end = source.find("\n", i)
            i = n if end < 0 else end
            continue
        if c == '"':  # a string ends at the next unescaped quote on the line
            i += 1
            while i < n and source[i] not in '"\n':
                i += 2 if source[i] == "\\" else 1
        elif c in "([{":
            depth += 1
            if depth > limits.MAX_NESTING:
                line, col = limits.position(source, i)
                raise SpecError([Diagnostic(f"nested more than {limits.MAX_NESTING} levels deep",
                                            Span(file, line, col))])
        elif c in ")]}":
            depth = max(0, depth - 1)
        i += 1


# ---- tree -> plain data ------------------------------------------------------------------

class _Reader:
    """Walks the parse tree, building plain data and recording the span of every path."""

    def __init__(self, doc: Document):
        self.doc = doc
        self.diags: list[Diagnostic] = []
        #: (container path, key) of lists/dicts built by repeatable keywords
        self._appendable: set[Path] = set()

    # -- spans
    def span(self, node: Tree | Token) -> Span:
        f = self.doc.file
        if isinstance(node, Token):
            return Span(f, node.line, node.column, node.end_line, node.end_column)
        m = node.meta
        if getattr(m, "empty", True):
            return Span(f, 1, 1)
        return Span(f, m.line, m.column, m.end_line, m.end_column)

    def keyword_span(self, node: Tree, keyword: str) -> Span:
        """The span of the (filtered-out) keyword a rule starts with."""
        s = self.span(node)
        return Span(s.file, s.line, s.column, s.line, s.column + len(keyword))

    def error(self, message: str, span: Span, hint: str | None = None) -> None:
        self.diags.append(Diagnostic(message, span, hint))

    # -- generic setters
    def put(self, out: dict[str, Any], path: Path, key: str, key_span: Span,
            build: Any) -> None:
        """``out[key] = build(path + (key,))`` unless ``key`` is already there."""
        if key in out:
            self.error(f"duplicate key '{key}'", key_span)
            return
        self.doc.key_positions[path + (key,)] = key_span
        out[key] = build(path + (key,))

    def container(self, out: dict[str, Any], path: Path, key: str, key_span: Span,
                  span: Span, empty: Any) -> Any | None:
        """The list/dict a repeatable keyword adds to, created on first use."""
        p = path + (key,)
        if key not in out:
            out[key] = empty
            self._appendable.add(p)
            self.doc.key_positions[p] = key_span
            self.doc.positions[p] = span
        elif p not in self._appendable:
            self.error(f"duplicate key '{key}'", key_span)
            return None
        return out[key]

    def append(self, out: dict[str, Any], path: Path, key: str, key_span: Span, span: Span,
               items: list[tuple[Any, Any]]) -> None:
        """Append ``build(path)`` for each ``(node, build)`` to the list ``out[key]``."""
        target = self.container(out, path, key, key_span, span, [])
        if target is None:
            return
        for node, build in items:
            p = path + (key, len(target))
            self.doc.positions[p] = self.span(node)
            target.append(build(node, p))

    # -- values
    def value(self, node: Tree | Token, path: Path) -> Any:
        self.doc.positions[path] = self.span(node)
        if isinstance(node, Token):  # pragma: no cover - every literal is wrapped in a rule
            return str(node)
        kind = node.data
        if kind == "block":
            return self.block(node, path)
        if kind == "number":
            return self.number(node.children[0])
        if kind == "range":
            text = str(node.children[0])
            low, _, high = text.partition("..")
            tok = node.children[0]
            return [self.number(tok, low.strip()), self.number(tok, high.strip())]
        if kind == "string":
            return self.string(node.children[0])
        if kind in ("true", "false"):
            return kind == "true"
        if kind == "name":
            return str(node.children[0])
        if kind == "dotted":
            return ".".join(str(c) for c in node.children)
        if kind in ("qualified", "sum_arg"):  # `?b: o`, `bin.center + [0, 0, 1]`: as written
            m = node.meta
            return self.doc.source[m.start_pos:m.end_pos]
        if kind == "vector":
            return [self.value(c, path + (i,)) for i, c in enumerate(node.children)]
        raise AssertionError(f"unhandled rule {kind}")  # pragma: no cover - grammar bug

    def number(self, tok: Token, text: str | None = None) -> int | float:
        text = str(tok) if text is None else text
        if len(text) > limits.MAX_NUMBER_LENGTH:  # int() of 4,300+ digits raises
            self.error(f"a number of {len(text):,} characters; at most "
                       f"{limits.MAX_NUMBER_LENGTH}", self.span(tok))
            return 0.0
        if _INT.fullmatch(text):
            return int(text)
        v = float(text)
        if not math.isfinite(v):
            self.error(f"number {text} is out of range", self.span(tok))
            return 0.0
        return v

    def string(self, tok: Token) -> str:
        try:
            return json.loads(str(tok), strict=False)
        except ValueError:
            self.error("invalid escape in string (use \\\" \\\\ \\n \\t or \\uXXXX)",
                       self.span(tok))
            return str(tok)[1:-1]

    def names(self, out: dict[str, Any], path: Path, key: str, entry: Tree,
              names: Tree) -> None:
        self.append(out, path, key, self.keyword_span(entry, key), self.span(names),
                    [(c, self.value) for c in names.children])

    def relation(self, rel: Tree, path: Path) -> str:
        m = rel.meta
        self.doc.positions[path] = self.span(rel)
        return self.doc.source[m.start_pos:m.end_pos]

    # -- blocks
    def block(self, tree: Tree, path: Path, out: dict[str, Any] | None = None) -> dict[str, Any]:
        out = {} if out is None else out
        self.doc.positions.setdefault(path, self.span(tree))
        for entry in tree.children:
            kind = entry.data
            if kind == "pair":
                key, val = entry.children
                self.put(out, path, str(key), self.span(key),
                         lambda p, v=val: self.value(v, p))
            elif kind == "keypoint":
                name_node, val = entry.children
                kps = self.container(out, path, "keypoints", self.keyword_span(entry, kind),
                                     self.span(entry), {})
                if kps is not None:
                    self.put(kps, path + ("keypoints",), self.word(name_node),
                             self.span(name_node), lambda p, v=val: self.value(v, p))
            elif kind in ("waypoint", "path"):
                (rel,) = entry.children
                self.append(out, path, kind, self.keyword_span(entry, kind), self.span(entry),
                            [(rel, self.relation)])
            elif kind in ("agents", "grasp", "release"):
                self.names(out, path, kind, entry, entry.children[0])
            elif kind == "stage":
                name, body = entry.children
                self.append(out, path, "stages", self.keyword_span(entry, kind),
                            self.span(entry), [(entry, lambda n, p, nm=name, b=body:
                                                self.named_block(nm, b, p))])
            else:  # pragma: no cover - grammar bug
                raise AssertionError(f"unhandled entry {kind}")
        return out

    def named_block(self, name: Token, body: Tree, path: Path) -> dict[str, Any]:
        """``stage grasp {...}`` -> ``{name: grasp, ...}``."""
        out: dict[str, Any] = {}
        self.put(out, path, "name", self.span(name), lambda p: self.token_value(name, p))
        return self.block(body, path, out)

    def word(self, node: Tree) -> str:
        """The text of a name or string used as a key (no position is recorded)."""
        tok = node.children[0]
        return self.string(tok) if node.data == "string" else str(tok)

    def token_value(self, tok: Token, path: Path) -> str:
        self.doc.positions[path] = self.span(tok)
        return str(tok)

    # -- the document
    def document(self, tree: Tree) -> None:
        root: dict[str, Any] = self.doc.data
        self.doc.positions[()] = Span(self.doc.file, 1, 1)
        for item in tree.children:
            kind = item.data
            handler = getattr(self, f"item_{kind}")
            handler(root, item, self.keyword_span(item, kind))

    def item_task(self, root: dict[str, Any], item: Tree, kw: Span) -> None:
        self.put(root, (), "task", kw, lambda p: self.value(item.children[0], p))

    def item_description(self, root: dict[str, Any], item: Tree, kw: Span) -> None:
        tok = item.children[0]
        self.put(root, (), "description", kw, lambda p: self.string_at(tok, p))

    def string_at(self, tok: Token, path: Path) -> str:
        self.doc.positions[path] = self.span(tok)
        return self.string(tok)

    def item_use(self, root: dict[str, Any], item: Tree, kw: Span) -> None:
        names = item.children[0]
        self.append(root, (), "uses", kw, self.span(names),
                    [(c, self.value) for c in names.children])

    def _declaration(self, root: dict[str, Any], item: Tree, kw: Span, key: str) -> None:
        name_node, body = item.children
        decls = self.container(root, (), key, kw, self.span(item), {})
        if decls is None:
            return
        name = self.word(name_node)
        path = (key,)
        if name in decls:
            self.error(f"duplicate {item.data} '{name}'", self.span(name_node))
            return
        self.doc.key_positions[path + (name,)] = self.span(name_node)
        s, e = self.span(name_node), self.span(body)
        self.doc.positions[path + (name,)] = Span(s.file, s.line, s.column, e.end_line,
                                                  e.end_column)
        decls[name] = self.block(body, path + (name,))

    def item_agent(self, root: dict[str, Any], item: Tree, kw: Span) -> None:
        self._declaration(root, item, kw, "agents")

    def item_object(self, root: dict[str, Any], item: Tree, kw: Span) -> None:
        self._declaration(root, item, kw, "objects")

    def item_action(self, root: dict[str, Any], item: Tree, kw: Span) -> None:
        self.append(root, (), "actions", kw, self.span(item), [(item, self.action)])

    def action(self, item: Tree, path: Path) -> dict[str, Any]:
        name, *rest = item.children
        body = rest[-1]
        out: dict[str, Any] = {}
        self.put(out, path, "name", self.span(name), lambda p: self.token_value(name, p))
        if len(rest) == 2:
            params = rest[0]
            self.put(out, path, "params", self.span(params),
                     lambda p: self.params(params, p))
        return self.block(body, path, out)

    def params(self, params: Tree, path: Path) -> list[dict[str, Any]]:
        self.doc.positions[path] = self.span(params)
        out = []
        for i, param in enumerate(params.children):
            p = path + (i,)
            self.doc.positions[p] = self.span(param)
            name, typ, *default = param.children
            d: dict[str, Any] = {}
            self.put(d, p, "name", self.span(name), lambda q, t=name: self.token_value(t, q))
            self.put(d, p, "type", self.span(typ), lambda q, t=typ: self.token_value(t, q))
            if default:
                self.put(d, p, "default", self.span(default[0]),
                         lambda q, v=default[0]: self.value(v, q))
            out.append(d)
        return out

    def item_plan(self, root: dict[str, Any], item: Tree, kw: Span) -> None:
        self.append(root, (), "plan", kw, self.span(item),
                    [(step, self.step) for step in item.children])

    def step(self, step: Tree, path: Path) -> dict[str, Any]:
        sid, action, *rest = step.children
        out: dict[str, Any] = {}
        self.put(out, path, "id", self.span(sid), lambda p: self.token_value(sid, p))
        self.put(out, path, "action", self.span(action), lambda p: self.token_value(action, p))
        for clause in rest:
            if clause.data == "args":
                self.put(out, path, "args", self.span(clause), lambda p, c=clause: self.args(c, p))
            else:
                self.names(out, path, str(clause.data), clause, clause.children[0])
        return out

    def args(self, args: Tree, path: Path) -> list[Any] | dict[str, Any]:
        self.doc.positions[path] = self.span(args)
        kinds = {isinstance(a, Tree) and a.data == "kwarg" for a in args.children}
        if len(kinds) > 1:
            first_kw = next(a for a in args.children if isinstance(a, Tree) and a.data == "kwarg")
            self.error("a step's arguments are either all positional or all 'name=value'",
                       self.span(first_kw))
            return []
        if kinds == {True}:
            out: dict[str, Any] = {}
            for a in args.children:
                key, val = a.children
                self.put(out, path, str(key), self.span(key), lambda p, v=val: self.value(v, p))
            return out
        return [self.value(a, path + (i,)) for i, a in enumerate(args.children)]

    def item_order(self, root: dict[str, Any], item: Tree, kw: Span) -> None:
        self.append(root, (), "order", kw, self.span(item), [(item.children[0], self.relation)])

    def item_distinct(self, root: dict[str, Any], item: Tree, kw: Span) -> None:
        names = item.children[0]
        self.append(root, (), "distinct", kw, self.span(item),
                    [(names, lambda n, p: [self.value(c, p + (i,))
                                           for i, c in enumerate(n.children)])])

    def item_success(self, root: dict[str, Any], item: Tree, kw: Span) -> None:
        self.append(root, (), "success", kw, self.span(item),
                    [(si.children[0], self.relation) for si in item.children])

    def item_disturbance(self, root: dict[str, Any], item: Tree, kw: Span) -> None:
        self.append(root, (), "disturbances", kw, self.span(item), [(item, self.disturbance)])

    def disturbance(self, item: Tree, path: Path) -> dict[str, Any]:
        kind, target, *clauses = item.children
        out: dict[str, Any] = {}
        self.put(out, path, "kind", self.span(kind), lambda p: self.token_value(kind, p))
        self.put(out, path, "target", self.span(target), lambda p: self.value(target, p))
        for clause in clauses:
            key, val = clause.children
            self.put(out, path, str(key), self.span(key), lambda p, v=val: self.value(v, p))
        return out

    def item_settings(self, root: dict[str, Any], item: Tree, kw: Span) -> None:
        self.put(root, (), "settings", kw, lambda p: self.block(item.children[0], p))


# ---- syntax errors -----------------------------------------------------------------------

def _describe(terminal: str) -> str:
    if terminal in _TERMINAL_NAMES:
        return _TERMINAL_NAMES[terminal]
    for t in _parser().terminals:
        if t.name == terminal and t.pattern.type == "str":
            return f"'{t.pattern.value}'"
    return terminal.lower()


def _expected_text(expected: set[str]) -> str:
    names = sorted({_describe(t) for t in expected})
    if len(names) > 10:
        names = names[:10] + ["..."]
    return ", ".join(names)


def _end_position(source: str) -> tuple[int, int]:
    """The position just after the last character (on the last line that has text)."""
    lines = limits.source_lines(source.rstrip()) or [""]
    return len(lines), len(lines[-1]) + 1


def _syntax_diagnostic(e: UnexpectedInput, source: str, file: str) -> Diagnostic:
    line, col = (getattr(e, "line", 0) or 0), (getattr(e, "column", 0) or 0)
    if isinstance(e, UnexpectedCharacters):
        ch = source[e.pos_in_stream] if 0 <= e.pos_in_stream < len(source) else ""
        if ch == '"':
            msg = "unterminated string: a string must be closed by '\"' on the same line"
        else:
            msg = f"unexpected character {ch!r}"
        return Diagnostic(msg, Span(file, max(line, 1), max(col, 1)))
    if isinstance(e, UnexpectedToken):
        return _token_diagnostic(e, source, file)
    if isinstance(e, UnexpectedEOF):  # pragma: no cover - LALR reports EOF as UnexpectedToken
        end_line, end_col = _end_position(source)
        return Diagnostic("the file ends too early", Span(file, end_line, end_col))
    return Diagnostic("syntax error", Span(file, max(line, 1), max(col, 1)))  # pragma: no cover


def _token_diagnostic(e: UnexpectedToken, source: str, file: str) -> Diagnostic:
    tok = e.token
    expected = set(e.expected)
    stack = []
    if e.interactive_parser is not None:
        stack = [v for v in e.interactive_parser.parser_state.value_stack if isinstance(v, Token)]
    at_end = tok.type == "$END"
    if at_end:
        line, col = _end_position(source)
    else:
        line, col = max(tok.line or 1, 1), max(tok.column or 1, 1)
    span = Span(file, line, col)
    shown = "the end of the file" if at_end else f"'{tok}'"
    open_braces = [t for t in stack if t.type == "LBRACE"]

    if "RBRACE" in expected and open_braces and (at_end or str(tok) in TOP_KEYWORDS):
        b = open_braces[-1]
        return Diagnostic(f"missing '}}' before {shown}: the '{{' at line {b.line}, column "
                          f"{b.column} is never closed", span)
    if "COLON" in expected and any(t.type == "PLAN" for t in stack) and \
            not any(t.type == "LPAR" for t in stack[-2:]):
        last = stack[-1] if stack else None
        step = f" after '{last}'" if last is not None and last.type == "NAME" else ""
        return Diagnostic(f"missing ':'{step} in a plan step", span,
                          hint="a plan step is written 'id: action(args)'")
    top = {k.upper() for k in TOP_KEYWORDS}
    if tok.type == "NAME" and expected and expected <= top | {"$END"}:
        close = difflib.get_close_matches(str(tok), TOP_KEYWORDS, n=1)
        hint = f"did you mean '{close[0]}'?" if close else "allowed: " + ", ".join(TOP_KEYWORDS)
        return Diagnostic(f"unknown keyword '{tok}'", span, hint=hint)
    if at_end:
        return Diagnostic(f"the file ends too early; expected {_expected_text(expected)}", span)
    if tok.type == "STRING" and "NAME" in expected and "STRING" not in expected:
        return Diagnostic(f"expected a name here, not the string {tok}", span)
    return Diagnostic(f"unexpected {shown}; expected {_expected_text(expected)}", span)
