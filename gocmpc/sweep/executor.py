"""Run trials one after another (``serial``, the default, no Ray needed) or as Ray tasks.

Every trial runs in a fresh process of its own, with single-threaded BLAS and a fixed
``PYTHONHASHSEED`` (the iteration order of sets of node names), so that a trial that leaks
memory, crashes the interpreter or leaves a simulator connection open cannot touch the next
one, and ``serial`` and ``ray`` run trials under the same conditions. A trial's result
does not depend on its process: proxsuite's portable build and plan-ordered assignments
(docs/robustness.md, "Reproducible runs") make two processes' logs of one seed identical, so
serial and Ray records agree to 1e-9 m (``tests/sweep/test_sweep.py``,
``benchmarks/compare_sweeps.py``). ``inline`` runs trials in this process, for debugging.

``serial``: one child process per trial (``python -m gocmpc.sweep.worker``). ``ray``: every
trial is a task with ``max_calls=1``; without an address Ray starts locally with ``workers``
CPUs, with one it joins that cluster, whose nodes must have gocmpc installed. Results are
handed to ``on_result`` as they finish; the returned list is in trial order either way.
"""

from __future__ import annotations

import json
import logging
import os
import pickle
import subprocess
import sys
from collections.abc import Callable, Sequence
from typing import Any

from gocmpc.errors import SweepError
from gocmpc.sweep.trial import SINGLE_THREADED, Trial, failed_record, run_trial
from gocmpc.sweep.worker import MARKER

EXECUTORS = ("serial", "ray", "inline")
#: the environment of every trial's process (see the module docstring)
TRIAL_ENV = {**SINGLE_THREADED, "PYTHONHASHSEED": "0", "RAY_USAGE_STATS_ENABLED": "0"}
Record = dict[str, Any]


def run_trials(trials: Sequence[Trial], executor: str = "serial", address: str | None = None,
               workers: int | None = None,
               on_result: Callable[[Record], None] | None = None) -> list[Record]:
    """Run every trial; ``on_result`` gets each record as it arrives (for progress bars).

    Returns the records in the order of ``trials``. Raises SweepError for an unknown
    executor or when Ray is asked for but not installed or cannot start."""
    if executor in ("serial", "inline"):
        run = run_trial if executor == "inline" else _run_child
        out = []
        for t in trials:
            rec = run(t)
            out.append(rec)
            if on_result is not None:
                on_result(rec)
        return out
    if executor == "ray":
        return _run_ray(trials, address, workers, on_result)
    raise SweepError(f"unknown executor '{executor}' (executors: {', '.join(EXECUTORS)})")


def _run_child(trial: Trial) -> Record:
    """Run ``trial`` in a fresh Python process; a child that dies is a failed record."""
    env = {**os.environ, **TRIAL_ENV}
    try:
        done = subprocess.run([sys.executable, "-m", "gocmpc.sweep.worker"],
                              input=pickle.dumps(trial), capture_output=True, env=env,
                              check=False)
    except OSError as e:
        return failed_record(trial, f"cannot start a worker process: {e}")
    lines = [line for line in done.stdout.decode(errors="replace").splitlines()
             if line.startswith(MARKER)]
    if done.returncode == 0 and lines:
        try:
            return json.loads(lines[-1][len(MARKER):])
        except json.JSONDecodeError:
            pass
    tail = done.stderr.decode(errors="replace").strip().splitlines()
    why = tail[-1] if tail else "no output"
    return failed_record(trial, f"worker process exited with code {done.returncode}: {why}")


def _run_ray(trials: Sequence[Trial], address: str | None, workers: int | None,
             on_result: Callable[[Record], None] | None) -> list[Record]:
    try:
        import ray
    except ImportError:
        raise SweepError("the ray executor needs Ray: pip install 'gocmpc[ray]'") from None
    # no usage reports from a sandbox or a lab machine
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    env = TRIAL_ENV
    started = not ray.is_initialized()
    if started:
        options: dict[str, Any] = {"runtime_env": {"env_vars": env}, "log_to_driver": False,
                                   "include_dashboard": False,
                                   "logging_level": logging.WARNING}
        if address is None:
            options["num_cpus"] = workers or os.cpu_count() or 1
        try:
            ray.init(address=address, **options)
        except Exception as e:  # noqa: BLE001 - Ray raises many kinds; the user needs one line
            where = f"at '{address}'" if address else "locally"
            raise SweepError(f"cannot start Ray {where}: {type(e).__name__}: {e}") from None
    try:
        task = ray.remote(num_cpus=1, max_calls=1, max_retries=0)(run_trial)
        refs = {task.remote(t): t for t in trials}
        results: dict[int, Record] = {}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                trial = refs[ref]
                try:
                    rec = ray.get(ref)
                except Exception as e:  # noqa: BLE001 - a dead worker is a failed trial
                    rec = failed_record(trial, f"worker failed: {type(e).__name__}: "
                                               f"{str(e).splitlines()[0] if str(e) else ''}")
                results[trial.index] = rec
                if on_result is not None:
                    on_result(rec)
        return [results[t.index] for t in trials]
    finally:
        if started:
            ray.shutdown()
