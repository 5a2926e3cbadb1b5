"""Drawing a compiled Graph of Constraints: Graphviz DOT, Mermaid, and images.

Every renderer draws the same picture, built once by :func:`graph_view`:

- one box per node, titled ``step.stage``, listing the action, the agents that visit it
  (``<?r>`` for an assignable subtask's slot, a plain name for a fixed agent), the waypoint
  constraints as written in the source (their ``label``) and the grasp/release effects;
- nodes visited by assignable subtasks filled with one colour per subtask (striped when
  several subtasks meet), explained by a legend that lists each subtask's eligible agents;
- synchronised nodes (several agents arrive together) with a double, bold border;
- edges labelled with their path constraints; ``order``/``after`` edges dashed;
- stages reached together (``order: a = b``) joined by a double line without an arrow,
  labelled ``=`` (in DOT also drawn side by side): not an edge of the graph, whose edges
  only ever point forward.

:func:`render_image` uses Graphviz's ``dot`` program when it is on ``PATH`` and otherwise a
pure-Python matplotlib drawing (a layered layout over topological generations), so an
image can always be made. Files are written to a temporary name beside the target and
renamed into place, so a failed render never leaves a half-written file.
"""

from __future__ import annotations

import colorsys
import logging
import shutil
import subprocess
import textwrap
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import networkx as nx

from gocmpc.errors import GocmpcError
from gocmpc.io import atomic_write
from gocmpc.ir.expr import Constraint, to_text
from gocmpc.ir.goc import Goc, bound_text

log = logging.getLogger(__name__)

GraphFormat = Literal["dot", "mmd", "svg", "png"]
ImageFormat = Literal["svg", "png"]
Engine = Literal["auto", "graphviz", "matplotlib"]

#: output formats by file suffix
SUFFIX_FORMATS: dict[str, GraphFormat] = {
    ".dot": "dot", ".gv": "dot", ".mmd": "mmd", ".mermaid": "mmd", ".svg": "svg", ".png": "png",
}

#: light fills that keep black text readable; more subtasks get generated hues
PALETTE: tuple[str, ...] = (
    "#a6cee3", "#b2df8a", "#fb9a99", "#fdbf6f", "#cab2d6",
    "#ffff99", "#8dd3c7", "#bebada", "#fccde5", "#d9d9d9",
)
FIXED_FILL = "#ffffff"

#: constraint and effect lines longer than this wrap (keeps boxes narrow)
WRAP = 48


class RenderError(GocmpcError):
    """A graph could not be rendered (unknown format, or the ``dot`` program failed)."""


# ---------------------------------------------------------------------- the picture
@dataclass(frozen=True)
class NodeView:
    """What one node's box shows. ``fills`` has one colour per subtask visiting the node."""

    id: str
    title: str
    lines: tuple[str, ...]
    fills: tuple[str, ...]
    synchronised: bool


@dataclass(frozen=True)
class EdgeView:
    """One arrow: ``labels`` are its path constraints; ``dashed`` for order/after edges."""

    source: str
    target: str
    kind: str
    labels: tuple[str, ...]

    @property
    def dashed(self) -> bool:
        return self.kind != "stage"


@dataclass(frozen=True)
class LegendEntry:
    """One assignable subtask: its slot (``<?r>``), eligible agents and fill colour."""

    subtask: str
    slot: str
    eligible: tuple[str, ...]
    fill: str


@dataclass(frozen=True)
class GraphView:
    """Everything the renderers draw, in a stable order (nodes topological, edges sorted)."""

    name: str
    nodes: tuple[NodeView, ...]
    edges: tuple[EdgeView, ...]
    legend: tuple[LegendEntry, ...]
    #: pairs of stages reached together (``order: a = b``; a chain a = b = c gives a-b, b-c)
    together: tuple[tuple[str, str], ...] = ()


