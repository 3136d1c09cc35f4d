"""How CL-RRT's array steps run: the numpy reference or the compiled kernels, chosen once.

A :class:`ClosedLoopPropagator` picks its backend in its constructor
(``backend="numba" | "numpy"``) and :class:`windward.planning.clrrt.CLRRT` uses the
same object, so the switch is made in one place. Both meet one small interface:

* ``rollout(propagator, x0, ref_start, ref_vel, n_steps, rng)``: the closed loop of
  eq. (1) along straight reference segments (Sect. 3.2, Fig. 5);
* ``steer(ref, count, samples, max_len, step_len, dt, max_steps)``: nearest node and
  straight segment toward each sample;
* ``append(valid, run, par, start, vel, n_steps, xs, dt, trees)``: feasible branches
  into the padded trees;
* ``feasible(...)`` and ``tail_shortfall(...)``: the safety tests of a branch (with
  ``others_index``, what they precompute once per replan from the others' plans, and
  ``clearance``, the roots' clearance);
* ``place_samples`` (and ``draw_samples``, with its draws from the generator),
  ``branch_roots``, ``stop_candidates``, ``first_stops``, ``plan_chains``: the glue of the
  tree steps around them (samples, the parents' states, node scores and the best nodes to
  try a safe stop from, the first safe stop of each, the chosen chains);
* ``grow`` (every expansion round of a replan), ``brake`` (safe stops) and ``choose`` (the
  best node with a safe stop): the loops of CL-RRT's steps 2 to 4 over the methods above,
  one compiled call each in the compiled backend.

:class:`NumpyBackend` is the vectorized reference; :class:`NumbaBackend` runs the kernels
of :mod:`windward.planning.kernels` and :mod:`windward.planning.tree_kernels`, each an
exact transcription of the reference method of the same name here. Same generator state,
same trees.
"""

from __future__ import annotations

import time

import numpy as np

from windward.planning import kernels, tree_kernels
from windward.planning.rollout_kernel import draw_order, rollout_soa
from windward.quadrotor import rk4_step

__all__ = ["NumpyBackend", "NumbaBackend", "make_backend", "obstacle_index", "time_to_go",
           "BACKENDS", "MAX_CELLS"]


def time_to_go(d, speed: float, accel: float | None) -> np.ndarray:
    """Time (s) to fly the distances ``d`` (...,) m from rest to rest at the nominal
    ``speed`` m/s (``CLRRT.time_to_go``): with the acceleration limit ``accel`` m/s^2,
    ``d / v + v / a`` for ``d >= v^2 / a``, else ``2 sqrt(d / a)``; without it ``d / v``."""
    if accel is None:
        return d / speed
    return np.where(d >= speed * speed / accel, d / speed + speed / accel,
                    2.0 * np.sqrt(np.maximum(d, 0.0) / accel))


