"""Where a tipped cup's liquid lands: particles in the target cup for a grid of spout
offsets over the target's rim and tip angles, in PyBullet, with a scripted floating gripper
(no controller: the geometry of the pour alone).

    python benchmarks/pour_map.py
    python benchmarks/pour_map.py --dx -0.03,-0.015,0 --dz 0.07 --angle 1.85 --hold 2

The gripper grasps the source cup (r 0.035 m, h 0.10 m) at its centre, brings the spout point
(``rim + 0.33 (rim - base)``, the one ``specs/pick_and_pour.yaml`` places) to ``target.rim +
[dx, 0, dz + 0.04]`` leaning 1.2 rad, tips about world y (pitch, towards +x) to ``angle`` at
``[dx, 0, dz]``, holds it ``--hold`` s, stands the cup up and counts the particles (of 30)
inside the target (r 0.045 m). Particles do not touch agents, so only the cups matter.
Frozen simulated time: the result does not depend on the machine.
"""

from __future__ import annotations

import argparse

import numpy as np

from gocmpc.backends.pybullet import PyBulletBackend
from gocmpc.backends.pybullet.liquid import inside
from gocmpc.backends.pybullet.objects import Geometry
from gocmpc.ir.scene import AgentInfo, ObjectInfo, Scene, SceneObject
from gocmpc.mpc.interface import AgentCommand

KEYPOINTS = {"base": (0.0, 0.0, -0.05), "center": (0.0, 0.0, 0.0), "rim": (0.0, 0.0, 0.05)}
SOURCE = np.array([0.0, 0.0, 0.05])
TARGET = np.array([0.0, 0.25, 0.05])
SPOUT = 0.05 * 1.33  # centre -> spout point along the cup's axis, m
LEAN = 1.2  # rad, as the spec's meeting


def _cup(name: str, radius: float, position: np.ndarray) -> SceneObject:
    pos = tuple(float(v) for v in position)
    return SceneObject(ObjectInfo(name, "cup", (radius, 0.10), pos, (0.0, 0.0, 0.0), KEYPOINTS),
                       np.array(pos), np.zeros(3))


class Pour:
    """One scripted pour in a fresh PyBullet world."""

    def __init__(self) -> None:
        self.backend = PyBulletBackend(seed=0)
        hand = AgentInfo("hand", "point", (0.0,) * 6, "pose", (0.0, 0.0, 0.2), 0.5, 2.0, 0.85)
        self.backend.start(Scene((hand,), (_cup("cup", 0.035, SOURCE),
                                           _cup("target", 0.045, TARGET)), 0))
        self.pitch = 0.0

    def move(self, position, pitch: float, duration: float, gripper=None,
             dt: float = 0.05) -> None:
        """A straight line in position and pitch over ``duration`` s, then 0.1 s more."""
        st = self.backend.observe().agents["hand"]
        n = max(1, round(duration / dt))
        s = (np.arange(1, n + 1) / n)[:, None]
        pos = st.position + (np.asarray(position, float) - st.position) * s
        ang = np.array([0.0, self.pitch, 0.0]) + np.array([0.0, pitch - self.pitch, 0.0]) * s
        self.pitch = pitch
        self.backend.command({"hand": AgentCommand(pos, np.zeros_like(pos), ang, dt, gripper)})
        self.backend.advance(duration + 0.1)

    @staticmethod
    def centre(pitch: float, offset) -> np.ndarray:
        """The cup centre that puts the spout at ``target.rim + offset`` tipped by pitch."""
        axis = np.array([np.sin(pitch), 0.0, np.cos(pitch)])
        return TARGET + [0.0, 0.0, 0.05] + np.asarray(offset, float) - SPOUT * axis

    def run(self, dx: float, dz: float, angle: float, hold: float, speed: float) -> int:
        self.move(SOURCE, 0.0, 0.8)
        self.move(SOURCE, 0.0, 0.1, "close")
        self.move(self.centre(0.0, [dx, 0.0, 0.15]), 0.0, 1.2)
        self.move(self.centre(LEAN, [dx, 0.0, dz + 0.04]), LEAN, 0.6)
        self.move(self.centre(angle, [dx, 0.0, dz]), angle, (angle - LEAN) / speed)
        self.backend.advance(hold)
        self.move(self.centre(0.0, [dx, 0.0, 0.15]), 0.0, 1.0)
        self.backend.advance(1.0)
        pos, rot = self.backend.object_pose("target")
        return int(inside(self.backend.particle_positions(), pos, rot,
                          Geometry("cup", (0.045, 0.10))).sum())

    def close(self) -> None:
        self.backend.close()


def _floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dx", default="-0.03,-0.015,0,0.015", help="m, comma-separated")
    ap.add_argument("--dz", default="0.05,0.07", help="m above the target's rim")
    ap.add_argument("--angle", default="1.8,1.85,1.9,1.95", help="tip angles, rad")
    ap.add_argument("--hold", type=float, default=2.0, help="s held tipped")
    ap.add_argument("--speed", type=float, default=2.0, help="tip rate, rad/s")
    args = ap.parse_args()
    print("| angle (rad) | dz (m) | " + " | ".join(f"dx {dx:+.3f}" for dx in _floats(args.dx))
          + " |")
    print("|---|---|" + "---|" * len(_floats(args.dx)))
    for angle in _floats(args.angle):
        for dz in _floats(args.dz):
            cells = []
            for dx in _floats(args.dx):
                pour = Pour()
                try:
                    cells.append(f"{pour.run(dx, dz, angle, args.hold, args.speed)}/30")
                finally:
                    pour.close()
            print(f"| {angle:.2f} | {dz:.3f} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
