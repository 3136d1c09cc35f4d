"""Compiled (numba) kernels of the closed loop (eq. (1)) and of CL-RRT (Sect. 3.2).

Each kernel is an exact transcription, scalar by scalar and in the same order of
operations, of a numpy reference its docstring names (:func:`windward.quadrotor.rk4_step`,
the methods of :class:`windward.planning.backend.NumpyBackend` and of
:class:`windward.planning.validity.ValidityChecker`); ``tests/test_kernels.py`` checks
every one against its reference to ~1e-12 on random batches. :func:`rk4_inplace` and
:func:`collides_point` are the one-state forms the simulator's flying kernel
(:mod:`windward.sim.kernels`) reuses. The rollout of CL-RRT's branches is
:mod:`windward.planning.rollout_kernel` (vectorised, drawing its normals from the caller's
``numpy.random.Generator``); the kernels here draw nothing. The array conventions
shared by all kernels are stated beside ``_jit`` below.
"""

from __future__ import annotations

import math

import numpy as np

from windward.jit import jit

__all__ = [
    "rk4_batch",
    "rk4_inplace",
    "nearest_nodes",
    "steer_branches",
    "append_branches",
    "branch_feasibility",
    "clearance",
    "tail_shortfall",
    "others_boxes",
    "obstacle_cells",
    "BOX_STEPS",
    "window_gap",
    "held_shortfall",
    "near_obstacles",
    "collides",
    "collides_point",
    "pack_rects",
    "check_knots",
    "knot_below",
    "interp_at",
    "interp",
    "reference_point",
]

# Every kernel takes float64 C-contiguous arrays (int64 counts, bool flags), has one
# signature, is cached on disk, and runs with fastmath off so the arithmetic is the
# reference's. ``params`` (9,): mass, inertia, kp, kv, kR, kOmega, max_thrust, max_moment,
# gravity (:meth:`windward.quadrotor.QuadrotorParams.as_array`); obstacles (K, 4) and
# bounds (4,) rows ``(y_min, y_max, z_min, z_max)``.
_jit = jit()

# --------------------------------------------------------------------------- eq. (1)


@_jit
def _derivative(pr, x0, x1, x2, x3, x4, x5, py, pz, vy, vz, ay, az, dy, dz):
    """Closed-loop derivative of one state (quadrotor._control + closed_loop_derivative)."""
    m = pr[0]
    kp = pr[2]
    kv = pr[3]
    g = pr[8]
    fy = m * ay - kp * (x0 - py) - kv * (x3 - vy)
    fz = m * (az + g) - kp * (x1 - pz) - kv * (x4 - vz)
    s = math.sin(x2)
    c = math.cos(x2)
    raw = c * fz - s * fy
    # np.clip(raw, 0, F_max), NaN passes through
    thrust = raw
    if raw < 0.0:
        thrust = 0.0
    elif raw > pr[6]:
        thrust = pr[6]
    saturated = raw != thrust
    theta_d = math.atan2(-fy, fz)
    moment = pr[4] * (theta_d - x2) - pr[5] * x5
    if moment < -pr[7]:
        moment = -pr[7]
    elif moment > pr[7]:
        moment = pr[7]
    inv_m = 1.0 / m
    return (
        x3,
        x4,
        x5,
        (dy - thrust * s) * inv_m,
        (dz + thrust * c) * inv_m - g,
        moment * (1.0 / pr[1]),
        saturated,
    )


@_jit
def _rk4_scalar(pr, x0, x1, x2, x3, x4, x5, p0y, p0z, v0y, v0z, a0y, a0z, pmy, pmz, vmy, vmz,
                amy, amz, p1y, p1z, v1y, v1z, a1y, a1z, dy, dz, dt):
    """One RK4 step of one state (quadrotor.rk4_step): the reference (p, v, a) at t,
    t + dt/2 and t + dt; returns the next state's six values and the saturation flag
    at the start of the step."""
    a0, a1, a2, a3, a4, a5, sat = _derivative(
        pr, x0, x1, x2, x3, x4, x5, p0y, p0z, v0y, v0z, a0y, a0z, dy, dz
    )
    h = 0.5 * dt
    b0, b1, b2, b3, b4, b5, _ = _derivative(
        pr, x0 + h * a0, x1 + h * a1, x2 + h * a2, x3 + h * a3, x4 + h * a4, x5 + h * a5,
        pmy, pmz, vmy, vmz, amy, amz, dy, dz,
    )
    c0, c1, c2, c3, c4, c5, _ = _derivative(
        pr, x0 + h * b0, x1 + h * b1, x2 + h * b2, x3 + h * b3, x4 + h * b4, x5 + h * b5,
        pmy, pmz, vmy, vmz, amy, amz, dy, dz,
    )
    d0, d1, d2, d3, d4, d5, _ = _derivative(
        pr, x0 + dt * c0, x1 + dt * c1, x2 + dt * c2, x3 + dt * c3, x4 + dt * c4, x5 + dt * c5,
        p1y, p1z, v1y, v1z, a1y, a1z, dy, dz,
    )
    w = dt / 6.0
    return (
        x0 + w * (a0 + 2.0 * (b0 + c0) + d0),
        x1 + w * (a1 + 2.0 * (b1 + c1) + d1),
        x2 + w * (a2 + 2.0 * (b2 + c2) + d2),
        x3 + w * (a3 + 2.0 * (b3 + c3) + d3),
        x4 + w * (a4 + 2.0 * (b4 + c4) + d4),
        x5 + w * (a5 + 2.0 * (b5 + c5) + d5),
        sat,
    )


