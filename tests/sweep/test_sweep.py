"""Sweep files, settings overrides and the executors (serial child processes, Ray)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gocmpc.errors import SpecError, SweepError
from gocmpc.spec.ast import Settings
from gocmpc.sweep.executor import run_trials
from gocmpc.sweep.grid import load_sweep, parse_seeds
from gocmpc.sweep.trial import FIELDS, Trial, override_settings

ROOT = Path(__file__).resolve().parents[2]
STACKING = ROOT / "specs" / "block_stacking.yaml"
CLOTH = ROOT / "specs" / "cloth_folding.yaml"  # the shortest paper task (~60 cycles)


def test_scalability_sweep_is_the_papers_table_in_order():
    name, trials = load_sweep(ROOT / "benchmarks" / "scalability.yaml")
    assert name == "scalability"
    sizes = [t.label for t in trials[::5]]
    assert sizes == ["stacking_5x2", "stacking_8x2", "stacking_5x3", "stacking_8x3",
                     "stacking_11x3", "stacking_5x4", "stacking_8x4", "stacking_11x4"]
    assert [t.seed for t in trials[:5]] == [0, 1, 2, 3, 4]
    assert [t.index for t in trials] == list(range(len(trials)))
    assert trials[-1].family == {"blocks": 11, "arms": 4}
    assert {t.time_limit for t in trials} == {90}


def test_ablation_sweep_varies_one_setting_at_a_time():
    _, trials = load_sweep(ROOT / "benchmarks" / "ablation.yaml")
    variants = list(dict.fromkeys(t.variant for t in trials))
    assert variants == ["-", "hysteresis=0.0", "hysteresis=0.3", "candidates=1", "candidates=8",
                        "horizon=5", "horizon=20"]
    assert len(trials) == 2 * 7 * 5


def _sweep(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(text)
    return path


def test_grid_is_cartesian_last_key_fastest(tmp_path):
    path = _sweep(tmp_path, f"specs: [{STACKING}]\nseeds: [3]\nplanners: [goc, sequence]\n"
                            "settings: {hysteresis: [0.0, 0.2], candidates: [1, 2]}\n")
    _, trials = load_sweep(path)
    assert [(t.variant, t.planner) for t in trials][:3] == [
        ("hysteresis=0.0 candidates=1", "goc"), ("hysteresis=0.0 candidates=1", "sequence"),
        ("hysteresis=0.0 candidates=2", "goc")]
    assert len(trials) == 8


@pytest.mark.parametrize("text, message", [
    ("specs: [x.yaml]\nseed: 1\n", "unknown key 'seed'"),
    ("specs: [missing.yaml]\n", "specs[0]: cannot read spec 'missing.yaml'"),
    (f"specs: [{STACKING}]\nsettings: [{{hysteresis: -1}}]\n", "setting 'hysteresis'"),
    (f"specs: [{STACKING}]\nsettings: [{{hysterisis: 0}}]\n", "unknown setting 'hysterisis'"),
    ("specs: [{family: stacking, params: [{blocks: 11, arms: 2}]}]\n", "spec stacking_11x2"),
    (f"specs: [{STACKING}]\nworld: mars\n", "unknown world 'mars'"),
    ("specs: [a\n", "s.yaml:2:1: not valid YAML"),
    (f"specs: [{STACKING}]\nclock: fast\n", "unknown clock 'fast'"),
])
def test_bad_sweep_files_name_the_file_and_key(tmp_path, text, message):
    with pytest.raises(SweepError) as e:
        load_sweep(_sweep(tmp_path, text))
    assert message in str(e.value)
    assert str(tmp_path / "s.yaml") in str(e.value)


def test_a_sweep_file_sets_the_trials_clock(tmp_path):
    _, trials = load_sweep(_sweep(tmp_path, f"specs: [{STACKING}]\nseeds: 0-1\nclock: honest\n"))
    assert [t.clock for t in trials] == ["honest", "honest"]
    _, trials = load_sweep(_sweep(tmp_path, f"specs: [{STACKING}]\n"))
    assert trials[0].clock == "frozen"


def test_a_broken_spec_in_a_sweep_is_a_spec_error_with_its_location(tmp_path):
    spec = tmp_path / "broken.yaml"
    spec.write_text(STACKING.read_text().replace("plan:", "plan:\n  - {id: x, action: nope}"))
    with pytest.raises(SpecError) as e:
        load_sweep(_sweep(tmp_path, f"specs: [{spec}]\n"))
    assert e.value.first.span is not None and e.value.first.span.file == str(spec)


def test_override_settings_reaches_nested_and_validates():
    s = override_settings(Settings(), {"weights.makespan": 2.0, "horizon": 5})
    assert s.weights.makespan == 2.0 and s.horizon == 5
    with pytest.raises(SweepError, match="horizon"):
        override_settings(Settings(), {"horizon": 1})


def test_parse_seeds():
    assert parse_seeds("0-2,5") == [0, 1, 2, 5]
    assert parse_seeds(4) == [4]
    with pytest.raises(SweepError):
        parse_seeds("a-b")


def _trials() -> list[Trial]:
    text = CLOTH.read_text()
    good = Trial(0, "cloth_folding", str(CLOTH), "goc", "kinematic", 1, text)
    # a spec that fails inside the worker: the trial must come back as a failed record
    bad = Trial(1, "broken", "broken.yaml", "goc", "kinematic", 0, "task: [unclosed")
    return [good, bad]


def _check_failed(rec: dict) -> None:
    assert rec["success"] is False and rec["cycles"] == 0
    assert rec["error"] and "broken.yaml" in rec["error"]
    assert rec["reason"].startswith("trial failed:")


@pytest.mark.slow
def test_serial_and_ray_give_the_same_records_and_record_a_raising_trial():
    import ray  # noqa: F401

    trials = _trials()
    seen: list[int] = []
    serial = run_trials(trials, "serial", on_result=lambda r: seen.append(r["trial"]))
    assert seen == [0, 1]
    on_ray = run_trials(trials, "ray", workers=2)
    for a, b in zip(serial, on_ray, strict=True):
        assert list(a) == list(FIELDS) == list(b)
        assert (a["trial"], a["success"], a["cycles"]) == (b["trial"], b["success"], b["cycles"])
        if a["error"] is None:
            assert a["success"] and a["cycles"] > 50
            # every trial runs in a fresh process with the portable proxsuite build and
            # plan-ordered assignments (docs/robustness.md), so Ray must match serial exactly
            assert a["path_length_m"] == pytest.approx(b["path_length_m"], abs=1e-9)
    _check_failed(serial[1])
    _check_failed(on_ray[1])
    json.dumps(serial)  # records are plain JSON


@pytest.mark.slow
def test_inline_executor_records_a_raising_trial():
    (rec,) = run_trials([_trials()[1]], "inline")
    _check_failed(rec)
