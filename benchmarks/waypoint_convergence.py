"""How often the waypoint NLP (IPOPT) does not converge: one kinematic episode per spec or
ReKep program (frozen clock), every waypoint solve's status counted.

    python benchmarks/waypoint_convergence.py                 # specs/, specs/examples/, the
                                                              # ReKep test programs
    python benchmarks/waypoint_convergence.py specs/examples/two_pours.yaml --seed 3

A solve "not converged" stopped at its iteration cap or was accepted as solved-inaccurate
(within the feasibility tolerance, but at the cap). Each one costs a planner spike and, if
the next cycle retries cold, another; a task that keeps them up can stall. Prints one line
per task: success, completion, solves, their statuses, the most iterations one took, and
the relation the failed ones violated most often. Counts, not times: load does not change
them.
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.importers.rekep import import_rekep
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.runner import run_episode
from gocmpc.solvers import waypoints
from gocmpc.spec.loader import load_spec

ROOT = Path(__file__).resolve().parents[1]


def _goc(path: Path):
    if path.is_dir():  # a ReKep program
        scene = path / "scene.yaml"
        return compile_spec(import_rekep(path, scene=scene if scene.exists() else None,
                                         robot="ur5e").spec)
    return compile_spec(load_spec(path))


def _targets(given: list[str]) -> list[Path]:
    if given:
        return [Path(p) for p in given]
    specs = sorted((ROOT / "specs").glob("*.yaml")) + sorted((ROOT / "specs").glob("*.goc"))
    examples = sorted((ROOT / "specs" / "examples").glob("*.yaml")) + \
        sorted((ROOT / "specs" / "examples").glob("*.goc"))
    programs = sorted(p for p in (ROOT / "tests" / "importers" / "programs").iterdir()
                      if p.is_dir())
    return specs + examples + programs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="*", help="specs or ReKep program directories")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-limit", type=float, default=40.0)
    args = ap.parse_args()
    solve = waypoints.WaypointSolver.solve
    record: list[tuple[str, int, str]] = []

    def counted(self, *a, **kw):
        result = solve(self, *a, **kw)
        if not kw.get("relax_reach"):  # the ranking solves without reach are not the plan
            record.append((result.status.name, result.iterations, result.worst))
        return result

    waypoints.WaypointSolver.solve = counted
    for path in _targets(args.paths):
        record.clear()
        episode = run_episode(_goc(path), KinematicWorld(), seed=args.seed,
                              time_limit=args.time_limit)
        statuses = collections.Counter(s for s, _, _ in record)
        failed = collections.Counter(w for s, _, w in record
                                     if s in ("MAX_ITER", "SOLVED_INACCURATE") and w)
        worst = failed.most_common(1)[0][0][:100] if failed else ""
        print(f"{path.name:28s} success {episode.success!s:5s} done {episode.completion_time:5.1f} s"
              f"  solves {len(record):4d} {dict(statuses)}  most iterations "
              f"{max((i for _, i, _ in record), default=0)}  {worst}", flush=True)


if __name__ == "__main__":
    main()
