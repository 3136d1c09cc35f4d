"""The closed loop CL-RRT propagates (the paper's eq. (1) driven by a sampled disturbance).

:class:`ClosedLoopPropagator` simulates branches of the tree (Sect. 3.2, Fig. 5): the
quadrotor of :mod:`windward.quadrotor` tracking straight reference segments, pushed at
every rollout step by a draw of the disturbance sampler, ``belief.sample`` (the belief's
N(mean, Sigma_D) of the cell, Sect. 2.2) or :func:`zero_disturbance` (the
disturbance-unaware ablation). It also knows where the closed loop comes to rest on a held
reference (:meth:`ClosedLoopPropagator.settled`): the controller has no integral action, so
it settles at ``p_d + D / k_p``.

The backend (numpy reference or compiled kernels, :mod:`windward.planning.backend`) is
chosen once in the constructor.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from windward.belief import DisturbanceBelief
from windward.planning import tree_kernels
from windward.planning.backend import NumpyBackend, make_backend
from windward.quadrotor import QuadrotorParams

__all__ = ["ClosedLoopPropagator", "DisturbanceSampler", "zero_disturbance"]

DisturbanceSampler = Callable[[np.ndarray, np.random.Generator], np.ndarray]


def zero_disturbance(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The disturbance-unaware sampler: zero force (..., 2) at every point."""
    return np.zeros(np.shape(points))


