"""A run directory as an MCAP file of standard ROS 2 messages (Foxglove, ``ros2 bag``).

Messages are CDR-encoded with their ROS 2 message definitions (``ros2msg`` schemas) written
through ``mcap-ros2-support``, so no gocmpc code is needed to read the file:

=========================  =============================  ====================================
topic                      type                           what
=========================  =============================  ====================================
``/tf_static``             tf2_msgs/msg/TFMessage         ``world`` -> ``<agent>/base``
``/tf``                    tf2_msgs/msg/TFMessage         ``world`` -> ``<agent>/tcp`` (the
                                                          tool frame) and ``world`` ->
                                                          ``<object>/<keypoint>``, per cycle
``/joint_states``          sensor_msgs/msg/JointState     ``<agent>/<joint>`` positions, rad
                                                          (arms whose joints were logged)
``/<agent>/command``       geometry_msgs/msg/PoseStamped  the first short-horizon target
``/<agent>/horizon``       nav_msgs/msg/Path              the short-horizon plan
``/<agent>/spline``        nav_msgs/msg/Path              the timed spline from now
``/<agent>/waypoints``     nav_msgs/msg/Path              remaining nodes' waypoints, in order
``/events``                rcl_interfaces/msg/Log         grasps, releases, completions, ...
                                                          (``name`` is the event kind)
``/timing/<part>``         std_msgs/msg/Float64           cycle and subproblem wall times, s
=========================  =============================  ====================================

Stamps are simulated time (s since the start of the run) in the ``header.stamp`` and the
MCAP log time; positions in metres in the ``world`` frame, orientations as quaternions of
the tool frame (z down at the neutral orientation, as the controller's angles say).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gocmpc.errors import ExportError
from gocmpc.ir.scene import rotation_matrix
from gocmpc.mpc.events import WARNINGS

WORLD = "world"
UR5E_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
NEUTRAL = np.diag([1.0, -1.0, -1.0])  # the tool frame at zero angles: z down
TIMING_PARTS = ("total", "waypoints", "timing", "horizon")

# ROS 2 message definitions (the .msg text of the standard interfaces, without comments and
# constants' documentation); each schema carries the definitions it depends on.
_MSG = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x\nfloat64 y\nfloat64 z\nfloat64 w",
    "geometry_msgs/Transform": "geometry_msgs/Vector3 translation\n"
                               "geometry_msgs/Quaternion rotation",
    "geometry_msgs/TransformStamped": "std_msgs/Header header\nstring child_frame_id\n"
                                      "geometry_msgs/Transform transform",
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\ngeometry_msgs/Pose pose",
    "nav_msgs/Path": "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses",
    "sensor_msgs/JointState": "std_msgs/Header header\nstring[] name\nfloat64[] position\n"
                              "float64[] velocity\nfloat64[] effort",
    "rcl_interfaces/Log": "byte DEBUG=10\nbyte INFO=20\nbyte WARN=30\nbyte ERROR=40\n"
                          "byte FATAL=50\nbuiltin_interfaces/Time stamp\nuint8 level\n"
                          "string name\nstring msg\nstring file\nstring function\n"
                          "uint32 line",
    "std_msgs/Float64": "float64 data",
}
_DEPS = {
    "std_msgs/Header": ("builtin_interfaces/Time",),
    "geometry_msgs/Transform": ("geometry_msgs/Vector3", "geometry_msgs/Quaternion"),
    "geometry_msgs/TransformStamped": ("std_msgs/Header", "geometry_msgs/Transform"),
    "tf2_msgs/TFMessage": ("geometry_msgs/TransformStamped",),
    "geometry_msgs/Pose": ("geometry_msgs/Point", "geometry_msgs/Quaternion"),
    "geometry_msgs/PoseStamped": ("std_msgs/Header", "geometry_msgs/Pose"),
    "nav_msgs/Path": ("std_msgs/Header", "geometry_msgs/PoseStamped"),
    "sensor_msgs/JointState": ("std_msgs/Header",),
    "rcl_interfaces/Log": ("builtin_interfaces/Time",),
}


def msgdef(name: str) -> str:
    """The ``ros2msg`` schema text of ``name`` (``pkg/Type``): its definition, then each
    dependency once after a ``MSG:`` separator, as ``ros2 bag`` writes them."""
    order: list[str] = []

    def visit(n: str) -> None:
        for d in _DEPS.get(n, ()):
            if d not in order:
                order.append(d)
                visit(d)

    visit(name)
    parts = [_MSG[name]] + [f"{'=' * 80}\nMSG: {d}\n{_MSG[d]}" for d in order]
    return "\n".join(parts) + "\n"


@dataclass(frozen=True)
class ExportStats:
    """What an export wrote: message count and topics."""

    messages: int
    topics: tuple[str, ...]


def _stamp(t: float) -> dict[str, int]:
    ns = int(round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def _quat(rotation: np.ndarray) -> dict[str, float]:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}


def _xyz(p) -> dict[str, float]:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


class _Out:
    def __init__(self, writer):
        self.w = writer
        self.schemas: dict[str, Any] = {}
        self.count = 0
        self.topics: list[str] = []

    def write(self, topic: str, kind: str, message: dict, t: float) -> None:
        schema = self.schemas.get(kind)
        if schema is None:
            pkg, name = kind.split("/")
            schema = self.schemas[kind] = self.w.register_msgdef(f"{pkg}/msg/{name}",
                                                                 msgdef(kind))
        ns = int(round(t * 1e9))
        self.w.write_message(topic, schema, message, log_time=ns, publish_time=ns)
        self.count += 1
        if topic not in self.topics:
            self.topics.append(topic)


def _header(t: float, frame: str = WORLD) -> dict:
    return {"stamp": _stamp(t), "frame_id": frame}


def _path(t: float, points, orientation=_IDENTITY) -> dict:
    return {"header": _header(t), "poses": [
        {"header": _header(t), "pose": {"position": _xyz(p), "orientation": orientation}}
        for p in points]}


def _cycle(out: _Out, rec: Mapping[str, Any]) -> None:
    t = float(rec["t"])
    angles = rec.get("angles", {})
    transforms = []
    tools = {}
    for agent, pos in rec.get("measured", {}).items():
        tool = rotation_matrix(np.asarray(angles.get(agent, (0, 0, 0)), float)) @ NEUTRAL
        tools[agent] = _quat(tool)
        transforms.append({"header": _header(t), "child_frame_id": f"{agent}/tcp",
                           "transform": {"translation": _xyz(pos), "rotation": tools[agent]}})
    for key, p in rec.get("keypoints", {}).items():
        if p is None or None in p:
            continue  # not seen this cycle
        transforms.append({"header": _header(t), "child_frame_id": key.replace(".", "/"),
                           "transform": {"translation": _xyz(p), "rotation": _IDENTITY}})
    out.write("/tf", "tf2_msgs/TFMessage", {"transforms": transforms}, t)
    joints = rec.get("joints", {})
    if joints:
        names, values = [], []
        for agent, q in joints.items():
            names += [f"{agent}/{j}" for j in UR5E_JOINTS[:len(q)]]
            values += [float(v) for v in q]
        out.write("/joint_states", "sensor_msgs/JointState",
                  {"header": _header(t), "name": names, "position": values, "velocity": [],
                   "effort": []}, t)
    for agent, p in rec.get("commanded", {}).items():
        out.write(f"/{agent}/command", "geometry_msgs/PoseStamped",
                  {"header": _header(t), "pose": {"position": _xyz(p),
                                                  "orientation": tools.get(agent, _IDENTITY)}},
                  t)
    for key, name in (("plan", "horizon"), ("spline", "spline")):
        for agent, pts in rec.get(key, {}).items():
            out.write(f"/{agent}/{name}", "nav_msgs/Path", _path(t, pts), t)
    for agent, seq in rec.get("waypoints", {}).items():
        out.write(f"/{agent}/waypoints", "nav_msgs/Path", _path(t, [p for _, p in seq]), t)
    for e in rec.get("events", []):
        text = " ".join(str(x) for x in (e.get("node"), e.get("agent"), e.get("detail")) if x)
        out.write("/events", "rcl_interfaces/Log",
                  {"stamp": _stamp(t), "level": 30 if e["kind"] in WARNINGS else 20,
                   "name": e["kind"], "msg": text, "file": "", "function": "", "line": 0}, t)
    for part in TIMING_PARTS:
        if part in rec.get("times", {}):
            out.write(f"/timing/{part}", "std_msgs/Float64",
                      {"data": float(rec["times"][part])}, t)


def export_mcap(run, target: Path, on_record: Callable[[], None] | None = None
                ) -> ExportStats:
    """Write the loaded run (:class:`gocmpc.viz.rundir.RunDir`) to ``target`` (module
    docstring). Written beside it and renamed at the end: a failed export leaves no file."""
    try:
        from mcap_ros2.writer import Writer
    except ImportError:
        raise ExportError("MCAP export needs the mcap packages: pip install 'gocmpc[mcap]'") \
            from None
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        with tmp.open("wb") as f:
            writer = Writer(f)
            out = _Out(writer)
            writer.add_metadata("gocmpc", {"task": run.goc.name, "run": run.path.name,
                                           **{k: str(v) for k, v in run.summary.items()}})
            t0 = float(run.records[0]["t"])
            bases = []
            for a in run.goc.agents:
                base = np.asarray(a.base, float)
                bases.append({"header": _header(t0), "child_frame_id": f"{a.name}/base",
                              "transform": {"translation": _xyz(base[:3]),
                                            "rotation": _quat(rotation_matrix(base[3:6]))}})
            out.write("/tf_static", "tf2_msgs/TFMessage", {"transforms": bases}, t0)
            for rec in run.records:
                _cycle(out, rec)
                if on_record is not None:
                    on_record()
            writer.finish()
        os.replace(tmp, target)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise ExportError(f"cannot write '{target}': {e.strerror or e}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return ExportStats(out.count, tuple(out.topics))
