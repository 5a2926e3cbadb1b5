"""Rendering a compiled GoC: DOT and Mermaid text, and images through dot or matplotlib."""

from __future__ import annotations

import os
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from gocmpc.errors import GocmpcError
from gocmpc.ir.compile import compile_spec
from gocmpc.ir.goc import Goc
from gocmpc.spec.loader import load_spec, parse_spec_text
from gocmpc.viz import graph

SPECS = Path(__file__).resolve().parents[2] / "specs"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _compile(name: str) -> Goc:
    return compile_spec(load_spec(SPECS / f"{name}.yaml"))


@pytest.fixture(scope="module")
def stacking() -> Goc:
    return _compile("block_stacking")


@pytest.fixture(scope="module")
def cloth() -> Goc:
    return _compile("cloth_folding")


@pytest.fixture(scope="module")
def fixed_red() -> Goc:
    """Block stacking with the red block given to ``left`` (a fixed agent, no subtask)."""
    text = (SPECS / "block_stacking.yaml").read_text().replace("'?r', red", "left, red")
    return compile_spec(parse_spec_text(text, "fixed.yaml", "yaml"))


def _dot_nodes(dot: str) -> dict[str, str]:
    """node id -> attribute text, for the graph's own (non-legend) node statements."""
    out = {}
    for m in re.finditer(r'^  "([^"]+)" \[(.*)\];$', dot, re.M):
        out[m.group(1)] = m.group(2)
    return out


def test_dot_has_every_node_and_edge(stacking: Goc) -> None:
    dot = graph.to_dot(stacking)
    nodes = _dot_nodes(dot)
    assert set(nodes) == set(stacking.graph.nodes)
    for a, b in stacking.graph.edges:
        assert f'"{a}" -> "{b}"' in dot
    assert 'label="blue_to_spot.grasp\\naction: pick_place\\lagents: <?b>\\l' in dot
    assert "grasp blue by <?b>" in nodes["blue_to_spot.grasp"]
    assert "release red by <?r>" in nodes["red_on_blue.put"]
    # the waypoint's source text, with the step's bound arguments for the action's parameters
    assert "at(?b.ee, blue.center)" in nodes["blue_to_spot.grasp"]
    assert "o.center" not in dot


def test_dot_edges_carry_path_labels_and_dash_order_edges(stacking: Goc) -> None:
    dot = graph.to_dot(stacking)
    assert '"red_on_blue.grasp" -> "red_on_blue.carry" [label="holding(?r, red)"];' in dot
    kinds = {(a, b): stacking.edge(a, b).kind for a, b in stacking.graph.edges}
    assert "order" in kinds.values() and "stage" in kinds.values()
    for (a, b), kind in kinds.items():
        line = re.search(rf'^  "{re.escape(a)}" -> "{re.escape(b)}"(.*);$', dot, re.M)
        assert line, (a, b)
        assert ("style=dashed" in line.group(1)) == (kind != "stage")


def test_dot_colours_one_per_subtask_with_legend(stacking: Goc) -> None:
    dot = graph.to_dot(stacking)
    nodes = _dot_nodes(dot)
    fill = {n: re.search(r'fillcolor="(#[0-9a-f]{6})"', a).group(1) for n, a in nodes.items()}
    by_step: dict[str, set[str]] = {}
    for n, colour in fill.items():
        by_step.setdefault(n.split(".")[0], set()).add(colour)
    assert all(len(c) == 1 for c in by_step.values())  # one colour per subtask
    assert len({next(iter(c)) for c in by_step.values()}) == 3  # three different ones
    assert "cluster_legend" in dot
    for sub, step in (("?b", "blue_to_spot"), ("?r", "red_on_blue"), ("?g", "green_on_red")):
        legend = re.search(rf'"legend:\{sub}" \[label="<\{sub}>: subtask, any of left, right", '
                           rf'fillcolor="(#[0-9a-f]{{6}})"\]', dot)
        assert legend, sub
        assert legend.group(1) == next(iter(by_step[step]))
    assert "legend:fixed" not in dot  # every node belongs to a subtask here


def test_dot_marks_synchronised_nodes(cloth: Goc, stacking: Goc) -> None:
    nodes = _dot_nodes(graph.to_dot(cloth))
    assert set(nodes) == {"fold.grasp", "fold.lift", "fold.lay"}
    for attrs in nodes.values():
        assert "peripheries=2" in attrs and "penwidth=2" in attrs
        assert "striped" in attrs  # two subtasks (?a, ?b) meet in every cloth node
        assert 'fillcolor="#a6cee3:#b2df8a"' in attrs
    assert not any("peripheries" in a for a in _dot_nodes(graph.to_dot(stacking)).values())


