"""Gripper drivers: digital outputs on the UR control box/tool, or a Robotiq gripper's socket.

A driver has three jobs: :meth:`set_closed`, which the backend calls from the control thread
when a command asks to open or close, and :meth:`holding` / :meth:`opened`, whether a close
has taken hold / an open has let go (``None``: the driver cannot tell), which the backend
asks once a cycle until the gripper got there, so the observation reports what the gripper
did rather than what it was told. The Robotiq client speaks the Robotiq URCap's text protocol (``SET VAR value`` /
``GET VAR``, each answered on one line) on port 63352.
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

    def holding(self) -> bool | None: ...

    def opened(self) -> bool | None: ...

    def close(self) -> None: ...


#: the URCap's ``OBJ`` (object detection) status after a move
ROBOTIQ_OBJECT_STATUS = {0: "fingers still moving", 1: "fingers stopped on contact while opening",
                         2: "fingers stopped on an object", 3: "fingers at the requested "
                         "position: no object"}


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

    def holding(self) -> None:
        """Outputs say nothing about the fingers: the backend waits ``close_time`` instead."""
        return None

    def opened(self) -> None:
        """As :meth:`holding`: the backend waits ``close_time`` after an open too."""
        return None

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
        self.requested: int | None = None  # the last position sent (0 open .. 255 closed)
        self.status = "no move yet"  # what the last holding()/opened() read, for messages

    def set_closed(self, closed: bool) -> None:
        position = 255 if closed else 0
        try:
            self.client.move(position, self.config.speed, self.config.force)
        except RuntimeError as e:  # the client's messages already say "robotiq gripper"
            raise BackendError(f"arm '{self.arm}': {e}") from None
        except OSError as e:
            raise BackendError(f"arm '{self.arm}': robotiq gripper: {e}") from None
        self.requested = position

    def holding(self) -> bool:
        """Whether the last close stopped on an object (``OBJ`` 2); :attr:`status` says what
        was read. One or two socket round trips."""
        return self._finished(255, "close", (2,))

    def opened(self) -> bool:
        """Whether the last open has finished (``OBJ`` 3 at the open position, or 1: stopped
        on contact while opening, which has let go too); :attr:`status` says what was read."""
        return self._finished(0, "open", (1, 3))

    def _finished(self, position: int, move: str, done: tuple[int, ...]) -> bool:
        if self.requested != position:
            self.status = f"not told to {move}"
            return False
        try:
            # OBJ describes the move the gripper has taken up: until PRE echoes the request it
            # may still be the previous move's
            if self.client.get("PRE") != self.requested:
                self.status = f"{move} request not taken up yet"
                return False
            obj = self.client.get("OBJ")
        except RuntimeError as e:
            raise BackendError(f"arm '{self.arm}': {e}") from None
        except OSError as e:
            raise BackendError(f"arm '{self.arm}': robotiq gripper: {e}") from None
        self.status = ROBOTIQ_OBJECT_STATUS.get(obj, f"unknown object status OBJ {obj}")
        return obj in done

    def close(self) -> None:
        self.client.close()


class LoggingDriver:
    """Dry run: logs what it would do."""

    def __init__(self, arm: str):
        self.arm = arm

    def set_closed(self, closed: bool) -> None:
        log.info("dry run: arm '%s' would %s the gripper", self.arm, "close" if closed else "open")

    def holding(self) -> None:
        """Nothing closes: the backend waits ``close_time``, as for a gripper it cannot read."""
        return None

    def opened(self) -> None:
        return None

    def close(self) -> None:
        pass