@_jit
def rk4_inplace(pr, x, r0, rm, r1, dy, dz, dt):
    """One RK4 step (:func:`_rk4_scalar`) on a (6,) state updated in place; r0, rm, r1
    are (3, 2) reference rows (the one-state form of :func:`rk4_batch`)."""
    x[0], x[1], x[2], x[3], x[4], x[5], sat = _rk4_scalar(
        pr, x[0], x[1], x[2], x[3], x[4], x[5],
        r0[0, 0], r0[0, 1], r0[1, 0], r0[1, 1], r0[2, 0], r0[2, 1],
        rm[0, 0], rm[0, 1], rm[1, 0], rm[1, 1], rm[2, 0], rm[2, 1],
        r1[0, 0], r1[0, 1], r1[1, 0], r1[1, 1], r1[2, 0], r1[2, 1], dy, dz, dt,
    )
    return sat


@_jit
def rk4_batch(params, x, ref_t0, ref_mid, ref_t1, disturbance, dt):
    """RK4 step of B states at once: (B, 6), refs (B, 3, 2), D (B, 2) -> x_next, saturated.

    Mirrors :func:`windward.quadrotor.rk4_step` (no broadcasting: all arrays have B rows).
    """
    n = x.shape[0]
    out = x.copy()
    sat = np.empty(n, dtype=np.bool_)
    for b in range(n):
        sat[b] = rk4_inplace(params, out[b], ref_t0[b], ref_mid[b], ref_t1[b],
                      disturbance[b, 0], disturbance[b, 1], dt)
    return out, sat


# --------------------------------------------------------------------------- references


@_jit
def check_knots(xp, fp, columns):
    """Raise ValueError unless ``xp`` (K >= 1,) and ``fp`` (K, ``columns``+) are knots and
    their values (what :func:`interp_at` reads unchecked; numpy's ``interp`` raises too)."""
    if xp.shape[0] == 0:
        raise ValueError("interp: the knots are empty")
    if fp.shape[0] != xp.shape[0] or fp.shape[1] < columns:
        raise ValueError("interp: the values do not match the knots")


@_jit
def knot_below(x, xp):
    """The last index j with ``xp[j] <= x`` of the sorted ``xp`` (``searchsorted(xp, x,
    'right') - 1``; -1 below the first or for NaN): the interval :func:`interp` reads."""
    lo = 0
    hi = xp.shape[0]
    while lo < hi:
        mid = lo + ((hi - lo) >> 1)
        if x >= xp[mid]:
            lo = mid + 1
        else:
            hi = mid
    return lo - 1


@_jit
def interp_at(x, xp, fp, col, j):
    """:func:`interp` with the knot ``j = knot_below(x, xp)`` already found (one search for
    both coordinates of a point). Unchecked (its callers check once per call, by
    :func:`check_knots`): ``xp`` must not be empty, nor ``fp`` shorter."""
    n = xp.shape[0]
    if n == 1:
        return fp[0, col]
    if math.isnan(x):
        return x
    if x < xp[0]:
        return fp[0, col]
    if x > xp[n - 1]:
        return fp[n - 1, col]
    if j == n - 1 or xp[j] == x:
        return fp[j, col]
    slope = (fp[j + 1, col] - fp[j, col]) / (xp[j + 1] - xp[j])
    out = slope * (x - xp[j]) + fp[j, col]
    if math.isnan(out):
        out = slope * (x - xp[j + 1]) + fp[j + 1, col]
        if math.isnan(out) and fp[j, col] == fp[j + 1, col]:
            out = fp[j, col]
    return out


@_jit
def interp(x, xp, fp, col):
    """``np.interp(x, xp, fp[:, col])`` at one point, as numpy's C loop computes it (sorted
    ``xp``; the ends held; an interior knot returns its value; the slope times the offset
    from the knot below, retried from the knot above on a NaN); empty or mismatched knots,
    or a column ``fp`` lacks, raise ValueError as numpy's does."""
    check_knots(xp, fp, 0)
    if not -fp.shape[1] <= col < fp.shape[1]:
        raise ValueError("interp: no such column of fp")
    return interp_at(x, xp, fp, col, knot_below(x, xp))


