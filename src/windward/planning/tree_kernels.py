"""Compiled (numba) glue of CL-RRT's tree steps (Sect. 3.2) around the rollout.

A replan's own arithmetic besides the rollout and the feasibility test is small, but in
numpy it is many small array operations per round and per request: placing the samples
(:func:`place_samples`), gathering the parents' states of a round's branches
(:func:`branch_roots`), scoring every node and picking the best ones to try a safe stop
from (:func:`stop_candidates`), and laying out the chosen chains' references and
predictions (:func:`plan_chains`); and the loops around them and the compiled rollout and
feasibility test, one call per replan each: every expansion round (:func:`grow`), the
safe stops (:func:`brake`) and the choice (:func:`choose`), so that a replan crosses from
Python into compiled code a few times, not ~30. Each kernel here does one of them in one
call and is an exact transcription, in the same order of floating-point operations, of the
:class:`windward.planning.backend.NumpyBackend` method of the same name (the numpy
reference); ``tests/test_tree_kernels.py`` checks them bit for bit. :func:`draw_samples`
draws from the caller's generator itself (numpy's very numbers, in the reference's order).
:func:`settle` and :func:`steady` are ``ClosedLoopPropagator.settled`` and
``steady_reference`` on the belief's grid. The array conventions are those of
:mod:`windward.planning.kernels`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from windward.jit import jit
from windward.planning.kernels import (
    append_branches,
    branch_feasibility,
    collides_point,
    held_shortfall,
    steer_branches,
    tail_shortfall,
)
from windward.planning.rollout_kernel import rollout_checked, rollout_soa

__all__ = ["place_samples", "draw_samples", "rng_handle", "branch_roots", "grow",
           "stop_candidates", "brake", "first_stops", "choose", "plan_chains", "settle",
           "steady"]

# as in windward.planning.kernels: one signature, cached, fastmath off
_jit = jit()


@_jit
def place_samples(guides, pick, noise, std, u, goal_bias, goals):
    """(P, B, 2) sample points: ``guides[p, pick[p, b]] + std * noise[p, b]``, or the goal
    reference ``goals[p]`` where ``u[p, b] < goal_bias`` (``NumpyBackend.place_samples``)."""
    n_req, n_b = pick.shape[0], pick.shape[1]
    out = np.empty((n_req, n_b, 2))
    for p in range(n_req):
        for b in range(n_b):
            if u[p, b] < goal_bias:
                out[p, b, 0] = goals[p, 0]
                out[p, b, 1] = goals[p, 1]
            else:
                g = pick[p, b]
                out[p, b, 0] = guides[p, g, 0] + std * noise[p, b, 0]
                out[p, b, 1] = guides[p, g, 1] + std * noise[p, b, 1]
    return out


@_jit
def draw_samples(guides, rngs, n_b, std, goal_bias, goals):
    """:func:`place_samples` with its draws taken from the generator ``rngs[0]`` itself, in
    ``NumpyBackend.draw_samples``' order: ``rng.integers(0, G, (P, B))``, then
    ``rng.standard_normal((P, B, 2))``, then ``rng.random((P, B))`` (numba's Generator
    methods draw numpy's very numbers and advance the same state). ``rngs`` is a
    ``numba.typed.List`` holding the generator (:func:`rng_handle`): a typed list passes
    into a kernel in ~1 us, a Generator itself in ~10 us (numba rebuilds its ctypes
    interface at every call)."""
    rng = rngs[0]
    n_req = guides.shape[0]
    if guides.shape[1] < 1 or guides.shape[2] < 2:  # the picks index guide points unchecked
        raise ValueError("draw_samples: guides must be (P, G >= 1, 2)")
    pick = rng.integers(0, guides.shape[1], (n_req, n_b))
    noise = rng.standard_normal((n_req, n_b, 2))
    u = rng.random((n_req, n_b))
    return place_samples(guides, pick, noise, std, u, goal_bias, goals)


def rng_handle(rng: np.random.Generator):
    """A ``numba.typed.List`` holding ``rng`` (the very generator: draws through it advance
    ``rng``'s state), built once per generator (it costs ~20 us) and kept with a reference
    to ``rng`` while in the small cache."""
    hit = _HANDLES.get(id(rng))
    if hit is None or hit[0] is not rng:
        if len(_HANDLES) > 16:
            _HANDLES.clear()
        hit = _HANDLES[id(rng)] = (rng, numba.typed.List([rng]))
    return hit[1]


#: The typed-list handles of :func:`rng_handle` (id -> (generator, handle)).
_HANDLES: dict = {}


@_jit
def _cell(q, lo, hi, origin, cell, last):
    """Cell index along one axis of the coordinate q (m) clipped into [lo, hi]
    (``ClosedLoopPropagator.mean_force`` on the grid: np.minimum(np.maximum(.)) for finite
    q, the truncating index, at most ``last``)."""
    q = q if q > lo else lo
    q = q if q < hi else hi
    return min(np.intp((q - origin) / cell), last)


@_jit
def settle(mean, points, lo, hi, origin, cell, last, kp, iterations):
    """``ClosedLoopPropagator.settled`` of the (N, 2) finite ``points`` (m) on a belief
    whose grid holds the bounds [lo, hi]: ``p = p_d + D(p) / kp``, ``iterations`` times
    from ``p = p_d``, D the belief ``mean`` (ny, nz, 2) N of the cell (``origin`` (2,) m,
    ``cell`` m, ``last`` (2,) the last cell index), ``kp`` N/m. Same operations, same order."""
    out = np.empty((points.shape[0], 2))
    for i in range(points.shape[0]):
        out[i, 0], out[i, 1] = _settle_point(mean, points[i, 0], points[i, 1], lo, hi, origin,
                                             cell, last, kp, iterations)
    return out


@_jit
def _settle_point(mean, py, pz, lo, hi, origin, cell, last, kp, iterations):
    """:func:`settle` of the one point (py, pz): its settled (y, z)."""
    y = py
    z = pz
    for _ in range(iterations):
        iy = _cell(y, lo[0], hi[0], origin[0], cell, last[0])
        iz = _cell(z, lo[1], hi[1], origin[1], cell, last[1])
        y = py + mean[iy, iz, 0] / kp
        z = pz + mean[iy, iz, 1] / kp
    return y, z


@_jit
def steady(mean, goals, lo, hi, origin, cell, last, kp, iterations):
    """``ClosedLoopPropagator.steady_reference`` of the (N, 2) finite ``goals`` (m):
    ``p_d = goal - D(goal) / kp``, then ``iterations`` corrections
    ``p_d - (settled(p_d) - goal)`` (``settled`` of two iterations); arguments as
    :func:`settle`."""
    out = np.empty((goals.shape[0], 2))
    for i in range(goals.shape[0]):
        gy = goals[i, 0]
        gz = goals[i, 1]
        iy = _cell(gy, lo[0], hi[0], origin[0], cell, last[0])
        iz = _cell(gz, lo[1], hi[1], origin[1], cell, last[1])
        y = gy - mean[iy, iz, 0] / kp
        z = gz - mean[iy, iz, 1] / kp
        for _ in range(iterations):
            sy, sz = _settle_point(mean, y, z, lo, hi, origin, cell, last, kp, 2)  # settled
            y = y - (sy - gy)
            z = z - (sz - gz)
        out[i, 0] = y
        out[i, 1] = z
    return out


@_jit
def branch_roots(state, node_t, sat_run, par, dt):
    """Start state (P B, 6), start step ``rint(node_t / dt)`` (P B,) and saturation run
    (P B,) of the branches growing from the nodes ``par`` (P, B) of the padded trees
    (``NumpyBackend.branch_roots``)."""
    n_req, n_b = par.shape[0], par.shape[1]
    x0 = np.empty((n_req * n_b, 6))
    t0 = np.empty(n_req * n_b, dtype=np.int64)
    run0 = np.empty(n_req * n_b)
    for p in range(n_req):
        for b in range(n_b):
            f = p * n_b + b
            node = par[p, b]
            for c in range(6):
                x0[f, c] = state[p, node, c]
            t0[f] = np.int64(np.rint(node_t[p, node] / dt))
            run0[f] = sat_run[p, node]
    return x0, t0, run0


@_jit
def grow(guides, goals, expansions, batch_size, std, goal_bias, max_len, step_len,
         max_steps, params, dt, lo, hi, rngs, mean, cov, origin, cell_size, aware, bounds,
         obstacles, radius, max_pitch, max_saturation, clear_floor, others, n_others,
         sep_floor, boxes, cells, cell_counts, cell, ref, state, node_t, parent, sat_run,
         paths, steps, count):
    """Every expansion round of CL-RRT's trees in one call (``NumpyBackend.grow`` without a
    deadline): per round of ``min(batch_size, left)`` samples, :func:`draw_samples`, the
    kernels' steering, :func:`branch_roots`, the rollout (drawing from ``rngs[0]`` after
    the samples, as the reference does), the feasibility test and the append into the
    padded trees (``ref`` .. ``count``, updated in place). The arguments are those of the
    kernels it calls: ``params`` .. ``aware`` the rollout's, ``bounds`` .. ``cell`` the
    feasibility test's (``clear_floor`` (P,) per request). Returns the samples tried."""
    n_req = guides.shape[0]
    # no bounds checks in compiled code: refuse what would write past the trees' arrays
    # (count[p] + expansions nodes, max_steps + 1 path states) or never end (batch_size)
    if batch_size < 1 or max_steps + 1 > paths.shape[2]:
        raise ValueError("grow: batch_size < 1 or edges longer than the trees' paths")
    for p in range(n_req):
        if count[p] + expansions > ref.shape[1]:
            raise ValueError("grow: the trees cannot hold the expansions")
    tried = 0
    n_b = -1
    owner = np.empty(0, dtype=np.int64)
    floor = np.empty(0)
    while tried < expansions:
        b = min(batch_size, expansions - tried)
        samples = draw_samples(guides, rngs, b, std, goal_bias, goals)
        par, start, vel, n_steps = steer_branches(ref, count, samples, max_len, step_len, dt,
                                                  max_steps)
        x0, t0, run0 = branch_roots(state, node_t, sat_run, par, dt)
        if b != n_b:  # the owner request and clearance floor of every branch
            n_b = b
            owner = np.empty(n_req * b, dtype=np.int64)
            floor = np.empty(n_req * b)
            for f in range(n_req * b):
                owner[f] = f // b
                floor[f] = clear_floor[f // b]
        # the rollout and the feasibility test in one pass (the infeasible branches'
        # states, never appended, are not simulated past their first violation)
        xs, valid, run = rollout_checked(params, x0, start.reshape(n_req * b, 2),
                                         vel.reshape(n_req * b, 2), n_steps.reshape(n_req * b),
                                         run0, dt, lo, hi, rngs, mean, cov, origin, cell_size,
                                         aware, bounds, obstacles, radius, max_pitch,
                                         max_saturation, floor, t0, owner, others, n_others,
                                         sep_floor, boxes, cells, cell_counts, cell)
        append_branches(valid.reshape(n_req, b), run.reshape(n_req, b), par, start, vel,
                        n_steps, xs, dt, ref, state, node_t, parent, sat_run, paths, steps,
                        count)
        tried += b
    return tried


@_jit
def _time_to_go(d, speed, accel, has_accel):
    """``CLRRT.time_to_go`` of one distance d (m)."""
    if not has_accel:
        return d / speed
    if d >= speed * speed / accel:
        return d / speed + speed / accel
    return 2.0 * math.sqrt((d if not d < 0.0 else 0.0) / accel)


@_jit
def stop_candidates(rest, bias, goals, node_t, count, state, ref, dt, speed, accel,
                    has_accel, k_max, others, n_others, sep_floor, boxes):
    """Score every grown node but the root and pick the ``k_max`` best of each tree.

    Score (s): ``node_t + time_to_go(|rest + bias[p] - goals[p]|)`` (``rest`` (P, N, 2): the
    settled points of the nodes' references), inf when the vehicle held at the node's
    state from its step on falls short of the separation floor (:func:`held_shortfall`;
    only when there are others, Q > 0). The candidates are, per tree in request order, its
    ``k_max`` least finite scores, ties to the lower node (a stable sort).

    Returns score (P, N) (inf: not a candidate), and for the C candidates their request,
    node, state (C, 6), reference point (C, 2) and step (C,)
    (``NumpyBackend.stop_candidates``).
    """
    n_req, cap = node_t.shape[0], node_t.shape[1]
    t_len = others.shape[2]
    check = others.shape[1] > 0
    score = np.full((n_req, cap), np.inf)
    req = np.empty(n_req * k_max, dtype=np.int64)
    node = np.empty(n_req * k_max, dtype=np.int64)
    n_cand = 0
    picked = np.zeros(cap, dtype=np.bool_)
    for p in range(n_req):
        for n in range(1, count[p]):
            tail = 0.0
            if check:
                step = np.int64(np.rint(node_t[p, n] / dt))
                first = min(max(step, 0), t_len - 1)
                tail = held_shortfall(state[p, n, 0], state[p, n, 1], first, p, others,
                                      n_others, sep_floor, boxes)
            dy = (rest[p, n, 0] + bias[p, 0]) - goals[p, 0]
            dz = (rest[p, n, 1] + bias[p, 1]) - goals[p, 1]
            d = math.sqrt(dy * dy + dz * dz)
            if not tail > 0:
                score[p, n] = node_t[p, n] + _time_to_go(d, speed, accel, has_accel)
        picked[:] = False
        for _ in range(k_max):
            best = np.inf
            arg = -1
            for n in range(cap):
                if not picked[n] and score[p, n] < best:
                    best = score[p, n]
                    arg = n
            if arg < 0:
                break
            picked[arg] = True
            req[n_cand] = p
            node[n_cand] = arg
            n_cand += 1
    x_end = np.empty((n_cand, 6))
    ref_end = np.empty((n_cand, 2))
    t0 = np.empty(n_cand, dtype=np.int64)
    for j in range(n_cand):
        p, n = req[j], node[j]
        for c in range(6):
            x_end[j, c] = state[p, n, c]
        ref_end[j, 0] = ref[p, n, 0]
        ref_end[j, 1] = ref[p, n, 1]
        t0[j] = np.int64(np.rint(node_t[p, n] / dt))
    return score, req[:n_cand].copy(), node[:n_cand].copy(), x_end, ref_end, t0


@_jit
def brake(x_end, ref_end, t0, owner, n_brake, params, dt, lo, hi, rngs, mean, cov,
          origin, cell_size, aware, bounds, obstacles, radius, max_pitch, max_saturation,
          clear_floor, others, n_others, sep_floor, boxes, cells, cell_counts, cell,
          unsafe_penalty):
    """Brake to hover at ``ref_end`` (B, 2) from ``x_end`` (B, 6) reached at rollout step
    ``t0`` (B,) for ``n_brake`` steps, B >= 1 (``NumpyBackend.brake``): the rollout
    (S + 1, B, 6), safe (B,) (violation <= 0, the held end's separation shortfall <= 0 and,
    where the request's floor ``clear_floor[owner]`` is <= 0, no step in collision), the
    violation of the feasibility test (B,) and the held end's shortfall (B,). The other
    arguments are those of :func:`grow`."""
    n_b = x_end.shape[0]
    n = np.full(n_b, n_brake, dtype=np.int64)
    xs, sat = rollout_soa(params, x_end, ref_end, np.zeros((n_b, 2)), n, dt, lo, hi, rngs,
                          mean, cov, origin, cell_size, aware)
    floor = np.empty(n_b)
    for j in range(n_b):
        floor[j] = clear_floor[owner[j]]
    no_run = np.zeros(n_b)  # the violation ignores the saturation run: any start run
    _, _, violation = branch_feasibility(xs, sat, n, no_run, dt, bounds, obstacles, radius,
                                         max_pitch, max_saturation, floor, t0, owner, others,
                                         n_others, sep_floor, unsafe_penalty, boxes, cells,
                                         cell_counts, cell)
    tail = np.zeros(n_b)
    if others.shape[1] > 0:
        pos = np.empty((n_b, 2))
        for j in range(n_b):
            pos[j, 0] = xs[n_brake, j, 0]
            pos[j, 1] = xs[n_brake, j, 1]
        tail = tail_shortfall(pos, t0 + n, owner, others, n_others, sep_floor, boxes)
    safe = np.empty(n_b, dtype=np.bool_)
    for j in range(n_b):
        safe[j] = violation[j] <= 0 and tail[j] <= 0
        # clearance >= a floor > 0 already keeps out of collision; check the others
        if safe[j] and floor[j] <= 0:
            for k in range(1, n_brake + 1):
                if collides_point(bounds, obstacles, radius, xs[k, j, 0], xs[k, j, 1]):
                    safe[j] = False
                    break
    return xs, safe, violation, tail


@_jit
def first_stops(req, node, ok, xs, best, stops):
    """Into ``best`` (P,) (-1: none yet) and ``stops`` (P, K, 6), in place: the first
    candidate j of each request ``req[j]`` whose stop is safe (``ok[j]``), its node
    ``node[j]`` and braking states ``xs[1:, j]`` (S + 1, J, 6)
    (``NumpyBackend.first_stops``)."""
    for j in range(req.shape[0]):
        i = req[j]
        if ok[j] and best[i] < 0:
            best[i] = node[j]
            for k in range(stops.shape[1]):
                for c in range(6):
                    stops[i, k, c] = xs[1 + k, j, c]


@_jit
def choose(rest, bias, goals, node_t, count, state, ref, speed, accel, has_accel,
           k_max, n_brake, params, dt, lo, hi, rngs, mean, cov, origin, cell_size, aware,
           bounds, obstacles, radius, max_pitch, max_saturation, clear_floor, others, n_others,
           sep_floor, boxes, cells, cell_counts, cell, unsafe_penalty):
    """CL-RRT's step 4 in one call (``NumpyBackend.choose``): the :func:`stop_candidates`
    of the trees, their :func:`brake` in one rollout, the :func:`first_stops`. Returns the
    chosen node of every tree (P,) (-1: none), the braking states (P, n_brake, 6) of the
    chosen ones and the node scores (P, N)."""
    score, req, node, x_end, ref_end, t0 = stop_candidates(
        rest, bias, goals, node_t, count, state, ref, dt, speed, accel, has_accel,
        k_max, others, n_others, sep_floor, boxes)
    n_req = node_t.shape[0]
    best = np.full(n_req, -1, dtype=np.int64)
    stops = np.zeros((n_req, n_brake, 6))
    if req.shape[0] > 0:
        xs, ok, _, _ = brake(x_end, ref_end, t0, req, n_brake, params, dt, lo, hi, rngs,
                             mean, cov, origin, cell_size, aware, bounds, obstacles, radius,
                             max_pitch, max_saturation, clear_floor, others, n_others,
                             sep_floor, boxes, cells, cell_counts, cell, unsafe_penalty)
        first_stops(req, node, ok, xs, best, stops)
    return best, stops, score


@_jit
def plan_chains(parent, node_t, steps, paths, state, best, stops, dt):
    """The root-to-``best[p]`` chain of every tree p with ``best[p] >= 0``, and the
    predicted times and states along it: the root state, each edge's own steps, then the
    braking tail ``stops[p]`` (K, 6) (``NumpyBackend.plan_chains``).

    Returns the chains (node indices, root first) concatenated, their offsets (P + 1,), the
    times (s from the root) and states (., 6) concatenated, and their offsets (P + 1,);
    a tree with ``best[p] < 0`` has empty slices.
    """
    n_req = parent.shape[0]
    n_stop = stops.shape[1]
    chain_off = np.zeros(n_req + 1, dtype=np.int64)
    pred_off = np.zeros(n_req + 1, dtype=np.int64)
    for p in range(n_req):  # lengths first
        n_chain = 0
        n_pred = 0
        if best[p] >= 0:
            n_chain = 1
            n_pred = 1 + n_stop
            c = best[p]
            while c != 0:
                n_chain += 1
                n_pred += steps[p, c]
                c = parent[p, c]
        chain_off[p + 1] = chain_off[p] + n_chain
        pred_off[p + 1] = pred_off[p] + n_pred
    chains = np.empty(chain_off[n_req], dtype=np.int64)
    pt = np.empty(pred_off[n_req])
    px = np.empty((pred_off[n_req], 6))
    for p in range(n_req):
        if best[p] < 0:
            continue
        a, z = chain_off[p], chain_off[p + 1]
        c = best[p]
        for r in range(z - 1, a - 1, -1):
            chains[r] = c
            c = parent[p, c] if c != 0 else 0
        row = pred_off[p]
        pt[row] = 0.0
        for v in range(6):
            px[row, v] = state[p, 0, v]
        row += 1
        for r in range(a + 1, z):
            c = chains[r]
            t0 = node_t[p, parent[p, c]]
            for k in range(1, steps[p, c] + 1):
                pt[row] = t0 + dt * k
                for v in range(6):
                    px[row, v] = paths[p, c, k, v]
                row += 1
        t_end = node_t[p, best[p]]
        for k in range(1, n_stop + 1):
            pt[row] = t_end + dt * k
            for v in range(6):
                px[row, v] = stops[p, k - 1, v]
            row += 1
    return chains, chain_off, pt, px, pred_off