def test_fixed_agents_are_plain_names_and_white(fixed_red: Goc) -> None:
    dot = graph.to_dot(fixed_red)
    nodes = _dot_nodes(dot)
    assert "agents: left\\l" in nodes["red_on_blue.carry"]
    assert f'fillcolor="{graph.FIXED_FILL}"' in nodes["red_on_blue.carry"]
    assert "legend:fixed" in dot
    assert "legend:?r" not in dot


def test_dot_is_stable(stacking: Goc) -> None:
    again = _compile("block_stacking")
    assert graph.to_dot(stacking) == graph.to_dot(again)
    assert graph.to_mermaid(stacking) == graph.to_mermaid(again)


def test_dot_escapes_quotes_and_backslashes() -> None:
    assert graph._dot_str('a "b" \\N') == '"a \\"b\\" \\\\N"'
    label = graph._dot_label('t"', ['x\\y'])
    assert label == '"t\\"\\nx\\\\y\\l"'


def test_mermaid_flowchart(stacking: Goc, cloth: Goc) -> None:
    mmd = graph.to_mermaid(stacking)
    assert mmd.startswith("flowchart TD\n")
    assert "n_red_on_blue_grasp -->|\"holding(?r, red)\"| n_red_on_blue_carry" in mmd
    for a, b in stacking.graph.edges:
        arrow = "-->" if stacking.edge(a, b).kind == "stage" else "-.->"  # order dashed
        source, target = (f"n_{x.replace('.', '_')}" for x in (a, b))
        assert re.search(rf"^  {source} {re.escape(arrow)}(\|[^|]*\|)? {target}$", mmd, re.M)
    assert "#lt;?b#gt;" in mmd and "<?b>" not in mmd  # slots escaped, not read as HTML
    assert "classDef subtask2 fill:#fb9a99" in mmd
    node_lines = [ln for ln in mmd.splitlines() if re.match(r"  n_\w+\[", ln)]
    assert len(node_lines) == stacking.graph.number_of_nodes()
    sync = graph.to_mermaid(cloth)
    assert 'n_fold_lift[["<b>fold.lift</b>' in sync  # double-sided shape
    assert "class n_fold_grasp,n_fold_lift,n_fold_lay,legend_sync sync" in sync


def test_mermaid_ids_are_safe_and_unique() -> None:
    ids = graph._mmd_ids(["end", "a.b", "a_b", "a-b"])
    assert ids["end"] == "n_end"
    assert len(set(ids.values())) == 4
    assert all(re.fullmatch(r"\w+", v) for v in ids.values())


def test_layers_keep_lead_in_chains_beside_their_join(stacking: Goc) -> None:
    layer = graph.layers(stacking.graph)
    for a, b in stacking.graph.edges:
        assert layer[a] < layer[b]
    # red is approached and grasped just before it is carried, not at the top of the page
    assert layer["red_on_blue.grasp"] == layer["red_on_blue.carry"] - 1
    assert layer["red_on_blue.approach"] == layer["red_on_blue.carry"] - 2


@pytest.mark.parametrize("name", ["block_stacking", "pick_and_pour", "cloth_folding"])
def test_fallback_png_is_a_png(name: str, tmp_path: Path) -> None:
    out = tmp_path / f"{name}.png"
    used = graph.render_image(_compile(name), out, engine="matplotlib")
    assert used == "matplotlib"
    data = out.read_bytes()
    assert data.startswith(PNG_MAGIC)
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert width > 300 and height > 300
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # no temp file left behind


def test_fallback_svg_parses_and_shows_the_text(stacking: Goc, tmp_path: Path) -> None:
    out = tmp_path / "g.svg"
    graph.render_image(stacking, out, engine="matplotlib")
    root = ET.parse(out).getroot()
    assert root.tag.endswith("svg")
    text = " ".join(t.text or "" for t in root.iter() if t.tag.endswith("text"))
    for n in stacking.graph.nodes:
        assert n in text
    assert "holding(?r, red)" in text
    assert "&lt;?r&gt;: subtask, any of left, right" in out.read_text()


