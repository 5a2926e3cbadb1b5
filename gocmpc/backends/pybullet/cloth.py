"""Cloth: a mass-spring soft body in PyBullet's deformable world.

The cloth is a flat ``NODES x NODES`` grid mesh of size ``[x, y]`` (m), generated as a
Wavefront ``.obj`` file in a temporary directory, centred on the object's position and turned
by its orientation. Each object keypoint (object frame) is mapped at load time to the nearest
mesh node, and from then on that keypoint *is* the node: a corner keypoint follows the
corner as the cloth deforms. PyBullet calls deformables experimental; known problems are
self-penetration and blow-ups on hard gripper contact, which is why grasping anchors a node
to the tool instead of pinching the cloth between the fingers.
"""

from __future__ import annotations

import os
import tempfile

import numpy as np

from gocmpc.errors import BackendError
from gocmpc.ir.scene import SceneObject

NODES = 13  # nodes per side
SPRING_STIFFNESS = 40.0
SPRING_DAMPING = 0.1
BENDING_STIFFNESS = 2.0
FRICTION = 0.5
MARGIN = 0.004  # collision margin, m


def grid_obj(size_x: float, size_y: float, nodes: int = NODES) -> str:
    """Text of an .obj grid mesh in the xy plane centred on the origin."""
    xs = np.linspace(-size_x / 2, size_x / 2, nodes)
    ys = np.linspace(-size_y / 2, size_y / 2, nodes)
    lines = ["# gocmpc cloth grid"]
    lines += [f"v {x:.6f} {y:.6f} 0.0" for y in ys for x in xs]
    lines += ["vt 0 0"]
    for j in range(nodes - 1):
        for i in range(nodes - 1):
            a = j * nodes + i + 1  # obj indices start at 1
            b, c, d = a + 1, a + nodes, a + nodes + 1
            lines += [f"f {a}/1 {b}/1 {d}/1", f"f {a}/1 {d}/1 {c}/1"]
    return "\n".join(lines) + "\n"


class Cloth:
    """A loaded cloth body: its nodes and the nodes standing for each keypoint."""

    def __init__(self, pb, body: int, name: str, keypoint_nodes: dict[str, int]):
        self.pb = pb
        self.body = body
        self.name = name
        self.keypoint_nodes = keypoint_nodes

    def nodes(self) -> np.ndarray:
        """World positions (N, 3) of every simulation node."""
        _, verts = self.pb.getMeshData(self.body, -1, flags=self.pb.MESH_DATA_SIMULATION_MESH)
        return np.asarray(verts, dtype=float)

    def keypoints(self) -> dict[str, np.ndarray]:
        """Keypoint ``object.keypoint`` -> world position (3,) of its node."""
        nodes = self.nodes()
        return {k: nodes[i].copy() for k, i in self.keypoint_nodes.items()}

    def nearest_node(self, point: np.ndarray) -> tuple[int, float]:
        """Index of the node nearest to ``point`` (3,) and its distance, m."""
        d = np.linalg.norm(self.nodes() - point, axis=1)
        i = int(np.argmin(d))
        return i, float(d[i])

    def keys_near_node(self, node: int, radius: float) -> tuple[str, ...]:
        """The keypoints whose node lies within ``radius`` of ``node`` (the grasped ones)."""
        nodes = self.nodes()
        return tuple(k for k, i in self.keypoint_nodes.items()
                     if np.linalg.norm(nodes[i] - nodes[node]) <= radius)

    def translate(self, shift: np.ndarray) -> None:
        """Move every node by ``shift`` (3,), m."""
        moved = self.nodes() + np.asarray(shift, dtype=float)
        self.pb.resetMeshData(self.body, vertices=moved.tolist())


def load_cloth(pb, obj: SceneObject) -> Cloth:
    """Load a cloth object at its scene pose; maps its keypoints to nodes."""
    info = obj.info
    if len(info.size) < 2 or info.size[0] <= 0 or info.size[1] <= 0:
        raise BackendError(f"cloth {info.name!r}: size must be [x, y] > 0, got {info.size}")
    with tempfile.TemporaryDirectory(prefix="gocmpc_cloth_") as tmp:
        path = os.path.join(tmp, "cloth.obj")
        with open(path, "w") as f:
            f.write(grid_obj(float(info.size[0]), float(info.size[1])))
        body = pb.loadSoftBody(
            path, basePosition=obj.position.tolist(),
            baseOrientation=pb.getQuaternionFromEuler(obj.orientation.tolist()),
            scale=1.0, mass=float(info.mass), useNeoHookean=0, useMassSpring=1,
            useBendingSprings=1, springElasticStiffness=SPRING_STIFFNESS,
            springDampingStiffness=SPRING_DAMPING,
            # damping in all directions also damps free fall: a dropped corner would float
            springDampingAllDirections=0,
            springBendingStiffness=BENDING_STIFFNESS, useSelfCollision=0,
            frictionCoeff=FRICTION, useFaceContact=1, collisionMargin=MARGIN)
    if body < 0:
        raise BackendError(f"cloth {info.name!r}: PyBullet could not load the soft body")
    cloth = Cloth(pb, body, info.name, {})
    nodes = cloth.nodes()
    for key, world in obj.keypoint_world().items():
        cloth.keypoint_nodes[key] = int(np.argmin(np.linalg.norm(nodes - world, axis=1)))
    return cloth