class NumpyBackend:
    """The vectorized numpy reference of every step (any disturbance sampler)."""

    name = "numpy"

    def rollout(self, prop, x0, ref_start, ref_vel, n_steps, rng):
        """:meth:`windward.planning.propagator.ClosedLoopPropagator.rollout` in numpy."""
        x = np.asarray(x0, dtype=float)
        n_steps = np.asarray(n_steps)
        s_max = int(n_steps.max())
        dt = prop.dt
        # reference at every half step, (2 S + 1, B, 3, 2)
        tau = np.arange(2 * s_max + 1)[:, None] * (0.5 * dt)
        seg_t = n_steps * dt
        on = tau <= seg_t[None, :] + 1e-12
        ref = np.zeros((len(tau), len(x), 3, 2))
        ref[:, :, 0, :] = ref_start + ref_vel * np.minimum(tau, seg_t)[..., None]
        ref[:, :, 1, :] = np.where(on[..., None], ref_vel, 0.0)
        lo = np.array([prop.bounds[0], prop.bounds[2]])
        hi = np.array([prop.bounds[1], prop.bounds[3]])
        states = np.empty((s_max + 1, *x.shape))
        saturated = np.zeros((s_max, len(x)), dtype=bool)
        states[0] = x
        aware = not prop.zero
        perm, n_active = draw_order(n_steps)
        x = x.copy()
        for k in range(s_max):
            # the branches still running, in the draw order: the sampler's draws (and so
            # the generator's numbers) go to them in this order, step after step
            run = perm[: n_active[k]]
            d = (prop.disturbance(np.clip(x[run, :2], lo, hi), rng) if aware
                 else np.zeros((len(run), 2)))
            x[run], saturated[k, run] = rk4_step(
                prop.params, x[run], ref[2 * k, run], ref[2 * k + 1, run], ref[2 * k + 2, run],
                d, dt
            )
            states[k + 1] = x  # a branch that has ended keeps its end state
        return states, saturated

    def steer(self, ref, count, samples, max_len, step_len, dt, max_steps):
        """Parent (P, B), segment start (P, B, 2), velocity (P, B, 2) and step count (P, B)
        of every new branch: the node (among the ``count[p]`` of tree p) whose reference
        point is nearest the sample, and a segment from it toward the sample of length
        min(|delta|, ``max_len``) in whole steps of ``step_len`` m (``dt`` s), at most
        ``max_steps``."""
        d2 = np.sum((ref[:, None, :, :] - samples[:, :, None, :]) ** 2, axis=-1)
        d2 = np.where((np.arange(ref.shape[1]) < count[:, None])[:, None, :], d2, np.inf)
        par = np.argmin(d2, axis=2)
        start = ref[np.arange(len(ref))[:, None], par]
        delta = samples - start
        length = np.linalg.norm(delta, axis=-1)
        seg_len = np.minimum(length, max_len)
        n_steps = np.clip(np.ceil(seg_len / step_len - 1e-9).astype(int), 1, max_steps)
        direction = np.where(length[..., None] > 1e-12, delta / np.maximum(length, 1e-12)[
            ..., None], 0.0)
        vel = direction * (seg_len / (n_steps * dt))[..., None]
        return par, start, vel, n_steps

    def append(self, valid, run, par, start, vel, n_steps, xs, dt, trees) -> None:
        """Append the feasible branches (``valid`` (P, B)) to the trees, in sample order.

        ``trees`` = (ref, state, node_t, parent, sat_run, paths, steps, count), the padded
        (P, N, ...) tree arrays, updated in place; ``xs`` (S + 1, P B, 6) the rollout (an
        appended node's path is 0 after its S + 1 states).
        """
        ref, state, node_t, parent, sat_run, paths, steps, count = trees
        b = valid.shape[1]
        pos = count[:, None] + np.cumsum(valid, axis=1) - 1
        pi, bi = np.nonzero(valid)
        slot = pos[pi, bi]
        flat = pi * b + bi
        ns = n_steps[pi, bi]
        ref[pi, slot] = start[pi, bi] + vel[pi, bi] * (ns * dt)[:, None]
        state[pi, slot] = xs[ns, flat]
        node_t[pi, slot] = node_t[pi, par[pi, bi]] + ns * dt
        parent[pi, slot] = par[pi, bi]
        sat_run[pi, slot] = run[pi, bi]
        edge = np.swapaxes(xs[:, flat], 0, 1)  # (F, S+1, 6)
        paths[pi, slot, : edge.shape[1]] = edge
        paths[pi, slot, edge.shape[1] :] = 0.0
        steps[pi, slot] = ns
        count += valid.sum(axis=1)

    def grow(self, prop, checker, trees, guides, goals, limits, rng, expansions, batch_size,
             std, goal_bias, max_len, step_len, max_steps, max_saturation_s,
             deadline=None) -> int:
        """Expand the padded ``trees`` (those of :meth:`append`, in place) in rounds of
        ``batch_size`` samples per request until ``expansions`` are tried or, after the
        round that passes it, the ``time.perf_counter()`` ``deadline``; returns the count
        tried (CL-RRT's step 2 and 3, ``CLRRT._grow``).

        A round: :meth:`draw_samples` around the ``guides`` (a fraction on ``goals``),
        :meth:`steer` toward them (``max_len``, ``step_len``, ``max_steps``), the branches'
        :meth:`branch_roots`, one :meth:`rollout` of ``prop``, :meth:`feasible` against
        the request floors of ``limits`` (``clear_floor``, ``others``, ``n_others``,
        ``sep_floor``, ``index``: ``CLRRT._limits``) of ``checker``, and :meth:`append`.
        """
        ref, state, node_t, _, sat_run, _, _, count = trees
        n_req = len(goals)
        dt = prop.dt
        tried = 0
        owner = floor = None
        while tried < expansions:
            b = min(batch_size, expansions - tried)
            samples = self.draw_samples(guides, rng, b, std, goal_bias, goals)  # (P, B, 2)
            # nearest node (by reference point), straight segment toward the sample
            par, start, vel, n_steps = self.steer(ref, count, samples, max_len, step_len, dt,
                                                  max_steps)
            x0, t0, run0 = self.branch_roots(state, node_t, sat_run, par, dt)
            xs, sat = self.rollout(prop, x0, start.reshape(-1, 2), vel.reshape(-1, 2),
                                   n_steps.ravel(), rng)
            # feasibility along each edge's own steps (time-aligned with the others)
            if owner is None or len(owner) != n_req * b:
                owner = np.repeat(np.arange(n_req, dtype=np.int64), b)
                floor = np.ascontiguousarray(limits.clear_floor[owner], dtype=float)
            valid, run, _ = self.feasible(xs, sat, n_steps.ravel(), run0, dt, checker,
                                          max_saturation_s, floor, t0, owner, limits.others,
                                          limits.n_others, limits.sep_floor, 0.0,
                                          limits.index)
            self.append(valid.reshape(n_req, b), run.reshape(n_req, b), par, start, vel,
                        n_steps, xs, dt, trees)
            tried += b
            if deadline is not None and time.perf_counter() > deadline:
                break
        return tried

    def feasible(self, xs, sat, n_steps, run0, dt, checker, max_saturation_s, floor, t0_step,
                 owner, others, n_others, sep_floor, unsafe_penalty, index=None):
        """Per branch (B,): feasible, saturation run at its end (s), violation (m); see
        ``CLRRT._feasible`` for the test. ``floor`` (B,) is the clearance floor of each
        branch, ``others`` (P, Q, T, 2), ``n_others`` (P,), ``sep_floor`` (P, Q) those of
        the requests ``owner`` (B,)."""
        k_idx = np.arange(xs.shape[0])[:, None]
        within = (k_idx >= 1) & (k_idx <= n_steps[None, :])
        pos = xs[..., :2]
        hit = checker.collides(pos)
        c = checker.clearance(pos)
        ok = checker.valid_states(xs) & (c >= floor[None, :])
        deficit = floor[None, :] - c
        unsafe = (hit & (c < floor[None, :]) & within).any(axis=0)
        q_max = others.shape[1]
        if q_max:
            j = np.minimum(t0_step[None, :] + k_idx, others.shape[2] - 1)
            o = others[owner[None, :], :, j]  # (S + 1, B, Q, 2)
            dy = pos[..., None, 0] - o[..., 0]
            dz = pos[..., None, 1] - o[..., 1]
            sep = np.sqrt(dy * dy + dz * dz)
            active = np.arange(q_max)[None, None, :] < n_others[owner][None, :, None]
            floor_q = sep_floor[owner][None]
            ok &= ((sep >= floor_q) | ~active).all(axis=-1)
            deficit = np.maximum(deficit, np.where(active, floor_q - sep, -np.inf).max(axis=-1))
        valid = (ok | ~within).all(axis=0)
        worst_deficit = np.maximum(np.where(within, deficit, 0.0).max(axis=0), 0.0)
        violation = worst_deficit + np.where(unsafe, unsafe_penalty, 0.0)
        run = run0.copy()
        worst = run.copy()
        for k in range(xs.shape[0] - 1):
            active = k < n_steps
            run = np.where(active, np.where(sat[k], run + dt, 0.0), run)
            worst = np.maximum(worst, run)
        return valid & (worst <= max_saturation_s + 1e-12), run, violation

    def clearance(self, checker, points):
        """Signed clearance (N,) m of the (N, 2) ``points`` (``checker.clearance``)."""
        return checker.clearance(points)

    def others_index(self, others, n_others):
        """What the backend precomputes once per replan from the others' predictions
        ``others`` (P, Q, T, 2), ``n_others`` (P,) for :meth:`feasible` and
        :meth:`tail_shortfall` (their ``index``): nothing here, the compiled backend's
        broad-phase boxes."""
        return None

    def tail_shortfall(self, pos, step, owner, others, n_others, sep_floor, index=None):
        """(B,) largest shortfall (m) below ``sep_floor`` of vehicles holding ``pos`` (B, 2)
        from rollout step ``step`` (B,) on (and always at the last step) against the other
        vehicles of their requests ``owner`` (B,); ``others`` has at least one vehicle."""
        q_max, t_len = others.shape[1], others.shape[2]
        o = others[owner]  # (B, Q, T, 2)
        d = np.linalg.norm(np.asarray(pos, dtype=float)[:, None, None, :] - o, axis=-1)
        k = np.arange(t_len)[None, None, :]
        later = (k >= np.asarray(step)[:, None, None]) | (k == t_len - 1)
        active = (np.arange(q_max)[None, :] < n_others[owner][:, None])[..., None]
        short = np.where(later & active, sep_floor[owner][..., None] - d, 0.0)
        return np.maximum(short.max(axis=(1, 2)), 0.0)

    # ---- the glue of CL-RRT's tree steps (windward.planning.tree_kernels mirrors these)

    def place_samples(self, guides, pick, noise, std, u, goal_bias, goals):
        """(P, B, 2) samples: guide points ``guides[p, pick]`` (``guides`` (P, G, 2)) plus
        ``std`` times the normals ``noise`` (P, B, 2); ``goals[p]`` where ``u < goal_bias``."""
        out = guides[np.arange(len(pick))[:, None], pick] + std * noise
        return np.where((u < goal_bias)[..., None], goals[:, None, :], out)

    def draw_samples(self, guides, rng, n_b, std, goal_bias, goals):
        """:meth:`place_samples` of ``n_b`` samples per request drawn from ``rng``: the picks
        ``rng.integers(0, G, (P, n_b))``, then the normals, then the uniforms ``u``.

        ``guides``: one (P, G, 2) array when every request has G guide points, else a list
        of (G_p, 2) arrays, whose picks and normals are drawn request by request."""
        n_req = len(guides)
        if not isinstance(guides, np.ndarray):
            out = np.empty((n_req, n_b, 2))
            for i, g in enumerate(guides):
                pick = rng.integers(0, len(g), n_b)
                out[i] = g[pick] + std * rng.standard_normal((n_b, 2))
            on_goal = rng.random((n_req, n_b)) < goal_bias
            return np.where(on_goal[..., None], goals[:, None, :], out)
        pick = rng.integers(0, guides.shape[1], (n_req, n_b))
        noise = rng.standard_normal((n_req, n_b, 2))
        u = rng.random((n_req, n_b))
        return self.place_samples(guides, pick, noise, std, u, goal_bias, goals)

    def branch_roots(self, state, node_t, sat_run, par, dt):
        """Start state (P B, 6), step ``rint(node_t / dt)`` (P B,) and saturation run (P B,)
        of the branches from the nodes ``par`` (P, B) of the padded trees."""
        rows = np.arange(len(par))[:, None]
        return (state[rows, par].reshape(-1, 6),
                np.rint(node_t[rows, par] / dt).astype(np.int64).ravel(),
                sat_run[rows, par].ravel())

    def stop_candidates(self, rest, bias, goals, node_t, count, state, ref, dt, speed,
                        accel, has_accel, k_max, others, n_others, sep_floor, index):
        """Scores (P, N) of the grown nodes (time from the root plus the time to go from
        the settled point ``rest`` (P, N, 2) + ``bias`` (P, 2) to ``goals`` (P, 2); inf where
        the vehicle held at the node falls short of the separation floor) and the ``k_max``
        best per tree: request, node, state, reference point, step."""
        n_req, cap = node_t.shape
        grown = np.arange(cap)[None, :] < count[:, None]
        grown[:, 0] = False  # the root is no plan
        owners, nodes = np.nonzero(grown)
        if others.shape[1] == 0 or len(owners) == 0:
            tails = np.zeros(len(owners))
        else:
            tails = self.tail_shortfall(state[owners, nodes, :2],
                                        np.rint(node_t[owners, nodes] / dt), owners, others,
                                        n_others, sep_floor, index)
        d = np.linalg.norm(rest[owners, nodes] + bias[owners] - goals[owners], axis=1)
        ttg = time_to_go(d, speed, accel if has_accel else None)
        score = np.full((n_req, cap), np.inf)
        score[owners, nodes] = np.where(tails > 0, np.inf, node_t[owners, nodes] + ttg)
        best_k = np.argsort(score, axis=1, kind="stable")[:, :k_max]  # (P, K)
        finite = np.isfinite(np.take_along_axis(score, best_k, axis=1))
        req, slot = np.nonzero(finite)  # request-major, score order within a request
        node = best_k[req, slot]
        return (score, req, node, state[req, node], ref[req, node],
                np.rint(node_t[req, node] / dt).astype(np.int64))

    def first_stops(self, req, node, ok, xs, best, stops) -> None:
        """Into ``best`` (P,) (-1: none yet) and ``stops`` (P, K, 6), in place: the first
        candidate ``j`` of each request ``req[j]`` (request-major, score order) whose stop
        is safe (``ok[j]``): its node ``node[j]`` and braking states ``xs[1:, j]``."""
        for j in range(len(req)):
            i = int(req[j])
            if ok[j] and best[i] < 0:
                best[i] = node[j]
                stops[i] = xs[1:, j]

    def brake(self, prop, checker, x_end, ref_end, t0, owner, limits, rng, n_brake,
              max_saturation_s, unsafe_penalty):
        """Brake to hover at ``ref_end`` (B, 2) from the states ``x_end`` (B, 6) reached at
        rollout step ``t0`` (B,) of the requests ``owner`` (B,) (``CLRRT._brake``): the
        rollout (``n_brake`` + 1, B, 6), safe (B,), the violation of :meth:`feasible` and
        the :meth:`tail_shortfall` of the held end (both (B,)).

        Safe: out of collision, the clearance and separation floors of ``limits`` kept and,
        held at the end, apart from the others by ``limits.sep_floor``; the pitch and
        saturation limits are a planning comfort, not safety, and do not apply."""
        n = np.full(len(x_end), n_brake, dtype=np.int64)
        xs, sat = self.rollout(prop, x_end, ref_end, np.zeros_like(ref_end), n, rng)
        floor = np.ascontiguousarray(limits.clear_floor[owner], dtype=float)
        no_run = np.zeros(len(x_end))  # the violation ignores the saturation run
        _, _, violation = self.feasible(xs, sat, n, no_run, prop.dt, checker,
                                        max_saturation_s, floor, t0, owner, limits.others,
                                        limits.n_others, limits.sep_floor, unsafe_penalty,
                                        limits.index)
        tail = np.zeros(len(x_end))
        if limits.others.shape[1]:
            tail = self.tail_shortfall(xs[-1, :, :2], t0 + n, owner, limits.others,
                                       limits.n_others, limits.sep_floor, limits.index)
        safe = (violation <= 0) & (tail <= 0)
        # clearance >= a floor > 0 already keeps out of collision; check the others
        check = safe & (floor <= 0)
        if check.any():
            safe[check] = ~checker.collides(xs[1:, check, :2]).any(axis=0)
        return xs, safe, violation, tail

    def choose(self, prop, checker, rest, bias, goals, trees, limits, rng, speed, accel,
               k_max, n_brake, max_saturation_s, unsafe_penalty):
        """CL-RRT's step 4 (``CLRRT._choose``): the :meth:`stop_candidates` of the padded
        ``trees`` (those of :meth:`append`; ``rest`` (P, N, 2) their nodes' settled
        points, ``accel`` None: no acceleration limit), their :meth:`brake` in one rollout
        and the :meth:`first_stops`. Returns the chosen node of every request (P,) (-1:
        none), the braking states (P, ``n_brake``, 6) of the chosen ones and the (P, N)
        node scores (inf: not a candidate)."""
        ref, state, node_t, _, _, _, _, count = trees
        dt = prop.dt
        score, req, node, x_end, ref_end, t0 = self.stop_candidates(
            rest, bias, goals, node_t, count, state, ref, dt, speed,
            0.0 if accel is None else accel, accel is not None, k_max, limits.others,
            limits.n_others, limits.sep_floor, limits.index)
        best = np.full(len(node_t), -1, dtype=np.int64)
        stops = np.zeros((len(node_t), n_brake, 6))
        if len(req):
            xs, ok, _, _ = self.brake(prop, checker, x_end, ref_end, t0, req, limits, rng,
                                      n_brake, max_saturation_s, unsafe_penalty)
            self.first_stops(req, node, ok, xs, best, stops)
        return best, stops, score

    def plan_chains(self, parent, node_t, steps, paths, state, best, stops, dt):
        """Chains root to ``best[p]`` (skipped where < 0) concatenated with offsets (P + 1,),
        and the predicted times and states along them (edges' own steps, then the braking
        tail ``stops[p]`` (K, 6)) concatenated with offsets (P + 1,)."""
        chains, pts, pxs = [], [], []
        for i, b in enumerate(best):
            if b < 0:
                chains.append(np.zeros(0, dtype=np.int64))
                pts.append(np.zeros(0))
                pxs.append(np.zeros((0, 6)))
                continue
            chain = [int(b)]
            while chain[-1] != 0:
                chain.append(int(parent[i, chain[-1]]))
            chain = np.asarray(chain[::-1], dtype=np.int64)
            pt_parts = [np.zeros(1)]
            px_parts = [state[i, :1]]
            for c in chain[1:]:
                k = steps[i, c]
                pt_parts.append(node_t[i, parent[i, c]] + dt * np.arange(1, k + 1))
                px_parts.append(paths[i, c, 1 : k + 1])
            pt_parts.append(node_t[i, b] + dt * np.arange(1, len(stops[i]) + 1))
            px_parts.append(stops[i])
            chains.append(chain)
            pts.append(np.concatenate(pt_parts))
            pxs.append(np.concatenate(px_parts))
        off = np.r_[0, np.cumsum([len(c) for c in chains])]
        pred_off = np.r_[0, np.cumsum([len(t) for t in pts])]
        return np.concatenate(chains), off, np.concatenate(pts), np.concatenate(pxs), pred_off


