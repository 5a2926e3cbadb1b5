"""Capsule, box and plane distances against brute force and finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from gocmpc.geometry.distance import (
    capsule_box_distance,
    capsule_distance,
    capsule_gradients,
    capsule_plane_distance,
    segment_closest,
)
from gocmpc.geometry.ur5e import pose_matrices, rotation_matrices

SAMPLES = np.linspace(0.0, 1.0, 401)
STEPS = len(SAMPLES) - 1


def brute_segments(a1, b1, a2, b2) -> float:
    """Distance of two segments by dense sampling of both (plus a local refinement)."""
    p = a1 + SAMPLES[:, None] * (b1 - a1)
    q = a2 + SAMPLES[:, None] * (b2 - a2)
    d = np.linalg.norm(p[:, None] - q[None], axis=-1)
    return float(d.min())


def random_cases(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 4, 3) endpoint sets: generic, parallel, collinear, crossing and degenerate ones."""
    cases = rng.normal(size=(n, 4, 3)) * 0.3
    k = n // 6
    # parallel: b2 - a2 along b1 - a1
    d = cases[:k, 1] - cases[:k, 0]
    cases[:k, 3] = cases[:k, 2] + d * rng.uniform(-2, 2, (k, 1))
    # collinear and overlapping
    cases[k:2 * k, 2] = cases[k:2 * k, 0] + 0.3 * (cases[k:2 * k, 1] - cases[k:2 * k, 0])
    cases[k:2 * k, 3] = cases[k:2 * k, 0] + 1.4 * (cases[k:2 * k, 1] - cases[k:2 * k, 0])
    # first segment a point, second a point, both points
    cases[2 * k:3 * k, 1] = cases[2 * k:3 * k, 0]
    cases[3 * k:4 * k, 3] = cases[3 * k:4 * k, 2]
    cases[4 * k:4 * k + k // 2, 1] = cases[4 * k:4 * k + k // 2, 0]
    cases[4 * k:4 * k + k // 2, 3] = cases[4 * k:4 * k + k // 2, 2]
    # crossing: the segments intersect at their midpoints
    m = cases[5 * k:6 * k, 0] * 0 + rng.normal(size=(k, 3)) * 0.1
    u = rng.normal(size=(k, 3))
    v = rng.normal(size=(k, 3))
    cases[5 * k:6 * k] = np.stack([m - u * 0.2, m + u * 0.2, m - v * 0.1, m + v * 0.1], axis=1)
    return cases


def test_segment_closest_matches_brute_force_incl_parallel_and_degenerate():
    rng = np.random.default_rng(1)
    cases = random_cases(rng, 120)
    a1, b1, a2, b2 = (cases[:, i] for i in range(4))
    res = segment_closest(a1, b1, a2, b2)
    brute = np.array([brute_segments(*c) for c in cases])
    # sampling each segment at 1/STEPS over-estimates by at most a step of each
    step = (np.linalg.norm(b1 - a1, axis=1) + np.linalg.norm(b2 - a2, axis=1)) / STEPS
    assert np.all(res.distance <= brute + 1e-12)
    assert np.all(res.distance >= brute - step - 1e-12)
    # the witnesses are on the segments, at the reported parameters, that far apart
    assert np.all((res.s >= 0) & (res.s <= 1) & (res.t >= 0) & (res.t <= 1))
    np.testing.assert_allclose(res.p1, a1 + res.s[:, None] * (b1 - a1), atol=1e-12)
    np.testing.assert_allclose(res.p2, a2 + res.t[:, None] * (b2 - a2), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(res.p1 - res.p2, axis=1), res.distance,
                               atol=1e-12)
    # crossing segments touch
    np.testing.assert_allclose(res.distance[100:120], 0.0, atol=1e-9)


def test_segment_closest_broadcasts():
    rng = np.random.default_rng(2)
    a1 = rng.normal(size=(5, 1, 3))
    b1 = rng.normal(size=(5, 1, 3))
    a2 = rng.normal(size=(1, 7, 3))
    b2 = rng.normal(size=(1, 7, 3))
    res = segment_closest(a1, b1, a2, b2)
    assert res.distance.shape == (5, 7)
    assert res.p1.shape == (5, 7, 3)
    one = segment_closest(a1[3, 0], b1[3, 0], a2[0, 4], b2[0, 4])
    assert res.distance[3, 4] == pytest.approx(float(one.distance))


def test_capsule_distance_signed_and_normal():
    # two parallel vertical capsules 0.3 apart along x, radii 0.1 and 0.05
    res = capsule_distance(np.array([0.3, 0, 0]), np.array([0.3, 0, 1]), 0.1,
                           np.array([0.0, 0, 0.5]), np.array([0.0, 0, 2]), 0.05)
    assert float(res.distance) == pytest.approx(0.15)
    np.testing.assert_allclose(res.normal, [1, 0, 0], atol=1e-12)
    # overlapping: negative by the depth
    res = capsule_distance(np.array([0.1, 0, 0]), np.array([0.1, 0, 1]), 0.1,
                           np.array([0.0, 0, 0]), np.array([0.0, 0, 1]), 0.05)
    assert float(res.distance) == pytest.approx(-0.05)
    # intersecting segments: distance -r1-r2 and still a unit normal
    res = capsule_distance(np.array([-1.0, 0, 0]), np.array([1.0, 0, 0]), 0.02,
                           np.array([0.0, -1, 0]), np.array([0.0, 1, 0]), 0.03)
    assert float(res.distance) == pytest.approx(-0.05)
    assert np.linalg.norm(res.normal) == pytest.approx(1.0)


def _fd_grad(fun, x: np.ndarray, eps: float = 1e-7) -> np.ndarray:
    g = np.zeros(3)
    for i in range(3):
        dx = np.zeros(3)
        dx[i] = eps
        g[i] = (fun(x + dx) - fun(x - dx)) / (2 * eps)
    return g


def test_capsule_distance_gradient_matches_finite_differences():
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(60):
        a1, b1, a2, b2 = rng.normal(size=(4, 3)) * 0.3
        res = capsule_distance(a1, b1, 0.05, a2, b2, 0.04)
        if float(res.distance) < -0.085:  # segments touch: the distance has a kink
            continue
        grads = capsule_gradients(res.normal, res.s, res.t)
        pts = [a1, b1, a2, b2]
        for k in range(4):
            def f(x, k=k, pts=pts):
                p = list(pts)
                p[k] = x
                return float(capsule_distance(p[0], p[1], 0.05, p[2], p[3], 0.04).distance)
            np.testing.assert_allclose(grads[k], _fd_grad(f, pts[k]), atol=1e-6)
        checked += 1
    assert checked > 50


def brute_box(a, b, pose, h) -> float:
    """Signed distance of a segment to a box by dense sampling along the segment."""
    p = a + SAMPLES[:, None] * (b - a)
    local = (p - pose[:3, 3]) @ pose[:3, :3]
    q = np.abs(local) - h
    sd = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    return float(sd.min())


def test_capsule_box_distance_matches_brute_force():
    rng = np.random.default_rng(4)
    n = 120
    a = rng.normal(size=(n, 3)) * 0.07
    b = a + rng.normal(size=(n, 3)) * 0.12
    b[:10] = a[:10]  # degenerate capsules: spheres
    poses = pose_matrices(rng.normal(size=(n, 3)) * 0.05,
                          rotation_matrices(rng.uniform(-np.pi, np.pi, (n, 3))))
    h = np.array([0.05, 0.03, 0.02])
    res = capsule_box_distance(a, b, 0.01, poses, h)
    brute = np.array([brute_box(a[i], b[i], poses[i], h) for i in range(n)]) - 0.01
    step = np.linalg.norm(b - a, axis=1) / STEPS
    assert np.all(res.distance <= brute + 1e-9)
    assert np.all(res.distance >= brute - step - 1e-9)
    assert (res.distance < 0).sum() > 10 and (res.distance > 0).sum() > 10
    np.testing.assert_allclose(np.linalg.norm(res.normal, axis=1), 1.0, atol=1e-9)


def test_capsule_box_gradient_matches_finite_differences():
    rng = np.random.default_rng(5)
    pose = pose_matrices(np.array([0.0, 0.0, 0.1]), rotation_matrices(np.array([0.3, -0.2, 1.0])))
    h = np.array([0.05, 0.04, 0.03])
    checked = 0
    for _ in range(40):
        a, b = rng.normal(size=(2, 3)) * 0.2 + np.array([0, 0, 0.1])
        res = capsule_box_distance(a, b, 0.02, pose, h)
        if float(res.distance) < 0:  # keep to the smooth outside region
            continue
        s = float(res.s)
        for k, (x, w) in enumerate(((a, 1 - s), (b, s))):
            def f(y, k=k, a=a, b=b):
                pa, pb = (y, b) if k == 0 else (a, y)
                return float(capsule_box_distance(pa, pb, 0.02, pose, h).distance)
            np.testing.assert_allclose(w * res.normal, _fd_grad(f, x, 1e-6), atol=2e-5)
        checked += 1
    assert checked > 20


def test_capsule_plane_distance():
    a = np.array([[0.0, 0, 0.2], [0.0, 0, 0.5]])
    b = np.array([[0.0, 0, 0.1], [0.0, 0, 0.6]])
    res = capsule_plane_distance(a, b, 0.05, height=0.02)
    np.testing.assert_allclose(res.distance, [0.03, 0.43])
    np.testing.assert_allclose(res.s, [1.0, 0.0])
    np.testing.assert_allclose(res.normal, [[0, 0, 1], [0, 0, 1]])


def test_capsule_cylinder_distance_matches_a_dense_search_along_the_segment():
    from gocmpc.geometry.distance import capsule_cylinder_distance

    rng = np.random.default_rng(3)
    pose = np.eye(4)
    pose[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    pose[:3, 3] = [0.3, 0.1, 0.04]
    radius, height = 0.03, 0.08

    def signed(p):
        """The cylinder's signed distance of points ``p`` (..., 3)."""
        q = (p - pose[:3, 3]) @ pose[:3, :3]
        q0, q1 = np.hypot(q[..., 0], q[..., 1]) - radius, np.abs(q[..., 2]) - height / 2
        return (np.hypot(np.maximum(q0, 0.0), np.maximum(q1, 0.0))
                + np.minimum(np.maximum(q0, q1), 0.0))

    a = pose[:3, 3] + rng.normal(0.0, 0.06, (200, 3))
    b = pose[:3, 3] + rng.normal(0.0, 0.06, (200, 3))
    res = capsule_cylinder_distance(a, b, 0.01, pose, radius, height)
    ts = np.linspace(0.0, 1.0, 4001)
    for k in range(len(a)):
        dense = float(signed(a[k] + ts[:, None] * (b[k] - a[k])).min()) - 0.01
        assert res.distance[k] == pytest.approx(dense, abs=5e-5)
        assert np.linalg.norm(res.normal[k]) == pytest.approx(1.0)
    # a point over the top, inside the rim: straight up from the top face
    top = pose[:3, 3] + [0.01, 0.0, 0.06]
    over = capsule_cylinder_distance(top, top, 0.0, pose, radius, height)
    assert float(over.distance) == pytest.approx(0.02)
    np.testing.assert_allclose(over.normal, [0.0, 0.0, 1.0], atol=1e-12)
