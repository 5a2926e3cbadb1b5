"""Keypoint messages over UDP: a receiver thread, a publisher, and a replay tool.

A tracker (camera + detector, motion capture, a replayed log) sends datagrams of JSON lines::

    {"t": 1718000000.125, "frame": "world", "keypoints": {"red.center": [0.4, 0.1, 0.02]}}

``t`` is the unix time (s) the keypoints were measured, ``frame`` is ``world`` or a frame
named in the lab file's ``keypoints.frames`` (then converted to world), and ``keypoints``
maps ``object.keypoint`` to a position (m). One datagram may hold several lines; a message
may carry any subset of keypoints. :class:`KeypointReceiver` keeps, per keypoint, the latest
value and its time; a value's *age* is measured from ``t`` (``age_from: message``: needs the
tracker's clock synchronised with this one) or from its arrival (``age_from: receipt``).
Malformed, absurd (non-finite, huge, future-stamped) and oversize input is counted by
reason and dropped, never raised (:attr:`KeypointReceiver.drops`); the watchdog notices
missing data, and a dead or silent receiver is a fault (:meth:`KeypointReceiver.fault`).
"""

from __future__ import annotations

import json
import logging
import math
import socket
import threading
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gocmpc.backends.ur5e.robots import KeypointStreamConfig
from gocmpc.errors import BackendError
from gocmpc.ir.scene import rotation_matrix

log = logging.getLogger(__name__)

#: the largest UDP payload; the receive buffer is one byte more than the lab file's cap so
#: an oversize datagram is seen as oversize rather than silently truncated
_UDP_MAX = 65507
#: keypoints one message may carry, and the longest key; beyond is a hostile message
MAX_KEYPOINTS_PER_MESSAGE = 1000
MAX_KEY_LENGTH = 200
#: distinct keys kept when the receiver was not told which to expect (bounds the memory a
#: sender inventing names can take)
MAX_DISTINCT_KEYS = 10000

#: why a message (``unexpected_keypoint``: one keypoint of a message) was dropped; the keys
#: of :attr:`KeypointReceiver.drops`
DROP_REASONS = ("too_large", "not_json", "bad_message", "unknown_frame", "non_finite",
                "absurd", "future", "unexpected_keypoint", "internal")


class MessageError(ValueError):
    """A keypoint message that is dropped; ``reason`` is one of :data:`DROP_REASONS`."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class KeypointSample:
    """The latest value of one keypoint: world ``position`` (3,), message time ``t`` (unix s)
    and the unix time it was received."""

    position: np.ndarray
    t: float
    received: float


class KeypointReceiver:
    """Receives keypoint messages on a UDP socket in a background thread.

    ``port`` 0 binds an ephemeral port (tests); the bound port is :attr:`port`. No message can
    raise out of the thread: each failure is a drop counted in :attr:`drops` by reason. If the
    thread dies anyway (a socket error) or nothing arrives for ``silence_timeout`` s,
    :meth:`fault` says so and the backend ends the run.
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
        self._expected: frozenset[str] | None = None
        self.drops: Counter[str] = Counter()
        self.received = 0
        self.port = config.port
        self.error: str | None = None  # why the thread died, if it did
        self.last_datagram: float | None = None  # monotonic time of the last datagram
        self._silent_for: float | None = None  # s without a datagram, as the thread found it

    @property
    def dropped(self) -> int:
        """Messages (and oversize datagrams) dropped, all reasons together."""
        return sum(self.drops.values())

    @property
    def name(self) -> str:
        return f"keypoint stream udp {self.config.host}:{self.port}"

    def expect(self, keys: list[str] | None) -> None:
        """Keep only these keypoints (the task's); others are ignored, counted as unexpected."""
        self._expected = None if keys is None else frozenset(keys)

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
        self.error = None
        self._silent_for = None
        self.last_datagram = time.monotonic()  # silence counts from the start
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

    def fault(self) -> str | None:
        """Why the stream cannot be trusted any more (thread dead, silent), else None.

        Only meaningful between :meth:`start` and :meth:`stop`.
        """
        thread = self._thread
        if thread is None or self._stop.is_set():
            return None
        if self.error is not None or not thread.is_alive():
            return f"{self.name}: receiver stopped: {self.error or 'thread exited'}"
        silent = self._silent_for
        if silent is not None:
            return (f"{self.name}: silent for {silent:.2f} s (silence_timeout "
                    f"{self.config.silence_timeout} s): is the tracker running?")
        return None

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as e:  # noqa: BLE001 - recorded; fault() ends the run with it
            self.error = f"{type(e).__name__}: {e}"
            log.error("%s: receiver thread died: %s", self.name, self.error)

    def _loop(self) -> None:
        sock = self._sock
        cap = self.config.max_datagram
        while not self._stop.is_set() and sock is not None:
            try:
                data = sock.recv(min(cap + 1, _UDP_MAX + 1))
            except TimeoutError:
                # Silence is judged here, right after finding the socket empty, never from
                # another thread's clock: while a long solver call holds the interpreter this
                # thread does not run, datagrams wait in the socket, and that is not silence.
                last = self.last_datagram
                quiet = time.monotonic() - last if last is not None else 0.0
                if quiet > self.config.silence_timeout:
                    self._silent_for = quiet
                continue
            except OSError as e:
                if self._stop.is_set():
                    return
                raise BackendError(f"socket error: {e.strerror or e}") from None
            self.last_datagram = time.monotonic()
            self._silent_for = None
            if len(data) > cap:
                self._drop("too_large", f"datagram of more than {cap} bytes")
                continue
            now = time.time()
            for line in data.splitlines():
                if line.strip():
                    self._ingest(line, now)

    def _drop(self, reason: str, why: str) -> None:
        with self._lock:
            self.drops[reason] += 1
            n = sum(self.drops.values())
        if n in (1, 10, 100) or n % 1000 == 0:
            log.warning("%s: dropped %d bad message(s) %s; last: %s", self.name, n,
                        dict(self.drops), why)

    def _ingest(self, line: bytes, now: float) -> None:
        """Parse one line and keep its keypoints; every failure is a counted drop."""
        try:
            t, points = parse_message(line, self._frames, max_coordinate=self.config.max_coordinate)
            if self.config.age_from == "message" and t > now + self.config.clock_skew:
                # a message from the future would stay 'fresh' forever and pin its keypoints
                raise MessageError("future", f"'t' is {t - now:.3f} s in the future "
                                             f"(clock_skew {self.config.clock_skew} s)")
        except MessageError as e:
            self._drop(e.reason, str(e))
            return
        except Exception as e:  # noqa: BLE001 - no message may kill the receiver
            self._drop("internal", f"{type(e).__name__}: {e}")
            return
        expected = self._expected
        with self._lock:
            self.received += 1
            for key, p in points.items():
                # a tracker may see more than the task uses; keys nobody asked for (or past
                # MAX_DISTINCT_KEYS when nobody said) are ignored, each counted
                if (key not in expected) if expected is not None else \
                        (key not in self._latest and len(self._latest) >= MAX_DISTINCT_KEYS):
                    self.drops["unexpected_keypoint"] += 1
                    continue
                old = self._latest.get(key)
                # UDP may reorder: keep the newest measurement. A sample that has been stale
                # for max_age gives way to any arrival, so no 't' (a receipt-aged sender's
                # clock far ahead) can pin a keypoint for longer than that.
                if old is None or t >= old.t or now - old.received > self.config.max_age:
                    self._latest[key] = KeypointSample(p, t, now)

    def latest(self) -> dict[str, KeypointSample]:
        """A snapshot of the latest sample per keypoint."""
        with self._lock:
            return dict(self._latest)

    def stats(self) -> dict[str, Any]:
        """Counts for the run summary: messages kept, drops by reason."""
        with self._lock:
            return {"received": self.received, "dropped": sum(self.drops.values()),
                    "drops": dict(sorted(self.drops.items()))}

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


