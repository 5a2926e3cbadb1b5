"""Two processes, one seed, the same ``log.jsonl`` byte for byte: one task per family.

The processes get different PYTHONHASHSEEDs (set and dict orders of strings differ) and run
at the same time (different heap layouts); kinematic world, short time limits. Before
issue 16 pick-and-pour diverged at cycle 9 by one bit in a commanded position: proxsuite's
AVX2 build rounds differently depending on where its buffers land (gocmpc/solvers/portable.py).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

CASES = [
    ("block_stacking", "goc", "2"),
    ("pick_and_pour", "goc", "2"),
    ("pick_and_pour", "sequence", "2"),
    ("cloth_folding", "goc", "2"),
]


def _run(spec: str, planner: str, limit: str, out: Path, hashseed: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONHASHSEED": hashseed}
    env.pop("GOCMPC_PROXSUITE", None)
    code = "from gocmpc_cli.main import app; app()"
    return subprocess.Popen(
        [sys.executable, "-c", code, "run", str(ROOT / "specs" / f"{spec}.yaml"), "--world",
         "kinematic", "--planner", planner, "--seed", "1", "--clock", "frozen", "--time-limit",
         limit, "--out",
         str(out), "--quiet"], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


@pytest.mark.slow
@pytest.mark.parametrize("spec, planner, limit", CASES, ids=[f"{s}-{p}" for s, p, _ in CASES])
def test_same_seed_same_log_in_two_processes(tmp_path, spec, planner, limit):
    procs = [_run(spec, planner, limit, tmp_path / name, seed)
             for name, seed in (("a", "1"), ("b", "2"))]
    for p in procs:
        out, _ = p.communicate(timeout=300)
        assert p.returncode in (0, 3), out.decode()  # 3: the time limit came first
    a, b = ((tmp_path / n / "log.jsonl").read_bytes() for n in ("a", "b"))
    assert a.count(b"\n") > 20  # enough cycles to have diverged before the fix
    assert a == b
    # the wall-clock side differs (it measures this run), and is kept apart
    assert (tmp_path / "a" / "timing.jsonl").read_bytes() != (tmp_path / "b" / "timing.jsonl"
                                                               ).read_bytes()