class NumbaBackend(NumpyBackend):
    """The compiled kernels of :mod:`windward.planning.kernels` (the rollout falls back to
    the reference for a sampler the kernel cannot transcribe)."""

    name = "numba"

    @staticmethod
    def _sampler_args(prop):
        """(lo, hi, mean, cov, origin, cell, aware) of ``prop``'s compiled sampler (its
        ``compiled_belief`` not None) for :func:`rollout_soa`: the clip box and the
        belief's arrays as they are now."""
        aware, belief = prop.compiled_belief
        lo = np.array([prop.bounds[0], prop.bounds[2]])
        hi = np.array([prop.bounds[1], prop.bounds[3]])
        if not aware:
            return lo, hi, np.zeros((1, 1, 2)), np.zeros((1, 1, 2, 2)), lo, 1.0, False
        return (lo, hi, np.ascontiguousarray(belief.mean, dtype=float),
                np.ascontiguousarray(belief.cov, dtype=float),
                np.asarray(belief.grid.origin, dtype=float), float(belief.grid.cell_size),
                True)

    def rollout(self, prop, x0, ref_start, ref_vel, n_steps, rng):
        if prop.compiled_belief is None:
            return super().rollout(prop, x0, ref_start, ref_vel, n_steps, rng)
        lo, hi, mean, cov, origin, cell, aware = self._sampler_args(prop)
        # the kernel draws the normals from rng itself, in the reference's order
        return rollout_soa(
            prop.params_array, np.ascontiguousarray(x0, dtype=float),
            np.ascontiguousarray(ref_start, dtype=float),
            np.ascontiguousarray(ref_vel, dtype=float),
            np.ascontiguousarray(n_steps, dtype=np.int64), float(prop.dt), lo, hi,
            tree_kernels.rng_handle(rng), mean, cov, origin, cell, aware,
        )

    def grow(self, prop, checker, trees, guides, goals, limits, rng, expansions, batch_size,
             std, goal_bias, max_len, step_len, max_steps, max_saturation_s,
             deadline=None) -> int:
        # a deadline read between rounds (no clock in compiled code), a sampler of its own
        # or ragged guides: the reference's rounds over the compiled steps
        if (deadline is not None or prop.compiled_belief is None
                or not isinstance(guides, np.ndarray)):
            return super().grow(prop, checker, trees, guides, goals, limits, rng, expansions,
                                batch_size, std, goal_bias, max_len, step_len, max_steps,
                                max_saturation_s, deadline)
        return tree_kernels.grow(
            guides, np.ascontiguousarray(goals, dtype=float), int(expansions), int(batch_size),
            float(std), float(goal_bias), float(max_len), float(step_len), int(max_steps),
            *self._rollout_args(prop, rng),
            *self._check_args(checker, limits, max_saturation_s), *trees)

    def _rollout_args(self, prop, rng):
        """The arguments ``params`` .. ``aware`` of the compiled rounds, brakes and choice
        (:func:`windward.planning.tree_kernels.grow`)."""
        lo, hi, mean, cov, origin, cell_size, aware = self._sampler_args(prop)
        return (prop.params_array, float(prop.dt), lo, hi, tree_kernels.rng_handle(rng), mean,
                cov, origin, cell_size, aware)

    def _check_args(self, checker, limits, max_saturation_s):
        """The arguments ``bounds`` .. ``cell`` of the compiled rounds, brakes and choice:
        the feasibility test's (``checker``, the request floors of ``limits``)."""
        bounds, obstacles = checker.packed
        index = limits.index
        if index is None:
            index = self.others_index(limits.others, limits.n_others)
        cells, counts, cell = obstacle_index(checker)
        return (bounds, obstacles, float(checker.radius_m), float(checker.max_pitch_rad),
                float(max_saturation_s), np.ascontiguousarray(limits.clear_floor, dtype=float),
                limits.others, limits.n_others,
                np.ascontiguousarray(limits.sep_floor, dtype=float), index, cells, counts,
                cell)

    def brake(self, prop, checker, x_end, ref_end, t0, owner, limits, rng, n_brake,
              max_saturation_s, unsafe_penalty):
        if prop.compiled_belief is None:
            return super().brake(prop, checker, x_end, ref_end, t0, owner, limits, rng,
                                 n_brake, max_saturation_s, unsafe_penalty)
        return tree_kernels.brake(
            np.ascontiguousarray(x_end, dtype=float), np.ascontiguousarray(ref_end, dtype=float),
            np.ascontiguousarray(t0, dtype=np.int64), np.ascontiguousarray(owner, dtype=np.int64),
            int(n_brake), *self._rollout_args(prop, rng),
            *self._check_args(checker, limits, max_saturation_s), float(unsafe_penalty))

    def choose(self, prop, checker, rest, bias, goals, trees, limits, rng, speed, accel,
               k_max, n_brake, max_saturation_s, unsafe_penalty):
        if prop.compiled_belief is None:
            return super().choose(prop, checker, rest, bias, goals, trees, limits, rng, speed,
                                  accel, k_max, n_brake, max_saturation_s, unsafe_penalty)
        ref, state, node_t, _, _, _, _, count = trees
        return tree_kernels.choose(
            np.ascontiguousarray(rest, dtype=float), np.ascontiguousarray(bias, dtype=float),
            np.ascontiguousarray(goals, dtype=float), node_t, count, state, ref, float(speed),
            0.0 if accel is None else float(accel), accel is not None,
            int(k_max), int(n_brake), *self._rollout_args(prop, rng),
            *self._check_args(checker, limits, max_saturation_s), float(unsafe_penalty))

    def steer(self, ref, count, samples, max_len, step_len, dt, max_steps):
        return kernels.steer_branches(ref, count, samples, max_len, step_len, float(dt),
                                      max_steps)

    def append(self, valid, run, par, start, vel, n_steps, xs, dt, trees) -> None:
        kernels.append_branches(valid, run, par, start, vel, n_steps, xs, float(dt), *trees)

    def clearance(self, checker, points):
        bounds, obstacles = checker.packed
        return kernels.clearance(bounds, obstacles, float(checker.radius_m),
                                 np.ascontiguousarray(points, dtype=float))

    def others_index(self, others, n_others):
        return kernels.others_boxes(others, n_others, kernels.BOX_STEPS)

    def feasible(self, xs, sat, n_steps, run0, dt, checker, max_saturation_s, floor, t0_step,
                 owner, others, n_others, sep_floor, unsafe_penalty, index=None):
        bounds, obstacles = checker.packed
        if index is None:
            index = self.others_index(others, n_others)
        cells, counts, cell = obstacle_index(checker)
        return kernels.branch_feasibility(
            xs, sat, np.ascontiguousarray(n_steps, dtype=np.int64),
            np.ascontiguousarray(run0, dtype=float), float(dt), bounds, obstacles,
            float(checker.radius_m), float(checker.max_pitch_rad), float(max_saturation_s),
            floor, np.ascontiguousarray(t0_step, dtype=np.int64), owner, others, n_others,
            sep_floor, float(unsafe_penalty), index, cells, counts, cell,
        )

    def tail_shortfall(self, pos, step, owner, others, n_others, sep_floor, index=None):
        if index is None:
            index = self.others_index(others, n_others)
        return kernels.tail_shortfall(
            np.ascontiguousarray(pos, dtype=float), np.ascontiguousarray(step, dtype=np.int64),
            owner, others, n_others, np.ascontiguousarray(sep_floor, dtype=float), index)

    def place_samples(self, guides, pick, noise, std, u, goal_bias, goals):
        return tree_kernels.place_samples(guides, pick, noise, float(std), u, float(goal_bias),
                                          goals)

    def draw_samples(self, guides, rng, n_b, std, goal_bias, goals):
        if not isinstance(guides, np.ndarray):
            return super().draw_samples(guides, rng, n_b, std, goal_bias, goals)
        return tree_kernels.draw_samples(guides, tree_kernels.rng_handle(rng), int(n_b),
                                         float(std), float(goal_bias), goals)

    def branch_roots(self, state, node_t, sat_run, par, dt):
        return tree_kernels.branch_roots(state, node_t, sat_run, par, float(dt))

    def stop_candidates(self, rest, bias, goals, node_t, count, state, ref, dt, speed,
                        accel, has_accel, k_max, others, n_others, sep_floor, index):
        if index is None:
            index = self.others_index(others, n_others)
        return tree_kernels.stop_candidates(
            np.ascontiguousarray(rest, dtype=float), np.ascontiguousarray(bias, dtype=float),
            np.ascontiguousarray(goals, dtype=float), node_t, count, state, ref, float(dt),
            float(speed), float(accel), bool(has_accel), int(k_max), others,
            n_others, np.ascontiguousarray(sep_floor, dtype=float), index)

    def first_stops(self, req, node, ok, xs, best, stops) -> None:
        tree_kernels.first_stops(np.ascontiguousarray(req, dtype=np.int64),
                                 np.ascontiguousarray(node, dtype=np.int64),
                                 np.ascontiguousarray(ok, dtype=np.bool_), xs, best, stops)

    def plan_chains(self, parent, node_t, steps, paths, state, best, stops, dt):
        return tree_kernels.plan_chains(parent, node_t, steps, paths, state,
                                        np.ascontiguousarray(best, dtype=np.int64),
                                        np.ascontiguousarray(stops, dtype=float), float(dt))


