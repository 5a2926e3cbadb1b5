"""Canonical writers: a :class:`TaskSpec` as YAML text or as ``.goc`` text.

Both writers list fields in the AST's order (an action's ``doc`` comes before its stages),
leave out fields that equal their defaults so files stay short, print integral numbers
without ``.0`` and short lists of scalars in flow style (``[0, -0.6, 0]``). Relations are
written verbatim (only surrounding whitespace is dropped in ``.goc``), so for every spec
``S`` the syntax can express, loading ``to_yaml(S)`` or ``to_goc(S)`` gives back ``S``.

Comments are kept when the source text is given (``comments=``): a comment on a line of
its own goes before the entry that followed it in the source, with that entry's
indentation; one after code stays at the end of that entry's line (or, if the entry is no
longer a line of its own, goes before it). Fields that equal their defaults are left out,
and their comments move to the next entry written.

A few specs cannot be written in ``.goc`` (an empty ``uses`` list, an empty plan-step
``agents`` list, ``null`` or mapping values inside plan arguments, names that are not
identifiers where the syntax needs one); :func:`to_goc` raises :class:`SpecError` for them
rather than write a file that reads back differently.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from typing import Any

import yaml
from pydantic import BaseModel
from pydantic.fields import FieldInfo

from gocmpc.errors import Diagnostic, SpecError
from gocmpc.source import Span
from gocmpc.spec.ast import (
    ActionSchema,
    Disturbance,
    Node,
    ObjectDecl,
    Param,
    PlanStep,
    StageDecl,
    TaskSpec,
)
from gocmpc.spec.dsl import KEYWORDS
from gocmpc.spec.expr import parse_expression

_IDENT = r"[A-Za-z_][A-Za-z0-9_]*"
_NAME = re.compile(_IDENT)
_DOTTED = re.compile(rf"\??{_IDENT}(\.{_IDENT})*")
_QUALIFIED = re.compile(rf"{_DOTTED.pattern}[ \t]*:[ \t]*{_DOTTED.pattern}")
_YAML_SIMPLE = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]*")
_YAML_INDICATORS = set("-?:,[]{}#&*!|>'\"%@`")
_WIDTH = 96

#: fields whose entries are relations: always one per line
_RELATION_FIELDS = {(StageDecl, "waypoint"), (StageDecl, "path"), (TaskSpec, "order"),
                    (TaskSpec, "success")}
_STR_TAG = "tag:yaml.org,2002:str"


# ---- shared ----------------------------------------------------------------------------

class _Lines(list):
    """Output lines (str), each with ``at``: the source line of the entry that wrote it
    (None: none known), where comments are put back."""

    def __init__(self) -> None:
        super().__init__()
        self.at: list[int | None] = []

    def append(self, text: str, at: int | None = None) -> None:  # type: ignore[override]
        super().append(text)
        self.at.append(at)


def _line_of(span: Span | None) -> int | None:
    return span.line if span is not None else None


@dataclass(frozen=True)
class Comment:
    """A comment of a spec's source: its ``line`` (1-based), ``text`` (from the '#'), and
    whether code comes before it on its line (``trailing``)."""

    line: int
    text: str
    trailing: bool


def _merged(lines: _Lines, comments: list[Comment]) -> str:
    """``lines`` with ``comments`` put back (module docstring), as text."""
    anchors = sorted({a for a in lines.at if a is not None})
    before: dict[int, list[str]] = {}  # output line index -> comment lines before it
    after: dict[int, str] = {}  # output line index -> trailing comment
    end: list[str] = []
    first: dict[int, int] = {}  # anchor -> its first output line
    for i, a in enumerate(lines.at):
        if a is not None:
            first.setdefault(a, i)
    for c in comments:
        if c.trailing and c.line in first and first[c.line] not in after:
            after[first[c.line]] = c.text
            continue
        nxt = next((a for a in anchors if a > c.line or (c.trailing and a == c.line)), None)
        if nxt is None:
            end.append(c.text)
        else:
            before.setdefault(first[nxt], []).append(c.text)
    out = []
    for i, text in enumerate(lines):
        pad = text[:len(text) - len(text.lstrip(" "))]
        pad = pad.removesuffix("- ") if text.lstrip().startswith("- ") else pad
        out += [f"{pad}{c}" for c in before.get(i, [])]
        out.append(f"{text}  {after[i]}" if i in after else text)
    if end:
        if out and out[-1]:
            out.append("")
        out += end
    return "\n".join(out) + "\n"


def _is_default(info: FieldInfo, value: Any) -> bool:
    if info.is_required():
        return False
    default = info.get_default(call_default_factory=True)
    return _dump(value) == _dump(default)


def _dump(v: Any) -> Any:
    return v.model_dump() if isinstance(v, BaseModel) else v


def _fields(node: Node) -> list[tuple[str, Any]]:
    """``(name, value)`` of the fields that differ from their defaults, in writing order."""
    names = [n for n in type(node).model_fields if n != "span"]
    if isinstance(node, ActionSchema):  # the doc reads best before the stages
        names.remove("doc")
        names.insert(names.index("stages"), "doc")
    fields = type(node).model_fields
    return [(n, getattr(node, n)) for n in names if not _is_default(fields[n], getattr(node, n))]


def _number(v: int | float, yaml_style: bool) -> str:
    if isinstance(v, bool):  # pragma: no cover - callers handle bools first
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if not math.isfinite(v):
        if not yaml_style:
            raise _unwritable(f"the number {v} cannot be written in .goc")
        return ".nan" if math.isnan(v) else (".inf" if v > 0 else "-.inf")
    if v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    text = repr(v)
    if yaml_style and "e" in text and "." not in text:
        mantissa, exponent = text.split("e")
        text = f"{mantissa}.0e{exponent}"  # YAML 1.1 reads 1e-05 as a string
    return text


def _unwritable(message: str, node: Node | None = None) -> SpecError:
    span = node.span if node is not None and node.span is not None else None
    return SpecError([Diagnostic(message, span)])


# ---- YAML ------------------------------------------------------------------------------

class _Block(list):
    """A list always written one entry per line."""

    at: dict[Any, int | None] = {}


class _Flow(dict):
    """A mapping written on one line: ``{name: "?a", type: agent}``."""


def to_yaml(spec: TaskSpec, comments: list[Comment] | None = None) -> str:
    """The spec as canonical YAML text, with ``comments`` of its source put back."""
    lines = _Lines()
    data = _yaml_data(spec)
    first = True
    for key, value in data.items():
        if not first and not _is_scalar(value):
            lines.append("")
        first = False
        _yaml_entry(key, value, 0, lines, data.at.get(key))
    return _merged(lines, comments or [])


class _Map(dict):
    """A node's fields as a mapping, with ``at``: key -> the source line of its entry."""

    at: dict[Any, int | None]


