"""The slow planners beside the tracker: a :class:`PlannerWorker` in a thread or a process.

A worker holds its own :class:`~gocmpc.mpc.controller.Controller` (its own NLPs, QP and warm
starts) and answers one :class:`~gocmpc.mpc.controller.PlanRequest` at a time with a
:class:`~gocmpc.mpc.controller.Plan`; the tracker sends the next request when the answer is
in, so every pass plans from a fresh observation. Requests and plans are plain data over a
``multiprocessing`` pipe, in both kinds:

* ``"process"`` (the default for runs): a fresh interpreter (``python -c``, handed one end
  of a socket pair; not ``multiprocessing``'s spawn, which re-runs the caller's main script
  and so breaks every script without a ``__main__`` guard). CasADi/IPOPT releases the GIL while
  it solves but proxsuite does not, and the planners' Python (assignment ranking, building
  the timing problem) holds it too (``benchmarks/gil_release.py`` measures this), so in a
  thread they would delay the tracker and the UR5e servo threads by whole solves;
* ``"thread"``: the same loop in a thread of this process (quick to start; tests).

The worker ignores SIGINT (a Ctrl-C at the terminal reaches the whole process group; the
tracker's process decides), and :meth:`PlannerWorker.close` ends a process at once, in the
middle of a solve if need be.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import multiprocessing.connection
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable
from typing import Any, Literal

from gocmpc.errors import SolverError
from gocmpc.ir.goc import Goc
from gocmpc.mpc.controller import Controller, Plan, PlanRequest

WorkerKind = Literal["thread", "process"]


def _serve(conn: Any, goc: Goc, planner: str | None, hook: Callable[[], None] | None,
           in_process: bool) -> None:
    """The worker loop: ("prepare" | "plan", request) in, ("plan", Plan) or ("error", text)
    out, until ("quit",) or the pipe closes."""
    del in_process  # the same loop either way
    controller = Controller(goc, planner, plan_hook=hook)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg[0] == "quit":
            return
        kind, request = msg
        try:
            if kind == "prepare":
                controller.prepare(request.obs)
                # what prepare chose stands unless the tracker already knows better
                request = dataclasses.replace(
                    request, assignment={**controller.assignment, **request.assignment})
            plan = controller.plan(request)
            plan = dataclasses.replace(plan, finished=time.monotonic())
            reply: tuple = ("plan", plan)
        except Exception as e:  # noqa: BLE001 - reported to the tracker, which raises it
            reply = ("error", f"{type(e).__name__}: {e}\n{traceback.format_exc()}")
        try:
            conn.send(reply)
        except (BrokenPipeError, OSError):
            return


#: how much lower a worker process's scheduling priority is than the tracker's (``nice``):
#: on a machine that also runs perception or a second run, the cores go to the tracker, which
#: must answer every observation within milliseconds, before the planners, whose results
#: only age (the honest clock charges that age); an unprivileged process may always lower
#: its own priority, never raise it
PLANNER_NICENESS = 10


def _child_main(fd: int) -> None:
    """Entry point of a worker process: the first message is (goc, planner, hook)."""
    conn = multiprocessing.connection.Connection(fd)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.nice(PLANNER_NICENESS)
    try:
        goc, planner, hook = conn.recv()
    except (EOFError, OSError):
        return
    _serve(conn, goc, planner, hook, True)


class PlannerWorker:
    """One planner worker and the bookkeeping of its one outstanding request.

    ``sent_wall`` (``time.monotonic()``) and ``sent_time`` (s, simulation clock) are when the
    outstanding request went out; a plan that has arrived waits in ``arrived`` until the
    caller takes it (:meth:`take`), with ``duration`` the wall seconds from sending to done.
    """

    def __init__(self, goc: Goc, planner: str | None = None, kind: WorkerKind = "process",
                 hook: Callable[[], None] | None = None):
        self.kind = kind
        if kind == "process":
            mine, theirs = socket.socketpair()
            self._conn = multiprocessing.connection.Connection(mine.detach())
            fd = theirs.fileno()
            self._proc: Any = subprocess.Popen(
                [sys.executable, "-c",
                 f"from gocmpc.mpc.workers import _child_main; _child_main({fd})"],
                pass_fds=(fd,), stdin=subprocess.DEVNULL)
            theirs.close()
            self._conn.send((goc, planner, hook))
        elif kind == "thread":
            self._conn, child = multiprocessing.Pipe()
            self._proc = threading.Thread(target=_serve, args=(child, goc, planner, hook, False),
                                          name="gocmpc-planner", daemon=True)
            self._proc.start()
        else:
            raise SolverError(f"planner worker kind must be thread or process, got {kind!r}")
        self.busy = False
        self.sent_wall = 0.0
        self.sent_time = 0.0
        self.arrived: Plan | None = None
        self.duration = 0.0
        self.plans = 0

    @property
    def idle(self) -> bool:
        """Nothing outstanding and nothing waiting to be taken."""
        return not self.busy and self.arrived is None

    def submit(self, request: PlanRequest, sim_time: float, prepare: bool = False) -> None:
        """Send ``request`` (made at ``sim_time``); ``prepare`` first runs
        :meth:`Controller.prepare` on its observation."""
        if not self.idle:
            raise SolverError("planner worker: a request is already outstanding")
        self.sent_wall = time.monotonic()
        self.sent_time = sim_time
        self.busy = True
        try:
            self._conn.send(("prepare" if prepare else "plan", request))
        except (BrokenPipeError, OSError) as e:
            raise SolverError(f"planner worker is gone: {e}") from None

    def receive(self, timeout: float = 0.0) -> bool:
        """Wait up to ``timeout`` s for the outstanding plan; True once one has arrived."""
        if self.arrived is not None:
            return True
        if not self.busy:
            return False
        try:
            if not self._conn.poll(max(0.0, timeout)):
                return False
            kind, payload = self._conn.recv()
        except (EOFError, OSError):
            raise SolverError("planner worker died") from None
        self.busy = False
        if kind == "error":
            raise SolverError(f"planner failed: {payload}")
        self.arrived = payload
        self.duration = max(0.0, payload.finished - self.sent_wall)
        return True

    @property
    def available_at(self) -> float:
        """Simulation time at which the arrived plan exists, charging its wall time."""
        return self.sent_time + self.duration

    def take(self) -> Plan | None:
        plan, self.arrived = self.arrived, None
        if plan is not None:
            self.plans += 1
        return plan

    def close(self) -> None:
        """End the worker now; a process still solving is terminated."""
        try:
            self._conn.send(("quit",))
        except (BrokenPipeError, OSError):
            pass
        if self.kind == "process":
            try:
                self._proc.wait(timeout=0.05)
            except subprocess.TimeoutExpired:
                self._proc.terminate()  # in the middle of a solve: nothing to keep
                try:
                    self._proc.wait(timeout=1.0)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
                    self._proc.wait()
            self._conn.close()
            return
        self._conn.close()  # the thread ends at its next receive (after a solve under way)
        self._proc.join(timeout=5.0)
