"""Stopping is an input: one :class:`StopRequest` that anything may set and the loop obeys.

A stop can come from Ctrl-C, a robot's protective stop, a lost arm or a watchdog, and from
any thread. :func:`run_episode <gocmpc.mpc.runner.run_episode>` checks the request between
every step of its cycle and while it waits for a planner, so a stop ends the run within one
tracker cycle whatever a planner is doing: the agents are stopped (``backend.close``) and the
result says why.

Ctrl-C needs one more piece: CasADi swallows a ``KeyboardInterrupt`` raised while IPOPT
solves (the solve returns ``NonIpopt_Exception_Thrown``), so a plain handler loses the
interrupt when it lands in a solve. :func:`stop_on_sigint` installs a handler that *first*
records the stop and only then raises, so the request survives whatever swallows the
exception (and the raise still aborts the solve).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

#: the reason a Ctrl-C gives
INTERRUPTED = "interrupted (Ctrl-C)"


class StopRequest:
    """A thread-safe, one-way stop flag with the first reason given."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self._lock = threading.Lock()
        self._reason: str | None = None

    def request(self, reason: str) -> None:
        """Ask the run to stop; the first reason wins. Safe from any thread or handler."""
        with self._lock:
            if self._reason is None:
                self._reason = reason
        self._event.set()

    @property
    def requested(self) -> bool:
        return self._event.is_set()

    @property
    def reason(self) -> str | None:
        return self._reason

    def wait(self, timeout: float) -> bool:
        """Sleep up to ``timeout`` s, waking early on a stop; True if a stop was requested."""
        return self._event.wait(max(0.0, timeout))


@contextmanager
def stop_on_sigint(stop: StopRequest) -> Iterator[StopRequest]:
    """While active, SIGINT records :data:`INTERRUPTED` in ``stop`` and then raises
    ``KeyboardInterrupt`` as usual. Outside the main thread (no signals there) it only
    yields."""
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum, frame):  # noqa: ARG001 - the signal API's signature
        stop.request(INTERRUPTED)
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGINT, handler)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, old)