class _Seq(list):
    """A list with ``at``: index -> the source line of its entry."""

    at: dict[Any, int | None]


def _yaml_data(node: Node) -> dict[str, Any]:
    out = _Map()
    out.at = {}
    for name, value in _fields(node):
        out.at[name] = _line_of(node.key_span(name))
        if isinstance(node, ActionSchema) and name == "params":
            out[name] = [_param_yaml(p) for p in value]
        elif (type(node), name) in _RELATION_FIELDS:
            out[name] = _Block(value)
        else:
            out[name] = _yaml_value(value)
        item = out[name]
        if isinstance(item, list):
            if not isinstance(item, _Block):
                item = out[name] = _Seq(item)
            item.at = {i: _line_of(node.field_span((name, i))) for i in range(len(item))}
        elif isinstance(value, dict) and not isinstance(value, Node):
            item = out[name] = _Map(item)
            item.at = {k: _line_of(node.key_span((name, k))) for k in item}
    return out


def _yaml_value(value: Any) -> Any:
    if isinstance(value, Node):
        return _yaml_data(value)
    if isinstance(value, list):
        return [_yaml_value(v) for v in value]
    if isinstance(value, dict):
        return {k: _yaml_value(v) for k, v in value.items()}
    return value


def _param_yaml(p: Param) -> Any:
    """``"name: type = default"`` when that reads back the same, else a flow mapping."""
    name_ok = p.name == p.name.strip() and p.name and not set(p.name) & set(":=")
    d = p.default
    if name_ok and d is None:
        return f"{p.name}: {p.type}"
    if name_ok and isinstance(d, float) and math.isfinite(d):
        return f"{p.name}: {p.type} = {_number(d, True)}"
    if name_ok and isinstance(d, str) and d and d == d.strip() and not _parses_as_float(d):
        return f"{p.name}: {p.type} = {d}"
    out = _Flow(name=p.name, type=p.type)
    if d is not None:
        out["default"] = d
    return out


