"""Compiled (numba) kernels of the simulator: the TRUE field and the flying loop.

Exact transcriptions of numpy references, checked by ``tests/test_kernels.py`` to ~1e-12:
:func:`field_sample` of :meth:`windward.world.DisturbanceField.sample`, :func:`fly_steps`
of the numpy loop ``Fleet._fly_numpy`` in :mod:`windward.sim.fleet` (one RK4 step per
vehicle and tick, :func:`windward.planning.kernels.rk4_inplace`, collisions by
:func:`windward.planning.kernels.collides_point`); the rows of the committed plans'
references and predictions (:func:`plan_rows`, :func:`predicted_rows`) read them through
``np.interp``'s loop, :func:`windward.planning.kernels.interp_at` (which ``clrrt``'s
one-instant reference position shares, as :func:`reference_point`). Randomness stays with
the caller: the kernels take the standard normals and apply ``mean + sqrt(var) e`` themselves.

``field`` (T, 12) rows, one per component of a :class:`~windward.world.DisturbanceField`
(:func:`pack_field`): ``[kind, gust_var_y, gust_var_z, a0 .. a8]`` with kind 0 uniform
``(fy, fz)``, 1 jet ``(cy, cz, uy, uz, ny, nz, strength, width, length)``, 2 vortex
``(cy, cz, strength, core)``, 3 grid ``(offset, ny, nz, oy, oz, spacing, peak)`` whose
(ny, nz, 2) samples start at ``offset`` in the flat ``grid_values`` array.
"""

from __future__ import annotations

import math

import numpy as np

from windward.jit import jit
from windward.planning.kernels import (
    check_knots,
    collides_point,
    interp,
    interp_at,
    knot_below,
    reference_point,
    rk4_inplace,
)

__all__ = ["field_sample", "fly_steps", "interp", "interp_at", "knot_below", "min_pair_d2",
           "pack_field", "plan_box", "plan_rows", "plans_predicted_rows", "plans_reference_points",
           "plans_rows", "predicted_rows", "reference_point"]

_jit = jit()

KIND_UNIFORM, KIND_JET, KIND_VORTEX, KIND_GRID = 0, 1, 2, 3
FIELD_WIDTH = 12

# --------------------------------------------------------------------------- the true field


def pack_field(field) -> tuple[np.ndarray, np.ndarray]:
    """Pack a :class:`~windward.world.DisturbanceField` into (T, 12) rows and grid values.

    Reads the evaluated components (:class:`windward.world.FieldTerm`: kind, parameters, gust
    variance); :func:`field_sample` evaluates them exactly as ``FieldTerm.evaluate`` does.
    """
    rows, chunks = [], []
    offset = 0
    for term in field.terms:
        row = np.zeros(FIELD_WIDTH)
        row[1:3] = term.gust_var
        q = term.params
        if term.kind == "uniform":
            row[0] = KIND_UNIFORM
            row[3:5] = q["force"]
        elif term.kind == "jet":
            row[0] = KIND_JET
            row[3:12] = [*q["center"], *q["u"], *q["n"], q["strength"], q["width"], q["length"]]
        elif term.kind == "vortex":
            row[0] = KIND_VORTEX
            row[3:7] = [*q["center"], q["strength"], q["core"]]
        elif term.kind == "grid":
            values = np.ascontiguousarray(q["values"], dtype=float)
            row[0] = KIND_GRID
            row[3:10] = [offset, values.shape[0], values.shape[1], *q["origin"], q["spacing"],
                         q["peak"]]
            chunks.append(values.ravel())
            offset += values.size
        else:
            raise ValueError(f"pack_field: unknown component kind {term.kind!r}")
        rows.append(row)
    table = np.array(rows, dtype=float).reshape(-1, FIELD_WIDTH)
    values = np.concatenate(chunks) if chunks else np.zeros(0)
    return table, values


