"""The UDP keypoint stream: parsing, staleness, frames, bad input, and the replay publisher."""

from __future__ import annotations

import json
import math
import socket
import threading
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gocmpc.backends.ur5e.robots import KeypointStreamConfig
from gocmpc.backends.ur5e.stream import (
    DROP_REASONS,
    KeypointPublisher,
    KeypointReceiver,
    MessageError,
    encode_message,
    parse_message,
    replay_publisher,
)
from gocmpc.errors import BackendError


@pytest.fixture
def receiver():
    made = []

    def make(**kw):
        r = KeypointReceiver(KeypointStreamConfig(host="127.0.0.1", port=0, **kw))
        r.start()
        made.append(r)
        return r

    yield make
    for r in made:
        r.stop()


def wait_for(predicate, timeout=2.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.005)
    return predicate()


def test_parse_message_round_trip_and_errors():
    t, kps = parse_message(encode_message({"a.b": np.array([1, 2, 3])}, t=5.0))
    assert t == 5.0 and kps["a.b"].tolist() == [1.0, 2.0, 3.0]
    for bad, why in [(b"{", "not JSON"), (b"[1]", "object"), (b'{"keypoints": {}}', "'t'"),
                     (b'{"t": 1, "keypoints": {"a": [1, 2]}}', "[x, y, z]"),
                     (b'{"t": 1, "keypoints": {"a": [1, 2, NaN]}}', "not finite"),
                     (b'{"t": 1, "frame": "cam", "keypoints": {}}', "unknown frame"),
                     (b'{"t": true, "keypoints": {}}', "'t'")]:
        with pytest.raises(ValueError, match=why):
            parse_message(bad)


def test_receiver_keeps_latest_and_reports_staleness(receiver):
    r = receiver(max_age=0.2)
    pub = KeypointPublisher("127.0.0.1", r.port)
    now = time.time()
    pub.send({"red.center": [0.1, 0.2, 0.3], "blue.center": [0, 0, 0]}, t=now)
    pub.send({"red.center": [0.4, 0.5, 0.6]}, t=now + 0.01)
    pub.send({"red.center": [9.0, 9.0, 9.0]}, t=now - 1.0)  # late, reordered: ignored
    assert wait_for(lambda: r.received == 3)
    fresh = r.fresh(now=now + 0.05)
    np.testing.assert_allclose(fresh["red.center"], [0.4, 0.5, 0.6])
    assert set(fresh) == {"red.center", "blue.center"}
    ages = r.ages(["red.center", "green.center"], now=now + 0.5)
    assert ages["red.center"] == pytest.approx(0.49, abs=1e-6)
    assert math.isinf(ages["green.center"])
    assert r.fresh(now=now + 0.5) == {}  # everything stale half a second later
    pub.close()


def test_receiver_transforms_named_frames_and_drops_garbage(receiver):
    r = receiver(frames={"camera": (1.0, 0.0, 0.5, 0.0, 0.0, math.pi / 2)})
    pub = KeypointPublisher("127.0.0.1", r.port)
    pub._sock.sendto(b"not json\n" + encode_message({"a.p": [1.0, 0.0, 0.0]}, frame="camera"),
                     ("127.0.0.1", r.port))
    assert wait_for(lambda: "a.p" in r.latest())
    np.testing.assert_allclose(r.latest()["a.p"].position, [1.0, 1.0, 0.5], atol=1e-12)
    assert r.dropped == 1
    pub.close()


def test_receipt_age_ignores_the_sender_clock(receiver):
    r = receiver(age_from="receipt")
    pub = KeypointPublisher("127.0.0.1", r.port)
    pub.send({"a.p": [0, 0, 0]}, t=1000.0)  # a tracker whose clock is far off
    assert wait_for(lambda: "a.p" in r.latest())
    assert r.ages(["a.p"])["a.p"] < 1.0
    pub.close()


def test_port_in_use_is_a_backend_error(receiver):
    r = receiver()
    other = KeypointReceiver(KeypointStreamConfig(host="127.0.0.1", port=r.port))
    with pytest.raises(BackendError, match="cannot listen"):
        other.start()


