"""The lab description file (``robots/lab.yaml``): arms, grippers, limits, keypoint stream.

Everything that is true of the physical lab rather than of a task lives here: each arm's IP
address, where its base sits in the world (calibrated), its tool offset, its gripper wiring,
its speed limits and safe workspace box, the servo settings, and where keypoints arrive.

:func:`load_robots` reads the file and raises :class:`~gocmpc.errors.SpecError` with the
file, line and column of the offending key. Unknown keys are errors: on a real arm a
misspelt limit that is silently ignored is a safety problem.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from gocmpc.errors import Diagnostic, SpecError
from gocmpc.spec.document import Document
from gocmpc.spec.loader import read_text
from gocmpc.spec.yaml_loader import read_yaml

Vec3 = tuple[float, float, float]
Pose6 = tuple[float, float, float, float, float, float]


class _Strict(BaseModel):
    # allow_inf_nan: a .nan or .inf in a lab file (a base, a limit) is an error, never a value
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class DigitalOutputGripper(_Strict):
    """A gripper driven by digital outputs (pneumatic valve, or an electric gripper's I/O).

    Closing drives every ``close_pins`` output active and every ``open_pins`` output inactive;
    opening does the reverse. ``bank`` says which outputs: the control box's standard ones,
    its configurable ones, or the tool flange's.

    ``close_time`` (s): how long the gripper takes from the close command to a firm grip,
    and from the open command to letting go. Outputs cannot tell, so the observation reports
    the gripper closed this long after a close and open this long after an open, and in a
    hand-over (another arm opens in the same command as this one closes) the other arm opens
    this long after this one was told to close; too short drops the object, too long only
    waits.
    """

    kind: Literal["digital_output"]
    bank: Literal["standard", "configurable", "tool"] = "standard"
    close_pins: tuple[Annotated[int, Field(ge=0, le=7)], ...] = Field(min_length=1)
    open_pins: tuple[Annotated[int, Field(ge=0, le=7)], ...] = ()
    active: Literal["high", "low"] = "high"
    close_time: float = Field(1.0, gt=0.0, le=10.0)

    @model_validator(mode="after")
    def _disjoint(self) -> DigitalOutputGripper:
        both = set(self.close_pins) & set(self.open_pins)
        if both:
            raise ValueError(f"pins {sorted(both)} are in both close_pins and open_pins")
        return self


class RobotiqGripper(_Strict):
    """A Robotiq gripper through the Robotiq URCap's socket (``host`` defaults to the arm).

    ``close_time`` (s): the longest a close may take to report an object (the URCap's
    ``OBJ`` status: stopped on contact while closing), and an open to report it opened; the
    observation reports the new state once it is reported, and no report within
    ``close_time`` halts the run. In a hand-over (another arm opens in the same command as
    this one closes) the other arm opens once this gripper reports the object; without the
    report the other arm keeps holding. A full stroke takes about 0.6 s at ``speed`` 255 and several seconds
    at low speeds: raise it with a slow ``speed``.
    """

    kind: Literal["robotiq"]
    host: str | None = None
    port: int = Field(63352, ge=1, le=65535)
    speed: int = Field(255, ge=0, le=255)
    force: int = Field(100, ge=0, le=255)
    close_time: float = Field(2.0, gt=0.0, le=10.0)


class ServoSettings(_Strict):
    """servoL settings: loop rate (Hz), lookahead time (s, 0.03..0.2) and gain (100..2000)."""

    frequency: Literal[125, 500] = 500
    lookahead: float = Field(0.1, ge=0.03, le=0.2)
    gain: float = Field(300.0, ge=100.0, le=2000.0)


class Workspace(_Strict):
    """An axis-aligned box in the world frame (m) the tool centre point must stay inside."""

    lower: Vec3
    upper: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> Workspace:
        bad = [a for a, lo, hi in zip("xyz", self.lower, self.upper, strict=True) if lo >= hi]
        if bad:
            raise ValueError(f"lower must be below upper on axis {', '.join(bad)}")
        return self


class ArmConfig(_Strict):
    """One UR5e arm. ``base`` is [x, y, z, roll, pitch, yaw] of its base in the world (m, rad);
    ``tcp_offset`` the tool centre point in the flange frame, UR style [x, y, z, rx, ry, rz];
    ``neutral`` the tool-down orientation (world rpy) that commanded angles are relative to.
    ``tool_radius`` (m): radius of the capsule from the flange to the TCP that stands for the
    real gripper in the arm-to-arm clearance check (see ``safety.min_clearance``).
    """

    ip: str = Field(min_length=1)
    base: Pose6
    tcp_offset: Pose6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    neutral: Vec3 = (3.141592653589793, 0.0, 0.0)
    gripper: Annotated[DigitalOutputGripper | RobotiqGripper, Field(discriminator="kind")] | None = None
    max_speed: float = Field(0.25, gt=0.0, le=1.0)
    max_accel: float = Field(1.0, gt=0.0, le=5.0)
    max_angular_speed: float = Field(1.0, gt=0.0, le=3.0)
    max_tilt: float = Field(0.8, ge=0.0, le=3.2)
    workspace: Workspace
    servo: ServoSettings = ServoSettings()
    tool_radius: float = Field(0.05, gt=0.0, le=0.3)


class KeypointStreamConfig(_Strict):
    """Where keypoint messages arrive (UDP, JSON lines) and how old they may get (s).

    ``frames`` maps extra frame names a tracker may use to their pose in the world
    [x, y, z, roll, pitch, yaw]; messages in other frames than ``world`` or these are dropped.
    ``watch`` lists keypoints whose staleness stops the arms (default: all the task uses).

    Hostile or broken input: a message stamped more than ``clock_skew`` s in the future
    (``age_from: message``), a coordinate beyond ``max_coordinate`` m, a datagram over
    ``max_datagram`` bytes is dropped and counted. No datagram at all for ``silence_timeout``
    s (a tracker sends ``"keypoints": {}`` as a heartbeat when it sees nothing) is a fault
    that ends the run, as is a receiver thread that died.
    """

    host: str = "127.0.0.1"
    port: int = Field(5005, ge=0, le=65535)
    max_age: float = Field(0.3, gt=0.0)
    startup_timeout: float = Field(2.0, ge=0.0)
    age_from: Literal["message", "receipt"] = "message"
    frames: dict[str, Pose6] = Field(default_factory=dict)
    watch: tuple[str, ...] | None = None
    clock_skew: float = Field(0.05, ge=0.0, le=10.0)
    max_coordinate: float = Field(100.0, gt=0.0)
    max_datagram: int = Field(16384, ge=256, le=65507)
    silence_timeout: float = Field(2.0, gt=0.0)


class SafetyConfig(_Strict):
    """What the safety layer does. Times in s, deceleration in m/s^2.

    ``on_workspace_violation``: ``clamp`` moves offending plan points onto the box,
    ``stop`` refuses the plan, stops the arm and raises :class:`~gocmpc.errors.SafetyError`.
    ``min_clearance`` (m): the closest two arms' bodies (the capsule model of
    :mod:`gocmpc.geometry.bodies`) may come along the commanded plans; plans that would go
    closer are refused. ``on_clearance_violation``: ``hold`` (default) stops every arm where
    it is and waits for plans that keep the clearance (motion resumes from the measured pose),
    and halts the run only after ``max_refusals`` refused commands in a row; ``halt`` halts
    every arm and the run at the first refusal. Either way ends with
    :class:`~gocmpc.backends.ur5e.safety.ClearanceError`.
    ``null`` switches the check off (a rig whose arms cannot reach each other, test rigs).
    """

    plan_deadline: float = Field(0.3, gt=0.0)
    stop_decel: float = Field(2.0, gt=0.0, le=10.0)
    on_workspace_violation: Literal["clamp", "stop"] = "clamp"
    max_servo_gap: float = Field(0.1, gt=0.0)
    watchdog_frequency: float = Field(10.0, gt=0.0)
    min_clearance: float | None = Field(0.02, ge=0.0, le=0.5)
    on_clearance_violation: Literal["hold", "halt"] = "hold"
    max_refusals: int = Field(20, ge=1)


class RobotsConfig(_Strict):
    """The whole lab file; ``source`` is the file it came from (for messages)."""

    agents: dict[str, ArmConfig] = Field(min_length=1)
    keypoints: KeypointStreamConfig = KeypointStreamConfig()
    safety: SafetyConfig = SafetyConfig()
    source: str = "<robots>"

    @model_validator(mode="after")
    def _unique_ips(self) -> RobotsConfig:
        seen: dict[str, str] = {}
        for name, arm in self.agents.items():
            if arm.ip in seen:
                raise ValueError(f"agents '{seen[arm.ip]}' and '{name}' share ip {arm.ip}")
            seen[arm.ip] = name
        return self


def load_robots(path: str | Path) -> RobotsConfig:
    """Read and validate a lab file; every problem is a located :class:`SpecError`."""
    p = Path(path)
    # one reader for every input: not UTF-8 (a binary file), a FIFO, a device or an oversize
    # file is a located SpecError naming the file
    return parse_robots(read_text(p), str(p))


def parse_robots(text: str, file: str = "<robots>") -> RobotsConfig:
    """Validate lab-file YAML text (see :func:`load_robots`)."""
    doc = read_yaml(text, file)
    if not isinstance(doc.data, dict):
        raise SpecError([Diagnostic("a robot file is a mapping with 'agents', 'keypoints', "
                                    "'safety'", doc.span_at(()))], {file: text})
    if "source" in doc.data:
        raise SpecError([Diagnostic("unknown key 'source'", doc.key_span_at(("source",)))],
                        {file: text})
    try:
        return RobotsConfig.model_validate({**doc.data, "source": file})
    except ValidationError as e:
        diags = [_diagnostic(doc, err) for err in e.errors()]
        raise SpecError(diags, {file: text}) from None


def _diagnostic(doc: Document, err: dict[str, Any]) -> Diagnostic:
    # drop pydantic's union-member tags ('digital_output', 'tuple[...]') from the location
    tags = {"digital_output", "robotiq", "DigitalOutputGripper", "RobotiqGripper"}
    path = tuple(p for p in err["loc"] if not (isinstance(p, str) and ("[" in p or p in tags)))
    where = ".".join(str(p) for p in path) or "the file"
    kind = err["type"]
    if kind == "extra_forbidden":
        return Diagnostic(f"unknown key '{path[-1]}' in {'.'.join(map(str, path[:-1])) or 'the file'}",
                          doc.key_span_at(path))
    if kind == "missing":
        return Diagnostic(f"missing key '{path[-1]}' in {'.'.join(map(str, path[:-1])) or 'the file'}",
                          doc.span_at(path[:-1]))
    msg = err["msg"].removeprefix("Value error, ")
    return Diagnostic(f"{where}: {msg}", doc.span_at(path))