@_jit
def reference_point(t, knot_t, knot_p):
    """(2,) position at ``t`` s of a piecewise-linear reference with knots ``knot_t`` (K,)
    and ``knot_p`` (K, 2): ``PiecewiseLinearReference.position(t)`` of
    :mod:`windward.planning.clrrt`, ``np.interp`` per coordinate (:func:`interp`); empty
    or mismatched knots raise ValueError (:func:`check_knots`)."""
    check_knots(knot_t, knot_p, 2)
    j = knot_below(t, knot_t)
    out = np.empty(2)
    out[0] = interp_at(t, knot_t, knot_p, 0, j)
    out[1] = interp_at(t, knot_t, knot_p, 1, j)
    return out


# --------------------------------------------------------------------------- CL-RRT tree steps


@_jit
def nearest_nodes(ref, count, samples):
    """Index (P, B) of the node nearest each sample among the first ``count[p]`` nodes of
    tree p (``ref`` (P, N, 2) node reference points, ``samples`` (P, B, 2)); ties go to the
    lower index, as ``np.argmin`` over squared distances (the nearest-node search of
    ``NumpyBackend.steer``)."""
    n_req = samples.shape[0]
    n_b = samples.shape[1]
    out = np.zeros((n_req, n_b), dtype=np.int64)
    d2 = np.empty(ref.shape[1])
    for p in range(n_req):
        n = count[p]
        # the nodes' coordinates contiguous: the distances in one loop LLVM vectorises,
        # then the first least of them in a second (the same numbers, the same index)
        ry = np.ascontiguousarray(ref[p, :n, 0])
        rz = np.ascontiguousarray(ref[p, :n, 1])
        for b in range(n_b):
            s0 = samples[p, b, 0]
            s1 = samples[p, b, 1]
            for node in range(n):
                d2[node] = (ry[node] - s0) ** 2 + (rz[node] - s1) ** 2
            best = np.inf
            arg = 0
            for node in range(n):
                if d2[node] < best:
                    best = d2[node]
                    arg = node
            out[p, b] = arg
    return out


@_jit
def steer_branches(ref, count, samples, max_len, step_len, dt, max_steps):
    """CL-RRT steering (``NumpyBackend.steer``): for each sample (P, B, 2) its nearest
    node among the first ``count[p]`` of ``ref`` (P, N, 2), and a straight segment from
    that node's point toward the sample of length min(|delta|, ``max_len``) in
    ceil(length / ``step_len``) steps (clipped to [1, ``max_steps``]) of ``dt``.

    Returns par (P, B) int64, start (P, B, 2), vel (P, B, 2), n_steps (P, B) int64.
    """
    par = nearest_nodes(ref, count, samples)
    n_req = samples.shape[0]
    n_b = samples.shape[1]
    start = np.empty((n_req, n_b, 2))
    vel = np.empty((n_req, n_b, 2))
    n_steps = np.empty((n_req, n_b), dtype=np.int64)
    for p in range(n_req):
        for b in range(n_b):
            s0 = ref[p, par[p, b], 0]
            s1 = ref[p, par[p, b], 1]
            d0 = samples[p, b, 0] - s0
            d1 = samples[p, b, 1] - s1
            length = math.sqrt(d0 * d0 + d1 * d1)
            seg = min(length, max_len)
            k = int(math.ceil(seg / step_len - 1e-9))
            k = min(max(k, 1), max_steps)
            scale = seg / (k * dt)
            if length > 1e-12:
                inv = max(length, 1e-12)
                vel[p, b, 0] = d0 / inv * scale
                vel[p, b, 1] = d1 / inv * scale
            else:
                vel[p, b, 0] = 0.0
                vel[p, b, 1] = 0.0
            start[p, b, 0] = s0
            start[p, b, 1] = s1
            n_steps[p, b] = k
    return par, start, vel, n_steps


@_jit
def append_branches(valid, run, par, start, vel, n_steps, xs, dt, ref, state, node_t, parent,
                    sat_run, paths, steps, count):
    """Append the feasible branches of a round to the padded trees, in sample order
    (``NumpyBackend.append``): ``valid``, ``run`` (P, B); rollout ``xs`` (S + 1, P B, 6); the tree
    arrays (P, N, ...) and ``count`` (P,) are updated in place; an appended node's path
    is 0 after the rollout's S + 1 states (the trees' paths need not be zeroed)."""
    n_req = valid.shape[0]
    n_b = valid.shape[1]
    s1 = xs.shape[0]
    for p in range(n_req):
        for b in range(n_b):
            if not valid[p, b]:
                continue
            slot = count[p]
            count[p] += 1
            flat = p * n_b + b
            ns = n_steps[p, b]
            ref[p, slot, 0] = start[p, b, 0] + vel[p, b, 0] * (ns * dt)
            ref[p, slot, 1] = start[p, b, 1] + vel[p, b, 1] * (ns * dt)
            for c in range(6):
                state[p, slot, c] = xs[ns, flat, c]
            node_t[p, slot] = node_t[p, par[p, b]] + ns * dt
            parent[p, slot] = par[p, b]
            sat_run[p, slot] = run[p, b]
            for k in range(s1):
                for c in range(6):
                    paths[p, slot, k, c] = xs[k, flat, c]
            for k in range(s1, paths.shape[2]):
                for c in range(6):
                    paths[p, slot, k, c] = 0.0
            steps[p, slot] = ns