def _parses_as_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _is_scalar(v: Any) -> bool:
    return not isinstance(v, (list, dict))


def _at(container: Any, key: Any, default: int | None) -> int | None:
    at = getattr(container, "at", None)
    line = at.get(key) if at else None
    return line if line is not None else default


def _yaml_entry(key: str, value: Any, indent: int, lines: _Lines, at: int | None) -> None:
    pad = " " * indent
    k = _yaml_key(key)
    if _is_scalar(value):
        lines.append(f"{pad}{k}: {_yaml_scalar(value, flow=False)}", at)
    elif isinstance(value, _Flow) or (isinstance(value, dict) and not value):
        lines.append(f"{pad}{k}: {_yaml_flow(value)}", at)
    elif isinstance(value, dict):
        lines.append(f"{pad}{k}:", at)
        for kk, vv in value.items():
            _yaml_entry(kk, vv, indent + 2, lines, _at(value, kk, None))
    else:
        flow = _yaml_flow_list(value, len(pad) + len(k) + 2)
        if flow is not None:
            lines.append(f"{pad}{k}: {flow}", at)
        else:
            lines.append(f"{pad}{k}:", at)
            _yaml_items(value, indent + 2, lines)


def _yaml_items(items: list[Any], indent: int, lines: _Lines) -> None:
    pad = " " * indent
    for i, item in enumerate(items):
        at = _at(items, i, None)
        if _is_scalar(item):
            lines.append(f"{pad}- {_yaml_scalar(item, flow=False)}", at)
        elif isinstance(item, _Flow) or not item:
            lines.append(f"{pad}- {_yaml_flow(item)}", at)
        elif isinstance(item, dict):
            start = len(lines)
            for kk, vv in item.items():
                _yaml_entry(kk, vv, indent + 2, lines, _at(item, kk, None))
            lines[start] = f"{pad}- {lines[start][indent + 2:]}"
            lines.at[start] = at if at is not None else lines.at[start]
        else:
            flow = _yaml_flow_list(item, indent + 2)
            if flow is not None:
                lines.append(f"{pad}- {flow}", at)
            else:
                lines.append(f"{pad}-", at)
                _yaml_items(item, indent + 2, lines)


def _yaml_flow_list(items: list[Any], used: int) -> str | None:
    """A list as ``[a, b]`` if it is short and holds only scalars and such lists."""
    if isinstance(items, _Block) and items:
        return None
    try:
        text = _yaml_flow(items)
    except ValueError:
        return None
    return text if used + len(text) <= _WIDTH else None


def _yaml_flow(value: Any) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(_yaml_flow(v) for v in value) + "]"
    if isinstance(value, dict):
        if value and not isinstance(value, _Flow):
            raise ValueError("mappings inside lists are written in block style")
        return "{" + ", ".join(f"{_yaml_key(k)}: {_yaml_flow(v)}" for k, v in value.items()) + "}"
    return _yaml_scalar(value, flow=True)


def _yaml_key(key: Any) -> str:
    key = str(key)
    return key if _YAML_SIMPLE.fullmatch(key) else _yaml_quote(key)


def _yaml_scalar(v: Any, flow: bool) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return _number(v, True)
    s = str(v)
    if _yaml_plain_ok(s, flow):
        return s
    return _yaml_quote(s)