def test_auto_engine_without_dot_uses_matplotlib(stacking: Goc, tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    assert not graph.dot_available()
    assert graph.render_image(stacking, tmp_path / "g.png") == "matplotlib"
    with pytest.raises(graph.RenderError, match="not on PATH"):
        graph.render_image(stacking, tmp_path / "h.png", engine="graphviz")
    assert not (tmp_path / "h.png").exists()


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz 'dot' is not installed")
def test_graphviz_renders_png_and_svg(cloth: Goc, tmp_path: Path) -> None:
    assert graph.render_image(cloth, tmp_path / "g.png", engine="graphviz") == "graphviz"
    assert (tmp_path / "g.png").read_bytes().startswith(PNG_MAGIC)
    graph.render_image(cloth, tmp_path / "g.svg", engine="graphviz")
    root = ET.parse(tmp_path / "g.svg").getroot()
    assert "fold.lift" in " ".join(t.text or "" for t in root.iter())


def test_failed_render_leaves_no_file(stacking: Goc, tmp_path: Path,
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "g.png"
    out.write_bytes(b"old")

    def boom(*args: object) -> bytes:
        raise graph.RenderError("drawing failed")

    monkeypatch.setattr(graph, "_draw_matplotlib", boom)
    with pytest.raises(graph.RenderError):
        graph.render_image(stacking, out, engine="matplotlib")
    assert out.read_bytes() == b"old"  # the previous file is untouched
    assert [p.name for p in tmp_path.iterdir()] == ["g.png"]


def test_write_graph_picks_format_from_suffix(stacking: Goc, tmp_path: Path) -> None:
    assert graph.write_graph(stacking, tmp_path / "g.dot") == "dot"
    assert (tmp_path / "g.dot").read_text() == graph.to_dot(stacking)
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "g.dot").stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600
    assert graph.write_graph(stacking, tmp_path / "g.mmd") == "mermaid"
    assert (tmp_path / "g.mmd").read_text().startswith("flowchart")
    assert graph.write_graph(stacking, tmp_path / "g.txt", fmt="dot") == "dot"
    with pytest.raises(graph.RenderError, match="cannot tell the graph format") as e:
        graph.write_graph(stacking, tmp_path / "g.jpeg")
    assert isinstance(e.value, GocmpcError)
    assert not (tmp_path / "g.jpeg").exists()


def test_many_subtasks_get_distinct_colours() -> None:
    colours = [graph.subtask_colour(i) for i in range(30)]
    assert len(set(colours)) == 30
    assert all(re.fullmatch(r"#[0-9a-f]{6}", c) for c in colours)


def test_long_labels_wrap_and_keep_every_character(stacking: Goc) -> None:
    """A label longer than the wrap width is split over lines, not cut: the lines joined
    give the whole relation back."""
    view = graph.graph_view(stacking)
    node = next(n for n in view.nodes if n.id == "blue_to_spot.carry")
    long = "offset(blue.center, [0.33, 0, 0.025], [0, 0, 0.08])"
    assert len(long) > graph.WRAP
    assert all(len(line) <= graph.WRAP for line in node.lines)
    assert long in "".join(line.strip() + (" " if line.endswith(",") else "")
                           for line in node.lines)


def test_bound_text_leaves_keypoints_and_functions_alone() -> None:
    bound = (("o", "red"), ("?a", "left"), ("center", "X"), ("norm", "Y"))
    assert graph.bound_text("norm(o.center - ?a.ee) <= 0.1", bound) == \
        "norm(red.center - left.ee) <= 0.1"


TOGETHER = """\
task: together
agents:
  left:  {kind: point, base: [0.0, -0.5, 0.0], start: [0.30, -0.35, 0.30]}
  right: {kind: point, base: [0.0, 0.5, 0.0], start: [0.30, 0.35, 0.30]}
actions:
  - name: look
    params: ['?a: agent', 'at: vector']
    stages:
      - {name: look, agents: ['?a'], waypoint: ['near(?a.ee, at, 0.01)']}
      - {name: away, agents: ['?a'], waypoint: ['height(?a.ee) >= 0.3']}
plan:
  - {id: a, action: look, args: ['?a', [0.4, -0.1, 0.2]]}
  - {id: b, action: look, args: ['?b', [0.4, 0.1, 0.2]]}
order:
  - a.look = b.look
"""


def test_stages_reached_together_are_joined_in_every_picture(tmp_path: Path) -> None:
    # the two stages follow the same (no) stages: `=` adds no order edge, yet is drawn
    goc = compile_spec(parse_spec_text(TOGETHER, "t.yaml", "yaml"))
    assert goc.synchronise == (("a.look", "b.look"),)
    assert not any(goc.edge(*e).kind == "order" for e in goc.graph.edges)
    dot = graph.to_dot(goc)
    assert re.search(r'^  "a.look" -> "b.look" \[dir=none, .*label="="', dot, re.M)
    assert '{rank=same; "a.look"; "b.look";}' in dot
    assert graph.TOGETHER_LEGEND in dot
    mermaid = graph.to_mermaid(goc)
    assert '  n_a_look ===|"="| n_b_look' in mermaid and graph.TOGETHER_LEGEND in mermaid
    graph.render_image(goc, tmp_path / "g.svg", engine="matplotlib")
    text = " ".join(t.text or "" for t in ET.parse(tmp_path / "g.svg").getroot().iter())
    assert graph.TOGETHER_LEGEND in text
    # and the legend explains it only where there is one
    assert graph.TOGETHER_LEGEND not in graph.to_dot(_compile("block_stacking"))