def subtask_colour(index: int) -> str:
    """The fill of the ``index``-th subtask: the palette, then evenly spread light hues."""
    if index < len(PALETTE):
        return PALETTE[index]
    hue = (index * 0.618033988749895) % 1.0  # golden-ratio steps keep neighbours apart
    r, g, b = colorsys.hls_to_rgb(hue, 0.82, 0.6)
    return f"#{round(r * 255):02x}{round(g * 255):02x}{round(b * 255):02x}"


def constraint_text(c: Constraint) -> str:
    """A constraint as the user wrote it (its label), else as the IR reads."""
    if c.label:
        return c.label
    if c.residual is not None:
        return f"{c.kind} {to_text(c.residual)}"
    return f"{c.kind} {c.agent} {', '.join(c.keypoints)}".strip()


def _wrap(text: str) -> list[str]:
    return textwrap.wrap(text, WRAP, subsequent_indent="    ", break_on_hyphens=False) or [""]


def graph_view(goc: Goc) -> GraphView:
    """The renderer-neutral picture of ``goc`` (see the module docstring)."""
    colour = {s.id: subtask_colour(i) for i, s in enumerate(goc.subtasks)}
    legend = tuple(LegendEntry(s.id, f"<{s.id}>", tuple(s.eligible), colour[s.id])
                   for s in goc.subtasks)
    nodes = []
    for n in goc.nodes:
        info = goc.node(n)
        lines = [f"action: {info.action}",
                 "agents: " + ", ".join(str(a) for a in info.agents)]
        for c in info.waypoint:
            lines.extend(_wrap(bound_text(constraint_text(c), info.bound)))
        for c in goc.start_path.get(n, ()):
            lines.extend(_wrap("from start: " + bound_text(constraint_text(c), info.bound)))
        for e in info.effects:
            lines.extend(_wrap(f"{e.kind} {e.target} by {e.agent}"))
        slots = [a.name for a in info.agents if a.slot]
        fills = tuple(colour[s] for s in dict.fromkeys(slots) if s in colour)
        nodes.append(NodeView(n, f"{info.step}.{info.stage}", tuple(lines), fills,
                              info.synchronised))
    edges = []
    for a, b in sorted(goc.graph.edges):
        e = goc.edge(a, b)
        # a path relation belongs to the stage the edge enters: its arguments are that step's
        bound = goc.node(b).bound
        edges.append(EdgeView(a, b, e.kind, tuple(
            line for c in e.path for line in _wrap(bound_text(constraint_text(c), bound)))))
    together = tuple((g[i], g[i + 1]) for g in goc.synchronise for i in range(len(g) - 1))
    return GraphView(goc.name, tuple(nodes), tuple(edges), legend, together)


# ---------------------------------------------------------------------- DOT
def _dot_str(text: str) -> str:
    """A DOT double-quoted string; backslashes doubled so Graphviz's ``\\N`` etc. stay text."""
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def _dot_label(title: str, lines: Iterable[str]) -> str:
    """Centred title, then left-justified lines (``\\l`` ends a left-justified line)."""
    body = "".join(
        line.replace("\\", "\\\\").replace('"', '\\"') + "\\l" for line in lines)
    head = title.replace("\\", "\\\\").replace('"', '\\"')
    return f'"{head}\\n{body}"'


def _dot_attrs(attrs: dict[str, str]) -> str:
    return "[" + ", ".join(f"{k}={v}" for k, v in attrs.items()) + "]"


def _dot_fill(fills: tuple[str, ...]) -> dict[str, str]:
    if not fills:
        return {"style": '"rounded,filled"', "fillcolor": _dot_str(FIXED_FILL)}
    if len(fills) == 1:
        return {"style": '"rounded,filled"', "fillcolor": _dot_str(fills[0])}
    # striped needs a plain box; one stripe per subtask meeting at the node
    return {"style": '"filled,striped"', "fillcolor": _dot_str(":".join(fills))}