def test_replay_publisher_replays_keypoint_files_and_run_logs(receiver, tmp_path):
    r = receiver()
    log = tmp_path / "run.jsonl"
    lines = [{"event": "start", "spec": "stack.yaml"},
             {"t": 0.0, "frame": "world", "keypoints": {"red.center": [0.1, 0, 0]}},
             {"time": 0.05, "observation": {"keypoints": {"red.center": [0.2, 0, 0]}}},
             {"time": 0.1, "observation": {"keypoints": {"red.center": [0.3, 0, 0],
                                                         "blue.center": [1, 1, 1]}}}]
    log.write_text("\n".join(json.dumps(x) for x in lines) + "\n")
    sent = replay_publisher(log, "127.0.0.1", r.port, rate=200.0)
    assert sent == 3
    assert wait_for(lambda: r.received == 3)
    np.testing.assert_allclose(r.latest()["red.center"].position, [0.3, 0, 0])
    assert r.ages(["blue.center"])["blue.center"] < 1.0  # restamped: looks live

    stop = threading.Event()
    t = threading.Thread(target=replay_publisher, args=(log, "127.0.0.1", r.port),
                         kwargs={"rate": None, "loop": True, "stop": stop})
    t.start()
    assert wait_for(lambda: r.received >= 9)  # looping with the recorded timing
    stop.set()
    t.join(timeout=2.0)
    assert not t.is_alive()


def test_replay_publisher_refuses_files_without_keypoints(tmp_path):
    empty = tmp_path / "empty.jsonl"
    empty.write_text('{"event": "start"}\n')
    with pytest.raises(BackendError, match="no keypoints"):
        replay_publisher(empty, port=9)


# --- hostile input ------------------------------------------------------------------------
HOSTILE = [
    b'{"t": 1, "frame": [], "keypoints": {}}',             # unhashable frame killed the thread
    b'{"t": 1, "frame": {}, "keypoints": {}}',
    b'{"t": 1' + b'0' * 400 + b', "keypoints": {}}',       # int too large for a float
    b'{"t": 1, "keypoints": {"a.b": [1' + b'0' * 400 + b', 0, 0]}}',
    b'[' * 8000 + b']' * 8000,                              # RecursionError in json
    b'{"t": 1, "keypoints": {"a.b": [1e308, 0, 0]}}',       # absurd, not a position
    b'{"t": -5, "keypoints": {}}',
    b'{"t": 1, "keypoints": {"a.b": [0, 0, Infinity]}}',
    b'\xff\xfe\x00',
    b'{"t": 1, "keypoints": {"a.b": {"x": 1}}}',
    b'{"t": 1, "keypoints": [1, 2, 3]}',
]


@pytest.mark.parametrize("line", HOSTILE)
def test_parse_message_raises_only_message_errors(line):
    with pytest.raises(MessageError) as e:
        parse_message(line, {"cam": (np.eye(3), np.zeros(3))})
    assert e.value.reason in DROP_REASONS


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                 max_size=4),
    max_leaves=20)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(t=json_values | st.floats(0, 2e9), frame=json_values | st.sampled_from(["world", "cam"]),
       keypoints=st.dictionaries(st.text(max_size=6), json_values
                                 | st.lists(st.floats() | st.integers(), min_size=3, max_size=3),
                                 max_size=4) | json_values,
       noise=st.binary(max_size=8))
@pytest.mark.slow
def test_fuzz_parse_message(t, frame, keypoints, noise):
    """Any JSON-ish message (and mangled bytes): a result with finite bounded positions, or a
    MessageError with a known reason; nothing else ever escapes."""
    frames = {"cam": (np.eye(3), np.array([0.5, 0.0, 0.0]))}
    for line in (json.dumps({"t": t, "frame": frame, "keypoints": keypoints}).encode(),
                 json.dumps({"t": t, "keypoints": keypoints}).encode() + noise):
        try:
            got_t, points = parse_message(line, frames)
        except MessageError as e:
            assert e.reason in DROP_REASONS
            continue
        assert math.isfinite(got_t) and got_t > 0
        for p in points.values():
            assert p.shape == (3,) and np.all(np.isfinite(p)) and np.all(np.abs(p) <= 100.0)