@_jit
def _bilinear(values, off, ny, nz, oy, oz, spacing, p0, p1):
    """world._bilinear at one point, clamped; Python's negative indexing for 1-cell axes."""
    if not (math.isfinite(p0) and math.isfinite(p1)):
        return math.nan, math.nan  # never index with a NaN (the caller reports divergence)
    u = min(max((p0 - oy) / spacing, 0.0), ny - 1.0)
    v = min(max((p1 - oz) / spacing, 0.0), nz - 1.0)
    i0 = min(int(math.floor(u)), ny - 2)
    j0 = min(int(math.floor(v)), nz - 2)
    fu = u - i0
    fv = v - j0
    ia = i0 % ny
    ib = (i0 + 1) % ny
    ja = j0 % nz
    jb = (j0 + 1) % nz
    out0 = 0.0
    out1 = 0.0
    for c in range(2):
        val = (
            values[off + (ia * nz + ja) * 2 + c] * (1 - fu) * (1 - fv)
            + values[off + (ib * nz + ja) * 2 + c] * fu * (1 - fv)
            + values[off + (ia * nz + jb) * 2 + c] * (1 - fu) * fv
            + values[off + (ib * nz + jb) * 2 + c] * fu * fv
        )
        if c == 0:
            out0 = val
        else:
            out1 = val
    return out0, out1


@_jit
def _field_at(table, values, p0, p1):
    """Mean force and per-axis gust variance at one point (DisturbanceField.sample)."""
    m0 = 0.0
    m1 = 0.0
    v0 = 0.0
    v1 = 0.0
    for t in range(table.shape[0]):
        row = table[t]
        kind = int(row[0])
        if kind == KIND_UNIFORM:
            f0 = row[3]
            f1 = row[4]
            env = 1.0
        elif kind == KIND_JET:
            d0 = p0 - row[3]
            d1 = p1 - row[4]
            along = d0 * row[5] + d1 * row[6]
            perp = d0 * row[7] + d1 * row[8]
            env = math.exp(-0.5 * (perp / row[10]) ** 2 - 0.5 * (along / row[11]) ** 2)
            f0 = row[9] * env * row[5]
            f1 = row[9] * env * row[6]
        elif kind == KIND_VORTEX:
            d0 = p0 - row[3]
            d1 = p1 - row[4]
            r2 = d0 * d0 + d1 * d1
            rc = row[6]
            scale = row[5] * 2 * rc / (r2 + rc * rc)
            f0 = scale * -d1
            f1 = scale * d0
            env = abs(scale) * math.sqrt(r2) / max(abs(row[5]), 1e-300)
        else:
            off = int(row[3])
            ny = int(row[4])
            nz = int(row[5])
            f0, f1 = _bilinear(values, off, ny, nz, row[6], row[7], row[8], p0, p1)
            env = math.sqrt(f0 * f0 + f1 * f1) / row[9] if row[9] > 0 else 0.0
        m0 += f0
        m1 += f1
        v0 += env * row[1]
        v1 += env * row[2]
    return m0, m1, v0, v1


@_jit
def field_sample(table, values, points, e):
    """Draws (N, 2) of the field at (N, 2) points with standard normals e (N, 2):
    mean + sqrt(var) e, as DisturbanceField.sample."""
    n = points.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        m0, m1, v0, v1 = _field_at(table, values, points[i, 0], points[i, 1])
        out[i, 0] = m0 + math.sqrt(v0) * e[i, 0]
        out[i, 1] = m1 + math.sqrt(v1) * e[i, 1]
    return out


# --------------------------------------------------------------------------- references


