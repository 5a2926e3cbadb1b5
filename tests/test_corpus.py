"""The negative corpus: broken specs must fail with the right error at the right place.

Every file in ``tests/corpus/broken/`` makes one mistake; ``tests/corpus/expected.yaml`` says
where (line, column) the FIRST diagnostic must point and what its message must say. A
property test then feeds random mutations of the paper specs (both syntaxes) through the
loader and compiler: they either compile or raise :class:`SpecError`, never anything else.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gocmpc.errors import SpecError
from gocmpc.ir.compile import compile_spec
from gocmpc.spec.loader import load_spec, parse_spec_text

HERE = Path(__file__).parent
BROKEN = HERE / "corpus" / "broken"
EXPECTED = yaml.safe_load((HERE / "corpus" / "expected.yaml").read_text())
SPECS = HERE.parent / "specs"


def _first_error(path: Path) -> SpecError:
    with pytest.raises(SpecError) as info:
        spec = load_spec(path)
        compile_spec(spec, sources={str(path): path.read_text()})
    return info.value


def test_every_broken_file_has_one_expectation() -> None:
    listed = [e["file"] for e in EXPECTED]
    assert len(listed) == len(set(listed)), "a file is listed twice in expected.yaml"
    assert sorted(listed) == sorted(p.name for p in BROKEN.iterdir())


def test_corpus_mixes_both_syntaxes() -> None:
    suffixes = [Path(e["file"]).suffix for e in EXPECTED]
    assert len(EXPECTED) >= 30
    assert suffixes.count(".goc") >= 10 and suffixes.count(".yaml") >= 10


@pytest.mark.parametrize("case", EXPECTED, ids=[e["file"] for e in EXPECTED])
def test_first_diagnostic_is_where_expected(case: dict) -> None:
    path = BROKEN / case["file"]
    first = _first_error(path).first
    assert case["message"] in first.message
    assert first.span is not None, first.message
    assert first.span.file == str(path)
    assert (first.span.line, first.span.column) == (case["line"], case["column"]), first.message


@pytest.mark.parametrize("case", EXPECTED, ids=[e["file"] for e in EXPECTED])
def test_rendered_error_names_the_place_and_shows_a_caret(case: dict) -> None:
    path = BROKEN / case["file"]
    text = _first_error(path).render()
    lines = text.splitlines()
    assert lines[0].startswith(f"{path}:{case['line']}:{case['column']}: error: ")
    source_line = path.read_text().splitlines()[case["line"] - 1]
    assert lines[1].endswith(source_line)
    caret = lines[2]
    assert caret.strip() and set(caret.strip()) == {"^"}
    # the caret sits under the reported column of the quoted source line
    gutter = len(lines[1]) - len(source_line)
    assert caret.index("^") == gutter + case["column"] - 1


def test_errors_inside_library_actions_point_at_the_plan_step() -> None:
    # the std library's own lines mean nothing to the spec's author
    first = _first_error(BROKEN / "fixture_grasped.yaml").first
    assert first.span.file.endswith("fixture_grasped.yaml")
    assert "pick() at <std>:" in first.message


# ------------------------------------------------------------------ mutation robustness

_SNIPPETS = ["", " ", "\n", ":", "{", "}", "[", "]", "(", ")", ",", "?", ".", "<", "-", "'",
             '"', "#", "0", "1e9", "-1", "..", "?a", "red", "blue", "center", "ur5e", "after",
             "agents", "grasp", "release", "stage", "nan", "null", "true", "pick", "- x"]


@st.composite
def _mutation(draw: st.DrawFn, texts: dict[str, str]) -> tuple[str, str]:
    name = draw(st.sampled_from(sorted(texts)))
    text = texts[name]
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["delete", "insert", "replace", "dup_line", "drop_line"]))
        i = draw(st.integers(0, len(text)))
        j = min(len(text), i + draw(st.integers(0, 12)))
        if kind == "delete":
            text = text[:i] + text[j:]
        elif kind == "insert":
            text = text[:i] + draw(st.sampled_from(_SNIPPETS)) + text[i:]
        elif kind == "replace":
            text = text[:i] + draw(st.sampled_from(_SNIPPETS)) + text[j:]
        else:
            lines = text.splitlines(keepends=True)
            if lines:
                k = draw(st.integers(0, len(lines) - 1))
                lines[k:k + 1] = [lines[k]] * 2 if kind == "dup_line" else []
                text = "".join(lines)
    return name, text


def _texts(suffix: str) -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted(SPECS.glob(f"*{suffix}"))}


def _compile_or_spec_error(name: str, text: str) -> None:
    syntax = "goc" if name.endswith(".goc") else "yaml"
    try:
        spec = parse_spec_text(text, name, syntax)
        compile_spec(spec, sources={name: text})
    except SpecError as e:
        assert e.diagnostics, "a SpecError without diagnostics"
        e.render()  # rendering must not fail either


_SETTINGS = settings(max_examples=150, deadline=None,
                     suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.slow
@_SETTINGS
@given(_mutation(_texts(".yaml")))
def test_mutated_yaml_specs_compile_or_raise_spec_error(case: tuple[str, str]) -> None:
    _compile_or_spec_error(*case)


@pytest.mark.slow
@_SETTINGS
@given(_mutation(_texts(".goc")))
def test_mutated_goc_specs_compile_or_raise_spec_error(case: tuple[str, str]) -> None:
    _compile_or_spec_error(*case)


def test_a_mistyped_keypoint_suggests_the_right_one_and_nothing_follows_from_it() -> None:
    err = _first_error(BROKEN / "mistyped_keypoint.yaml")
    assert "did you mean 'brick.far_end'?" in (err.first.hint or "")
    assert "near_end" in err.first.hint
    # the step did not bind, so `put`'s `after: [give]` does not add "unknown step 'give'"
    assert len(err.diagnostics) == 1, err.render()


def test_a_release_by_the_wrong_agent_is_reported_once_per_object() -> None:
    text = (SPECS / "std" / "handover.yaml").read_text()
    wrong = text.replace("action: place, args: [right, bar", "action: place, args: [left, bar")
    assert wrong != text
    with pytest.raises(SpecError) as info:
        compile_spec(parse_spec_text(wrong, "wrong.yaml", "yaml"))
    released = [d for d in info.value.diagnostics if "is released by left" in d.message]
    assert len(released) == 1, info.value.render()  # not once per keypoint of the bar
    assert released[0].message.startswith("bar is released by left at put_down.put")
