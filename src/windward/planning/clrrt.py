"""Closed-loop RRT local planner (Kuwata et al. 2009; the paper's Sect. 3.2, Fig. 5).

The planner is built from parts (STYLE.md, OMPL): a :class:`ClosedLoopPropagator`
(the closed loop of eq. (1) from :mod:`windward.quadrotor` plus a disturbance
sampler, ``belief.sample`` or zero), a :class:`ValidityChecker` (the world) and,
per request, a root, a local goal and guide points along the global trajectory.
It knows nothing of missions.

One replan, for each request (vehicle), reads top to bottom as:

1. Root the tree at the committed state: the vehicle's state and the point of its
   committed reference at this instant.
2. Expand in rounds of ``batch_size``, all requests at once: sample a point near
   the global trajectory ahead (guide points + N(0, sample_std^2), some samples on
   the local goal's steady reference: the point whose held closed loop settles on the
   goal, ``goal - D(goal) / kp`` with D the sampler's mean, because the controller has no
   integral action), take the nearest node (by reference point), steer a straight
   reference segment from it toward the sample at the nominal speed (at most
   ``segment_s`` long) and simulate the closed loop along it, drawing the
   disturbance from the sampler at every rollout step. All branches of a round
   are one vectorized rollout.
3. Keep a branch when it stays in bounds and out of the inflated obstacles, within
   the pitch limit, does not hold thrust at a limit longer than ``max_saturation_s``,
   keeps a safety margin and keeps apart from the other vehicles:

   * clearance (distance to the obstacles and walls minus the radius) >=
     ``checker.clearance_m`` at every step, because the real vehicle deviates from the
     prediction by its tracking error. A root already closer than the margin (gusts
     pushed it there) lowers its own floor to its clearance minus ``ESCAPE_EPS_M``: a
     branch may not get closer than the root was, so a vehicle inside the margin can
     always move out (otherwise every branch would fail from its first step);
   * distance >= ``checker.separation_m`` from every other vehicle's committed predicted
     trajectory (``PlanRequest.others``, time-aligned step by step, held after its end),
     with the same relaxation when the root is already closer.
4. The best node minimizes its time from the root plus the estimated time to go
   (:meth:`CLRRT.time_to_go`, from rest) from where its closed loop comes to rest (its
   reference point held: ``p_d + D / kp``, :meth:`ClosedLoopPropagator.settled`, plus the
   observed rest error :meth:`CLRRT.rest_bias`; the reference itself when
   disturbance-unaware) to the local goal, among the nodes whose branch comes to a safe
   stop (CL-RRT's safety condition, Kuwata et al.): braking to hover at the node's
   reference point for ``fallback_horizon_s`` passes step 3, and the vehicle held
   there keeps apart from the others for as long as their predictions run (the
   ``STOP_CANDIDATES`` best nodes are tried in one rollout). The root-to-node chain is
   the plan: a piecewise-straight reference and the predicted (simulated) states,
   braking tail included, so the prediction stays true after the reference ends.
5. No feasible branch: fall back (logged and counted by the caller), never an
   exception. The candidates are braking to hover at the committed reference point
   (``root_ref``: during consecutive fallbacks that is the hold point where the first one
   began, so the vehicle does not creep with the wind) and ``ESCAPE_DIRECTIONS`` straight
   escape segments from it; the candidate of least violation (shortfall below the
   clearance and separation floors; entering a real collision deeper than the root costs
   ``UNSAFE_PENALTY_M``) is flown; among equally safe ones the one whose end is least
   short of the full margins (so an escape out of the margin or away from a vehicle
   beats staying), the hover on full ties.

The default budget is the deterministic number of expansions; an optional wall-clock
budget stops after the round that exceeds it.

The propagator's ``backend`` selects how the steps run: ``"numba"`` (default) compiled
kernels (:mod:`windward._kernels`) for the rollout, steering, feasibility and appending;
``"numpy"`` the vectorized numpy code of this file, their reference. Same generator
state, same trees.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from windward import _kernels
from windward.belief import DisturbanceBelief
from windward.geometry import point_in_obstacle
from windward.quadrotor import QuadrotorParams, rk4_step
from windward.scenario import Rect

__all__ = [
    "ESCAPE_EPS_M",
    "ESCAPE_DIRECTIONS",
    "UNSAFE_PENALTY_M",
    "STOP_CANDIDATES",
    "REST_SPEED_MPS",
    "REST_NEAR_GOAL_M",
    "ClosedLoopPropagator",
    "ValidityChecker",
    "PlanRequest",
    "LocalPlan",
    "PiecewiseLinearReference",
    "CLRRT",
    "zero_disturbance",
]

log = logging.getLogger(__name__)

DisturbanceSampler = Callable[[np.ndarray, np.random.Generator], np.ndarray]

#: A root closer than the margin may lose at most this much clearance (m): rounding, not room.
ESCAPE_EPS_M = 1e-3
#: Straight escape segments a fallback tries besides hovering (evenly spaced headings).
ESCAPE_DIRECTIONS = 8
#: Added to a fallback candidate's violation when it enters a real collision (m).
UNSAFE_PENALTY_M = 1e3
#: Best nodes per request whose braking tail is checked in the one batched rollout.
STOP_CANDIDATES = 8
#: A root slower than this (m/s) within ``REST_NEAR_GOAL_M`` of its goal is at rest: its
#: offset from the predicted rest point corrects the model (:meth:`CLRRT.rest_bias`).
REST_SPEED_MPS = 0.2
#: Distance to the local goal (m) within which a resting vehicle's rest error is used.
REST_NEAR_GOAL_M = 1.0


def zero_disturbance(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The disturbance-unaware sampler: zero force (..., 2) at every point."""
    return np.zeros(np.shape(points))