def _finite(value: Any, what: str, limit: float) -> float:
    """``value`` as a float, or MessageError: not a number, not finite, or beyond ``limit``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MessageError("bad_message", f"{what} must be a number")
    try:
        x = float(value)  # an int too large for a float raises OverflowError
    except OverflowError:
        raise MessageError("absurd", f"{what} is too large") from None
    if not math.isfinite(x):
        raise MessageError("non_finite", f"{what} is not finite")
    if abs(x) > limit:
        raise MessageError("absurd", f"{what} = {x:.6g} is beyond {limit:g}")
    return x


_MAX_UNIX_TIME = 16725225600.0  # 2500-01-01


def parse_message(line: bytes | str, frames: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
                  max_coordinate: float = 100.0) -> tuple[float, dict[str, np.ndarray]]:
    """One JSON line -> (t, {key: world position (3,)}); :class:`MessageError` (a ValueError
    with a ``reason``) says what is wrong. Never raises anything else.

    ``frames`` maps a frame name to (rotation (3, 3), translation (3,)) into the world.
    Coordinates beyond ``max_coordinate`` m (before and after the frame change) are absurd;
    so is a ``t`` that is not a positive unix time below the year 2500.
    """
    try:
        msg = json.loads(line)
    except (ValueError, UnicodeDecodeError) as e:  # JSONDecodeError is a ValueError
        raise MessageError("not_json", f"not JSON: {e}") from None
    except RecursionError:
        raise MessageError("not_json", "not JSON: nested too deeply") from None
    if not isinstance(msg, dict):
        raise MessageError("bad_message", "a message is a JSON object")
    t = _finite(msg.get("t"), "'t' (unix time, s)", _MAX_UNIX_TIME)
    if t <= 0.0:
        raise MessageError("absurd", f"'t' = {t} is not a unix time")
    frame = msg.get("frame", "world")
    transform = None
    if frame != "world":
        if not isinstance(frame, str) or not frames or frame not in frames:
            shown = frame[:MAX_KEY_LENGTH] if isinstance(frame, str) else type(frame).__name__
            raise MessageError("unknown_frame", f"unknown frame {shown!r}")
        transform = frames[frame]
    kps = msg.get("keypoints")
    if not isinstance(kps, dict):
        raise MessageError("bad_message", "'keypoints' must be an object of name -> [x, y, z]")
    if len(kps) > MAX_KEYPOINTS_PER_MESSAGE:
        raise MessageError("absurd", f"{len(kps)} keypoints in one message "
                                     f"(at most {MAX_KEYPOINTS_PER_MESSAGE})")
    out: dict[str, np.ndarray] = {}
    for key, value in kps.items():
        if len(key) > MAX_KEY_LENGTH:
            raise MessageError("absurd", f"a keypoint name of {len(key)} characters")
        if not isinstance(value, list) or len(value) != 3:
            raise MessageError("bad_message", f"keypoint {key!r} must be [x, y, z]")
        p = np.array([_finite(v, f"keypoint {key!r}", max_coordinate) for v in value])
        if transform is not None:
            p = transform[0] @ p + transform[1]
            if not np.all(np.abs(p) <= max_coordinate):
                raise MessageError("absurd", f"keypoint {key!r} is beyond {max_coordinate:g} m")
        out[key] = p
    return t, out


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