@_jit
def plan_rows(times, t0, knot_t, knot_p, pred_t, pred_x, i, ref, pred):
    """Vehicle ``i``'s rows of a reference cache at absolute ``times`` (T,) s, for a plan
    committed at ``t0``: ``ref[:, i]`` (T, n, 3, 2) the rows (p_d, v_d, a_d) of its
    piecewise-linear reference (knots ``knot_t`` (K,) s relative, ``knot_p`` (K, 2) m),
    ``pred[:, i]`` (T, n, 2) its predicted positions (``pred_t`` (M,), ``pred_x``
    (M, 6+)): ``PiecewiseLinearReference.reference`` and ``LocalPlan.predicted_position``
    of :mod:`windward.planning.clrrt` at ``times - t0``. One search per row and array: the
    knot below serves both coordinates and the piece of the slope. Knots that are empty or
    do not match their points, or rows too few for ``times``, raise ValueError. Times in
    order (the cache's) walk the knots forward (:func:`_knot_from`)."""
    check_knots(knot_t, knot_p, 2)
    check_knots(pred_t, pred_x, 2)
    if ref.shape[0] < times.shape[0] or pred.shape[0] < times.shape[0] or not (
            -ref.shape[1] <= i < ref.shape[1] and -pred.shape[1] <= i < pred.shape[1]):
        raise ValueError("plan_rows: the rows do not hold vehicle i at every time")
    k = knot_t.shape[0]
    jk = jp = -1
    before = math.nan
    for r in range(times.shape[0]):
        t = times[r] - t0
        jk = _knot_from(t, knot_t, jk, before)
        jp = _knot_from(t, pred_t, jp, before)
        before = t
        for c in range(2):
            ref[r, i, 1, c] = 0.0
            ref[r, i, 2, c] = 0.0
            if k == 1:
                ref[r, i, 0, c] = knot_p[0, c]
            else:
                ref[r, i, 0, c] = interp_at(t, knot_t, knot_p, c, jk)
            pred[r, i, c] = interp_at(t, pred_t, pred_x, c, jp)
        if k > 1 and t >= knot_t[0] and t < knot_t[k - 1]:
            piece = min(max(jk, 0), k - 2)
            for c in range(2):
                ref[r, i, 1, c] = ((knot_p[piece + 1, c] - knot_p[piece, c])
                                   / (knot_t[piece + 1] - knot_t[piece]))


@_jit
def _knot_from(x, xp, j, before):
    """``knot_below(x, xp)`` of the sorted knots ``xp``, given ``j = knot_below(before, xp)``:
    walked forward from j when ``x >= before`` (rows in time order: a step or two, not a
    search), searched otherwise (the first row, NaN, times out of order)."""
    if not x >= before:
        return knot_below(x, xp)
    while j + 1 < xp.shape[0] and x >= xp[j + 1]:
        j += 1
    return j


@_jit
def predicted_rows(rel0, tau, pred_t, pred_x, i, out):
    """``out[i, k]`` (n, T, 2) = ``LocalPlan.predicted_position(rel0 + tau[k])`` of a plan
    with predicted states ``pred_x`` (M, 6+) at relative times ``pred_t`` (M,) (empty or
    mismatched ones, or ``out`` too small, raise ValueError)."""
    check_knots(pred_t, pred_x, 2)
    if out.shape[1] < tau.shape[0] or not -out.shape[0] <= i < out.shape[0]:
        raise ValueError("predicted_rows: out does not hold vehicle i at every time")
    j = -1
    before = math.nan
    for k in range(tau.shape[0]):
        t = rel0 + tau[k]
        j = _knot_from(t, pred_t, j, before)
        before = t
        out[i, k, 0] = interp_at(t, pred_t, pred_x, 0, j)
        out[i, k, 1] = interp_at(t, pred_t, pred_x, 1, j)


@_jit
def plans_rows(times, t0, vehicles, knot_t, knot_p, knot_len, pred_t, pred_x, pred_len, ref,
               pred):
    """:func:`plan_rows` of the vehicles ``vehicles`` (A,) in one call, their plans packed in
    padded rows (``windward.sim.fleet._PackedPlans``): vehicle i's plan, committed at
    ``t0[a]``, has the knots ``knot_t[i, :knot_len[i]]`` s / ``knot_p[i, :knot_len[i]]`` m
    and the predicted states ``pred_t[i, :pred_len[i]]`` s / ``pred_x[i, :pred_len[i]]``.
    A vehicle without a row, or a length past its row, raises ValueError."""
    _check_rows(vehicles, t0, knot_t, knot_len)
    _check_rows(vehicles, t0, pred_t, pred_len)
    for a in range(vehicles.shape[0]):
        i = vehicles[a]
        k = knot_len[i]
        m = pred_len[i]
        plan_rows(times, t0[a], knot_t[i, :k], knot_p[i, :k], pred_t[i, :m], pred_x[i, :m], i,
                  ref, pred)