# --------------------------------------------------------------------------- validity


def pack_rects(rects) -> np.ndarray:
    """(K, 4) float rows (y_min, y_max, z_min, z_max) of ``Rect``-like objects."""
    return np.array([[r.y_min, r.y_max, r.z_min, r.z_max] for r in rects],
                    dtype=float).reshape(-1, 4)


@_jit
def collides_point(bounds, obstacles, radius, p0, p1):
    """One point out of bounds or within ``radius`` of an obstacle (the simulator's test too)."""
    if p0 < bounds[0] or p0 > bounds[1] or p1 < bounds[2] or p1 > bounds[3]:
        return True
    r2 = radius * radius
    for o in range(obstacles.shape[0]):
        if _touches(obstacles, o, r2, p0, p1):
            return True
    return False


@_jit
def _touches(obstacles, o, r2, p0, p1):
    """The point is within sqrt(``r2``) of obstacle ``o`` (:func:`collides_point`'s test)."""
    dy = max(0.0, max(obstacles[o, 0] - p0, p0 - obstacles[o, 1]))
    dz = max(0.0, max(obstacles[o, 2] - p1, p1 - obstacles[o, 3]))
    return dy * dy + dz * dz <= r2


@_jit
def _signed_distance(obstacles, o, radius, p0, p1):
    """Signed distance of the point to obstacle ``o`` minus ``radius`` (:func:`_clearance`)."""
    qy = max(obstacles[o, 0] - p0, p0 - obstacles[o, 1])
    qz = max(obstacles[o, 2] - p1, p1 - obstacles[o, 3])
    oy = max(qy, 0.0)
    oz = max(qz, 0.0)
    return math.sqrt(oy * oy + oz * oz) + min(max(qy, qz), 0.0) - radius


@_jit
def _walls(bounds, radius, p0, p1):
    """Distance of the point to the nearest wall of ``bounds`` minus ``radius``."""
    return min(min(p0 - bounds[0], bounds[1] - p0), min(p1 - bounds[2], bounds[3] - p1)) - radius


@_jit
def near_obstacles(bounds, obstacles, radius, y0, y1, z0, z1, kept):
    """Broad phase of the clearance and collision tests over the box [y0, y1] x [z0, z1]:
    writes into ``kept`` the obstacles that can be the nearest one (or touched) at some
    point of the box and returns their count, in index order.

    Every point's clearance is at most U, the least over the walls and the obstacles of
    the largest value on the box (at a corner: a signed distance to a convex set is
    convex); an obstacle the box does not meet, whose gap g to the box has
    ``g - radius > U`` (plus 1e-9 for rounding), is never the least, and one with
    ``g > radius`` is never touched: both dropped, the least over the rest is the same
    number (and ``collides_point`` the same verdict)."""
    upper = min(min(y1 - bounds[0], bounds[1] - y0), min(z1 - bounds[2], bounds[3] - z0)) - radius
    for o in range(obstacles.shape[0]):
        corner = max(max(_signed_distance(obstacles, o, radius, y0, z0),
                         _signed_distance(obstacles, o, radius, y0, z1)),
                     max(_signed_distance(obstacles, o, radius, y1, z0),
                         _signed_distance(obstacles, o, radius, y1, z1)))
        upper = min(upper, corner)
    n = 0
    for o in range(obstacles.shape[0]):
        gy = max(obstacles[o, 0] - y1, y0 - obstacles[o, 1], 0.0)
        gz = max(obstacles[o, 2] - z1, z0 - obstacles[o, 3], 0.0)
        gap = math.sqrt(gy * gy + gz * gz)
        if gap <= radius or not (gap - radius > upper + 1e-9):
            kept[n] = o
            n += 1
    return n


@_jit
def collides(bounds, obstacles, radius, points):
    """Bool (N,): the (N, 2) points are out of bounds or within ``radius`` of an obstacle
    (ValidityChecker.collides)."""
    n = points.shape[0]
    out = np.empty(n, dtype=np.bool_)
    for i in range(n):
        out[i] = collides_point(bounds, obstacles, radius, points[i, 0], points[i, 1])
    return out


@_jit
def _clearance(bounds, obstacles, radius, p0, p1):
    """Signed clearance of one point (ValidityChecker.clearance): the least of its signed
    distance to every obstacle rectangle and to the bounds' walls, minus ``radius``."""
    c = _walls(bounds, radius, p0, p1)
    for o in range(obstacles.shape[0]):
        c = min(c, _signed_distance(obstacles, o, radius, p0, p1))
    return c