# --------------------------------------------------------------------------- parts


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
        ``"numba"`` (default) runs the compiled kernel :func:`windward._kernels.rollout_branches`
        when the sampler is ``belief.sample`` or :func:`zero_disturbance`; ``"numpy"`` (and
        any other sampler) the vectorized numpy reference. Both give the same result from the
        same generator state: the kernel applies ``belief.sample``'s ``mean + chol(cov) e``
        to the standard normals ``e`` the reference would draw.
    """

    params: QuadrotorParams
    disturbance: DisturbanceSampler
    dt: float
    bounds: tuple[float, float, float, float]
    backend: str = "numba"

    def __post_init__(self):
        if self.backend not in ("numba", "numpy"):
            raise ValueError(f"backend must be 'numba' or 'numpy', got {self.backend!r}")

    @cached_property
    def _compiled_belief(self):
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
    def _params_array(self) -> np.ndarray:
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

    def settled(self, ref_points, iterations: int = 2) -> np.ndarray:
        """Where the closed loop comes to rest holding the reference points (..., 2), m.

        At hover on a held reference p_d, eq. (1) balances ``-kp (p - p_d) + D(p) = 0``,
        so ``p = p_d + D(p) / kp`` with D the sampler's mean (:meth:`mean_force`): the
        steady offset of a controller without integral action, solved by fixed-point
        iteration from ``p = p_d`` (exact after one step where D is constant between p_d
        and p).

        Examples
        --------
        >>> from windward import load_scenario
        >>> from windward.belief import belief_from_scenario
        >>> s = load_scenario("paper", ["belief.prior.components=[{type: uniform, "
        ...                             "force_N: [2.0, 0.0]}]"])  # kp = 4 N/m
        >>> b = belief_from_scenario(s)
        >>> prop = ClosedLoopPropagator(QuadrotorParams.from_config(s.vehicle), b.sample,
        ...                             0.05, b.grid.extent)
        >>> prop.settled(np.array([10.0, 5.0])).tolist()
        [10.5, 5.0]
        """
        p_d = np.asarray(ref_points, dtype=float)
        p = p_d
        for _ in range(iterations):
            p = p_d + self.mean_force(p) / self.params.kp
        return p

    def steady_reference(self, goals, iterations: int = 2) -> np.ndarray:
        """The reference points (..., 2) m whose held closed loop settles on ``goals``.

        ``p_d = goal - D(goal) / kp`` (the inverse of :meth:`settled`), refined by
        ``iterations`` corrections of the remaining settled error ``settled(p_d) - goal``.
        With the zero sampler it is the goal itself.
        """
        goal = np.asarray(goals, dtype=float)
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
            Drives the disturbance sampler: S = max(n_steps) draws of (B, 2), one per step.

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
        compiled = self._compiled_belief
        if compiled is None:
            return self._rollout_numpy(x0, ref_start, ref_vel, n_steps, rng)
        aware, belief = compiled
        x = np.ascontiguousarray(x0, dtype=float)
        n_steps = np.ascontiguousarray(n_steps, dtype=np.int64)
        lo = np.array([self.bounds[0], self.bounds[2]])
        hi = np.array([self.bounds[1], self.bounds[3]])
        if aware:
            e = rng.standard_normal((int(n_steps.max()), len(x), 2))
            mean = np.ascontiguousarray(belief.mean, dtype=float)
            cov = np.ascontiguousarray(belief.cov, dtype=float)
            origin = np.asarray(belief.grid.origin, dtype=float)
            cell = belief.grid.cell_size
        else:
            e, mean, cov = np.zeros((1, 1, 2)), np.zeros((1, 1, 2)), np.zeros((1, 1, 2, 2))
            origin, cell = lo, 1.0
        return _kernels.rollout_branches(
            self._params_array, x, np.ascontiguousarray(ref_start, dtype=float),
            np.ascontiguousarray(ref_vel, dtype=float), n_steps, float(self.dt), lo, hi, e,
            mean, cov, origin, float(cell), aware,
        )

    def _rollout_numpy(self, x0, ref_start, ref_vel, n_steps, rng):
        """The numpy reference of :meth:`rollout` (any sampler)."""
        x = np.asarray(x0, dtype=float)
        n_steps = np.asarray(n_steps)
        s_max = int(n_steps.max())
        dt = self.dt
        # reference at every half step, (2 S + 1, B, 3, 2)
        tau = np.arange(2 * s_max + 1)[:, None] * (0.5 * dt)
        seg_t = n_steps * dt
        on = tau <= seg_t[None, :] + 1e-12
        ref = np.zeros((len(tau), len(x), 3, 2))
        ref[:, :, 0, :] = ref_start + ref_vel * np.minimum(tau, seg_t)[..., None]
        ref[:, :, 1, :] = np.where(on[..., None], ref_vel, 0.0)
        lo = np.array([self.bounds[0], self.bounds[2]])
        hi = np.array([self.bounds[1], self.bounds[3]])
        states = np.empty((s_max + 1, *x.shape))
        saturated = np.empty((s_max, len(x)), dtype=bool)
        states[0] = x
        aware = self.disturbance is not zero_disturbance
        zero = np.zeros((len(x), 2))
        for k in range(s_max):
            d = self.disturbance(np.clip(x[:, :2], lo, hi), rng) if aware else zero
            x, saturated[k] = rk4_step(
                self.params, x, ref[2 * k], ref[2 * k + 1], ref[2 * k + 2], d, dt
            )
            states[k + 1] = x
        # a branch ends after its own steps: repeat its end state
        k_idx = np.arange(s_max + 1)[:, None]
        states = states[np.minimum(k_idx, n_steps[None, :]), np.arange(len(x))[None, :]]
        saturated &= k_idx[:-1] < n_steps[None, :]
        return states, saturated


@dataclass(frozen=True)
class ValidityChecker:
    """The world as the planner sees it: bounds, inflated obstacles, pitch limit, margins.

    Parameters
    ----------
    bounds : Rect
        Workspace bounds (m).
    obstacles : sequence of Rect
    radius_m : float
        Vehicle radius; obstacles are inflated by it.
    max_pitch_rad : float
    clearance_m : float
        Safety margin: a feasible branch keeps :meth:`clearance` >= ``clearance_m`` (unless
        its root is already closer, see :class:`CLRRT`), ``planning.clrrt.clearance_m``.
    separation_m : float
        Least distance between the centres of two vehicles' predicted trajectories,
        ``planning.clrrt.separation_m``.
    """

    bounds: Rect
    obstacles: tuple[Rect, ...]
    radius_m: float
    max_pitch_rad: float
    clearance_m: float = 0.0
    separation_m: float = 0.0

    def __post_init__(self):
        for name in ("radius_m", "clearance_m", "separation_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")

    @cached_property
    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (4,) and obstacles (K, 4), rows (y_min, y_max, z_min, z_max), for the
        compiled kernels."""
        b = self.bounds
        return (np.array([b.y_min, b.y_max, b.z_min, b.z_max], dtype=float),
                _kernels.pack_rects(self.obstacles))

    def collides(self, points) -> np.ndarray:
        """Bool (...,): the (..., 2) points lie out of bounds or within ``radius_m`` of an
        obstacle. The executor counts collisions with this same test."""
        p = np.asarray(points, dtype=float)
        b = self.bounds
        out = (p[..., 0] < b.y_min) | (p[..., 0] > b.y_max) | (p[..., 1] < b.z_min) | (
            p[..., 1] > b.z_max
        )
        return out | point_in_obstacle(p, self.obstacles, self.radius_m)

    def clearance(self, points) -> np.ndarray:
        """Signed clearance of vehicle centres: the gap between body and nearest surface.

        The least of the signed distance (negative inside) to every obstacle rectangle and
        to the walls of the bounds, minus ``radius_m``. A point with clearance < 0 near an
        obstacle is within the inflated obstacle (:meth:`collides`); the bounds count as
        walls here, whereas :meth:`collides` flags only centres outside them.

        Parameters
        ----------
        points : (..., 2) array_like
            Positions (y, z), m.

        Returns
        -------
        (...,) ndarray
            Clearance, m.

        Examples
        --------
        >>> from windward.scenario import Rect
        >>> c = ValidityChecker(Rect(y_min=0, y_max=20, z_min=0, z_max=10),
        ...                     (Rect(y_min=5, y_max=6, z_min=0, z_max=3.5),), 0.2, 0.6)
        >>> c.clearance([[5.5, 4.0], [5.5, 3.0]]).round(3).tolist()
        [0.3, -0.7]
        """
        p = np.asarray(points, dtype=float)
        y, z = p[..., 0], p[..., 1]
        b = self.bounds
        c = np.minimum(np.minimum(y - b.y_min, b.y_max - y),
                       np.minimum(z - b.z_min, b.z_max - z)) - self.radius_m
        for o in self.obstacles:
            qy = np.maximum(o.y_min - y, y - o.y_max)
            qz = np.maximum(o.z_min - z, z - o.z_max)
            oy = np.maximum(qy, 0.0)
            oz = np.maximum(qz, 0.0)
            d = np.sqrt(oy * oy + oz * oz) + np.minimum(np.maximum(qy, qz), 0.0) - self.radius_m
            c = np.minimum(c, d)
        return c

    def valid_states(self, states) -> np.ndarray:
        """Bool (...,): the (..., 6) states are collision-free and within the pitch limit."""
        s = np.asarray(states, dtype=float)
        return ~self.collides(s[..., :2]) & (np.abs(s[..., 2]) <= self.max_pitch_rad)


