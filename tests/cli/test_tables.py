"""Every table the CLI prints fits an 80-column terminal without cutting a value, and each
command that prints one also has --json."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest
from rich.console import Console
from typer.testing import CliRunner

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import load_spec
from gocmpc.sweep.trial import FIELDS
from gocmpc_cli.live_view import LiveView
from gocmpc_cli.main import app
from gocmpc_cli.tables import aggregate_table, results_table

ROOT = Path(__file__).resolve().parents[2]
SPECS = ROOT / "specs"
WIDTH = 80


def cli(*args, env=None):
    return CliRunner().invoke(app, [str(a) for a in args],
                              env={"COLUMNS": str(WIDTH), **(env or {})})


def assert_fits(text: str) -> None:
    for line in text.splitlines():
        assert len(line) <= WIDTH, f"{len(line)} columns: {line!r}"
    assert "…" not in text, text


def render(renderable) -> str:
    out = io.StringIO()
    Console(file=out, width=WIDTH, force_terminal=False, color_system=None).print(renderable)
    return out.getvalue()


@pytest.fixture(scope="module")
def bench_records() -> list[dict]:
    r = cli("bench", SPECS / "cloth_folding.yaml", "--seeds", "0", "--planner", "goc",
            "--planner", "sequence", "--executor", "inline", "--json", "-")
    assert r.exit_code == 0, r.output
    return json.loads(r.output)


@pytest.mark.slow
def test_bench_json_is_the_records_and_the_table_fits(bench_records):
    assert [r["planner"] for r in bench_records] == ["goc", "sequence"]
    assert all(list(r) == list(FIELDS) for r in bench_records)
    r = cli("bench", SPECS / "cloth_folding.yaml", "--seeds", "0", "--executor", "inline")
    assert r.exit_code == 0, r.output
    assert_fits(r.output)
    for head in ("spec", "seed", "ok", "cyc", "mean", "max", "path", "done"):
        assert head in r.output
    assert "world: kinematic" in r.output and "cycle time (ms)" in r.output


@pytest.mark.slow
def test_worst_case_rows_fit(bench_records):
    # the widest values the benchmarks produce: long names, thousands of cycles, slow cycles
    wide = [dict(bench_records[0], spec="block_stacking_disturbed", cycles=1800,
                 cycle_mean_s=0.1213, cycle_max_s=1.6265, path_length_m=27.02,
                 completion_time_s=129.8, variant="hysteresis=0.3 candidates=8",
                 world="pybullet"), bench_records[1]]
    for table in (results_table(wide), aggregate_table(wide, "sweep")):
        text = render(table)
        assert_fits(text)
        assert "block_stacking_disturbed" in text
        assert "1626" in text  # the slowest cycle, ms, whole


@pytest.mark.slow
def test_run_summary_fits(tmp_path):
    r = cli("run", SPECS / "cloth_folding.yaml", "--world", "kinematic", "--out",
            tmp_path / "run")
    assert r.exit_code == 0, r.output
    assert_fits(r.output)
    assert "cloth_folding" in r.output


@pytest.mark.slow
def test_sweep_tables_fit_and_json(tmp_path):
    sweep = tmp_path / "s.yaml"
    sweep.write_text(f"name: t\nseeds: 0\nplanners: [goc, sequence]\n"
                     f"specs: [{SPECS / 'cloth_folding.yaml'}]\n")
    records = tmp_path / "records.json"
    r = cli("sweep", sweep, "--executor", "inline", "--trials", "--json", records)
    assert r.exit_code == 0, r.output
    assert_fits(r.output)
    assert "1/1" in r.output and "planner" in r.output
    assert [x["planner"] for x in json.loads(records.read_text())] == ["goc", "sequence"]


def test_validate_and_check_robots_fit():
    for name in ("block_stacking", "pick_and_pour", "cloth_folding"):
        r = cli("validate", SPECS / f"{name}.yaml")
        assert r.exit_code == 0, r.output
        assert_fits(r.output)
    env = {"GOCMPC_FAKE_RTDE": "1"}
    r = cli("check-robots", ROOT / "robots" / "lab.yaml", env=env)
    assert r.exit_code == 0, r.output
    assert_fits(r.output)
    assert "192.168.1.101" in r.output
    r = cli("check-robots", ROOT / "robots" / "lab.yaml", "--json", env=env)
    rows = json.loads(r.output[r.output.index("["):])
    assert [x["name"] for x in rows] == ["left", "right"]


@pytest.mark.slow
def test_live_view_fits():
    goc = compile_spec(load_spec(SPECS / "pick_and_pour.yaml"))
    view = LiveView(goc, "kinematic")
    run_episode(goc, KinematicWorld(seed=0), seed=0, time_limit=1.0,
                on_cycle=lambda obs, result: view.update(obs, result))
    text = render(view)
    assert_fits(text)
    assert "fetch_target" in text