@_jit
def clearance(bounds, obstacles, radius, points):
    """Signed clearance (N,) of the (N, 2) points (ValidityChecker.clearance), m."""
    n = points.shape[0]
    out = np.empty(n)
    for i in range(n):
        out[i] = _clearance(bounds, obstacles, radius, points[i, 0], points[i, 1])
    return out


#: Rollout steps per box of :func:`others_boxes` (a branch's window spans a few boxes).
BOX_STEPS = 8


@_jit
def others_boxes(others, n_others, window):
    """Bounding boxes ``(y_min, y_max, z_min, z_max)`` of the other vehicles' predicted
    positions (``others`` (P, Q, T, 2)), shape (P, Q, 2, C, 4), C = ceil(T / window):
    ``[p, q, 0, c]`` over the steps ``[c window, (c + 1) window)`` (:func:`window_gap`
    unites those of a span of steps), ``[p, q, 1, c]`` over the steps from ``c window`` to
    T - 1 (a held point's test, :func:`held_shortfall`). Rows q >= ``n_others[p]`` are left
    at zero and never read."""
    n_req, q_max, t_len = others.shape[0], others.shape[1], others.shape[2]
    n_box = (t_len + window - 1) // window
    out = np.zeros((n_req, q_max, 2, n_box, 4))
    for p in range(n_req):
        for q in range(n_others[p]):
            for c in range(n_box):
                j0 = c * window
                y0 = y1 = others[p, q, j0, 0]
                z0 = z1 = others[p, q, j0, 1]
                for j in range(j0 + 1, min(j0 + window, t_len)):
                    y0 = min(y0, others[p, q, j, 0])
                    y1 = max(y1, others[p, q, j, 0])
                    z0 = min(z0, others[p, q, j, 1])
                    z1 = max(z1, others[p, q, j, 1])
                out[p, q, 0, c, 0], out[p, q, 0, c, 1] = y0, y1
                out[p, q, 0, c, 2], out[p, q, 0, c, 3] = z0, z1
            for v in range(4):
                out[p, q, 1, n_box - 1, v] = out[p, q, 0, n_box - 1, v]
            for c in range(n_box - 2, -1, -1):
                out[p, q, 1, c, 0] = min(out[p, q, 0, c, 0], out[p, q, 1, c + 1, 0])
                out[p, q, 1, c, 1] = max(out[p, q, 0, c, 1], out[p, q, 1, c + 1, 1])
                out[p, q, 1, c, 2] = min(out[p, q, 0, c, 2], out[p, q, 1, c + 1, 2])
                out[p, q, 1, c, 3] = max(out[p, q, 0, c, 3], out[p, q, 1, c + 1, 3])
    return out


@_jit
def _gap(y0, y1, z0, z1, by0, by1, bz0, bz1):
    """Distance (m) between the boxes [y0, y1] x [z0, z1] and [by0, by1] x [bz0, bz1]: a
    lower bound, also in floating point (rounding is monotone), of the distance between
    any point of one and any point of the other."""
    gy = max(y0 - by1, by0 - y1, 0.0)
    gz = max(z0 - bz1, bz0 - z1, 0.0)
    return math.sqrt(gy * gy + gz * gz)


@_jit
def window_gap(y0, y1, z0, z1, boxes, p, q, j0, j1, window):
    """Distance (m) between the box [y0, y1] x [z0, z1] and other vehicle q's predicted
    positions at steps j0..j1 (their boxes ``boxes[p, q, 0]`` of :func:`others_boxes`
    united): a lower bound of every distance between a point of the box and one of them."""
    c0 = j0 // window
    c1 = j1 // window
    by0 = boxes[p, q, 0, c0, 0]
    by1 = boxes[p, q, 0, c0, 1]
    bz0 = boxes[p, q, 0, c0, 2]
    bz1 = boxes[p, q, 0, c0, 3]
    for c in range(c0 + 1, c1 + 1):
        by0 = min(by0, boxes[p, q, 0, c, 0])
        by1 = max(by1, boxes[p, q, 0, c, 1])
        bz0 = min(bz0, boxes[p, q, 0, c, 2])
        bz1 = max(bz1, boxes[p, q, 0, c, 3])
    return _gap(y0, y1, z0, z1, by0, by1, bz0, bz1)


@_jit
def obstacle_cells(bounds, obstacles, radius, cell):
    """Per cell of a ``cell`` m grid over ``bounds``: the obstacles that can decide the
    clearance or collision test of a point in it (:func:`near_obstacles` over the cell's box,
    grown by 1e-6 m for rounding of the cell index), in index order.

    Returns (ny, nz, K) int64 lists and (ny, nz) int64 counts; :func:`_cell_of` finds a
    point's cell."""
    ny = max(1, int(math.ceil((bounds[1] - bounds[0]) / cell)))
    nz = max(1, int(math.ceil((bounds[3] - bounds[2]) / cell)))
    k = obstacles.shape[0]
    lists = np.zeros((ny, nz, max(k, 1)), dtype=np.int64)
    counts = np.zeros((ny, nz), dtype=np.int64)
    kept = np.empty(max(k, 1), dtype=np.int64)
    grow = 1e-6
    for i in range(ny):
        y0 = bounds[0] + i * cell - grow
        y1 = bounds[0] + (i + 1) * cell + grow
        for j in range(nz):
            z0 = bounds[2] + j * cell - grow
            z1 = bounds[2] + (j + 1) * cell + grow
            n = near_obstacles(bounds, obstacles, radius, y0, y1, z0, z1, kept)
            for r in range(n):
                lists[i, j, r] = kept[r]
            counts[i, j] = n
    return lists, counts


