"""One exit-code table for every command (cli/common.py), checked command by command.

0 ok, 1 the spec or an input/output file is wrong, 2 usage, 3 solver/robot/task failure or an
internal error. Each row is one invocation; none may print a traceback. Output paths follow
one rule: a regular file is replaced atomically, anything else that exists (directory, FIFO,
device) is refused before any work; run directories must be directories.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from gocmpc_cli.main import app

ROOT = Path(__file__).resolve().parents[2]
STACK = ROOT / "specs" / "block_stacking.yaml"
CLOTH = ROOT / "specs" / "cloth_folding.yaml"
LAB = ROOT / "robots" / "lab.yaml"
REKEP = ROOT / "tests" / "importers" / "programs" / "stacking"


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    broken = tmp_path / "broken.yaml"
    broken.write_text(STACK.read_text().replace("red, blue]", "red, bleu]"))
    syntax = tmp_path / "syntax.yaml"
    syntax.write_text("task: [unclosed\n")
    existing = tmp_path / "existing.txt"
    existing.write_text("keep?\n")
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(256)) * 4)
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    refused = tmp_path / "refused"
    refused.mkdir()
    (refused / "metadata.json").write_text((REKEP / "metadata.json").read_text())
    (refused / "stage1_subgoal_constraints.txt").write_text(
        "def stage1_subgoal_constraint1(end_effector, keypoints):\n    return eval('1')\n")
    return {"broken": broken, "syntax": syntax, "existing": existing, "binary": binary, "fifo": fifo,
            "dir": tmp_path, "new": tmp_path / "new.json", "refused": refused,
            "nodir": tmp_path / "missing" / "x.json"}


def _row(args: list[str], files: dict[str, Path]) -> list[str]:
    out = []
    for a in args:
        for k, v in files.items():
            a = a.replace("{" + k + "}", str(v))
        out.append(a)
    return out


KIN = ["--world", "kinematic"]
TABLE = [
    # validate
    (["validate", str(STACK)], 0),
    (["validate", "{broken}"], 1),
    (["validate", "{binary}"], 1),
    (["validate", "{fifo}"], 1),
    (["validate", "{dir}/nope.yaml"], 1),
    (["validate", str(STACK), "--bogus"], 2),
    # fmt
    (["fmt", str(STACK), "-o", "{new}.yaml"], 0),
    (["fmt", str(STACK), "-o", "{existing}.yaml"], 0),
    (["fmt", "{syntax}"], 1),
    (["fmt", str(STACK), "-o", "{fifo}"], 1),
    (["fmt", str(STACK), "--to", "xml"], 2),
    # schema
    (["schema", "-o", "{new}"], 0),
    (["schema", "-o", "{existing}"], 0),  # a regular file: replaced atomically
    (["schema", "-o", "{fifo}"], 1),
    (["schema", "-o", "/dev/null"], 1),  # never replace a device, even as root
    (["schema", "-o", "{nodir}"], 1),
    (["schema", "--bogus"], 2),
    # compile
    (["compile", str(STACK), "--emit-ir", "-o", "{new}"], 0),
    (["compile", "{broken}"], 1),
    (["compile", str(STACK), "--emit-ir", "-o", "{fifo}"], 1),
    (["compile", str(STACK), "-o", "{new}"], 2),
    # graph render
    (["graph", "render", str(STACK), "-o", "{dir}/g.dot"], 0),
    (["graph", "render", "{broken}", "-o", "{dir}/g.dot"], 1),
    (["graph", "render", str(STACK), "-o", "{fifo}"], 1),
    (["graph", "render", str(STACK), "--format", "gif"], 2),
    # run
    (["run", str(CLOTH), *KIN, "--out", "{dir}/run", "--quiet"], 0),
    (["run", "{broken}", *KIN, "--out", "{dir}/run"], 1),
    (["run", str(STACK), *KIN, "--out", "{existing}"], 1),
    (["run", str(STACK), *KIN, "--out", "{fifo}"], 1),
    (["run", str(STACK), *KIN, "--seed", "-1"], 2),
    (["run", str(STACK), *KIN, "--seed", str(2**32)], 2),
    (["run", str(STACK), *KIN, "--time-limit", "0"], 2),
    (["run", str(STACK), *KIN, "--time-limit", "-1"], 2),
    (["run", str(STACK), *KIN, "--time-limit", "nan"], 2),
    (["run", str(STACK), *KIN, "--time-limit", "inf"], 2),
    (["run", str(STACK), *KIN, "--planner", "foo"], 2),
    (["run", str(STACK), "--world", "foo"], 2),
    (["run", str(STACK), *KIN, "--time-limit", "0.2", "--out", "{dir}/short", "--quiet"], 3),
    # bench
    (["bench", str(CLOTH), *KIN, "--seeds", "0", "--json", "{new}"], 0),
    (["bench", "{broken}", *KIN, "--seeds", "0"], 1),
    (["bench", str(STACK), *KIN, "--seeds", "0", "--json", "{fifo}"], 1),
    (["bench", str(STACK), *KIN, "--seeds", "5-2"], 2),
    (["bench", str(STACK), *KIN, "--seeds", "1-"], 2),
    (["bench", str(STACK), *KIN, "--seeds", "-3"], 2),
    (["bench", str(STACK), *KIN, "--seeds", "0-99999999999999"], 2),
    (["bench", str(STACK), *KIN, "--seeds", "0-200000"], 2),
    (["bench", str(STACK), *KIN, "--seeds", "a"], 2),
    (["bench", str(STACK), *KIN, "--planner", "foo"], 2),
    (["bench", str(STACK), "--world", "ur5e"], 2),
    (["bench", str(STACK), "--world", "foo"], 2),
    (["bench", str(STACK), *KIN, "--time-limit", "-1"], 2),
    (["bench", str(STACK), *KIN, "--time-limit", "nan"], 2),
    # check-robots (fake arms)
    (["check-robots", str(LAB)], 0),
    (["check-robots", "{binary}"], 1),
    (["check-robots", "{fifo}"], 1),
    (["check-robots", "{dir}/nope.yaml"], 1),
    (["check-robots", str(LAB), "--bogus"], 2),
    # import rekep
    (["import", "rekep", str(REKEP), "-o", "{dir}/imported.yaml"], 0),
    (["import", "rekep", "{refused}"], 1),
    (["import", "rekep", str(REKEP), "-o", "{fifo}"], 1),
    (["import", "rekep", str(REKEP), "--agents", "0"], 2),
]


@pytest.mark.parametrize("args, code", TABLE, ids=[" ".join(a[:1] + a[2:]).replace(str(ROOT), "")
                                                   [:70] for a, _ in TABLE])
def test_exit_code(args, code, files, monkeypatch):
    monkeypatch.setenv("GOCMPC_FAKE_RTDE", "1")
    r = CliRunner().invoke(app, _row(args, files))
    assert r.exit_code == code, r.output
    assert "Traceback" not in r.output and "internal error" not in r.output
    if code == 1 and "{fifo}" in " ".join(args):
        assert files["fifo"].is_fifo()  # refused, not replaced by a regular file


def test_an_existing_output_file_is_replaced_whole(files):
    r = CliRunner().invoke(app, ["schema", "-o", str(files["existing"])])
    assert r.exit_code == 0, r.output
    assert json.loads(files["existing"].read_text())["title"]
    assert not [p for p in files["dir"].iterdir() if p.name.startswith(".existing")]


def test_refused_output_leaves_no_half_written_file(files):
    r = CliRunner().invoke(app, ["bench", str(STACK), *KIN, "--seeds", "0", "--json",
                                 str(files["nodir"])])
    assert r.exit_code == 1 and "does not exist" in r.output
    assert not files["nodir"].parent.exists()
