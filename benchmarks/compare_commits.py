"""Two commits side by side in one run: same episodes, same machine, same moment.

    python benchmarks/compare_commits.py --old ffd0486 --world pybullet --disturbed --seeds 0-9
    python benchmarks/compare_commits.py --old HEAD~3 --new HEAD --spec block_stacking --seeds 0-4

For a refactor that claims to change no behaviour. Each commit is checked out into a
temporary git worktree and every episode (the tasks of ``paper_tasks.py``: the three paper
tasks and the three interaction tasks, ``--disturbed`` adding knocked-out stacking,
``--family 11x4`` a stacking family) runs once
per commit in its own process, importing that commit's ``gocmpc`` and that commit's
``benchmarks/paper_tasks.py`` world set-up. The two runs of an episode follow each other, in
alternating order, so both commits see the same load; with ``--jobs 2`` the two run at once.

Every cycle's commands (positions, velocities, angles, gripper) and events are hashed; a
pair is *identical* when the hashes agree, which is the test of "behaviour unchanged"
(frozen clock: the default). The table gives per task each commit's successes, the
identical pairs, and the mean controller cycle time of each commit with their ratio (wall
clock: the only number that may differ), and the mean and p99 of the tracker's CPU time
per cycle (the controller step's thread CPU time less the waypoint and timing solves: what
the honest clock's latency is made of, here on the same cycles for both commits and much
less sensitive to the machine's load than wall time); each run's line gives that CPU time's
p50, p99 and max. ``--new`` defaults to the working tree
as it is.
Exits 1 if any pair differs. ``--clock honest`` compares successes and latencies instead
(timing then decides each run, so runs are not expected to be identical).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from gocmpc.sweep.grid import parse_seeds

ROOT = Path(__file__).resolve().parents[1]

# Runs inside the commit's tree (sys.path[0] is its root): its gocmpc, its paper_tasks set-up.
DRIVER = r"""
import hashlib, json, os, sys
for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(v, "1")
root, world, spec, seed, disturbed, limit, clock = sys.argv[1:8]
sys.path.insert(0, root); sys.path.insert(1, os.path.join(root, "benchmarks"))
import gocmpc, paper_tasks as pt
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.spec.loader import load_spec
assert os.path.dirname(gocmpc.__file__).startswith(root), gocmpc.__file__
if spec.startswith("stacking_"):  # a stacking family, stacking_BxA
    from gocmpc.spec.families import family_spec
    b, a = (int(x) for x in spec.removeprefix("stacking_").split("x"))
    goc = compile_spec(family_spec("stacking", {"blocks": b, "arms": a}))
else:
    goc = compile_spec(load_spec(os.path.join(root, "specs", spec + ".yaml")))
h = hashlib.sha256()
# the tracker's CPU time per cycle: the thread's CPU time in Controller.step less the
# waypoint and timing solves it ran (sync planners), load-independent unlike wall time
import time
from gocmpc.mpc import controller as _c
tracker, _planning = [], [0.0]
def _timed(f, counter):
    def run(self, *a, **k):
        t = time.thread_time()
        try:
            return f(self, *a, **k)
        finally:
            counter(time.thread_time() - t)
    return run
for _name in ("_waypoints", "_timing"):
    setattr(_c.Controller, _name, _timed(getattr(_c.Controller, _name),
                                         lambda dt: _planning.__setitem__(0, _planning[0] + dt)))
_step = _c.Controller.step
def _step_timed(self, obs):
    _planning[0] = 0.0
    t = time.thread_time()
    r = _step(self, obs)
    tracker.append(time.thread_time() - t - _planning[0])
    return r
_c.Controller.step = _step_timed
def on_cycle(obs, res):
    for name in sorted(res.commands):
        c = res.commands[name]
        for a in (c.positions, c.velocities, c.angles):
            h.update(a.astype(float).tobytes())
        h.update(str(c.gripper).encode())
    h.update(repr([(e.kind, e.node) for e in res.events if e.kind != "disturbance"]).encode())
r = run_episode(goc, pt._world(world, int(seed)), seed=int(seed), planner="goc",
                time_limit=float(limit), on_cycle=on_cycle,
                extra_disturbances=pt.DISTURBANCES if disturbed == "1" else (), clock=clock,
                planners="sync" if clock == "frozen" else "process")
lat = sorted(r.latencies) or [0.0]
print(json.dumps({"success": bool(r.success), "reason": r.reason, "cycles": r.cycles,
                  "completion": r.completion_time, "path": r.path_length,
                  "cycle_mean": float(sum(r.cycle_times) / max(1, len(r.cycle_times))),
                  "latency_p99": lat[min(len(lat) - 1, int(0.99 * len(lat)))],
                  "latency_max": lat[-1], "hash": h.hexdigest(),
                  "tracker_mean": float(sum(tracker) / max(1, len(tracker))),
                  "tracker_p99": sorted(tracker)[int(0.99 * (len(tracker) - 1))] if tracker else 0.0,
                  "tracker_p50": sorted(tracker)[int(0.5 * (len(tracker) - 1))] if tracker else 0.0,
                  "tracker_max": max(tracker, default=0.0)}))
