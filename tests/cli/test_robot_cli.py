"""``gocmpc check-robots`` against the fake arms, and ``gocmpc run`` in the kinematic world."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from gocmpc_cli.main import app

ROOT = Path(__file__).resolve().parents[2]


def test_check_robots_reads_fake_arms(monkeypatch):
    monkeypatch.setenv("GOCMPC_FAKE_RTDE", "1")
    r = CliRunner().invoke(app, ["check-robots", str(ROOT / "robots" / "lab.yaml")])
    assert r.exit_code == 0, r.output
    assert "left" in r.output and "right" in r.output


@pytest.mark.slow
def test_run_writes_a_complete_run_directory(tmp_path):
    out = tmp_path / "run"
    r = CliRunner().invoke(app, ["run", str(ROOT / "specs" / "cloth_folding.yaml"), "--world",
                                 "kinematic", "--out", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] is True and summary["cycles"] > 0
    lines = (out / "log.jsonl").read_text().splitlines()
    assert len(lines) == summary["cycles"]
    first = json.loads(lines[0])
    assert {"t", "remaining", "assignment", "events", "measured", "commanded",
            "collisions"} <= set(first)
    assert "times" not in first  # wall-clock fields live in timing.jsonl: the log is the seed's
    wall = [json.loads(x) for x in (out / "timing.jsonl").read_text().splitlines()]
    assert len(wall) == len(lines) and wall[0]["t"] == first["t"] and "total" in wall[0]["times"]
    assert {"contacts", "min_clearance_m", "closest"} <= set(first["collisions"])
    # the run's collision figures (the kinematic world measures them on its capsules)
    assert isinstance(summary["contacts"], int)
    assert summary["max_penetration_m"] >= 0.0 and summary["min_clearance_m"] is not None
    assert {"deepest_contact", "closest_bodies"} <= set(summary)


@pytest.mark.slow
def test_bench_json_carries_the_collision_figures(tmp_path):
    out = tmp_path / "bench.json"
    r = CliRunner().invoke(app, ["bench", str(ROOT / "specs" / "cloth_folding.yaml"),
                                 "--seeds", "0", "--json", str(out)])
    assert r.exit_code == 0, r.output
    (row,) = json.loads(out.read_text())
    assert {"contacts", "max_penetration_m", "min_clearance_m"} <= set(row)
    assert row["contacts"] >= 0 and row["min_clearance_m"] is not None


def test_no_collisions_is_refused_outside_pybullet(tmp_path):
    r = CliRunner().invoke(app, ["run", str(ROOT / "specs" / "cloth_folding.yaml"), "--world",
                                 "kinematic", "--no-collisions", "--out", str(tmp_path / "r")])
    assert r.exit_code == 2
    assert "--no-collisions is for --world pybullet" in r.output


def test_run_of_a_broken_spec_exits_1_without_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("task: x\nagents: {a: {kind: ur10}}\nplan: [{id: s, action: pick}]\n")
    r = CliRunner().invoke(app, ["run", str(bad), "--world", "kinematic", "--out",
                                 str(tmp_path / "r")])
    assert r.exit_code == 1
    assert "Traceback" not in r.output
