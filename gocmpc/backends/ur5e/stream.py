"""Keypoint messages over UDP: a receiver thread, a publisher, and a replay tool.

A tracker (camera + detector, motion capture, a replayed log) sends datagrams of JSON lines::

    {"t": 1718000000.125, "frame": "world", "keypoints": {"red.center": [0.4, 0.1, 0.02]}}

``t`` is the unix time (s) the keypoints were measured, ``frame`` is ``world`` or a frame
named in the lab file's ``keypoints.frames`` (then converted to world), and ``keypoints``
maps ``object.keypoint`` to a position (m). One datagram may hold several lines; a message
may carry any subset of keypoints. :class:`KeypointReceiver` keeps, per keypoint, the latest
value and its time; a value's *age* is measured from ``t`` (``age_from: message``: needs the
tracker's clock synchronised with this one) or from its arrival (``age_from: receipt``).
Malformed lines are counted and dropped, never raised: the watchdog notices missing data.
"""

from __future__ import annotations

import json
import logging
import math
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gocmpc.backends.ur5e.robots import KeypointStreamConfig
from gocmpc.errors import BackendError
from gocmpc.ir.scene import rotation_matrix

log = logging.getLogger(__name__)

_MAX_DATAGRAM = 65507


@dataclass(frozen=True)
class KeypointSample:
    """The latest value of one keypoint: world ``position`` (3,), message time ``t`` (unix s)
    and the unix time it was received."""

    position: np.ndarray
    t: float
    received: float


class KeypointReceiver:
    """Receives keypoint messages on a UDP socket in a background thread.

    ``port`` 0 binds an ephemeral port (tests); the bound port is :attr:`port`.
    """

    def __init__(self, config: KeypointStreamConfig):
        self.config = config
        self._frames = {name: (rotation_matrix(np.asarray(p[3:])), np.asarray(p[:3], dtype=float))
                        for name, p in config.frames.items()}
        self._lock = threading.Lock()
        self._latest: dict[str, KeypointSample] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._sock: socket.socket | None = None
        self.dropped = 0
        self.received = 0
        self.port = config.port

    def start(self) -> None:
        """Bind the socket and start the receiving thread; BackendError if the port is taken."""
        if self._thread is not None:
            return
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self.config.host, self.config.port))
        except OSError as e:
            sock.close()
            raise BackendError(f"keypoint stream: cannot listen on udp "
                               f"{self.config.host}:{self.config.port}: {e.strerror}") from None
        sock.settimeout(0.05)  # so the thread notices stop() promptly
        self._sock = sock
        self.port = sock.getsockname()[1]
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="gocmpc-keypoints", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread and close the socket; safe to call twice."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def _run(self) -> None:
        sock = self._sock
        while not self._stop.is_set() and sock is not None:
            try:
                data = sock.recv(_MAX_DATAGRAM)
            except TimeoutError:
                continue
            except OSError:
                break
            now = time.time()
            for line in data.splitlines():
                if line.strip():
                    self._ingest(line, now)

    def _ingest(self, line: bytes, now: float) -> None:
        try:
            parsed = parse_message(line, self._frames)
        except ValueError as e:
            self.dropped += 1
            if self.dropped in (1, 10, 100) or self.dropped % 1000 == 0:
                log.warning("keypoint stream: dropped %d bad message(s); last: %s", self.dropped, e)
            return
        t, points = parsed
        with self._lock:
            self.received += 1
            for key, p in points.items():
                old = self._latest.get(key)
                if old is None or t >= old.t:  # UDP may reorder; keep the newest measurement
                    self._latest[key] = KeypointSample(p, t, now)

    def latest(self) -> dict[str, KeypointSample]:
        """A snapshot of the latest sample per keypoint."""
        with self._lock:
            return dict(self._latest)

    def ages(self, keys: list[str] | None = None, now: float | None = None) -> dict[str, float]:
        """Age (s) of each keypoint in ``keys`` (default: all seen); ``inf`` if never seen."""
        now = time.time() if now is None else now
        snap = self.latest()
        keys = list(snap) if keys is None else keys
        out = {}
        for k in keys:
            s = snap.get(k)
            if s is None:
                out[k] = math.inf
            else:
                ref = s.t if self.config.age_from == "message" else s.received
                out[k] = max(0.0, now - ref)
        return out

    def fresh(self, max_age: float | None = None, now: float | None = None) -> dict[str, np.ndarray]:
        """Positions (3,) of the keypoints no older than ``max_age`` (default: the config's)."""
        limit = self.config.max_age if max_age is None else max_age
        ages = self.ages(now=now)
        snap = self.latest()
        return {k: snap[k].position.copy() for k, a in ages.items() if a <= limit}

    def wait_for(self, keys: list[str], timeout: float) -> list[str]:
        """Wait until every key is fresh or ``timeout`` s pass; returns the keys still missing."""
        deadline = time.monotonic() + timeout
        while True:
            ages = self.ages(keys)
            missing = [k for k, a in ages.items() if a > self.config.max_age]
            if not missing or time.monotonic() >= deadline:
                return missing
            time.sleep(0.01)


