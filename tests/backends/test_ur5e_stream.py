"""The UDP keypoint stream: parsing, staleness, frames, bad input, and the replay publisher."""

from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
import pytest

from gocmpc.backends.ur5e.robots import KeypointStreamConfig
from gocmpc.backends.ur5e.stream import (
    KeypointPublisher,
    KeypointReceiver,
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