@_jit
def _cell_of(bounds, inv_cell, ny, nz, y, z):
    """Cell (i, j) of :func:`obstacle_cells` (``inv_cell`` = 1 / cell size) holding the
    point, (-1, -1) outside ``bounds`` (or NaN); rounding may place a point within 1e-6 m
    of a border in the neighbouring cell, whose grown box holds it too."""
    if not (y >= bounds[0] and y <= bounds[1] and z >= bounds[2] and z <= bounds[3]):
        return -1, -1
    i = min(int((y - bounds[0]) * inv_cell), ny - 1)
    j = min(int((z - bounds[2]) * inv_cell), nz - 1)
    return i, j


@_jit
def _near_others(y0, y1, z0, z1, boxes, p, cand, n_cand, sep_floor, j0, j1, near):
    """Writes into ``near`` the other vehicles q of request p, among its ``n_cand``
    candidates ``cand[p]`` (:func:`_request_others`), whose predicted positions at steps
    j0..j1 may come within ``sep_floor[p, q]`` of the box [y0, y1] x [z0, z1] and returns
    their count (a farther one passes every step of a branch in the box and adds no
    deficit). First the box of q's steps from window ``j0 // BOX_STEPS`` to T - 1 (one
    box, holding those of j0..j1: most others are far from it), then the boxes of j0..j1
    united (:func:`window_gap`)."""
    c0 = j0 // BOX_STEPS
    n_near = 0
    for r in range(n_cand):
        q = cand[p, r]
        if _gap(y0, y1, z0, z1, boxes[p, q, 1, c0, 0], boxes[p, q, 1, c0, 1],
                boxes[p, q, 1, c0, 2], boxes[p, q, 1, c0, 3]) >= sep_floor[p, q]:
            continue
        if not window_gap(y0, y1, z0, z1, boxes, p, q, j0, j1, BOX_STEPS) >= sep_floor[p, q]:
            near[n_near] = q
            n_near += 1
    return n_near


