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


#: each process runs the cases one after the other (importing the tool once: a third of a
#: short run's cost), so the second process's cases run beside the first's
_DRIVER = """
import sys
from gocmpc_cli.main import app
out, cases = sys.argv[1], sys.argv[2:]
for case in cases:
    spec, planner, limit = case.split(":")
    code = app(["run", spec, "--world", "kinematic", "--planner", planner, "--seed", "1",
                "--clock", "frozen", "--time-limit", limit, "--out",
                f"{out}/{spec.rsplit('/', 1)[-1]}-{planner}", "--quiet"],
               standalone_mode=False)
    if code not in (None, 0, 3):  # 3: the time limit came first
        sys.exit(f"{case}: exit {code}")
"""


def _run(out: Path, hashseed: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONHASHSEED": hashseed}
    env.pop("GOCMPC_PROXSUITE", None)
    cases = [f"{ROOT / 'specs' / spec}.yaml:{planner}:{limit}" for spec, planner, limit in CASES]
    return subprocess.Popen([sys.executable, "-c", _DRIVER, str(out), *cases], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


@pytest.mark.slow
def test_same_seed_same_log_in_two_processes(tmp_path):
    procs = [_run(tmp_path / name, seed) for name, seed in (("a", "1"), ("b", "2"))]
    for p in procs:
        out, _ = p.communicate(timeout=600)
        assert p.returncode == 0, out.decode()
    for spec, planner, _ in CASES:
        run = f"{spec}.yaml-{planner}"
        a, b = ((tmp_path / n / run / "log.jsonl").read_bytes() for n in ("a", "b"))
        assert a.count(b"\n") > 20, run  # enough cycles to have diverged before the fix
        assert a == b, run
        # the wall-clock side differs (it measures this run), and is kept apart
        assert (tmp_path / "a" / run / "timing.jsonl").read_bytes() != (
            tmp_path / "b" / run / "timing.jsonl").read_bytes()
