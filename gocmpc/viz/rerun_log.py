"""A run in rerun's viewer: arms, objects, keypoints, plans, events, timings and the GoC.

:class:`RerunLog` takes one log record per cycle (:func:`gocmpc.mpc.runner.record`, the
lines of a run directory's ``log.jsonl``), so a live run (``gocmpc run --rerun``) and a
replay (``gocmpc replay RUN_DIR``) log the same entities:

==============================  ==========================================================
entity                          what
==============================  ==========================================================
``world/arms/<agent>``          the UR5e URDF (gocmpc/data/ur5e), posed by joint states
``world/agents/<agent>``        the TCP: a frame (position + angles) and a sphere, red
                                while the gripper is closed (every agent; point agents
                                have only this)
``world/objects/<object>``      each rigid object's shape at its ``center`` keypoint
``world/keypoints``             every observed keypoint, labelled ``object.keypoint``
``world/plan/<agent>/...``      ``waypoints`` (remaining nodes, labelled), ``spline`` (the
                                timed spline from now), ``horizon`` (the short-horizon plan)
``events``                      grasps, releases, completions, re-opened nodes, assignment
                                changes, failures: a text log on the timeline
``timing/<part>``               cycle and subproblem wall times, ms
``goc``                         the graph of constraints; done nodes green, active yellow,
                                pending grey
``camera/...``                  with ``--camera``: the camera's segmentation image and the
                                keypoints projected into it
==============================  ==========================================================

Timelines: ``cycle`` (one step per controller cycle) and ``sim_time`` (simulated seconds).
The layout is a fixed blueprint (:func:`blueprint`), not the viewer's heuristic default.
Frames: world z up, metres; the arms' URDF is placed at each agent's base pose.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from gocmpc.errors import ExportError
from gocmpc.geometry.bodies import FINGER_OPEN  # m: fingers are shown open unless closed
from gocmpc.ir.goc import Goc
from gocmpc.ir.scene import rotation_matrix
from gocmpc.mpc.events import RECORDED, WARNINGS

log = logging.getLogger(__name__)

APP_ID = "gocmpc"
TIMING_PARTS = ("total", "waypoints", "timing", "horizon")
#: UR5e joint names in gocmpc/data/ur5e/ur5e.urdf, in the order AgentState.joints uses
UR5E_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
NODE_COLORS = {"done": (60, 170, 80), "active": (240, 190, 40), "pending": (150, 150, 150)}
TCP_RADIUS = 0.02  # m
GRAPH_COLUMN, GRAPH_ROW = 220.0, 50.0  # graph-view units between plan steps / stages
WORLD_FRAME = "tf#/world"  # rerun's implicit frame of the entity "world"


def _rerun():
    try:
        import rerun as rr
        import rerun.blueprint as rrb
    except ImportError:
        raise ExportError("rerun logging needs rerun-sdk: pip install 'gocmpc[viz]'") from None
    return rr, rrb


def ur5e_urdf() -> Path:
    """The UR5e URDF shipped with gocmpc."""
    return Path(str(resources.files("gocmpc") / "data" / "ur5e" / "ur5e.urdf"))


def blueprint(goc: Goc | None = None, camera: bool = False):
    """The fixed layout: the 3D scene on the left (looking at the agents' bases and the
    objects from the front, URDF collision shapes hidden); GoC, camera, timings and events on
    the right; the time panel on ``sim_time``."""
    _, rrb = _rerun()
    eye = None
    if goc is not None:
        points = [a.base_position for a in goc.agents] + [np.asarray(a.start, float)
                                                          for a in goc.agents]
        target = np.mean(points, axis=0)
        span = max(float(np.ptp(np.array(points), axis=0).max()), 0.5)
        target[2] = 0.1
        eye = rrb.EyeControls3D(position=target + span * np.array([1.6, -0.9, 1.0]),
                                look_target=target, eye_up=[0.0, 0.0, 1.0])
    side = [rrb.GraphView(origin="goc", name="graph of constraints")]
    if camera:
        side.append(rrb.Spatial2DView(origin="camera", name="camera"))
    side += [rrb.TimeSeriesView(origin="timing", name="cycle time (ms)"),
             rrb.TextLogView(origin="events", name="events")]
    scene = rrb.Spatial3DView(origin="world", name="scene", eye_controls=eye,
                              contents=["+ /world/**",
                                        "- /world/arms/*/ur5e/collision_geometries/**"])
    return rrb.Blueprint(
        rrb.Horizontal(scene, rrb.Vertical(*side), column_shares=[3, 2]),
        rrb.TimePanel(state="expanded", timeline="sim_time"), collapse_panels=True)


class RerunLog:
    """Log one run to a viewer (``spawn``) and/or an ``.rrd`` file (``save``).

    ``save`` is written to a temporary file beside it and renamed by :meth:`close`, so a
    run that dies leaves no half-written recording under that name.
    """

    def __init__(self, goc: Goc, *, spawn: bool = False, save: Path | None = None,
                 camera: bool = False, recording_id: str | None = None):
        rr, _ = _rerun()
        self.rr = rr
        self.goc = goc
        self.save = save
        self._tmp: Path | None = None
        self.rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
        if save is not None:
            self._tmp = save.with_name(f".{save.name}.{os.getpid()}.tmp")
            try:
                self._tmp.parent.mkdir(parents=True, exist_ok=True)
                self.rec.save(str(self._tmp), default_blueprint=blueprint(goc, camera))
            except Exception as e:  # noqa: BLE001 - rerun raises its own kinds for I/O
                raise ExportError(f"cannot write '{save}': {e}") from None
        if spawn:
            if not any(os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY")) and \
                    sys.platform.startswith("linux"):
                raise ExportError("the rerun viewer needs a display (DISPLAY is not set); "
                                  "--rerun-save FILE.rrd writes a recording instead")
            try:
                self.rec.spawn(default_blueprint=blueprint(goc, camera))
            except Exception as e:  # noqa: BLE001
                raise ExportError(f"cannot start the rerun viewer: {e}") from None
        #: why logging stopped (a viewer closed mid-run), or None; a viewer never stops a run
        self.failed: str | None = None
        self._urdf: dict[str, Any] = {}
        self._remaining: tuple[str, ...] | None = None
        self._cycle = 0
        self._static()

    # ------------------------------------------------------------------ static
    def _static(self) -> None:
        rr, rec = self.rr, self.rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for a in self.goc.agents:
            rec.log(f"world/bases/{a.name}", rr.Points3D([a.base_position], radii=0.03,
                                                          labels=[a.name],
                                                          colors=[(90, 90, 100)]),
                    static=True)
        nodes = self.goc.nodes
        self._positions = self._layout()
        rec.log("goc", rr.GraphNodes(nodes, labels=nodes, positions=self._positions),
                static=True)
        rec.log("goc", rr.GraphEdges(list(self.goc.graph.edges), graph_type="directed"),
                static=True)
        for part in TIMING_PARTS:
            rec.log(f"timing/{part}", rr.SeriesLines(names=part), static=True)

    def _layout(self) -> list[tuple[float, float]]:
        """Graph-view positions of :meth:`Goc.nodes`: one column per plan step (in plan
        order), its stages top to bottom; a fixed layout reads better than the viewer's
        force-directed one and stays put while node colours change."""
        steps: dict[str, list[str]] = {}
        for n in self.goc.graph.nodes:  # insertion order: the plan's
            steps.setdefault(self.goc.node(n).step, []).append(n)
        where = {n: (GRAPH_COLUMN * i, GRAPH_ROW * j)
                 for i, members in enumerate(steps.values()) for j, n in enumerate(members)}
        return [where[n] for n in self.goc.nodes]

    def _arm(self, agent: str):
        """The agent's URDF tree, logged once at its base pose (first time it has joints)."""
        if agent in self._urdf:
            return self._urdf[agent]
        from rerun.urdf import UrdfTree

        rr = self.rr
        tree = UrdfTree.from_file_path(ur5e_urdf(), f"world/arms/{agent}",
                                       frame_prefix=f"{agent}/")
        tree.log_to_recording(self.rec)
        info = self.goc.agent(agent)
        base = np.asarray(info.base, float)
        self.rec.log(f"world/arms/{agent}/base",
                     rr.Transform3D(translation=base[:3], mat3x3=rotation_matrix(base[3:6]),
                                    parent_frame=WORLD_FRAME,
                                    child_frame=f"{agent}/{tree.root_link().name}"),
                     static=True)
        self._urdf[agent] = tree
        return tree

    # ------------------------------------------------------------------ per cycle
    def log_record(self, rec: Mapping[str, Any], image=None) -> None:
        """Log one cycle's record; ``image`` is an optional camera frame
        ``(body ids (H, W), pixels (n, 2), labels)``. If rerun fails (the viewer was closed,
        the disk is full) logging stops and :attr:`failed` says why: the run goes on."""
        if self.failed is not None:
            return
        try:
            self._log_record(rec, image)
        except Exception as e:  # noqa: BLE001 - rerun raises its own kinds
            self.failed = f"{type(e).__name__}: {e}"
            log.warning("rerun logging stopped: %s", self.failed)

    def _log_record(self, rec: Mapping[str, Any], image) -> None:
        rr, out = self.rr, self.rec
        out.set_time("cycle", sequence=self._cycle)
        out.set_time("sim_time", duration=float(rec["t"]))
        self._cycle += 1
        self._agents(rec)
        self._objects(rec)
        self._plans(rec)
        self._graph(rec)
        for part in TIMING_PARTS:
            if part in rec.get("times", {}):
                out.log(f"timing/{part}", rr.Scalars(1e3 * float(rec["times"][part])))
        for e in rec.get("events", []):
            if e.get("kind") in RECORDED:
                text = " ".join(str(x) for x in (e["kind"], e.get("node") or "",
                                                 e.get("agent") or "", e.get("detail") or "")
                                if x)
                level = "WARN" if e["kind"] in WARNINGS else "INFO"
                out.log("events", rr.TextLog(text, level=level))
        if image is not None:
            body, pixels, labels = image
            out.log("camera/image", rr.SegmentationImage(np.asarray(body, np.int32) + 1))
            out.log("camera/keypoints", rr.Points2D(pixels, labels=labels, radii=2.0,
                                                    colors=[(255, 60, 60)]))

    def _agents(self, rec: Mapping[str, Any]) -> None:
        rr, out = self.rr, self.rec
        angles = rec.get("angles", {})
        closed = rec.get("gripper", {})
        for agent, pos in rec.get("measured", {}).items():
            rpy = np.asarray(angles.get(agent, (0.0, 0.0, 0.0)), float)
            # the neutral tool points down: angles are relative to a flip about x
            tool = rotation_matrix(rpy) @ np.diag([1.0, -1.0, -1.0])
            path = f"world/agents/{agent}"
            out.log(path, rr.Transform3D(translation=pos, mat3x3=tool),
                    rr.TransformAxes3D(0.08))
            color = (220, 50, 50) if closed.get(agent) else (60, 120, 220)
            out.log(f"{path}/tcp", rr.Points3D([[0.0, 0.0, 0.0]], radii=TCP_RADIUS,
                                               colors=[color], labels=[agent]))
        for agent, q in rec.get("joints", {}).items():
            if self.goc.agent(agent).kind != "ur5e" or len(q) < len(UR5E_JOINTS):
                continue
            tree = self._arm(agent)
            values = dict(zip(UR5E_JOINTS, q, strict=False))
            finger = 0.0 if closed.get(agent) else FINGER_OPEN
            values |= {"finger_left": finger, "finger_right": finger}
            for name, value in values.items():
                joint = tree.get_joint_by_name(name)
                if joint is not None:
                    out.log(f"world/arms/{agent}/joints/{name}",
                            joint.compute_transform(float(value), clamp=True))

    def _objects(self, rec: Mapping[str, Any]) -> None:
        rr, out = self.rr, self.rec
        kps = {k: v for k, v in rec.get("keypoints", {}).items()
               if v is not None and None not in v}
        if kps:
            out.log("world/keypoints", rr.Points3D(list(kps.values()), labels=list(kps),
                                                   radii=0.006, colors=[(255, 140, 0)]))
        for o in self.goc.objects:
            centre = kps.get(f"{o.name}.center")
            if centre is None or o.shape in ("cloth", "point"):
                continue
            color = _rgb(o.color)
            path = f"world/objects/{o.name}"
            size = [float(s) for s in o.size]
            if o.shape == "box":
                out.log(path, rr.Boxes3D(centers=[centre], half_sizes=[np.array(size[:3]) / 2],
                                         colors=[color], labels=[o.name]))
            elif o.shape in ("cylinder", "cup"):
                out.log(path, rr.Cylinders3D(centers=[centre], radii=[size[0]],
                                             lengths=[size[1]], colors=[color],
                                             labels=[o.name]))
            else:  # sphere
                out.log(path, rr.Ellipsoids3D(centers=[centre], half_sizes=[[size[0]] * 3],
                                              colors=[color], labels=[o.name]))

    def _plans(self, rec: Mapping[str, Any]) -> None:
        rr, out = self.rr, self.rec
        for agent, seq in rec.get("waypoints", {}).items():
            path = f"world/plan/{agent}/waypoints"
            if seq:
                # only the next node is labelled: a label per node hides the scene
                labels = [seq[0][0]] + [""] * (len(seq) - 1)
                out.log(path, rr.Points3D([p for _, p in seq], labels=labels,
                                          radii=0.01, colors=[(180, 60, 200)]))
            else:
                out.log(path, rr.Clear(recursive=False))
        for key, color in (("spline", (180, 60, 200)), ("plan", (40, 200, 200))):
            name = "horizon" if key == "plan" else key
            for agent, pts in rec.get(key, {}).items():
                out.log(f"world/plan/{agent}/{name}",
                        rr.LineStrips3D([pts], colors=[color],
                                        radii=0.003 if key == "spline" else 0.005))

    def _graph(self, rec: Mapping[str, Any]) -> None:
        remaining = tuple(rec.get("remaining", ()))
        if remaining == self._remaining:
            return  # nodes change colour only when the remaining set does
        self._remaining = remaining
        left = set(remaining)
        graph = self.goc.graph
        colors = []
        for n in self.goc.nodes:
            if n not in left:
                state = "done"
            elif all(p not in left for p in graph.predecessors(n)):
                state = "active"
            else:
                state = "pending"
            colors.append(NODE_COLORS[state])
        self.rec.log("goc", self.rr.GraphNodes(self.goc.nodes, labels=self.goc.nodes,
                                               positions=self._positions, colors=colors))

    # ------------------------------------------------------------------ end
    def close(self, ok: bool = True) -> Path | None:
        """Flush; move the recording into place (``ok``) or delete it. Returns its path."""
        try:
            self.rec.flush()
            self.rec.disconnect()
        except Exception as e:  # noqa: BLE001 - a viewer gone at the end loses nothing saved
            self.failed = self.failed or f"{type(e).__name__}: {e}"
        if self._tmp is None:
            return None
        if ok:
            os.replace(self._tmp, self.save)
            return self.save
        self._tmp.unlink(missing_ok=True)
        return None