@dataclass(frozen=True)
class PlanRequest:
    """What one vehicle asks of a replan.

    Attributes
    ----------
    root_state : (6,) ndarray
        The vehicle's state now.
    root_ref : (2,) ndarray
        Its committed reference point now (m); the new reference starts here.
    goal : (2,) ndarray
        Local goal (m): the point of the global trajectory ``horizon_s`` ahead.
    guide : (G, 2) ndarray
        Points of the global trajectory ahead of the vehicle, around which samples fall.
    others : (Q, T, 2) ndarray, optional
        Predicted positions of Q other vehicles (their committed plans) at the times
        ``k * rollout dt`` after the replan instant, k = 0 .. T - 1; each holds its last
        position after T - 1. Branches keep ``checker.separation_m`` from them.
    """

    root_state: np.ndarray
    root_ref: np.ndarray
    goal: np.ndarray
    guide: np.ndarray
    others: np.ndarray | None = None


@dataclass(frozen=True)
class PiecewiseLinearReference:
    """A piecewise-straight reference: knots (t_k, p_k); holds the last point afterwards.

    Velocity is the slope of the current piece (zero after the end), acceleration zero:
    the reference CL-RRT commits to (straight segments at nominal speed).
    """

    times: np.ndarray
    points: np.ndarray

    def reference(self, t) -> np.ndarray:
        """Reference rows (p_d, v_d, a_d), shape (..., 3, 2), at absolute times ``t``."""
        t = np.asarray(t, dtype=float)
        out = np.zeros((*t.shape, 3, 2))
        kt, kp = self.times, self.points
        if len(kt) == 1:
            out[..., 0, :] = kp[0]
            return out
        out[..., 0, 0] = np.interp(t, kt, kp[:, 0])
        out[..., 0, 1] = np.interp(t, kt, kp[:, 1])
        slope = np.diff(kp, axis=0) / np.diff(kt)[:, None]
        piece = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 2)
        moving = (t >= kt[0]) & (t < kt[-1])
        out[..., 1, :] = np.where(moving[..., None], slope[piece], 0.0)
        return out

    def position(self, t) -> np.ndarray:
        """Reference position (..., 2) at absolute times ``t``."""
        return self.reference(t)[..., 0, :]


