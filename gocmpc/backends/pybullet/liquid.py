"""Liquid for pouring: small rigid spheres spawned in a cup, and counting where they end up.

PyBullet has no fluid, so "liquid" is ``count`` rigid spheres of radius ``radius`` stacked in
hexagonal layers on the bottom of the source cup (with a sub-millimetre seeded jitter, so the
pile is not a perfect lattice that pours all at once). They are light, nearly frictionless
and do not bounce, so a tipped cup empties over its lowest lip much as water would. They do
not touch the agents: a cup is grasped from above at its centre, so the holding gripper's
palm spans the open top 2 cm over the rim, where it would catch the stream poured into it.

A particle is *in* a cup when its centre is inside the cup's inner cylinder (radius minus
the wall, between the bottom's top face and the rim) in the cup's current frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gocmpc.backends.pybullet.objects import CUP_WALL, Geometry
from gocmpc.errors import BackendError

#: default number of particles and their radius, m
PARTICLES = 30
PARTICLE_RADIUS = 0.006
#: water density, kg/m^3 (a 6 mm particle weighs 0.9 g)
DENSITY = 1000.0
#: share of the particles that must end in the target cup for a pour to succeed
POUR_FRACTION = 0.8
#: free space left between neighbouring particles, and between them and the cup, m
GAP = 0.0005
#: particle-particle and particle-cup friction: low, so the pile flows
FRICTION = 0.05


@dataclass(frozen=True)
class PourCount:
    """Where the particles of one pour are: ``inside`` of ``total`` in the target cup."""

    source: str
    target: str
    inside: int
    total: int

    @property
    def fraction(self) -> float:
        return self.inside / self.total if self.total else 0.0


def inner_radius(geometry: Geometry) -> float:
    """Radius (m) of the free space inside a cup."""
    return float(geometry.half_extents[0]) - CUP_WALL


def layout(geometry: Geometry, count: int, radius: float,
           rng: np.random.Generator) -> np.ndarray:
    """Particle centres (count, 3) in the cup frame, hexagonal layers from the bottom up.

    Raises BackendError if the particles do not fit below the rim or one would not fit
    across the cup.
    """
    if count < 1:
        raise BackendError(f"a pour needs at least one particle, got {count}")
    if not (math.isfinite(radius) and radius > 0):
        raise BackendError(f"particle radius must be > 0 m, got {radius}")
    h = geometry.half_extents
    free = inner_radius(geometry) - radius - GAP  # furthest a centre may be from the axis
    if free < 0:
        raise BackendError(f"particles of radius {radius} m do not fit in a cup of radius "
                           f"{h[0]} m")
    step = 2 * radius + GAP
    ring = []  # one layer's centres (x, y): a hexagonal lattice clipped to the free disc
    n = int(free / step) + 1
    for i in range(-n - 1, n + 2):
        for j in range(-n - 1, n + 2):
            x, y = step * (i + 0.5 * j), step * j * math.sqrt(3) / 2
            if math.hypot(x, y) <= free + 1e-12:
                ring.append((x, y))
    bottom = -h[2] + CUP_WALL + radius + GAP
    layers = math.ceil(count / len(ring))
    # layers stand on top of each other (no overlap at spawn); the jitter lets them nest
    if bottom + (layers - 1) * step > h[2] - radius:
        raise BackendError(f"{count} particles of radius {radius} m do not fit in the cup "
                           f"(the pile would reach above the rim)")
    out = []
    for k in range(count):
        layer, idx = divmod(k, len(ring))
        x, y = ring[idx]
        out.append((x, y, bottom + layer * step))
    jitter = rng.uniform(-GAP / 2, GAP / 2, (count, 3))
    return np.asarray(out, dtype=float) + jitter


def spawn(pb, cup_position: np.ndarray, cup_rotation: np.ndarray, geometry: Geometry,
          count: int, radius: float, rng: np.random.Generator) -> list[int]:
    """Create ``count`` particle bodies inside a cup at a pose; returns their body ids."""
    local = layout(geometry, count, radius, rng)
    col = pb.createCollisionShape(pb.GEOM_SPHERE, radius=radius)
    vis = pb.createVisualShape(pb.GEOM_SPHERE, radius=radius, rgbaColor=(0.2, 0.5, 0.95, 1.0))
    mass = DENSITY * 4 / 3 * math.pi * radius ** 3
    bodies = []
    for p in local:
        world = cup_position + cup_rotation @ p
        body = pb.createMultiBody(baseMass=mass, baseCollisionShapeIndex=col,
                                  baseVisualShapeIndex=vis, basePosition=world.tolist())
        pb.changeDynamics(body, -1, lateralFriction=FRICTION, rollingFriction=0.0,
                          spinningFriction=0.0, restitution=0.0,
                          # a fast particle could otherwise pass through a 4 mm wall
                          ccdSweptSphereRadius=0.9 * radius)
        bodies.append(body)
    return bodies


def inside(points: np.ndarray, cup_position: np.ndarray, cup_rotation: np.ndarray,
           geometry: Geometry) -> np.ndarray:
    """Which of ``points`` (N, 3) lie inside a cup at a pose: bool (N,)."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    local = (pts - cup_position) @ cup_rotation  # rows: R^T (p - c)
    h = geometry.half_extents
    radial = np.hypot(local[:, 0], local[:, 1])
    return ((radial <= inner_radius(geometry)) & (local[:, 2] >= -h[2] + CUP_WALL)
            & (local[:, 2] <= h[2]))