def _rgb(name: str | None) -> tuple[int, int, int]:
    from matplotlib.colors import to_rgb

    try:
        r, g, b = to_rgb(name or "grey")
    except ValueError:
        r, g, b = to_rgb("grey")
    return int(255 * r), int(255 * g), int(255 * b)


def replay(run, *, spawn: bool = False, save: Path | None = None,
           on_record=None) -> Path | None:
    """Log a loaded run directory (:class:`gocmpc.viz.rundir.RunDir`) to rerun; returns the
    saved recording's path. ``on_record()`` is called after each cycle (progress bars)."""
    log = RerunLog(run.goc, spawn=spawn, save=save, recording_id=run.path.name)
    ok = False
    try:
        for rec in run.records:
            log.log_record(rec)
            if on_record is not None:
                on_record()
        ok = True
    finally:
        saved = log.close(ok)
    return saved


def camera_image(backend, keypoints: Mapping[str, Any]):
    """``(body ids (H, W), keypoint pixels (n, 2), labels)`` of a simulator's keypoint camera
    (PyBullet with ``camera=True``) after its last observation, or None without one."""
    camera = getattr(backend, "camera", None)
    frame = getattr(camera, "last_frame", None)
    if frame is None:
        return None
    kps = {k: v for k, v in keypoints.items() if v is not None and np.all(np.isfinite(v))}
    pixels = camera.project(np.array(list(kps.values()), float).reshape(-1, 3))
    return frame[1], pixels, list(kps)