@dataclass(frozen=True)
class LocalPlan:
    """The outcome of one replan for one vehicle.

    Attributes
    ----------
    reference : PiecewiseLinearReference
        The committed reference, times relative to the replan instant.
    predicted_t : (M,) ndarray
        Times (s, relative) of the predicted states.
    predicted_x : (M, 6) ndarray
        The closed-loop states the planner simulated along the reference, then braking to
        hover at its last point for ``fallback_horizon_s`` (the safe stop).
    fallback : bool
        True when no feasible branch existed: the plan brakes and hovers at the committed
        reference point, or flies a straight escape (``CLRRT`` step 5).
    score : float
        Time from the root plus estimated time to the goal of the chosen node (s).
    tree_parent : (N,) int
        Parent of every node (-1 for the root).
    tree_paths : (N, S + 1, 2) ndarray
        Simulated positions along each node's incoming edge (root: its position).
    tree_steps : (N,) int
        Valid length of each edge in ``tree_paths`` (root: 0).
    chosen : (C,) int
        Node indices of the chosen branch, root first.
    expansions : int
        Samples tried.
    violation : float
        Largest shortfall (m) of the chosen plan below the clearance and separation floors
        (0 for a feasible plan; a fallback's may be > 0, see :meth:`CLRRT.plan`).
    """

    reference: PiecewiseLinearReference
    predicted_t: np.ndarray
    predicted_x: np.ndarray
    fallback: bool
    score: float
    tree_parent: np.ndarray
    tree_paths: np.ndarray
    tree_steps: np.ndarray
    chosen: np.ndarray
    expansions: int
    violation: float = 0.0

    def predicted_position(self, t) -> np.ndarray:
        """Predicted position (..., 2) at relative times ``t``; the last one after the end."""
        t = np.asarray(t, dtype=float)
        out = np.empty((*t.shape, 2))
        out[..., 0] = np.interp(t, self.predicted_t, self.predicted_x[:, 0])
        out[..., 1] = np.interp(t, self.predicted_t, self.predicted_x[:, 1])
        return out


class _Limits(NamedTuple):
    """Per-request floors of one replan (see :meth:`CLRRT._limits`)."""

    clear_floor: np.ndarray  # (P,) m: min(clearance_m, root clearance - ESCAPE_EPS_M)
    others: np.ndarray  # (P, Q, T, 2) m: other vehicles' predicted positions, padded
    n_others: np.ndarray  # (P,) int64
    sep_floor: np.ndarray  # (P, Q) m: min(separation_m, root distance - ESCAPE_EPS_M)


# --------------------------------------------------------------------------- planner