@_jit
def plans_predicted_rows(rel0, tau, vehicles, pred_t, pred_x, pred_len, out):
    """:func:`predicted_rows` of the vehicles ``vehicles`` (A,) in one call: ``out[i, k]``
    = the predicted position of vehicle i = ``vehicles[a]``'s packed plan (as
    :func:`plans_rows`) ``rel0[a] + tau[k]`` s after it was committed."""
    _check_rows(vehicles, rel0, pred_t, pred_len)
    for a in range(vehicles.shape[0]):
        i = vehicles[a]
        m = pred_len[i]
        predicted_rows(rel0[a], tau, pred_t[i, :m], pred_x[i, :m], i, out)


@_jit
def plans_reference_points(rel, vehicles, knot_t, knot_p, knot_len):
    """(A, 2) :func:`reference_point` of the packed plans of ``vehicles`` (A,) (as
    :func:`plans_rows`) ``rel[a]`` s after each was committed."""
    _check_rows(vehicles, rel, knot_t, knot_len)
    out = np.empty((vehicles.shape[0], 2))
    for a in range(vehicles.shape[0]):
        i = vehicles[a]
        k = knot_len[i]
        point = reference_point(rel[a], knot_t[i, :k], knot_p[i, :k])
        out[a, 0] = point[0]
        out[a, 1] = point[1]
    return out


@_jit
def _check_rows(vehicles, values, rows, lengths):
    """Refuse what would read past the packed rows: one value per vehicle, each vehicle a
    row of ``rows`` (n, C) with a length within it."""
    if values.shape[0] != vehicles.shape[0]:
        raise ValueError("packed plans: one time per vehicle")
    n = min(rows.shape[0], lengths.shape[0])
    for a in range(vehicles.shape[0]):
        i = vehicles[a]
        if not (0 <= i < n and 0 <= lengths[i] <= rows.shape[1]):
            raise ValueError("packed plans: a vehicle without a packed row")


@_jit
def plan_box(pred_x, boxes, a):
    """``boxes[a]`` = (y_min, z_min, y_max, z_max) of the (M, 2+) predicted positions
    ``pred_x`` (M >= 1), as numpy's ``min`` / ``max`` over them (a NaN gives NaN); a plan
    with no predicted rows raises ValueError (as numpy's reduction of an empty array)."""
    if pred_x.shape[0] == 0:
        raise ValueError("plan_box: the plan has no predicted positions")
    for c in range(2):
        lo = pred_x[0, c]
        hi = lo
        for r in range(1, pred_x.shape[0]):
            v = pred_x[r, c]
            if math.isnan(v) or math.isnan(lo):
                lo = hi = math.nan
            else:
                lo = min(lo, v)
                hi = max(hi, v)
        boxes[a, c] = lo
        boxes[a, 2 + c] = hi


# --------------------------------------------------------------------------- the flying loop


@_jit
def min_pair_d2(x, order, best):
    """Smallest squared distance ``dy * dy + dz * dz`` between two of the (n, 2+) positions
    ``x`` when below ``best`` (else ``best``), by sort and sweep: ``order`` (n,) int, the
    vehicles by y from the previous call, is re-sorted in place (insertion sort: nearly
    sorted already), and a pair is skipped once its y gap alone reaches the best so far
    (the sum of two squares rounds to at least either one), so the minimum is exactly that
    over all pairs at O(n) work for vehicles spread out."""
    n = order.shape[0]
    for a in range(1, n):
        v = order[a]
        b = a - 1
        while b >= 0 and x[order[b], 0] > x[v, 0]:
            order[b + 1] = order[b]
            b -= 1
        order[b + 1] = v
    for a in range(n):
        ia = order[a]
        for b in range(a + 1, n):
            ib = order[b]
            ey = x[ib, 0] - x[ia, 0]
            if ey * ey >= best:
                break
            ez = x[ib, 1] - x[ia, 1]
            d2 = ey * ey + ez * ez
            if d2 < best:
                best = d2
    return best


