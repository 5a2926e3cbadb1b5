"""``gocmpc run`` on the honest clock: the latency metrics in the log and the summary."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from gocmpc_cli.main import app

SPEC = Path(__file__).resolve().parents[2] / "specs" / "block_stacking.yaml"


@pytest.mark.slow
def test_an_honest_run_logs_latency_and_plan_age(tmp_path):
    out = tmp_path / "run"
    # the first 3 s (block stacking's first two nodes): the metrics do not need the whole run
    r = CliRunner().invoke(app, ["run", str(SPEC), "--world", "kinematic", "--clock", "honest",
                                 "--planners", "thread", "--quiet", "--out", str(out),
                                 "--time-limit", "3"])
    assert r.exit_code == 3, r.output  # the time limit ended it
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reason"].startswith("time limit") and summary["clock"] == "honest"
    assert summary["planners"] == "thread" and summary["plans"] > 0
    assert 0.0 < summary["latency_p50_s"] <= summary["latency_p99_s"] <= summary["latency_max_s"]
    lines = [json.loads(x) for x in (out / "log.jsonl").read_text().splitlines()]
    assert len(lines) == summary["cycles"]
    # latency is wall clock: it is in timing.jsonl, beside the seed-determined log
    wall = [json.loads(x) for x in (out / "timing.jsonl").read_text().splitlines()]
    assert len(wall) == len(lines) and all(x["latency"] > 0.0 for x in wall)
    assert all(x["plan_id"] is not None for x in lines)
    assert max(x["plan_age"] for x in lines) > 0.0  # plans were followed while they aged
    assert any(x["adopted"] for x in lines)


def test_clock_options_are_checked(tmp_path):
    r = CliRunner().invoke(app, ["run", str(SPEC), "--world", "kinematic", "--clock", "fast",
                                 "--out", str(tmp_path / "a")])
    assert r.exit_code == 2 and "unknown clock" in r.output
    r = CliRunner().invoke(app, ["run", str(SPEC), "--world", "kinematic", "--clock", "frozen",
                                 "--realtime", "--out", str(tmp_path / "b")])
    assert r.exit_code == 2 and "--realtime" in r.output
    r = CliRunner().invoke(app, ["run", str(SPEC), "--world", "kinematic", "--planners",
                                 "fibers", "--out", str(tmp_path / "c")])
    assert r.exit_code == 2 and "unknown planner mode" in r.output


@pytest.mark.slow
def test_bench_runs_on_the_honest_clock(tmp_path):
    out = tmp_path / "bench.json"
    r = CliRunner().invoke(app, ["bench", str(SPEC), "--world", "kinematic", "--seeds", "0",
                                 "--clock", "honest", "--planners", "thread", "--quiet",
                                 "--time-limit", "3", "--json", str(out)])
    assert r.exit_code == 0, r.output  # a failed trial is a record, not an exit code
    (record,) = json.loads(out.read_text())
    assert record["clock"] == "honest" and record["planners"] == "thread"
    assert record["plans"] > 0 and record["latency_p99_s"] > 0.0
    r = CliRunner().invoke(app, ["bench", str(SPEC), "--world", "kinematic", "--seeds", "0",
                                 "--clock", "fast"])
    assert r.exit_code == 2 and "unknown clock" in r.output


def test_the_default_clock_is_honest_and_the_environment_may_change_it(monkeypatch):
    from gocmpc_cli.run_commands import _clock

    monkeypatch.delenv("GOCMPC_CLOCK", raising=False)
    assert _clock(None, False, None) == ("honest", "process")
    assert _clock("frozen", False, None) == ("frozen", "sync")
    monkeypatch.setenv("GOCMPC_CLOCK", "frozen")
    assert _clock(None, False, None) == ("frozen", "sync")
    assert _clock("honest", False, "thread") == ("honest", "thread")
    # a real arm (or --realtime) ignores a frozen default instead of refusing to run
    assert _clock(None, True, None) == ("realtime", "process")
    monkeypatch.setenv("GOCMPC_CLOCK", "fast")
    with pytest.raises(Exception, match=r"unknown clock 'fast' \(from \$GOCMPC_CLOCK\)"):
        _clock(None, False, None)
