"""YAML front-end: YAML text -> :class:`~gocmpc.spec.document.Document` with positions.

PyYAML's composer gives nodes with marks; we convert them to plain data ourselves so that
every value keeps its line and column, and so that duplicate keys (which PyYAML silently
overwrites) are reported. Mapping keys are taken as written: ``on:`` is the key ``"on"``, not
YAML 1.1's boolean ``true``.
"""

from __future__ import annotations

from typing import Any

import yaml

from gocmpc.errors import Diagnostic, SpecError
from gocmpc.source import Span
from gocmpc.spec import limits
from gocmpc.spec.document import Document, Path


def read_yaml(source: str, file: str) -> Document:
    """Parse YAML text into a positioned document; syntax errors become :class:`SpecError`.

    The limits of :mod:`gocmpc.spec.limits` hold: file size, line length, nesting, alias uses
    and the size after expanding aliases (a billion-laughs file stops at the cap).
    """
    try:
        limits.check_source(source, file)
        _check_line_breaks(source, file)
        _check_events(source, file)
        root = yaml.compose(source, Loader=yaml.SafeLoader)
    except SpecError as e:
        raise SpecError(e.diagnostics, {file: source}) from None
    except yaml.MarkedYAMLError as e:
        raise SpecError([_marked(e, file)], {file: source}) from None
    except yaml.reader.ReaderError as e:  # a control character; it knows only its index
        line, col = limits.position(source, e.position)
        ch = chr(e.character) if isinstance(e.character, int) else str(e.character)
        raise SpecError([Diagnostic(f"character {ch!r} is not allowed in YAML",
                                    Span(file, line, col))], {file: source}) from None
    except yaml.YAMLError as e:  # pragma: no cover - unmarked errors are rare
        raise SpecError([Diagnostic(f"YAML error: {e}", Span(file, 1, 1))], {file: source}) from None
    doc = Document(None, file, source)
    if root is None:
        raise SpecError([Diagnostic("the file is empty", Span(file, 1, 1))], {file: source})
    try:
        _check_expansion(root, file)
    except SpecError as e:
        raise SpecError(e.diagnostics, {file: source}) from None
    diags: list[Diagnostic] = []
    budget = _Budget()
    try:
        doc.data = _convert(root, (), doc, diags, set(), budget)
    except _TooBig as e:
        diags.append(Diagnostic(str(e), e.span))
    if diags:
        raise SpecError(diags, {file: source})
    return doc


def _marked(e: yaml.MarkedYAMLError, file: str) -> Diagnostic:
    mark = e.problem_mark or e.context_mark
    span = Span(file, mark.line + 1, mark.column + 1) if mark else Span(file, 1, 1)
    problem = e.problem or e.context or "invalid YAML"
    return Diagnostic(f"YAML syntax error: {problem}", span)


def _check_line_breaks(source: str, file: str) -> None:
    """PyYAML also breaks lines at a lone CR, NEL, U+2028 and U+2029; lark and our carets do
    not, so such a file would get wrong line numbers: refuse it at the first one."""
    for brk in limits.YAML_ONLY_BREAKS:
        i = source.find(brk)
        while i >= 0 and brk == "\r" and source.startswith("\r\n", i):
            i = source.find(brk, i + 2)
        if i >= 0:
            line, col = limits.position(source, i)
            raise SpecError([Diagnostic(f"line break {brk!r} is not allowed; end lines with "
                                        "'\\n' (or '\\r\\n')", Span(file, line, col))])


def _check_events(source: str, file: str) -> None:
    """Nesting depth and alias uses, from PyYAML's event stream (which is not recursive,
    unlike composing, so a file nested 3,000 deep is refused here, located)."""
    depth = aliases = 0
    for event in yaml.parse(source, Loader=yaml.SafeLoader):
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            depth += 1
            if depth > limits.MAX_NESTING:
                m = event.start_mark
                raise SpecError([Diagnostic(f"nested more than {limits.MAX_NESTING} levels deep",
                                            Span(file, m.line + 1, m.column + 1))])
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            depth -= 1
        elif isinstance(event, yaml.AliasEvent):
            aliases += 1
            if aliases > limits.MAX_ALIASES:
                m = event.start_mark
                raise SpecError([Diagnostic(f"more than {limits.MAX_ALIASES} alias uses (*name)",
                                            Span(file, m.line + 1, m.column + 1))])


