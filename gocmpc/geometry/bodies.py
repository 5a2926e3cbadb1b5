"""The body model of an agent: a set of capsules moving with its joints or its tool.

An agent is a few capsules (segment + radius) in the world: :class:`UR5eBody` for a UR5e with
the parallel gripper, :class:`PointBody` for the floating gripper of a ``kind: point`` agent,
plus whatever it holds (:func:`with_held`). Every capsule *contains* the collision primitive of
the shipped URDF it stands for (``gocmpc/data/ur5e/ur5e.urdf``), so a positive capsule distance
proves the simulated bodies apart; the over-approximation of each capsule is stated where it is
built. Capsule geometry is listed in docs/collisions.md ("The body model").

Shapes: N configurations, K capsules; endpoints ``(N, K, 3)``, radii ``(K,)``. A configuration
that has no joint solution is a row of NaN (joints, endpoints and Jacobians alike), so the
caller sees it and no NaN is silently turned into a command.

The Jacobians are those the horizon QP needs: the derivative of each capsule endpoint with
respect to the commanded TCP *position* (x, y, z), with the tool orientation held at the
commanded angles. For an arm that is ``dq = J^+ [dp; 0]`` through the TCP's geometric Jacobian
``J`` (6, 6); everything rigidly attached to the tool then moves exactly by ``dp`` (identity
Jacobian), the links behind the wrist do not.
"""

from __future__ import annotations

import copy
import functools
import math
from dataclasses import dataclass, field

import numpy as np
import ur_analytic_ik

from gocmpc.errors import GocmpcError
from gocmpc.geometry.ur5e import (
    TCP_OFFSET,
    UR5eKinematics,
    frames_jacobian,
    frames_tcp_jacobian,
    joint_frames,
    nearest_chain,
    pose_matrices,
    tool_rotations,
)
from gocmpc.ir.scene import AgentInfo, ObjectInfo


class GeometryError(GocmpcError):
    """A body model cannot be built: an unknown agent kind or object shape, a bad size."""


#: finger joint travel of the shipped gripper URDF (m): each finger's inner face sits this far
#: from the tool axis when open (the PyBullet agents' FINGER_OPEN; the joint limit is 0.065)
FINGER_OPEN = 0.062
#: the finger joints' upper limit in the URDF, m
FINGER_LIMIT = 0.065
#: below this smallest singular value of the TCP Jacobian the inverse is damped (rad/s or m/s
#: per rad/s: the Jacobian mixes units; UR5e's values are O(0.1 .. 1) away from singularities)
SINGULAR_EPS = 0.04
#: the largest damping factor lambda (same units), reached at an exact singularity
MAX_DAMPING = 0.04
#: radius of a ``point`` object without a size, m (as backends/pybullet/objects.py)
POINT_RADIUS = 0.01


@dataclass(frozen=True)
class Capsules:
    """K capsules of one agent in N configurations.

    ``a``, ``b`` (..., K, 3) world endpoints; ``radius`` (K,) m; ``names`` (K,) link names such
    as ``"upper_arm"``, ``"wrist_2"``, ``"gripper"``, ``"held:red"``.
    """

    a: np.ndarray = field(compare=False)
    b: np.ndarray = field(compare=False)
    radius: np.ndarray = field(compare=False)
    names: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Position of the capsule called ``name``; KeyError naming the known ones."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no capsule {name!r} (have {', '.join(self.names)})") from None

    def select(self, keep: np.ndarray | list[int]) -> Capsules:
        """The capsules at indices ``keep``."""
        keep = list(np.asarray(keep, dtype=int).ravel())
        return Capsules(self.a[..., keep, :], self.b[..., keep, :], self.radius[keep],
                        tuple(self.names[k] for k in keep))

    def concat(self, other: Capsules) -> Capsules:
        """These capsules followed by ``other``'s (same leading shape)."""
        return Capsules(np.concatenate([self.a, other.a], axis=-2),
                        np.concatenate([self.b, other.b], axis=-2),
                        np.concatenate([self.radius, other.radius]),
                        self.names + other.names)


# --- capsules around primitives ------------------------------------------------------------

