"""The compiled CL-RRT rollout in structure-of-arrays form (Sect. 3.2, eq. (1)).

:func:`rollout_soa` rolls out B branches along straight references, as
:meth:`windward.planning.backend.NumpyBackend.rollout` (its reference) does: step-major,
the branches' states held in (6, B) arrays so that the inner loop over branches is one
straight-line body (no calls, no exceptions: a bad sample point raises after the loop).
Branches are visited in the *draw order* (:func:`draw_order`: decreasing step count, ties
by index), so the branches still running at step k are the first ``n_active[k]`` of it.

The standard normals of the disturbance draws are drawn by the caller, one (2,) row per
step actually simulated, step-major: the rows of step k follow those of steps < k, and
within a step come the running branches in the draw order (the order in which the
reference calls the sampler).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["rollout_soa", "draw_order"]

# fastmath off (IEEE arithmetic, no contraction into FMA); error_model "numpy": a float
# division by zero gives inf / nan as in numpy instead of raising (no branch in the loop).
_jit = numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")
_inline = numba.njit(cache=True, fastmath=False, nogil=True, error_model="numpy",
                     inline="always")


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
def _sincos(x):
    """(sin x, cos x)."""
    return math.sin(x), math.cos(x)


@_inline
def _atan2(y, x):
    """atan2(y, x)."""
    return math.atan2(y, x)


@_inline
def _deriv(pr, x0, x1, x2, x3, x4, x5, py, pz, vy, vz, dy, dz):
    """Closed-loop derivative of one state with a_d = 0 (``kernels._derivative``, same
    operations; the clips as selects)."""
    m = pr[0]
    g = pr[8]
    fy = m * 0.0 - pr[2] * (x0 - py) - pr[3] * (x3 - vy)
    fz = m * (0.0 + g) - pr[2] * (x1 - pz) - pr[3] * (x4 - vz)
    s, c = _sincos(x2)
    raw = c * fz - s * fy
    thrust = 0.0 if raw < 0.0 else (pr[6] if raw > pr[6] else raw)  # NaN passes
    theta_d = _atan2(-fy, fz)
    moment = pr[4] * (theta_d - x2) - pr[5] * x5
    moment = -pr[7] if moment < -pr[7] else (pr[7] if moment > pr[7] else moment)
    inv_m = 1.0 / m
    return (x3, x4, x5, (dy - thrust * s) * inv_m, (dz + thrust * c) * inv_m - g,
            moment * (1.0 / pr[1]), raw != thrust)


@_inline
def _draw(p0, p1, lo0, lo1, hi0, hi1, org0, org1, cell, mean, cov, e0, e1):
    """(dy, dz, bad): ``belief.sample`` at the clipped point with the normals (e0, e1)
    (``kernels._belief_draw``'s arithmetic); ``bad`` flags a non-finite or off-grid point
    (its draw is then made at ``lo`` and must not be used)."""
    bad = not (math.isfinite(p0) and math.isfinite(p1))
    q0 = lo0 if bad else min(max(p0, lo0), hi0)
    q1 = lo1 if bad else min(max(p1, lo1), hi1)
    i = min(int(math.floor((q0 - org0) / cell)), mean.shape[0] - 1)
    j = min(int(math.floor((q1 - org1) / cell)), mean.shape[1] - 1)
    bad = bad or i < 0 or j < 0
    i = max(i, 0)
    j = max(j, 0)
    l11 = math.sqrt(cov[i, j, 0, 0])
    l21 = cov[i, j, 1, 0] / l11
    v = cov[i, j, 1, 1] - l21 * l21
    l22 = math.sqrt(0.0 if v < 0.0 else v)
    return mean[i, j, 0] + (l11 * e0 + 0.0 * e1), mean[i, j, 1] + (l21 * e0 + l22 * e1), bad


@_jit
def _step(pr, xs, nxt, ref, e, e_off, n_act, t0, tm, t1, dt, lo, hi, org, cell, mean, cov,
          aware):
    """One RK4 step of the first ``n_act`` branches: ``xs`` (6, B) -> ``nxt`` (7, B) (row 6
    the saturation flag as 0 / 1); ``ref`` (5, B) rows start y, z, velocity y, z, segment
    time; the normals of branch i are ``e[e_off + i]``. Returns True if a sample point was
    bad."""
    bad = False
    h = 0.5 * dt
    w = dt / 6.0
    for i in range(n_act):
        x0, x1, x2, x3, x4, x5 = xs[0, i], xs[1, i], xs[2, i], xs[3, i], xs[4, i], xs[5, i]
        sy, sz, vy, vz, seg = ref[0, i], ref[1, i], ref[2, i], ref[3, i], ref[4, i]
        dy = 0.0
        dz = 0.0
        if aware:
            dy, dz, b = _draw(x0, x1, lo[0], lo[1], hi[0], hi[1], org[0], org[1], cell, mean,
                              cov, e[e_off + i, 0], e[e_off + i, 1])
            bad = bad or b
        u0 = min(t0, seg)
        um = min(tm, seg)
        u1 = min(t1, seg)
        on0 = t0 <= seg + 1e-12
        onm = tm <= seg + 1e-12
        on1 = t1 <= seg + 1e-12
        a0, a1, a2, a3, a4, a5, sat = _deriv(
            pr, x0, x1, x2, x3, x4, x5, sy + vy * u0, sz + vz * u0,
            vy if on0 else 0.0, vz if on0 else 0.0, dy, dz)
        pmy = sy + vy * um
        pmz = sz + vz * um
        vmy = vy if onm else 0.0
        vmz = vz if onm else 0.0
        b0, b1, b2, b3, b4, b5, _ = _deriv(
            pr, x0 + h * a0, x1 + h * a1, x2 + h * a2, x3 + h * a3, x4 + h * a4, x5 + h * a5,
            pmy, pmz, vmy, vmz, dy, dz)
        c0, c1, c2, c3, c4, c5, _ = _deriv(
            pr, x0 + h * b0, x1 + h * b1, x2 + h * b2, x3 + h * b3, x4 + h * b4, x5 + h * b5,
            pmy, pmz, vmy, vmz, dy, dz)
        d0, d1, d2, d3, d4, d5, _ = _deriv(
            pr, x0 + dt * c0, x1 + dt * c1, x2 + dt * c2, x3 + dt * c3, x4 + dt * c4,
            x5 + dt * c5, sy + vy * u1, sz + vz * u1, vy if on1 else 0.0, vz if on1 else 0.0,
            dy, dz)
        nxt[0, i] = x0 + w * (a0 + 2.0 * (b0 + c0) + d0)
        nxt[1, i] = x1 + w * (a1 + 2.0 * (b1 + c1) + d1)
        nxt[2, i] = x2 + w * (a2 + 2.0 * (b2 + c2) + d2)
        nxt[3, i] = x3 + w * (a3 + 2.0 * (b3 + c3) + d3)
        nxt[4, i] = x4 + w * (a4 + 2.0 * (b4 + c4) + d4)
        nxt[5, i] = x5 + w * (a5 + 2.0 * (b5 + c5) + d5)
        nxt[6, i] = 1.0 if sat else 0.0
    return bad


@_jit
def rollout_soa(params, x0s, ref_start, ref_vel, n_steps, perm, n_active, dt, lo, hi, e, mean,
                cov, origin, cell_size, aware):
    """Roll out B branches along straight references (``NumpyBackend.rollout``).

    Branch b follows ``p_d = ref_start[b] + ref_vel[b] tau`` for ``n_steps[b]`` steps; at
    each step D is drawn from the belief cell (``mean`` (ny, nz, 2), ``cov`` (ny, nz, 2,
    2)) holding the state's position clipped to [lo, hi] with the next row of the standard
    normals ``e`` (sum(n_steps), 2) in the module's draw order (``perm``, ``n_active`` from
    :func:`draw_order`); ``aware`` False means D = 0. Steps after ``n_steps[b]`` repeat the
    end state (``saturated`` False).

    Returns states (S + 1, B, 6) and saturated (S, B); raises ValueError if a sample point
    is not finite or off the belief grid.
    """
    n = x0s.shape[0]
    s_max = n_active.shape[0]
    states = np.empty((s_max + 1, n, 6))
    saturated = np.zeros((s_max, n), dtype=np.bool_)
    xs = np.empty((6, n))
    nxt = np.empty((7, n))
    ref = np.empty((5, n))
    for i in range(n):
        b = perm[i]
        for c in range(6):
            xs[c, i] = x0s[b, c]
            states[0, b, c] = x0s[b, c]
        ref[0, i] = ref_start[b, 0]
        ref[1, i] = ref_start[b, 1]
        ref[2, i] = ref_vel[b, 0]
        ref[3, i] = ref_vel[b, 1]
        ref[4, i] = n_steps[b] * dt
    hdt = 0.5 * dt
    e_off = 0
    for k in range(s_max):
        m = n_active[k]
        if _step(params, xs, nxt, ref, e, e_off, m, (2 * k) * hdt, (2 * k + 1) * hdt,
                 (2 * k + 2) * hdt, dt, lo, hi, origin, cell_size, mean, cov, aware):
            raise ValueError("rollout: a sample point is not finite or off the belief grid")
        e_off += m
        for i in range(m):
            b = perm[i]
            for c in range(6):
                xs[c, i] = nxt[c, i]
                states[k + 1, b, c] = nxt[c, i]
            saturated[k, b] = nxt[6, i] != 0.0
        for i in range(m, n):
            b = perm[i]
            for c in range(6):
                states[k + 1, b, c] = xs[c, i]
    return states, saturated