def _yaml_plain_ok(s: str, flow: bool) -> bool:
    if not s or yaml.resolver.Resolver().resolve(yaml.ScalarNode, s, (True, False)) != _STR_TAG:
        return False
    if _YAML_SIMPLE.fullmatch(s):
        return True
    if flow or s != s.strip() or s[0] in _YAML_INDICATORS or ": " in s or " #" in s \
            or s.endswith(":") or not s.isprintable() or not s.isascii():
        return False
    try:  # the last word goes to the YAML reader itself
        return yaml.safe_load(f"k: {s}") == {"k": s}
    except yaml.YAMLError:
        return False


def _yaml_quote(s: str) -> str:
    out = ['"']
    for ch in s:
        o = ord(ch)
        if ch in '"\\':
            out.append("\\" + ch)
        elif 0x20 <= o < 0x7F:
            out.append(ch)
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif o < 0x100:
            out.append(f"\\x{o:02x}")
        elif o < 0x10000:
            out.append(f"\\u{o:04x}")
        else:
            out.append(f"\\U{o:08x}")
    out.append('"')
    return "".join(out)


# ---- .goc ------------------------------------------------------------------------------

def to_goc(spec: TaskSpec, comments: list[Comment] | None = None) -> str:
    """The spec as canonical ``.goc`` text, with ``comments`` of its source put back;
    :class:`SpecError` if it cannot be written."""
    w = _GocWriter()
    w.spec(spec)
    return _merged(w.lines, comments or [])


