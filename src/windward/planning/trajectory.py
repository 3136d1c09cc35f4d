"""Smooth, time-parameterized trajectories (the global planner's output, Sect. 3.2).

A :class:`Trajectory` is a C2 cubic spline in time, ``p(t)``, with zero velocity
at both ends. Beyond its ends it holds the end point with zero velocity and
acceleration. :meth:`Trajectory.through_waypoints` builds one along a polyline:
a C2 spline in space through the waypoints rounds the corners, a speed profile
(nominal speed, ramps and a curvature limit, all within the acceleration
limit) gives the time of each sample, and a clamped cubic spline in time
through those samples is the result.

The splines are built and evaluated by compiled (numba) kernels that transcribe, operation
by operation, what ``scipy.interpolate.CubicSpline`` does (its tridiagonal system solved as
LAPACK's ``dgtsv`` solves it, its Hermite coefficients, ``PPoly`` evaluation), so the
numbers are SciPy's to the last bit (``tests/test_planning_trajectory.py`` checks this
against SciPy itself); a SciPy spline costs ~0.1 ms of Python per construction.
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np

from windward.jit import jit

__all__ = ["Trajectory", "cubic_spline_coefficients", "evaluate_piecewise"]

# float64 C-contiguous arrays, one signature each, cached on disk, fastmath off (the
# arithmetic is SciPy's); coefficients c (4, K - 1, 2), highest power first (``PPoly.c``)
_jit = jit()
_CLAMPED, _NATURAL = 1, 2
# rising factorials of PPoly.derivative(1) and (2) for a cubic: poch(k, nu), k = 3, 2, 1
_D1 = np.array([3.0, 2.0, 1.0])
_D2 = np.array([6.0, 2.0])


@_jit
def _gtsv(dl, d, du, b):
    """LAPACK ``dgtsv`` (reference, NRHS = 2, in place): solve the tridiagonal system,
    Gaussian elimination with partial pivoting; the solution overwrites ``b`` (n, 2).
    Returns ``info`` (0, or the 1-based index of a zero pivot)."""
    n = d.shape[0]
    for i in range(n - 1):
        if abs(d[i]) >= abs(dl[i]):
            if d[i] == 0.0:
                return i + 1
            fact = dl[i] / d[i]
            d[i + 1] = d[i + 1] - fact * du[i]
            for j in range(2):
                b[i + 1, j] = b[i + 1, j] - fact * b[i, j]
            if i < n - 2:
                dl[i] = 0.0
        else:
            fact = d[i] / dl[i]
            d[i] = dl[i]
            temp = d[i + 1]
            d[i + 1] = du[i] - fact * temp
            if i < n - 2:
                dl[i] = du[i + 1]
                du[i + 1] = -fact * dl[i]
            du[i] = temp
            for j in range(2):
                temp = b[i, j]
                b[i, j] = b[i + 1, j]
                b[i + 1, j] = temp - fact * b[i + 1, j]
    if d[n - 1] == 0.0:
        return n
    for j in range(2):
        b[n - 1, j] = b[n - 1, j] / d[n - 1]
        if n > 1:
            b[n - 2, j] = (b[n - 2, j] - du[n - 2] * b[n - 1, j]) / d[n - 2]
        for i in range(n - 3, -1, -1):
            b[i, j] = (b[i, j] - du[i] * b[i + 1, j] - dl[i] * b[i + 2, j]) / d[i]
    return 0


@_jit
def cubic_spline_coefficients(x, y, bc):
    """``CubicSpline(x, y, axis=0, bc_type=...).c`` for ``bc`` 1 (clamped) or 2 (natural).

    Parameters
    ----------
    x : (K,) float
        Strictly increasing breakpoints, K >= 2.
    y : (K, 2) float
        Values at the breakpoints.
    bc : int
        1: zero first derivative at both ends; 2: zero second derivative at both ends.

    Returns
    -------
    (4, K - 1, 2) float
        Polynomial coefficients per interval, highest power first (``PPoly.c``).
    """
    n = x.shape[0]
    dx = x[1:] - x[:-1]
    slope = np.empty((n - 1, 2))
    for i in range(n - 1):
        for j in range(2):
            slope[i, j] = (y[i + 1, j] - y[i, j]) / dx[i]
    # the banded matrix as CubicSpline fills it: du = A[0, 1:], d = A[1], dl = A[2, :-1]
    du = np.zeros(n - 1)
    d = np.zeros(n)
    dl = np.zeros(n - 1)
    b = np.empty((n, 2))
    for i in range(1, n - 1):
        d[i] = 2 * (dx[i - 1] + dx[i])
        du[i] = dx[i - 1]
        dl[i - 1] = dx[i]
        for j in range(2):
            b[i, j] = 3 * (dx[i] * slope[i - 1, j] + dx[i - 1] * slope[i, j])
    if bc == _CLAMPED:
        d[0] = 1.0
        du[0] = 0.0
        d[n - 1] = 1.0
        dl[n - 2] = 0.0
        for j in range(2):
            b[0, j] = 0.0
            b[n - 1, j] = 0.0
    else:  # natural: -0.5 * 0 * dx^2 + 3 (y1 - y0) at the start, +0.5 * 0 ... at the end
        d[0] = 2 * dx[0]
        du[0] = dx[0]
        d[n - 1] = 2 * dx[n - 2]
        dl[n - 2] = dx[n - 2]
        for j in range(2):
            b[0, j] = -0.0 + 3 * (y[1, j] - y[0, j])
            b[n - 1, j] = 0.0 + 3 * (y[n - 1, j] - y[n - 2, j])
    if _gtsv(dl, d, du, b) != 0:
        raise ValueError("singular spline system")
    # CubicHermiteSpline(x, y, s): slope recomputed as SciPy does
    c = np.empty((4, n - 1, 2))
    for i in range(n - 1):
        for j in range(2):
            sl = (y[i + 1, j] - y[i, j]) / dx[i]
            t = (b[i, j] + b[i + 1, j] - 2 * sl) / dx[i]
            c[0, i, j] = t / dx[i]
            c[1, i, j] = (sl - b[i, j]) / dx[i] - t
            c[2, i, j] = b[i, j]
            c[3, i, j] = y[i, j]
    return c


@_jit
def _interval(x, xval, prev):
    """SciPy's ``find_interval_ascending`` (extrapolating): i with x[i] <= xval < x[i + 1],
    the last interval at or above x[-1], 0 below x[0], -1 for NaN."""
    nx = x.shape[0]
    if not (x[0] <= xval <= x[nx - 1]):
        if xval < x[0]:
            return 0
        if xval > x[nx - 1]:
            return nx - 2
        return -1
    if xval == x[nx - 1]:
        return nx - 2
    interval = prev if 0 <= prev < nx else 0
    if xval >= x[interval]:
        low, high = interval, nx - 2
    else:
        low, high = 0, interval
    if xval < x[low + 1]:
        high = low
    while low < high:
        mid = (high + low) // 2
        if xval < x[mid]:
            high = mid
        elif xval >= x[mid + 1]:
            low = mid + 1
        else:
            low = mid
            break
    return low


@_jit
def evaluate_piecewise(c, x, xp, nu):
    """``PPoly(c, x)(xp, nu)``: SciPy's ``_ppoly.evaluate``, term by term.

    Parameters
    ----------
    c : (k, m, 2) float
        Coefficients, highest power first; x : (m + 1,) breakpoints.
    xp : (r,) float
        Evaluation points (extrapolated beyond the ends; NaN gives NaN).
    nu : int
        Derivative order, >= 0.

    Returns
    -------
    (r, 2) float
    """
    k = c.shape[0]
    out = np.empty((xp.shape[0], 2))
    interval = 0
    for ip in range(xp.shape[0]):
        xval = xp[ip]
        i = _interval(x, xval, interval)
        if i < 0:
            out[ip, 0] = np.nan
            out[ip, 1] = np.nan
            continue
        interval = i
        s = xval - x[i]
        for jp in range(2):
            res = 0.0
            z = 1.0
            for kp in range(k):
                if kp < nu:
                    continue
                prefactor = 1.0
                for q in range(kp, kp - nu, -1):
                    prefactor *= q
                res = res + c[k - kp - 1, i, jp] * z * prefactor
                if kp < k - 1:
                    z *= s
            out[ip, jp] = res
    return out


@_jit
def _clip(times, duration):
    """``np.clip(times, 0.0, duration)`` (r,): a value is replaced only when strictly
    beyond a bound (so -0.0 stays -0.0, as numpy's); a NaN stays NaN."""
    out = np.empty(times.shape[0])
    for r in range(times.shape[0]):
        v = times[r]
        if v < 0.0:
            v = 0.0
        if v > duration:
            v = duration
        out[r] = v
    return out


@_jit
def _evaluate_clipped(c, x, duration, times, nu):
    """``evaluate_piecewise(c, x, np.clip(times, 0, duration), nu)`` in one call."""
    return evaluate_piecewise(c, x, _clip(times, duration), nu)


@_jit
def _nearest_index(c, x, duration, times, p0, p1):
    """Index of the first of ``times`` (r,) >= 1 whose position (the spline ``c`` on the
    breakpoints ``x``, times clipped to ``[0, duration]``) is nearest ``(p0, p1)``: the
    numpy ``argmin(norm(position(times) - p, axis=-1))`` (the first NaN distance wins, as
    argmin's), with the same arithmetic (``sqrt(dy * dy + dz * dz)``)."""
    pos = _evaluate_clipped(c, x, duration, times, 0)
    best_r = 0
    best = np.inf
    for r in range(times.shape[0]):
        dy = pos[r, 0] - p0
        dz = pos[r, 1] - p1
        d = math.sqrt(dy * dy + dz * dz)
        if math.isnan(d):
            return r
        if r == 0 or d < best:
            best = d
            best_r = r
    return best_r


@_jit
def _arange(start, stop, step):
    """``np.arange(start, stop, step)`` of floats: ``ceil((stop - start) / step)`` values
    (none if that is <= 0), ``start``, ``start + step``, then ``start + i * delta`` with
    ``delta`` the difference of the first two (numpy's ``DOUBLE_fill``)."""
    n = max(int(math.ceil((stop - start) / step)), 0)
    out = np.empty(n)
    if n > 0:
        out[0] = start
    if n > 1:
        out[1] = start + step
    delta = (start + step) - start
    for i in range(2, n):
        out[i] = start + i * delta
    return out


@_jit
def _nearest_time(c, x, duration, start, stop, step, p0, p1):
    """``times[_nearest_index(c, x, duration, times, p0, p1)]`` of ``times = _arange(start,
    stop, step)``; NaN when that range is empty."""
    times = _arange(start, stop, step)
    if times.shape[0] == 0:
        return math.nan
    return times[_nearest_index(c, x, duration, times, p0, p1)]


@_jit
def _track(c, x, duration, start, stop, step, p0, p1, otherwise, offsets):
    """``_nearest_time(c, x, duration, start, stop, step, p0, p1)`` (``otherwise`` when that
    range is empty) and the positions (r, 2) at that time plus ``offsets`` (r,) s."""
    t = _nearest_time(c, x, duration, start, stop, step, p0, p1)
    if math.isnan(t):
        t = otherwise
    return t, _evaluate_clipped(c, x, duration, t + offsets, 0)


@_jit
def _space_samples(waypoints, spacing):
    """Step 1 of ``through_waypoints``: samples (n, 2) of the natural spline in space by
    chord length, its first and second derivatives there, and their norm ``|d1|``; the
    waypoints without consecutive duplicates first (if one is left, n = 0)."""
    w = np.empty_like(waypoints)
    w[0] = waypoints[0]
    m = 1
    chord = np.empty(waypoints.shape[0])
    chord[0] = 0.0
    acc = 0.0
    for i in range(1, waypoints.shape[0]):
        dy = waypoints[i, 0] - waypoints[i - 1, 0]
        dz = waypoints[i, 1] - waypoints[i - 1, 1]
        if math.sqrt(dy * dy + dz * dz) > 1e-9:  # a step from the previous waypoint
            w[m] = waypoints[i]
            m += 1
    for i in range(1, m):  # chord lengths between the kept ones
        dy = w[i, 0] - w[i - 1, 0]
        dz = w[i, 1] - w[i - 1, 1]
        acc += math.sqrt(dy * dy + dz * dz)
        chord[i] = acc
    if m == 1:
        return w[:1], w[:0], w[:0], chord[:0]
    w = w[:m]
    chord = chord[:m]
    c = cubic_spline_coefficients(chord, w, _NATURAL)
    n = max(int(math.ceil(chord[m - 1] / spacing)), 2) + 1
    u = _linspace(chord[m - 1], n)
    pts = evaluate_piecewise(c, chord, u, 0)
    d1 = evaluate_piecewise(c, chord, u, 1)
    d2 = evaluate_piecewise(c, chord, u, 2)
    speed = np.empty(n)
    for i in range(n):
        speed[i] = math.sqrt(d1[i, 0] * d1[i, 0] + d1[i, 1] * d1[i, 1])
    return pts, d1, d2, speed


@_jit
def _linspace(stop, num):
    """``np.linspace(0.0, stop, num)``: i * (stop / (num - 1)), the last exactly ``stop``."""
    step = stop / (num - 1)
    u = np.empty(num)
    for i in range(num):
        u[i] = i * step + 0.0
    u[num - 1] = stop
    return u


@_jit
def _peaks(dc, ddc, x, xp):
    """max over the ascending ``xp`` of |v| and of |a|, v and a the PPolys ``dc`` (3, m, 2)
    and ``ddc`` (2, m, 2) on ``x``: :func:`evaluate_piecewise` (nu = 0, prefactor 1) fused
    with the norms, the interval found by a moving pointer (the same unique interval)."""
    last = x.shape[0] - 2
    i = 0
    v_peak = -np.inf
    a_peak = -np.inf
    for ip in range(xp.shape[0]):
        xval = xp[ip]
        while i < last and xval >= x[i + 1]:
            i += 1
        s = xval - x[i]
        ss = s * s
        vy = ((0.0 + dc[2, i, 0]) + dc[1, i, 0] * s) + dc[0, i, 0] * ss
        vz = ((0.0 + dc[2, i, 1]) + dc[1, i, 1] * s) + dc[0, i, 1] * ss
        ay = (0.0 + ddc[1, i, 0]) + ddc[0, i, 0] * s
        az = (0.0 + ddc[1, i, 1]) + ddc[0, i, 1] * s
        v_peak = max(v_peak, math.sqrt(vy * vy + vz * vz))
        a_peak = max(a_peak, math.sqrt(ay * ay + az * az))
    return v_peak, a_peak


@_jit
def _timed(pts, d1, d2, speed_cubed, speed, max_accel, d1_factor, d2_factor):
    """Steps 2-4 of ``through_waypoints``: knot times (n,) and the clamped time spline's
    coefficients; ``times[0] = -1`` if the times are not strictly increasing."""
    n = pts.shape[0]
    ds = np.empty(n - 1)
    s = np.empty(n)
    s[0] = 0.0
    acc = 0.0
    for i in range(n - 1):
        dy = pts[i + 1, 0] - pts[i, 0]
        dz = pts[i + 1, 1] - pts[i, 1]
        ds[i] = math.sqrt(dy * dy + dz * dz)
        acc += ds[i]
        s[i + 1] = acc
    length = s[n - 1]
    a_half = 0.5 * max_accel
    two_a = 2 * a_half
    v = np.empty(n)
    for i in range(n):
        curv = abs(d1[i, 0] * d2[i, 1] - d1[i, 1] * d2[i, 0]) / max(speed_cubed[i], 1e-12)
        vi = min(speed, math.sqrt(a_half / max(curv, 1e-12)))
        vi = min(vi, math.sqrt(two_a * s[i]))
        v[i] = min(vi, math.sqrt(two_a * (length - s[i])))
    for i in range(1, n):
        v[i] = min(v[i], math.sqrt(v[i - 1] * v[i - 1] + two_a * ds[i - 1]))
    for i in range(n - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] * v[i + 1] + two_a * ds[i]))
    times = np.empty(n)
    times[0] = 0.0
    acc = 0.0
    for i in range(n - 1):
        acc += 2 * ds[i] / max(v[i] + v[i + 1], 1e-12)
        times[i + 1] = acc
    for i in range(n - 1):
        if not times[i + 1] > times[i]:
            times[0] = -1.0
            return times, np.empty((4, n - 1, 2))
    c = cubic_spline_coefficients(times, pts, _CLAMPED)
    check = _linspace(times[n - 1], 20 * n)
    v_peak, a_peak = _peaks(c[:3] * d1_factor.reshape(3, 1, 1),
                            c[:2] * d2_factor.reshape(2, 1, 1), times, check)
    stretch = max(1.0, math.sqrt(a_peak / max_accel), v_peak / (1.05 * speed))
    if stretch > 1.0:
        for i in range(n):
            times[i] = times[i] * stretch
        for i in range(n - 1):
            if not times[i + 1] > times[i]:
                times[0] = -1.0
                return times, c
        c = cubic_spline_coefficients(times, pts, _CLAMPED)
    return times, c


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
        t = np.ascontiguousarray(t)
        p = np.ascontiguousarray(p)
        c = cubic_spline_coefficients(t, p, _CLAMPED) if len(t) > 1 else None
        self._set(t, p, c)

    def _set(self, t: np.ndarray, p: np.ndarray, c: np.ndarray | None) -> None:
        self.knot_times = t
        self.knot_points = p
        self.duration = float(t[-1])
        self._end = p[-1].copy()
        self._c = c  # clamped spline coefficients (PPoly.c), None when standing still

    # PPoly.derivative(1) and (2): the rising factorials, made on first use (a mission reads
    # only the positions of its global trajectories)
    @cached_property
    def _dc(self) -> np.ndarray:
        return self._c[:3] * _D1[:, None, None]

    @cached_property
    def _ddc(self) -> np.ndarray:
        return self._c[:2] * _D2[:, None, None]

    @classmethod
    def _from_coefficients(cls, t: np.ndarray, p: np.ndarray, c: np.ndarray) -> Trajectory:
        """A trajectory whose (validated) knots already have their spline coefficients."""
        traj = cls.__new__(cls)
        traj._set(t, p, c)
        return traj

    # ------------------------------------------------------------------ evaluation

    def _eval(self, c, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        flat = np.ascontiguousarray(t.reshape(-1))
        return _evaluate_clipped(c, self.knot_times, self.duration, flat, 0).reshape(
            *t.shape, 2)

    def position(self, t) -> np.ndarray:
        """Position (..., 2) m at times ``t`` (...,) s."""
        if self._c is None:
            t = np.asarray(t, dtype=float)
            return np.broadcast_to(self._end, (*t.shape, 2)).copy()
        return self._eval(self._c, t)

    def nearest_index(self, times, point) -> int:
        """Index of the first of ``times`` (r,) s, r >= 1, whose :meth:`position` is nearest
        ``point`` (2,) m: ``argmin(norm(position(times) - point, axis=-1))`` bit for bit, in
        one compiled call (a NaN distance, as argmin's, is the minimum)."""
        t = np.ascontiguousarray(times, dtype=float).reshape(-1)
        p = np.asarray(point, dtype=float).reshape(2)
        if len(t) == 0:
            raise ValueError("times must not be empty")
        if self._c is None:  # standing still: every time is as near as the first
            return 0
        return int(_nearest_index(self._c, self.knot_times, self.duration, t, float(p[0]),
                                  float(p[1])))

    def nearest_time(self, start: float, stop: float, step: float, point) -> float | None:
        """The time of ``times = np.arange(start, stop, step)`` s whose :meth:`position` is
        nearest ``point`` (2,) m, ``times[nearest_index(times, point)]`` bit for bit, in one
        compiled call (the range built there); None when the range is empty."""
        p = np.asarray(point, dtype=float).reshape(2)
        # as np.arange, a length that is not a finite int64 raises (the kernel would read
        # an undefined int of it)
        if not (math.isfinite(start) and math.isfinite(stop) and math.isfinite(step)
                and step != 0 and abs((stop - start) / step) < 2.0**63):
            raise ValueError(f"arange: cannot compute the length of ({start}, {stop}, {step})")
        if self._c is None:  # standing still: the first time, if any
            n = math.ceil((stop - start) / step)
            return float(start) if n > 0 else None
        t = _nearest_time(self._c, self.knot_times, self.duration, float(start), float(stop),
                          float(step), float(p[0]), float(p[1]))
        return None if math.isnan(t) else float(t)

    def track(self, start: float, stop: float, step: float, point, offsets
              ) -> tuple[float, np.ndarray]:
        """:meth:`nearest_time` (``min(start, duration)`` when its range is empty) and the
        :meth:`position` (r, 2) m at that time plus ``offsets`` (r,) s, bit for bit, in
        one compiled call: where a vehicle is along the trajectory and the points ahead."""
        if self._c is None or not (math.isfinite(start) and math.isfinite(stop)
                                   and math.isfinite(step) and step != 0
                                   and abs((stop - start) / step) < 2.0**63):
            t = self.nearest_time(start, stop, step, point)  # raises as it does
            t = float(min(start, self.duration)) if t is None else t
            return t, self.position(t + np.asarray(offsets, dtype=float))
        p = np.asarray(point, dtype=float).reshape(2)
        t, at = _track(self._c, self.knot_times, self.duration, float(start), float(stop),
                       float(step), float(p[0]), float(p[1]), float(min(start, self.duration)),
                       np.ascontiguousarray(offsets, dtype=float).reshape(-1))
        return float(t), at

    def velocity(self, t) -> np.ndarray:
        """Velocity (..., 2) m/s at times ``t`` (...,) s; zero outside ``[0, duration]``."""
        return self._derivative(self._dc if self._c is not None else None, t)

    def acceleration(self, t) -> np.ndarray:
        """Acceleration (..., 2) m/s^2 at times ``t`` (...,) s; zero outside ``[0, duration]``."""
        return self._derivative(self._ddc if self._c is not None else None, t)

    def _derivative(self, c, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if c is None:
            return np.zeros((*t.shape, 2))
        out = self._eval(c, t)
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

        Notes
        -----
        1. A natural C2 spline in space through the waypoints, by chord length, sampled
           every ``sample_spacing_m`` with its first two derivatives.
        2. The speed profile: cruise, the curvature limit ``sqrt(a_max / 2 / kappa)``, ramps
           at ``a_max / 2``, then forward / backward passes keep the ramps feasible.
        3. Times by the trapezoidal rule on ``dt = ds / v``; a clamped spline in time
           through the samples.
        4. Its speed and acceleration are checked on 20 points per sample and time is
           stretched if they overshoot (``|v| <= 1.05 speed``, ``|a| <= max_accel``).
        """
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] != 2 or len(w) == 0 or not np.isfinite(w).all():
            raise ValueError(f"waypoints must be a finite (W, 2) array, got shape {w.shape}")
        if not (speed > 0 and max_accel > 0):
            raise ValueError(f"speed and max_accel must be > 0, got {speed}, {max_accel}")
        pts, d1, d2, speed_d1 = _space_samples(np.ascontiguousarray(w), float(sample_spacing_m))
        if len(d1) == 0:
            return cls.stationary(pts[0])
        # the cube stays in numpy: its power ufunc (SIMD) is not libm's pow to the last bit
        times, c = _timed(pts, d1, d2, speed_d1**3, float(speed), float(max_accel), _D1, _D2)
        if times[0] != 0.0:
            raise ValueError("times must be strictly increasing")
        return cls._from_coefficients(times, pts, c)