def test_future_stamped_datagram_is_ignored_and_counted(receiver):
    r = receiver(clock_skew=0.05)
    pub = KeypointPublisher("127.0.0.1", r.port)
    pub.send({"red.center": [9.0, 9.0, 9.0]}, t=time.time() + 1e6)  # the poisoning message
    pub.send({"red.center": [0.1, 0.2, 0.3]})
    assert wait_for(lambda: r.received == 1 and r.drops["future"] == 1)
    np.testing.assert_allclose(r.latest()["red.center"].position, [0.1, 0.2, 0.3])
    pub.send({"red.center": [0.4, 0.5, 0.6]})  # later messages are not shadowed
    assert wait_for(lambda: r.received == 2)
    np.testing.assert_allclose(r.latest()["red.center"].position, [0.4, 0.5, 0.6])
    assert r.stats()["drops"] == {"future": 1}
    pub.close()


def test_receipt_aged_sender_cannot_pin_a_keypoint_past_max_age(receiver):
    r = receiver(age_from="receipt", max_age=0.1)
    pub = KeypointPublisher("127.0.0.1", r.port)
    pub.send({"a.p": [9, 9, 9]}, t=1e9)  # the sender clock is not checked in receipt mode
    assert wait_for(lambda: r.received == 1)
    pub.send({"a.p": [1, 1, 1]}, t=5.0)  # older stamp: reordered, ignored while fresh
    assert wait_for(lambda: r.received == 2)
    np.testing.assert_allclose(r.latest()["a.p"].position, [9, 9, 9])
    time.sleep(0.15)  # the pinned sample is now stale: any arrival replaces it
    pub.send({"a.p": [1, 1, 1]}, t=5.0)
    assert wait_for(lambda: r.received == 3)
    np.testing.assert_allclose(r.latest()["a.p"].position, [1, 1, 1])
    pub.close()


def test_hostile_datagrams_never_kill_the_receiver(receiver):
    r = receiver(frames={"cam": (0, 0, 0, 0, 0, 0)})  # max_datagram 16384 by default
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for line in HOSTILE:
        sock.sendto(line, ("127.0.0.1", r.port))
    sock.sendto(b"x" * 20000, ("127.0.0.1", r.port))  # over the size cap
    n_bad = len(HOSTILE) + 1
    assert wait_for(lambda: r.dropped == n_bad)
    assert r.drops["too_large"] == 1 and r.drops["not_json"] == 2
    assert r.fault() is None and r.error is None
    sock.sendto(encode_message({"red.center": [0.1, 0.2, 0.3]}), ("127.0.0.1", r.port))
    assert wait_for(lambda: "red.center" in r.latest())  # still alive and listening
    sock.close()


@pytest.fixture(scope="module")
def live_receiver():
    r = KeypointReceiver(KeypointStreamConfig(host="127.0.0.1", port=0, max_datagram=1024))
    r.start()
    yield r
    r.stop()


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(datagram=st.binary(max_size=2048) | json_values.map(lambda v: json.dumps(v).encode()))
def test_fuzz_live_receiver_on_loopback(live_receiver, datagram):
    """Random datagrams to a live receiver on 127.0.0.1: each is counted (kept or dropped by
    reason), the thread stays alive, and a good message after it still gets through."""
    r = live_receiver
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    before = r.received + r.dropped
    lines = [x for x in datagram.splitlines() if x.strip()]
    sock.sendto(datagram, ("127.0.0.1", r.port))
    sock.sendto(encode_message({"z.z": [0, 0, 0]}), ("127.0.0.1", r.port))
    expect = 1 + (1 if len(datagram) > 1024 else len(lines))
    assert wait_for(lambda: r.received + r.dropped >= before + expect)
    assert r.error is None and r.fault() is None
    sock.close()


def test_dead_or_silent_receiver_is_a_fault(receiver):
    r = receiver(silence_timeout=0.2)
    assert r.fault() is None
    assert wait_for(lambda: r.fault() is not None, 1.0)
    assert "silent" in r.fault() and f"udp 127.0.0.1:{r.port}" in r.fault()
    r2 = receiver()
    r2._sock.close()  # the socket dies under the thread
    assert wait_for(lambda: r2.fault() is not None, 1.0)
    assert "receiver stopped" in r2.fault()