class _GocWriter:
    def __init__(self) -> None:
        self.lines = _Lines()

    def line(self, indent: int, text: str, at: Span | None = None) -> None:
        self.lines.append("  " * indent + text, _line_of(at))

    def gap(self) -> None:
        if self.lines and self.lines[-1]:
            self.lines.append("")

    def spec(self, spec: TaskSpec) -> None:
        fields = dict(_fields(spec))
        self.line(0, f"task {_goc_word(spec.task)}", spec.key_span("task"))
        if "description" in fields:
            self.line(0, f"description {_goc_string(spec.description or '')}",
                      spec.key_span("description"))
        if "uses" in fields:
            if not spec.uses:
                raise _unwritable("an empty 'uses' list cannot be written in .goc", spec)
            self.line(0, "use " + ", ".join(_goc_name_item(u) for u in spec.uses),
                      spec.key_span("uses"))
        for name, agent in spec.agents.items():
            self.gap()
            self.block(0, f"agent {_goc_word(name)}", agent, spec.key_span(("agents", name)))
        for name, obj in spec.objects.items():
            self.gap()
            self.block(0, f"object {_goc_word(name)}", obj, spec.key_span(("objects", name)))
        for action in spec.actions:
            self.gap()
            self.action(action)
        self.gap()
        self.line(0, "plan {", spec.key_span("plan"))
        for step in spec.plan:
            self.line(1, self.step(step), step.span)
        self.line(0, "}")
        if spec.order or spec.distinct:
            self.gap()
        for i, rel in enumerate(spec.order):
            self.line(0, f"order {_goc_order(rel, spec)}", spec.field_span(("order", i)))
        for i, group in enumerate(spec.distinct):
            if not group:
                raise _unwritable("an empty 'distinct' group cannot be written in .goc", spec)
            self.line(0, "distinct " + ", ".join(_goc_name_item(v) for v in group),
                      spec.field_span(("distinct", i)))
        if spec.success:
            self.gap()
            self.line(0, "success {", spec.key_span("success"))
            self.relations(1, spec.success, spec, "success")
            self.line(0, "}")
        if spec.disturbances:
            self.gap()
        for d in spec.disturbances:
            self.line(0, self.disturbance(d), d.span)
        if "settings" in fields:
            self.gap()
            self.block(0, "settings", spec.settings, spec.key_span("settings"))

    def relations(self, indent: int, relations: list[str], node: Node, name: str) -> None:
        texts = [_goc_relation(r, node) for r in relations]
        for i, text in enumerate(texts):
            # a relation starting with '-', '(' or '[' would continue the one before it
            sep = "," if i + 1 < len(texts) and texts[i + 1][0] in "-([" else ""
            self.line(indent, text + sep, node.field_span((name, i)))

    def block(self, indent: int, head: str, node: Node, at: Span | None = None) -> None:
        self.line(indent, head + " {", at if at is not None else node.span)
        for name, value in _fields(node):
            self.field(indent + 1, node, name, value)
        self.line(indent, "}")

    def field(self, indent: int, node: Node, name: str, value: Any) -> None:
        at = node.key_span(name)
        if isinstance(node, ObjectDecl) and name == "keypoints":
            for kp, point in value.items():
                self.line(indent, f"keypoint {_goc_word(kp)} {_goc_literal(point)}",
                          node.key_span((name, kp)))
        elif isinstance(node, ObjectDecl) and name == "position":
            coords = [f"{_number(c[0], False)}..{_number(c[1], False)}"
                      if isinstance(c, list) else _number(c, False) for c in value]
            self.line(indent, f"position [{', '.join(coords)}]", at)
        elif isinstance(node, StageDecl) and name in ("waypoint", "path"):
            for i, rel in enumerate(value):
                self.line(indent, f"{name} {_goc_relation(rel, node)}",
                          node.field_span((name, i)))
        elif isinstance(node, StageDecl) and name in ("agents", "grasp", "release"):
            self.line(indent, f"{name} " + ", ".join(_goc_name_item(v) for v in value), at)
        elif isinstance(value, Node):
            self.block(indent, _goc_key(name, node), value, at)
        elif isinstance(node, ActionSchema) and name == "doc":
            self.line(indent, f"doc {_goc_string(value)}", at)
        else:
            self.line(indent, f"{_goc_key(name, node)} {_goc_literal(value, node)}", at)

    def action(self, action: ActionSchema) -> None:
        head = f"action {_goc_name(action.name, action)}"
        if action.params:
            head += "(" + ", ".join(_goc_param(p) for p in action.params) + ")"
        self.line(0, head + " {", action.span)
        for name, value in _fields(action):
            if name == "stages":
                for stage in value:
                    self.stage(stage)
            elif name not in ("name", "params"):
                self.field(1, action, name, value)
        self.line(0, "}")

    def stage(self, stage: StageDecl) -> None:
        self.line(1, f"stage {_goc_name(stage.name, stage)} {{", stage.span)
        for name, value in _fields(stage):
            if name != "name":
                self.field(2, stage, name, value)
        self.line(1, "}")

    def step(self, step: PlanStep) -> str:
        if step.id in KEYWORDS:
            raise _unwritable(f"a plan step cannot be called '{step.id}' in .goc", step)
        text = f"{_goc_name(step.id, step)}: {_goc_name(step.action, step)}"
        if isinstance(step.args, list):
            text += "(" + ", ".join(_goc_literal(a, step) for a in step.args) + ")"
        elif step.args:
            text += "(" + ", ".join(f"{_goc_name(k, step)}={_goc_literal(v, step)}"
                                    for k, v in step.args.items()) + ")"
        if step.after:
            text += " after " + ", ".join(_goc_name_item(a) for a in step.after)
        if step.agents is not None:
            if not step.agents:
                raise _unwritable("an empty 'agents' list of a plan step cannot be written "
                                  "in .goc", step)
            text += " agents " + ", ".join(_goc_name_item(a) for a in step.agents)
        return text

    def disturbance(self, d: Disturbance) -> str:
        text = f"disturbance {d.kind} {_goc_literal(d.target, d)}"
        for name, value in _fields(d):
            if name not in ("kind", "target"):
                text += f" {name} {_goc_literal(value, d)}"
        return text


def _goc_key(name: str, node: Node) -> str:
    if name in KEYWORDS:  # pragma: no cover - no AST field is a keyword of a generic block
        raise _unwritable(f"field '{name}' cannot be written in .goc", node)
    return name


