"""Hostile and broken spec files: every one is a located SpecError, quickly (limits.py).

Each case used to hang, eat gigabytes or end in a Python error (issue 16); the budget of
each is counted in work (nodes, characters), never in time.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from gocmpc.errors import SpecError
from gocmpc.ir.compile import compile_spec
from gocmpc.spec import limits
from gocmpc.spec.loader import parse_spec_text, read_text
from gocmpc.spec.yaml_loader import read_yaml

SPECS = Path(__file__).resolve().parents[2] / "specs"
YAML = (SPECS / "block_stacking.yaml").read_text()
GOC = (SPECS / "block_stacking.goc").read_text()


def located(text: str, syntax: str, file: str = "t") -> SpecError:
    """The SpecError of compiling ``text``; every diagnostic has a line and a column."""
    with pytest.raises(SpecError) as e:
        compile_spec(parse_spec_text(text, file, syntax))
    for d in e.value.diagnostics:
        assert d.span is not None and d.span.file == file and d.span.line >= 1, d
    return e.value


def laughs(levels: int, width: int = 10) -> str:
    lines = ["a: &a [" + ",".join(["x"] * width) + "]"]
    for i in range(1, levels + 1):
        prev, name = chr(96 + i), chr(97 + i)
        lines.append(f"{name}: &{name} [" + ",".join([f"*{prev}"] * width) + "]")
    return "\n".join(lines) + "\n"


def test_billion_laughs_stops_at_the_expansion_cap():
    with pytest.raises(SpecError) as e:
        read_yaml(laughs(9), "bomb.yaml")  # 10^9 values if expanded
    assert "expands (through aliases) to more than" in e.value.first.message
    assert e.value.first.span.line >= 1


def test_six_levels_of_aliases_in_350_bytes():
    text = laughs(6)
    assert len(text) < 400
    with pytest.raises(SpecError, match="expands"):
        read_yaml(text, "a.yaml")


def test_alias_use_count_is_capped_and_located():
    text = "a: &a 1\nb: [" + ", ".join(["*a"] * (limits.MAX_ALIASES + 1)) + "]\n"
    with pytest.raises(SpecError) as e:
        read_yaml(text, "a.yaml")
    assert "alias uses" in e.value.first.message and e.value.first.span.line == 2


def test_aliases_within_the_caps_still_work():
    doc = read_yaml("a: &a [1, 2, 3]\nb: *a\nc: *a\n", "a.yaml")
    assert doc.data == {"a": [1, 2, 3], "b": [1, 2, 3], "c": [1, 2, 3]}


@pytest.mark.parametrize("open_, close", [("[", "]"), ("{a: ", "}")])
def test_yaml_nested_3000_deep_is_located(open_, close):
    # one bracket a line: the line-length cap must not be what stops it
    text = YAML + "extra: " + "\n ".join([open_] * 3000) + "1" + close * 3000 + "\n"
    e = located(text, "yaml")
    assert "nested more than" in e.first.message
    # the document's own mapping is the first level: the 64th bracket is one too many
    assert e.first.span.line == YAML.count("\n") + limits.MAX_NESTING


def test_goc_nested_brackets_are_located():
    text = GOC.replace("base [0, -0.5, 0]", "base " + "[" * 3000 + "0" + "]" * 3000, 1)
    e = located(text, "goc")
    assert "nested more than" in e.first.message
    line = next(i for i, s in enumerate(GOC.split("\n"), 1) if "base [0, -0.5, 0]" in s)
    assert e.first.span.line == line


@pytest.mark.parametrize("syntax", ["yaml", "goc"])
def test_5000_unary_minuses_are_located(syntax):
    text = YAML if syntax == "yaml" else GOC
    text = text.replace("near(red.center", "near(" + "-" * 5000 + "red.center", 1)
    e = located(text, syntax)
    assert "nested more than" in e.first.message


@pytest.mark.parametrize("syntax, number", [("goc", "1" + "0" * 5000), ("yaml", "1" + "0" * 5000),
                                            ("goc", "0." + "5" * 200), ("yaml", "1.0e+" + "9" * 200)])
def test_long_numbers_are_located(syntax, number):
    text = YAML if syntax == "yaml" else GOC
    text = re.sub(r"0\.025", number, text, count=1)
    e = located(text, syntax)
    assert any("characters; at most" in d.message for d in e.diagnostics), e.render()


def test_file_size_and_line_length_are_capped(tmp_path):
    big = tmp_path / "big.goc"
    big.write_text(GOC + "#" * (limits.MAX_FILE_BYTES + 1))
    with pytest.raises(SpecError, match="at most 1,000,000"):
        read_text(big)
    line = GOC.replace("task block_stacking", "task block_stacking" + " " * 20_000 + "x")
    e = located(line, "goc")
    assert "characters; at most" in e.first.message
    assert (e.first.span.line, e.first.span.column) == (7, limits.MAX_LINE_LENGTH + 1)
    shown = e.render()
    assert len(shown) < 1000  # the 20 kB line is not printed whole


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this platform")
def test_a_fifo_is_refused_not_read(tmp_path):
    fifo = tmp_path / "spec.yaml"
    os.mkfifo(fifo)
    with pytest.raises(SpecError, match="not a regular file"):
        read_text(fifo)  # would block forever if opened


@pytest.mark.parametrize("syntax, old, new, path", [
    ("yaml", "base: [0.0, -0.5, 0.0]", "base: [.nan, -0.5, 0.0]", "agents.left.base.0"),
    ("yaml", "start: [0.30, -0.35, 0.30]", "start: [0.30, .inf, 0.30]", "agents.left.start.1"),
    ("yaml", "[0.35, 0.55], [0.15, 0.30], 0.025]", "[0.35, .nan], [0.15, 0.30], 0.025]",
     "objects.red.position.0"),
    ("yaml", "[0.33, 0.0, 0.025]", "[0.33, -.inf, 0.025]", "plan"),
    ("goc", "base [0, -0.5, 0]", "base [nan, -0.5, 0]", "agents.left.base.0"),
    ("goc", "base [0, -0.5, 0]", "base [0, inf, 0]", "agents.left.base.1"),
])
def test_non_finite_numbers_are_refused_located(syntax, old, new, path):
    text = (YAML if syntax == "yaml" else GOC)
    assert old in text
    e = located(text.replace(old, new, 1), syntax)
    line = next(i for i, s in enumerate(text.split("\n"), 1) if old in s)
    assert e.first.span.line == line, e.render()
    assert path in e.first.message and "finite" in e.first.message


@pytest.mark.parametrize("size", ["[-0.05, 0.05, 0.05]", "[0.05, 0, 0.05]", "[]"])
def test_sizes_are_positive(size):
    e = located(YAML.replace("size: [0.05, 0.05, 0.05]", f"size: {size}", 1), "yaml")
    assert "size" in e.first.message and e.first.span.line == 14


def test_form_feed_lines_agree_between_lark_and_the_caret():
    # a form feed is whitespace to lark but a line break to str.splitlines(): the caret must
    # show the line lark counted
    text = GOC.replace("kind ur5e\n  base", "kind\fur5e\f  base", 1)
    text = text.replace("start [0.3, 0.35, 0.3]", "start [0.3, 0.35, 0.3] @", 1)
    e = located(text, "goc")
    d = e.first
    line = text.split("\n")[d.span.line - 1]
    assert line[d.span.column - 1] == "@"
    snippet = d.render(text).split("\n")
    assert snippet[1].rstrip().endswith("@") and snippet[2].strip() == "^"


def test_form_feed_inside_a_relation_string_is_located():
    text = YAML.replace("near(red.center, blue.center", "near(red.center,\f blue.center ?", 1)
    e = located(text, "yaml")
    assert e.first.span.line == next(i for i, s in enumerate(YAML.split("\n"), 1)
                                     if "near(red.center, blue.center" in s)


@pytest.mark.parametrize("brk", ["\r", "\x85", "\u2028", "\u2029"])
def test_yaml_only_line_breaks_are_refused_located(brk):
    text = YAML.replace("\n", brk, 1)  # the first line break
    e = located(text, "yaml")
    assert "line break" in e.first.message
    assert (e.first.span.line, e.first.span.column) == (1, YAML.index("\n") + 1)


def test_crlf_files_are_fine():
    parse_spec_text(YAML.replace("\n", "\r\n"), "t", "yaml")


def test_duplicated_stage_name_is_one_located_error():
    action = ("action twice(?a: agent, o: object) {\n"
              "  stage go { agents ?a  waypoint at(?a.ee, o.center) }\n"
              "  stage go { agents ?a  waypoint at(?a.ee, o.center + [0, 0, 0.1]) }\n}\n\n")
    i = GOC.index("plan {")
    text = GOC[:i] + action + GOC[i:].replace("plan {", "plan {\n  extra: twice(?x, red)", 1)
    e = located(text, "goc")
    assert [d.message for d in e.diagnostics] == ["stage 'go' appears twice in twice()"]
    assert e.first.span.line == text[:text.index("  stage go { agents ?a  waypoint at(?a.ee, "
                                                 "o.center + ")].count("\n") + 1


def test_a_chain_of_aliases_counts_as_nesting():
    text = "a0: &a0 [1]\n" + "".join(f"a{i}: &a{i} [*a{i - 1}]\n" for i in range(1, 200))
    with pytest.raises(SpecError) as e:
        read_yaml(text, "chain.yaml")  # 200 levels once expanded, 1 level as written
    assert "through aliases" in e.value.first.message
    assert e.value.first.span.line == limits.MAX_NESTING + 1