@_jit
def fly_steps(params, x, ref, pred, j0, n_steps, dt, table, values, draws, k0, measure_every,
              sensor_std, bounds, obstacles, radius, flying, in_collision, collisions,
              error_sum, error_steps, error_last, watch, watch_r2, trace):
    """Fly n vehicles ``n_steps`` RK4 steps in the TRUE field (the simulator's inner loop).

    Step j uses reference rows ``ref[j0 + 2 j + r]`` (r = 0, 1, 2 for t, t + dt/2, t + dt;
    ``ref`` (T, n, 3, 2)) and the force drawn from the field at the state's position,
    held over the step. ``draws`` (R, n, 2) are the standard normals in the numpy loop's
    order: per step the gust draw, then, at a measurement step (``(k0 + j) % measure_every
    == 0``), the sensor noise of the observation ``force + sensor_std e`` taken at the
    start of the step (drawn by the caller: numba types a Generator argument in ~16 us).

    In place: ``x`` (n, 6) advanced; per vehicle the tracking error against ``pred``
    (T, n, 2) at the end of each step (``error_last``; ``error_sum`` and ``error_steps``
    accumulate where ``flying``), ``collisions`` counts entries into a colliding position
    (``in_collision`` holds the latest state); ``trace[j]`` (n_steps, n, 2) the positions
    after step j.

    ``watch`` (W, 2) with W = n or 0: after every step, stop when some vehicle i lies within
    ``sqrt(watch_r2)`` of ``watch[i]`` (``dy * dy + dz * dz <= watch_r2``, the mission's
    visit test; NaN never matches); W = 0 flies all ``n_steps``.

    Returns the observation steps (o,) and their points and values (o, n, 2), whether
    every state stayed finite, the steps flown, the rows of ``draws`` consumed and the
    smallest squared distance between two vehicles after any step flown (inf for n < 2;
    :func:`min_pair_d2`).
    """
    n = x.shape[0]
    n_obs = (n_steps - (-k0) % measure_every + measure_every - 1) // measure_every
    obs_j = np.empty(n_obs, dtype=np.int64)
    obs_p = np.empty((n_obs, n, 2))
    obs_z = np.empty((n_obs, n, 2))
    row = 0
    order = np.argsort(x[:, 0])
    o = 0
    flown = 0
    min_d2 = np.inf
    for j in range(n_steps):
        k = j0 + 2 * j
        measure = (k0 + j) % measure_every == 0
        if measure:
            obs_j[o] = j
        for i in range(n):
            xi = x[i]
            m0, m1, v0, v1 = _field_at(table, values, xi[0], xi[1])
            dy = m0 + math.sqrt(v0) * draws[row, i, 0]
            dz = m1 + math.sqrt(v1) * draws[row, i, 1]
            if measure:
                obs_p[o, i, 0] = xi[0]
                obs_p[o, i, 1] = xi[1]
                obs_z[o, i, 0] = dy + sensor_std * draws[row + 1, i, 0]
                obs_z[o, i, 1] = dz + sensor_std * draws[row + 1, i, 1]
            rk4_inplace(params, xi, ref[k, i], ref[k + 1, i], ref[k + 2, i], dy, dz, dt)
            trace[j, i, 0] = xi[0]
            trace[j, i, 1] = xi[1]
            e0 = xi[0] - pred[k + 2, i, 0]
            e1 = xi[1] - pred[k + 2, i, 1]
            err = math.sqrt(e0 * e0 + e1 * e1)
            error_last[i] = err
            if flying[i]:
                error_sum[i] += err
                error_steps[i] += 1
            hit = collides_point(bounds, obstacles, radius, xi[0], xi[1])
            if hit and not in_collision[i]:
                collisions[i] += 1
            in_collision[i] = hit
        row += 2 if measure else 1
        if measure:
            o += 1
        flown += 1
        min_d2 = min_pair_d2(x, order, min_d2)
        stop = False
        for i in range(watch.shape[0]):
            wy = x[i, 0] - watch[i, 0]
            wz = x[i, 1] - watch[i, 1]
            if wy * wy + wz * wz <= watch_r2:
                stop = True
        if stop:
            break
    finite = True
    for i in range(n):
        for c in range(6):
            finite = finite and math.isfinite(x[i, c])
    return obs_j[:o], obs_p[:o], obs_z[:o], finite, flown, row, min_d2