def to_dot(goc: Goc) -> str:
    """Graphviz DOT text for ``goc``; identical graphs give identical text."""
    view = graph_view(goc)
    out = [
        f"digraph {_dot_str(view.name)} {{",
        f'  graph [rankdir=TB, labelloc=t, fontname="Helvetica", '
        f'label={_dot_str("task: " + view.name)}];',
        '  node [shape=box, fontname="Helvetica", fontsize=10];',
        '  edge [fontname="Helvetica", fontsize=9];',
        "",
    ]
    for node in sorted(view.nodes, key=lambda v: v.id):
        attrs = {"label": _dot_label(node.title, node.lines), **_dot_fill(node.fills)}
        if node.synchronised:
            attrs.update(peripheries="2", penwidth="2")
        out.append(f"  {_dot_str(node.id)} {_dot_attrs(attrs)};")
    out.append("")
    for edge in view.edges:
        attrs = {}
        if edge.labels:
            attrs["label"] = _dot_str("\n".join(edge.labels))
        if edge.dashed:
            attrs["style"] = "dashed"
            attrs["tooltip"] = _dot_str(edge.kind)
        tail = f" {_dot_attrs(attrs)}" if attrs else ""
        out.append(f"  {_dot_str(edge.source)} -> {_dot_str(edge.target)}{tail};")
    for a, b in view.together:
        out.append(f"  {_dot_str(a)} -> {_dot_str(b)} {_dot_attrs(_TOGETHER)};")
        out.append(f"  {{rank=same; {_dot_str(a)}; {_dot_str(b)};}}")
    out += ["", "  subgraph cluster_legend {",
            '    label="legend"; style="rounded,dashed"; fontname="Helvetica"; fontsize=10;',
            '    node [shape=box, style="rounded,filled", fontsize=9];']
    keys = []
    for entry in view.legend:
        text = f"{entry.slot}: subtask, any of " + ", ".join(entry.eligible)
        keys.append(_dot_str("legend:" + entry.subtask))
        out.append(f"    {keys[-1]} [label={_dot_str(text)}, fillcolor={_dot_str(entry.fill)}];")
    if any(not n.fills for n in view.nodes):
        keys.append('"legend:fixed"')
        out.append(f'    "legend:fixed" [label="fixed agents", fillcolor={_dot_str(FIXED_FILL)}];')
    keys += ['"legend:sync"', '"legend:from"', '"legend:to"']
    if view.together:
        keys += ['"legend:eq_a"', '"legend:eq_b"']
    out += [
        f'    "legend:sync" [label="synchronised: agents arrive together", '
        f"fillcolor={_dot_str(FIXED_FILL)}, peripheries=2, penwidth=2];",
        '    "legend:from" [shape=point, width=0.05]; "legend:to" [shape=point, width=0.05];',
        '    "legend:from" -> "legend:to" [style=dashed, label="order / after", minlen=2];',
    ]
    if view.together:
        out += [
            '    "legend:eq_a" [shape=point, width=0.05]; "legend:eq_b" [shape=point, '
            'width=0.05];',
            f'    "legend:eq_a" -> "legend:eq_b" '
            f'{_dot_attrs({**_TOGETHER, "label": _dot_str(TOGETHER_LEGEND), "minlen": "2"})};',
        ]
    out += [
        # one row, in this order: same rank plus invisible edges between neighbours
        f"    {{rank=same; {'; '.join(keys)};}}",
        f"    {' -> '.join(keys[:-1])} [style=invis];",
        "  }",
        "}",
        "",
    ]
    return "\n".join(out)


#: DOT attributes of a pair of stages reached together: a double line, no arrow, outside the
#: ranking (it is no precedence)
_TOGETHER = {"dir": "none", "color": '"#444444:invis:#444444"', "constraint": "false",
             "label": '"="', "tooltip": '"reached together (order: a = b)"'}
TOGETHER_LEGEND = "= : reached together (order a = b)"


