"""``gocmpc import rekep``: writes a canonical spec atomically, prints notes, and reports a
refused construct as file:line:col with exit code 1 without writing anything."""

from __future__ import annotations

import shutil
from pathlib import Path

from typer.testing import CliRunner

from gocmpc_cli.main import app

PROGRAMS = Path(__file__).resolve().parent / "programs"
runner = CliRunner()


def run(*args: str | Path):
    return runner.invoke(app, [str(a) for a in args])


def test_import_writes_a_spec_that_fmt_accepts(tmp_path):
    out = tmp_path / "sorting.yaml"
    r = run("import", "rekep", PROGRAMS / "sorting", "-o", out, "--agents", "2")
    assert r.exit_code == 0, r.output
    assert "2 chain(s)" in r.output
    assert run("fmt", out, "--check").exit_code == 0
    assert run("validate", out).exit_code == 0
    assert "arm2" in out.read_text()


def test_import_goc_with_scene_and_ur5e(tmp_path):
    out = tmp_path / "pen.goc"
    r = run("import", "rekep", PROGRAMS / "pen_in_holder", "-o", out, "--robot", "ur5e",
            "--scene", PROGRAMS / "pen_in_holder" / "scene.yaml")
    assert r.exit_code == 0, r.output
    text = out.read_text()
    assert text.startswith("task rekep_pen_in_holder")
    assert "kind ur5e" in text and "object pen {" in text
    assert run("fmt", out, "--check").exit_code == 0
    yaml_text = run("import", "rekep", PROGRAMS / "pen_in_holder", "--format", "yaml",
                    "--scene", PROGRAMS / "pen_in_holder" / "scene.yaml").stdout
    assert yaml_text.startswith("task: rekep_pen_in_holder")


def test_refused_program_exits_1_with_location_and_writes_nothing(tmp_path):
    d = tmp_path / "bad"
    shutil.copytree(PROGRAMS / "stacking", d)
    (d / "stage3_subgoal_constraints.txt").write_text(
        "def stage3_subgoal_constraint1(end_effector, keypoints):\n"
        "    if end_effector[2] > 0.1:\n"
        "        return 1.0\n"
        "    return 0.0\n")
    out = tmp_path / "bad.yaml"
    r = run("import", "rekep", d, "-o", out)
    assert r.exit_code == 1
    assert f"{d / 'stage3_subgoal_constraints.txt'}:2:5: error: an `if` statement" in r.stderr
    assert not out.exists()


def test_bad_agent_count_is_a_usage_error(tmp_path):
    assert run("import", "rekep", PROGRAMS / "sorting", "--agents", "0").exit_code == 2