def _check_expansion(root: yaml.Node, file: str) -> None:
    """Size and depth of the document once aliases are expanded, computed on the composed
    graph (each node once, without recursion), so a billion-laughs file is refused before
    anything is copied; a chain of aliases nesting each other counts as nesting too."""
    memo: dict[int, tuple[int, int]] = {}
    on_path: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        key = id(node)
        if key in memo:
            continue
        kids = _kids(node)
        if not done:
            if key in on_path:  # an alias inside itself: _convert reports it, located
                memo[key] = (1, 1)
                continue
            on_path.add(key)
            stack.append((node, True))
            stack.extend((k, False) for k in kids if id(k) not in memo)
            continue
        on_path.discard(key)
        sizes = [memo.get(id(k), (1, 1)) for k in kids]
        size = 1 + sum(a for a, _ in sizes)
        # containers only, as _check_events counts them
        depth = int(not isinstance(node, yaml.ScalarNode)) + max((d for _, d in sizes), default=0)
        memo[key] = (size, depth)
        m = node.start_mark
        if size > limits.MAX_EXPANDED_NODES:
            raise SpecError([Diagnostic(
                f"the document expands (through aliases) to more than "
                f"{limits.MAX_EXPANDED_NODES:,} values", Span(file, m.line + 1, m.column + 1))])
        if depth > limits.MAX_NESTING:
            raise SpecError([Diagnostic(
                f"nested more than {limits.MAX_NESTING} levels deep (through aliases)",
                Span(file, m.line + 1, m.column + 1))])


def _kids(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []


class _TooBig(Exception):
    def __init__(self, message: str, span: Span):
        super().__init__(message)
        self.span = span


class _Budget:
    """Nodes converted so far, counting every expansion of an alias."""

    def __init__(self) -> None:
        self.nodes = 0


def _span(node: yaml.Node, file: str) -> Span:
    s, e = node.start_mark, node.end_mark
    line, col = s.line + 1, s.column + 1
    if isinstance(node, yaml.ScalarNode) and node.style in ("'", '"'):
        col += 1  # point at the text, not the quote, so expression offsets line up
    return Span(file, line, col, e.line + 1, e.column + 1)


def _convert(node: yaml.Node, path: Path, doc: Document, diags: list[Diagnostic],
             open_nodes: set[int], budget: _Budget) -> Any:
    budget.nodes += 1
    if budget.nodes > limits.MAX_EXPANDED_NODES:
        raise _TooBig(f"the document expands (through aliases) to more than "
                      f"{limits.MAX_EXPANDED_NODES:,} values", _span(node, doc.file))
    doc.positions[path] = _span(node, doc.file)
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
        # an alias may point back at an enclosing node (`a: &x [*x]`)
        if id(node) in open_nodes:
            diags.append(Diagnostic("a YAML alias refers to a value that contains it",
                                    _span(node, doc.file)))
            return None
        open_nodes = open_nodes | {id(node)}
    if isinstance(node, yaml.MappingNode):
        out: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            # keys are names: take the text as written (YAML 1.1 would read `on` as true)
            if not isinstance(key_node, yaml.ScalarNode):
                diags.append(Diagnostic("mapping keys must be plain names",
                                        _span(key_node, doc.file)))
                continue
            key = str(key_node.value)
            if key in out:
                diags.append(Diagnostic(f"duplicate key '{key}'", _span(key_node, doc.file)))
                continue
            doc.key_positions[path + (key,)] = _span(key_node, doc.file)
            out[key] = _convert(value_node, path + (key,), doc, diags, open_nodes, budget)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_convert(v, path + (i,), doc, diags, open_nodes, budget)
                for i, v in enumerate(node.value)]
    if node.style is None and len(node.value) > limits.MAX_NUMBER_LENGTH \
            and node.tag in ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float"):
        diags.append(Diagnostic(f"a number of {len(node.value):,} characters; at most "
                                f"{limits.MAX_NUMBER_LENGTH}", _span(node, doc.file)))
        return None
    return _scalar(node)


def _scalar(node: yaml.ScalarNode) -> Any:
    # SafeConstructor resolves only ints, floats, bools, nulls, timestamps and strings; an
    # unknown tag (`!foo x`), a bad explicit one (`!!int abc`) or an impossible date
    # (`2001-13-45`) raise, and then the text is kept as a string for the validator to judge.
    try:
        value = yaml.constructor.SafeConstructor().construct_object(node)
    except (yaml.YAMLError, ValueError, TypeError, OverflowError):
        return str(node.value)
    if not isinstance(value, (str, int, float, bool, type(None))):
        return str(node.value)
    return value