"""


def _checkout(rev: str, where: Path) -> Path:
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(where),
                    rev], check=True)
    return where


def _episode(tree: Path, world: str, spec: str, seed: int, disturbed: bool,
             limit: float, clock: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "PYTHONHASHSEED": "0"}
    out = subprocess.run([sys.executable, "-c", DRIVER, str(tree), world, spec, str(seed),
                          "1" if disturbed else "0", str(limit), clock],
                         capture_output=True, text=True, env=env, cwd=tree)
    if out.returncode != 0:
        return {"error": (out.stderr.strip().splitlines() or ["?"])[-1]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, help="git revision")
    ap.add_argument("--new", help="git revision (default: the working tree)")
    ap.add_argument("--world", default="kinematic")
    ap.add_argument("--spec", action="append", help="spec in specs/ (default: paper_tasks')")
    ap.add_argument("--family", action="append", help="stacking family BxA, e.g. 11x4")
    ap.add_argument("--disturbed", action="store_true")
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--clock", default="frozen", choices=["frozen", "honest"],
                    help="honest: the world runs on while the tracker computes (planners in "
                         "a worker process); runs then differ between commits by timing")
    ap.add_argument("--jobs", type=int, default=1, choices=[1, 2])
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import paper_tasks

    default = () if args.family else paper_tasks.PAPER + paper_tasks.INTERACTION
    tasks = [(s, False) for s in args.spec or default]
    tasks += [(f"stacking_{f}", False) for f in args.family or ()]
    if args.disturbed:
        tasks.append(("block_stacking", True))
    records = []
    with tempfile.TemporaryDirectory(prefix="gocmpc-compare-") as tmp:
        trees = {"old": _checkout(args.old, Path(tmp) / "old")}
        trees["new"] = _checkout(args.new, Path(tmp) / "new") if args.new else ROOT
        try:
            with ThreadPoolExecutor(args.jobs) as pool:
                for spec, disturbed in tasks:
                    for i, seed in enumerate(parse_seeds(args.seeds)):
                        order = ("old", "new") if i % 2 == 0 else ("new", "old")
                        futs = {k: pool.submit(_episode, trees[k], args.world, spec, seed,
                                               disturbed, args.time_limit, args.clock)
                                for k in order}
                        rec = {"spec": spec + ("_disturbed" if disturbed else ""),
                               "seed": seed} | {k: f.result() for k, f in futs.items()}
                        rec["identical"] = ("hash" in rec["old"]
                                            and rec["old"].get("hash") == rec["new"].get("hash"))
                        records.append(rec)
                        o, n = rec["old"], rec["new"]
                        print(f"{rec['spec']} seed {seed}: old {_brief(o)}, new {_brief(n)}, "
                              f"{'identical' if rec['identical'] else 'DIFFERENT'}", flush=True)
        finally:
            for tree in trees.values():
                if tree != ROOT:
                    subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                                    str(tree)], check=False)
    print(f"\nold {args.old}, new {args.new or 'working tree'}; world {args.world}, "
          f"{args.clock} clock; machine {platform.machine()}, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f} at the end; jobs {args.jobs}\n")
    print("| task | success old | success new | identical runs | mean cycle old / new (ms) "
          "| new / old | latency p99 old / new (ms) | tracker CPU mean old / new (ms) "
          "| tracker CPU p99 old / new (ms) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for spec in dict.fromkeys(r["spec"] for r in records):
        rs = [r for r in records if r["spec"] == spec]
        ok = {k: sum(bool(r[k].get("success")) for r in rs) for k in ("old", "new")}
        mean = {k: 1e3 * float(np.mean([r[k].get("cycle_mean", np.nan) for r in rs]))
                for k in ("old", "new")}
        print(f"| {spec} | {ok['old']}/{len(rs)} | {ok['new']}/{len(rs)} | "
              f"{sum(r['identical'] for r in rs)}/{len(rs)} | {mean['old']:.1f} / "
              f"{mean['new']:.1f} | {mean['new'] / mean['old']:.2f} | "
              f"{_p99(rs, 'old'):.1f} / {_p99(rs, 'new'):.1f} | "
              f"{_tracker(rs, 'old', 'tracker_mean'):.2f} / "
              f"{_tracker(rs, 'new', 'tracker_mean'):.2f} | "
              f"{_tracker(rs, 'old', 'tracker_p99'):.2f} / "
              f"{_tracker(rs, 'new', 'tracker_p99'):.2f} |")
    if args.json:
        tmp_json = args.json.with_suffix(args.json.suffix + ".part")
        tmp_json.write_text(json.dumps(records, indent=2) + "\n")
        tmp_json.replace(args.json)
    if args.clock == "honest":  # timing decides the runs: same successes is the test
        return 0 if all(bool(r["old"].get("success")) == bool(r["new"].get("success"))
                        for r in records) else 1
    return 0 if all(r["identical"] for r in records) else 1


def _p99(rows: list[dict], side: str) -> float:
    """The largest per-run latency p99 (ms) of one commit's runs."""
    return 1e3 * max((r[side].get("latency_p99", np.nan) for r in rows), default=np.nan)


def _tracker(rows: list[dict], side: str, key: str) -> float:
    """The mean over one commit's runs of a per-run tracker figure (ms); nan for a commit
    older than the figure."""
    return 1e3 * float(np.mean([r[side].get(key, np.nan) for r in rows]))


def _brief(r: dict) -> str:
    if "error" in r:
        return f"error ({r['error']})"
    return (f"{'ok' if r['success'] else 'FAIL'} {r['cycles']} cycles "
            f"{1e3 * r['cycle_mean']:.1f} ms, tracker CPU p50/p99/max "
            f"{1e3 * r['tracker_p50']:.2f}/{1e3 * r['tracker_p99']:.2f}/"
            f"{1e3 * r['tracker_max']:.2f} ms")


if __name__ == "__main__":
    sys.exit(main())