#: Cells of the obstacle broad phase per checker (id -> (checker, cells, counts, cell m)).
_CELLS: dict = {}
#: At most this many cells in the grid of :func:`obstacle_index` (finer: no more than 0.25 m).
MAX_CELLS = 4096


def obstacle_index(checker):
    """:func:`windward.planning.kernels.obstacle_cells` of ``checker``, computed once (a
    checker is immutable): cells of about ``MAX_CELLS`` over its bounds, at least 0.25 m."""
    hit = _CELLS.get(id(checker))
    if hit is None or hit[0] is not checker:
        bounds, obstacles = checker.packed
        area = (bounds[1] - bounds[0]) * (bounds[3] - bounds[2])
        cell = max(0.25, float(np.sqrt(max(area, 0.0) / MAX_CELLS)))
        cells, counts = kernels.obstacle_cells(bounds, obstacles, float(checker.radius_m), cell)
        if len(_CELLS) > 16:
            _CELLS.clear()
        hit = _CELLS[id(checker)] = (checker, cells, counts, cell)
    return hit[1:]


#: The backends by name, one instance each (they hold no state).
BACKENDS = {"numpy": NumpyBackend(), "numba": NumbaBackend()}


def make_backend(name: str) -> NumpyBackend:
    """The backend ``name`` ("numba" or "numpy")."""
    if name not in BACKENDS:
        raise ValueError(f"backend must be 'numba' or 'numpy', got {name!r}")
    return BACKENDS[name]