class CLRRT:
    """Closed-loop RRT over a batch of requests (one per vehicle), expanded in lockstep.

    Parameters
    ----------
    propagator : ClosedLoopPropagator
    checker : ValidityChecker
    nominal_speed : float
        Reference speed of the straight segments (m/s), ``planning.nominal_speed_mps``.
    expansions : int
        Samples per request and replan (deterministic budget).
    batch_size : int
        Samples per request simulated at once.
    sample_std_m : float
        Spread of the samples around the guide points (m).
    segment_s : float
        Longest reference segment (s at nominal speed).
    max_saturation_s : float
        Longest run of thrust at its limit in a feasible branch (s).
    goal_bias : float
        Fraction of the samples placed on the local goal's steady reference
        (:meth:`ClosedLoopPropagator.steady_reference`).
    fallback_horizon_s : float
        Length of the braking tail of every plan and of a fallback's hover (s).
    wall_clock_budget_s : float, optional
        Stop after the round that exceeds this time (not deterministic).
    accel_mps2 : float, optional
        Acceleration (m/s^2, ``planning.max_accel_mps2``) of the time-to-go estimate from a
        node's rest point to the goal (:meth:`time_to_go`); None: distance / nominal speed.
    """

    def __init__(
        self,
        propagator: ClosedLoopPropagator,
        checker: ValidityChecker,
        nominal_speed: float,
        expansions: int = 200,
        batch_size: int = 50,
        sample_std_m: float = 1.0,
        segment_s: float = 1.0,
        max_saturation_s: float = 0.5,
        goal_bias: float = 0.1,
        fallback_horizon_s: float = 1.0,
        wall_clock_budget_s: float | None = None,
        accel_mps2: float | None = None,
    ):
        if expansions < 1 or batch_size < 1:
            raise ValueError(f"expansions and batch_size must be >= 1, got {expansions}, "
                             f"{batch_size}")
        if not nominal_speed > 0:
            raise ValueError(f"nominal_speed must be > 0, got {nominal_speed}")
        self.propagator = propagator
        self.checker = checker
        self.nominal_speed = float(nominal_speed)
        self.expansions = int(expansions)
        self.batch_size = int(batch_size)
        self.sample_std_m = float(sample_std_m)
        self.segment_s = float(segment_s)
        self.max_saturation_s = float(max_saturation_s)
        self.goal_bias = float(goal_bias)
        self.fallback_horizon_s = float(fallback_horizon_s)
        self.wall_clock_budget_s = wall_clock_budget_s
        if accel_mps2 is not None and not (np.isfinite(accel_mps2) and accel_mps2 > 0):
            raise ValueError(f"accel_mps2 must be finite and > 0, got {accel_mps2}")
        self.accel_mps2 = None if accel_mps2 is None else float(accel_mps2)

    def time_to_go(self, distance) -> np.ndarray:
        """Estimated time (s) to fly ``distance`` (...,) m from rest to rest.

        With ``accel_mps2`` = a: accelerate at a to the nominal speed v, cruise, brake at a:
        ``d / v + v / a`` for ``d >= v^2 / a``, else ``2 sqrt(d / a)`` (never reaching v).
        So the last few decimetres to a goal cost what they cost a vehicle at rest, and a
        branch that comes to rest on the goal beats one that stops short of it and flies the
        rest later. Without it ``d / v``.

        Examples
        --------
        >>> planner = CLRRT(None, None, 1.0, accel_mps2=1.0)
        >>> planner.time_to_go(np.array([0.25, 1.0, 3.0])).tolist()
        [1.0, 2.0, 4.0]
        """
        d = np.asarray(distance, dtype=float)
        v = self.nominal_speed
        if self.accel_mps2 is None:
            return d / v
        a = self.accel_mps2
        return np.where(d >= v * v / a, d / v + v / a, 2.0 * np.sqrt(np.maximum(d, 0.0) / a))

    @property
    def max_edge_steps(self) -> int:
        return max(1, int(np.ceil(self.segment_s / self.propagator.dt - 1e-9)))

    def plan(self, requests: Sequence[PlanRequest], rng: np.random.Generator) -> list[LocalPlan]:
        """Replan every request; returns one :class:`LocalPlan` each (same order).

        Parameters
        ----------
        requests : sequence of PlanRequest
        rng : numpy.random.Generator
            The only source of randomness (samples and disturbance draws): same seed,
            same plans.
        """
        n_req = len(requests)
        if n_req == 0:
            return []
        started = time.perf_counter()
        limits = self._limits(requests)
        dt = self.propagator.dt
        s_edge = self.max_edge_steps
        cap = 1 + self.expansions
        # ---- 1. the trees, padded arrays over (request, node)
        ref = np.zeros((n_req, cap, 2))
        state = np.zeros((n_req, cap, 6))
        node_t = np.zeros((n_req, cap))
        parent = np.full((n_req, cap), -1, dtype=np.int64)
        sat_run = np.zeros((n_req, cap))
        paths = np.zeros((n_req, cap, s_edge + 1, 6))
        steps = np.zeros((n_req, cap), dtype=np.int64)
        count = np.ones(n_req, dtype=np.int64)
        for i, r in enumerate(requests):
            ref[i, 0] = r.root_ref
            state[i, 0] = r.root_state
            paths[i, 0, 0] = r.root_state
        goals = np.stack([np.asarray(r.goal, float) for r in requests])
        # goal-directed samples aim at the reference that settles the closed loop on the goal,
        # corrected by the rest error a vehicle at rest near its goal shows
        bias = self.rest_bias(requests)  # (P, 2)
        goal_refs = self.propagator.steady_reference(goals - bias)
        rows = np.arange(n_req)[:, None]
        tried = 0
        # ---- 2. expansions in rounds
        while tried < self.expansions:
            b = min(self.batch_size, self.expansions - tried)
            samples = self._samples(requests, goal_refs, b, rng)  # (P, B, 2)
            # nearest node (by reference point), straight segment toward the sample
            par, start, vel, n_steps = self._steer(ref, count, samples)  # (P, B, ...)
            xs, sat = self.propagator.rollout(
                state[rows, par].reshape(-1, 6), start.reshape(-1, 2), vel.reshape(-1, 2),
                n_steps.ravel(), rng,
            )
            # ---- 3. feasibility along each edge's own steps (time-aligned with the others)
            owner = np.repeat(np.arange(n_req), b)
            t0 = np.rint(node_t[rows, par] / dt).astype(np.int64).ravel()
            valid, run, _ = self._feasible(xs, sat, n_steps.ravel(), sat_run[rows, par].ravel(),
                                           owner, t0, limits)
            # ---- append feasible children
            self._append(valid.reshape(n_req, b), run.reshape(n_req, b), par, start, vel,
                         n_steps, xs, (ref, state, node_t, parent, sat_run, paths, steps, count))
            tried += b
            if (
                self.wall_clock_budget_s is not None
                and time.perf_counter() - started > self.wall_clock_budget_s
            ):
                break
        # ---- 4. best node per request: its branch must come to a safe stop (Kuwata et al.):
        # braking to hover at its last reference point keeps the floors and, held there,
        # stays apart from the others; the STOP_CANDIDATES best nodes are tried at once
        grown = np.arange(cap)[None, :] < count[:, None]
        grown[:, 0] = False  # the root is no plan
        owners, nodes = np.nonzero(grown)
        tails = self._tail_shortfall(state[owners, nodes, :2],
                                     np.rint(node_t[owners, nodes] / dt), owners, limits,
                                     limits.sep_floor)
        # score by where the closed loop comes to rest after the safe stop (the held
        # reference's settled point), not by where the reference ends
        rest = self.propagator.settled(ref[owners, nodes]) + bias[owners]
        score = np.full((n_req, cap), np.inf)
        score[owners, nodes] = np.where(
            tails > 0, np.inf,
            node_t[owners, nodes] + self.time_to_go(np.linalg.norm(rest - goals[owners],
                                                                   axis=1)))
        node_score = score
        best_k = np.argsort(score, axis=1, kind="stable")[:, :STOP_CANDIDATES]  # (P, K)
        finite = np.isfinite(np.take_along_axis(score, best_k, axis=1))
        req_idx, slot = np.nonzero(finite)  # request-major, score order within a request
        node_idx = best_k[req_idx, slot]
        chosen_node = {}
        stops = {}
        if len(req_idx):
            t0 = np.rint(node_t[req_idx, node_idx] / dt).astype(np.int64)
            xs_b, ok, _, _ = self._brake(state[req_idx, node_idx], ref[req_idx, node_idx], t0,
                                         req_idx, sat_run[req_idx, node_idx], limits, rng,
                                         limits.sep_floor)
            for j in range(len(req_idx)):  # candidates of a request in score order
                i = int(req_idx[j])
                if ok[j] and i not in chosen_node:
                    chosen_node[i] = int(node_idx[j])
                    stops[i] = xs_b[1:, j]
        # ---- 5. fallback
        plans = []
        fallback_ids = [i for i in range(n_req) if i not in chosen_node]
        fallback = self._fallback(requests, fallback_ids, limits, rng)
        for i in range(n_req):
            n = count[i]
            tree_paths = paths[i, :n, :, :2]
            if i in fallback:
                ref_i, pt, px, violation = fallback[i]
                log.debug("CL-RRT: no feasible branch from %s; %s (violation %.3f m)",
                          np.round(requests[i].root_state[:2], 3).tolist(),
                          "hover" if len(ref_i.times) == 1 else "escape", violation)
                plans.append(LocalPlan(ref_i, pt, px, True, np.inf, parent[i, :n].copy(),
                                       tree_paths, steps[i, :n].copy(), np.array([0]), tried,
                                       violation))
                continue
            best = chosen_node[i]
            chain = [best]
            while chain[-1] != 0:
                chain.append(int(parent[i, chain[-1]]))
            chain = np.asarray(chain[::-1])
            reference = PiecewiseLinearReference(node_t[i, chain].copy(), ref[i, chain].copy())
            pt_parts = [np.zeros(1)]
            px_parts = [state[i, :1]]
            for c in chain[1:]:
                k = steps[i, c]
                t0 = node_t[i, parent[i, c]]
                pt_parts.append(t0 + dt * np.arange(1, k + 1))
                px_parts.append(paths[i, c, 1 : k + 1])
            pt_parts.append(node_t[i, best] + dt * np.arange(1, len(stops[i]) + 1))
            px_parts.append(stops[i])
            score = node_score[i, best]
            plans.append(LocalPlan(reference, np.concatenate(pt_parts), np.concatenate(px_parts),
                                   False, float(score), parent[i, :n].copy(),
                                   tree_paths, steps[i, :n].copy(), chain, tried))
        return plans

    def rest_bias(self, requests: Sequence[PlanRequest]) -> np.ndarray:
        """Observed rest error (P, 2) m of each request: the planner's integral action.

        A vehicle at rest (speed < ``REST_SPEED_MPS``) within ``REST_NEAR_GOAL_M`` of its goal
        rests at ``x`` while the model predicts ``settled(root_ref)``
        (:meth:`ClosedLoopPropagator.settled`); the difference is the part of the steady
        offset D/kp the belief's mean gets wrong (typically a goal cell the vehicle never
        entered: it is still the prior, while the vehicle stops short of it in the cell it
        does observe). It is added to every predicted rest point of the request, so the goal
        reference moves upwind by it and the next rest lands on the goal (one step for a
        constant model error). Zero elsewhere and when disturbance-unaware (the ablation
        assumes D = 0 everywhere).
        """
        out = np.zeros((len(requests), 2))
        if not self.propagator.aware:
            return out
        x = np.stack([np.asarray(r.root_state, dtype=float) for r in requests])
        root_ref = np.stack([np.asarray(r.root_ref, dtype=float) for r in requests])
        goals = np.stack([np.asarray(r.goal, dtype=float) for r in requests])
        at_rest = ((np.linalg.norm(x[:, 3:5], axis=1) < REST_SPEED_MPS)
                   & (np.linalg.norm(x[:, :2] - goals, axis=1) < REST_NEAR_GOAL_M))
        if at_rest.any():
            err = x[at_rest, :2] - self.propagator.settled(root_ref[at_rest])
            out[at_rest] = err
        return out

    @property
    def brake_steps(self) -> int:
        """Rollout steps of the braking tail of every plan (``fallback_horizon_s``)."""
        return max(1, int(np.ceil(self.fallback_horizon_s / self.propagator.dt - 1e-9)))

    def _brake(self, x_end, ref_end, t0_step, owner, run0, limits: _Limits, rng, sep_floor):
        """Brake to hover at ``ref_end`` (B, 2) from the states ``x_end`` (B, 6) reached at
        rollout step ``t0_step`` (B,): the rollout (S + 1, B, 6), safe (out of collision,
        the clearance and separation floors kept and, held at its end, apart from the
        others by ``sep_floor``; the pitch and saturation limits are a planning comfort,
        not safety, and do not apply to the stop), violation and the held end's separation
        shortfall against ``sep_floor``."""
        n = np.full(len(x_end), self.brake_steps, dtype=np.int64)
        xs, sat = self.propagator.rollout(x_end, ref_end, np.zeros_like(ref_end), n, rng)
        _, _, violation = self._feasible(xs, sat, n, run0, owner, t0_step, limits)
        tail = self._tail_shortfall(xs[-1, :, :2], t0_step + n, owner, limits, sep_floor)
        safe = (violation <= 0) & (tail <= 0)
        # clearance >= a floor > 0 already keeps out of collision; check the others
        check = safe & (limits.clear_floor[owner] <= 0)
        if check.any():
            safe[check] = ~self.checker.collides(xs[1:, check, :2]).any(axis=0)
        return xs, safe, violation, tail

    def _tail_shortfall(self, pos, step, owner, limits: _Limits, sep_floor) -> np.ndarray:
        """(B,) largest shortfall (m) below ``sep_floor`` (P, Q) of vehicles holding ``pos``
        (B, 2) from rollout step ``step`` (B,) on, against the other vehicles of their
        requests ``owner`` (B,) from that step to the end of ``limits.others`` (the plans
        are predicted to hold their last points: CL-RRT's branch ends and the others')."""
        q_max = limits.others.shape[1]
        if q_max == 0 or len(pos) == 0:
            return np.zeros(len(pos))
        t_len = limits.others.shape[2]
        owner = np.ascontiguousarray(owner, dtype=np.int64)
        if self.propagator.backend == "numba":
            return _kernels.tail_shortfall(
                np.ascontiguousarray(pos, dtype=float),
                np.ascontiguousarray(step, dtype=np.int64), owner, limits.others,
                limits.n_others, np.ascontiguousarray(sep_floor, dtype=float))
        o = limits.others[owner]  # (B, Q, T, 2)
        d = np.linalg.norm(np.asarray(pos, dtype=float)[:, None, None, :] - o, axis=-1)
        k = np.arange(t_len)[None, None, :]
        later = (k >= np.asarray(step)[:, None, None]) | (k == t_len - 1)
        active = (np.arange(q_max)[None, :] < limits.n_others[owner][:, None])[..., None]
        short = np.where(later & active, sep_floor[owner][..., None] - d, 0.0)
        return np.maximum(short.max(axis=(1, 2)), 0.0)

    def _steer(self, ref, count, samples):
        """Parent, segment start, reference velocity and step count of every new branch.

        The parent is the node (among the ``count[p]`` of tree p) whose reference point is
        nearest the sample; the segment runs from that point toward the sample at the
        nominal speed for at most ``segment_s``, in whole rollout steps.

        Returns par (P, B) int, start (P, B, 2) m, vel (P, B, 2) m/s, n_steps (P, B) int.
        """
        dt = self.propagator.dt
        v = self.nominal_speed
        if self.propagator.backend == "numba":
            return _kernels.steer_branches(ref, count, samples, v * self.segment_s, v * dt,
                                           float(dt), self.max_edge_steps)
        d2 = np.sum((ref[:, None, :, :] - samples[:, :, None, :]) ** 2, axis=-1)
        d2 = np.where((np.arange(ref.shape[1]) < count[:, None])[:, None, :], d2, np.inf)
        par = np.argmin(d2, axis=2)
        start = ref[np.arange(len(ref))[:, None], par]
        delta = samples - start
        length = np.linalg.norm(delta, axis=-1)
        seg_len = np.minimum(length, v * self.segment_s)
        n_steps = np.clip(np.ceil(seg_len / (v * dt) - 1e-9).astype(int), 1, self.max_edge_steps)
        direction = np.where(length[..., None] > 1e-12, delta / np.maximum(length, 1e-12)[
            ..., None], 0.0)
        vel = direction * (seg_len / (n_steps * dt))[..., None]
        return par, start, vel, n_steps

    def _append(self, valid, run, par, start, vel, n_steps, xs, trees) -> None:
        """Append the feasible branches (``valid`` (P, B)) to the trees, in sample order.

        ``trees`` = (ref, state, node_t, parent, sat_run, paths, steps, count), the padded
        (P, N, ...) tree arrays, updated in place; ``xs`` (S + 1, P B, 6) the rollout.
        """
        dt = self.propagator.dt
        if self.propagator.backend == "numba":
            _kernels.append_branches(valid, run, par, start, vel, n_steps, xs, float(dt), *trees)
            return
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

    def _limits(self, requests) -> _Limits:
        """The clearance floor of every request and the other vehicles it keeps apart from."""
        n_req = len(requests)
        roots = np.stack([np.asarray(r.root_state, dtype=float) for r in requests])
        if roots.shape != (n_req, 6) or not np.all(np.isfinite(roots)):
            raise ValueError("root_state must be finite (6,) states")
        eps = ESCAPE_EPS_M
        clear_floor = np.minimum(self.checker.clearance_m,
                                 self.checker.clearance(roots[:, :2]) - eps)
        given = []
        for r in requests:
            o = np.zeros((0, 1, 2)) if r.others is None else np.asarray(r.others, dtype=float)
            if o.ndim != 3 or o.shape[2] != 2 or (len(o) and o.shape[1] < 1):
                raise ValueError(f"others must have shape (Q, T >= 1, 2), got {o.shape}")
            given.append(o)
        shapes = {o.shape for o in given}
        if len(shapes) == 1 and len(given[0]):  # the executor's case: stack at once
            others = np.stack(given)
            if not np.all(np.isfinite(others)):
                raise ValueError("others must be finite")
            d0 = np.linalg.norm(roots[:, None, :2] - others[:, :, 0], axis=-1)
            return _Limits(clear_floor, others, np.full(n_req, others.shape[1], dtype=np.int64),
                           np.minimum(self.checker.separation_m, d0 - eps))
        if not all(np.all(np.isfinite(o)) for o in given):
            raise ValueError("others must be finite")
        q_max = max(len(o) for o in given)
        t_max = max([o.shape[1] for o in given if len(o)] or [1])
        others = np.zeros((n_req, q_max, t_max, 2))
        sep_floor = np.zeros((n_req, q_max))
        n_others = np.zeros(n_req, dtype=np.int64)
        for i, o in enumerate(given):
            q, t = len(o), o.shape[1]
            if q == 0:
                continue
            others[i, :q, :t] = o
            others[i, :q, t:] = o[:, -1:]  # held after its end
            n_others[i] = q
            d0 = np.linalg.norm(roots[i, :2] - o[:, 0], axis=1)
            sep_floor[i, :q] = np.minimum(self.checker.separation_m, d0 - eps)
        return _Limits(clear_floor, others, n_others, sep_floor)

    def _feasible(self, xs, sat, n_steps, run0, owner, t0_step, limits: _Limits):
        """Per branch (B,): feasible, its thrust-saturation run at the end (s), violation (m).

        Feasible: every state of the edge's own steps 1..n_steps passes
        ``checker.valid_states`` (the root state is where the vehicle already is), keeps
        clearance >= the floor of its request ``owner`` and distance >= the separation
        floor from each other vehicle at the same instant (step ``t0_step + k`` of
        ``limits.others``), and no run of saturated steps, continuing the parent's
        ``run0``, exceeds ``max_saturation_s``. Violation: the largest shortfall below the
        floors, plus ``UNSAFE_PENALTY_M`` for entering a real collision closer than the
        floor (the fallback's ranking).
        """
        dt = self.propagator.dt
        owner = np.ascontiguousarray(owner, dtype=np.int64)
        floor = np.ascontiguousarray(limits.clear_floor[owner], dtype=float)
        if self.propagator.backend == "numba":
            bounds, obstacles = self.checker.packed
            return _kernels.branch_feasibility(
                xs, sat, np.ascontiguousarray(n_steps, dtype=np.int64),
                np.ascontiguousarray(run0, dtype=float), float(dt), bounds, obstacles,
                float(self.checker.radius_m), float(self.checker.max_pitch_rad),
                float(self.max_saturation_s), floor,
                np.ascontiguousarray(t0_step, dtype=np.int64), owner, limits.others,
                limits.n_others, limits.sep_floor, float(UNSAFE_PENALTY_M),
            )
        k_idx = np.arange(xs.shape[0])[:, None]
        within = (k_idx >= 1) & (k_idx <= n_steps[None, :])
        pos = xs[..., :2]
        hit = self.checker.collides(pos)
        c = self.checker.clearance(pos)
        ok = self.checker.valid_states(xs) & (c >= floor[None, :])
        deficit = floor[None, :] - c
        unsafe = (hit & (c < floor[None, :]) & within).any(axis=0)
        q_max = limits.others.shape[1]
        if q_max:
            j = np.minimum(t0_step[None, :] + k_idx, limits.others.shape[2] - 1)
            o = limits.others[owner[None, :], :, j]  # (S + 1, B, Q, 2)
            dy = pos[..., None, 0] - o[..., 0]
            dz = pos[..., None, 1] - o[..., 1]
            sep = np.sqrt(dy * dy + dz * dz)
            active = np.arange(q_max)[None, None, :] < limits.n_others[owner][None, :, None]
            sep_floor = limits.sep_floor[owner][None]
            ok &= ((sep >= sep_floor) | ~active).all(axis=-1)
            deficit = np.maximum(deficit, np.where(active, sep_floor - sep, -np.inf).max(axis=-1))
        valid = (ok | ~within).all(axis=0)
        worst_deficit = np.maximum(np.where(within, deficit, 0.0).max(axis=0), 0.0)
        violation = worst_deficit + np.where(unsafe, UNSAFE_PENALTY_M, 0.0)
        run = run0.copy()
        worst = run.copy()
        for k in range(xs.shape[0] - 1):
            active = k < n_steps
            run = np.where(active, np.where(sat[k], run + dt, 0.0), run)
            worst = np.maximum(worst, run)
        return valid & (worst <= self.max_saturation_s + 1e-12), run, violation

    def _samples(self, requests, goals, b: int, rng: np.random.Generator) -> np.ndarray:
        """(P, B, 2) sample points: guide points plus N(0, std^2); a fraction on the goal."""
        guides = [np.asarray(r.guide, float) for r in requests]
        n_req = len(requests)
        if len({len(g) for g in guides}) == 1:  # the usual case: all at once
            g = np.stack(guides)
            pick = rng.integers(0, g.shape[1], (n_req, b))
            out = g[np.arange(n_req)[:, None], pick] + self.sample_std_m * rng.standard_normal(
                (n_req, b, 2))
        else:
            out = np.empty((n_req, b, 2))
            for i, g in enumerate(guides):
                pick = rng.integers(0, len(g), b)
                out[i] = g[pick] + self.sample_std_m * rng.standard_normal((b, 2))
        on_goal = rng.random((len(requests), b)) < self.goal_bias
        out = np.where(on_goal[..., None], goals[:, None, :], out)
        return out

    def _fallback(self, requests, ids, limits: _Limits, rng):
        """Fallback plans for the requests ``ids``: {i: (reference, t, x, violation)}.

        Candidates per request, all rolled out in one call: brake and hover at its
        committed reference point ``root_ref`` (``fallback_horizon_s``), and
        ``ESCAPE_DIRECTIONS`` straight segments from that point at the nominal speed for
        ``segment_s``; each then brakes to hover at its end (:meth:`_brake`). The least
        violation wins (see :meth:`_feasible`; holding the end counts too), then the least
        shortfall of its end below the full margins (``clearance_m``; ``separation_m`` from
        the others while it holds there), so that among equally safe ways a way out of the
        margin beats staying in it; the hover on full ties. Pitch and saturation limits
        are not enforced in this emergency manoeuvre.
        """
        if not ids:
            return {}
        dt = self.propagator.dt
        v = self.nominal_speed
        n_escape = self.max_edge_steps
        n_cand = 1 + ESCAPE_DIRECTIONS
        angle = 2 * np.pi * np.arange(ESCAPE_DIRECTIONS) / ESCAPE_DIRECTIONS
        headings = np.vstack([np.zeros((1, 2)),
                              v * np.column_stack([np.cos(angle), np.sin(angle)])])
        hold = np.stack([np.asarray(requests[i].root_ref, dtype=float) for i in ids])
        x0 = np.repeat(np.stack([requests[i].root_state for i in ids]), n_cand, axis=0)
        start = np.repeat(hold, n_cand, axis=0)
        vel = np.tile(headings, (len(ids), 1))
        steps = np.tile(np.r_[1, np.full(ESCAPE_DIRECTIONS, n_escape)], len(ids))
        xs, sat = self.propagator.rollout(x0, start, vel, steps, rng)
        owner = np.repeat(np.asarray(ids, dtype=np.int64), n_cand)
        _, _, violation = self._feasible(xs, sat, steps, np.zeros(len(steps)), owner,
                                         np.zeros(len(steps), dtype=np.int64), limits)
        lanes = np.arange(len(steps))
        end_ref = start + vel * (steps * dt)[:, None]
        xs_b, _, violation_b, tail = self._brake(xs[steps, lanes], end_ref, steps, owner,
                                                 np.zeros(len(steps)), limits, rng,
                                                 limits.sep_floor)
        violation = np.maximum(np.maximum(violation, violation_b), tail)
        end = xs_b[-1, :, :2]
        full = np.full(limits.sep_floor.shape, self.checker.separation_m)
        short = (np.maximum(self.checker.clearance_m - self.checker.clearance(end), 0.0)
                 + self._tail_shortfall(end, steps + self.brake_steps, owner, limits, full))
        out = {}
        for j, i in enumerate(ids):
            rows = slice(j * n_cand, (j + 1) * n_cand)
            # least violation, then least shortfall of the end; the hover on full ties
            c = int(np.lexsort((np.arange(n_cand), short[rows], violation[rows]))[0])
            flat = j * n_cand + c
            k = int(steps[flat])
            if c == 0:
                reference = PiecewiseLinearReference(np.zeros(1), hold[j : j + 1].copy())
            else:
                reference = PiecewiseLinearReference(
                    np.array([0.0, k * dt]), np.stack([hold[j], end_ref[flat]]))
            x = np.concatenate([xs[: k + 1, flat], xs_b[1:, flat]])
            out[i] = (reference, dt * np.arange(len(x)), x, float(violation[flat]))
        return out
