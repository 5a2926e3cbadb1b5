"""``gocmpc run --backend ur5e`` and ``gocmpc check-robots`` against the fake arms.

The CLI picks the fakes through ``GOCMPC_FAKE_RTDE=1``; keypoints arrive over UDP on
127.0.0.1 from a publisher thread in the test, as a user's tracker would send them.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from gocmpc.backends.ur5e import fake
from gocmpc.backends.ur5e.stream import KeypointPublisher
from gocmpc_cli.common import load_goc
from gocmpc_cli.main import app

ROOT = Path(__file__).resolve().parents[2]
SPEC = ROOT / "specs" / "block_stacking.yaml"

# the spec's agents' bases; generous boxes; servo watchdogs loose enough for a loaded CI box
# (at 2 Hz the fake arm's watchdog fired twice in ~13 full suites, sessions 8-9: the servo
# thread went 0.5 s without the GIL - an open problem of issue 11, not of these tests).
# Both fake arms start at the centre of the same box, i.e. inside each other: the arm-to-arm
# clearance check (tests/backends/test_ur5e_clearance.py) is off for this rig.
LAB = """
agents:
  left:
    ip: 10.0.0.1
    base: [0.0, -0.5, 0.0, 0.0, 0.0, 0.0]
    gripper: {{kind: digital_output, close_pins: [0], open_pins: [1]}}
    max_speed: 0.5
    max_accel: 2.0
    workspace: {{lower: [0.0, -0.75, 0.0], upper: [0.8, 0.75, 0.5]}}
    servo: {{frequency: 125}}
  right:
    ip: 10.0.0.2
    base: [0.0, 0.5, 0.0, 0.0, 0.0, 0.0]
    gripper: {{kind: robotiq}}
    max_speed: 0.5
    max_accel: 2.0
    workspace: {{lower: [0.0, -0.75, 0.0], upper: [0.8, 0.75, 0.5]}}
    servo: {{frequency: 125}}
# silence_timeout: the fake tracker is a thread of this process, and a long solver call that
# holds the interpreter silences it; a real tracker is another process
keypoints: {{host: 127.0.0.1, port: {port}, max_age: 0.5, startup_timeout: 3.0,
            silence_timeout: 30.0}}
safety: {{plan_deadline: 0.5, max_servo_gap: 0.5, watchdog_frequency: 1.0, min_clearance: null}}
"""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def write_lab(tmp_path: Path) -> tuple[Path, int]:
    port = free_port()
    path = tmp_path / "lab.yaml"
    path.write_text(LAB.format(port=port))
    return path, port


class Tracker:
    """Publishes the scene's (static) keypoints at 30 Hz until closed."""

    def __init__(self, port: int):
        _, goc = load_goc(SPEC)
        self.points = goc.sample_scene(0).keypoints()
        self.pub = KeypointPublisher("127.0.0.1", port)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stop.wait(1 / 30):
            self.pub.send(self.points)

    def close(self):
        self.stop.set()
        self.thread.join()
        self.pub.close()


@pytest.fixture
def labs(monkeypatch):
    """Every FakeLab the CLI makes (so a test can look at the fake arms afterwards)."""
    made = []
    original = fake.FakeLab.for_config.__func__

    def record(cls, config):
        lab = original(cls, config)
        made.append(lab)
        return lab

    monkeypatch.setattr(fake.FakeLab, "for_config", classmethod(record))
    monkeypatch.setenv("GOCMPC_FAKE_RTDE", "1")
    return made


def test_ur5e_needs_a_lab_file():
    r = CliRunner().invoke(app, ["run", str(SPEC), "--backend", "ur5e"])
    assert r.exit_code == 2
    assert "--robots" in r.output


def test_robots_option_is_only_for_ur5e(tmp_path):
    r = CliRunner().invoke(app, ["run", str(SPEC), "--backend", "kinematic", "--dry-run",
                                 "--out", str(tmp_path / "r")])
    assert r.exit_code == 2
    assert "ur5e" in r.output


