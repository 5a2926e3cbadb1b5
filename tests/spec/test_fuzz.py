"""Small-budget fuzzing of the front end (the large budget is benchmarks/fuzz.py).

Grammar walks over grammars/*.lark (``hypothesis.extra.lark.from_lark``), mutations of the
shipped specs, YAML structure mutations and hostile ReKep programs: every input is accepted
or refused with a SpecError whose diagnostics render; nothing else may escape. Budgets are
counted in examples, never in time.
"""

from __future__ import annotations

import importlib.util
import random
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("gocmpc_fuzz", ROOT / "benchmarks" / "fuzz.py")
fuzz = importlib.util.module_from_spec(_spec)
sys.modules["gocmpc_fuzz"] = fuzz  # dataclasses look their module up there
_spec.loader.exec_module(fuzz)

FUZZ = settings(max_examples=40, deadline=None, database=None,
                suppress_health_check=list(HealthCheck))
CORPUS = fuzz.seeds()


def no_crash(outcome) -> None:
    assert outcome.kind in ("accepted", "rejected"), outcome.error


def test_the_corpus_is_accepted():
    """The seeds of every mutation are valid, so the oracle can tell accepted from refused."""
    outcomes = [fuzz.check_spec(text, syntax).kind for syntax, text in CORPUS]
    assert outcomes.count("accepted") >= 6


GRAMMARS = fuzz.grammar_strategies()


@FUZZ
@given(GRAMMARS["goc"])
def test_grammar_walks_over_goc_lark(item):
    no_crash(fuzz.check_spec(item[1], item[0]))


@FUZZ
@given(GRAMMARS["goc_ascii"])
def test_grammar_walks_over_goc_lark_with_ascii_names(item):
    no_crash(fuzz.check_spec(item[1], item[0]))


# hypothesis draws walks of the expression grammar slowly: a smaller budget
@pytest.mark.slow
@settings(max_examples=3, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(GRAMMARS["expr"])
def test_grammar_walks_over_expr_lark_in_a_yaml_spec(item):
    no_crash(fuzz.check_spec(item[1], item[0]))


@FUZZ
@given(st.sampled_from(range(len(CORPUS))), st.randoms(use_true_random=False))
def test_mutations_of_the_shipped_specs(index, rng):
    syntax, text = CORPUS[index]
    no_crash(fuzz.check_spec(fuzz.mutate(text, rng), syntax))


@FUZZ
@given(st.randoms(use_true_random=False))
def test_yaml_structure_mutations(rng):
    yaml_texts = [t for s, t in CORPUS if s == "yaml"]
    no_crash(fuzz.check_spec(fuzz.mutate_yaml_structure(rng.choice(yaml_texts), rng), "yaml"))


@settings(max_examples=15, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(st.randoms(use_true_random=False))
def test_hostile_rekep_programs(rng):
    no_crash(fuzz.check_rekep(fuzz.rekep_programs(rng)))


@pytest.mark.parametrize("token", fuzz.HOSTILE)
def test_every_hostile_token_in_both_syntaxes(token):
    rng = random.Random(token)
    for path in (fuzz.ROOT / "specs" / "block_stacking.yaml",
                 fuzz.ROOT / "specs" / "block_stacking.goc"):
        syntax, text = path.suffix.lstrip("."), path.read_text()
        i = rng.randrange(len(text))
        no_crash(fuzz.check_spec(text[:i] + token + text[i:], syntax))


def test_the_benchmark_counts_what_it_tries(tmp_path):
    report = fuzz.run(40, seed=3, slow_limit=60.0, crash_dir=tmp_path)
    assert report.tried == 40 == report.accepted + report.rejected + report.crashes
    assert report.crashes == 0 and report.rejected > 0
    assert set(report.by_generator) == {"grammar", "mutation", "yaml_structure", "rekep"}
