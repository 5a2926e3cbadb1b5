"""Noisy, dropping and occluding trackers: success and completion with and without the
keypoint estimator (gocmpc/mpc/estimation.py).

    python benchmarks/robustness.py --world pybullet --spec block_stacking --seeds 0-9
    python benchmarks/robustness.py --world kinematic --conditions noise10 --estimation off

Conditions degrade what the controller sees (never what the run is judged on):
``clean``; ``noise5``/``noise10``/``noise20``: Gaussian noise of 5 / 10 / 20 mm per axis on
every keypoint; ``dropout10``/``dropout30``: each keypoint missing from an observation with
that probability; ``occlude2``: a keypoint that becomes attached to a gripper is hidden for the
next 2 s (the carried block, as a camera looking past the gripper sees it). Prints one
markdown row per (condition, estimation): successes, mean completion time of the successes,
and that relative to clean.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Any

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from gocmpc.backends import registry  # noqa: E402
from gocmpc.backends.registry import BackendOptions  # noqa: E402
from gocmpc.ir.compile import compile_spec  # noqa: E402
from gocmpc.ir.settings import EstimatorSettings  # noqa: E402
from gocmpc.mpc import controller as controller_module  # noqa: E402
from gocmpc.mpc.interface import Observation, SimulatedBackend  # noqa: E402
from gocmpc.mpc.runner import run_episode  # noqa: E402
from gocmpc.spec.loader import load_spec  # noqa: E402
from gocmpc.sweep.grid import parse_seeds  # noqa: E402

SPECS = Path(__file__).resolve().parents[1] / "specs"
CONDITIONS = {"clean": {}, "noise5": {"noise": 0.005}, "noise10": {"noise": 0.01},
              "noise20": {"noise": 0.02},
              "dropout10": {"dropout": 0.1}, "dropout30": {"dropout": 0.3},
              "occlude2": {"occlude": 2.0}}


class Degraded:
    """A backend whose observations are degraded; everything else passes through."""

    def __init__(self, backend: Any, seed: int, noise: float = 0.0, dropout: float = 0.0,
                 occlude: float = 0.0):
        self._b = backend
        self._rng = np.random.default_rng(10_000 + seed)
        self.noise, self.dropout, self.occlude = noise, dropout, occlude
        self._hidden_until: dict[str, float] = {}
        self._was_attached: set[str] = set()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._b, name)

    def _degrade(self, obs: Observation) -> Observation:
        kps = {}
        attached = set(obs.attached)
        for k in sorted(attached - self._was_attached):
            self._hidden_until[k] = obs.time + self.occlude
        self._was_attached = attached
        for k, v in obs.keypoints.items():
            if self.occlude and obs.time < self._hidden_until.get(k, -1.0):
                continue
            if self.dropout and self._rng.random() < self.dropout:
                continue
            kps[k] = v + self._rng.normal(0.0, self.noise, 3) if self.noise else v
        return dataclasses.replace(obs, keypoints=kps)

    def start(self, scene: Any) -> Observation:
        return self._degrade(self._b.start(scene))

    def observe(self) -> Observation:
        return self._degrade(self._b.observe())

    def settle(self) -> Observation:
        """What the run is judged on: the world's own settled state, or (a world without
        ``settle``, the kinematic one) its observation as it is, never the degraded one."""
        settle = getattr(self._b, "settle", None)
        return settle() if settle is not None else self._b.observe()


class DegradedSimulator(Degraded):
    """:class:`Degraded` over a :class:`~gocmpc.mpc.interface.SimulatedBackend`: the
    capabilities are spelled out, since protocol checks do not see ``__getattr__``."""

    def settle(self) -> Observation:
        return self._b.settle()

    def at_rest(self) -> bool:
        return self._b.at_rest()

    def physical_failure(self) -> str | None:
        return self._b.physical_failure()


def degraded(inner: Any, seed: int, **condition: float) -> Degraded:
    """``inner`` with degraded observations, keeping what it can do."""
    cls = DegradedSimulator if isinstance(inner, SimulatedBackend) else Degraded
    return cls(inner, seed, **condition)


def backend(world: str, seed: int) -> Any:
    return registry.create(world, BackendOptions(seed=seed))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--world", default="kinematic", choices=registry.names(hardware=False))
    ap.add_argument("--spec", action="append", default=None)
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--conditions", default=",".join(CONDITIONS))
    ap.add_argument("--estimation", default="on,off")
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--free-gain", type=float, default=EstimatorSettings().free_gain,
                    help="the estimator's free_gain (1: free keypoints taken as seen)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    rows: list[dict[str, Any]] = []
    default_init = controller_module.Controller.__init__
    for spec_name in args.spec or ["block_stacking"]:
        goc = compile_spec(load_spec(SPECS / f"{spec_name}.yaml"))
        for est in args.estimation.split(","):
            settings = EstimatorSettings(free_gain=args.free_gain) if est == "on" else None

            def init(self, goc, planner=None, *a, _s=settings, _d=default_init, **kw):
                kw.setdefault("estimation", _s)
                _d(self, goc, planner, *a, **kw)

            controller_module.Controller.__init__ = init  # run_episode builds its own
            for cond in args.conditions.split(","):
                results = []
                for seed in parse_seeds(args.seeds):
                    start = time.time()
                    b = degraded(backend(args.world, seed), seed, **CONDITIONS[cond])
                    r = run_episode(goc, b, seed=seed, time_limit=args.time_limit)
                    results.append({"seed": seed, "success": r.success,
                                    "completion_s": r.completion_time, "reason": r.reason,
                                    "wall_s": round(time.time() - start, 1)})
                    print(f"{spec_name} {cond} estimation {est} seed {seed}: "
                          f"{'ok' if r.success else 'FAIL (' + r.reason + ')'} "
                          f"{r.completion_time:.1f} s", flush=True)
                ok = [x["completion_s"] for x in results if x["success"]]
                rows.append({"spec": spec_name, "condition": cond, "estimation": est,
                             "success": len(ok), "runs": len(results),
                             "completion_mean_s": float(np.mean(ok)) if ok else None,
                             "trials": results})
    controller_module.Controller.__init__ = default_init
    clean = {(r["spec"], r["estimation"]): r["completion_mean_s"] for r in rows
             if r["condition"] == "clean"}
    print("\n| task | condition | estimation | success | completion (s) | vs clean |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        c = clean.get((r["spec"], r["estimation"]))
        rel = f"{r['completion_mean_s'] / c - 1:+.0%}" if c and r["completion_mean_s"] else "-"
        comp = f"{r['completion_mean_s']:.1f}" if r["completion_mean_s"] else "-"
        print(f"| {r['spec']} | {r['condition']} | {r['estimation']} | "
              f"{r['success']}/{r['runs']} | {comp} | {rel} |")
    if args.json is not None:
        args.json.write_text(json.dumps({"world": args.world, "rows": rows,
                                         "load_average": os.getloadavg()}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
