"""Closest points and signed distances between capsules, boxes and the table plane.

Every function broadcasts over leading dimensions: the endpoints are ``(..., 3)`` arrays whose
leading shapes broadcast together, and every result has that broadcast shape (``(...)`` for
scalars per pair, ``(..., 3)`` for points and normals). Units are metres.

A capsule is a segment ``a -> b`` swept by a sphere of radius ``r``; its signed distance to
another shape is the distance between the segment and the shape minus ``r`` (negative when they
overlap: then it is minus the penetration depth along the returned normal, exactly for two
capsules and for a capsule whose segment stays outside a box).

Gradients: at a unique closest pair the signed distance of two capsules is differentiable in the
endpoints and, by the envelope theorem, ``d dist / d a1 = (1 - s) n``, ``d dist / d b1 = s n``,
``d dist / d a2 = -(1 - t) n``, ``d dist / d b2 = -t n`` with ``n`` the unit normal from 2 to 1.
:func:`capsule_gradients` returns exactly these; the same holds for a capsule against a box or
the plane with the shape fixed. The tests check them against finite differences.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: squared segment length (m^2) under which a segment is treated as a point
_DEGENERATE = 1e-18
#: relative size of ``|d1 x d2|^2`` under which two segments are treated as parallel
_PARALLEL = 1e-12
#: golden-section steps of the capsule-box search: the bracket shrinks to 0.618^k of the
#: segment (k = 30: 5e-7, 0.2 um on a 0.4 m link)
_GOLDEN_ITERATIONS = 30


class SegmentClosest(NamedTuple):
    """Closest points of two segment sets: ``distance`` (...), ``p1``/``p2`` (..., 3), ``s``/``t``
    (...) in [0, 1] with ``p1 = a1 + s (b1 - a1)`` and ``p2 = a2 + t (b2 - a2)``."""

    distance: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    s: np.ndarray
    t: np.ndarray


class CapsuleDistance(NamedTuple):
    """Signed distance (...) of two capsule sets, unit ``normal`` (..., 3) from 2 to 1, and the
    segment parameters ``s`` (capsule 1) and ``t`` (capsule 2) of the witness points (...)."""

    distance: np.ndarray
    normal: np.ndarray
    s: np.ndarray
    t: np.ndarray


class ShapeDistance(NamedTuple):
    """Signed distance (...) of a capsule to a fixed shape, the unit ``normal`` (..., 3) from the
    shape to the capsule, and the capsule parameter ``s`` (...) of the witness point."""

    distance: np.ndarray
    normal: np.ndarray
    s: np.ndarray


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", u, v)


def _safe_div(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """num / den where den != 0, else 0 (the callers pick another branch there)."""
    ok = den != 0
    return np.where(ok, num / np.where(ok, den, 1.0), 0.0)


def segment_closest(a1: np.ndarray, b1: np.ndarray, a2: np.ndarray,
                    b2: np.ndarray) -> SegmentClosest:
    """Closest points between segments ``a1 -> b1`` and ``a2 -> b2``, all (..., 3) broadcastable.

    The classic clamped solution of the 2x2 normal equations (Ericson, Real-Time Collision
    Detection, 5.1.9), written branch-free over the leading dimensions. Parallel segments get
    ``s`` from the clamped projection of ``a2``'s side (any closest pair is equally valid);
    a degenerate segment (a point) gets its parameter 0.
    """
    a1, b1, a2, b2 = (np.asarray(v, dtype=float) for v in (a1, b1, a2, b2))
    # no broadcast_arrays: every expression below broadcasts by itself (cheaper on the
    # small arrays of a control cycle); s and t are broadcast to the full shape at the end
    d1 = b1 - a1
    d2 = b2 - a2
    r = a1 - a2
    aa = _dot(d1, d1)
    ee = _dot(d2, d2)
    ff = _dot(d2, r)
    cc = _dot(d1, r)
    bb = _dot(d1, d2)
    denom = aa * ee - bb * bb
    p1_point = aa <= _DEGENERATE
    p2_point = ee <= _DEGENERATE
    parallel = denom <= _PARALLEL * aa * ee
    # general case: the unclamped minimiser of s, clamped; parallel: s = 0 is as good as any
    s = np.where(parallel, 0.0, np.clip(_safe_div(bb * ff - cc * ee, denom), 0.0, 1.0))
    t = _safe_div(bb * s + ff, ee)
    # t outside [0, 1]: clamp it and recompute s for the clamped t
    s = np.where(t < 0.0, np.clip(_safe_div(-cc, aa), 0.0, 1.0),
                 np.where(t > 1.0, np.clip(_safe_div(bb - cc, aa), 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # degenerate segments: a point against a segment, or two points
    s = np.where(p1_point, 0.0, s)
    t = np.where(p1_point, np.clip(_safe_div(ff, ee), 0.0, 1.0), t)
    s = np.where(p2_point & ~p1_point, np.clip(_safe_div(-cc, aa), 0.0, 1.0), s)
    t = np.where(p2_point, 0.0, t)
    shape = np.broadcast_shapes(a1.shape, b1.shape, a2.shape, b2.shape)[:-1]
    s = np.broadcast_to(s, shape)
    t = np.broadcast_to(t, shape)
    p1 = a1 + s[..., None] * d1
    p2 = a2 + t[..., None] * d2
    gap = p1 - p2
    return SegmentClosest(np.sqrt(_dot(gap, gap)), p1, p2, s, t)


def _unit_or(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """v / |v| where |v| > 0, else the (already unit) fallback."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    ok = n > 1e-12
    return np.where(ok, v / np.where(ok, n, 1.0), fallback)