# ---------------------------------------------------------------------- Mermaid
def _mmd_text(text: str) -> str:
    """Text safe inside a Mermaid quoted label (entity codes for markup characters)."""
    text = text.replace("#", "#35;")
    for ch, code in (('"', "#quot;"), ("<", "#lt;"), (">", "#gt;"), ("|", "#124;"),
                     ("&", "#amp;")):
        text = text.replace(ch, code)
    return text


def _mmd_ids(ids: Iterable[str]) -> dict[str, str]:
    """Mermaid-safe node ids (word characters only; prefixed so ``end`` is never one)."""
    out: dict[str, str] = {}
    used: set[str] = set()
    for node_id in ids:
        base = "n_" + "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in node_id)
        candidate, k = base, 1
        while candidate in used:
            candidate, k = f"{base}_{k}", k + 1
        used.add(candidate)
        out[node_id] = candidate
    return out


def to_mermaid(goc: Goc) -> str:
    """A Mermaid ``flowchart TD`` with the same content as :func:`to_dot`.

    Mermaid cannot stripe a box, so a node shared by several subtasks takes the first one's
    colour (its ``agents:`` line still lists every slot); synchronised nodes use the
    double-sided subroutine shape and a bold border.
    """
    view = graph_view(goc)
    ids = _mmd_ids(n.id for n in view.nodes)
    out = ["flowchart TD", f"  %% task: {view.name.replace(chr(10), ' ')}"]
    for node in view.nodes:
        label = "<b>" + _mmd_text(node.title) + "</b><br/>" + "<br/>".join(
            _mmd_text(line) for line in node.lines)
        left, right = ('[["', '"]]') if node.synchronised else ('["', '"]')
        out.append(f"  {ids[node.id]}{left}{label}{right}")
    for edge in view.edges:
        arrow = "-.->" if edge.dashed else "-->"
        if edge.labels:
            text = "<br/>".join(_mmd_text(t) for t in edge.labels)
            out.append(f'  {ids[edge.source]} {arrow}|"{text}"| {ids[edge.target]}')
        else:
            out.append(f"  {ids[edge.source]} {arrow} {ids[edge.target]}")
    for a, b in view.together:
        out.append(f'  {ids[a]} ===|"="| {ids[b]}')
    out.append('  subgraph legend["legend"]')
    for i, entry in enumerate(view.legend):
        text = _mmd_text(f"{entry.slot}: subtask, any of " + ", ".join(entry.eligible))
        out.append(f'    legend_{i}["{text}"]')
    out.append('    legend_sync[["synchronised: agents arrive together"]]')
    if view.together:
        out.append(f'    legend_eq["{_mmd_text(TOGETHER_LEGEND)}"]')
    has_fixed = any(not n.fills for n in view.nodes)
    if has_fixed:
        out.append('    legend_fixed["fixed agents"]')
    out.append("  end")
    for i, entry in enumerate(view.legend):
        out.append(f"  classDef subtask{i} fill:{entry.fill},stroke:#333,color:#000")
    out.append(f"  classDef fixed fill:{FIXED_FILL},stroke:#333,color:#000")
    out.append("  classDef sync stroke-width:3px")
    index = {entry.fill: i for i, entry in reversed(list(enumerate(view.legend)))}
    groups: dict[str, list[str]] = {}
    for node in view.nodes:
        cls = f"subtask{index[node.fills[0]]}" if node.fills else "fixed"
        groups.setdefault(cls, []).append(ids[node.id])
    for i in range(len(view.legend)):
        groups.setdefault(f"subtask{i}", []).append(f"legend_{i}")
    groups.setdefault("fixed", []).extend(["legend_fixed", "legend_sync"] if has_fixed
                                          else ["legend_sync"])
    for cls in sorted(groups):
        out.append(f"  class {','.join(groups[cls])} {cls}")
    sync = [ids[n.id] for n in view.nodes if n.synchronised] + ["legend_sync"]
    out.append(f"  class {','.join(sync)} sync")
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------------- files
def format_for_path(path: str | Path) -> GraphFormat:
    """The output format a file name implies; :class:`RenderError` for an unknown suffix."""
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIX_FORMATS:
        known = ", ".join(sorted(SUFFIX_FORMATS))
        raise RenderError(f"cannot tell the graph format of '{path}' from its extension "
                          f"(known: {known})")
    return SUFFIX_FORMATS[suffix]


