"""Trace a pick-and-pour in PyBullet under a degraded tracker: per cycle, the spout's offset
from the target's rim and the cup's tilt as the world has them and as the controller
estimates them, the pouring tool's pose and its tip waypoint; then a summary of the meet and
tip stages (the second half of the tip, where the liquid runs).

    python benchmarks/pour_trace.py --seed 4 --noise 0.01
    python benchmarks/pour_trace.py --seed 4 --noise 0.01 --true-target-cage

``--true-target-cage`` places the target cup's collision capsules from its true keypoints
instead of the controller's estimates (does the noisy cage push the held cup aside?).
``--json FILE`` writes every cycle. A diagnostic (docs/robustness.md); it changes nothing
in the library.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from robustness import SPECS, DegradedSimulator, backend  # benchmarks/, beside this script

from gocmpc.ir.compile import compile_spec
from gocmpc.mpc import controller as controller_module
from gocmpc.mpc.runner import run_episode
from gocmpc.problem import collision
from gocmpc.spec.loader import load_spec

SPOUT = 0.33  # the spout point rim + 0.33 (rim - base), as specs/pick_and_pour.yaml


def spout(k: dict[str, np.ndarray]) -> np.ndarray:
    """(3,) the spout point less the target's rim, m."""
    return k["cup.rim"] + SPOUT * (k["cup.rim"] - k["cup.base"]) - k["target.rim"]


def tilt(k: dict[str, np.ndarray], cup: str = "cup") -> float:
    """Angle of ``cup``'s axis rim - base from vertical, rad."""
    v = k[f"{cup}.rim"] - k[f"{cup}.base"]
    return float(np.arccos(np.clip(v[2] / np.linalg.norm(v), -1.0, 1.0)))


class Traced(DegradedSimulator):
    """Keeps the world's own (undegraded) latest observation beside the degraded one."""

    truth: Any = None

    def _degrade(self, obs):
        self.truth = obs
        return super()._degrade(obs)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spec", type=Path, default=SPECS / "pick_and_pour.yaml")
    ap.add_argument("--seed", type=int, default=4)
    ap.add_argument("--noise", type=float, default=0.01, help="m per axis")
    ap.add_argument("--pourer", default="left")
    ap.add_argument("--time-limit", type=float, default=30.0)
    ap.add_argument("--true-target-cage", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    goc = compile_spec(load_spec(args.spec))
    world = Traced(backend("pybullet", args.seed), args.seed, noise=args.noise)
    made: list[Any] = []
    default_init = controller_module.Controller.__init__
    default_obstacles = collision.CollisionModel.obstacles

    def init(self, *a, **kw):
        default_init(self, *a, **kw)
        made.append(self)

    def obstacles(self, keypoints, carried):
        if args.true_target_cage and world.truth is not None:
            keypoints = {**keypoints, **{k: v for k, v in world.truth.keypoints.items()
                                         if k.startswith("target.")}}
        return default_obstacles(self, keypoints, carried)

    cycles: list[dict[str, Any]] = []
    need = ("cup.rim", "cup.base", "target.rim", "target.base")

    def on_cycle(obs, res):
        c, true = made[-1], world.truth.keypoints
        if not all(k in c.keypoints for k in need):
            return
        stage = next((n for n in ("pour.meet", "pour.tip", "pour.upright")
                      if n in res.remaining), None)
        wp = c._last_wp.waypoints.get(("pour.tip", args.pourer)) if c._last_wp else None
        cycles.append({
            "t": round(obs.time, 3), "stage": stage,
            "spout_true_cm": (100 * spout(true)).round(2).tolist(),
            "spout_est_cm": (100 * spout(c.keypoints)).round(2).tolist(),
            "tilt_true": round(tilt(true), 4), "tilt_est": round(tilt(c.keypoints), 4),
            "target_tilt_est": round(tilt(c.keypoints, "target"), 4),
            "tool": np.round(obs.agents[args.pourer].position, 4).tolist(),
            "tool_angles": np.round(obs.agents[args.pourer].angles, 4).tolist(),
            "tip_waypoint": None if wp is None else np.round(wp, 4).tolist()})

    controller_module.Controller.__init__ = init
    collision.CollisionModel.obstacles = obstacles
    try:
        r = run_episode(goc, world, seed=args.seed, time_limit=args.time_limit,
                        on_cycle=on_cycle)
    finally:
        controller_module.Controller.__init__ = default_init
        collision.CollisionModel.obstacles = default_obstacles
    print(f"seed {args.seed}, noise {args.noise * 1000:g} mm: "
          f"{'success' if r.success else 'FAIL (' + r.reason + ')'}, {r.completion_time:.2f} s")
    for stage in ("pour.meet", "pour.tip"):
        rows = [x for x in cycles if x["stage"] == stage]
        if not rows:
            continue
        rows = rows[len(rows) // 2:] if stage == "pour.tip" else rows[-1:]
        mean = {k: np.mean([x[k] for x in rows], axis=0).round(3).tolist()
                for k in ("spout_true_cm", "spout_est_cm", "tilt_true", "tilt_est",
                          "target_tilt_est", "tool")}
        print(f"  {stage} ({'second half, mean' if stage == 'pour.tip' else 'last cycle'}): "
              f"spout true {mean['spout_true_cm']} cm, estimated {mean['spout_est_cm']} cm; "
              f"tilt true {mean['tilt_true']:.3f}, estimated {mean['tilt_est']:.3f} rad; "
              f"target's estimated tilt {mean['target_tilt_est']:.3f} rad; tool "
              f"{mean['tool']} m at angles {rows[-1]['tool_angles']}, tip waypoint "
              f"{rows[-1]['tip_waypoint']}")
    if args.json is not None:
        args.json.write_text(json.dumps(cycles) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
