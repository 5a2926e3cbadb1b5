"""The paper's scalability table beside ours, as Markdown, from a sweep's JSON records:

    gocmpc sweep benchmarks/scalability.yaml --json scalability-serial.json
    python benchmarks/scalability_table.py scalability-serial.json [more.json ...]

One row per (blocks, arms) of the paper's Table (tab:scalability): its success, average
cycle time (s) and path length (m), then ours from the records: success, the mean cycle
time (ms, mean ± std over seeds of each trial's mean), the 99th-percentile command latency
(ms, mean over seeds; on the frozen clock a cycle's own compute time), the path length (m,
mean ± std over successful trials, as the paper) and the mean completion time (simulated s).
Several files are read as one sweep (seeds run in parts). A size the records do not hold
is printed with "-" (the family cannot build 11 blocks for 2 arms:
benchmarks/scalability.yaml).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

#: (blocks, arms) -> success, average time (s) mean ± std, length (m) mean ± std, from
#: /work/shared/paper/goc-mpc-paper.tex, Table tab:scalability (5 trials each)
PAPER = {
    (5, 2): ("5/5", "0.319 ± 0.055", "10.95 ± 1.35"),
    (8, 2): ("5/5", "0.976 ± 0.196", "18.53 ± 3.83"),
    (11, 2): ("4/5", "2.462 ± 0.516", "27.532 ± 4.445"),
    (5, 3): ("5/5", "0.365 ± 0.103", "12.19 ± 1.14"),
    (8, 3): ("4/5", "1.23 ± 0.363", "21.50 ± 4.11"),
    (11, 3): ("4/5", "2.650 ± 1.051", "30.570 ± 3.783"),
    (5, 4): ("5/5", "0.513 ± 0.184", "14.22 ± 1.27"),
    (8, 4): ("4/5", "1.43 ± 0.243", "22.70 ± 2.57"),
    (11, 4): ("5/5", "3.594 ± 1.052", "33.480 ± 3.998"),
}


def _mean_std(values: list[float], scale: float = 1.0, digits: int = 0) -> str:
    if not values:
        return "-"
    v = np.asarray(values, float) * scale
    return f"{v.mean():.{digits}f} ± {v.std():.{digits}f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("records", type=Path, nargs="+", help="sweeps' --json output")
    args = ap.parse_args()
    records = [r for path in args.records for r in json.loads(path.read_text())]
    by_size: dict[tuple[int, int], list[dict]] = {}
    for r in records:
        params = r.get("params") or {}
        if "blocks" in params and "arms" in params:
            by_size.setdefault((params["blocks"], params["arms"]), []).append(r)
    print("| (blocks, arms) | paper: success | paper: avg. time (s) | paper: length (m) "
          "| success | mean cycle (ms) | latency p99 (ms) | length (m) | done (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for size, (p_ok, p_time, p_len) in PAPER.items():
        rs = by_size.get(size, [])
        ran = [r for r in rs if r.get("error") is None]
        ok = [r for r in rs if r["success"]]
        p99 = [r["latency_p99_s"] for r in ran if r.get("latency_p99_s") is not None]
        ours = ["-"] * 5 if not rs else [
            f"{len(ok)}/{len(rs)}",
            _mean_std([r["cycle_mean_s"] for r in ran], 1e3),
            f"{1e3 * float(np.mean(p99)):.0f}" if p99 else "-",
            _mean_std([r["path_length_m"] for r in ok], digits=2),
            f"{np.mean([r['completion_time_s'] for r in ok]):.1f}" if ok else "-"]
        print(f"| ({size[0]}, {size[1]}) | {p_ok} | {p_time} | {p_len} | " + " | ".join(ours)
              + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
