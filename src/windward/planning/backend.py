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
* ``feasible(...)`` and ``tail_shortfall(...)``: the safety tests of a branch.

:class:`NumpyBackend` is the vectorized reference; :class:`NumbaBackend` runs the kernels
of :mod:`windward.planning.kernels`, each an exact transcription of the reference method
of the same name here. Same generator state, same trees.
"""

from __future__ import annotations

import numpy as np

from windward.planning import kernels
from windward.planning.rollout_kernel import draw_order, rollout_soa
from windward.quadrotor import rk4_step

__all__ = ["NumpyBackend", "NumbaBackend", "make_backend", "BACKENDS"]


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
        (P, N, ...) tree arrays, updated in place; ``xs`` (S + 1, P B, 6) the rollout.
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
        steps[pi, slot] = ns
        count += valid.sum(axis=1)

    def feasible(self, xs, sat, n_steps, run0, dt, checker, max_saturation_s, floor, t0_step,
                 owner, others, n_others, sep_floor, unsafe_penalty):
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

    def tail_shortfall(self, pos, step, owner, others, n_others, sep_floor):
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


class NumbaBackend(NumpyBackend):
    """The compiled kernels of :mod:`windward.planning.kernels` (the rollout falls back to
    the reference for a sampler the kernel cannot transcribe)."""

    name = "numba"

    def rollout(self, prop, x0, ref_start, ref_vel, n_steps, rng):
        compiled = prop.compiled_belief
        if compiled is None:
            return super().rollout(prop, x0, ref_start, ref_vel, n_steps, rng)
        aware, belief = compiled
        lo = np.array([prop.bounds[0], prop.bounds[2]])
        hi = np.array([prop.bounds[1], prop.bounds[3]])
        if aware:
            mean = np.ascontiguousarray(belief.mean, dtype=float)
            cov = np.ascontiguousarray(belief.cov, dtype=float)
            origin = np.asarray(belief.grid.origin, dtype=float)
            cell = belief.grid.cell_size
        else:
            mean, cov, origin, cell = np.zeros((1, 1, 2)), np.zeros((1, 1, 2, 2)), lo, 1.0
        # the kernel draws the normals from rng itself, in the reference's order
        return rollout_soa(
            prop.params_array, np.ascontiguousarray(x0, dtype=float),
            np.ascontiguousarray(ref_start, dtype=float),
            np.ascontiguousarray(ref_vel, dtype=float),
            np.ascontiguousarray(n_steps, dtype=np.int64), float(prop.dt), lo, hi, rng, mean,
            cov, origin, float(cell), aware,
        )

    def steer(self, ref, count, samples, max_len, step_len, dt, max_steps):
        return kernels.steer_branches(ref, count, samples, max_len, step_len, float(dt),
                                      max_steps)

    def append(self, valid, run, par, start, vel, n_steps, xs, dt, trees) -> None:
        kernels.append_branches(valid, run, par, start, vel, n_steps, xs, float(dt), *trees)

    def feasible(self, xs, sat, n_steps, run0, dt, checker, max_saturation_s, floor, t0_step,
                 owner, others, n_others, sep_floor, unsafe_penalty):
        bounds, obstacles = checker.packed
        return kernels.branch_feasibility(
            xs, sat, np.ascontiguousarray(n_steps, dtype=np.int64),
            np.ascontiguousarray(run0, dtype=float), float(dt), bounds, obstacles,
            float(checker.radius_m), float(checker.max_pitch_rad), float(max_saturation_s),
            floor, np.ascontiguousarray(t0_step, dtype=np.int64), owner, others, n_others,
            sep_floor, float(unsafe_penalty),
        )

    def tail_shortfall(self, pos, step, owner, others, n_others, sep_floor):
        return kernels.tail_shortfall(
            np.ascontiguousarray(pos, dtype=float), np.ascontiguousarray(step, dtype=np.int64),
            owner, others, n_others, np.ascontiguousarray(sep_floor, dtype=float))


#: The backends by name, one instance each (they hold no state).
BACKENDS = {"numpy": NumpyBackend(), "numba": NumbaBackend()}


def make_backend(name: str) -> NumpyBackend:
    """The backend ``name`` ("numba" or "numpy")."""
    if name not in BACKENDS:
        raise ValueError(f"backend must be 'numba' or 'numpy', got {name!r}")
    return BACKENDS[name]