def _goc_name(name: str, node: Node) -> str:
    if not _NAME.fullmatch(name):
        raise _unwritable(f"'{name}' is not a name (letters, digits, '_') and cannot be "
                          "written in .goc", node)
    return name


def _goc_param(p: Param) -> str:
    if not (_NAME.fullmatch(p.name) or (p.name.startswith("?") and _NAME.fullmatch(p.name[1:]))):
        raise _unwritable(f"parameter '{p.name}' is not a name and cannot be written in .goc", p)
    text = f"{p.name}: {p.type}"
    if p.default is not None:
        text += f" = {_goc_literal(p.default, p)}"
    return text


def _bare_ok(s: str) -> bool:
    return bool(_DOTTED.fullmatch(s)) and not any(part.lstrip("?") in KEYWORDS
                                                  for part in s.split("."))


def _goc_word(s: str) -> str:
    """A declaration name: bare if it is a plain name, else a string."""
    return s if _NAME.fullmatch(s) and s not in KEYWORDS else _goc_string(s)


def _goc_name_item(s: str) -> str:
    if _bare_ok(s):
        return s
    if _QUALIFIED.fullmatch(s) and all(_bare_ok(p.strip()) for p in s.split(":")):
        return s
    return _goc_string(s)


def _goc_string(s: str) -> str:
    return json.dumps(s, ensure_ascii=False)


def _goc_literal(v: Any, node: Node | None = None) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return _number(v, False)
    if isinstance(v, str):
        return v if _bare_ok(v) else _goc_string(v)
    if isinstance(v, list):
        return "[" + ", ".join(_goc_literal(x, node) for x in v) + "]"
    what = "null" if v is None else type(v).__name__
    raise _unwritable(f"a {what} value cannot be written in .goc", node)


#: an ordering chain with '=' (`a.x < b.y = c.z`), which is no relation of the expression
#: language but is what the .goc `order` keyword reads
_ORDER_CHAIN = re.compile(r"\s*[?\w]+(\.\w+)*(\s*[<=]\s*[?\w]+(\.\w+)*)+\s*")


def _goc_order(text: str, node: Node) -> str:
    if _ORDER_CHAIN.fullmatch(text):
        return text.strip()
    return _goc_relation(text, node)


def _goc_relation(text: str, node: Node) -> str:
    text = text.strip()
    try:
        parse_expression(text, node.span or Span("<spec>", 1, 1))
    except SpecError as e:
        raise SpecError([Diagnostic(f"'{text}' is not a relation and cannot be written in "
                                    f".goc: {e.first.message}", node.span)]) from None
    return text


def comments(text: str, syntax: str) -> list[Comment]:
    """The comments of a spec's source ``text`` in order; ``syntax``: "yaml" or "goc"
    (text that does not scan has none)."""
    rows = text.split("\n")
    found: list[tuple[int, int, str]] = []  # (line, column, text), 1-based
    if syntax == "goc":
        from gocmpc.spec.dsl import comment_tokens

        found = comment_tokens(text)
    else:
        # a '#' starts a YAML comment at a line's start or after blanks, outside any scalar
        # (quoted strings and block scalars may hold one)
        scalars = []
        try:
            for tok in yaml.scan(text):
                if isinstance(tok, yaml.ScalarToken):
                    scalars.append((tok.start_mark.index, tok.end_mark.index))
        except yaml.YAMLError:
            return []
        for m in re.finditer(r"(?:^|(?<=[ \t]))#[^\n]*", text, re.MULTILINE):
            if not any(a <= m.start() < b for a, b in scalars):
                line = text.count("\n", 0, m.start()) + 1
                column = m.start() - (text.rfind("\n", 0, m.start()) + 1) + 1
                found.append((line, column, m.group().rstrip("\r")))
    return [Comment(line, body.rstrip(), bool(rows[line - 1][:column - 1].strip()))
            for line, column, body in found]


def comment_lines(text: str, syntax: str) -> list[int]:
    """The lines (1-based) of ``text`` that have a comment."""
    return sorted({c.line for c in comments(text, syntax)})