def box_capsule(half_extents: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """A capsule containing a box |x| <= h centred at the origin: endpoints (3,), (3,), radius.

    The segment runs along the box's longest axis. With ``c`` the half-diagonal of the cross
    section and ``L`` the half length, the segment stops ``e = min(L, c/2)`` short of each end
    face and the radius is ``sqrt(c^2 + e^2)`` (so the end-face corners lie on the capsule).
    Where ``L >= c/2`` the capsule reaches ``0.62 c`` past the end faces and ``0.12 c`` past
    the cross-section's corners (more past its flat sides: a 5 cm cube's capsule reaches 2.2 cm
    past two faces and 1.45 cm past the other four); a plate with ``L < c/2`` becomes the
    sphere through its corners.
    """
    h = np.asarray(half_extents, dtype=float)
    axis = int(np.argmax(h))
    rest = [i for i in range(3) if i != axis]
    c = float(math.hypot(h[rest[0]], h[rest[1]]))
    length = float(h[axis])
    e = min(length, c / 2)
    end = np.zeros(3)
    end[axis] = length - e
    return -end, end, math.hypot(c, e)


def cylinder_capsule(radius: float, half_height: float) -> tuple[np.ndarray, np.ndarray, float]:
    """A capsule containing an upright cylinder (axis z, centred): endpoints (3,), radius.

    The segment stays on the axis (z), with the rule of :func:`box_capsule` for ``c = radius``,
    ``e = min(half_height, radius/2)``: a cup of radius 4 cm and height 10 cm gets radius
    4.47 cm (0.47 cm past its wall) and reaches 2.5 cm past its rim and bottom.
    """
    e = min(half_height, radius / 2)
    end = np.array([0.0, 0.0, half_height - e])
    return -end, end, math.hypot(radius, e)


def shape_capsule(shape: str, size: tuple[float, ...] | list[float],
                  what: str = "object") -> tuple[np.ndarray, np.ndarray, float]:
    """The capsule (object-frame endpoints (3,), (3,), radius) containing an object's shape.

    Shapes and sizes as in the spec and backends/pybullet/objects.py (the object frame is its
    geometric centre): box [x, y, z] full sizes, cylinder/cup [radius, height], sphere
    [radius], point [radius] (default ``POINT_RADIUS``). A cup is treated as solid.
    """
    need = {"box": 3, "cylinder": 2, "cup": 2, "sphere": 1, "point": 0}
    if shape not in need:
        raise GeometryError(f"{what}: shape {shape!r} has no rigid body model "
                            f"(expected one of {', '.join(need)})")
    s = [float(v) for v in size]
    if len(s) < need[shape] or any(v <= 0 for v in s[: need[shape]]):
        raise GeometryError(f"{what}: a {shape} needs {need[shape]} positive size values, "
                            f"got {s}")
    if shape == "box":
        return box_capsule(np.array(s[:3]) / 2)
    if shape in ("cylinder", "cup"):
        return cylinder_capsule(s[0], s[1] / 2)
    r = s[0] if s else POINT_RADIUS
    return np.zeros(3), np.zeros(3), r


#: a cup's wall and bottom thickness, m (the simulated cup's, and the floor a block let go
#: into it rests on in the kinematic world)
CUP_WALL = 0.004

#: a cup is a cage of thin capsules: this many wall lines and as many rim segments, and two
#: diameters across its bottom; their radius is the wall's half thickness plus this, m
CUP_SEGMENTS = 8
CUP_SKIN = 0.006
#: a box whose one capsule (:func:`box_capsule`) reaches at most this far (m) past each of its
#: faces keeps it: a 5 cm cube's reaches 2.2 cm, and more capsules would cost rows for ~1 cm
BOX_KEEP_REACH = 0.025
#: otherwise it is tiled until its capsules reach at most this far (m) past every face ...
BOX_REACH = 0.015
#: ... with at most this many capsules (beyond: the tiling of this many that reaches least)
BOX_MAX_CAPSULES = 32
#: a thin box or cylinder (a tray, a plate, a board, a coaster: thinner than
#: ``2 * (BOX_REACH - THIN_REACH)``) is cut into strips whose capsules reach at most this far
#: (m) past its two large faces: open fingers come down over a tray beside a block resting
#: against it with only ~2.5 mm to spare between the top face and the grasp's tolerance (the
#: fingers' capsules reached 7.2 mm past their tips then, plus ``close_margin``; 0.7 mm now,
#: :func:`finger_capsules`), where the grid's
#: capsules reached 1.4 cm above a 1 cm tray and held the fingers 7 mm short (trial 13, t6)
THIN_REACH = 0.0015
#: ... with at most this many strips (beyond: this many, which reach least)
THIN_MAX_CAPSULES = 32
#: a cylinder's tiles, at most (its disc needs more cells than a box's rectangle for the same
#: reach: a round table 24 cm across and 8 cm high takes 36 for 1.46 cm)
CYLINDER_MAX_CAPSULES = 48


def _reach_past_faces(half: np.ndarray, cells: tuple[int, int, int],
                      capsule) -> tuple[float, list]:
    """The capsules of a box |x| <= ``half`` cut into ``cells`` (3,) equal cells, one
    ``capsule(cell half extents)`` each, and how far (m) their union reaches past the box's
    faces (each cell's capsule lies in the cell's bounding box grown by its reach)."""
    reach, out = _reach_per_axis(half, cells, capsule)
    return float(np.max(reach)), out


def _reach_per_axis(half: np.ndarray, cells: tuple[int, int, int],
                    capsule) -> tuple[np.ndarray, list]:
    """:func:`_reach_past_faces` with the reach past the faces normal to each axis (3,)."""
    n = np.asarray(cells)
    cell = half / n
    a, b, r = capsule(cell)
    reach = np.maximum(np.abs(a), np.abs(b)) + r - cell
    out = []
    for idx in np.ndindex(*cells):
        centre = -half + cell * (2 * np.asarray(idx) + 1)
        out.append((centre + a, centre + b, float(r)))
    return reach, out


def cell_capsule(half_extents: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """A capsule containing a box |x| <= h (one cell of a tiled box): endpoints (3,), radius.

    As :func:`box_capsule` along the longest axis, but the segment stops ``e = min(L, t)``
    short of each end face, ``t`` the smaller half extent of the cross section: the radius
    ``sqrt(c^2 + e^2)`` then reaches as far past the end faces as past the flat sides ``t``
    apart, where :func:`box_capsule`'s ``e = c/2`` reaches 0.62 c past the end faces.
    """
    h = np.asarray(half_extents, dtype=float)
    axis = int(np.argmax(h))
    rest = [i for i in range(3) if i != axis]
    c = float(math.hypot(h[rest[0]], h[rest[1]]))
    length = float(h[axis])
    e = min(length, float(min(h[rest[0]], h[rest[1]])))
    end = np.zeros(3)
    end[axis] = length - e
    return -end, end, math.hypot(c, e)


def strip_capsule(half_extents: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """A capsule containing a box |x| <= h (a strip of a thin box): the segment along the
    longest axis from end face to end face, the radius the cross section's half diagonal.

    It reaches ``r - t`` past the cross section's faces ``t`` from the axis (a strip 8 mm wide
    of a 1 cm tray: 1.5 mm above and below it) and ``r`` past the end faces, where
    :func:`cell_capsule`'s shorter segment and larger radius reach further past the flat
    sides (4 mm more for that strip).
    """
    h = np.asarray(half_extents, dtype=float)
    axis = int(np.argmax(h))
    rest = [i for i in range(3) if i != axis]
    end = np.zeros(3)
    end[axis] = h[axis]
    return -end, end, float(math.hypot(h[rest[0]], h[rest[1]]))


def _thin_strips(half: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray, float], ...] | None:
    """A thin box's strips (:func:`box_capsules`), or None if it is not thin (its strips
    could not reach ``THIN_REACH`` past its large faces within ``BOX_REACH`` past the
    others): n equal strips along its longest axis, side by side across its middle one, n <=
    ``THIN_MAX_CAPSULES``, reaching at most ``BOX_REACH`` past every face; the fewest that
    reach at most ``THIN_REACH`` past its two large faces (none: those that reach least)."""
    thin, big = int(np.argmin(half)), int(np.argmax(half))
    mid = 3 - thin - big
    if thin == big or half[thin] + THIN_REACH > BOX_REACH:
        return None
    best = None
    for n in range(1, THIN_MAX_CAPSULES + 1):
        cells = [1, 1, 1]
        cells[mid] = n
        reach, caps = _reach_per_axis(half, tuple(cells), strip_capsule)
        if reach.max() > BOX_REACH + 1e-12:
            continue
        key = (n if reach[thin] <= THIN_REACH + 1e-12 else THIN_MAX_CAPSULES + 1, reach[thin])
        if best is None or key < best[0]:
            best = (key, tuple(caps))
        if key[0] == n:
            break
    return None if best is None else best[1]


def box_capsules(size: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The capsules (endpoints (3,), (3,), radius) whose union contains a box of full sizes
    ``size`` (3,) centred at the origin, reaching little past its faces.

    Rule: the one capsule of :func:`box_capsule` if it reaches at most ``BOX_KEEP_REACH`` past
    every face (small near-cubic blocks: every capsule is rows in the horizon QP). Otherwise,
    if the box is thin (a tray, a plate, a board), the fewest equal strips along its longest
    dimension, side by side across the middle one, each covered by its :func:`strip_capsule`,
    that reach at most ``THIN_REACH`` past its two large faces and ``BOX_REACH`` past the
    others, within ``THIN_MAX_CAPSULES`` (none: that many, which reach least). Otherwise the box is cut into n1 x n2 equal cells
    along its two largest dimensions, each cell as thick as the box and covered by its
    :func:`cell_capsule`; the grid chosen is the one of fewest cells whose capsules reach at
    most ``BOX_REACH`` past every face (ties: the one reaching least), within
    ``BOX_MAX_CAPSULES`` (none: the one of at most that many that reaches least). Each cell
    lies inside its capsule, so the union contains the box exactly. A 16 x 16 x 10 cm
    platform is 16 upright capsules reaching 1.46 cm past its top (its one capsule: 5.5 cm),
    a 30 x 16 x 1 cm tray 20 strips along its length reaching 1.4 mm above it (one capsule:
    8.5 cm; the grid's 5: 1.25 cm); tests/geometry/test_bodies.py measures these.
    """
    key = tuple(float(v) for v in np.asarray(size, dtype=float).reshape(3))
    return [(a.copy(), b.copy(), r) for a, b, r in _box_tiles(key)]


@functools.lru_cache(maxsize=256)
def _box_tiles(size: tuple[float, float, float]) -> tuple[tuple[np.ndarray, np.ndarray, float], ...]:
    """:func:`box_capsules`, made once per size: the search takes ~14 ms for a tray, and the
    kinematic world asks for a held object's capsules at every observation."""
    half = np.asarray(size, dtype=float) / 2
    one, caps = _reach_past_faces(half, (1, 1, 1), box_capsule)
    if one <= BOX_KEEP_REACH:
        return tuple(caps)
    strips = _thin_strips(half)
    if strips is not None:
        return strips
    big, mid = (int(i) for i in np.argsort(-half, kind="stable")[:2])
    best = None
    for n1 in range(1, BOX_MAX_CAPSULES + 1):
        for n2 in range(1, BOX_MAX_CAPSULES // n1 + 1):
            cells = [1, 1, 1]
            cells[big], cells[mid] = n1, n2
            reach, caps = _reach_past_faces(half, tuple(cells), cell_capsule)
            key = (len(caps) if reach <= BOX_REACH else BOX_MAX_CAPSULES + 1, reach)
            if best is None or key < best[0]:
                best = (key, tuple(caps))
    return best[1]


def _disc_cells(radius: float, n1: int, n2: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The n1 x n2 equal cells of the square around a disc of ``radius`` (about the origin),
    each cut to the bounding rectangle of its part of the disc: corners lo, hi (n1 n2, 2)
    (xy) and whether the cell meets the disc (n1 n2,)."""
    step = 2 * radius / np.array([n1, n2])
    idx = np.stack(np.meshgrid(np.arange(n1), np.arange(n2), indexing="ij"), -1).reshape(-1, 2)
    lo = -radius + step * idx
    hi = lo + step
    inside = np.ones(len(lo), dtype=bool)
    for _ in range(2):  # x cut by the y range, then y by the cut x range, twice
        for k in (0, 1):
            o = 1 - k
            near = np.where((lo[:, o] <= 0.0) & (hi[:, o] >= 0.0), 0.0,
                            np.minimum(np.abs(lo[:, o]), np.abs(hi[:, o])))
            inside &= near < radius
            half = np.sqrt(np.maximum(radius * radius - near * near, 0.0))
            lo[:, k], hi[:, k] = np.maximum(lo[:, k], -half), np.minimum(hi[:, k], half)
            inside &= lo[:, k] < hi[:, k]
    return lo, hi, inside


def cylinder_capsules(radius: float, height: float) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The capsules (endpoints (3,), (3,), radius) whose union contains an upright cylinder
    (axis z, centred) of ``radius`` and full ``height``, reaching little past its faces.

    As :func:`box_capsules`: the one capsule of :func:`cylinder_capsule` if it reaches at
    most ``BOX_KEEP_REACH`` past the cylinder's top, bottom and wall (a can); a thin one (a
    coaster, a plate) in strips across its disc, chosen as a thin box's; otherwise the
    square around the disc is cut into n1 x n2 equal cells, each cell cut to the bounding
    box of its part of the disc (cells outside the disc dropped), as tall as the cylinder and
    covered by its :func:`cell_capsule`; the grid of fewest capsules reaching at most
    ``BOX_REACH`` past their boxes, within ``CYLINDER_MAX_CAPSULES``. The boxes contain the
    cylinder, so the union does; past the curved wall a box reaches at most its cell's size.
    A round side table 24 cm across and 8 cm high is 36 capsules reaching 1.46 cm above its
    top and 2.45 cm past its wall (its one capsule: 8.6 cm above), a coaster 16 cm across and
    2 cm thick 15 strips reaching 1.3 mm above (one: 7.1 cm; the grid's 4: 1.45 cm); a can
    stays one capsule.
    """
    return [(a.copy(), b.copy(), r) for a, b, r in _cylinder_tiles(float(radius), float(height))]


@functools.lru_cache(maxsize=256)
def _cylinder_tiles(radius: float, height: float) -> tuple[tuple[np.ndarray, np.ndarray, float], ...]:
    """:func:`cylinder_capsules`, made once per size (the search takes ~0.1 s)."""
    half = height / 2
    a, b, r = cylinder_capsule(radius, half)
    if max(b[2] + r - half, r - radius) <= BOX_KEEP_REACH:
        return ((a, b, r),)
    strips = _thin_disc_strips(radius, half)
    if strips is not None:
        return strips
    best = None
    for n1 in range(1, CYLINDER_MAX_CAPSULES + 1):
        # a grid of more than 4/pi times the cap's cells has more than the cap inside the disc
        for n2 in range(1, int(CYLINDER_MAX_CAPSULES * 4 / math.pi) // n1 + 2):
            lo, hi, inside = _disc_cells(radius, n1, n2)
            if int(inside.sum()) > CYLINDER_MAX_CAPSULES:
                break
            lo, hi = lo[inside], hi[inside]
            cells = np.column_stack([(hi - lo) / 2, np.full(len(lo), half)])
            caps = [cell_capsule(c) for c in cells]
            # a cell's capsule reaches r - t past its box, t its smallest half-extent
            reach = max(r - float(c.min()) for (_, _, r), c in zip(caps, cells, strict=True))
            key = (len(caps) if reach <= BOX_REACH else CYLINDER_MAX_CAPSULES + 1, reach)
            if best is None or key < best[0]:
                centres = np.column_stack([(hi + lo) / 2, np.zeros(len(lo))])
                best = (key, tuple((m + a, m + b, float(r)) for m, (a, b, r)
                                   in zip(centres, caps, strict=True)))
    return best[1]


def _thin_disc_strips(radius: float, half: float
                      ) -> tuple[tuple[np.ndarray, np.ndarray, float], ...] | None:
    """A thin cylinder's strips (:func:`cylinder_capsules`), or None if it is not thin: n
    equal strips across its disc, each cut to the bounding box of its part of the disc and
    covered by its :func:`strip_capsule`, as :func:`_thin_strips` chooses a box's."""
    if half + THIN_REACH > BOX_REACH:
        return None
    best = None
    for n in range(1, THIN_MAX_CAPSULES + 1):
        lo, hi, inside = _disc_cells(radius, n, 1)
        cells = np.column_stack([(hi - lo)[inside] / 2, np.full(int(inside.sum()), half)])
        caps = [strip_capsule(c) for c in cells]
        # a strip's capsule reaches r - half above and below its box, r past its ends
        radii = np.array([r for _, _, r in caps])
        if radii.max() > BOX_REACH + 1e-12:
            continue
        top = float(radii.max()) - half
        key = (n if top <= THIN_REACH + 1e-12 else THIN_MAX_CAPSULES + 1, top)
        if best is None or key < best[0]:
            centres = np.column_stack([(hi + lo)[inside] / 2, np.zeros(len(cells))])
            best = (key, tuple((m + a, m + b, float(r)) for m, (a, b, r)
                               in zip(centres, caps, strict=True)))
        if key[0] == n:
            break
    return None if best is None else best[1]


def shape_capsules(shape: str, size: tuple[float, ...] | list[float],
                   what: str = "object") -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The capsules (object-frame endpoints (3,), (3,), radius) that stand for an object in
    collision checks: a cup as a cage (a pour brings another cup over its rim and a gripper's
    fingers come down beside its wall, where the one capsule around the whole cup would reach
    ~3 cm past the rim), every other shape as :func:`shape_capsule`."""
    a, b, radius = shape_capsule(shape, size, what)  # also checks the size
    if shape == "box":
        return box_capsules(np.array([float(v) for v in size[:3]]))
    if shape == "cylinder":
        return cylinder_capsules(float(size[0]), float(size[1]))
    if shape != "cup":
        return [(np.asarray(a, float), np.asarray(b, float), float(radius))]
    r, half = float(size[0]), float(size[1]) / 2
    # chords of the polygon run inside the circle by r (1 - cos(pi / n))
    skin = CUP_SKIN + r * (1.0 - np.cos(np.pi / CUP_SEGMENTS))
    angles = 2 * np.pi * np.arange(CUP_SEGMENTS) / CUP_SEGMENTS
    ring = np.stack([r * np.cos(angles), r * np.sin(angles), np.zeros(CUP_SEGMENTS)], axis=1)
    top, bottom = ring + [0.0, 0.0, half], ring + [0.0, 0.0, -half]
    out = [(bottom[k], top[k], skin) for k in range(CUP_SEGMENTS)]
    out += [(top[k], top[(k + 1) % CUP_SEGMENTS], skin) for k in range(CUP_SEGMENTS)]
    out += [(bottom[k], bottom[k + CUP_SEGMENTS // 2], skin) for k in (0, CUP_SEGMENTS // 4)]
    return out


def gripper_boxes(opening: float = FINGER_OPEN) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """The gripper's palm and fingers as the URDF's boxes in the flange frame (tool along
    +z): (name, centre (3,), half extents (3,)) each.

    URDF: palm box 0.05 x 0.16 x 0.02 centred 0.01 along the flange z; each finger a box
    0.02 x 0.012 x 0.09 centred at y = +-(opening + 0.006), z = 0.065.
    """
    out = [("gripper", np.array([0.0, 0.0, 0.01]), np.array([0.025, 0.08, 0.01]))]
    for side, sign in (("finger_left", 1.0), ("finger_right", -1.0)):
        out.append((side, np.array([0.0, sign * (opening + 0.006), 0.065]),
                    np.array([0.01, 0.006, 0.045])))
    return out


#: the name of the capsule round a real arm's tool (flange to TCP, ``AgentInfo.tool_radius``)
TOOL = "tool"
#: how far the finger tips reach below the TCP, m
FINGER_TIP_DEPTH = 0.02  # the finger boxes end at z = 0.11 in the flange frame, TCP_OFFSET = 0.09
#: clearance the backends keep between whatever the tool carries and the table top, m
TABLE_CLEARANCE = 0.001


def tool_floor(tcp_height: float = 0.0, lowest: float | None = None) -> float:
    """The lowest TCP height (m) that presses nothing the tool carries into the table top
    (z = 0), ``TABLE_CLEARANCE`` above it: the finger tips' with nothing held; holding an
    object whose lowest point is at ``lowest`` while the TCP is at ``tcp_height`` (m, both
    at the grasp), whichever of the tips and the object reaches lower."""
    depth = FINGER_TIP_DEPTH if lowest is None else max(FINGER_TIP_DEPTH, tcp_height - lowest)
    return depth + TABLE_CLEARANCE


def gripper_lowest(tool: np.ndarray, opening: float = FINGER_OPEN,
                   tcp_offset: float = TCP_OFFSET) -> float:
    """Height (m) of the lowest corner of the gripper's boxes for the TCP pose ``tool``
    (4, 4; tool axis = its z): exact, where the capsules reach up to 0.7 mm past the tips
    (and the palm's 2 cm past its faces)."""
    rot, tcp = tool[:3, :3], tool[:3, 3]
    flange = tcp - tcp_offset * rot[:, 2]
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    corners = np.concatenate([centre + signs * half for _, centre, half in
                              gripper_boxes(opening)])  # (24, 3) in the flange frame
    return float(np.min(flange[2] + corners @ rot[2]))


#: the finger's tip: the lowest this much (m) of a finger box is covered by strips across it
#: (along its width), as tall as the finger is thick, so the round ends of no capsule hang
#: below the tip (one capsule round the whole finger reached 7.2 mm past it)
FINGER_TIP_SLAB = 0.012
#: ... and that many strips side by side across its thickness (the closing axis)
FINGER_TIP_STRIPS = 2


def finger_capsules(centre: np.ndarray, half: np.ndarray
                    ) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
    """Capsules (name suffix, a (3,), b (3,), radius) whose union contains one finger box
    (centre, half extents (3,); its length along z, the tip at ``centre + half[2]``).

    A capsule ends round, so one that contains a box's end face reaches past it (the box
    rule's finger capsule: 7.2 mm past the tip, where a finger comes down over a plate beside
    the block it grasps). So the tip is ``FINGER_TIP_SLAB`` of the finger cut into
    ``FINGER_TIP_STRIPS`` strips along the finger's width (x), side by side across its
    thickness (y), each covered by its :func:`strip_capsule`; the rest of the finger, above
    them, by the :func:`strip_capsule` of its length, whose round lower end stays above the
    tip. For the shipped 2 x 1.2 x 9 cm fingers: 0.7 mm past the tip, 5.7 mm past the inner
    and outer faces (3.7 mm at the tip), 1.7 mm past the sides (6.7 mm at the tip's ends).
    """
    centre, half = np.asarray(centre, float), np.asarray(half, float)
    slab = min(FINGER_TIP_SLAB, 2 * half[2])
    tip = centre[2] + half[2]
    out: list[tuple[str, np.ndarray, np.ndarray, float]] = []
    upper = half[2] - slab / 2
    if upper > 0:
        a, b, r = strip_capsule(np.array([half[0], half[1], upper]))
        mid = centre - np.array([0.0, 0.0, slab / 2])
        out.append(("", mid + a, mid + b, r))
    n = FINGER_TIP_STRIPS
    cell = np.array([half[0], half[1] / n, slab / 2])
    a, b, r = strip_capsule(cell)
    for k in range(n):
        y = centre[1] - half[1] + cell[1] * (2 * k + 1)
        mid = np.array([centre[0], y, tip - slab / 2])
        out.append((f"_tip{k}", mid + a, mid + b, r))
    return out


def _gripper_local(opening: float) -> tuple[list[str], np.ndarray, np.ndarray, list[float]]:
    """Palm and finger capsules in the flange frame (tool along +z): names, a (K,3), b, r,
    whose union contains the boxes of :func:`gripper_boxes` (the palm one capsule, each
    finger those of :func:`finger_capsules`, named ``finger_left``, ``finger_left_tip0``,
    ...)."""
    names, aa, bb, rr = [], [], [], []
    for name, centre, half in gripper_boxes(opening):
        if name.startswith("finger"):
            parts = [(name + suffix, a, b, r) for suffix, a, b, r in finger_capsules(centre, half)]
        else:
            ca, cb, cr = box_capsule(half)
            parts = [(name, centre + ca, centre + cb, cr)]
        for n, a, b, r in parts:
            names.append(n)
            aa.append(a)
            bb.append(b)
            rr.append(r)
    return names, np.array(aa), np.array(bb), rr


def _reopened(body, opening: float, shift: np.ndarray):
    """A copy of ``body`` (UR5eBody or PointBody) with its finger capsules at ``opening``."""
    if not 0.0 <= opening <= FINGER_LIMIT + 1e-12:
        raise GeometryError(f"agent {body.name!r}: finger opening {opening} m is outside "
                            f"0..{FINGER_LIMIT} m")
    out = copy.copy(body)
    names, la, lb, _ = _gripper_local(opening)
    out._local_a = body._local_a.copy()
    out._local_b = body._local_b.copy()
    for name, a, b in zip(names, la, lb, strict=True):
        k = body.names.index(name)
        out._local_a[k] = a + shift
        out._local_b[k] = b + shift
    out.opening = float(opening)
    return out


def _transform(frames: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Points ``local`` (K, 3) in frames (N, K, 4, 4) -> world (N, K, 3)."""
    return np.einsum("nkij,kj->nki", frames[..., :3, :3], local) + frames[..., :3, 3]


def _identity_jacobians(n: int, k: int) -> np.ndarray:
    return np.broadcast_to(np.eye(3), (n, k, 3, 3)).copy()


# --- the UR5e --------------------------------------------------------------------------------

#: the arm's capsules: name, (DH frame, local point) of a and of b, radius (m). A link from DH
#: origin i to DH origin i+1 is URDF link i+1's cylinder; the radius is the larger of that
#: cylinder's and the joint sphere's at its start, so the capsule contains both.
_ARM = (
    ("base", (0, (0.0, 0.0, 0.0)), (0, (0.0, 0.0, 0.08)), 0.075),
    ("shoulder", (0, (0.0, 0.0, 0.0)), (0, (0.0, 0.0, 0.1625)), 0.06),
    ("upper_arm", (1, (0.0, 0.0, 0.0)), (2, (0.0, 0.0, 0.0)), 0.0567),
    ("forearm", (2, (0.0, 0.0, 0.0)), (3, (0.0, 0.0, 0.0)), 0.04725),
    ("wrist_1", (3, (0.0, 0.0, 0.0)), (4, (0.0, 0.0, 0.0)), 0.042),
    ("wrist_2", (4, (0.0, 0.0, 0.0)), (5, (0.0, 0.0, 0.0)), 0.042),
    ("wrist_3", (5, (0.0, 0.0, 0.0)), (6, (0.0, 0.0, 0.0)), 0.0399),
)


class UR5eBody:
    """Capsules of a UR5e with the parallel gripper, base at ``info.base``.

    Capsules (name: from -> to, radius; all contain the URDF's collision primitives):

    * ``base``: base cylinder r 0.075 h 0.08 -> capsule r 0.075 on its axis (reaches 7.5 cm
      below the mount and above the cylinder's top);
    * ``shoulder``: cylinder r 0.06 from the base to the shoulder-lift axis (0.1625 m);
    * ``upper_arm``, ``forearm``, ``wrist_1``, ``wrist_2``, ``wrist_3``: each DH origin to the
      next, radius max(link cylinder, joint sphere): 0.0567, 0.04725, 0.042, 0.042, 0.0399;
    * ``gripper``: the palm box by :func:`box_capsule`; ``finger_left``/``finger_right``: each
      finger box at the given ``opening`` (default fully open, ``FINGER_OPEN``). With a TCP
      offset other than the simulated gripper's (``info.tcp_offset``, a real arm's tool),
      palm and fingers stand where the simulated gripper would at that TCP (the finger
      tips ``FINGER_TIP_DEPTH`` past it), so grasps see the same gripper;
    * ``tool`` (only with ``info.tool_radius``): flange -> TCP, that radius: the real
      gripper, as the UR5e backend's clearance guard checks it between arms
      (:class:`gocmpc.problem.collision.CollisionModel` keeps it from other agents only).

    The URDF is UR's DH chain with no lateral link offsets; the real UR5e's upper arm and
    forearm sit 0.138 m / 0.131 m beside that line (see docs/collisions.md).
    """

    articulated = True

    def __init__(self, info: AgentInfo, opening: float = FINGER_OPEN,
                 tcp_offset: float | None = None):
        if tcp_offset is None:
            tcp_offset = TCP_OFFSET if info.tcp_offset is None else float(info.tcp_offset)
        self.name = info.name
        self.kinematics = UR5eKinematics(info.base, tcp_offset)
        self.tcp_offset = tcp_offset
        self.opening = float(opening)
        #: palm and fingers from the flange frame to where they stand at this TCP
        self._gripper_shift = np.array([0.0, 0.0, tcp_offset - TCP_OFFSET])
        names = [c[0] for c in _ARM]
        fa = [c[1][0] for c in _ARM]
        fb = [c[2][0] for c in _ARM]
        la = [c[1][1] for c in _ARM]
        lb = [c[2][1] for c in _ARM]
        radius = [c[3] for c in _ARM]
        gnames, ga, gb, gr = _gripper_local(opening)
        names += gnames
        fa += [6] * len(gnames)
        fb += [6] * len(gnames)
        la += list(ga + self._gripper_shift)
        lb += list(gb + self._gripper_shift)
        radius += gr
        if info.tool_radius is not None:
            names.append(TOOL)
            fa.append(6)
            fb.append(6)
            la.append((0.0, 0.0, 0.0))
            lb.append((0.0, 0.0, tcp_offset))
            radius.append(float(info.tool_radius))
        self.names: tuple[str, ...] = tuple(names)
        self.radius = np.array(radius)
        self._frame_a = np.array(fa)
        self._frame_b = np.array(fb)
        self._local_a = np.array(la, dtype=float)
        self._local_b = np.array(lb, dtype=float)
        flange_to_tcp = np.eye(4)
        flange_to_tcp[2, 3] = tcp_offset
        self._tcp_to_flange = np.linalg.inv(flange_to_tcp)

    def with_opening(self, opening: float) -> UR5eBody:
        """The same arm with its fingers at ``opening`` (m, 0 closed .. ``FINGER_LIMIT``), e.g.
        the held object's half width once the gripper has closed on it."""
        return _reopened(self, opening, self._gripper_shift)

    # -- forward --------------------------------------------------------------------------

    def _capsules(self, frames: np.ndarray) -> Capsules:
        a = _transform(frames[:, self._frame_a], self._local_a)
        b = _transform(frames[:, self._frame_b], self._local_b)
        return Capsules(a, b, self.radius, self.names)

    def at_joints(self, q: np.ndarray) -> Capsules:
        """Capsules for joints q (N, 6) rad: endpoints (N, K, 3); a NaN row of q gives a NaN
        row of every capsule (the fixed base too, so nothing of it looks valid)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        caps = self._capsules(self.kinematics.joint_frames(q))
        bad = ~np.all(np.isfinite(q), axis=1)
        if bad.any():
            caps.a[bad] = np.nan
            caps.b[bad] = np.nan
        return caps

    def tool_poses(self, q: np.ndarray) -> np.ndarray:
        """World TCP poses (N, 4, 4) for joints q (N, 6)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        flange = self.kinematics.joint_frames(q)[:, 6]
        t = flange.copy()
        t[:, :3, 3] += self.tcp_offset * flange[:, :3, 2]
        return t

    # -- inverse --------------------------------------------------------------------------

    def joints_for(self, positions: np.ndarray, angles: np.ndarray,
                   seed: np.ndarray) -> np.ndarray:
        """Joints (N, 6) placing the TCP at ``positions`` (N, 3) with tool ``angles`` (N, 3).

        Closed-form IK; each row's solution is the one nearest the previous row's (row 0 nearest
        ``seed`` (6,)), as the PyBullet arm plans its knots. An unreachable row is NaN and the
        chain continues from the last reachable one. The loop over rows is inherent (each row
        depends on the previous) and costs one C call plus a (<= 8, 6) choice per row.
        """
        positions = np.atleast_2d(np.asarray(positions, dtype=float))
        angles = np.atleast_2d(np.asarray(angles, dtype=float))
        n = positions.shape[0]
        world = pose_matrices(positions, tool_rotations(np.broadcast_to(angles, (n, 3))))
        return self.joints_for_flange(self.kinematics.base_inv @ world @ self._tcp_to_flange,
                                      seed)

    def joints_for_flange(self, targets: np.ndarray, seed: np.ndarray) -> np.ndarray:
        """Joints (N, 6) for flange poses ``targets`` (N, 4, 4) in the arm's *base* frame.

        The chain of :meth:`joints_for` (row 0 nearest ``seed`` (6,), each next row nearest the
        previous reachable one, NaN rows where unreachable), for callers whose tool offset or
        orientation convention differs from the simulated gripper's (the real arms' lab file).
        """
        targets = np.asarray(targets, dtype=float).reshape(-1, 4, 4)
        ik = ur_analytic_ik.ur5e.inverse_kinematics
        finite = np.isfinite(targets).all(axis=(1, 2))
        sols = [ik(np.ascontiguousarray(t)) if ok else [] for t, ok in zip(targets, finite,
                                                                            strict=True)]
        return nearest_chain(sols, seed)

    def at_pose(self, positions: np.ndarray, angles: np.ndarray,
                seed: np.ndarray | None = None) -> tuple[Capsules, np.ndarray]:
        """Capsules and joints (N, 6) for TCP poses: :meth:`joints_for` then :meth:`at_joints`.

        ``seed`` None: the home posture turned towards the first position.
        """
        positions = np.atleast_2d(np.asarray(positions, dtype=float))
        if seed is None:
            seed = self.kinematics.home_seed(positions[0])
        q = self.joints_for(positions, angles, seed)
        return self.at_joints(q), q

    # -- derivatives ----------------------------------------------------------------------

    def tool_rate_map(self, q: np.ndarray, frames: np.ndarray | None = None) -> np.ndarray:
        """dq/dp (N, 6, 3): joint rates per unit TCP velocity at fixed orientation.

        The first three columns of the damped least-squares inverse of the TCP Jacobian J,
        ``J^+ = (J^T J + lambda^2 I)^-1 J^T``, with ``lambda^2 = 0`` while the smallest
        singular value ``s_min >= SINGULAR_EPS`` and ``lambda^2 = MAX_DAMPING^2 (1 -
        (s_min / SINGULAR_EPS)^2)`` below it (Nakamura & Hanafusa's schedule): the exact
        inverse away from singularities, joint rates bounded by ``1 / (2 lambda)`` per unit
        TCP velocity at them. ``frames`` (N, 7, 4, 4) may be passed if already computed.
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        bad = ~np.isfinite(q).all(axis=1)
        if frames is None:
            frames = self.kinematics.joint_frames(np.where(bad[:, None], 0.0, q))
        rate = damped_rate_map(self.kinematics.frames_tcp_jacobian(frames))
        rate[bad] = np.nan
        return rate

    def endpoint_jacobians(self, q: np.ndarray,
                           angles: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """d(endpoint)/d(TCP position) at fixed tool orientation: ``(da, db)``, each (N, K, 3, 3).

        ``da[n, k]`` is the 3x3 derivative of capsule k's endpoint a at configuration n. ``q``
        (N, 6) fixes the orientation already; ``angles`` (N, 3) is accepted for symmetry with
        :class:`PointBody` and not needed. Tool-attached capsules give the identity (up to the
        damping near a singularity), the base and shoulder zero; a NaN row of q a NaN row.
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        bad = ~np.isfinite(q).all(axis=1)
        frames = self.kinematics.joint_frames(np.where(bad[:, None], 0.0, q))
        return self._jacobians(q, frames)

    def _jacobians(self, q: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rate = self.tool_rate_map(q, frames)  # (N, 6, 3), NaN rows where q is
        k = len(self.names)
        points = np.concatenate([
            _transform(frames[:, self._frame_a], self._local_a),
            _transform(frames[:, self._frame_b], self._local_b)], axis=1)
        jac = frames_jacobian(frames, points, np.concatenate([self._frame_a, self._frame_b]))
        out = jac @ rate[:, None]  # (N, 2K, 3, 3)
        return out[:, :k], out[:, k:]

    def linearise(self, positions: np.ndarray, angles: np.ndarray,
                  seed: np.ndarray | None = None) -> BodyLinearisation:
        """Everything the horizon QP needs for planned TCP poses (N, 3) / angles (N, 3) in one
        call: :meth:`joints_for` (``seed`` None: the home posture turned towards the first
        position), the capsules there and their endpoint Jacobians, sharing one FK pass."""
        positions = np.atleast_2d(np.asarray(positions, dtype=float))
        if seed is None:
            seed = self.kinematics.home_seed(positions[0])
        q = self.joints_for(positions, angles, seed)
        n = q.shape[0]
        a, b, da, db = _arm_rows(q, np.broadcast_to(self.kinematics.base, (n, 4, 4)),
                                 np.broadcast_to(self._local_a, (n,) + self._local_a.shape),
                                 np.broadcast_to(self._local_b, (n,) + self._local_b.shape),
                                 self._frame_a, self._frame_b, self.tcp_offset)
        return BodyLinearisation(Capsules(a, b, self.radius, self.names), q, da, db)


def damped_rate_map(jac: np.ndarray) -> np.ndarray:
    """dq/dp (N, 6, 3) from TCP Jacobians (N, 6, 6): see :meth:`UR5eBody.tool_rate_map`."""
    jt = np.swapaxes(jac, -1, -2)
    normal = jt @ jac
    s_min2 = np.maximum(np.linalg.eigvalsh(normal)[:, :1], 0.0)  # (N, 1): s_min^2
    lam2 = np.where(s_min2 < SINGULAR_EPS ** 2,
                    MAX_DAMPING ** 2 * (1.0 - s_min2 / SINGULAR_EPS ** 2), 0.0)
    normal = normal + lam2[:, :, None] * np.eye(6)
    return np.linalg.solve(normal, jt[:, :, :3])


def _arm_rows(q: np.ndarray, bases: np.ndarray, local_a: np.ndarray, local_b: np.ndarray,
              frame_a: np.ndarray, frame_b: np.ndarray,
              tcp_offset: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Capsule endpoints (N, K, 3) and their Jacobians (N, K, 3, 3) for N rows of arm joints
    q (N, 6), each row with its own base (N, 4, 4) and capsule-local points (N, K, 3) on DH
    frames ``frame_a``/``frame_b`` (K,). Rows of several arms can be stacked: one FK pass."""
    bad = ~np.isfinite(q).all(axis=1)
    frames = joint_frames(np.where(bad[:, None], 0.0, q), bases)
    k = local_a.shape[1]
    both = np.concatenate([frame_a, frame_b])
    held = frames[:, both]  # (N, 2K, 4, 4)
    points = (np.einsum("nkij,nkj->nki", held[..., :3, :3],
                        np.concatenate([local_a, local_b], axis=1)) + held[..., :3, 3])
    rate = damped_rate_map(frames_tcp_jacobian(frames, tcp_offset))
    out = frames_jacobian(frames, points, both) @ rate[:, None]  # (N, 2K, 3, 3)
    if bad.any():
        points[bad] = np.nan
        out[bad] = np.nan
    return points[:, :k], points[:, k:], out[:, :k], out[:, k:]


@dataclass(frozen=True)
class BodyLinearisation:
    """One agent's body along planned TCP poses: ``capsules`` (N, K, 3), ``joints`` (N, 6) (None
    for a point agent; NaN rows unreachable) and the endpoint Jacobians ``da``, ``db``
    (N, K, 3, 3) wrt the TCP position at fixed orientation."""

    capsules: Capsules
    joints: np.ndarray | None = field(compare=False)
    da: np.ndarray = field(compare=False)
    db: np.ndarray = field(compare=False)


# --- the floating gripper -----------------------------------------------------------------

class PointBody:
    """Capsules of a ``kind: point`` agent: the floating gripper (point_gripper.urdf).

    The gripper's base link frame is the flange, ``TCP_OFFSET`` behind the TCP along the tool
    axis; palm and fingers as in :class:`UR5eBody`. Everything is rigid with the TCP, so every
    endpoint Jacobian wrt the TCP position is the identity.
    """

    articulated = False

    def __init__(self, info: AgentInfo, opening: float = FINGER_OPEN,
                 tcp_offset: float = TCP_OFFSET):
        self.name = info.name
        self.tcp_offset = tcp_offset
        self.opening = float(opening)
        names, la, lb, radius = _gripper_local(opening)
        self.names: tuple[str, ...] = tuple(names)
        self.radius = np.array(radius)
        # into the TCP frame: the flange sits tcp_offset back along the tool z
        shift = np.array([0.0, 0.0, -tcp_offset])
        self._local_a = la + shift
        self._local_b = lb + shift

    def with_opening(self, opening: float) -> PointBody:
        """The same gripper with its fingers at ``opening`` (m), see :meth:`UR5eBody.with_opening`."""
        return _reopened(self, opening, np.array([0.0, 0.0, -self.tcp_offset]))

    def tool_poses(self, positions: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """World TCP poses (N, 4, 4) for positions (N, 3) and angles (N, 3)."""
        positions = np.atleast_2d(np.asarray(positions, dtype=float))
        angles = np.broadcast_to(np.atleast_2d(np.asarray(angles, dtype=float)),
                                 positions.shape)
        return pose_matrices(positions, tool_rotations(angles))

    def at_pose(self, positions: np.ndarray, angles: np.ndarray,
                seed: np.ndarray | None = None) -> tuple[Capsules, None]:
        """Capsules (endpoints (N, K, 3)) for TCP poses; no joints (second value None)."""
        tool = self.tool_poses(positions, angles)
        k = len(self.names)
        frames = np.broadcast_to(tool[:, None], (tool.shape[0], k, 4, 4))
        return Capsules(_transform(frames, self._local_a), _transform(frames, self._local_b),
                        self.radius, self.names), None

    def endpoint_jacobians(self, positions: np.ndarray,
                           angles: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Identity blocks ``(da, db)`` (N, K, 3, 3): the gripper translates with its TCP."""
        n = np.atleast_2d(np.asarray(positions, dtype=float)).shape[0]
        eye = _identity_jacobians(n, len(self.names))
        return eye, eye.copy()

    def linearise(self, positions: np.ndarray, angles: np.ndarray,
                  seed: np.ndarray | None = None) -> BodyLinearisation:
        """:meth:`UR5eBody.linearise` for the floating gripper (joints None, identity)."""
        caps, _ = self.at_pose(positions, angles)
        da, db = self.endpoint_jacobians(positions, angles)
        return BodyLinearisation(caps, None, da, db)


Body = UR5eBody | PointBody


def make_body(info: AgentInfo, opening: float = FINGER_OPEN) -> Body:
    """The body model for ``info.kind`` (``ur5e`` or ``point``)."""
    if info.kind == "ur5e":
        return UR5eBody(info, opening)
    if info.kind == "point":
        return PointBody(info, opening)
    raise GeometryError(f"agent {info.name!r}: kind {info.kind!r} has no body model "
                        f"(expected 'ur5e' or 'point')")


def linearise_all(items: list[tuple[Body, np.ndarray, np.ndarray, np.ndarray | None]]
                  ) -> list[BodyLinearisation]:
    """:meth:`UR5eBody.linearise` / :meth:`PointBody.linearise` for several agents at once.

    ``items``: (body, positions (N_i, 3), angles (N_i, 3), seed (6,) or None) per agent. IK
    runs per arm (each chain on its own); forward kinematics, capsules and Jacobians of all
    arms run as one stacked pass, which saves most of the per-call NumPy overhead when the
    controller linearises every agent every cycle. Same results as one call per agent.
    """
    out: list[BodyLinearisation | None] = [None] * len(items)
    groups: dict[tuple, list] = {}  # stackable arms: same capsule layout and TCP offset
    for i, (body, positions, angles, seed) in enumerate(items):
        if isinstance(body, UR5eBody):
            positions = np.atleast_2d(np.asarray(positions, dtype=float))
            if seed is None:
                seed = body.kinematics.home_seed(positions[0])
            q = body.joints_for(positions, angles, seed)
            groups.setdefault((body.names, body.tcp_offset), []).append((i, body, q))
        else:
            out[i] = body.linearise(positions, angles, seed)
    for (_, tcp_offset), group in groups.items():
        sizes = [q.shape[0] for _, _, q in group]

        def rows(value, group=group, sizes=sizes):
            """One row of ``value(body)`` per configuration of every arm of the group."""
            return np.concatenate([np.broadcast_to(value(body), (n,) + value(body).shape)
                                   for (_, body, _), n in zip(group, sizes, strict=True)])

        first = group[0][1]
        a, b, da, db = _arm_rows(np.concatenate([q for _, _, q in group]),
                                 rows(lambda body: body.kinematics.base),
                                 rows(lambda body: body._local_a),
                                 rows(lambda body: body._local_b),
                                 first._frame_a, first._frame_b, tcp_offset)
        start = 0
        for (i, body, q), n in zip(group, sizes, strict=True):
            sl = slice(start, start + n)
            out[i] = BodyLinearisation(Capsules(a[sl], b[sl], body.radius, body.names), q,
                                       da[sl], db[sl])
            start += n
    return out  # type: ignore[return-value]


# --- held objects -----------------------------------------------------------------------------

def with_held(capsules: Capsules, tool_pose: np.ndarray, shape: str,
              size: tuple[float, ...] | list[float], pose_in_tool: np.ndarray,
              name: str = "object") -> Capsules:
    """``capsules`` plus one capsule ``held:<name>`` for an object held in the tool.

    ``tool_pose`` (N, 4, 4) (or (4, 4)) world TCP poses matching the capsules' N;
    ``pose_in_tool`` (4, 4) the object centre's pose in the TCP frame, fixed at the grasp.
    The object's capsule comes from :func:`shape_capsule` (a cup or cylinder: along its axis;
    a box: along its longest axis, radius covering the cross-section; a sphere exactly). Its
    endpoints are rigid with the tool, so their Jacobian wrt the TCP position at fixed
    orientation is the identity (:func:`held_jacobians`).
    """
    la, lb, r = shape_capsule(shape, size, f"held object {name!r}")
    tool = np.asarray(tool_pose, dtype=float)
    if tool.ndim == 2:
        tool = np.broadcast_to(tool, capsules.a.shape[:-2] + (4, 4))
    obj = tool @ np.asarray(pose_in_tool, dtype=float)
    a = np.einsum("...ij,j->...i", obj[..., :3, :3], la) + obj[..., :3, 3]
    b = np.einsum("...ij,j->...i", obj[..., :3, :3], lb) + obj[..., :3, 3]
    extra = Capsules(a[..., None, :], b[..., None, :], np.array([r]), (f"held:{name}",))
    return capsules.concat(extra)


def with_held_object(capsules: Capsules, tool_pose: np.ndarray, info: ObjectInfo,
                     pose_in_tool: np.ndarray) -> Capsules:
    """:func:`with_held` for a spec object (its ``shape``, ``size`` and ``name``)."""
    return with_held(capsules, tool_pose, info.shape, info.size, pose_in_tool, info.name)


def held_jacobians(da: np.ndarray, db: np.ndarray,
                   count: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Endpoint Jacobians (N, K, 3, 3) extended by ``count`` tool-rigid capsules (identity)."""
    eye = _identity_jacobians(da.shape[0], count)
    return np.concatenate([da, eye], axis=1), np.concatenate([db, eye], axis=1)


def grasp_pose_in_tool(tool_pose: np.ndarray, object_pose: np.ndarray) -> np.ndarray:
    """The object's pose (4, 4) in the tool frame from world poses (4, 4) at the grasp."""
    return np.linalg.inv(np.asarray(tool_pose, dtype=float)) @ np.asarray(object_pose,
                                                                          dtype=float)