def dot_available() -> bool:
    """Whether Graphviz's ``dot`` program is on ``PATH``."""
    return shutil.which("dot") is not None


def render_image(goc: Goc, path: str | Path, fmt: ImageFormat | None = None,
                 engine: Engine = "auto") -> Literal["graphviz", "matplotlib"]:
    """Draw ``goc`` into an SVG or PNG file; returns the engine that drew it.

    ``fmt`` defaults to the file's suffix. ``engine="auto"`` uses ``dot`` when it is on
    ``PATH``, else matplotlib; ``"graphviz"`` without ``dot`` is a :class:`RenderError`.
    """
    path = Path(path)
    fmt = fmt or format_for_path(path)  # type: ignore[assignment]
    if fmt not in ("svg", "png"):
        raise RenderError(f"image format must be 'svg' or 'png', not '{fmt}'")
    if engine == "auto":
        engine = "graphviz" if dot_available() else "matplotlib"
        log.debug("rendering %s with %s", path, engine)
    if engine == "graphviz":
        atomic_write(path, _run_dot(to_dot(goc), fmt))
        return "graphviz"
    if engine == "matplotlib":
        atomic_write(path, _draw_matplotlib(graph_view(goc), layers(goc.graph), fmt))
        return "matplotlib"
    raise RenderError(f"unknown render engine '{engine}' (auto, graphviz or matplotlib)")


def _run_dot(dot_text: str, fmt: ImageFormat) -> bytes:
    exe = shutil.which("dot")
    if exe is None:
        raise RenderError("Graphviz's 'dot' program is not on PATH",)
    try:
        done = subprocess.run([exe, f"-T{fmt}"], input=dot_text.encode(), capture_output=True,
                              timeout=120, check=False)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise RenderError(f"running dot failed: {e}") from e
    if done.returncode != 0 or not done.stdout:
        msg = done.stderr.decode(errors="replace").strip() or f"exit status {done.returncode}"
        raise RenderError(f"dot failed: {msg}")
    return done.stdout


def write_graph(goc: Goc, path: str | Path, fmt: GraphFormat | None = None,
                engine: Engine = "auto") -> str:
    """Write ``goc`` as DOT, Mermaid, SVG or PNG (``fmt`` defaults to the suffix).

    Returns what produced the file: ``"dot"``/``"mermaid"`` text, or the image engine.
    """
    path = Path(path)
    fmt = fmt or format_for_path(path)
    if fmt == "dot":
        atomic_write(path, to_dot(goc).encode())
        return "dot"
    if fmt == "mmd":
        atomic_write(path, to_mermaid(goc).encode())
        return "mermaid"
    if fmt in ("svg", "png"):
        return render_image(goc, path, fmt, engine)
    raise RenderError(f"unknown graph format '{fmt}' (dot, mmd, svg or png)")


def layers(graph: nx.DiGraph) -> dict[str, int]:
    """A layer per node for a top-down drawing.

    Topological generations first; then each chain hanging from a source (a source, and
    every node whose only predecessor is a chain node with no other successor) moves down to
    just above the node it feeds. That keeps an independent lead-in (a block approached and
    grasped while another is carried) beside the step it joins instead of stretching a long
    edge across the page, without pulling any node below a sibling branch.
    """
    order = list(nx.lexicographical_topological_sort(graph))
    layer = {n: i for i, gen in enumerate(nx.topological_generations(graph)) for n in gen}
    chain: set[str] = set()
    for n in order:
        preds = list(graph.predecessors(n))
        if not preds or (len(preds) == 1 and preds[0] in chain
                         and graph.out_degree(preds[0]) == 1):
            chain.add(n)
    for n in reversed(order):
        succ = list(graph.successors(n))
        if n in chain and succ:
            layer[n] = min(layer[s] for s in succ) - 1
    return layer


