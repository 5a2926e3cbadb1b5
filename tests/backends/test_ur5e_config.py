"""The lab file: the shipped example loads; mistakes are located errors; frames convert."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gocmpc.backends.ur5e.frames import BaseFrame, matrix_to_rotvec, rotvec_to_matrix
from gocmpc.backends.ur5e.robots import (
    DigitalOutputGripper,
    RobotiqGripper,
    load_robots,
    parse_robots,
)
from gocmpc.errors import SpecError

EXAMPLE = Path(__file__).resolve().parents[2] / "robots" / "lab.yaml"

MINIMAL = """agents:
  left:
    ip: 10.0.0.1
    base: [0, 0, 0, 0, 0, 0]
    workspace: {lower: [0, -1, 0], upper: [1, 1, 1]}
"""


def test_example_lab_file_loads():
    config = load_robots(EXAMPLE)
    assert sorted(config.agents) == ["left", "right"]
    assert isinstance(config.agents["left"].gripper, DigitalOutputGripper)
    assert isinstance(config.agents["right"].gripper, RobotiqGripper)
    assert config.agents["right"].gripper.port == 63352
    assert config.agents["left"].gripper.close_time == 1.0  # s, the defaults, written out
    assert config.agents["right"].gripper.close_time == 2.0
    assert config.source == str(EXAMPLE)
    assert "camera" in config.keypoints.frames


def test_defaults():
    config = parse_robots(MINIMAL)
    arm = config.agents["left"]
    assert arm.servo.frequency == 500 and arm.gripper is None
    assert config.safety.on_workspace_violation == "clamp"


def _error(text: str) -> SpecError:
    with pytest.raises(SpecError) as info:
        parse_robots(text, "lab.yaml")
    return info.value


def test_unknown_key_is_located():
    err = _error(MINIMAL + "    max_sped: 0.3\n")
    d = err.first
    assert "unknown key 'max_sped' in agents.left" in d.message
    assert (d.span.file, d.span.line, d.span.column) == ("lab.yaml", 6, 5)
    assert "^" in err.render()


@pytest.mark.parametrize("extra, where, text", [
    ("    servo: {frequency: 200}\n", (6, 24), "125 or 500"),
    ("    servo: {gain: 5000}\n", (6, 19), "less than or equal to 2000"),
    ("    max_speed: -1\n", (6, 16), "greater than 0"),
    ("    gripper: {kind: digital_output, close_pins: [0], open_pins: [0]}\n", (6, 14),
     "both close_pins and open_pins"),
    ("    gripper: {kind: vacuum}\n", (6, 14), "kind"),
    ("    gripper: {kind: robotiq, close_time: 0}\n", (6, 42), "greater than 0"),
])
def test_bad_values_are_located(extra, where, text):
    d = _error(MINIMAL + extra).first
    assert text in d.message
    assert (d.span.line, d.span.column) == where


def test_box_order_shared_ip_and_missing_key():
    assert "lower must be below upper on axis z" in _error(
        MINIMAL.replace("upper: [1, 1, 1]", "upper: [1, 1, 0]")).first.message
    two = MINIMAL + MINIMAL.split("\n", 1)[1].replace("left", "right")
    assert "share ip 10.0.0.1" in _error(two).first.message
    missing = _error(MINIMAL.replace("    ip: 10.0.0.1\n", "")).first
    assert missing.message == "missing key 'ip' in agents.left"
    assert missing.span.line == 3


def test_missing_file_is_a_spec_error(tmp_path):
    with pytest.raises(SpecError, match="cannot read '.*nope.yaml'"):
        load_robots(tmp_path / "nope.yaml")


def test_binary_file_and_non_finite_values_are_spec_errors(tmp_path):
    binary = tmp_path / "lab.yaml"
    binary.write_bytes(b"agents:\n  left: \xff\xfe\x00\x80\n")
    with pytest.raises(SpecError, match="not UTF-8"):
        load_robots(binary)
    text = (Path(__file__).resolve().parents[2] / "robots" / "lab.yaml").read_text()
    with pytest.raises(SpecError) as e:
        parse_robots(text.replace("max_age: 0.3", "max_age: .nan"), "lab.yaml")
    assert "keypoints.max_age" in e.value.first.message
    assert e.value.first.span.line == next(i for i, s in enumerate(text.split("\n"), 1)
                                           if "max_age: 0.3" in s)


def test_rotation_vector_round_trip_including_near_pi():
    rng = np.random.default_rng(0)
    for _ in range(200):
        v = rng.normal(size=3)
        v *= rng.uniform(0, np.pi) / np.linalg.norm(v)
        np.testing.assert_allclose(rotvec_to_matrix(matrix_to_rotvec(rotvec_to_matrix(v))),
                                   rotvec_to_matrix(v), atol=1e-9)
    r = rotvec_to_matrix([np.pi, 0, 0])
    np.testing.assert_allclose(rotvec_to_matrix(matrix_to_rotvec(r)), r, atol=1e-12)


def test_base_frame_round_trip_and_tool_down():
    frame = BaseFrame.from_pose([0.2, -0.4, 0.1, 0.0, 0.0, 1.2])
    pose = frame.world_to_base_pose(np.array([0.5, 0.1, 0.3]), np.array([0.1, -0.2, 0.7]))
    p, a = frame.base_pose_to_world(pose)
    np.testing.assert_allclose(p, [0.5, 0.1, 0.3], atol=1e-12)
    np.testing.assert_allclose(a, [0.1, -0.2, 0.7], atol=1e-9)
    neutral = frame.world_to_base_pose(np.array([0.5, 0.1, 0.3]), np.zeros(3))
    tool_z_world = frame.rotation @ rotvec_to_matrix(neutral[3:])[:, 2]
    np.testing.assert_allclose(tool_z_world, [0, 0, -1], atol=1e-12)
