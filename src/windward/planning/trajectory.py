"""Smooth, time-parameterized trajectories (the global planner's output, Sect. 3.2).

A :class:`Trajectory` is a C2 cubic spline in time, ``p(t)``, with zero velocity
at both ends. Beyond its ends it holds the end point with zero velocity and
acceleration. :meth:`Trajectory.through_waypoints` builds one along a polyline:
a C2 spline in space through the waypoints rounds the corners, a speed profile
(nominal speed, ramps and a curvature limit, all within the acceleration
limit) gives the time of each sample, and a clamped cubic spline in time
through those samples is the result.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

__all__ = ["Trajectory"]


class Trajectory:
    """A C2 trajectory ``p(t)`` in the y-z plane, t in seconds from its start.

    Parameters
    ----------
    times : (K,) array_like
        Strictly increasing knot times (s), ``times[0] = 0``; K >= 2, or K = 1 for a
        trajectory that stands still.
    points : (K, 2) array_like
        Positions (m) at the knots.

    Notes
    -----
    The spline is clamped: velocity is zero at both ends. ``position``,
    ``velocity`` and ``acceleration`` accept any array of times and clamp them to
    ``[0, duration]``; outside it velocity and acceleration are zero.

    Examples
    --------
    >>> tr = Trajectory([0.0, 1.0, 2.0], [[0, 0], [1, 0], [2, 0]])
    >>> tr.duration, tr.position([0.0, 5.0]).tolist()
    (2.0, [[0.0, 0.0], [2.0, 0.0]])
    """

    def __init__(self, times, points):
        t = np.asarray(times, dtype=float)
        p = np.asarray(points, dtype=float)
        if t.ndim != 1 or p.shape != (len(t), 2):
            raise ValueError(f"times (K,) and points (K, 2) disagree: {t.shape} vs {p.shape}")
        if len(t) == 0 or not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
            raise ValueError("times and points must be non-empty and finite")
        if t[0] != 0.0:
            raise ValueError(f"times must start at 0, got {t[0]}")
        if np.any(np.diff(t) <= 0):
            raise ValueError("times must be strictly increasing")
        self.knot_times = t
        self.knot_points = p
        self.duration = float(t[-1])
        self._end = p[-1].copy()
        if len(t) == 1:
            self._spline = None
        else:
            self._spline = CubicSpline(t, p, axis=0, bc_type="clamped")
            self._dspline = self._spline.derivative(1)
            self._ddspline = self._spline.derivative(2)

    # ------------------------------------------------------------------ evaluation

    def position(self, t) -> np.ndarray:
        """Position (..., 2) m at times ``t`` (...,) s."""
        t = np.asarray(t, dtype=float)
        if self._spline is None:
            return np.broadcast_to(self._end, (*t.shape, 2)).copy()
        return self._spline(np.clip(t, 0.0, self.duration))

    def velocity(self, t) -> np.ndarray:
        """Velocity (..., 2) m/s at times ``t`` (...,) s; zero outside ``[0, duration]``."""
        return self._derivative(self._dspline if self._spline is not None else None, t)

    def acceleration(self, t) -> np.ndarray:
        """Acceleration (..., 2) m/s^2 at times ``t`` (...,) s; zero outside ``[0, duration]``."""
        return self._derivative(self._ddspline if self._spline is not None else None, t)

    def _derivative(self, spline, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if spline is None:
            return np.zeros((*t.shape, 2))
        out = spline(np.clip(t, 0.0, self.duration))
        outside = (t < 0.0) | (t > self.duration)
        if np.any(outside):
            out[outside] = 0.0
        return out

    def reference(self, t) -> np.ndarray:
        """Reference rows (p_d, v_d, a_d) for the controller, shape (..., 3, 2)."""
        return np.stack([self.position(t), self.velocity(t), self.acceleration(t)], axis=-2)

    # ------------------------------------------------------------------ construction

    @classmethod
    def stationary(cls, point) -> Trajectory:
        """A zero-duration trajectory that holds ``point`` (2,)."""
        return cls([0.0], np.asarray(point, dtype=float).reshape(1, 2))

    @classmethod
    def through_waypoints(
        cls, waypoints, speed: float, max_accel: float, sample_spacing_m: float = 0.1
    ) -> Trajectory:
        """A rest-to-rest trajectory along a polyline at ``speed`` within ``max_accel``.

        Parameters
        ----------
        waypoints : (W, 2) array_like
            Polyline vertices (m); consecutive duplicates are dropped.
        speed : float
            Nominal (cruise) speed, m/s.
        max_accel : float
            Acceleration limit, m/s^2. Half of it is given to the speed ramps and
            half to the curvature, so ``|a|`` stays near or below the limit; the
            spline fit is checked on a fine grid and time is stretched if needed.
        sample_spacing_m : float
            Spacing of the samples of the space curve that the time spline passes through.

        Returns
        -------
        Trajectory

        Raises
        ------
        ValueError
            If the waypoints are not finite (W, 2) or ``speed`` / ``max_accel`` not > 0.
        """
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] != 2 or len(w) == 0 or not np.all(np.isfinite(w)):
            raise ValueError(f"waypoints must be a finite (W, 2) array, got shape {w.shape}")
        if not (speed > 0 and max_accel > 0):
            raise ValueError(f"speed and max_accel must be > 0, got {speed}, {max_accel}")
        keep = np.r_[True, np.linalg.norm(np.diff(w, axis=0), axis=1) > 1e-9]
        w = w[keep]
        if len(w) == 1:
            return cls.stationary(w[0])
        # 1. C2 space curve through the waypoints, parameterized by chord length
        chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(w, axis=0), axis=1))]
        space = CubicSpline(chord, w, axis=0, bc_type="natural")
        n = max(int(np.ceil(chord[-1] / sample_spacing_m)), 2) + 1
        u = np.linspace(0.0, chord[-1], n)
        pts = space(u)
        d1 = space(u, 1)
        d2 = space(u, 2)
        ds = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = np.r_[0.0, np.cumsum(ds)]
        length = s[-1]
        # 2. speed profile: cruise, curvature limit, ramps at half the acceleration limit
        speed_d1 = np.linalg.norm(d1, axis=1)
        curvature = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.maximum(
            speed_d1**3, 1e-12
        )
        a_half = 0.5 * max_accel
        v = np.minimum(speed, np.sqrt(a_half / np.maximum(curvature, 1e-12)))
        v = np.minimum(v, np.sqrt(2 * a_half * s))
        v = np.minimum(v, np.sqrt(2 * a_half * (length - s)))
        # forward / backward passes keep the ramps feasible after the curvature limit
        for i in range(1, n):
            v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2 * a_half * ds[i - 1]))
        for i in range(n - 2, -1, -1):
            v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * a_half * ds[i]))
        # 3. times: trapezoidal rule on dt = ds / v (v = 0 only at the two ends)
        dt = 2 * ds / np.maximum(v[:-1] + v[1:], 1e-12)
        times = np.r_[0.0, np.cumsum(dt)]
        traj = cls(times, pts)
        # 4. the time spline follows the samples closely; stretch time if it overshoots
        check = np.linspace(0.0, traj.duration, 20 * n)
        a_peak = float(np.max(np.linalg.norm(traj.acceleration(check), axis=-1)))
        v_peak = float(np.max(np.linalg.norm(traj.velocity(check), axis=-1)))
        stretch = max(1.0, np.sqrt(a_peak / max_accel), v_peak / (1.05 * speed))
        if stretch > 1.0:
            traj = cls(times * stretch, pts)
        return traj
