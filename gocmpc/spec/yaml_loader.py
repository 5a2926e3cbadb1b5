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
from gocmpc.spec.document import Document, Path
from gocmpc.spec.span import Span


def read_yaml(source: str, file: str) -> Document:
    """Parse YAML text into a positioned document; syntax errors become :class:`SpecError`."""
    try:
        root = yaml.compose(source, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        span = Span(file, mark.line + 1, mark.column + 1) if mark else Span(file, 1, 1)
        problem = e.problem or e.context or "invalid YAML"
        raise SpecError([Diagnostic(f"YAML syntax error: {problem}", span)],
                        {file: source}) from None
    except yaml.YAMLError as e:  # pragma: no cover - unmarked errors are rare
        raise SpecError([Diagnostic(f"YAML error: {e}", Span(file, 1, 1))], {file: source}) from None
    doc = Document(None, file, source)
    if root is None:
        raise SpecError([Diagnostic("the file is empty", Span(file, 1, 1))], {file: source})
    diags: list[Diagnostic] = []
    doc.data = _convert(root, (), doc, diags, set())
    if diags:
        raise SpecError(diags, {file: source})
    return doc


def _span(node: yaml.Node, file: str) -> Span:
    s, e = node.start_mark, node.end_mark
    line, col = s.line + 1, s.column + 1
    if isinstance(node, yaml.ScalarNode) and node.style in ("'", '"'):
        col += 1  # point at the text, not the quote, so expression offsets line up
    return Span(file, line, col, e.line + 1, e.column + 1)


def _convert(node: yaml.Node, path: Path, doc: Document, diags: list[Diagnostic],
             open_nodes: set[int]) -> Any:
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
            out[key] = _convert(value_node, path + (key,), doc, diags, open_nodes)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_convert(v, path + (i,), doc, diags, open_nodes)
                for i, v in enumerate(node.value)]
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
