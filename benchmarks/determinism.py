"""Reproducibility: every seed of every paper task, run twice in two processes at once.

    python benchmarks/determinism.py --seeds 0-9 --json determinism.json

Each (task, planner, seed) runs as two ``gocmpc run --world kinematic`` processes side by
side, with different PYTHONHASHSEEDs; their ``log.jsonl`` files must be equal byte for byte
(``timing.jsonl``, the wall-clock side, is not compared). Prints one line per run pair and a
table; exits 1 if any pair differs, naming the first differing cycle.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from gocmpc.sweep.grid import parse_seeds

ROOT = Path(__file__).resolve().parents[1]
CASES = [("block_stacking", "goc"), ("pick_and_pour", "goc"), ("pick_and_pour", "sequence"),
         ("cloth_folding", "goc")]


def pair(spec: str, planner: str, seed: int, world: str, work: Path) -> dict:
    procs = []
    for name, hashseed in (("a", "1"), ("b", "2")):
        env = {**os.environ, "PYTHONHASHSEED": hashseed}
        procs.append(subprocess.Popen(
            [sys.executable, "-c", "from gocmpc_cli.main import app; app()", "run",
             str(ROOT / "specs" / f"{spec}.yaml"), "--world", world, "--planner", planner,
             "--seed", str(seed), "--clock", "frozen", "--out", str(work / name), "--quiet"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT))
    codes = [p.wait() for p in procs]
    a, b = ((work / n / "log.jsonl").read_bytes() for n in ("a", "b"))
    first = None
    if a != b:
        first = next((i for i, (x, y) in enumerate(zip(a.split(b"\n"), b.split(b"\n"), strict=False)) if x != y),
                     min(a.count(b"\n"), b.count(b"\n")))
    summary = json.loads((work / "a" / "summary.json").read_text())
    return {"spec": spec, "planner": planner, "seed": seed, "identical": a == b,
            "first_differing_cycle": first, "cycles": a.count(b"\n"), "exit_codes": codes,
            "success": summary.get("success")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--world", default="kinematic")
    ap.add_argument("--case", action="append", default=None,
                    help="spec:planner (default: all four), repeatable")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    cases = [tuple(c.split(":")) for c in args.case] if args.case else CASES
    rows = []
    start = time.time()
    for spec, planner in cases:
        for seed in parse_seeds(args.seeds):
            with tempfile.TemporaryDirectory(prefix="gocmpc-det-") as d:
                row = pair(spec, planner, seed, args.world, Path(d))
            rows.append(row)
            print(f"{spec:15} {planner:9} seed {seed}: "
                  f"{'identical' if row['identical'] else 'DIFFERENT at cycle ' + str(row['first_differing_cycle'])}"
                  f" ({row['cycles']} cycles, success {row['success']})", flush=True)
    same = sum(r["identical"] for r in rows)
    print(f"\n{same} of {len(rows)} run pairs identical byte for byte "
          f"({time.time() - start:.0f} s, load {os.getloadavg()[0]:.1f})")
    if args.json is not None:
        args.json.write_text(json.dumps({"rows": rows, "identical": same, "pairs": len(rows),
                                         "load_average_end": os.getloadavg()}, indent=2) + "\n")
    return 0 if same == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