def parse_message(line: bytes | str, frames: dict[str, tuple[np.ndarray, np.ndarray]] | None = None
                  ) -> tuple[float, dict[str, np.ndarray]]:
    """One JSON line -> (t, {key: world position (3,)}); ValueError says what is wrong.

    ``frames`` maps a frame name to (rotation (3, 3), translation (3,)) into the world.
    """
    try:
        msg = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"not JSON: {e}") from None
    if not isinstance(msg, dict):
        raise ValueError("a message is a JSON object")
    t = msg.get("t")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
        raise ValueError("'t' must be a finite number (unix time, s)")
    frame = msg.get("frame", "world")
    transform = None
    if frame != "world":
        if not frames or frame not in frames:
            raise ValueError(f"unknown frame {frame!r}")
        transform = frames[frame]
    kps = msg.get("keypoints")
    if not isinstance(kps, dict):
        raise ValueError("'keypoints' must be an object of name -> [x, y, z]")
    out: dict[str, np.ndarray] = {}
    for key, value in kps.items():
        if (not isinstance(value, list) or len(value) != 3
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise ValueError(f"keypoint {key!r} must be [x, y, z]")
        p = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(p)):
            raise ValueError(f"keypoint {key!r} is not finite")
        if transform is not None:
            p = transform[0] @ p + transform[1]
        out[str(key)] = p
    return float(t), out


def encode_message(keypoints: dict[str, Any], t: float | None = None, frame: str = "world") -> bytes:
    """One message as a JSON line (bytes); positions may be arrays or lists."""
    body = {"t": time.time() if t is None else float(t), "frame": frame,
            "keypoints": {k: [float(x) for x in np.asarray(v, dtype=float).ravel()]
                          for k, v in keypoints.items()}}
    return (json.dumps(body) + "\n").encode()


class KeypointPublisher:
    """Sends keypoint messages to ``host:port`` (the tracker side; also used by tests)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 5005):
        self.address = (host, port)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, keypoints: dict[str, Any], t: float | None = None, frame: str = "world") -> None:
        self._sock.sendto(encode_message(keypoints, t, frame), self.address)

    def close(self) -> None:
        self._sock.close()


def _records(path: Path) -> Iterator[tuple[float | None, dict[str, Any], str]]:
    """(recorded time, keypoints, frame) per line of a keypoint file or a run log.

    Keypoint files have the message format itself; run-log lines carry keypoints at the top
    level or under ``observation`` with the time as ``t`` or ``time``. Lines without
    keypoints (run headers, events) are skipped.
    """
    with path.open(encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as e:
                raise BackendError(f"{path}:{n}: not JSON: {e.msg}") from None
            if not isinstance(rec, dict):
                continue
            holder = rec if isinstance(rec.get("keypoints"), dict) else rec.get("observation")
            if not isinstance(holder, dict) or not isinstance(holder.get("keypoints"), dict):
                continue
            t = holder.get("t", holder.get("time", rec.get("t", rec.get("time"))))
            t = float(t) if isinstance(t, (int, float)) and not isinstance(t, bool) else None
            yield t, holder["keypoints"], str(holder.get("frame", "world"))


def replay_publisher(path: str | Path, host: str = "127.0.0.1", port: int = 5005,
                     rate: float | None = 30.0, loop: bool = False,
                     stop: threading.Event | None = None) -> int:
    """Replay a keypoint file or run log (JSON lines) as live keypoint messages.

    ``rate`` (Hz) sends one recorded line per 1/rate s; ``None`` keeps the recorded timing.
    Every message is stamped with the current time so the receiver sees it as fresh.
    ``loop`` repeats until ``stop`` is set. Returns the number of messages sent.
    """
    p = Path(path)
    records = list(_records(p))
    if not records:
        raise BackendError(f"{p}: no keypoints found to replay")
    if rate is not None and not rate > 0:
        raise BackendError(f"replay rate must be positive, got {rate}")
    stop = stop or threading.Event()
    pub = KeypointPublisher(host, port)
    sent = 0
    try:
        while not stop.is_set():
            start = time.monotonic()
            t0 = records[0][0]
            for i, (t, kps, frame) in enumerate(records):
                if rate is not None or t is None or t0 is None:
                    due = start + i / (rate or 30.0)
                else:
                    due = start + (t - t0)
                if stop.wait(max(0.0, due - time.monotonic())):
                    return sent
                pub.send(kps, frame=frame)
                sent += 1
            if not loop:
                break
    finally:
        pub.close()
    return sent
