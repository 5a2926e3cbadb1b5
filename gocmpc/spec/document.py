"""Plain-data spec documents with positions, validated into the AST.

Both front-ends (YAML, ``.goc``) produce a :class:`Document`: the spec as dicts/lists/scalars
plus a table from *path* (a tuple of keys and list indices) to the :class:`Span` of the value
at that path. :func:`validate_document` runs pydantic, turns its errors into located
diagnostics, and stamps spans onto every AST node.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel, ValidationError

from gocmpc.errors import Diagnostic, SpecError
from gocmpc.source import Span
from gocmpc.spec.ast import KEY_SPAN, Node, TaskSpec

Path = tuple[Any, ...]


@dataclass
class Document:
    """A spec as plain data, with where each value (and each mapping key) came from."""

    data: Any
    file: str
    source: str
    positions: dict[Path, Span] = field(default_factory=dict)
    key_positions: dict[Path, Span] = field(default_factory=dict)

    def span_at(self, path: Path) -> Span:
        """The span of the value at ``path``, or of its nearest enclosing value."""
        p = tuple(path)
        while p:
            if p in self.positions:
                return self.positions[p]
            p = p[:-1]
        return self.positions.get((), Span(self.file, 1, 1))

    def key_span_at(self, path: Path) -> Span:
        return self.key_positions.get(tuple(path)) or self.span_at(path)


def validate_document(doc: Document) -> TaskSpec:
    """Validate a document into a :class:`TaskSpec`, or raise :class:`SpecError`."""
    if not isinstance(doc.data, dict):
        raise SpecError([Diagnostic("a spec is a mapping with 'task', 'agents', 'plan', ...",
                                    doc.span_at(()))], {doc.file: doc.source})
    bad = _non_finite(doc)
    if bad:
        raise SpecError(bad, {doc.file: doc.source})
    try:
        spec = TaskSpec.model_validate(doc.data)
    except ValidationError as e:
        diags = [pydantic_diagnostic(doc, err) for err in e.errors()]
        raise SpecError(_dedupe(diags), {doc.file: doc.source}) from None
    stamp_spans(spec, (), doc)
    return spec


def _non_finite(doc: Document) -> list[Diagnostic]:
    """Every NaN or infinity in the data (``.nan``, ``.inf``, also in plan arguments, which
    the models type as Any), located; walked without recursion. The models refuse the
    strings ``nan``/``inf`` in number fields themselves (``allow_inf_nan=False``)."""
    out: list[Diagnostic] = []
    stack: list[tuple[Path, Any]] = [((), doc.data)]
    while stack:
        path, value = stack.pop()
        if isinstance(value, dict):
            stack.extend((path + (k,), v) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((path + (i,), v) for i, v in enumerate(value))
        elif isinstance(value, float) and not math.isfinite(value):
            label = ".".join(str(p) for p in path) or "spec"
            out.append(Diagnostic(f"{label}: {value!r} is not a finite number",
                                  doc.span_at(path)))
    return sorted(out, key=lambda d: (d.span.line, d.span.column) if d.span else (0, 0))


def _dedupe(diags: list[Diagnostic]) -> list[Diagnostic]:
    seen, out = set(), []
    for d in diags:
        k = (d.message, d.span)
        if k not in seen:
            seen.add(k)
            out.append(d)
    return out


def _loc_to_path(loc: tuple[Any, ...]) -> tuple[Any, ...]:
    # pydantic inserts union-member tags (e.g. 'list[float]', 'float') into locations
    return tuple(p for p in loc if not (isinstance(p, str) and ("[" in p or p in {
        "float", "int", "str", "bool", "constrained-float"})))


def pydantic_diagnostic(doc: Document, err: dict[str, Any]) -> Diagnostic:
    path = _loc_to_path(tuple(err["loc"]))
    kind = err["type"]
    where = ".".join(str(p) for p in path[:-1]) or "the spec"
    last = path[-1] if path else ""
    if kind == "extra_forbidden":
        return Diagnostic(f"unknown field '{last}' in {where}", doc.key_span_at(path),
                          hint=_allowed_fields(doc.data, path))
    if kind == "missing":
        return Diagnostic(f"missing required field '{last}' in {where}", doc.span_at(path[:-1]))
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    if kind == "literal_error":
        expected = err.get("ctx", {}).get("expected", "")
        msg = f"'{err.get('input')}' is not allowed here; expected {expected}"
    label = ".".join(str(p) for p in path) or "spec"
    return Diagnostic(f"{label}: {msg}", doc.span_at(path))


def _allowed_fields(data: Any, path: tuple[Any, ...]) -> str | None:
    model = _model_at(TaskSpec, path[:-1])
    if model is None:
        return None
    names = [n for n in model.model_fields if n != "span"]
    return "allowed: " + ", ".join(names)


def _model_at(model: type[BaseModel], path: tuple[Any, ...]) -> type[BaseModel] | None:
    """Follow a data path through the AST's model types (dict/list entries are skipped)."""
    import typing

    current: Any = model
    for p in path:
        if isinstance(p, int) or (isinstance(current, type) and not issubclass(current, BaseModel)):
            continue
        if not (isinstance(current, type) and issubclass(current, BaseModel)):
            return None
        f = current.model_fields.get(p)
        if f is None:
            # a dict key (agent/object name): stay at the container's value type
            continue
        current = _inner_model(f.annotation, typing)
        if current is None:
            return None
    return current if isinstance(current, type) and issubclass(current, BaseModel) else None


def _inner_model(annotation: Any, typing: Any) -> Any:
    origin = typing.get_origin(annotation)
    if origin is None:
        return annotation if isinstance(annotation, type) else None
    for a in reversed(typing.get_args(annotation)):
        m = _inner_model(a, typing)
        if isinstance(m, type) and issubclass(m, BaseModel):
            return m
    return None


def stamp_spans(value: Any, path: Path, doc: Document) -> None:
    """Write spans from the document into every AST node reached from ``value``."""
    if isinstance(value, Node):
        object.__setattr__(value, "span", doc.span_at(path))
        for name in type(value).model_fields:
            if name == "span":
                continue
            child = getattr(value, name)
            stamp_spans(child, path + (name,), doc)
            _record_field_spans(value, name, child, path + (name,), doc)
    elif isinstance(value, dict):
        for k, v in value.items():
            stamp_spans(v, path + (k,), doc)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            stamp_spans(v, path + (i,), doc)


def _record_field_spans(node: Node, name: str, child: Any, path: Path, doc: Document) -> None:
    spans = node._field_spans
    spans[name] = doc.span_at(path)
    spans[(KEY_SPAN, name)] = doc.key_span_at(path)
    if isinstance(child, list):
        for i in range(len(child)):
            spans[(name, i)] = doc.span_at(path + (i,))
    elif isinstance(child, dict):
        for k in child:
            spans[(name, k)] = doc.span_at(path + (k,))
            spans[(name, k, KEY_SPAN)] = doc.key_span_at(path + (k,))
