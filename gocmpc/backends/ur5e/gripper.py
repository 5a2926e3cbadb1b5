"""Gripper drivers: digital outputs on the UR control box/tool, or a Robotiq gripper's socket.

A driver has one job, :meth:`set_closed`; the backend calls it from the control thread when
a command asks to open or close. The Robotiq client speaks the Robotiq URCap's text protocol
(``SET VAR value`` / ``GET VAR``, each answered on one line) on port 63352.
"""

from __future__ import annotations

import logging
import socket
import time
from typing import Any, Protocol

from gocmpc.backends.ur5e.robots import DigitalOutputGripper, RobotiqGripper
from gocmpc.errors import BackendError

log = logging.getLogger(__name__)


class Gripper(Protocol):
    def set_closed(self, closed: bool) -> None: ...

    def close(self) -> None: ...


class DigitalOutputDriver:
    """Closing drives ``close_pins`` active and ``open_pins`` inactive; opening the reverse."""

    def __init__(self, arm: str, io: Any, config: DigitalOutputGripper):
        self.arm = arm
        self.config = config
        self._setter = {"standard": io.setStandardDigitalOut,
                        "configurable": io.setConfigurableDigitalOut,
                        "tool": io.setToolDigitalOut}[config.bank]

    def set_closed(self, closed: bool) -> None:
        active = self.config.active == "high"
        levels = [(p, active if closed else not active) for p in self.config.close_pins]
        levels += [(p, (not active) if closed else active) for p in self.config.open_pins]
        for pin, level in levels:
            try:
                ok = self._setter(pin, level)
            except RuntimeError as e:
                raise BackendError(f"arm '{self.arm}': gripper output {pin}: {e}") from None
            if ok is False:
                raise BackendError(f"arm '{self.arm}': gripper output {pin} was not set")

    def close(self) -> None:
        pass


class RobotiqClient:
    """A minimal client for the Robotiq URCap socket (``host:port``, default 63352)."""

    def __init__(self, host: str, port: int = 63352, timeout: float = 2.0):
        try:
            self._sock = socket.create_connection((host, port), timeout=timeout)
        except OSError as e:
            raise RuntimeError(f"robotiq gripper at {host}:{port}: {e.strerror or e}") from None
        self._buffer = b""

    def _ask(self, line: str) -> str:
        self._sock.sendall(line.encode() + b"\n")
        while b"\n" not in self._buffer:
            chunk = self._sock.recv(1024)
            if not chunk:
                raise RuntimeError("robotiq gripper closed the connection")
            self._buffer += chunk
        reply, self._buffer = self._buffer.split(b"\n", 1)
        return reply.decode(errors="replace").strip()

    def _set(self, var: str, value: int) -> None:
        reply = self._ask(f"SET {var} {value}")
        if reply != "ack":
            raise RuntimeError(f"robotiq gripper refused SET {var} {value}: {reply!r}")

    def get(self, var: str) -> int:
        reply = self._ask(f"GET {var}")
        parts = reply.split()
        if len(parts) != 2 or parts[0] != var or not parts[1].lstrip("-").isdigit():
            raise RuntimeError(f"robotiq gripper: unexpected reply {reply!r} to GET {var}")
        return int(parts[1])

    def activate(self, timeout: float = 5.0) -> None:
        """Activate if needed and wait until the gripper reports ready (STA 3)."""
        if self.get("STA") == 3:
            return
        self._set("ACT", 1)
        deadline = time.monotonic() + timeout
        while self.get("STA") != 3:
            if time.monotonic() > deadline:
                raise RuntimeError("robotiq gripper did not finish activating")
            time.sleep(0.05)

    def move(self, position: int, speed: int, force: int) -> None:
        """Start a move to ``position`` (0 open .. 255 closed); does not wait for the end."""
        self._set("SPE", speed)
        self._set("FOR", force)
        self._set("POS", position)
        self._set("GTO", 1)

    def close(self) -> None:
        self._sock.close()


class RobotiqDriver:
    def __init__(self, arm: str, client: Any, config: RobotiqGripper):
        self.arm = arm
        self.client = client
        self.config = config

    def set_closed(self, closed: bool) -> None:
        try:
            self.client.move(255 if closed else 0, self.config.speed, self.config.force)
        except RuntimeError as e:  # the client's messages already say "robotiq gripper"
            raise BackendError(f"arm '{self.arm}': {e}") from None
        except OSError as e:
            raise BackendError(f"arm '{self.arm}': robotiq gripper: {e}") from None

    def close(self) -> None:
        self.client.close()


class LoggingDriver:
    """Dry run: logs what it would do."""

    def __init__(self, arm: str):
        self.arm = arm

    def set_closed(self, closed: bool) -> None:
        log.info("dry run: arm '%s' would %s the gripper", self.arm, "close" if closed else "open")

    def close(self) -> None:
        pass
