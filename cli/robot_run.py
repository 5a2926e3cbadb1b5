"""``gocmpc run --backend ur5e``: the lab file, dry runs, Ctrl-C and robot failures.

Kept apart from :mod:`gocmpc_cli.run_commands` so the simulated worlds' command stays small.
The backend comes from the world registry (:mod:`gocmpc.backends.registry`, fake arms with
``GOCMPC_FAKE_RTDE=1``); for a hardware world :func:`robot_session` wraps the episode:

* Ctrl-C stops every arm at once, from a watcher thread woken by the signal itself (a wakeup
  fd), so a long solver call in the main thread cannot delay the stop; then the episode
  unwinds, the run log is completed and the command exits with code 3;
* a robot failure (protective stop, lost connection...) still writes ``summary.json`` with
  the arm and the reason before the error reaches the user (exit code 3);
* the backend's safety events go to ``safety.jsonl`` in the run directory.
"""

from __future__ import annotations

import json
import logging
import signal
import socket
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from gocmpc.errors import BackendError
from gocmpc.mpc.stop import INTERRUPTED

from .common import CliError, ExitCode, write_output

log = logging.getLogger(__name__)


class _InterruptWatcher:
    """Calls ``stop()`` from a thread as soon as SIGINT arrives (``signal.set_wakeup_fd``).

    Python runs signal handlers only in the main thread between bytecodes, so a solver call
    that holds the interpreter would delay a plain KeyboardInterrupt handler; the wakeup fd
    is written by the C-level handler immediately. The usual KeyboardInterrupt still follows
    in the main thread. Outside the main thread (no signals there) this does nothing.
    """

    def __init__(self, stop: Any):
        self._stop = stop
        self.fired = threading.Event()
        self._old_fd: int | None = None
        self._pair: tuple[socket.socket, socket.socket] | None = None
        self._thread: threading.Thread | None = None

    def __enter__(self) -> _InterruptWatcher:
        if threading.current_thread() is not threading.main_thread():
            return self
        rd, wr = socket.socketpair()
        wr.setblocking(False)
        try:
            self._old_fd = signal.set_wakeup_fd(wr.fileno(), warn_on_full_buffer=False)
        except ValueError:
            rd.close()
            wr.close()
            return self
        self._pair = (rd, wr)
        self._thread = threading.Thread(target=self._watch, args=(rd,),
                                        name="gocmpc-interrupt", daemon=True)
        self._thread.start()
        return self

    def _watch(self, rd: socket.socket) -> None:
        while True:
            try:
                data = rd.recv(64)
            except OSError:
                return
            if not data:
                return
            if signal.SIGINT in data:
                self.fired.set()
                try:
                    self._stop()
                except Exception as e:  # noqa: BLE001 - the main thread still unwinds and closes
                    log.error("emergency stop failed: %s", e)

    def __exit__(self, *exc: Any) -> None:
        if self._pair is None:
            return
        signal.set_wakeup_fd(self._old_fd if self._old_fd is not None else -1)
        rd, wr = self._pair
        wr.close()
        rd.shutdown(socket.SHUT_RDWR)
        rd.close()
        if self._thread is not None:
            self._thread.join(timeout=1.0)


def _write_events(backend: Any, run_dir: Path) -> None:
    events = backend.events.events()
    lines = [json.dumps({"arm": e.arm, "kind": e.kind, "detail": e.detail, "time": e.time})
             for e in events]
    write_output(run_dir / "safety.jsonl", "".join(line + "\n" for line in lines))


def stream_summary(backend: Any) -> dict[str, Any]:
    """``{"keypoint_stream": {received, dropped, drops: {reason: n}}}`` for summary.json."""
    stats = getattr(backend, "stream_stats", None)
    return {"keypoint_stream": stats()} if stats is not None else {}


def _write_stopped(run_dir: Path, base: dict[str, Any], reason: str, cycles: int,
                   backend: Any = None) -> None:
    summary = {**base, "success": False, "reason": reason, "cycles": cycles,
               **stream_summary(backend)}
    write_output(run_dir / "summary.json", json.dumps(summary, indent=2) + "\n")


@contextmanager
def robot_session(backend: Any, run_dir: Path, base: dict[str, Any],
                  cycles: list[int], stop: Any = None) -> Iterator[None]:
    """Guard one episode on real (or fake) arms; see the module docstring.

    ``base`` is the start of the summary (spec, world, seed); ``cycles`` a one-item list the
    caller keeps counting logged cycles in, for the summary of an interrupted run; ``stop``
    (a :class:`gocmpc.mpc.stop.StopRequest`) is told of a Ctrl-C by the watcher thread too,
    so the loop ends even when the interrupt itself is swallowed.
    """
    def halt() -> None:
        if stop is not None:
            stop.request(INTERRUPTED)
        backend.emergency_stop_all()

    watcher = _InterruptWatcher(halt)
    try:
        with watcher:
            yield
    except KeyboardInterrupt:
        backend.emergency_stop_all()  # already done by the watcher when it ran; idempotent
        backend.close()
        reason = "interrupted (Ctrl-C): every arm was stopped"
        _write_stopped(run_dir, base, reason, cycles[0], backend)
        _write_events(backend, run_dir)
        raise CliError(reason, hint=f"run log: {run_dir / 'log.jsonl'}",
                       code=ExitCode.FAILURE) from None
    except BackendError as e:
        _write_stopped(run_dir, base, f"robot failure: {e}", cycles[0], backend)
        _write_events(backend, run_dir)
        raise
    _write_events(backend, run_dir)