@pytest.mark.slow
def test_dry_run_plans_and_logs_but_moves_nothing(tmp_path, labs):
    lab, port = write_lab(tmp_path)
    out = tmp_path / "run"
    tracker = Tracker(port)
    try:
        r = CliRunner().invoke(app, ["run", str(SPEC), "--backend", "ur5e", "--robots", str(lab),
                                     "--dry-run", "--time-limit", "3", "--out", str(out)])
    finally:
        tracker.close()
    assert r.exit_code == 0, r.output
    assert "dry run: nothing was moved" in r.output
    summary = json.loads((out / "summary.json").read_text())
    # the robot's clock is the wall clock: how many cycles fit in 3 s depends on the machine's
    # load, so the test asks only that the loop went on past its first cycle
    assert summary["dry_run"] is True and summary["success"] is False and summary["cycles"] >= 2
    lines = [json.loads(x) for x in (out / "log.jsonl").read_text().splitlines()]
    assert len(lines) == summary["cycles"]
    assert set(lines[-1]["commanded"]) == {"left", "right"}  # it planned for both arms
    assert (out / "safety.jsonl").exists()
    (made,) = labs
    for arm in made.arms.values():
        assert arm.motion_calls() == []  # no servoL, servoStop, setTcp, outputs, gripper
        assert arm.control_count == 0  # the control script was never uploaded
        assert "getActualTCPPose" in arm.call_names()  # but the arm was read


def test_dry_run_without_a_tracker_fails_with_exit_3(tmp_path, labs):
    lab, _ = write_lab(tmp_path)
    text = lab.read_text().replace("startup_timeout: 3.0", "startup_timeout: 0.2")
    lab.write_text(text)
    r = CliRunner().invoke(app, ["run", str(SPEC), "--backend", "ur5e", "--robots", str(lab),
                                 "--dry-run", "--out", str(tmp_path / "run")])
    assert r.exit_code == 3
    assert "no fresh keypoints" in r.output and "Traceback" not in r.output


@pytest.mark.slow
def test_robot_failure_exits_3_naming_the_arm(tmp_path, labs):
    lab, port = write_lab(tmp_path)
    out = tmp_path / "run"
    tracker = Tracker(port)

    def stop_right_arm():  # a protective stop once the run is under way
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            log = out / "log.jsonl"
            if labs and log.exists() and len(log.read_text().splitlines()) >= 5:
                labs[0].arms["10.0.0.2"].protective_stop()
                return
            time.sleep(0.02)

    stopper = threading.Thread(target=stop_right_arm, daemon=True)
    stopper.start()
    try:
        r = CliRunner().invoke(app, ["run", str(SPEC), "--backend", "ur5e", "--robots", str(lab),
                                     "--time-limit", "20", "--out", str(out)])
    finally:
        stopper.join()
        tracker.close()
    assert r.exit_code == 3, r.output
    assert "arm 'right': protective stop" in r.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["success"] is False and "arm 'right': protective stop" in summary["reason"]
    kinds = {(e["arm"], e["kind"]) for e in map(json.loads, (out / "safety.jsonl").open())}
    assert ("right", "fault") in kinds
    left = labs[0].arms["10.0.0.1"].call_names()
    assert "servoStop" in left and "stopScript" in left  # the healthy arm was stopped too


def test_check_robots_exits_3_when_an_arm_is_not_ready(tmp_path, labs, monkeypatch):
    lab, _ = write_lab(tmp_path)
    original = fake.FakeLab.for_config

    def stopped(config):
        made = original(config)
        made.arms["10.0.0.2"].protective_stop()
        return made

    monkeypatch.setattr(fake.FakeLab, "for_config", stopped)
    r = CliRunner().invoke(app, ["check-robots", str(lab)])
    assert r.exit_code == 3
    assert "left" in r.output and "right" in r.output  # both rows are printed first


@pytest.mark.slow
def test_ctrl_c_stops_every_arm_then_writes_the_log(tmp_path):
    lab, port = write_lab(tmp_path)
    out = tmp_path / "run"
    tracker = Tracker(port)
    env = {**os.environ, "GOCMPC_FAKE_RTDE": "1"}
    cmd = [sys.executable, "-c", "from gocmpc_cli.main import app; app()", "run", str(SPEC),
           "--backend", "ur5e", "--robots", str(lab), "--time-limit", "60", "--out", str(out)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        log = out / "log.jsonl"
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and proc.poll() is None:
            if log.exists() and len(log.read_text().splitlines()) >= 5:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        tracker.close()
    assert proc.returncode == 3, stdout + stderr
    assert "interrupted (Ctrl-C)" in stderr and "Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reason"].startswith("interrupted") and summary["cycles"] >= 5
    assert len(log.read_text().splitlines()) == summary["cycles"]
    events = [json.loads(x) for x in (out / "safety.jsonl").read_text().splitlines()]
    assert {e["arm"] for e in events if e["kind"] == "emergency_stop"} == {"left", "right"}
