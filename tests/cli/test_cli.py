"""The ``gocmpc`` command line: exit codes, diagnostics, output files and formats."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from typer.testing import CliRunner

from gocmpc.ir.compile import compile_spec
from gocmpc.spec.loader import load_spec
from gocmpc_cli import spec_commands
from gocmpc_cli.main import app

SPECS = Path(__file__).resolve().parents[2] / "specs"
NAMES = ["block_stacking", "pick_and_pour", "cloth_folding"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

runner = CliRunner()


def run(*args: str | Path):
    return runner.invoke(app, [str(a) for a in args])


def spec(name: str) -> Path:
    return SPECS / f"{name}.yaml"


@pytest.fixture
def broken(tmp_path: Path) -> tuple[Path, int, int]:
    """Block stacking with a misspelt object; returns the file and where the typo is."""
    text = spec("block_stacking").read_text().replace("red, blue]", "red, bleu]")
    path = tmp_path / "broken.yaml"
    path.write_text(text)
    for i, line in enumerate(text.splitlines(), start=1):
        if "bleu" in line:
            return path, i, line.index("bleu") + 1
    raise AssertionError("typo not written")


# ---------------------------------------------------------------------- validate
@pytest.mark.parametrize("name", NAMES)
def test_validate_ok(name: str) -> None:
    result = run("validate", spec(name))
    assert result.exit_code == 0, result.output
    assert f"{name} is valid" in result.stdout
    for row in ("agents", "objects", "nodes", "edges", "assignable subtasks",
                "synchronised nodes", "grasp intervals"):
        assert row in result.stdout
    assert result.stderr == ""


def test_validate_table_content() -> None:
    out = run("validate", spec("cloth_folding")).stdout
    assert "<?a> -> left | right" in out
    assert "fold.grasp, fold.lift, fold.lay" in out  # the synchronised nodes
    assert "m0: <?a> holds cloth.c1" in out


def test_validate_json() -> None:
    result = run("validate", "--json", spec("cloth_folding"), spec("block_stacking"))
    assert result.exit_code == 0
    data = json.loads(result.stdout)
    assert data["ok"] is True
    cloth, stacking = data["results"]
    assert cloth["ok"] and cloth["task"] == "cloth_folding"
    assert cloth["synchronised"] == ["fold.grasp", "fold.lift", "fold.lay"]
    assert {s["id"]: s["eligible"] for s in cloth["subtasks"]} == {
        "?a": ["left", "right"], "?b": ["left", "right"]}
    assert cloth["distinct"] == [["?a", "?b"]]
    goc = compile_spec(load_spec(spec("block_stacking")))
    assert stacking["nodes"] == goc.graph.number_of_nodes()
    assert stacking["edges"] == goc.graph.number_of_edges()
    assert [m["id"] for m in stacking["grasp_intervals"]] == [m.id for m in goc.manipulations]


def test_validate_broken_spec(broken: tuple[Path, int, int]) -> None:
    path, line, col = broken
    result = run("validate", path)
    assert result.exit_code == 1
    assert f"{path}:{line}:{col}: error: 'bleu' is not an object" in result.stderr
    lines = result.stderr.splitlines()
    at = next(i for i, t in enumerate(lines) if t.startswith(f"{path}:{line}:{col}:"))
    quoted, caret = lines[at + 1], lines[at + 2]
    assert "bleu" in quoted
    assert caret.strip() == "^^^^" and caret.index("^") == quoted.index("bleu")
    assert "hint: objects: blue, red, green" in result.stderr
    assert "Traceback" not in result.output
    assert "is valid" not in result.stdout


def test_validate_json_broken(broken: tuple[Path, int, int]) -> None:
    path, line, col = broken
    result = run("validate", "--json", path)
    assert result.exit_code == 1
    data = json.loads(result.stdout)
    assert data["ok"] is False
    first = data["results"][0]["diagnostics"][0]
    assert (first["file"], first["line"], first["column"]) == (str(path), line, col)
    assert "bleu" in first["message"]


def test_validate_several_reports_each(broken: tuple[Path, int, int]) -> None:
    result = run("validate", spec("block_stacking"), broken[0])
    assert result.exit_code == 1
    assert "block_stacking is valid" in result.stdout
    assert "1 of 2 specs have errors" in result.stderr


def test_unknown_spec_extension(tmp_path: Path) -> None:
    path = tmp_path / "task.txt"
    path.write_text(spec("block_stacking").read_text())
    result = run("validate", path)
    assert result.exit_code == 1
    assert f"{path}:1:1: error: cannot tell the syntax of" in result.stderr
    assert "Traceback" not in result.output


def test_missing_spec_file(tmp_path: Path) -> None:
    result = run("validate", tmp_path / "nope.yaml")
    assert result.exit_code == 1
    assert "cannot read" in result.stderr and "Traceback" not in result.output


def test_internal_error_and_debug(monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(path: Path) -> None:
        raise RuntimeError("kaboom")

    monkeypatch.setattr(spec_commands, "load_goc", boom)
    result = run("validate", spec("block_stacking"))
    assert result.exit_code == 3
    assert "internal error: RuntimeError: kaboom" in result.stderr
    assert "--debug" in result.stderr
    assert "Traceback" not in result.output
    debug = run("validate", "--debug", spec("block_stacking"))
    assert debug.exit_code == 3
    assert "Traceback" in debug.stderr and "kaboom" in debug.stderr


def test_usage_error_exits_2() -> None:
    assert run("validate", "--no-such-option", spec("block_stacking")).exit_code == 2
    assert run("validate").exit_code == 2
    assert run("fmt", spec("block_stacking"), "--to", "json").exit_code == 2


# ---------------------------------------------------------------------- graph render
def test_graph_render_dot(tmp_path: Path) -> None:
    out = tmp_path / "g.dot"
    result = run("graph", "render", spec("block_stacking"), "-o", out)
    assert result.exit_code == 0, result.output
    dot = out.read_text()
    goc = compile_spec(load_spec(spec("block_stacking")))
    for node in goc.graph.nodes:
        assert f'"{node}" [label="{node}\\n' in dot
    for a, b in goc.graph.edges:
        assert f'"{a}" -> "{b}"' in dot
    assert "cluster_legend" in dot
    for slot in ("<?b>", "<?r>", "<?g>"):
        assert f'label="{slot}: subtask, any of left, right", fillcolor="#' in dot
    assert 'label="holding(?r, red)"' in dot  # the step's arguments, not the action's
    assert "style=dashed" in dot  # the order edges


def test_graph_render_marks_synchronised_cloth_nodes(tmp_path: Path) -> None:
    out = tmp_path / "cloth.dot"
    assert run("graph", "render", spec("cloth_folding"), "-o", out).exit_code == 0
    lines = out.read_text().splitlines()
    for node in ("fold.grasp", "fold.lift", "fold.lay"):
        line = next(t for t in lines if t.startswith(f'  "{node}" ['))
        assert "peripheries=2" in line and "penwidth=2" in line


def test_graph_render_mermaid(tmp_path: Path) -> None:
    out = tmp_path / "g.mmd"
    assert run("graph", "render", spec("cloth_folding"), "-o", out).exit_code == 0
    text = out.read_text()
    assert text.startswith("flowchart")
    assert "n_fold_grasp[[" in text  # synchronised shape
    stdout = run("graph", "render", spec("cloth_folding"), "--format", "mmd").stdout
    assert stdout == text


def test_graph_render_dot_to_stdout_by_default() -> None:
    result = run("graph", "render", spec("cloth_folding"))
    assert result.exit_code == 0
    assert result.stdout.startswith('digraph "cloth_folding" {')


@pytest.mark.parametrize("name", NAMES)
def test_graph_render_png_fallback(name: str, tmp_path: Path) -> None:
    out = tmp_path / f"{name}.png"
    result = run("graph", "render", spec(name), "-o", out, "--engine", "matplotlib")
    assert result.exit_code == 0, result.output
    assert "matplotlib" in result.stdout
    assert out.read_bytes().startswith(PNG_MAGIC)
    assert [p.name for p in tmp_path.iterdir()] == [out.name]


def test_graph_render_svg_auto_without_dot(tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", str(tmp_path / "no-bin"))  # hides Graphviz if installed
    out = tmp_path / "g.svg"
    result = run("graph", "render", spec("block_stacking"), "-o", out)
    assert result.exit_code == 0, result.output
    assert "(svg, matplotlib)" in result.stdout
    assert ET.parse(out).getroot().tag.endswith("svg")
    forced = run("graph", "render", spec("block_stacking"), "-o", tmp_path / "h.svg",
                 "--engine", "graphviz")
    assert forced.exit_code == 3
    assert "dot" in forced.stderr and "Traceback" not in forced.output
    assert not (tmp_path / "h.svg").exists()


def test_graph_render_unknown_extension(tmp_path: Path) -> None:
    out = tmp_path / "g.jpeg"
    result = run("graph", "render", spec("block_stacking"), "-o", out)
    assert result.exit_code == 1
    assert "cannot tell the graph format" in result.stderr
    assert "--format" in result.stderr
    assert not out.exists()
    forced = run("graph", "render", spec("block_stacking"), "-o", tmp_path / "g.txt",
                 "--format", "dot")
    assert forced.exit_code == 0
    assert (tmp_path / "g.txt").read_text().startswith("digraph")


def test_graph_render_image_needs_output() -> None:
    result = run("graph", "render", spec("block_stacking"), "--format", "png")
    assert result.exit_code == 2


def test_graph_render_broken_spec_writes_nothing(broken: tuple[Path, int, int],
                                                tmp_path: Path) -> None:
    out = tmp_path / "g.dot"
    out.write_text("previous")
    result = run("graph", "render", broken[0], "-o", out)
    assert result.exit_code == 1
    assert f"{broken[0]}:{broken[1]}:{broken[2]}: error:" in result.stderr
    assert out.read_text() == "previous"


# ---------------------------------------------------------------------- fmt
def test_fmt_round_trip(tmp_path: Path) -> None:
    goc_file, yaml_file = tmp_path / "bs.goc", tmp_path / "bs.yaml"
    assert run("fmt", spec("block_stacking"), "-o", goc_file).exit_code == 0  # --to from -o
    text = goc_file.read_text()
    assert text.startswith("# Block stacking (the paper's first task)")  # comments kept
    assert "\ntask block_stacking\n" in text
    result = run("fmt", goc_file, "--to", "yaml")
    assert result.exit_code == 0
    yaml_file.write_text(result.stdout)
    original = compile_spec(load_spec(spec("block_stacking"))).to_dict()
    assert compile_spec(load_spec(goc_file)).to_dict() == original
    assert compile_spec(load_spec(yaml_file)).to_dict() == original
    assert run("validate", goc_file, yaml_file).exit_code == 0


def test_fmt_check(tmp_path: Path) -> None:
    canonical = tmp_path / "c.yaml"
    assert run("fmt", spec("cloth_folding"), "-o", canonical).exit_code == 0
    assert run("fmt", canonical, "--check").exit_code == 0
    messy = tmp_path / "messy.yaml"
    messy.write_text("# a comment\n" + canonical.read_text().replace("\ntask: ", "\ntask:   "))
    result = run("fmt", messy, "--check")
    assert result.exit_code == 1
    assert "not in canonical form" in result.stderr
    assert ":   " in messy.read_text()  # --check never writes
    assert run("fmt", messy, "--check", "--to", "goc").exit_code == 2


@pytest.mark.parametrize("syntax", ["yaml", "goc"])
def test_fmt_keeps_comments_and_guards_other_files(tmp_path: Path, syntax: str) -> None:
    # the canonical form kept no comment: `fmt X -o X`, as --check suggests, deleted them
    canonical = tmp_path / f"c.{syntax}"
    assert run("fmt", spec("block_stacking"), "-o", canonical).exit_code == 0
    body = canonical.read_text()
    assert run("fmt", canonical, "--check").exit_code == 0  # with the comments it kept
    commented = tmp_path / f"commented.{syntax}"
    lines = body.split("\n")
    at = next(i for i, line in enumerate(lines) if line.startswith(("plan", "agent")))
    lines.insert(at, "# why the arms stand so")
    task = next(i for i, line in enumerate(lines) if line.startswith("task"))
    lines[task] += "   # trailing, badly spaced"
    commented.write_text("\n".join(lines))
    check = run("fmt", commented, "--check")
    assert check.exit_code == 1 and f"gocmpc fmt {commented} -o {commented}" in check.stderr
    assert run("fmt", commented, "-o", commented).exit_code == 0
    out = commented.read_text()
    assert "\n# why the arms stand so\n" in out and "  # trailing, badly spaced" in out
    assert run("fmt", commented, "--check").exit_code == 0  # the result is canonical
    assert compile_spec(load_spec(commented)).to_dict() == \
        compile_spec(load_spec(canonical)).to_dict()
    # another file's own comments are not written over without --force
    other = tmp_path / ("other.goc" if syntax == "yaml" else "other.yaml")
    assert run("fmt", canonical, "-o", other).exit_code == 0
    other.write_text(other.read_text() + "# kept by hand\n")
    refused = run("fmt", commented, "-o", other)
    assert refused.exit_code == 1 and "has comments of its own" in refused.stderr
    assert other.read_text().endswith("# kept by hand\n")
    assert run("fmt", commented, "-o", other, "--force").exit_code == 0
    assert "# why the arms stand so" in other.read_text()  # converted with the comments
    # a '#' inside a string is no comment
    goc = tmp_path / "hashed.goc"
    assert run("fmt", spec("block_stacking"), "-o", goc).exit_code == 0
    assert "Stack three" in goc.read_text()
    goc.write_text(goc.read_text().replace("Stack three", "Stack # three"))
    hashed = tmp_path / f"hashed.{syntax}"
    assert run("fmt", goc, "-o", hashed).exit_code == 0
    assert "Stack # three" in hashed.read_text()
    assert run("fmt", hashed, "-o", hashed).exit_code == 0


def test_fmt_stdout_keeps_syntax() -> None:
    result = run("fmt", spec("pick_and_pour"))
    assert result.exit_code == 0
    assert "\ntask: pick_and_pour\n" in result.stdout


def test_fmt_broken_spec(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("task: t\nagents: [1, 2\n")
    out = tmp_path / "out.goc"
    result = run("fmt", path, "-o", out)
    assert result.exit_code == 1
    assert f"{path}:" in result.stderr and "error:" in result.stderr
    assert not out.exists()


# ---------------------------------------------------------------------- schema, compile
def test_schema(tmp_path: Path) -> None:
    result = run("schema")
    assert result.exit_code == 0
    schema = json.loads(result.stdout)
    assert schema["$schema"].startswith("https://json-schema.org/")
    out = tmp_path / "schema.json"
    out.write_text("old")
    out.chmod(0o640)
    assert run("schema", "-o", out).exit_code == 0
    assert json.loads(out.read_text()) == schema
    assert out.stat().st_mode & 0o777 == 0o640  # replacing a file keeps its mode
    assert [p.name for p in tmp_path.iterdir()] == ["schema.json"]


def test_compile_emit_ir(tmp_path: Path) -> None:
    result = run("compile", spec("pick_and_pour"), "--emit-ir")
    assert result.exit_code == 0
    expected = compile_spec(load_spec(spec("pick_and_pour"))).to_dict()
    assert json.loads(result.stdout) == json.loads(json.dumps(expected))
    out = tmp_path / "ir.json"
    assert run("compile", spec("pick_and_pour"), "--emit-ir", "-o", out).exit_code == 0
    assert json.loads(out.read_text()) == json.loads(result.stdout)
    assert run("compile", spec("pick_and_pour"), "-o", out).exit_code == 2  # -o needs it


def test_compile_broken(broken: tuple[Path, int, int]) -> None:
    result = run("compile", broken[0], "--emit-ir")
    assert result.exit_code == 1
    assert result.stdout == ""


def test_entry_point_in_a_fresh_process(broken: tuple[Path, int, int]) -> None:
    done = subprocess.run([sys.executable, "-m", "gocmpc_cli.main", "validate", str(broken[0])],
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 1
    assert f"{broken[0]}:{broken[1]}:{broken[2]}: error:" in done.stderr
    assert "Traceback" not in done.stderr


def test_validate_counts_each_synchronisation_beside_the_edges() -> None:
    out = run("validate", SPECS / "examples" / "sync_lift.yaml").stdout
    assert "12 (4 order, 8 stage); 2 synchronisations (=)" in out
    data = json.loads(run("validate", "--json", SPECS / "examples" / "sync_lift.yaml").stdout)
    assert data["results"][0]["synchronisations"] == 2
    assert "synchronisation" not in run("validate", spec("block_stacking")).stdout
