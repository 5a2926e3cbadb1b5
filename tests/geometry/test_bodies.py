"""The capsule body model: contains the URDF's collision primitives (placed by PyBullet),
Jacobians match finite differences of IK + FK, held objects move with the tool."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from importlib import resources

import numpy as np
import pytest

from gocmpc.geometry.bodies import (
    BOX_KEEP_REACH,
    BOX_MAX_CAPSULES,
    BOX_REACH,
    CYLINDER_MAX_CAPSULES,
    FINGER_OPEN,
    THIN_MAX_CAPSULES,
    THIN_REACH,
    GeometryError,
    PointBody,
    UR5eBody,
    _gripper_local,
    grasp_pose_in_tool,
    gripper_boxes,
    held_jacobians,
    linearise_all,
    make_body,
    shape_capsule,
    shape_capsules,
    with_held,
)
from gocmpc.geometry.distance import segment_closest
from gocmpc.geometry.ur5e import pose_matrix, relative_angles, tool_rotation
from gocmpc.ir.scene import AgentInfo, rotation_matrix

BASE = (0.1, -0.45, 0.0, 0.0, 0.0, 0.6)
ARM_INFO = AgentInfo("left", "ur5e", BASE, "pose", (0.4, -0.1, 0.2), 0.5, 1.0, 0.85)
POINT_INFO = AgentInfo("p", "point", (0.0, 0.0, 0.0), "pose", (0.0, 0.0, 0.3), 0.5, 1.0, 1.0)
ARM = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
#: which capsules' union must contain each URDF link's collision primitives (a finger is a
#: capsule along it and two strips across its tip)
LINK_CAPSULE = {"base_link": ("base",), "shoulder_link": ("shoulder",),
                "upper_arm_link": ("upper_arm",), "forearm_link": ("forearm",),
                "wrist_1_link": ("wrist_1",), "wrist_2_link": ("wrist_2",),
                "wrist_3_link": ("wrist_3",), "gripper_palm": ("gripper",),
                "finger_left_link": ("finger_left", "finger_left_tip0", "finger_left_tip1"),
                "finger_right_link": ("finger_right", "finger_right_tip0",
                                      "finger_right_tip1")}


def _urdf_primitives(name: str) -> dict[str, list[tuple[str, np.ndarray, np.ndarray]]]:
    """Collision primitives per link of a shipped URDF: (kind, dims, link-frame pose (4, 4))."""
    path = resources.files("gocmpc") / "data" / "ur5e" / name
    root = ET.fromstring(path.read_text())
    out: dict[str, list] = {}
    for link in root.iter("link"):
        for col in link.iter("collision"):
            org = col.find("origin")
            xyz = np.array([float(v) for v in org.get("xyz").split()])
            rpy = np.array([float(v) for v in org.get("rpy").split()])
            geo = col.find("geometry")[0]
            if geo.tag == "cylinder":
                dims = np.array([float(geo.get("radius")), float(geo.get("length"))])
            elif geo.tag == "sphere":
                dims = np.array([float(geo.get("radius"))])
            else:
                dims = np.array([float(v) for v in geo.get("size").split()])
            out.setdefault(link.get("name"), []).append(
                (geo.tag, dims, pose_matrix(xyz, rotation_matrix(rpy))))
    return out


def _surface_points(kind: str, dims: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Points (M, 3) on the surface of a primitive in its own frame, corners and rims included."""
    if kind == "sphere":
        v = rng.normal(size=(400, 3))
        return dims[0] * v / np.linalg.norm(v, axis=1, keepdims=True)
    if kind == "cylinder":
        r, length = dims
        ang = rng.uniform(0, 2 * np.pi, 400)
        z = np.concatenate([rng.uniform(-length / 2, length / 2, 200),
                            np.full(100, length / 2), np.full(100, -length / 2)])
        return np.stack([r * np.cos(ang), r * np.sin(ang), z], axis=1)
    h = dims / 2
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    pts = rng.uniform(-h, h, (400, 3))
    face = rng.integers(0, 3, 400)
    pts[np.arange(400), face] = h[face] * rng.choice([-1, 1], 400)
    return np.vstack([corners, pts])


