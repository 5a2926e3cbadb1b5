"""Import a ReKep constraint program (a ``vlm_query/<task>/`` directory) as a gocmpc spec.

A ReKep task directory holds ``metadata.json`` (``init_keypoint_positions`` (K, 3) in m,
``num_keypoints``, ``num_stages``, ``grasp_keypoints`` and ``release_keypoints``: one entry
per stage, -1 for none) and, per stage N, ``stageN_subgoal_constraints.txt`` and
``stageN_path_constraints.txt`` with Python cost functions. The functions are translated by
:mod:`gocmpc.importers.rekep_python` (parsed, never run). The result is an ordinary
:class:`TaskSpec` (docs/rekep.md):

* **scene**: keypoint i is object ``kp<i>`` (a block at its metadata position, fixed if no
  stage grasps it; :func:`build_objects`) unless a scene file (``--scene``) declares an
  object with a keypoint named ``kp<i>``, or the grasp/release lists imply that two
  keypoints are one rigid object (a stage releases a keypoint other than the one its arm
  holds);
* **stages** become nodes: stage N of segment ``move_x`` is node ``move_x.stageN``; a stage
  with ``grasp_keypoints[N-1] = i`` grasps i's object on completion, likewise for release;
  subgoal costs are waypoint relations ``<cost> <= T`` (a norm-ball cost in a smooth
  squared form) and path costs path relations, the grasping helper ``holding(?a, obj)``;
* **segments**: the stages from one grasp to the next grasp form an action schema, one plan
  step each. With one agent the steps run in program order by one agent variable; with
  several, segments that share no keypoint one moves and the other reads are independent
  chains, each with its own assignable agent, run in parallel.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from networkx.utils import UnionFind
from pydantic import ValidationError

from gocmpc.errors import Diagnostic, SpecError, UsageError
from gocmpc.importers.rekep_groups import (
    Group,
    Rotation,
    infer_groups,
    needed_rotation,
    parse_objects,
)
from gocmpc.importers.rekep_python import Context, TranslatedFunction, translate_file
from gocmpc.ir.scene import rotation_matrix
from gocmpc.source import Span
from gocmpc.spec import expr as sx
from gocmpc.spec.ast import Dof, ObjectDecl, TaskSpec
from gocmpc.spec.document import pydantic_diagnostic
from gocmpc.spec.loader import read_text
from gocmpc.spec.yaml_loader import read_yaml

Robot = Literal["point", "ur5e"]
CONSTRAINT_KINDS = ("subgoal", "path")
#: generated keypoint objects (``build_objects``): blocks this wide around their keypoints
#: (graspable by the UR5e gripper), standing on the table up to this height, at least this
#: tall when some stage grasps them, else fixed markers at least this thick (m)
BLOCK_WIDTH = 0.04
BLOCK_MAX_HEIGHT = 0.1
BLOCK_MIN_HEIGHT = 0.02
MARKER_MIN_HEIGHT = 0.002
#: colours of the generated blocks, in keypoint order; markers are grey
BLOCK_COLORS = ("red", "blue", "green", "yellow", "orange", "purple", "pink", "brown")
#: agents start this high above the highest keypoint and this far behind (-x) the
#: keypoints' centroid - out of the way of the other arms' work; point agents this far
#: apart in y (m)
START_CLEARANCE = 0.15
START_SETBACK = 0.2
POINT_SPACING = 0.35
#: UR5e arms: bases this far behind (-x) the keypoints' centroid, this far apart in y (m)
UR5E_SETBACK = 0.4
UR5E_SPACING = 0.5
UR5E_REACH = 0.85  # the spec's default reach, m
#: a cost c becomes `c <= DEFAULT_TOLERANCE` (see gocmpc.importers.rekep_python)
DEFAULT_TOLERANCE = 0.01
#: approach, hover and retreat stages this high above grasps and releases (m), as the
#: standard library's pick_place; 0: none
DEFAULT_CLEARANCE = 0.08


@dataclass(frozen=True)
class Metadata:
    """The parsed ``metadata.json``; keypoint positions in m, stage lists 0-based by stage."""

    positions: tuple[tuple[float, float, float], ...]
    num_stages: int
    grasp: tuple[int, ...]
    release: tuple[int, ...]
    file: str

    @property
    def num_keypoints(self) -> int:
        return len(self.positions)


@dataclass(frozen=True)
class SceneObject:
    """A scene object and the ReKep keypoints it carries (index -> keypoint name)."""

    name: str
    decl: dict[str, Any]
    keypoints: dict[int, str]

    def ref(self, i: int) -> tuple[str, ...]:
        """Spec reference of keypoint ``i``: the object alone for a generated point."""
        name = self.keypoints[i]
        return (self.name,) if name == "center" else (self.name, name)


@dataclass(frozen=True)
class Segment:
    """Consecutive stages (1-based numbers) from one grasp up to the next grasp.

    ``moves`` are the keypoint indices of the object grasped (all of them, they move
    together); ``touches`` every keypoint its constraints read, plus ``moves``.
    """

    index: int
    stages: tuple[int, ...]
    carries: str | None
    moves: frozenset[int]
    touches: frozenset[int]
    name: str = ""


@dataclass(frozen=True)
class ImportResult:
    """The emitted spec and what the importer decided on the way (for reports and tests)."""

    spec: TaskSpec
    metadata: Metadata
    functions: tuple[TranslatedFunction, ...]
    objects: tuple[SceneObject, ...]
    segments: tuple[Segment, ...]
    chains: tuple[tuple[int, ...], ...]  # segment indices per chain, in program order
    notes: tuple[str, ...] = field(default_factory=tuple)
    sources: dict[str, str] = field(default_factory=dict)
    groups: tuple[Group, ...] = ()  # rigid groups of the generated objects and why
    rotation: Rotation = field(default_factory=lambda: Rotation("xyz"))
    dof: str = "xyz"

    def step_of_stage(self, stage: int) -> str:
        """The plan step (segment name) holding ReKep stage ``stage`` (1-based)."""
        for s in self.segments:
            if stage in s.stages:
                return s.name
        raise KeyError(stage)


# ----------------------------------------------------------------------------- reading

def _locate(text: str, needle: str) -> tuple[int, int]:
    """1-based line and column of ``needle`` in ``text`` (1, 1 when absent)."""
    at = text.find(needle)
    if at < 0:
        return 1, 1
    line = text.count("\n", 0, at) + 1
    return line, at - (text.rfind("\n", 0, at) + 1) + 1


def read_metadata(path: Path) -> tuple[Metadata, str]:
    """Parse and check ``metadata.json``; every problem is a :class:`SpecError` there."""
    file = str(path)
    text = _read(path)

    def fail(message: str, key: str | None = None, hint: str | None = None) -> SpecError:
        line, col = _locate(text, f'"{key}"') if key else (1, 1)
        return SpecError([Diagnostic(message, Span(file, line, col), hint)], {file: text})

    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise SpecError([Diagnostic(f"JSON syntax error: {e.msg}", Span(file, e.lineno, e.colno))],
                        {file: text}) from None
    if not isinstance(data, dict):
        raise fail("metadata.json must be a JSON object")
    for key in ("init_keypoint_positions", "num_stages", "grasp_keypoints",
                "release_keypoints"):
        if key not in data:
            raise fail(f"metadata.json has no '{key}'")
    raw = data["init_keypoint_positions"]
    if not (isinstance(raw, list) and raw and all(
            isinstance(p, list) and len(p) == 3 and all(_is_number(c) for c in p) for p in raw)):
        raise fail("init_keypoint_positions must be a non-empty list of [x, y, z]",
                   "init_keypoint_positions")
    positions = tuple((float(p[0]), float(p[1]), float(p[2])) for p in raw)
    if not all(math.isfinite(c) for p in positions for c in p):
        raise fail("init_keypoint_positions holds a non-finite number", "init_keypoint_positions")
    k = len(positions)
    if "num_keypoints" in data and data["num_keypoints"] != k:
        raise fail(f"num_keypoints is {data['num_keypoints']} but init_keypoint_positions "
                   f"has {k} entries", "num_keypoints")
    n = data["num_stages"]
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise fail("num_stages must be a positive whole number", "num_stages")
    lists = {}
    for key in ("grasp_keypoints", "release_keypoints"):
        v = data[key]
        if not (isinstance(v, list) and all(isinstance(i, int) and not isinstance(i, bool)
                                            for i in v)):
            raise fail(f"{key} must be a list of keypoint indices (-1 for none)", key)
        if len(v) != n:
            raise fail(f"{key} has {len(v)} entries but num_stages is {n}", key,
                       "one entry per stage, -1 where the stage grasps/releases nothing")
        for i in v:
            if i != -1 and not 0 <= i < k:
                raise fail(f"{key} names keypoint {i}, but there are {k} keypoints (0..{k - 1})",
                           key)
        lists[key] = tuple(v)
    for s, (g, r) in enumerate(zip(lists["grasp_keypoints"], lists["release_keypoints"],
                                   strict=True), start=1):
        if g != -1 and r != -1:
            raise fail(f"stage {s} both grasps and releases; ReKep grasps in a stage of its own",
                       "release_keypoints")
    return Metadata(positions, n, lists["grasp_keypoints"], lists["release_keypoints"],
                    file), text


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _read(path: Path) -> str:
    # the spec reader's rules: UTF-8, a regular file (never a FIFO), under the size limit
    return read_text(path)


def read_scene(path: Path, num_keypoints: int) -> tuple[list[SceneObject], str]:
    """Objects of a ``--scene`` YAML (``objects:`` in the spec format). A keypoint named
    ``kp<i>`` stands for ReKep keypoint i; the scene's positions replace the metadata's."""
    file = str(path)
    text = _read(path)
    doc = read_yaml(text, file)
    if not isinstance(doc.data, dict) or set(doc.data) != {"objects"} or not isinstance(
            doc.data["objects"], dict):
        raise SpecError([Diagnostic("a scene file is a mapping with one key, 'objects' "
                                    "(name -> object, as in a spec)", doc.span_at(()))],
                        {file: text})
    out, seen, diags = [], {}, []
    for name, raw in doc.data["objects"].items():
        try:
            decl = ObjectDecl.model_validate(raw)
        except ValidationError as e:
            for err in e.errors():
                err = {**err, "loc": ("objects", name, *err["loc"])}
                diags.append(pydantic_diagnostic(doc, err))
            continue
        kps: dict[int, str] = {}
        for kp in decl.keypoints:
            if kp.startswith("kp") and kp[2:].isdigit():
                i = int(kp[2:])
                where = doc.key_span_at(("objects", name, "keypoints", kp))
                if i >= num_keypoints:
                    diags.append(Diagnostic(f"keypoint '{kp}': the program has only "
                                            f"{num_keypoints} keypoints", where))
                elif i in seen:
                    diags.append(Diagnostic(f"keypoint {i} is in both '{seen[i]}' and "
                                            f"'{name}'", where))
                else:
                    seen[i] = name
                    kps[i] = kp
        out.append(SceneObject(name, decl.model_dump(exclude_defaults=True), kps))
    if diags:
        raise SpecError(diags, {file: text})
    return out, text


# ----------------------------------------------------------------------------- scene

def check_holds(meta: Metadata, placed: dict[int, str]) -> None:
    """The grasp/release lists describe one object in hand at a time, and a release of
    another keypoint than the one held does not contradict the scene file."""
    held = -1
    for s in range(meta.num_stages):
        g, r = meta.grasp[s], meta.release[s]
        if g != -1:
            if held != -1:
                raise _meta_error(meta, f"stage {s + 1} grasps keypoint {g} while keypoint "
                                        f"{held} is still held (ReKep grasps one object at "
                                        "a time)", "grasp_keypoints")
            held = g
        if r != -1:
            if held == -1:
                raise _meta_error(meta, f"stage {s + 1} releases keypoint {r}, but nothing is "
                                        "held then", "release_keypoints")
            if r != held and (r in placed or held in placed) and \
                    placed.get(r) != placed.get(held):
                raise _meta_error(meta, f"stage {s + 1} releases keypoint {r} while the arm "
                                        f"holds keypoint {held}, and the scene puts them in "
                                        "different objects", "release_keypoints")
            held = -1


def _meta_error(meta: Metadata, message: str, key: str) -> SpecError:
    text = Path(meta.file).read_text(encoding="utf-8-sig") if Path(meta.file).exists() else ""
    line, col = _locate(text, f'"{key}"')
    return SpecError([Diagnostic(message, Span(meta.file, line, col))], {meta.file: text})


def build_objects(meta: Metadata, scene: Sequence[SceneObject],
                  groups: Sequence[Group] | None = None) -> tuple[list[SceneObject], list[str]]:
    """The scene objects: the scene file's, then generated blocks (docs/rekep.md).

    ``groups`` are the rigid groups of the keypoints the scene does not place
    (:func:`gocmpc.importers.rekep_groups.infer_groups`; default: the release rule only).
    A keypoint (or rigid group) that some stage grasps becomes a box ``BLOCK_WIDTH`` wide
    around it, standing on the table with the keypoint at its centre height (so it neither
    falls nor rolls in a physics backend); one that no stage grasps, a ``fixed`` marker
    of the same footprint (a bin mark, a tower's base; above ``BLOCK_MAX_HEIGHT / 2``, a
    thin plate: a holder's rim). A group of several keypoints is a box along its longest
    horizontal extent (turned by its yaw). Generated objects are named ``kp<i>`` (a group:
    its ``--object`` or docstring name, else ``rigid_kp<i>_kp<j>``); a keypoint that is not
    the block's centre is the block's keypoint ``kp<i>``."""
    placed = {i: o.name for o in scene for i in o.keypoints}
    check_holds(meta, placed)
    if groups is None:
        groups = infer_groups(np.asarray(meta.positions), meta.grasp, meta.release, (), {},
                              0.0, placed, {})
    notes: list[str] = []
    grasped = {i for g in groups if set(meta.grasp) & set(g.keypoints) for i in g.keypoints}
    out = list(scene)
    taken = {o.name for o in scene} | {f"kp{i}" for i in range(meta.num_keypoints)}
    colors = iter(BLOCK_COLORS * (1 + meta.num_keypoints // len(BLOCK_COLORS)))
    for grp in groups:
        g = sorted(grp.keypoints)
        first = g[0]
        if len(g) == 1:
            name = grp.name if grp.given else f"kp{first}"
        elif grp.name and (grp.given or grp.name not in taken):
            name = grp.name
        else:
            name = "rigid_" + "_".join(f"kp{i}" for i in g)
        taken.add(name)
        moved = first in grasped
        decl, centre, yaw = _block([meta.positions[i] for i in g], moved)
        decl["color"] = next(colors) if moved else "grey"
        if len(g) == 1 and max(abs(meta.positions[first][c] - centre[c]) for c in range(3)) \
                < 1e-9:
            kps = {first: "center"}
        else:
            kps = {i: f"kp{i}" for i in g}
            back = rotation_matrix(np.array([0.0, 0.0, yaw])).T
            decl["keypoints"] = {f"kp{i}": _round(back @ (np.asarray(meta.positions[i])
                                                          - np.asarray(centre)))
                                 for i in g}
        if moved and decl["position"][2] - decl["size"][2] / 2 > 1e-6:
            notes.append(f"keypoint(s) {g} are more than {BLOCK_MAX_HEIGHT / 2:g} m "
                         f"above the table: the generated block '{name}' will fall in a "
                         "physics backend (give a --scene)")
        out.append(SceneObject(name, decl, kps))
    return out, notes


def _block(points: Sequence[Sequence[float]], grasped: bool
           ) -> tuple[dict[str, Any], list[float], float]:
    """A box declaration around ``points`` (k, 3), its centre (3,) m and yaw (rad): the
    box's x axis along the points' longest horizontal extent (a pen lying diagonally)."""
    pts = np.asarray(points, float)
    yaw = 0.0
    if len(pts) > 1:
        xy = pts[:, :2] - pts[:, :2].mean(axis=0)
        _, sv, vt = np.linalg.svd(xy, full_matrices=False)
        if sv[0] > 1e-6 and (len(sv) < 2 or sv[0] > 1.5 * sv[1]):
            yaw = float(np.arctan2(vt[0, 1], vt[0, 0]))
            yaw = (yaw + np.pi / 2) % np.pi - np.pi / 2  # a box's axis has no sign
            if abs(yaw) < 1e-3:
                yaw = 0.0
    turn = rotation_matrix(np.array([0.0, 0.0, yaw]))
    local = pts @ turn  # rows: turn.T @ p
    lo = [float(min(local[:, c])) for c in range(3)]
    hi = [float(max(local[:, c])) for c in range(3)]
    mid = [(lo[c] + hi[c]) / 2 for c in range(3)]
    size = [hi[0] - lo[0] + BLOCK_WIDTH, hi[1] - lo[1] + BLOCK_WIDTH, 0.0]
    if not grasped:
        # a fixture may reach into the table (it is static): its keypoints stay exact. One
        # standing on the table, like a block, up to BLOCK_MAX_HEIGHT (a tower's base);
        # higher, a plate (a holder's rim: a column up to twice its height would be in
        # the way of what goes into the holder)
        size[2] = hi[2] - lo[2] + MARKER_MIN_HEIGHT
        if lo[2] + hi[2] <= BLOCK_MAX_HEIGHT:
            size[2] = max(lo[2] + hi[2], size[2])
    elif lo[2] + hi[2] <= BLOCK_MAX_HEIGHT:
        # standing on the table (bottom at z = 0), at least BLOCK_MIN_HEIGHT tall
        size[2] = max(lo[2] + hi[2], BLOCK_MIN_HEIGHT, hi[2] - lo[2] + MARKER_MIN_HEIGHT)
        mid[2] = size[2] / 2
    else:  # too high to stand on the table: a block around the keypoints
        size[2] = hi[2] - lo[2] + BLOCK_MIN_HEIGHT
    centre = turn @ np.asarray(mid)
    centre[2] = mid[2]
    decl: dict[str, Any] = {"shape": "box", "size": _round(size), "position": _round(centre)}
    if yaw:
        decl["orientation"] = _round([0.0, 0.0, yaw])
    if not grasped:
        decl["fixed"] = True
    return decl, [float(v) for v in decl["position"]], float(decl.get("orientation",
                                                                      [0, 0, 0])[2])


def _round(v: Sequence[float]) -> list[float]:
    # metadata positions come from a depth camera: sub-micrometre digits are noise, and
    # short numbers keep the spec readable
    return [round(float(c), 6) + 0.0 for c in v]


# ----------------------------------------------------------------------------- program

def read_program(directory: Path, meta: Metadata, objects: Sequence[SceneObject],
                 tolerance: float = 0.0, squared: bool = True
                 ) -> tuple[list[TranslatedFunction], dict[str, str]]:
    """Translate every stage's constraint files (a missing file means no constraints)."""
    owner = {i: o for o in objects for i in o.keypoints}
    ctx = Context(num_keypoints=meta.num_keypoints, keypoint=lambda i: owner[i].ref(i),
                  holder=lambda i: owner[i].name, tolerance=tolerance, squared=squared)
    functions, sources = [], {}
    for stage in range(1, meta.num_stages + 1):
        for kind in CONSTRAINT_KINDS:
            path = directory / f"stage{stage}_{kind}_constraints.txt"
            if not path.exists():
                continue
            text = _read(path)
            sources[str(path)] = text
            functions.extend(translate_file(text, str(path), stage, kind, ctx))
    extra = sorted(p.name for p in directory.glob("stage*_constraints.txt")
                   if not any(p.name == f"stage{s}_{k}_constraints.txt"
                              for s in range(1, meta.num_stages + 1) for k in CONSTRAINT_KINDS))
    if extra:
        raise SpecError([Diagnostic(f"'{extra[0]}' is not a stage of this program "
                                    f"(num_stages is {meta.num_stages})",
                                    Span(str(directory / extra[0]), 1, 1))])
    return functions, sources


def segment_stages(meta: Metadata, functions: Sequence[TranslatedFunction],
                   objects: Sequence[SceneObject]) -> list[Segment]:
    """Split the stages at every grasp after the first (module docstring)."""
    owner = {i: o for o in objects for i in o.keypoints}
    bounds: list[list[int]] = []
    for s in range(1, meta.num_stages + 1):
        grasps = meta.grasp[s - 1] != -1
        if not bounds or (grasps and any(meta.grasp[t - 1] != -1 for t in bounds[-1])):
            bounds.append([s])
        else:
            bounds[-1].append(s)
    out = []
    for k, stages in enumerate(bounds, start=1):
        grasped = [meta.grasp[s - 1] for s in stages if meta.grasp[s - 1] != -1]
        carries = owner[grasped[0]].name if grasped else None
        moves = frozenset(i for i, o in owner.items() if o.name == carries) if carries \
            else frozenset()
        reads = {i for f in functions if f.stage in stages for i in f.keypoints}
        out.append(Segment(k, tuple(stages), carries, moves, frozenset(reads) | moves))
    names: dict[str, int] = {}
    named = []
    for seg in out:
        base = f"move_{seg.carries}" if seg.carries else \
            f"stages_{seg.stages[0]}_{seg.stages[-1]}" if len(seg.stages) > 1 else \
            f"stage_{seg.stages[0]}"
        names[base] = names.get(base, 0) + 1
        name = base if names[base] == 1 else f"{base}_{names[base]}"
        named.append(Segment(seg.index, seg.stages, seg.carries, seg.moves, seg.touches, name))
    return named


def depends(a: Segment, b: Segment) -> bool:
    """Whether ``b`` must wait for ``a``: one moves a keypoint the other reads or moves."""
    return bool(a.moves & b.touches) or bool(b.moves & a.touches)


def chains(segments: Sequence[Segment], agents: int) -> list[tuple[int, ...]]:
    """Chains of dependent segments (connected components of :func:`depends`), each in
    program order; one chain of everything when there is one agent."""
    if agents <= 1:
        return [tuple(s.index for s in segments)]
    groups = UnionFind(s.index for s in segments)
    for i, a in enumerate(segments):
        for b in segments[i + 1:]:
            if depends(a, b):
                groups.union(a.index, b.index)
    comps: dict[int, list[int]] = {}
    for s in segments:
        comps.setdefault(groups[s.index], []).append(s.index)
    return sorted((tuple(c) for c in comps.values()), key=lambda c: c[0])


# ----------------------------------------------------------------------------- agents

def _agents(meta: Metadata, n: int, robot: Robot, dof: Dof
            ) -> tuple[dict[str, dict[str, Any]], list[str]]:
    pts = meta.positions
    cx = sum(p[0] for p in pts) / len(pts)
    cy = sum(p[1] for p in pts) / len(pts)
    zmin = min(p[2] for p in pts)
    zmax = max(p[2] for p in pts)
    out: dict[str, dict[str, Any]] = {}
    for i in range(n):
        name = f"arm{i + 1}" if n > 1 else "arm"
        if robot == "point":
            y = cy + POINT_SPACING * (i - (n - 1) / 2)
            start = [cx - START_SETBACK, y, zmax + START_CLEARANCE]
            decl = {"kind": "point", "base": _round([cx, y, zmin]), "start": _round(start)}
        else:
            y = cy + UR5E_SPACING * (i - (n - 1) / 2)
            base = [cx - UR5E_SETBACK, y, zmin]
            decl = {"kind": "ur5e", "base": _round(base),
                    "start": _round([cx - START_SETBACK, y, zmax + START_CLEARANCE])}
        if dof != "xyz":
            decl["dof"] = dof
        out[name] = decl
    notes = []
    if robot == "ur5e":
        for name, decl in out.items():
            far = [i for i, p in enumerate(pts)
                   if math.dist(p, decl["base"]) > UR5E_REACH]
            if far:
                notes.append(f"{name} cannot reach keypoint(s) {far}; move its base in the "
                             "spec")
    return out, notes


# ----------------------------------------------------------------------------- spec

def import_rekep(directory: str | Path, agents: int = 1, robot: Robot = "point",
                 scene: str | Path | None = None, dof: Dof | None = None,
                 task: str | None = None, tolerance: float = DEFAULT_TOLERANCE,
                 squared_norms: bool = True, clearance: float = DEFAULT_CLEARANCE,
                 objects: Sequence[str] = ()) -> ImportResult:
    """Translate the ReKep program in ``directory`` into a spec (module docstring).

    ``agents`` point or UR5e arms (``robot``) are declared; ``scene`` is an optional YAML of
    objects overriding the generated ones; ``objects`` are ``--object name=i,j`` rigid
    groups, which win over the inferred ones (:mod:`gocmpc.importers.rekep_groups`); ``dof``
    defaults to the rotation the held objects need (``xyz``, ``xyz_tilt`` or ``pose``).
    Each cost ``c`` becomes the relation ``c <= tolerance``; with ``squared_norms`` a ball
    cost (``norm(v) - k``, ``sqrt(e)``, ``abs(x)``) in its smooth squared form
    ``dot(v, v) / 2R <= R / 2``, ``R = tolerance + k`` (:mod:`gocmpc.importers.rekep_python`).
    Raises :class:`SpecError` with file, line and column for anything it cannot translate,
    :class:`UsageError` for a wrong ``--object``.
    """
    directory = Path(directory)
    if agents < 1:
        raise SpecError([Diagnostic("--agents must be at least 1", None)])
    if not (math.isfinite(tolerance) and tolerance >= 0):
        raise SpecError([Diagnostic("--tolerance must be a finite number >= 0", None)])
    if not (math.isfinite(clearance) and clearance >= 0):
        raise SpecError([Diagnostic("--clearance must be a finite number >= 0", None)])
    if not directory.is_dir():
        raise SpecError([Diagnostic(f"'{directory}' is not a directory",
                                    Span(str(directory), 1, 1),
                                    "give a ReKep task directory with metadata.json")])
    meta, meta_text = read_metadata(directory / "metadata.json")
    sources = {meta.file: meta_text}
    given = parse_objects(objects, meta.num_keypoints)
    scene_objects: list[SceneObject] = []
    if scene is not None:
        scene_objects, scene_text = read_scene(Path(scene), meta.num_keypoints)
        sources[str(scene)] = scene_text
    placed = {i: o.name for o in scene_objects for i in o.keypoints}
    for name, ids in given.items():
        both = [i for i in ids if i in placed]
        if both:
            raise UsageError(f"--object '{name}': keypoint {both[0]} is already in the scene "
                             f"file's object '{placed[both[0]]}'")
        if name in {o.name for o in scene_objects}:
            raise UsageError(f"--object '{name}': the scene file already has an object "
                             f"'{name}'")
    # keypoint i as its own object kp<i>: what the program says about which keypoints move
    # together, before there are objects
    alone = [SceneObject(f"kp{i}", {}, {i: "center"}) for i in range(meta.num_keypoints)]
    provisional, _ = read_program(directory, meta, alone, tolerance, squared_norms)
    positions = np.asarray(meta.positions)
    check_holds(meta, placed)
    groups = infer_groups(positions, meta.grasp, meta.release, provisional,
                          {f: t for f, t in _texts(directory, meta).items()}, tolerance,
                          placed, given)
    objects_, notes = build_objects(meta, scene_objects, groups)
    functions, texts = read_program(directory, meta, objects_, tolerance, squared_norms)
    sources.update(texts)
    segments = segment_stages(meta, functions, objects_)
    chain_list = chains(segments, agents)
    owner = {i: o for o in objects_ for i in o.keypoints}
    everything = list(groups) + [Group(tuple(sorted(o.keypoints)), o.name, ("--scene",), True)
                                 for o in scene_objects if o.keypoints]
    rotation = needed_rotation(positions, everything, meta.grasp, meta.release, provisional,
                               tolerance)
    if dof is None:
        dof = rotation.dof
    for o in scene_objects:
        if not o.keypoints:
            notes.append(f"scene object '{o.name}' holds no ReKep keypoint (kp<i>); it is "
                         "kept as scenery")
    objects = objects_
    groups_out = tuple(groups)
    by_index = {s.index: s for s in segments}
    actions, plan = [], []
    variable = {}
    for c, chain in enumerate(chain_list, start=1):
        for k in chain:
            variable[k] = "?a" if len(chain_list) == 1 else f"?a{c}"
    for chain in chain_list:
        previous = None
        for k in chain:
            seg = by_index[k]
            actions.append(_action(seg, meta, functions, owner, clearance))
            step: dict[str, Any] = {"id": seg.name, "action": seg.name,
                                    "args": [variable[k]]}
            if previous is not None:
                step["after"] = [previous]
            plan.append(step)
            previous = seg.name
    success = []
    for seg in segments:
        last = seg.stages[-1]
        success.extend(f.relation for f in functions
                       if f.stage == last and f.kind == "subgoal" and not f.uses_end_effector)
    name = task or _task_name(directory)
    arms, reach_notes = _agents(meta, agents, robot, dof)
    notes.extend(reach_notes)
    data: dict[str, Any] = {
        "task": name,
        "description": f"Imported from the ReKep program {directory.name} "
                       f"({meta.num_stages} stages, {meta.num_keypoints} keypoints).",
        "agents": arms,
        "objects": {o.name: o.decl for o in objects},
        "actions": actions,
        "plan": plan,
        "success": success,
    }
    try:
        spec = TaskSpec.model_validate(data)
    except ValidationError as e:  # the scene or metadata gave something the spec rejects
        raise SpecError([Diagnostic(f"the imported spec is invalid: {err['msg']} at "
                                    f"{'.'.join(str(p) for p in err['loc'])}", None)
                         for err in e.errors()]) from None
    return ImportResult(spec, meta, tuple(functions), tuple(objects), tuple(segments),
                        tuple(chain_list), tuple(notes), sources, groups_out, rotation, dof)


def _texts(directory: Path, meta: Metadata) -> dict[str, str]:
    """The program's constraint files (for the comments the translation drops)."""
    out = {}
    for stage in range(1, meta.num_stages + 1):
        for kind in CONSTRAINT_KINDS:
            path = directory / f"stage{stage}_{kind}_constraints.txt"
            if path.exists():
                out[str(path)] = _read(path)
    return out


def _task_name(directory: Path) -> str:
    raw = directory.resolve().name
    name = "".join(c if c.isalnum() or c == "_" else "_" for c in raw).strip("_") or "task"
    return f"rekep_{name}"


def _action(seg: Segment, meta: Metadata, functions: Sequence[TranslatedFunction],
            owner: dict[int, SceneObject], clearance: float = 0.0) -> dict[str, Any]:
    stages: list[dict[str, Any]] = []
    docs = []
    for s in seg.stages:
        mine = [f for f in functions if f.stage == s]
        subgoals = [f.relation for f in mine if f.kind == "subgoal"]
        paths = [f.relation for f in mine if f.kind == "path"]
        stage: dict[str, Any] = {"name": f"stage{s}", "agents": ["?a"], "waypoint": subgoals,
                                 "path": paths}
        grasp, release = meta.grasp[s - 1], meta.release[s - 1]
        if grasp != -1:
            stage["grasp"] = [owner[grasp].name]
            if clearance > 0:
                # come down on the grasp: the stage's end-effector subgoals, C higher
                above = [_raised(r, {END_EFFECTOR}, clearance) for r in subgoals
                         if _mentions(r, {END_EFFECTOR})]
                stages.append(_transit(f"approach{s}", above or [
                    f"offset(?a.ee, {_ref(owner, grasp)}, [0, 0, {_text(clearance)}])"], paths))
        if release != -1:
            stage["release"] = [owner[release].name]
            if clearance > 0 and subgoals:
                # arrive above the place: the stage's subgoals with what is carried C higher
                carried = {(owner[release].name,), END_EFFECTOR}
                stages.append(_transit(f"hover{s}", [_raised(r, carried, clearance)
                                                     for r in subgoals], paths))
        stages.append({k: v for k, v in stage.items() if v})
        if grasp != -1 and clearance > 0 and s + 1 in seg.stages:
            # leave the grasp upwards: what is carried clears what stands around it (a
            # bin's rim markers) instead of being dragged along the table to the next stage
            after = [f.relation for f in functions if f.stage == s + 1 and f.kind == "path"]
            lift = _text(round(_height(owner[grasp], grasp, meta) + clearance, 6))
            stages.append(_transit(f"lift{s}", [f"?a.ee[2] >= {lift}"], after))
        if release != -1 and clearance > 0:
            # straight up, at least C above what was let go: an inequality in height (the
            # arm may stop higher, keeping its margin from the object it released), within
            # 1 cm of it in x and y (leaving sideways, open fingers drag it off its place)
            r = _ref(owner, release)
            dx, dy = f"?a.ee[0] - {r}[0]", f"?a.ee[1] - {r}[1]"
            stages.append(_transit(f"retreat{s}", [
                f"?a.ee[2] >= {r}[2] + {_text(clearance)}",
                f"(({dx}) * ({dx}) + ({dy}) * ({dy})) / 0.02 <= 0.005"], []))
        said = [f.doc for f in mine if f.doc and f.kind == "subgoal"]
        if said:
            docs.append(f"stage {s}: " + " ".join(said))
    head = (f"ReKep stages {seg.stages[0]}-{seg.stages[-1]}" if len(seg.stages) > 1
            else f"ReKep stage {seg.stages[0]}")
    if seg.carries:
        head += f", carrying {seg.carries}"
    return {"name": seg.name, "params": ["?a: agent"], "stages": stages,
            "doc": head + (". " + " ".join(docs) if docs else ".")}


END_EFFECTOR = ("?a", "ee")


def _height(obj: SceneObject, i: int, meta: Metadata) -> float:
    """The start height of keypoint ``i`` (m): from its object's declaration when that
    is a fixed, unrotated position (a scene file's), else the metadata's."""
    pos, kps = obj.decl.get("position"), obj.decl.get("keypoints", {"center": [0, 0, 0]})
    local = kps.get(obj.keypoints[i])
    if isinstance(pos, list) and all(isinstance(c, (int, float)) for c in pos) and \
            local is not None and not any(obj.decl.get("orientation", [0, 0, 0])[:2]):
        return round(float(pos[2]) + float(local[2]), 6)
    return round(meta.positions[i][2], 6)


def _transit(name: str, waypoint: list[str], path: list[str]) -> dict[str, Any]:
    stage: dict[str, Any] = {"name": name, "agents": ["?a"], "waypoint": waypoint,
                             "path": path}
    return {k: v for k, v in stage.items() if v}


def _ref(owner: dict[int, SceneObject], i: int) -> str:
    return ".".join(owner[i].ref(i))


def _text(v: float) -> str:
    return sx.to_text(sx.Num(_SPAN, float(v)))


_SPAN = Span("<rekep>", 1, 1)


def _refs(node: sx.ExprNode):
    if isinstance(node, sx.Ref):
        yield node
    for child in vars(node).values():
        for c in child if isinstance(child, tuple) else (child,):
            if isinstance(c, sx.ExprNode):
                yield from _refs(c)
            elif isinstance(c, tuple):  # keyword arguments: (name, node)
                yield from (x for x in c if isinstance(x, sx.ExprNode))


def _matches(ref: sx.Ref, prefixes: set[tuple[str, ...]]) -> bool:
    return any(ref.parts[:len(p)] == p for p in prefixes)


def _mentions(relation: str, prefixes: set[tuple[str, ...]]) -> bool:
    return any(_matches(r, prefixes) for r in _refs(sx.parse_expression(relation, _SPAN)))


def _raised(relation: str, prefixes: set[tuple[str, ...]], height: float) -> str:
    """``relation`` holding for the references under ``prefixes`` ``height`` m higher: each
    such reference ``p`` becomes ``(p - [0, 0, height])``."""
    lift = sx.Vec(_SPAN, (sx.Num(_SPAN, 0.0), sx.Num(_SPAN, 0.0), sx.Num(_SPAN, height)))

    def lifted(node: sx.ExprNode) -> sx.ExprNode:
        if isinstance(node, sx.Ref):
            return sx.BinOp(_SPAN, "-", node, lift) if _matches(node, prefixes) else node
        return sx.map_children(node, lifted)

    return sx.to_text(lifted(sx.parse_expression(relation, _SPAN)))