# ---------------------------------------------------------------------- matplotlib fallback
# Geometry in inches (the axes span the figure with one data unit per inch), so text sizes
# in points and box sizes agree without measuring rendered text.
_FONT = 8.0  # pt, node text
_LABEL_FONT = 7.0  # pt, edge labels and legend
_CHAR_W = 0.61 * _FONT / 72  # DejaVu Sans Mono advance is 0.602 em
_LINE_H = 1.32 * _FONT / 72
_LABEL_CHAR_W = 0.61 * _LABEL_FONT / 72
_LABEL_LINE_H = 1.32 * _LABEL_FONT / 72
_PAD = 0.08
_HGAP = 0.35
_VGAP = 0.32
_MARGIN = 0.3
_MAX_PIXELS = 30000  # per side; matplotlib refuses images past 2**16 pixels


@dataclass
class _Box:
    node: NodeView
    layer: int
    width: float
    height: float
    x: float = 0.0  # centre
    top: float = 0.0


def _place_rows(rows: list[list[_Box]], graph: nx.DiGraph) -> None:
    """Order and space each row: barycentres of neighbours, overlap removed, row re-centred."""
    by_id = {b.node.id: b for row in rows for b in row}

    def settle(row: list[_Box], desired: dict[str, float]) -> None:
        row.sort(key=lambda b: desired[b.node.id])
        xs: list[float] = []
        for i, b in enumerate(row):
            want = desired[b.node.id]
            if i:
                prev = row[i - 1]
                want = max(want, xs[-1] + (prev.width + b.width) / 2 + _HGAP)
            xs.append(want)
        shift = sum(desired[b.node.id] - x for b, x in zip(row, xs, strict=True)) / len(row)
        for b, x in zip(row, xs, strict=True):
            b.x = x + shift

    def mean_of(ids: Iterable[str], fallback: float) -> float:
        xs = [by_id[i].x for i in ids]
        return sum(xs) / len(xs) if xs else fallback

    cursor = 0.0
    for row in rows:  # first guess: left to right in topological order
        for b in row:
            b.x = cursor + b.width / 2
            cursor += b.width + _HGAP
        cursor = 0.0
    for row in rows:
        settle(row, {b.node.id: mean_of(graph.predecessors(b.node.id), b.x) for b in row})
    for row in reversed(rows[:-1]):
        settle(row, {b.node.id: mean_of(graph.successors(b.node.id), b.x) for b in row})
    for row in rows[1:]:
        settle(row, {b.node.id: mean_of(graph.predecessors(b.node.id), b.x) for b in row})


def _edge_point(a: tuple[float, float], b: tuple[float, float], y: float) -> tuple[float, float]:
    (x0, y0), (x1, y1) = a, b
    t = 0.5 if y0 == y1 else (y - y0) / (y1 - y0)
    return x0 + t * (x1 - x0), y