def _inside(points: np.ndarray, a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    d = segment_closest(points, points, a, b).distance
    return d <= r + 1e-6  # PyBullet works in float32


def _inside_union(points: np.ndarray, caps, names: tuple[str, ...], row: int = 0) -> np.ndarray:
    """Whether each point lies in at least one of the capsules ``names`` (configuration
    ``row``)."""
    out = np.zeros(len(points), dtype=bool)
    for name in names:
        k = caps.index(name)
        out |= _inside(points, caps.a[row, k], caps.b[row, k], caps.radius[k])
    return out


@pytest.fixture(scope="module")
def bullet():
    pybullet = pytest.importorskip("pybullet")
    client = pybullet.connect(pybullet.DIRECT)
    yield pybullet, client
    pybullet.disconnect(client)


def _load(pybullet, client, name: str, pos, orn) -> tuple[int, dict[str, int], dict[str, int]]:
    path = str(resources.files("gocmpc") / "data" / "ur5e" / name)
    body = pybullet.loadURDF(path, pos, orn, useFixedBase=True, physicsClientId=client)
    n = pybullet.getNumJoints(body, physicsClientId=client)
    info = [pybullet.getJointInfo(body, j, physicsClientId=client) for j in range(n)]
    return body, {i[1].decode(): i[0] for i in info}, {i[12].decode(): i[0] for i in info}


def _link_pose(pybullet, client, body: int, index: int) -> np.ndarray:
    if index < 0:
        # PyBullet reports the base's inertial frame: undo the URDF's inertial origin
        pos, orn = pybullet.getBasePositionAndOrientation(body, physicsClientId=client)
        dyn = pybullet.getDynamicsInfo(body, -1, physicsClientId=client)
        inv_pos, inv_orn = pybullet.invertTransform(dyn[3], dyn[4])
        pos, orn = pybullet.multiplyTransforms(pos, orn, inv_pos, inv_orn)
    else:
        st = pybullet.getLinkState(body, index, computeForwardKinematics=True,
                                   physicsClientId=client)
        pos, orn = st[4], st[5]
    rot = np.array(pybullet.getMatrixFromQuaternion(orn)).reshape(3, 3)
    return pose_matrix(np.array(pos), rot)


def test_ur5e_capsules_contain_urdf_collision_primitives(bullet):
    pybullet, client = bullet
    body, joints, links = _load(pybullet, client, "ur5e.urdf", BASE[:3],
                                pybullet.getQuaternionFromEuler(BASE[3:]))
    rng = np.random.default_rng(0)
    prims = _urdf_primitives("ur5e.urdf")
    assert set(prims) == set(LINK_CAPSULE)
    for opening in (FINGER_OPEN, 0.02, 0.0):
        model = UR5eBody(ARM_INFO, opening=opening)
        for _ in range(6):
            q = rng.uniform(-np.pi, np.pi, 6)
            for name, v in zip(ARM, q, strict=True):
                pybullet.resetJointState(body, joints[name], float(v), physicsClientId=client)
            for finger in ("finger_left", "finger_right"):
                pybullet.resetJointState(body, joints[finger], opening, physicsClientId=client)
            caps = model.at_joints(q[None])
            for link, shapes in prims.items():
                frame = _link_pose(pybullet, client, body, links.get(link, -1))
                names = LINK_CAPSULE[link]
                for kind, dims, local in shapes:
                    pts = _surface_points(kind, dims, rng)
                    world = (frame @ local @ np.c_[pts, np.ones(len(pts))].T).T[:, :3]
                    inside = _inside_union(world, caps, names)
                    assert inside.all(), f"{link} {kind} sticks out of capsules {names}"


def test_capsules_are_not_needlessly_fat():
    # each capsule's radius is within 40 % of the largest primitive half-thickness it covers
    model = UR5eBody(ARM_INFO)
    r = dict(zip(model.names, model.radius, strict=True))
    assert r["upper_arm"] == pytest.approx(0.0567)
    assert r["wrist_3"] == pytest.approx(0.0399)
    assert r["gripper"] < 1.2 * np.hypot(0.025, 0.02)
    assert r["finger_left"] < 1.2 * np.hypot(0.01, 0.006)


def test_point_body_contains_point_gripper_primitives(bullet):
    pybullet, client = bullet
    pos = np.array([0.3, 0.1, 0.25])
    angles = np.array([0.4, -0.2, 1.1])
    rot = tool_rotation(angles)
    flange = pos - 0.09 * rot[:, 2]
    quat = pybullet.getQuaternionFromMatrix(rot.flatten().tolist()) if hasattr(
        pybullet, "getQuaternionFromMatrix") else _quat(rot)
    body, joints, links = _load(pybullet, client, "point_gripper.urdf", flange.tolist(), quat)
    for finger in ("finger_left", "finger_right"):
        pybullet.resetJointState(body, joints[finger], FINGER_OPEN, physicsClientId=client)
    caps, q = PointBody(POINT_INFO).at_pose(pos[None], angles[None])
    assert q is None
    rng = np.random.default_rng(1)
    for link, shapes in _urdf_primitives("point_gripper.urdf").items():
        frame = _link_pose(pybullet, client, body, links.get(link, -1))
        for kind, dims, local in shapes:
            pts = _surface_points(kind, dims, rng)
            world = (frame @ local @ np.c_[pts, np.ones(len(pts))].T).T[:, :3]
            assert _inside_union(world, caps, LINK_CAPSULE[link]).all(), link


def test_finger_capsules_end_at_the_tip():
    # one capsule round a finger box reached 7.2 mm past its tip: fingers over a plate beside
    # the block they grasp were held that much (plus close_margin) too high (trial 14's
    # tri_gather, the brick knocked next to the plate)
    names, a, b, r = _gripper_local(FINGER_OPEN)
    for finger, centre, half in gripper_boxes(FINGER_OPEN)[1:]:
        ks = [i for i, n in enumerate(names) if n.startswith(finger)]
        lo = np.min(np.minimum(a[ks], b[ks]) - np.array(r)[ks, None], axis=0)
        hi = np.max(np.maximum(a[ks], b[ks]) + np.array(r)[ks, None], axis=0)
        past_tip = hi[2] - (centre[2] + half[2])
        assert 0.0 < past_tip < 0.001
        past_faces = np.maximum(centre - half - lo, hi - centre - half)
        assert past_faces[1] < 0.006  # the inner and outer faces
        assert past_faces[0] < 0.007  # the sides, at the tip's strips' ends


def _quat(r: np.ndarray) -> tuple[float, float, float, float]:
    """Rotation matrix -> quaternion (x, y, z, w) (trace >= 0 branch suffices for the test)."""
    w = np.sqrt(max(1e-12, 1 + np.trace(r))) / 2
    return ((r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w),
            (r[1, 0] - r[0, 1]) / (4 * w), w)


def test_point_body_matches_arm_gripper_at_same_tcp():
    arm = UR5eBody(ARM_INFO)
    rng = np.random.default_rng(2)
    q = rng.uniform(-2, 2, (5, 6))
    tool = arm.tool_poses(q)
    arm_caps = arm.at_joints(q)
    angles = np.array([relative_angles(t[:3, :3]) for t in tool])
    point_caps, _ = PointBody(POINT_INFO).at_pose(tool[:, :3, 3], angles)
    gripper = [n for n in point_caps.names if n == "gripper" or n.startswith("finger")]
    assert len(gripper) == 7
    for name in gripper:
        i, j = arm_caps.index(name), point_caps.index(name)
        np.testing.assert_allclose(point_caps.a[:, j], arm_caps.a[:, i], atol=1e-12)
        np.testing.assert_allclose(point_caps.b[:, j], arm_caps.b[:, i], atol=1e-12)


def _reachable_path(body: UR5eBody, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    positions = np.array([0.45, -0.15, 0.25]) + np.linspace(0, 1, n)[:, None] * [0.1, 0.2, -0.1]
    angles = np.zeros((n, 3)) + np.linspace(0, 1, n)[:, None] * [0.6, 0.0, 0.4]
    seed = body.kinematics.home_seed(positions[0])
    return positions, angles, body.joints_for(positions, angles, seed)


def test_joints_for_reaches_the_poses_and_chains_nearest():
    body = UR5eBody(ARM_INFO)
    positions, angles, q = _reachable_path(body, 10)
    assert np.all(np.isfinite(q))
    tool = body.tool_poses(q)
    np.testing.assert_allclose(tool[:, :3, 3], positions, atol=1e-9)
    for i in range(10):
        np.testing.assert_allclose(tool[i, :3, :3], tool_rotation(angles[i]), atol=1e-9)
    # the same as the PyBullet arm's planner: each knot nearest the previous one
    near = body.kinematics.home_seed(positions[0])
    for i in range(10):
        want = body.kinematics.inverse(positions[i], tool_rotation(angles[i]), near)
        np.testing.assert_allclose(q[i], want, atol=1e-12)
        near = want
    assert np.max(np.abs(np.diff(q, axis=0))) < 0.3


def test_joints_for_marks_unreachable_rows_nan_and_continues():
    body = UR5eBody(ARM_INFO)
    positions = np.array([[0.45, -0.15, 0.25], [5.0, 0.0, 0.2], [0.46, -0.14, 0.25]])
    q = body.joints_for(positions, np.zeros((3, 3)), body.kinematics.home_seed(positions[0]))
    assert np.all(np.isfinite(q[0])) and np.all(np.isnan(q[1])) and np.all(np.isfinite(q[2]))
    assert np.max(np.abs(q[2] - q[0])) < 0.1
    caps = body.at_joints(q)
    assert np.all(np.isnan(caps.a[1])) and np.all(np.isfinite(caps.a[[0, 2]]))
    da, db = body.endpoint_jacobians(q, np.zeros((3, 3)))
    assert np.all(np.isnan(da[1])) and np.all(np.isfinite(da[[0, 2]]))


def test_endpoint_jacobians_match_finite_differences_of_ik_and_fk():
    body = UR5eBody(ARM_INFO)
    positions, angles, q = _reachable_path(body, 6)
    da, db = body.endpoint_jacobians(q, angles)
    k = len(body.names)
    assert da.shape == (6, k, 3, 3)
    eps = 1e-6
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = eps
        plus = body.at_joints(np.array([body.joints_for(positions[i:i + 1] + step,
                                                        angles[i:i + 1], q[i])[0]
                                        for i in range(6)]))
        minus = body.at_joints(np.array([body.joints_for(positions[i:i + 1] - step,
                                                         angles[i:i + 1], q[i])[0]
                                         for i in range(6)]))
        np.testing.assert_allclose(da[..., axis], (plus.a - minus.a) / (2 * eps), atol=1e-6)
        np.testing.assert_allclose(db[..., axis], (plus.b - minus.b) / (2 * eps), atol=1e-6)
    # tool-rigid capsules translate with the TCP; the fixed base does not move
    g = body.names.index("gripper")
    np.testing.assert_allclose(da[:, g], np.broadcast_to(np.eye(3), (6, 3, 3)), atol=1e-9)
    np.testing.assert_allclose(da[:, body.names.index("base")], 0.0, atol=1e-12)
    # the elbow moves with the TCP
    assert np.abs(db[:, body.names.index("upper_arm")]).max() > 0.3


def test_endpoint_jacobians_stay_bounded_at_a_singularity():
    body = UR5eBody(ARM_INFO)
    # wrist singularity: q5 = 0 aligns the wrist_1 and wrist_3 axes
    q = np.array([[0.3, -1.2, 1.4, -1.5, 0.0, 0.2]])
    da, db = body.endpoint_jacobians(q)
    assert np.all(np.isfinite(da)) and np.abs(da).max() < 50
    rate = body.tool_rate_map(q)
    assert np.abs(rate).max() <= 1.0 / 0.04 + 1e-9  # at most s / (s^2 + lambda^2) <= 1/(2 lambda)


def test_held_object_moves_with_the_tool():
    body = UR5eBody(ARM_INFO)
    positions, angles, q = _reachable_path(body, 5)
    tool = body.tool_poses(q)
    # a cup grasped with its axis along the tool's -z, 3 cm below the TCP
    obj0 = tool[0] @ pose_matrix(np.array([0.0, 0.0, 0.03]), np.diag([1.0, -1.0, -1.0]))
    in_tool = grasp_pose_in_tool(tool[0], obj0)
    caps = with_held(body.at_joints(q), tool, "cup", (0.04, 0.1), in_tool, "cup1")
    k = caps.index("held:cup1")
    assert len(caps) == len(body.names) + 1
    la, lb, r = shape_capsule("cup", (0.04, 0.1))
    assert caps.radius[k] == pytest.approx(r)
    for i in range(5):
        obj = tool[i] @ in_tool
        np.testing.assert_allclose(caps.a[i, k], obj[:3, :3] @ la + obj[:3, 3], atol=1e-12)
        np.testing.assert_allclose(caps.b[i, k], obj[:3, :3] @ lb + obj[:3, 3], atol=1e-12)
        # the capsule's axis is the cup's axis, which stays parallel to the tool's z
        axis = caps.b[i, k] - caps.a[i, k]
        assert abs(abs(axis @ tool[i, :3, 2]) - np.linalg.norm(axis)) < 1e-9
    # moving the tool by d moves the held capsule by d (orientation held)
    moved = tool.copy()
    moved[:, :3, 3] += [0.01, -0.02, 0.03]
    caps2 = with_held(body.at_joints(q), moved, "cup", (0.04, 0.1), in_tool, "cup1")
    np.testing.assert_allclose(caps2.a[:, k] - caps.a[:, k],
                               np.broadcast_to([0.01, -0.02, 0.03], (5, 3)), atol=1e-12)
    da, db = held_jacobians(*body.endpoint_jacobians(q, angles))
    np.testing.assert_allclose(da[:, -1], np.broadcast_to(np.eye(3), (5, 3, 3)))


def test_held_capsules_contain_their_shapes():
    rng = np.random.default_rng(3)
    for shape, size, kind, dims in (("box", (0.05, 0.05, 0.05), "box", np.array([0.05] * 3)),
                                    ("box", (0.2, 0.04, 0.03), "box", np.array([0.2, 0.04, 0.03])),
                                    ("cup", (0.04, 0.1), "cylinder", np.array([0.04, 0.1])),
                                    ("cylinder", (0.05, 0.02), "cylinder", np.array([0.05, 0.02])),
                                    ("sphere", (0.03,), "sphere", np.array([0.03]))):
        a, b, r = shape_capsule(shape, size)
        pts = _surface_points(kind, dims, rng)
        assert _inside(pts, a, b, r).all(), shape
        # and not much bigger: its farthest reach is under 1.25x the shape's half diagonal
        reach = max(np.linalg.norm(a), np.linalg.norm(b)) + r
        assert reach <= 1.25 * np.linalg.norm(pts, axis=1).max(), shape


#: boxes of several shapes (full sizes, m): a 5 cm block, a cube, the shelf_pick platform, a
#: tray, a slab, a tall post, a thick plank, a table-sized board
BOXES = ((0.05, 0.05, 0.05), (0.1, 0.1, 0.1), (0.16, 0.16, 0.10), (0.30, 0.16, 0.01),
         (0.10, 0.10, 0.02), (0.05, 0.05, 0.30), (0.20, 0.10, 0.05), (1.0, 0.6, 0.02))


def _box_interior(size: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Surface points (corners, edges, faces) and interior points (M, 3) of a centred box."""
    h = size / 2
    pts = [_surface_points("box", size, rng), rng.uniform(-h, h, (400, 3))]
    for axis in range(3):  # points on every edge
        e = rng.choice([-1.0, 1.0], (200, 3)) * h
        e[:, axis] = rng.uniform(-h[axis], h[axis], 200)
        pts.append(e)
    return np.vstack(pts)


def test_box_capsules_contain_their_box():
    rng = np.random.default_rng(11)
    for size in BOXES:
        size = np.array(size)
        caps = shape_capsules("box", size)
        assert 1 <= len(caps) <= BOX_MAX_CAPSULES, size
        pts = _box_interior(size, rng)
        inside = np.zeros(len(pts), dtype=bool)
        for a, b, r in caps:
            inside |= _inside(pts, a, b, r)
        assert inside.all(), (size, pts[~inside][:3])


def _reach(caps: list, size: np.ndarray) -> np.ndarray:
    """How far (m) the union of capsules reaches past the box's faces, per axis (3,)."""
    ext = np.max([np.maximum(np.abs(a), np.abs(b)) + r for a, b, r in caps], axis=0)
    return ext - size / 2


def test_box_capsules_reach_little_past_the_faces():
    for size in BOXES:
        size = np.array(size)
        caps = shape_capsules("box", size)
        reach = _reach(caps, size)
        one = _reach([shape_capsule("box", size)], size)
        if len(caps) == 1:
            # kept whole only where the one capsule is already close
            assert one.max() <= BOX_KEEP_REACH, size
        else:
            assert reach.max() <= BOX_REACH + 1e-12, (size, reach)
    # the numbers docs/collisions.md quotes: a 5 cm block stays one capsule (2.2 cm past two
    # faces, 1.45 cm past the top), the shelf_pick platform and a tray are tiled
    block = np.array([0.05, 0.05, 0.05])
    assert len(shape_capsules("box", block)) == 1
    assert _reach(shape_capsules("box", block), block)[2] == pytest.approx(0.0145, abs=5e-4)
    platform = np.array([0.16, 0.16, 0.10])
    assert _reach([shape_capsule("box", platform)], platform)[2] == pytest.approx(0.055,
                                                                                 abs=1e-3)
    assert len(shape_capsules("box", platform)) == 16
    assert _reach(shape_capsules("box", platform), platform)[2] == pytest.approx(0.0146,
                                                                                 abs=5e-4)
    tray = np.array([0.30, 0.16, 0.01])
    assert _reach([shape_capsule("box", tray)], tray)[2] == pytest.approx(0.085, abs=1e-3)
    assert len(shape_capsules("box", tray)) == 20
    assert _reach(shape_capsules("box", tray), tray)[2] == pytest.approx(0.0014, abs=1e-4)


#: thin boxes: trial 13's trays (t6: 14 x 36 cm, t1, t2), specs/'s (tray_pair, the docs' 30 x
#: 16 cm), a square plate, a 2 cm board, an upright divider 1 cm thick
THIN = ((0.14, 0.36, 0.01), (0.36, 0.12, 0.01), (0.30, 0.12, 0.01), (0.24, 0.14, 0.01),
        (0.30, 0.16, 0.01), (0.12, 0.12, 0.01), (0.20, 0.10, 0.02), (0.01, 0.30, 0.10))


@pytest.mark.parametrize("size", THIN)
def test_a_thin_box_is_strips_that_contain_it_and_hug_its_large_faces(size):
    # the fingers come down over a tray beside a block resting against it: a 1 cm tray's
    # grid reached 1.4 cm above its top face, and the fingers stopped 7 mm short of the
    # grasp's tolerance (trial 13, t6); tests/mpc/test_grasp_clearance.py runs that grasp
    size = np.array(size)
    caps = shape_capsules("box", size)
    assert 1 < len(caps) <= THIN_MAX_CAPSULES
    pts = _box_interior(size, np.random.default_rng(7))
    inside = np.zeros(len(pts), dtype=bool)
    for a, b, r in caps:
        inside |= _inside(pts, a, b, r)
    assert inside.all(), (size, pts[~inside][:3])
    reach = _reach(caps, size)
    thin = int(np.argmin(size))
    assert reach[thin] <= THIN_REACH + 1e-12, reach
    assert reach.max() <= BOX_REACH + 1e-12, reach


def test_thin_tiling_counts():
    # what the rows pay for a tray (docs/collisions.md): t6's tray 17 strips (the grid: 4,
    # reaching 1.39 cm above it), a 1 cm tray 12 cm wide 15
    assert len(shape_capsules("box", (0.14, 0.36, 0.01))) == 17
    assert len(shape_capsules("box", (0.36, 0.12, 0.01))) == 15
    # a board too wide for THIN_MAX_CAPSULES strips of THIN_REACH gets that many, which reach
    # least (the grid's 15 reached 1.45 cm above it)
    board = np.array([1.0, 0.6, 0.02])
    caps = shape_capsules("box", board)
    assert len(caps) == THIN_MAX_CAPSULES
    assert _reach(caps, board)[2] == pytest.approx(0.0037, abs=1e-4)
    assert _reach(caps, board).max() <= BOX_REACH
    # a slab too thick for strips of THIN_REACH within BOX_REACH keeps the grid
    slab = np.array([0.30, 0.10, 0.03])
    assert len(shape_capsules("box", slab)) == 3


#: cylinders (radius, full height, m): a can, a cup-sized cylinder, a coaster, a round side
#: table, a thin disc, a round table top, a tall drum
CYLINDERS = ((0.03, 0.10), (0.04, 0.10), (0.08, 0.02), (0.12, 0.08), (0.04, 0.01),
             (0.30, 0.02), (0.20, 0.70))


def _cylinder_interior(radius: float, height: float, rng: np.random.Generator) -> np.ndarray:
    """Rim, wall, cap and interior points (M, 3) of an upright centred cylinder."""
    ang = rng.uniform(0, 2 * np.pi, 600)
    rad = radius * np.sqrt(rng.uniform(0, 1, 600))
    rad[:300] = radius  # the wall and both rims
    z = rng.uniform(-height / 2, height / 2, 600)
    z[:100], z[100:200] = height / 2, -height / 2
    z[300:400], z[400:500] = height / 2, -height / 2  # the caps
    return np.stack([rad * np.cos(ang), rad * np.sin(ang), z], axis=1)


def test_cylinder_capsules_contain_their_cylinder_and_reach_little_above_it():
    rng = np.random.default_rng(5)
    for radius, height in CYLINDERS:
        caps = shape_capsules("cylinder", (radius, height))
        assert 1 <= len(caps) <= CYLINDER_MAX_CAPSULES, (radius, height)
        pts = _cylinder_interior(radius, height, rng)
        inside = np.zeros(len(pts), dtype=bool)
        for a, b, r in caps:
            inside |= _inside(pts, a, b, r)
        assert inside.all(), (radius, height, pts[~inside][:3])
        top = max(max(a[2], b[2]) + r for a, b, r in caps) - height / 2
        wall = max(np.hypot(*p[:2]) + r for a, b, r in caps for p in (a, b)) - radius
        if len(caps) == 1:
            assert max(top, wall) <= BOX_KEEP_REACH, (radius, height)
        else:
            # a tile reaches BOX_REACH past its box, and the box past the disc at most a cell
            assert top <= 0.03 and wall <= 0.045, (radius, height, top, wall)
    # the figures of the docstring and docs/collisions.md: a coaster 16 cm across was one
    # capsule reaching 7.1 cm above its top face (a block on it was inside), then 4 strips
    # of the grid reaching 1.45 cm, now 15 thin strips
    coaster = shape_capsules("cylinder", (0.08, 0.02))
    assert shape_capsule("cylinder", (0.08, 0.02))[2] - 0.01 == pytest.approx(0.0706, abs=1e-3)
    assert len(coaster) == 15
    assert max(max(a[2], b[2]) + r for a, b, r in coaster) - 0.01 == pytest.approx(0.0013,
                                                                                  abs=1e-4)
    for radius, height in ((0.08, 0.02), (0.04, 0.01), (0.10, 0.01)):  # thin: strips
        caps = shape_capsules("cylinder", (radius, height))
        top = max(max(a[2], b[2]) + r for a, b, r in caps) - height / 2
        assert top <= THIN_REACH + 1e-12 and len(caps) <= THIN_MAX_CAPSULES, (radius, height)
    side = shape_capsules("cylinder", (0.12, 0.08))
    # 24 cm across, 8 cm high: 30 capsules reached 1.7 cm above its top, and the fingers,
    # coming down beside a block standing on it, stopped 0.4 cm short of the grasp
    assert len(side) == 36
    assert max(max(a[2], b[2]) + r for a, b, r in side) - 0.04 == pytest.approx(0.0146,
                                                                                abs=5e-4)
    assert len(shape_capsules("cylinder", (0.03, 0.10))) == 1  # a can


def test_bad_kinds_and_shapes_are_named():
    with pytest.raises(GeometryError, match="kind 'crane'"):
        make_body(AgentInfo("c", "crane", (0,) * 6, "xyz", (0, 0, 0), 1, 1, 1))
    with pytest.raises(GeometryError, match="cloth"):
        shape_capsule("cloth", (0.1, 0.1))
    with pytest.raises(GeometryError, match="positive"):
        shape_capsule("box", (0.1, 0.0, 0.1))
    assert isinstance(make_body(ARM_INFO), UR5eBody)
    assert isinstance(make_body(POINT_INFO), PointBody)


def test_linearise_is_joints_capsules_and_jacobians_in_one_call():
    body = UR5eBody(ARM_INFO)
    positions, angles, q = _reachable_path(body, 6)
    positions = positions.copy()
    positions[3] = [5.0, 0.0, 0.2]  # unreachable
    lin = body.linearise(positions, angles)
    seed = body.kinematics.home_seed(positions[0])
    q = body.joints_for(positions, angles, seed)
    np.testing.assert_array_equal(lin.joints, q)
    caps = body.at_joints(q)
    # two einsum paths: equal up to the order of the sums
    np.testing.assert_allclose(lin.capsules.a, caps.a, atol=1e-15)
    np.testing.assert_allclose(lin.capsules.b, caps.b, atol=1e-15)
    da, db = body.endpoint_jacobians(q, angles)
    np.testing.assert_allclose(lin.da, da, atol=1e-14)
    np.testing.assert_allclose(lin.db, db, atol=1e-14)
    assert np.isnan(lin.da[3]).all() and np.isnan(lin.capsules.a[3]).all()
    point = PointBody(POINT_INFO).linearise(positions, angles)
    k = len(PointBody(POINT_INFO).names)  # palm and fingers
    assert point.joints is None and point.capsules.a.shape == (6, k, 3)
    np.testing.assert_array_equal(point.da, np.broadcast_to(np.eye(3), (6, k, 3, 3)))


def test_with_opening_moves_only_the_fingers():
    for body in (UR5eBody(ARM_INFO), PointBody(POINT_INFO)):
        closed = body.with_opening(0.02)
        assert body.opening == FINGER_OPEN and closed.opening == 0.02
        if isinstance(body, UR5eBody):
            q = np.random.default_rng(4).uniform(-2, 2, (3, 6))
            open_caps, closed_caps = body.at_joints(q), closed.at_joints(q)
        else:
            pos, ang = np.zeros((3, 3)), np.zeros((3, 3))
            open_caps, closed_caps = body.at_pose(pos, ang)[0], closed.at_pose(pos, ang)[0]
        for k, name in enumerate(body.names):
            moved = np.linalg.norm(open_caps.a[:, k] - closed_caps.a[:, k], axis=-1).max()
            if name.startswith("finger"):
                assert moved == pytest.approx(FINGER_OPEN - 0.02)
            else:
                assert moved == 0.0
        # the re-opened body equals one built with that opening
        fresh = type(body)(ARM_INFO if isinstance(body, UR5eBody) else POINT_INFO, opening=0.02)
        np.testing.assert_allclose(fresh._local_a, closed._local_a)
    with pytest.raises(GeometryError, match="opening"):
        UR5eBody(ARM_INFO).with_opening(0.2)


def test_linearise_all_equals_one_call_per_agent():
    other = AgentInfo("right", "ur5e", (0.1, 0.45, 0.0, 0.0, 0.0, -2.0), "pose",
                      (0.4, 0.1, 0.2), 0.5, 1.0, 0.85)
    left, right = UR5eBody(ARM_INFO), UR5eBody(other).with_opening(0.01)
    point = PointBody(POINT_INFO)
    pl, al, _ = _reachable_path(left, 6)
    pr = pl * [1.0, -1.0, 1.0]
    pr[2] = [4.0, 0.0, 0.0]  # unreachable for the right arm
    items = [(left, pl, al, None), (point, pl[:4], al[:4], None),
             (right, pr, al, right.kinematics.home_seed(pr[0]))]
    together = linearise_all(items)
    for (body, pos, ang, seed), lin in zip(items, together, strict=True):
        alone = body.linearise(pos, ang, seed)
        np.testing.assert_array_equal(lin.capsules.a, alone.capsules.a)
        np.testing.assert_array_equal(lin.capsules.b, alone.capsules.b)
        assert lin.capsules.names == alone.capsules.names
        np.testing.assert_allclose(lin.da, alone.da, atol=1e-12)
        np.testing.assert_allclose(lin.db, alone.db, atol=1e-12)
        if alone.joints is None:
            assert lin.joints is None
        else:
            np.testing.assert_array_equal(lin.joints, alone.joints)
    assert np.isnan(together[2].capsules.a[2]).all() and np.isfinite(together[0].da).all()


def test_capsule_clearance_bounds_pybullet_distance_between_two_arms(bullet):
    """The capsule distance of two arms never exceeds PyBullet's distance between the URDF
    bodies (the capsules contain them) and is not far below it (they are not fat)."""
    from gocmpc.geometry.clearance import pairwise_clearance

    pybullet, client = bullet
    infos = [AgentInfo("l", "ur5e", (0.0, -0.45, 0.0, 0.0, 0.0, 1.5708), "pose", (0, 0, 0),
                       1, 1, 1),
             AgentInfo("r", "ur5e", (0.05, 0.45, 0.0, 0.0, 0.0, -1.5708), "pose", (0, 0, 0),
                       1, 1, 1)]
    loaded = [_load(pybullet, client, "ur5e.urdf", list(i.base[:3]),
                    pybullet.getQuaternionFromEuler(list(i.base[3:]))) for i in infos]
    models = [UR5eBody(i) for i in infos]
    rng = np.random.default_rng(7)
    gaps, compared = [], 0
    for _ in range(40):
        caps = {}
        for info, model, (body, joints, _) in zip(infos, models, loaded, strict=True):
            # a tool-down pose over the middle of the table, reached by IK
            p = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.15, 0.15),
                          rng.uniform(0.1, 0.4)])
            c, q = model.at_pose(p[None], rng.uniform(-0.4, 0.4, (1, 3)))
            if not np.isfinite(q).all():
                break
            for name, v in zip(ARM, q[0], strict=True):
                pybullet.resetJointState(body, joints[name], float(v), physicsClientId=client)
            for finger in ("finger_left", "finger_right"):
                pybullet.resetJointState(body, joints[finger], FINGER_OPEN,
                                         physicsClientId=client)
            caps[info.name] = c
        if len(caps) < 2:
            continue
        points = pybullet.getClosestPoints(loaded[0][0], loaded[1][0], 2.0,
                                           physicsClientId=client)
        bullet_min = min(pt[8] for pt in points)
        if bullet_min < 0:  # interpenetrating: PyBullet's depth is not a distance to compare
            continue
        capsule_min = pairwise_clearance(caps).distance
        assert capsule_min <= bullet_min + 1e-4
        gaps.append(bullet_min - capsule_min)
        compared += 1
    assert compared >= 15
    # the over-approximation seen from outside: a few cm at most (hemispheres, palm corners)
    assert max(gaps) < 0.04 and np.median(gaps) < 0.015