@dataclass(frozen=True)
class ClosedLoopPropagator:
    """Closed-loop model of eq. (1) driven by straight reference segments and sampled D.

    Parameters
    ----------
    params : QuadrotorParams
    disturbance : callable
        ``disturbance(points (B, 2), rng) -> (B, 2)`` N, e.g. ``belief.sample`` (points are
        clipped to ``bounds`` first) or :func:`zero_disturbance`.
    dt : float
        Rollout step (s), ``planning.clrrt.rollout_dt_s``.
    bounds : (y_min, y_max, z_min, z_max)
        Extent that sample points are clipped into (the belief's grid).
    backend : {"numba", "numpy"}
        Chosen once here (:func:`windward.planning.backend.make_backend`, the ``ops``
        attribute, which the CL-RRT built on this propagator uses too). ``"numba"``
        (default) runs the compiled kernel :func:`windward.planning.rollout_kernel.rollout_soa`
        when the sampler is ``belief.sample`` or :func:`zero_disturbance`; ``"numpy"`` (and
        any other sampler) the vectorized numpy reference. Both give the same result (to
        ~1e-12: the kernel's sin/cos/atan2 are within 2 ulp of libm's) from the same
        generator state: the kernel draws the standard normals the reference's
        ``belief.sample`` would draw, in the same order, and applies its ``mean + chol(cov) e``.
    """

    params: QuadrotorParams
    disturbance: DisturbanceSampler
    dt: float
    bounds: tuple[float, float, float, float]
    backend: str = "numba"
    ops: NumpyBackend = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "ops", make_backend(self.backend))

    @cached_property
    def zero(self) -> bool:
        """True when the sampler is :func:`zero_disturbance` (the rollout skips it)."""
        return self.disturbance is zero_disturbance

    @cached_property
    def compiled_belief(self):
        """(aware, belief) when the compiled kernel can stand in for the sampler, else None
        (fixed for the propagator's lifetime: the belief's arrays are read at every call)."""
        if self.backend != "numba":
            return None
        if self.disturbance is zero_disturbance:
            return False, None
        belief = getattr(self.disturbance, "__self__", None)
        if not (isinstance(belief, DisturbanceBelief)
                and getattr(self.disturbance, "__func__", None) is DisturbanceBelief.sample):
            return None
        y0, y1, z0, z1 = self.bounds
        if not belief.grid.contains(np.array([[y0, z0], [y1, z1]])).all():
            return None  # the reference raises cell_of's error for points off the grid
        return True, belief

    @cached_property
    def params_array(self) -> np.ndarray:
        """The packed parameters the kernels take (:meth:`QuadrotorParams.as_array`)."""
        return self.params.as_array()

    @cached_property
    def aware(self) -> bool:
        """True when the sampler is ``belief.sample`` (its mean is known, :meth:`mean_force`)."""
        belief = getattr(self.disturbance, "__self__", None)
        return (isinstance(belief, DisturbanceBelief)
                and getattr(self.disturbance, "__func__", None) is DisturbanceBelief.sample)

    def mean_force(self, points) -> np.ndarray:
        """Expected disturbance (..., 2) N the sampler draws at the (..., 2) points.

        ``belief.mean_at`` for ``belief.sample`` (points clipped into ``bounds``, as the
        rollout clips them), zero for :func:`zero_disturbance` or any other sampler (whose
        mean the planner does not know).
        """
        p = np.asarray(points, dtype=float)
        if not self.aware:
            return np.zeros(p.shape)
        belief = self.disturbance.__self__
        lo, hi, origin, cell, last, on_grid = self._mean_lookup
        q = np.minimum(np.maximum(p, lo), hi)
        if not on_grid:
            return belief.mean_at(q)  # raises cell_of's error for points off the grid
        # bounds within the grid: Grid.cell_of without its checks
        idx = np.minimum(((q - origin) / cell).astype(np.intp), last)
        return belief.mean[idx[..., 0], idx[..., 1]]

    @cached_property
    def _mean_lookup(self):
        """(lo, hi, grid origin, cell size, last cell index, bounds on the grid) of the
        sampler's belief, fixed for the propagator's lifetime."""
        g = self.disturbance.__self__.grid
        y0, y1, z0, z1 = self.bounds
        on_grid = bool(g.contains(np.array([[y0, z0], [y1, z1]])).all())
        return (np.array([y0, z0]), np.array([y1, z1]), np.asarray(g.origin, dtype=float),
                float(g.cell_size), np.array(g.shape, dtype=np.intp) - 1, on_grid)

    @cached_property
    def _compiled_mean(self):
        """(belief, lo, hi, origin, cell, last) for the compiled :meth:`settled` and
        :meth:`steady_reference` (:func:`windward.planning.tree_kernels.settle`, ``steady``),
        or None: the numpy backend, a sampler whose mean is not the belief's, bounds off the
        belief's grid, or a mean that is not a C-contiguous float (ny, nz, 2) array."""
        if self.backend != "numba" or not self.aware:
            return None
        lo, hi, origin, cell, last, on_grid = self._mean_lookup
        belief = self.disturbance.__self__
        m = belief.mean
        if not (on_grid and isinstance(m, np.ndarray) and m.dtype == np.float64
                and m.ndim == 3 and m.shape[2] == 2 and m.flags.c_contiguous):
            return None
        return belief, lo, hi, origin, cell, last

    def settled(self, ref_points, iterations: int = 2) -> np.ndarray:
        """Where the closed loop comes to rest holding the reference points (..., 2), m.

        At hover on a held reference p_d, eq. (1) balances ``-k_p (p - p_d) + D(p) = 0``,
        so ``p = p_d + D(p) / k_p`` with D the sampler's mean (:meth:`mean_force`): the
        steady offset of a controller without integral action, solved by fixed-point
        iteration from ``p = p_d`` (exact after one step where D is constant between p_d
        and p).

        Examples
        --------
        >>> from windward import load_scenario
        >>> from windward.sim.build import build_belief
        >>> s = load_scenario("paper", ["belief.prior.components=[{type: uniform, "
        ...                             "force_N: [2.0, 0.0]}]"])  # k_p = 4 N/m
        >>> b = build_belief(s)
        >>> prop = ClosedLoopPropagator(QuadrotorParams.from_config(s.vehicle), b.sample,
        ...                             0.05, b.grid.extent)
        >>> prop.settled(np.array([10.0, 5.0])).tolist()
        [10.5, 5.0]
        """
        p_d = np.asarray(ref_points, dtype=float)
        fast = self._compiled_mean
        if fast is not None and p_d.shape[-1:] == (2,) and np.isfinite(p_d).all():
            belief, lo, hi, origin, cell, last = fast
            return tree_kernels.settle(belief.mean, p_d.reshape(-1, 2), lo, hi, origin, cell,
                                       last, self.params.kp, iterations).reshape(p_d.shape)
        p = p_d
        for _ in range(iterations):
            p = p_d + self.mean_force(p) / self.params.kp
        return p

    def steady_reference(self, goals, iterations: int = 2) -> np.ndarray:
        """The reference points (..., 2) m whose held closed loop settles on ``goals``.

        ``p_d = goal - D(goal) / k_p`` (the inverse of :meth:`settled`), refined by
        ``iterations`` corrections of the remaining settled error ``settled(p_d) - goal``.
        With the zero sampler it is the goal itself.
        """
        goal = np.asarray(goals, dtype=float)
        fast = self._compiled_mean
        if fast is not None and goal.shape[-1:] == (2,) and np.isfinite(goal).all():
            belief, lo, hi, origin, cell, last = fast
            return tree_kernels.steady(belief.mean, goal.reshape(-1, 2), lo, hi, origin, cell,
                                       last, self.params.kp, iterations).reshape(goal.shape)
        p_d = goal - self.mean_force(goal) / self.params.kp
        for _ in range(iterations):
            p_d = p_d - (self.settled(p_d) - goal)
        return p_d

    def rollout(self, x0, ref_start, ref_vel, n_steps, rng: np.random.Generator):
        """Simulate B branches along straight references, vectorized.

        Branch b follows ``p_d(tau) = ref_start[b] + ref_vel[b] tau`` (v_d = ref_vel, a_d = 0)
        for ``n_steps[b]`` steps; after that its states repeat the end state.

        Parameters
        ----------
        x0 : (B, 6) ndarray
        ref_start, ref_vel : (B, 2) ndarray, m and m/s
        n_steps : (B,) int ndarray, >= 1
        rng : numpy.random.Generator
            Drives the disturbance sampler: one call per step k with the points of the
            branches still running (more than k steps), in the draw order of
            :func:`windward.planning.rollout_kernel.draw_order` (decreasing step count,
            ties by index): sum(n_steps) draws of (2,) in all, step-major.

        Returns
        -------
        states : (S + 1, B, 6) ndarray
            ``states[0] = x0``; ``states[k] = states[n_steps[b]]`` for k > n_steps[b].
        saturated : (S, B) bool ndarray
            Thrust at a limit at the start of each step (False after the branch's end).

        Raises
        ------
        ValueError
            If a state turns non-finite (the sampler cannot place it in a cell).
        """
        return self.ops.rollout(self, x0, ref_start, ref_vel, n_steps, rng)