@_jit
def _request_others(box, first, owner, boxes, n_others, sep_floor):
    """The others each request's branches may come near: per request p, the q <
    ``n_others[p]`` (in index order, ``cand`` (P, Q), their count (P,)) whose box from
    window ``c`` on (``boxes[p, q, 1, c]``) comes within ``sep_floor[p, q]`` of the union U
    of the boxes ``box`` (B, 4) of p's branches, c the least ``first[b] // BOX_STEPS`` of
    them; every q when a branch's box is not finite.

    Exact: a branch's box lies in U and its own box of q (from its window ``first[b] //
    BOX_STEPS`` on) in that of window c, and the gap of boxes only shrinks as they grow
    (also in floating point: rounding is monotone), so an other dropped here is one
    :func:`_near_others` would drop for every branch of p at its first test."""
    n_req, q_max = boxes.shape[0], boxes.shape[1]
    union = np.empty((n_req, 4))
    union[:, 0] = np.inf
    union[:, 1] = -np.inf
    union[:, 2] = np.inf
    union[:, 3] = -np.inf
    c_min = np.full(n_req, boxes.shape[3], dtype=np.int64)
    every = np.zeros(n_req, dtype=np.bool_)
    for b in range(box.shape[0]):
        p = owner[b]
        if not (math.isfinite(box[b, 0]) and math.isfinite(box[b, 1])
                and math.isfinite(box[b, 2]) and math.isfinite(box[b, 3])):
            every[p] = True
        union[p, 0] = min(union[p, 0], box[b, 0])
        union[p, 1] = max(union[p, 1], box[b, 1])
        union[p, 2] = min(union[p, 2], box[b, 2])
        union[p, 3] = max(union[p, 3], box[b, 3])
        c_min[p] = min(c_min[p], first[b] // BOX_STEPS)
    cand = np.empty((n_req, max(q_max, 1)), dtype=np.int64)
    n_cand = np.zeros(n_req, dtype=np.int64)
    for p in range(n_req):
        if c_min[p] >= boxes.shape[3]:  # no branch of p
            continue
        c = c_min[p]
        for q in range(n_others[p]):
            if every[p] or not _gap(union[p, 0], union[p, 1], union[p, 2], union[p, 3],
                                    boxes[p, q, 1, c, 0], boxes[p, q, 1, c, 1],
                                    boxes[p, q, 1, c, 2], boxes[p, q, 1, c, 3]
                                    ) >= sep_floor[p, q]:
                cand[p, n_cand[p]] = q
                n_cand[p] += 1
    return cand, n_cand


@_jit
def points_check(points, m, bounds, obstacles, radius, cells, cell_counts, cell, hit, clear):
    """``collides_point`` and ``_clearance`` (the same results) of the first ``m`` rows of
    ``points`` (columns 0, 1: y, z) over their cells' obstacles of :func:`obstacle_cells`
    (``cells``, ``cell_counts``, ``cell`` m), all of them outside ``bounds``: into ``hit``
    and ``clear`` (m,). A loop over points, not a function of one (called per point, inlined
    or not, the feasibility test ran 1.4-2x slower)."""
    r2 = radius * radius
    inv_cell = 1.0 / cell
    ny, nz = cell_counts.shape[0], cell_counts.shape[1]
    for i in range(m):
        y = points[i, 0]
        z = points[i, 1]
        h = y < bounds[0] or y > bounds[1] or z < bounds[2] or z > bounds[3]
        c = _walls(bounds, radius, y, z)
        ci, cj = _cell_of(bounds, inv_cell, ny, nz, y, z)
        if ci < 0:
            for o in range(obstacles.shape[0]):
                h = h or _touches(obstacles, o, r2, y, z)
                c = min(c, _signed_distance(obstacles, o, radius, y, z))
        else:
            for r in range(cell_counts[ci, cj]):
                o = cells[ci, cj, r]
                h = h or _touches(obstacles, o, r2, y, z)
                c = min(c, _signed_distance(obstacles, o, radius, y, z))
        hit[i] = h
        clear[i] = c


@_jit
def branch_feasibility(states, saturated, n_steps, run0, dt, bounds, obstacles, radius,
                       max_pitch, max_saturation, clear_floor, t0_step, owner, others, n_others,
                       sep_floor, unsafe_penalty, boxes, cells, cell_counts, cell):
    """Per branch (B,): valid flag, the thrust-saturation run at its end and its violation.

    Valid: every state of steps 1..n_steps[b] is in bounds, clear of the inflated
    obstacles, within the pitch limit, keeps a clearance (:func:`_clearance`) of at least
    ``clear_floor[b]`` and a distance of at least ``sep_floor[p, q]`` from each other
    vehicle q < ``n_others[p]`` of its request p = ``owner[b]``, whose predicted position
    at step k is ``others[p, q, min(t0_step[b] + k, T - 1)]`` (``others`` (P, Q, T, 2):
    time-aligned on the rollout step, held after its end); and the longest run of
    saturated steps (continuing ``run0[b]``, s) stays within ``max_saturation`` (+1e-12).

    Violation (m): the largest deficit over the steps, max(0, clear_floor - clearance,
    sep_floor - distance), plus ``unsafe_penalty`` if a step is in real collision and
    closer than ``clear_floor`` (the fallback's ranking; pitch and saturation ignored).
    Mirrors ``NumpyBackend.feasible``. Broad phases (the same numbers): ``boxes`` of
    :func:`others_boxes` (window ``BOX_STEPS``) skip the others far from all of a
    request's branches (:func:`_request_others`, once per request), then those far from
    the branch over its steps (:func:`_near_others`); a point's obstacles are its cell's of
    :func:`obstacle_cells` (``cells``, ``cell_counts``, ``cell`` m), all of them outside
    ``bounds``.
    """
    n = states.shape[1]
    t_len = others.shape[2]
    first = min(1, states.shape[0] - 1)
    run_end = np.empty(n)
    violation = np.empty(n)
    hits = np.empty(max(states.shape[0] - 1, 0), dtype=np.bool_)
    clear = np.empty(max(states.shape[0] - 1, 0))
    # the first pass's verdicts and each branch's box (y0, y1, z0, z1) and first step
    ok_own = np.empty(n, dtype=np.bool_)
    unsafe = np.empty(n, dtype=np.bool_)
    worst_own = np.empty(n)
    box = np.empty((n, 4))
    j_first = np.empty(n, dtype=np.int64)
    for b in range(n):
        floor = clear_floor[b]
        ns = n_steps[b]
        ok = True
        # worst: a max from +0.0 that only strictly greater values replace, the same
        # in any order of the steps and the tests (NaN never replaces it)
        worst = 0.0
        hit_deep = False
        run = run0[b]
        worst_run = run
        # one pass over the steps (each a strided load): the walls, obstacles, pitch, the
        # saturation run and the branch's bounding box
        y0 = y1 = states[first, b, 0]
        z0 = z1 = states[first, b, 1]
        points_check(states[1:, b], ns, bounds, obstacles, radius, cells, cell_counts, cell,
                     hits, clear)
        for k in range(1, ns + 1):
            y = states[k, b, 0]
            z = states[k, b, 1]
            y0, y1 = min(y0, y), max(y1, y)
            z0, z1 = min(z0, z), max(z1, z)
            hit = hits[k - 1]
            c = clear[k - 1]
            if hit or not (abs(states[k, b, 2]) <= max_pitch) or not (c >= floor):
                ok = False
            if hit and c < floor:
                hit_deep = True
            worst = max(worst, floor - c)
            run = run + dt if saturated[k - 1, b] else 0.0
            worst_run = max(worst_run, run)
        ok_own[b] = ok and worst_run <= max_saturation + 1e-12
        unsafe[b] = hit_deep
        worst_own[b] = worst
        run_end[b] = run
        box[b, 0], box[b, 1], box[b, 2], box[b, 3] = y0, y1, z0, z1
        j_first[b] = min(t0_step[b] + 1, t_len - 1)
    separation(states, n_steps, t0_step, owner, others, n_others, sep_floor, boxes, box,
               j_first, np.arange(n), ok_own, worst_own)
    for b in range(n):
        violation[b] = worst_own[b] + (unsafe_penalty if unsafe[b] else 0.0)
    return ok_own, run_end, violation


@_jit
def separation(states, n_steps, t0_step, owner, others, n_others, sep_floor, boxes, box,
               j_first, rows, ok, worst):
    """The second pass of :func:`branch_feasibility` over the branches ``rows``: for each
    b of them, in place, ``ok[b]`` False if a state of steps 1..n_steps[b] (``states``
    (S + 1, B, 6)) comes closer than ``sep_floor[p, q]`` to an other vehicle q of its
    request p = ``owner[b]``, and ``worst[b]`` the largest of itself and the deficits.
    ``box`` (B, 4) is each branch's box of those states, ``j_first`` (B,) its first step
    on the others' time (``min(t0_step[b] + 1, T - 1)``).

    The others near the rows' branches of a request at all (most are far from all of
    them, :func:`_request_others`, over the rows' boxes alone: exact for them), then, per
    branch, those near its box (:func:`_near_others`) and their distances (rare)."""
    t_len = others.shape[2]
    near = np.empty(others.shape[1], dtype=np.int64)
    cand, n_cand = _request_others(box[rows], j_first[rows], owner[rows], boxes, n_others,
                                   sep_floor)
    for b in rows:
        p = owner[b]
        ns = n_steps[b]
        n_near = 0
        if n_cand[p] > 0:
            j1 = min(t0_step[b] + ns, t_len - 1)
            n_near = _near_others(box[b, 0], box[b, 1], box[b, 2], box[b, 3], boxes, p, cand,
                                  n_cand[p], sep_floor, j_first[b], j1, near)
        for r in range(n_near):
            q = near[r]
            for k in range(1, ns + 1):
                j = min(t0_step[b] + k, t_len - 1)
                dy = states[k, b, 0] - others[p, q, j, 0]
                dz = states[k, b, 1] - others[p, q, j, 1]
                s = math.sqrt(dy * dy + dz * dz)
                if not (s >= sep_floor[p, q]):
                    ok[b] = False
                worst[b] = max(worst[b], sep_floor[p, q] - s)


@_jit
def held_shortfall(y, z, first, p, others, n_others, sep_floor, boxes):
    """The largest shortfall (m, >= 0) below ``sep_floor[p, q]`` of a vehicle holding
    (y, z) from step ``first`` (in 0..T - 1) to T - 1 against each other vehicle q of
    request p (:func:`tail_shortfall` of one point)."""
    t_len = others.shape[2]
    worst = 0.0
    for q in range(n_others[p]):
        c = first // BOX_STEPS  # the box of the steps from c BOX_STEPS <= first on
        if _gap(y, y, z, z, boxes[p, q, 1, c, 0], boxes[p, q, 1, c, 1], boxes[p, q, 1, c, 2],
                boxes[p, q, 1, c, 3]) >= sep_floor[p, q]:
            continue  # every distance >= the floor: no shortfall
        for j in range(first, t_len):
            dy = y - others[p, q, j, 0]
            dz = z - others[p, q, j, 1]
            worst = max(worst, sep_floor[p, q] - math.sqrt(dy * dy + dz * dz))
    return worst


@_jit
def tail_shortfall(pos, step, owner, others, n_others, sep_floor, boxes):
    """Per point (B,): the largest shortfall (m, >= 0) below ``sep_floor[p, q]`` of a
    vehicle holding ``pos[b]`` from step ``step[b]`` on against each other vehicle q of its
    request p = ``owner[b]`` (``others`` (P, Q, T, 2), from that step to T - 1 and always
    at T - 1; ``boxes`` of :func:`others_boxes`, window ``BOX_STEPS``, skip the far ones).
    Mirrors ``NumpyBackend.tail_shortfall``."""
    n = pos.shape[0]
    t_len = others.shape[2]
    out = np.zeros(n)
    for b in range(n):
        first = min(max(step[b], 0), t_len - 1)
        out[b] = held_shortfall(pos[b, 0], pos[b, 1], first, owner[b], others, n_others,
                                sep_floor, boxes)
    return out
