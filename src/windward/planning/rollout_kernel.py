"""The compiled CL-RRT rollout in structure-of-arrays form (Sect. 3.2, eq. (1)).

:func:`rollout_soa` rolls out B branches along straight references, as
:meth:`windward.planning.backend.NumpyBackend.rollout` (its reference) does: step-major,
the branches' states held in (6, B) arrays so that the inner loop over branches is one
straight-line body (no calls, no exceptions: a bad sample point raises after the loop).
Branches are visited in the *draw order* (:func:`draw_order`: decreasing step count, ties
by index), so the branches still running at step k are the first ``n_active[k]`` of it.

The standard normals of the disturbance draws come from the caller's
``numpy.random.Generator`` (numba draws numpy's very numbers and shares its state), one
pair per step actually simulated, step-major: the pairs of step k follow those of steps
< k, and within a step come the running branches in the draw order (the order in which
the reference hands their points to the sampler).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import binding as llvm_binding
from numba.core.compiler_lock import global_compiler_lock

from windward.jit import jit
from windward.planning.detmath import atan2, select, sincos
from windward.planning.kernels import points_check, separation

__all__ = ["rollout_soa", "rollout_checked", "draw_order"]

# fastmath off (IEEE arithmetic, no contraction into FMA); error_model "numpy": a float
# division by zero gives inf / nan as in numpy instead of raising (no branch in the loop).
_jit = jit(error_model="numpy")
_inline = jit(error_model="numpy", inline="always")


def draw_order(n_steps) -> tuple[np.ndarray, np.ndarray]:
    """The draw order of B branches and the count running at each step.

    Returns ``perm`` (B,) int64, the branch indices by decreasing ``n_steps`` (stable:
    ties in index order), and ``n_active`` (S,) int64, ``n_active[k]`` = the number of
    branches with more than k steps (the first ``n_active[k]`` of ``perm``).
    """
    n = np.asarray(n_steps, dtype=np.int64)
    perm = np.argsort(-n, kind="stable").astype(np.int64)
    s_max = int(n.max())
    n_active = np.searchsorted(-n[perm], -np.arange(s_max), side="left")
    # -n[perm] is increasing; the count of n > k is the count of -n < -k
    return perm, n_active.astype(np.int64)


@_inline
def _deriv(pr, x0, x1, x2, x3, x4, x5, py, pz, vy, vz, dy, dz):
    """Closed-loop derivative of one state with a_d = 0 (``kernels._derivative``, same
    operations; the clips as selects)."""
    m = pr[0]
    g = pr[8]
    fy = m * 0.0 - pr[2] * (x0 - py) - pr[3] * (x3 - vy)
    fz = m * (0.0 + g) - pr[2] * (x1 - pz) - pr[3] * (x4 - vz)
    s, c = sincos(x2)
    raw = c * fz - s * fy
    thrust = select(raw < 0.0, 0.0, select(raw > pr[6], pr[6], raw))  # NaN passes
    theta_d = atan2(-fy, fz)
    moment = pr[4] * (theta_d - x2) - pr[5] * x5
    moment = select(moment < -pr[7], -pr[7], select(moment > pr[7], pr[7], moment))
    inv_m = 1.0 / m
    return (x3, x4, x5, (dy - thrust * s) * inv_m, (dz + thrust * c) * inv_m - g,
            moment * (1.0 / pr[1]), raw != thrust)


@_jit
def _draws(xs, dd, e, e_off, pos, n_act, lo, hi, org, cell, mean, cov, chol, made):
    """D of the first ``n_act`` branches (``dd[2 i + r]``): ``belief.sample`` at the
    clipped point of each with the normals ``e[e_off + pos[i]]`` (``pos[i]``: the branch's
    place in the draw order; ``DisturbanceBelief.sample``'s
    arithmetic, the closed-form 2x2 Cholesky factor). ``chol`` (ny nz, 3): the cells'
    Cholesky factors l11, l21, l22, computed at a cell's first use in the call (``made``
    (ny nz,) False until then; the same operations, so the same bits, as at every draw).
    Returns the count of points not finite or off the grid (their D is made at ``lo`` or
    at the grid's edge and must not be used). Not vectorised: LLVM cannot bound the cells'
    addresses to check them against the stores."""
    n_bad = 0
    lo0, lo1, hi0, hi1, org0, org1 = lo[0], lo[1], hi[0], hi[1], org[0], org[1]
    ny1 = mean.shape[0] - 1
    nz1 = mean.shape[1] - 1
    for i in range(n_act):
        p0 = xs[6 * i]
        p1 = xs[6 * i + 1]
        nonfinite = not (p0 - p0 == 0.0 and p1 - p1 == 0.0)
        q0 = lo0 if nonfinite else min(max(p0, lo0), hi0)
        q1 = lo1 if nonfinite else min(max(p1, lo1), hi1)
        ci = min(int(math.floor((q0 - org0) / cell)), ny1)
        cj = min(int(math.floor((q1 - org1) / cell)), nz1)
        n_bad += 1 if (nonfinite or ci < 0 or cj < 0) else 0
        ci = max(ci, 0)
        cj = max(cj, 0)
        e0 = e[2 * (e_off + pos[i])]
        e1 = e[2 * (e_off + pos[i]) + 1]
        cc = ci * (nz1 + 1) + cj
        if not made[cc]:
            l11 = math.sqrt(cov[ci, cj, 0, 0])
            l21 = cov[ci, cj, 1, 0] / l11
            v = cov[ci, cj, 1, 1] - l21 * l21
            chol[cc, 0] = l11
            chol[cc, 1] = l21
            chol[cc, 2] = math.sqrt(0.0 if v < 0.0 else v)
            made[cc] = True
        l11 = chol[cc, 0]
        l21 = chol[cc, 1]
        l22 = chol[cc, 2]
        dd[2 * i] = mean[ci, cj, 0] + (l11 * e0 + 0.0 * e1)
        dd[2 * i + 1] = mean[ci, cj, 1] + (l21 * e0 + l22 * e1)
    return n_bad


def _step_impl(pr, xs, nxt, ref, dd, n_act, t0, tm, t1, dt):
    """One RK4 step of the first ``n_act`` branches: states ``xs[6 i + c]`` -> ``nxt[7 i +
    c]`` (c = 6: the saturation flag as 0 / 1); ``ref[5 i + r]``: start y, z, velocity y,
    z, segment time; ``dd[2 i + r]`` the disturbances; ``pr`` the parameters as a tuple.
    Flat arrays with constant strides and no loads of ``pr`` in the loop: LLVM can check
    their overlap in four comparisons and vectorise the loop."""
    h = 0.5 * dt
    w = dt / 6.0
    for i in range(n_act):
        x0, x1, x2 = xs[6 * i], xs[6 * i + 1], xs[6 * i + 2]
        x3, x4, x5 = xs[6 * i + 3], xs[6 * i + 4], xs[6 * i + 5]
        sy, sz, vy, vz = ref[5 * i], ref[5 * i + 1], ref[5 * i + 2], ref[5 * i + 3]
        seg = ref[5 * i + 4]
        dy = dd[2 * i]
        dz = dd[2 * i + 1]
        u0 = select(t0 < seg, t0, seg)
        um = select(tm < seg, tm, seg)
        u1 = select(t1 < seg, t1, seg)
        on0 = t0 <= seg + 1e-12
        onm = tm <= seg + 1e-12
        on1 = t1 <= seg + 1e-12
        a0, a1, a2, a3, a4, a5, sat = _deriv(
            pr, x0, x1, x2, x3, x4, x5, sy + vy * u0, sz + vz * u0,
            select(on0, vy, 0.0), select(on0, vz, 0.0), dy, dz)
        pmy = sy + vy * um
        pmz = sz + vz * um
        vmy = select(onm, vy, 0.0)
        vmz = select(onm, vz, 0.0)
        b0, b1, b2, b3, b4, b5, _ = _deriv(
            pr, x0 + h * a0, x1 + h * a1, x2 + h * a2, x3 + h * a3, x4 + h * a4, x5 + h * a5,
            pmy, pmz, vmy, vmz, dy, dz)
        c0, c1, c2, c3, c4, c5, _ = _deriv(
            pr, x0 + h * b0, x1 + h * b1, x2 + h * b2, x3 + h * b3, x4 + h * b4, x5 + h * b5,
            pmy, pmz, vmy, vmz, dy, dz)
        d0, d1, d2, d3, d4, d5, _ = _deriv(
            pr, x0 + dt * c0, x1 + dt * c1, x2 + dt * c2, x3 + dt * c3, x4 + dt * c4,
            x5 + dt * c5, sy + vy * u1, sz + vz * u1, select(on1, vy, 0.0), select(on1, vz, 0.0),
            dy, dz)
        nxt[7 * i + 0] = x0 + w * (a0 + 2.0 * (b0 + c0) + d0)
        nxt[7 * i + 1] = x1 + w * (a1 + 2.0 * (b1 + c1) + d1)
        nxt[7 * i + 2] = x2 + w * (a2 + 2.0 * (b2 + c2) + d2)
        nxt[7 * i + 3] = x3 + w * (a3 + 2.0 * (b3 + c3) + d3)
        nxt[7 * i + 4] = x4 + w * (a4 + 2.0 * (b4 + c4) + d4)
        nxt[7 * i + 5] = x5 + w * (a5 + 2.0 * (b5 + c5) + d5)
        nxt[7 * i + 6] = select(sat, 1.0, 0.0)


# _step is compiled when imported, with two LLVM options set for it alone: its loop's flat
# arrays need a few more runtime no-wrap checks than LLVM's default budget (16) before it
# is vectorised, and the vector width is forced to _LANES, which the padding below assumes.
# Neither changes a result (vectorised IEEE arithmetic is the scalar arithmetic lane by
# lane, fastmath off); both are reset to LLVM's defaults at once. 4 lanes: one AVX2
# register of doubles; on an AVX2 machine (Zen 3) 8 lanes (two registers a lane group) run
# no faster and waste more lanes in the tail, 2 lanes take twice the time.
# The step's tail: r >= _PAD_FROM branches past the last whole vector run as one more
# vector (a vector costs about one scalar iteration: the scalar loop does not overlap its
# long dependency chains); its lanes past n_act compute states that are not used (each
# lane's arithmetic is its own: the used lanes' bits are the same)
_LANES = 4
_PAD_FROM = 2
_STEP_SIG = (numba.types.UniTuple(numba.float64, 9), *(numba.float64[::1],) * 4, numba.int64,
             *(numba.float64,) * 4)
# The options are process-wide: numba's compiler lock, held from set to reset, keeps
# another thread (a threaded Dask worker) from compiling its own functions with them.
with global_compiler_lock:
    llvm_binding.set_option("", "-vectorize-scev-check-threshold=32")
    llvm_binding.set_option("", f"-force-vector-width={_LANES}")
    try:
        # compiled (or loaded from windward.jit's stamped cache) for its one signature
        # now, inside the options' window, and never again (as numba.njit(sig) does);
        # under NUMBA_DISABLE_JIT the Python function itself (nothing to compile)
        _step = _jit(_step_impl)
        if not numba.config.DISABLE_JIT:
            _step.compile(numba.void(*_STEP_SIG))
            _step.disable_compile()
    finally:
        llvm_binding.set_option("", "-vectorize-scev-check-threshold=16")
        llvm_binding.set_option("", "-force-vector-width=0")


@_jit
def _draw_order(n_steps):
    """:func:`draw_order` compiled: a counting sort by decreasing step count, stable (the
    permutation of numpy's stable argsort, which is unique), and ``n_active`` as the
    counts' suffix sums. Step counts below 0 or spread over more than 4 B + 64 values:
    numba's mergesort (stable, as numpy's)."""
    n = n_steps.shape[0]
    s_min = n_steps[0]
    s_max = n_steps[0]
    for b in range(n):
        s_min = min(s_min, n_steps[b])
        s_max = max(s_max, n_steps[b])
    if s_min < 0 or s_max > 4 * n + 64:
        perm = np.argsort(-n_steps, kind="mergesort")
        n_active = np.zeros(n_steps[perm[0]], dtype=np.int64)
        for b in range(n):
            for k in range(n_steps[b]):
                n_active[k] += 1
        return perm, n_active
    # start[v]: the first place of the branches with v steps (larger counts first)
    start = np.zeros(s_max + 2, dtype=np.int64)
    for b in range(n):
        start[n_steps[b]] += 1
    n_active = np.empty(s_max, dtype=np.int64)
    above = 0  # branches with more than v steps
    for v in range(s_max, -1, -1):
        c = start[v]
        start[v] = above
        above += c
        if v > 0:
            n_active[v - 1] = above
    perm = np.empty(n, dtype=np.int64)
    for b in range(n):
        v = n_steps[b]
        perm[start[v]] = b
        start[v] += 1
    return perm, n_active


@_jit
def _packed(params, x0s, ref_start, ref_vel, n_steps, dt, rngs, mean, aware):
    """The set-up of :func:`rollout_soa` and :func:`rollout_checked`: the draw order
    ``perm`` and ``n_active``, the normals (``aware``: sum(n_steps) pairs, drawn at once),
    the states (S + 1, B, 6) with row 0 filled, the branches' states, references and
    disturbances packed in the draw order (``xs``, ``ref``, ``dd``, and ``nxt`` for the
    step's results), each packed branch's place in the draw order (``pos``: 0, 1, ..),
    the Cholesky cache (``chol``, ``made``) and the parameters as a tuple."""
    n = x0s.shape[0]
    if n == 0 or n_steps.shape[0] != n or ref_start.shape[0] != n or ref_vel.shape[0] != n:
        raise ValueError("rollout: x0s, ref_start, ref_vel and n_steps need the same B >= 1")
    perm, n_active = _draw_order(n_steps)
    e_flat = rngs[0].standard_normal(2 * n_active.sum()) if aware else np.zeros(2)
    s_max = n_active.shape[0]
    states = np.empty((s_max + 1, n, 6))
    # _LANES - 1 lanes past the B for the step's last vector (zeros: finite states)
    xs = np.zeros(6 * (n + _LANES - 1))
    nxt = np.empty(7 * (n + _LANES - 1))
    ref = np.zeros(5 * (n + _LANES - 1))
    dd = np.zeros(2 * (n + _LANES - 1))
    pos = np.arange(n)
    # the factors made at a cell's first use: flags of one byte to clear, not the factors
    n_cells = mean.shape[0] * mean.shape[1] if aware else 1
    chol = np.empty((n_cells, 3))
    made = np.zeros(n_cells, dtype=np.bool_)
    pr = (params[0], params[1], params[2], params[3], params[4], params[5], params[6],
          params[7], params[8])
    for i in range(n):
        b = perm[i]
        for c in range(6):
            xs[6 * i + c] = x0s[b, c]
            states[0, b, c] = x0s[b, c]
        ref[5 * i] = ref_start[b, 0]
        ref[5 * i + 1] = ref_start[b, 1]
        ref[5 * i + 2] = ref_vel[b, 0]
        ref[5 * i + 3] = ref_vel[b, 1]
        ref[5 * i + 4] = n_steps[b] * dt
    return perm, n_active, e_flat, states, xs, nxt, ref, dd, pos, chol, made, pr


@_jit
def _advance(pr, xs, nxt, ref, dd, e_flat, e_off, pos, m, k, dt, lo, hi, origin, cell_size,
             mean, cov, chol, made, aware):
    """Step k of the first ``m`` packed branches: their draws (:func:`_draws`, raising on a
    point not finite or off the grid), then the RK4 step into ``nxt``
    (:func:`_step_impl`)."""
    if aware and _draws(xs, dd, e_flat, e_off, pos, m, lo, hi, origin, cell_size, mean, cov,
                        chol, made) > 0:
        raise ValueError("rollout: a sample point is not finite or off the belief grid")
    r = m % _LANES
    hdt = 0.5 * dt
    _step(pr, xs, nxt, ref, dd, m + (_LANES - r if r >= _PAD_FROM else 0), (2 * k) * hdt,
          (2 * k + 1) * hdt, (2 * k + 2) * hdt, dt)


@_jit
def rollout_soa(params, x0s, ref_start, ref_vel, n_steps, dt, lo, hi, rngs, mean, cov, origin,
                cell_size, aware):
    """Roll out B branches along straight references (``NumpyBackend.rollout``).

    Branch b follows ``p_d = ref_start[b] + ref_vel[b] tau`` for ``n_steps[b]`` steps; at
    each step D is drawn from the belief cell (``mean`` (ny, nz, 2), ``cov`` (ny, nz, 2,
    2)) holding the state's position clipped to [lo, hi] with the next pair of standard
    normals of the generator ``rngs[0]`` in the module's draw order (when ``aware``: drawn
    at once, sum(n_steps) pairs, the numbers numpy would draw); ``aware`` False means D = 0
    (no draw). ``rngs`` is a ``numba.typed.List`` holding the caller's Generator
    (:func:`windward.planning.tree_kernels.rng_handle`: ~1 us into the kernel where a
    Generator argument costs numba 10-16 us per call). Steps after ``n_steps[b]`` repeat
    the end state (``saturated`` False).

    Returns states (S + 1, B, 6) and saturated (S, B); raises ValueError if a sample point
    is not finite or off the belief grid, or if there is no branch or the arrays disagree
    on B (the loops read without bounds checks).
    """
    perm, n_active, e_flat, states, xs, nxt, ref, dd, pos, chol, made, pr = _packed(
        params, x0s, ref_start, ref_vel, n_steps, dt, rngs, mean, aware)
    n = x0s.shape[0]
    s_max = n_active.shape[0]
    saturated = np.zeros((s_max, n), dtype=np.bool_)
    e_off = 0
    for k in range(s_max):
        m = n_active[k]
        _advance(pr, xs, nxt, ref, dd, e_flat, e_off, pos, m, k, dt, lo, hi, origin,
                 cell_size, mean, cov, chol, made, aware)
        e_off += m
        for i in range(m):
            b = perm[i]
            for c in range(6):
                xs[6 * i + c] = nxt[7 * i + c]
                states[k + 1, b, c] = nxt[7 * i + c]
            saturated[k, b] = nxt[7 * i + 6] != 0.0
        for i in range(m, n):
            b = perm[i]
            for c in range(6):
                states[k + 1, b, c] = xs[6 * i + c]
    return states, saturated


@_jit
def rollout_checked(params, x0s, ref_start, ref_vel, n_steps, run0, dt, lo, hi, rngs, mean,
                    cov, origin, cell_size, aware, bounds, obstacles, radius, max_pitch,
                    max_saturation, clear_floor, t0_step, owner, others, n_others, sep_floor,
                    boxes, cells, cell_counts, cell):
    """:func:`rollout_soa` and the verdicts of
    :func:`windward.planning.kernels.branch_feasibility` (arguments ``run0`` and ``bounds``
    .. ``cell`` as its) in one pass, a branch simulated only up to its first step that
    breaks the feasibility test's own limits (walls, obstacles, pitch, clearance floor,
    saturation run: a verdict no later step changes): CL-RRT's rounds read the states of
    the feasible branches alone.

    The draws are those of :func:`rollout_soa` (the normals drawn at once, sum(n_steps)
    pairs; a branch's pair of step k the same, whether others stopped before it or not), so
    are the feasible branches' states (each branch's arithmetic is its own) and, after the
    others' pass (:func:`windward.planning.kernels.separation`, over the branches that kept
    their own limits), the verdicts. A branch stopped before its end draws no more
    disturbance: a point of its later steps that is not finite or off the belief grid
    raises no ValueError.

    Returns states (S + 1, B, 6) (the rows of the feasible branches: those of
    :func:`rollout_soa`; of the others unspecified), valid (B,) and the saturation run at
    the end (B,) (of the feasible branches; NaN for the others).
    """
    perm, n_active, e_flat, states, xs, nxt, ref, dd, pos, chol, made, pr = _packed(
        params, x0s, ref_start, ref_vel, n_steps, dt, rngs, mean, aware)
    n = x0s.shape[0]
    s_max = n_active.shape[0]
    t_len = others.shape[2]
    limit = max_saturation + 1e-12
    steps_out = nxt.reshape((nxt.shape[0] // 7, 7))  # the step's results, a row a branch
    hits = np.empty(n, dtype=np.bool_)
    clear = np.empty(n)
    ok = np.zeros(n, dtype=np.bool_)
    run = np.full(n, np.nan)
    box = np.empty((n, 4))
    j_first = np.empty(n, dtype=np.int64)
    # per packed branch: its saturation run, longest run, box (y0, y1, z0, z1), floor, steps
    trk = np.empty((n, 8))
    for b in range(n):
        j_first[b] = min(t0_step[b] + 1, t_len - 1)
        if n_steps[b] == 0:  # no steps: its start held (rollout_soa's), its box
            ok[b] = run0[b] <= limit
            run[b] = run0[b]
            box[b, 0] = box[b, 1] = x0s[b, 0]
            box[b, 2] = box[b, 3] = x0s[b, 1]
            for k in range(1, s_max + 1):
                for c in range(6):
                    states[k, b, c] = x0s[b, c]
    for i in range(n):
        b = perm[i]
        trk[i, 0] = run0[b]
        trk[i, 1] = run0[b]
        trk[i, 6] = clear_floor[b]
        trk[i, 7] = n_steps[b]
    # packed: the branches still running and within their limits, in the draw order
    live = n_active[0] if s_max > 0 else 0
    e_off = 0
    for k in range(s_max):
        m = live
        if m == 0:
            break
        _advance(pr, xs, nxt, ref, dd, e_flat, e_off, pos, m, k, dt, lo, hi, origin,
                 cell_size, mean, cov, chol, made, aware)
        e_off += n_active[k]
        points_check(steps_out, m, bounds, obstacles, radius, cells, cell_counts, cell, hits,
                     clear)
        live = 0
        for i in range(m):
            b = perm[pos[i]]
            y = nxt[7 * i]
            z = nxt[7 * i + 1]
            for c in range(6):
                states[k + 1, b, c] = nxt[7 * i + c]
            if k == 0:
                y0 = y1 = y
                z0 = z1 = z
            else:
                y0, y1, z0, z1 = trk[i, 2], trk[i, 3], trk[i, 4], trk[i, 5]
            y0, y1 = min(y0, y), max(y1, y)
            z0, z1 = min(z0, z), max(z1, z)
            rn = trk[i, 0] + dt if nxt[7 * i + 6] != 0.0 else 0.0
            worst_run = max(trk[i, 1], rn)
            if (hits[i] or not (abs(nxt[7 * i + 2]) <= max_pitch) or not (clear[i] >= trk[i, 6])
                    or not worst_run <= limit):
                continue  # infeasible: ok[b] stays False
            if trk[i, 7] == k + 1:  # its end: held there in the later rows
                ok[b] = True
                run[b] = rn
                box[b, 0], box[b, 1], box[b, 2], box[b, 3] = y0, y1, z0, z1
                for kk in range(k + 2, s_max + 1):
                    for c in range(6):
                        states[kk, b, c] = nxt[7 * i + c]
                continue
            for c in range(6):
                xs[6 * live + c] = nxt[7 * i + c]
            for c in range(5):
                ref[5 * live + c] = ref[5 * i + c]
            trk[live, 0] = rn
            trk[live, 1] = worst_run
            trk[live, 2], trk[live, 3], trk[live, 4], trk[live, 5] = y0, y1, z0, z1
            trk[live, 6] = trk[i, 6]
            trk[live, 7] = trk[i, 7]
            pos[live] = pos[i]
            live += 1
    rows = np.flatnonzero(ok)
    dummy = np.zeros(n)
    separation(states, n_steps, t0_step, owner, others, n_others, sep_floor, boxes, box,
               j_first, rows, ok, dummy)
    for b in range(n):
        if not ok[b]:
            run[b] = np.nan
    return states, ok, run
