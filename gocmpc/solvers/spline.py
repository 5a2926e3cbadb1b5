"""Piecewise cubic Hermite splines: the reference trajectory of one agent.

Segment k runs over ``[t_k, t_{k+1}]`` with duration ``h = t_{k+1} - t_k`` and, with
``tau = t - t_k``, is ``p(tau) = a + b tau + c tau^2 + e tau^3`` where ``a = p_k``, ``b = v_k``,
``c = (3 dp / h - 2 v_k - v_{k+1}) / h`` and ``e = (-2 dp / h + v_k + v_{k+1}) / h^2``
(``dp = p_{k+1} - p_k``). Position and velocity are continuous at the knots; acceleration is
linear within a segment and may jump at knots. Units: s, m (or rad), m/s, m/s^2.
"""

from __future__ import annotations

import numpy as np

from gocmpc.errors import SolverError


class CubicHermiteSpline:
    """A C1 piecewise cubic through ``positions`` with ``velocities`` at ``times``.

    Args:
        times: (n+1,) strictly increasing knot times, s.
        positions: (n+1, d) knot positions.
        velocities: (n+1, d) knot velocities.

    A single knot (n = 0) is a constant spline that holds its position.
    """

    def __init__(self, times: np.ndarray, positions: np.ndarray, velocities: np.ndarray):
        t = np.asarray(times, dtype=float).reshape(-1)
        p = np.atleast_2d(np.asarray(positions, dtype=float))
        v = np.atleast_2d(np.asarray(velocities, dtype=float))
        if t.size == 0 or p.shape[0] != t.size or v.shape != p.shape:
            raise SolverError(
                f"spline needs matching knots: times {t.shape}, positions {p.shape}, "
                f"velocities {v.shape}"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            raise SolverError("spline knots must be finite")
        if np.any(np.diff(t) <= 0.0):
            raise SolverError("spline knot times must be strictly increasing")
        self.times = t
        self.positions = p
        self.velocities = v
        self._h = np.diff(t)  # (n,)
        self._c, self._e = hermite_coefficients(p[1:] - p[:-1], v[:-1], v[1:], self._h)

    def later(self, offset: float) -> CubicHermiteSpline:
        """The same curve on a clock started ``offset`` s later (its t = 0 is this one's
        t = offset). Shares the knots' arrays and coefficients: the tracker shifts the
        followed plan every cycle, and rebuilding the spline each time was a tenth of its
        Python work."""
        out = object.__new__(CubicHermiteSpline)
        out.__dict__.update(self.__dict__)
        out.times = self.times - float(offset)
        return out

    @property
    def dim(self) -> int:
        return self.positions.shape[1]

    @property
    def start_time(self) -> float:
        return float(self.times[0])

    @property
    def end_time(self) -> float:
        return float(self.times[-1])

    @property
    def duration(self) -> float:
        """Total time from the first to the last knot, s."""
        return float(self.times[-1] - self.times[0])

    def _locate(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Segment index (k,) and local time (k,) for times already inside the knot range."""
        k = np.searchsorted(self.times, ts, side="right") - 1
        k = np.clip(k, 0, self.times.size - 2)
        return k, ts - self.times[k]

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (d,), velocity (d,) and acceleration (d,) at time ``t``.

        Before the first knot the spline reports its start (position, velocity and the
        acceleration at the start); after the last knot it reports the end position with
        zero velocity and acceleration (the agent has stopped there).
        """
        t = float(t)
        if self.times.size == 1 or t > self.times[-1]:
            return self.positions[-1].copy(), np.zeros(self.dim), np.zeros(self.dim)
        t = max(t, float(self.times[0]))
        k, tau = self._locate(np.array([t]))
        k, tau = int(k[0]), float(tau[0])
        b, c, e = self.velocities[k], self._c[k], self._e[k]
        pos = self.positions[k] + tau * (b + tau * (c + tau * e))
        vel = b + tau * (2.0 * c + 3.0 * tau * e)
        acc = 2.0 * c + 6.0 * tau * e
        return pos, vel, acc

    def sample(self, ts: np.ndarray) -> np.ndarray:
        """Positions (k, d) at times ``ts`` (k,), clamped to the knot range like ``evaluate``."""
        ts = np.asarray(ts, dtype=float).reshape(-1)
        if self.times.size == 1:
            return np.repeat(self.positions[:1], ts.size, axis=0)
        tc = np.clip(ts, self.times[0], self.times[-1])
        k, tau = self._locate(tc)
        tau = tau[:, None]
        b, c, e = self.velocities[k], self._c[k], self._e[k]
        return self.positions[k] + tau * (b + tau * (c + tau * e))

    def sample_velocity(self, ts: np.ndarray) -> np.ndarray:
        """Velocities (k, d) at times ``ts`` (k,); zero after the end."""
        ts = np.asarray(ts, dtype=float).reshape(-1)
        out = np.zeros((ts.size, self.dim))
        if self.times.size == 1:
            return out
        tc = np.clip(ts, self.times[0], self.times[-1])
        k, tau = self._locate(tc)
        tau = tau[:, None]
        b, c, e = self.velocities[k], self._c[k], self._e[k]
        out[:] = b + tau * (2.0 * c + 3.0 * tau * e)
        out[ts > self.times[-1]] = 0.0
        return out

    def segment_max_speed(self) -> np.ndarray:
        """Exact maximum speed (Euclidean norm over all d axes) of each segment, (n,)."""
        return segment_max_speed(self.velocities[:-1], self._c, self._e, self._h)

    def segment_max_accel(self) -> np.ndarray:
        """Exact maximum acceleration norm of each segment, (n,): it is linear, so at an end."""
        return segment_max_accel(self._c, self._e, self._h)

    def max_speed(self) -> float:
        """Maximum speed over the whole spline (0 for a constant spline)."""
        s = self.segment_max_speed()
        return float(s.max()) if s.size else 0.0

    def max_accel(self) -> float:
        """Maximum acceleration norm over the whole spline (0 for a constant spline)."""
        a = self.segment_max_accel()
        return float(a.max()) if a.size else 0.0


def hermite_coefficients(
    dp: np.ndarray, v0: np.ndarray, v1: np.ndarray, h: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Quadratic and cubic coefficients ``c, e`` (n, d) of segments with position change dp
    (n, d), end velocities v0, v1 (n, d) and durations h (n,) (module docstring)."""
    hh = h[:, None]
    return (3.0 * dp / hh - 2.0 * v0 - v1) / hh, (-2.0 * dp / hh + v0 + v1) / hh**2


def segment_max_speed(b: np.ndarray, c: np.ndarray, e: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Exact maximum of ``|b + 2 c tau + 3 e tau^2|`` over ``tau in [0, h]`` per segment.

    b, c, e: (n, d) start velocity and the coefficients above; h: (n,) durations. Works on
    any set of segments (several splines at once); returns (n,).
    """
    n = h.size
    if n == 0:
        return np.zeros(0)
    bb = 2.0 * c
    cc = 3.0 * e
    # d/dtau |v|^2 / 2 = v . v' is a cubic in tau; its real roots in (0, h) and the
    # segment ends are the only candidates for the maximum of |v|.
    c3 = 2.0 * np.sum(cc * cc, axis=1)
    c2 = 3.0 * np.sum(bb * cc, axis=1)
    c1 = np.sum(bb * bb, axis=1) + 2.0 * np.sum(b * cc, axis=1)
    c0 = np.sum(b * bb, axis=1)
    cand = np.full((n, 5), np.nan)
    cand[:, 0] = 0.0
    cand[:, 1] = h
    scale = np.abs(c0) + np.abs(c1) * h + np.abs(c2) * h**2 + np.abs(c3) * h**3
    cubic = np.abs(c3) * h**3 > 1e-12 * scale
    if np.any(cubic):
        # Batched companion matrices of the monic cubics.
        comp = np.zeros((int(np.sum(cubic)), 3, 3))
        comp[:, 0, 0] = -c2[cubic] / c3[cubic]
        comp[:, 0, 1] = -c1[cubic] / c3[cubic]
        comp[:, 0, 2] = -c0[cubic] / c3[cubic]
        comp[:, 1, 0] = 1.0
        comp[:, 2, 1] = 1.0
        roots = np.linalg.eigvals(comp)
        real = np.where(
            np.abs(roots.imag) <= 1e-9 * np.maximum(1.0, h[cubic, None]), roots.real, np.nan
        )
        cand[cubic, 2:5] = real
    for k in np.flatnonzero(~cubic):
        # Lower degree (for instance a constant-acceleration segment): few and rare.
        coeffs = np.trim_zeros(np.array([c2[k], c1[k], c0[k]]), "f")
        if coeffs.size > 1:
            roots = np.roots(coeffs)
            real = roots[np.abs(roots.imag) <= 1e-12].real
            cand[k, 2 : 2 + real.size] = real
    inside = (cand >= 0.0) & (cand <= h[:, None])
    taus = np.where(inside, cand, 0.0)[:, :, None]  # (n, 5, 1)
    vel = b[:, None] + taus * (bb[:, None] + taus * cc[:, None])
    return np.max(np.linalg.norm(vel, axis=2), axis=1)


def segment_max_accel(c: np.ndarray, e: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Exact maximum of ``|2 c + 6 e tau|`` over ``tau in [0, h]`` per segment, (n,)."""
    if h.size == 0:
        return np.zeros(0)
    a_start = np.linalg.norm(2.0 * c, axis=1)
    a_end = np.linalg.norm(2.0 * c + 6.0 * e * h[:, None], axis=1)
    return np.maximum(a_start, a_end)