def _draw_matplotlib(view: GraphView, layer: dict[str, int], fmt: ImageFormat) -> bytes:
    """The fallback drawing, as image bytes (no pyplot: no global figure state)."""
    import io

    import matplotlib
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch, Rectangle

    boxes = {}
    for n in view.nodes:
        chars = max(len(t) for t in (n.title, *n.lines))
        boxes[n.id] = _Box(n, layer[n.id], chars * _CHAR_W + 2 * _PAD,
                           (1 + len(n.lines)) * _LINE_H + 2 * _PAD)
    rows: list[list[_Box]] = [[] for _ in range(max(layer.values(), default=-1) + 1)]
    for n in view.nodes:
        rows[layer[n.id]].append(boxes[n.id])
    graph = nx.DiGraph()
    graph.add_nodes_from(boxes)
    graph.add_edges_from((e.source, e.target) for e in view.edges)
    _place_rows(rows, graph)

    # legend block: title, one line per subtask, then the border and line conventions
    legend_lines = [f"{e.slot}: subtask, any of {', '.join(e.eligible)}" for e in view.legend]
    if any(not n.fills for n in view.nodes):
        legend_lines.append("fixed agents")
    legend_lines += ["synchronised: agents arrive together", "order / after"]
    if view.together:
        legend_lines.append(TOGETHER_LEGEND)
    legend_step = 2.1 * _LABEL_LINE_H
    legend_h = 1.6 * _LINE_H + len(legend_lines) * legend_step
    legend_w = 0.5 + max(len(t) for t in legend_lines) * _LABEL_CHAR_W

    # vertical gaps grow with the tallest edge label that sits in them
    label_lines = [0] * len(rows)
    for e in view.edges:
        t = boxes[e.target].layer
        label_lines[t] = max(label_lines[t], len(e.labels))
    gaps = [_VGAP + k * _LABEL_LINE_H + (0.1 if k else 0.0) for k in label_lines]

    left = min((b.x - b.width / 2 for b in boxes.values()), default=0.0)
    right = max((b.x + b.width / 2 for b in boxes.values()), default=0.0)
    width = max(right - left, legend_w) + 2 * _MARGIN
    height = 2 * _MARGIN + legend_h + sum(gaps) + sum(
        max(b.height for b in row) for row in rows if row)
    offset = _MARGIN - left + (width - 2 * _MARGIN - (right - left)) / 2
    y = height - _MARGIN - legend_h
    for i, row in enumerate(rows):
        y -= gaps[i]
        for b in row:
            b.x += offset
            b.top = y
        y -= max((b.height for b in row), default=0.0)

    fig = Figure(figsize=(width, height))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, width)
    ax.set_ylim(0, height)
    ax.set_axis_off()
    mono = {"family": "monospace", "fontsize": _FONT}

    # legend
    ly = height - _MARGIN
    ax.text(_MARGIN, ly, f"task: {view.name}", va="top", ha="left", fontweight="bold", **mono)
    ly -= 1.6 * _LINE_H
    swatches: list[tuple[str, dict]] = [(e.fill, {}) for e in view.legend]
    if any(not n.fills for n in view.nodes):
        swatches.append((FIXED_FILL, {}))
    swatches.append((FIXED_FILL, {"sync": True}))
    swatches.append(("", {"line": True}))
    if view.together:
        swatches.append(("", {"together": True}))
    for text, (fill, how) in zip(legend_lines, swatches, strict=True):
        cy = ly - legend_step / 2
        if how.get("line"):
            ax.add_line(Line2D([_MARGIN, _MARGIN + 0.32], [cy, cy], color="#444444",
                               linestyle="--", linewidth=1.0))
        elif how.get("together"):
            _double_line(ax, (_MARGIN, cy), (_MARGIN + 0.32, cy))
        else:
            sw = Rectangle((_MARGIN, cy - 0.055), 0.32, 0.11, facecolor=fill,
                           edgecolor="#333333", linewidth=1.8 if how.get("sync") else 0.8)
            ax.add_patch(sw)
            if how.get("sync"):
                ax.add_patch(Rectangle((_MARGIN - 0.03, cy - 0.085), 0.38, 0.17,
                                       facecolor="none", edgecolor="#333333", linewidth=0.8))
        ax.text(_MARGIN + 0.45, cy, text, va="center", ha="left", family="monospace",
                fontsize=_LABEL_FONT)
        ly -= legend_step

    # nodes
    for b in boxes.values():
        x0, y0 = b.x - b.width / 2, b.top - b.height
        sync = b.node.synchronised
        frame = FancyBboxPatch((x0, y0), b.width, b.height,
                               boxstyle="round,pad=0,rounding_size=0.05",
                               facecolor=b.node.fills[0] if len(b.node.fills) == 1 else FIXED_FILL,
                               edgecolor="#333333", linewidth=1.8 if sync else 0.9, zorder=2)
        ax.add_patch(frame)
        if len(b.node.fills) > 1:
            k = len(b.node.fills)
            for i, fill in enumerate(b.node.fills):
                stripe = Rectangle((x0 + i * b.width / k, y0), b.width / k, b.height,
                                   facecolor=fill, edgecolor="none", zorder=2)
                ax.add_patch(stripe)
                stripe.set_clip_path(frame)
            ax.add_patch(FancyBboxPatch((x0, y0), b.width, b.height,
                                        boxstyle="round,pad=0,rounding_size=0.05",
                                        facecolor="none", edgecolor="#333333",
                                        linewidth=1.8 if sync else 0.9, zorder=2))
        if sync:
            ax.add_patch(FancyBboxPatch((x0, y0), b.width, b.height,
                                        boxstyle="round,pad=0.05,rounding_size=0.08",
                                        facecolor="none", edgecolor="#333333",
                                        linewidth=0.9, zorder=2))
        ax.text(x0 + _PAD, b.top - _PAD, b.node.title, va="top", ha="left",
                fontweight="bold", zorder=3, **mono)
        if b.node.lines:
            ax.text(x0 + _PAD, b.top - _PAD - _LINE_H, "\n".join(b.node.lines), va="top",
                    ha="left", linespacing=1.2, zorder=3, **mono)

    # edges, under the boxes so a long edge hides behind a box rather than over its text
    for e in view.edges:
        s, t = boxes[e.source], boxes[e.target]
        start = (s.x, s.top - s.height - (0.05 if s.node.synchronised else 0.0))
        end = (t.x, t.top + (0.05 if t.node.synchronised else 0.0))
        ax.add_patch(FancyArrowPatch(start, end, arrowstyle="-|>", mutation_scale=9,
                                     linewidth=1.0, color="#444444", shrinkA=0, shrinkB=0,
                                     linestyle="--" if e.dashed else "-", zorder=1))
        if e.labels:
            lx, ly = _edge_point(start, end, t.top + gaps[t.layer] / 2)
            ax.text(lx, ly, "\n".join(e.labels), ha="center", va="center",
                    family="monospace", fontsize=_LABEL_FONT, color="#222222", zorder=4,
                    bbox={"boxstyle": "round,pad=0.15", "facecolor": "white",
                          "edgecolor": "none", "alpha": 0.85})

    # stages reached together: a double line between the boxes' facing sides, labelled "="
    for a, b in view.together:
        s, t = sorted((boxes[a], boxes[b]), key=lambda box: box.x)
        start = (s.x + s.width / 2, s.top - s.height / 2)
        end = (t.x - t.width / 2, t.top - t.height / 2)
        _double_line(ax, start, end)
        ax.text((start[0] + end[0]) / 2, (start[1] + end[1]) / 2, "=", ha="center",
                va="bottom", family="monospace", fontsize=_FONT, fontweight="bold",
                color="#222222", zorder=4)

    buf = io.BytesIO()
    dpi = min(150.0, _MAX_PIXELS / max(width, height))
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "gocmpc"}):
        fig.savefig(buf, format=fmt, dpi=dpi, metadata=_metadata(fmt))
    return buf.getvalue()


def _double_line(ax, start: tuple[float, float], end: tuple[float, float]) -> None:
    """Two parallel lines (a wide dark one with a thin white one inside), under the boxes."""
    from matplotlib.lines import Line2D

    xs, ys = [start[0], end[0]], [start[1], end[1]]
    ax.add_line(Line2D(xs, ys, color="#444444", linewidth=3.2, zorder=1,
                       solid_capstyle="butt"))
    ax.add_line(Line2D(xs, ys, color="white", linewidth=1.2, zorder=1, solid_capstyle="butt"))


def _metadata(fmt: ImageFormat) -> dict[str, str | None]:
    # no creation dates in the files, so the same graph gives the same bytes
    return {"Date": None} if fmt == "svg" else {"Software": "gocmpc"}
