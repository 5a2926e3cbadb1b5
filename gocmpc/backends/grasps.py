"""The keypoint-grasp model shared by the worlds without contact physics.

A closing gripper attaches every object that has a keypoint within ``grasp_radius`` of the
tool centre (for a cloth, only its nearest keypoint); attached keypoints then move rigidly
with the tool, rotation included, until the gripper opens; released keypoints stay where
they are. The kinematic world (:class:`gocmpc.backends.kinematic.KinematicWorld`) and the
fake lab around the fake UR5e arms (:class:`gocmpc.backends.ur5e.fake_scene.FakeScene`) both
hold objects this way. Units: m, world frame.
"""

from __future__ import annotations

import numpy as np

from gocmpc.ir.refs import object_of
from gocmpc.ir.scene import Scene


class KeypointGrasps:
    """The keypoints of ``scene`` and which agent holds which of them.

    ``keypoints`` maps ``object.keypoint`` to a world position (3,); ``attached`` maps a
    held keypoint to (agent, its offset (3,) in the tool frame at the grasp).
    """

    def __init__(self, scene: Scene, grasp_radius: float):
        self.grasp_radius = grasp_radius
        self.keypoints: dict[str, np.ndarray] = {k: v.copy()
                                                 for k, v in scene.keypoints().items()}
        self.groups: dict[str, list[str]] = {o.name: o.info.keypoint_keys()
                                             for o in scene.objects}  # object -> its keys
        self.deformable: set[str] = {o.name for o in scene.objects if o.info.deformable}
        self.attached: dict[str, tuple[str, np.ndarray]] = {}

    def grasp(self, agent: str, position: np.ndarray, rotation: np.ndarray,
              only: set[str] | None = None) -> list[str]:
        """Attach to ``agent`` (tool at ``position`` (3,), ``rotation`` (3, 3)) what is in
        reach of it (of the objects ``only``, if given); returns the objects grasped, in
        scene order."""
        grasped = []
        for obj, keys in self.groups.items():
            if only is not None and obj not in only:
                continue
            free = [k for k in keys if k not in self.attached]
            if not free:
                continue
            dists = [float(np.linalg.norm(self.keypoints[k] - position)) for k in free]
            if min(dists) > self.grasp_radius:
                continue
            chosen = [free[int(np.argmin(dists))]] if obj in self.deformable else keys
            for k in chosen:
                self.attached[k] = (agent, rotation.T @ (self.keypoints[k] - position))
            grasped.append(obj)
        return grasped

    def held_in_reach(self, agent: str, position: np.ndarray) -> set[str]:
        """The objects another agent holds by a keypoint within ``grasp_radius`` of
        ``position``: what a gripper closing there closes on beside that agent's."""
        return {object_of(k) for k, (a, _) in self.attached.items()
                if a != agent and np.linalg.norm(self.keypoints[k] - position) <= self.grasp_radius}

    def release(self, agent: str) -> None:
        """Let go of every keypoint ``agent`` holds; they stay where they are."""
        for k in [k for k, (a, _) in self.attached.items() if a == agent]:
            del self.attached[k]

    def carry(self, agent: str, position: np.ndarray, rotation: np.ndarray) -> None:
        """Move the keypoints ``agent`` holds with its tool, now at ``position`` (3,) and
        ``rotation`` (3, 3)."""
        for k, (a, local) in self.attached.items():
            if a == agent:
                self.keypoints[k] = position + rotation @ local

    def held_objects(self, agent: str) -> set[str]:
        """The objects ``agent`` holds a keypoint of."""
        return {object_of(k) for k, (a, _) in self.attached.items() if a == agent}

    def holders(self) -> dict[str, str]:
        """Held keypoint -> the agent holding it (what an Observation's ``attached`` says)."""
        return {k: a for k, (a, _) in self.attached.items()}