def _perpendicular(d: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each d (..., 3); +z where d is zero."""
    ex = np.broadcast_to(np.array([1.0, 0.0, 0.0]), d.shape)
    ey = np.broadcast_to(np.array([0.0, 1.0, 0.0]), d.shape)
    use_y = np.abs(d[..., :1]) > 0.9 * np.linalg.norm(d, axis=-1, keepdims=True)
    ez = np.broadcast_to(np.array([0.0, 0.0, 1.0]), d.shape)
    return _unit_or(np.cross(d, np.where(use_y, ey, ex)), ez)


def capsule_distance(a1: np.ndarray, b1: np.ndarray, r1: np.ndarray | float, a2: np.ndarray,
                     b2: np.ndarray, r2: np.ndarray | float) -> CapsuleDistance:
    """Signed distance ``|p1 - p2| - r1 - r2`` of capsules (a1, b1, r1) and (a2, b2, r2).

    Endpoints (..., 3), radii broadcastable to (...). The normal points from capsule 2 to
    capsule 1; where the segments touch (distance 0) it falls back to ``d1 x d2`` (or any
    perpendicular of ``d1`` for parallel segments), so it is always a unit vector.
    """
    c = segment_closest(a1, b1, a2, b2)
    apart = c.distance > 1e-12
    normal = (c.p1 - c.p2) / np.where(apart, c.distance, 1.0)[..., None]
    if not np.all(apart):
        # touching segments are rare: their fallback normal only where it is needed
        d1 = np.asarray(b1, dtype=float) - np.asarray(a1, dtype=float)
        d2 = np.asarray(b2, dtype=float) - np.asarray(a2, dtype=float)
        d1, d2 = np.broadcast_arrays(d1, d2)
        fallback = _unit_or(np.cross(d1, d2), _perpendicular(d1))
        normal = np.where(apart[..., None], normal, np.broadcast_to(fallback, normal.shape))
    dist = c.distance - np.asarray(r1, dtype=float) - np.asarray(r2, dtype=float)
    return CapsuleDistance(dist, normal, c.s, c.t)


def capsule_gradients(normal: np.ndarray, s: np.ndarray,
                      t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Gradients (..., 3) of a capsule pair's signed distance wrt a1, b1, a2, b2 (see module)."""
    s = np.asarray(s, dtype=float)[..., None]
    t = np.asarray(t, dtype=float)[..., None]
    return (1.0 - s) * normal, s * normal, -(1.0 - t) * normal, -t * normal


def _box_signed(p: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (...) of box-frame points p (..., 3) to the box |x| <= h, and its
    gradient (..., 3): outwards from the nearest surface point, or the nearest face's normal
    inside."""
    q = np.abs(p) - h
    outside = np.maximum(q, 0.0)
    out_norm = np.linalg.norm(outside, axis=-1)
    inside = np.minimum(np.max(q, axis=-1), 0.0)
    sign = np.where(p < 0.0, -1.0, 1.0)
    face = np.argmax(q, axis=-1)
    face_normal = np.zeros_like(p)
    np.put_along_axis(face_normal, face[..., None], 1.0, axis=-1)
    ok = out_norm > 1e-15
    grad_out = outside / np.where(ok, out_norm, 1.0)[..., None]
    grad = sign * np.where(ok[..., None], grad_out, face_normal)
    return out_norm + inside, grad


def _box_value(p: tuple[np.ndarray, ...], h: tuple[np.ndarray, ...]) -> np.ndarray:
    """Signed distance (...) of box-frame points, given as their 3 coordinate arrays (...), to
    the box |x| <= h (value only). Written per coordinate: NumPy reductions over a trailing
    axis of length 3 cost more than the arithmetic itself."""
    q0, q1, q2 = (np.abs(p[i]) - h[i] for i in range(3))
    m0, m1, m2 = (np.maximum(q, 0.0) for q in (q0, q1, q2))
    inside = np.minimum(np.maximum(np.maximum(q0, q1), q2), 0.0)
    return np.sqrt(m0 * m0 + m1 * m1 + m2 * m2) + inside


def _convex_argmin(f, shape: tuple[int, ...]) -> np.ndarray:
    """The minimiser s (``shape``) in [0, 1] of a function ``f`` of s that is convex (a
    convex shape's signed distance along a segment): a golden-section search
    (``_GOLDEN_ITERATIONS`` steps), all at once, with the ends compared explicitly."""
    # convexity: f1 <= f2 puts a minimiser in [lo, x2], else in [x1, hi]; the surviving
    # inner point is reused, so one new evaluation per step
    golden = (np.sqrt(5.0) - 1.0) / 2.0
    lo = np.zeros(shape)
    hi = np.ones(shape)
    x1, x2 = hi - golden, lo + golden
    f1, f2 = f(x1), f(x2)
    for _ in range(_GOLDEN_ITERATIONS):
        left = f1 <= f2
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        xn = np.where(left, hi - golden * (hi - lo), lo + golden * (hi - lo))
        fn = f(xn)
        x1, x2, f1, f2 = (np.where(left, xn, x2), np.where(left, x1, xn),
                          np.where(left, fn, f2), np.where(left, f1, fn))
    s = (lo + hi) / 2.0
    # a monotone f has its minimum at an end, which the open search only approaches
    f0, fs, fe = f(np.zeros_like(s)), f(s), f(np.ones_like(s))
    return np.where(f0 <= np.minimum(fs, fe), 0.0, np.where(fe < fs, 1.0, s))


def _local(a: np.ndarray, b: np.ndarray, pose: np.ndarray):
    """Segments a, b (..., 3) in the frame of ``pose`` (4, 4) or (..., 4, 4): start, direction
    (..., 3) each, and the frame's rotation (..., 3, 3)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    pose = np.asarray(pose, dtype=float)
    rot = pose[..., :3, :3]
    centre = pose[..., :3, 3]
    la = np.einsum("...ji,...j->...i", rot, a - centre)  # p_local = R^T (p - c)
    lb = np.einsum("...ji,...j->...i", rot, b - centre)
    la, lb = np.broadcast_arrays(la, lb)
    return la, lb - la, rot


def capsule_box_distance(a: np.ndarray, b: np.ndarray, r: np.ndarray | float,
                         box_pose: np.ndarray, half_extents: np.ndarray) -> ShapeDistance:
    """Signed distance of capsules (a, b (..., 3), r) to boxes (negative inside).

    ``box_pose`` (4, 4) or (..., 4, 4) is the box centre's world transform, ``half_extents``
    (3,) or (..., 3) its half sizes. The box's signed distance is convex in space, hence along
    the segment, so its minimum over ``s`` is found by :func:`_convex_argmin`. When the
    segment passes through the box the value is minus the depth of its deepest point (the
    box-side penetration, not a minimum translation distance). The normal (world, unit)
    points from the box to the capsule.
    """
    la, d, rot = _local(a, b, box_pose)
    h = np.asarray(half_extents, dtype=float)
    a3 = tuple(la[..., i] for i in range(3))
    d3 = tuple(d[..., i] for i in range(3))
    h3 = tuple(h[..., i] for i in range(3))
    s = _convex_argmin(lambda t: _box_value(tuple(a3[i] + t * d3[i] for i in range(3)), h3),
                       la.shape[:-1])
    sd, grad = _box_signed(la + s[..., None] * d, h)
    normal = np.einsum("...ij,...j->...i", rot, grad)
    return ShapeDistance(sd - np.asarray(r, dtype=float), normal, s)


def _cylinder_signed(p: np.ndarray, radius: float, half: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (...) of cylinder-frame points p (..., 3) to the upright cylinder
    (axis z) of ``radius`` and half height ``half``, and its gradient (..., 3)."""
    rho = np.hypot(p[..., 0], p[..., 1])
    q0, q1 = rho - radius, np.abs(p[..., 2]) - half
    m0, m1 = np.maximum(q0, 0.0), np.maximum(q1, 0.0)
    out = np.hypot(m0, m1)
    value = out + np.minimum(np.maximum(q0, q1), 0.0)
    safe = np.where(rho > 1e-12, rho, 1.0)
    er = np.stack([np.where(rho > 1e-12, p[..., 0] / safe, 1.0),
                   np.where(rho > 1e-12, p[..., 1] / safe, 0.0), np.zeros_like(rho)], axis=-1)
    ez = np.zeros_like(p)
    ez[..., 2] = np.where(p[..., 2] < 0.0, -1.0, 1.0)
    ok = out > 1e-15
    w = np.where(ok, out, 1.0)
    grad_out = (m0 / w)[..., None] * er + (m1 / w)[..., None] * ez
    grad_in = np.where((q0 > q1)[..., None], er, ez)
    return value, np.where(ok[..., None], grad_out, grad_in)


def capsule_cylinder_distance(a: np.ndarray, b: np.ndarray, r: np.ndarray | float,
                              pose: np.ndarray, radius: float, height: float) -> ShapeDistance:
    """Signed distance of capsules (a, b (..., 3), r) to a solid cylinder of ``radius`` and
    full ``height``, axis along the z of ``pose`` (4, 4), centred at its origin; as
    :func:`capsule_box_distance` (the cylinder's signed distance is convex too)."""
    la, d, rot = _local(a, b, pose)

    def f(t: np.ndarray) -> np.ndarray:
        return _cylinder_signed(la + t[..., None] * d, radius, height / 2)[0]

    s = _convex_argmin(f, la.shape[:-1])
    sd, grad = _cylinder_signed(la + s[..., None] * d, radius, height / 2)
    normal = np.einsum("...ij,...j->...i", rot, grad)
    return ShapeDistance(sd - np.asarray(r, dtype=float), normal, s)


def capsule_plane_distance(a: np.ndarray, b: np.ndarray, r: np.ndarray | float,
                           height: float = 0.0) -> ShapeDistance:
    """Signed distance of capsules (a, b (..., 3), r) to the half space z <= ``height`` (the
    table top): ``min(a_z, b_z) - height - r``, normal +z, ``s`` the lower endpoint (0 on ties)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a, b = np.broadcast_arrays(a, b)
    low_a = a[..., 2] <= b[..., 2]
    z = np.where(low_a, a[..., 2], b[..., 2])
    normal = np.broadcast_to(np.array([0.0, 0.0, 1.0]), a.shape).copy()
    return ShapeDistance(z - height - np.asarray(r, dtype=float), normal,
                         np.where(low_a, 0.0, 1.0))
