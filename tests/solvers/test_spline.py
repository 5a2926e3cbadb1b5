"""CubicHermiteSpline: interpolation, continuity, clamping and exact extrema."""

from __future__ import annotations

import numpy as np
import pytest

from gocmpc.errors import SolverError
from gocmpc.solvers.spline import CubicHermiteSpline


def _spline() -> CubicHermiteSpline:
    times = np.array([0.0, 0.7, 1.5, 3.0])
    positions = np.array([[0.0, 0.0], [1.0, 0.5], [1.5, -0.5], [0.0, 0.0]])
    velocities = np.array([[0.2, 0.0], [1.0, -0.3], [-0.5, -0.5], [0.0, 0.0]])
    return CubicHermiteSpline(times, positions, velocities)


def test_interpolates_knot_positions_and_velocities():
    s = _spline()
    for t, p, v in zip(s.times, s.positions, s.velocities, strict=True):
        pos, vel, _ = s.evaluate(t)
        np.testing.assert_allclose(pos, p, atol=1e-12)
        np.testing.assert_allclose(vel, v, atol=1e-12)


def test_position_and_velocity_are_continuous_at_interior_knots():
    s = _spline()
    eps = 1e-7
    for t in s.times[1:-1]:
        p_left, v_left, _ = s.evaluate(t - eps)
        p_right, v_right, _ = s.evaluate(t + eps)
        np.testing.assert_allclose(p_left, p_right, atol=1e-5)
        np.testing.assert_allclose(v_left, v_right, atol=1e-5)


def test_velocity_and_acceleration_are_derivatives():
    s = _spline()
    eps = 1e-6
    for t in [0.3, 1.1, 2.2]:
        p, v, a = s.evaluate(t)
        p_plus, v_plus, _ = s.evaluate(t + eps)
        p_minus, v_minus, _ = s.evaluate(t - eps)
        np.testing.assert_allclose((p_plus - p_minus) / (2 * eps), v, atol=1e-6)
        np.testing.assert_allclose((v_plus - v_minus) / (2 * eps), a, atol=1e-5)


def test_sample_matches_evaluate_and_clamps():
    s = _spline()
    ts = np.array([-1.0, 0.0, 0.35, 1.5, 2.9, 3.0, 5.0])
    sampled = s.sample(ts)
    assert sampled.shape == (7, 2)
    for t, row in zip(ts, sampled, strict=True):
        np.testing.assert_allclose(row, s.evaluate(t)[0], atol=1e-12)
    np.testing.assert_allclose(sampled[0], s.positions[0], atol=1e-12)
    np.testing.assert_allclose(sampled[-1], s.positions[-1], atol=1e-12)
    _, vel_after, acc_after = s.evaluate(10.0)
    np.testing.assert_allclose(vel_after, 0.0)
    np.testing.assert_allclose(acc_after, 0.0)
    _, vel_before, _ = s.evaluate(-1.0)
    np.testing.assert_allclose(vel_before, s.velocities[0])


def test_max_speed_and_accel_match_dense_sampling():
    s = _spline()
    ts = np.linspace(0.0, s.duration, 20001)
    speeds = np.linalg.norm(s.sample_velocity(ts), axis=1)
    accels = np.array([np.linalg.norm(s.evaluate(t)[2]) for t in ts[:-1]])
    assert s.max_speed() == pytest.approx(speeds.max(), rel=1e-6)
    assert s.max_speed() >= speeds.max() - 1e-12
    assert s.max_accel() == pytest.approx(accels.max(), rel=1e-3)
    assert s.max_accel() >= accels.max() - 1e-9


def test_rest_to_rest_segment_has_textbook_peaks():
    # p(t) = 3 t^2 - 2 t^3 for dp = 1, h = 1: peak speed 1.5, peak acceleration 6.
    s = CubicHermiteSpline(np.array([0.0, 1.0]), np.array([[0.0], [1.0]]), np.zeros((2, 1)))
    assert s.max_speed() == pytest.approx(1.5)
    assert s.max_accel() == pytest.approx(6.0)
    assert s.duration == pytest.approx(1.0)


def test_single_knot_is_constant():
    s = CubicHermiteSpline(np.array([0.0]), np.array([[1.0, 2.0, 3.0]]), np.zeros((1, 3)))
    np.testing.assert_allclose(s.sample(np.array([-1.0, 0.0, 4.0])), [[1, 2, 3]] * 3)
    assert s.max_speed() == 0.0 and s.max_accel() == 0.0 and s.duration == 0.0


def test_rejects_bad_knots():
    with pytest.raises(SolverError):
        CubicHermiteSpline(np.array([0.0, 0.0]), np.zeros((2, 1)), np.zeros((2, 1)))
    with pytest.raises(SolverError):
        CubicHermiteSpline(np.array([0.0, 1.0]), np.zeros((2, 1)), np.zeros((3, 1)))
    with pytest.raises(SolverError):
        CubicHermiteSpline(np.array([0.0, np.nan]), np.zeros((2, 1)), np.zeros((2, 1)))


def test_a_later_spline_is_the_same_curve_on_a_shifted_clock():
    times = np.array([0.0, 0.4, 1.0])
    pos = np.array([[0.0, 0.0], [0.2, 0.1], [0.3, -0.1]])
    vel = np.array([[0.0, 0.0], [0.4, 0.0], [0.0, 0.0]])
    s = CubicHermiteSpline(times, pos, vel)
    later = s.later(0.25)
    ts = np.linspace(-0.5, 1.5, 41)
    np.testing.assert_allclose(later.sample(ts), s.sample(ts + 0.25), atol=1e-12)
    np.testing.assert_allclose(later.sample_velocity(ts), s.sample_velocity(ts + 0.25),
                               atol=1e-12)
    assert later.end_time == pytest.approx(0.75) and s.end_time == 1.0  # the original is kept
