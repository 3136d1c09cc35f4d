"""Closed-loop RRT local planner (Kuwata et al. 2009; the paper's Sect. 3.2, Fig. 5).

:class:`CLRRT` grows one tree per vehicle from its committed state, all vehicles in
lockstep: sample near the global trajectory ahead, steer a straight reference segment
from the nearest node, simulate the closed loop of eq. (1) along it with the disturbance
drawn from the belief (:class:`~windward.planning.propagator.ClosedLoopPropagator`), keep
the branch when it is valid and keeps the safety margins
(:class:`~windward.planning.validity.ValidityChecker`, separation from the other vehicles'
committed plans), and commit to the branch that minimizes time from the root plus time to
go from its rest point, among those that come to a safe stop. No feasible branch: a
fallback (hover or a straight escape), never an exception. :meth:`CLRRT.plan` reads top to
bottom as these steps; each step's detail is in the method that does it.

The planner is built from parts (STYLE.md, OMPL) once per mission and knows nothing of
missions; what changes between replans (the requests, the belief's sampler) is passed
to :meth:`CLRRT.plan`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from typing import NamedTuple

import numpy as np

from windward.planning.backend import time_to_go
from windward.planning.kernels import reference_point
from windward.planning.propagator import (
    ClosedLoopPropagator,
    DisturbanceSampler,
    zero_disturbance,
)
from windward.planning.validity import ValidityChecker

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
        kt, knots = self.times, self.points
        if len(kt) == 1:
            out[..., 0, :] = knots[0]
            return out
        out[..., 0, 0] = np.interp(t, kt, knots[:, 0])
        out[..., 0, 1] = np.interp(t, kt, knots[:, 1])
        slope = np.diff(knots, axis=0) / np.diff(kt)[:, None]
        piece = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 2)
        moving = (t >= kt[0]) & (t < kt[-1])
        out[..., 1, :] = np.where(moving[..., None], slope[piece], 0.0)
        return out

    def position(self, t) -> np.ndarray:
        """Reference position (..., 2) at absolute times ``t``."""
        if np.ndim(t) == 0:  # one instant (the fleet's replans): no arrays around it
            return reference_point(float(t), *self._knots)
        return self.reference(t)[..., 0, :]

    @cached_property
    def _knots(self) -> tuple[np.ndarray, np.ndarray]:
        """The knot times and points as the C-contiguous float arrays
        :func:`~windward.planning.kernels.reference_point` (``np.interp``'s C loop at one
        time, per coordinate) is compiled for."""
        return (np.ascontiguousarray(self.times, dtype=float),
                np.ascontiguousarray(self.points, dtype=float))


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
    index: object = None  # the backend's precomputed broad phase of ``others`` (others_index)


class _Roots(NamedTuple):
    """The requests' roots and goals stacked once per replan (see :meth:`CLRRT.plan`)."""

    state: np.ndarray  # (P, 6): root_state
    ref: np.ndarray  # (P, 2) m: root_ref
    goal: np.ndarray  # (P, 2) m: goal

    @classmethod
    def of(cls, requests) -> _Roots:
        return cls(np.array([r.root_state for r in requests], dtype=float),
                   np.array([r.root_ref for r in requests], dtype=float),
                   np.array([r.goal for r in requests], dtype=float))


class _Tree(NamedTuple):
    """The padded trees of one replan over (request, node) (see :meth:`CLRRT._grow`)."""

    ref: np.ndarray  # (P, N, 2) m: each node's reference point
    state: np.ndarray  # (P, N, 6): the simulated state at the node
    node_t: np.ndarray  # (P, N) s from the root
    parent: np.ndarray  # (P, N) int64, -1 for the root
    sat_run: np.ndarray  # (P, N) s: thrust-saturation run at the node
    paths: np.ndarray  # (P, N, S + 1, 6): the states along each grown node's incoming edge
    steps: np.ndarray  # (P, N) int64: valid length of each edge
    count: np.ndarray  # (P,) int64: nodes so far
    tried: np.ndarray  # (1,) int64: samples tried


def _length(dy, dz):
    """Lengths of the 2-vectors (dy, dz) (equal-shaped arrays): ``np.linalg.norm``'s numbers
    over their components (the square root of the sum of squares) without its dispatch."""
    return np.sqrt(dy * dy + dz * dz)


# --------------------------------------------------------------------------- planner


class CLRRT:
    """Closed-loop RRT over a batch of requests (one per vehicle), expanded in lockstep.

    One replan, for each request (vehicle):

    1. Root the tree at the committed state: the vehicle's state and the point of its
       committed reference at this instant.
    2. Expand in rounds of ``batch_size``, all requests at once (:meth:`_grow`): sample a
       point near the global trajectory ahead (guide points + N(0, sample_std^2), some
       samples on the local goal's steady reference: the point whose held closed loop
       settles on the goal, ``goal - D(goal) / k_p`` with D the sampler's mean, because the
       controller has no integral action), take the nearest node (by reference point),
       steer a straight reference segment from it toward the sample at the nominal speed
       (at most ``segment_s`` long) and simulate the closed loop along it, drawing the
       disturbance from the sampler at every rollout step. All branches of a round are
       one vectorized rollout.
    3. Keep a branch when it stays in bounds and out of the inflated obstacles, within
       the pitch limit, does not hold thrust at a limit longer than ``max_saturation_s``,
       keeps a safety margin and keeps apart from the other vehicles (:meth:`_feasible`):

       * clearance (distance to the obstacles and walls minus the radius) >=
         ``checker.clearance_m`` at every step, because the real vehicle deviates from the
         prediction by its tracking error. A root already closer than the margin (gusts
         pushed it there) lowers its own floor to its clearance minus ``ESCAPE_EPS_M``: a
         branch may not get closer than the root was, so a vehicle inside the margin can
         always move out (otherwise every branch would fail from its first step);
       * distance >= ``checker.separation_m`` from every other vehicle's committed
         predicted trajectory (``PlanRequest.others``, time-aligned step by step, held
         after its end), with the same relaxation when the root is already closer.
    4. The best node (:meth:`_choose`) minimizes its time from the root plus the estimated
       time to go (:meth:`time_to_go`, from rest) from where its closed loop comes to rest
       (its reference point held: ``p_d + D / k_p``,
       :meth:`ClosedLoopPropagator.settled`, plus the observed rest error
       :meth:`rest_bias`; the reference itself when disturbance-unaware) to the local goal,
       among the nodes whose branch comes to a safe stop (CL-RRT's safety condition,
       Kuwata et al.): braking to hover at the node's reference point for
       ``fallback_horizon_s`` passes step 3, and the vehicle held there keeps apart from
       the others for as long as their predictions run (the ``STOP_CANDIDATES`` best nodes
       are tried in one rollout). The root-to-node chain is the plan: a piecewise-straight
       reference and the predicted (simulated) states, braking tail included, so the
       prediction stays true after the reference ends.
    5. No feasible branch: fall back (:meth:`_fallback`; logged and counted by the
       caller), never an exception. The candidates are braking to hover at the committed
       reference point (``root_ref``: during consecutive fallbacks that is the hold point
       where the first one began, so the vehicle does not creep with the wind) and
       ``ESCAPE_DIRECTIONS`` straight escape segments from it; the candidate of least
       violation (shortfall below the clearance and separation floors; entering a real
       collision deeper than the root costs ``UNSAFE_PENALTY_M``) is flown; among equally
       safe ones the one whose end is least short of the full margins (so an escape out of
       the margin or away from a vehicle beats staying), the hover on full ties.

    The default budget is the deterministic number of expansions; an optional wall-clock
    budget stops after the round that exceeds it. The array steps run on the propagator's
    backend (``propagator.ops``, :mod:`windward.planning.backend`), chosen once when the
    propagator is built.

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
        # the one backend choice: the propagator's (a planner built without one, e.g. to
        # evaluate time_to_go, has none)
        self.ops = getattr(propagator, "ops", None)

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
        return time_to_go(np.asarray(distance, dtype=float), self.nominal_speed,
                          self.accel_mps2)

    @property
    def max_edge_steps(self) -> int:
        """Rollout steps of the longest edge (``segment_s``)."""
        return max(1, math.ceil(self.segment_s / self.propagator.dt - 1e-9))

    def plan(self, requests: Sequence[PlanRequest], rng: np.random.Generator,
             disturbance: DisturbanceSampler | None = None) -> list[LocalPlan]:
        """Replan every request; returns one :class:`LocalPlan` each (same order).

        Parameters
        ----------
        requests : sequence of PlanRequest
        rng : numpy.random.Generator
            The only source of randomness (samples and disturbance draws): same seed,
            same plans.
        disturbance : callable, optional
            The sampler of this replan (e.g. ``belief.sample``); default the propagator's.
            A sampler other than the propagator's replaces it (the propagator is rebuilt
            once per new sampler, not per call: a mission passes the same belief's).
        """
        if disturbance is not None:
            self.use_disturbance(disturbance)
        n_req = len(requests)
        if n_req == 0:
            return []
        started = time.perf_counter()
        roots = _Roots.of(requests)
        limits = self._limits(requests, roots.state)  # the floors of step 3
        goals = roots.goal
        # goal-directed samples aim at the reference that settles the closed loop on the goal,
        # corrected by the rest error a vehicle at rest near its goal shows
        bias = self.rest_bias(requests, roots)  # (P, 2)
        goal_refs = self.propagator.steady_reference(goals - bias)
        tree = self._grow(requests, roots, goal_refs, limits, rng, started)  # steps 1 to 3
        best, stops, score = self._choose(tree, goals, bias, limits, rng)  # step 4
        fallback = self._fallback([i for i in range(n_req) if best[i] < 0], limits, rng,
                                  roots)  # step 5
        chains = self.ops.plan_chains(tree.parent, tree.node_t, tree.steps, tree.paths,
                                      tree.state, best, stops, self.propagator.dt)
        return [self._local_plan(tree, i, chains, score, fallback.get(i), requests[i])
                for i in range(n_req)]

    def use_disturbance(self, disturbance: DisturbanceSampler) -> None:
        """Draw the rollouts' disturbance from ``disturbance`` from now on (the propagator is
        rebuilt only when the sampler differs from its own: bound methods of one belief
        compare equal)."""
        if disturbance != self.propagator.disturbance:
            self.propagator = replace(self.propagator, disturbance=disturbance)
            self.ops = self.propagator.ops

    def _grow(self, requests, roots: _Roots, goal_refs, limits: _Limits, rng,
              started: float) -> _Tree:
        """Steps 1 to 3: the trees rooted at the committed states, expanded in rounds."""
        n_req = len(requests)
        cap = 1 + self.expansions
        # ---- 1. the trees, padded arrays over (request, node); the paths (the largest) are
        # written as nodes are appended (ops.append), the root's here
        tree = _Tree(
            ref=np.zeros((n_req, cap, 2)), state=np.zeros((n_req, cap, 6)),
            node_t=np.zeros((n_req, cap)), parent=np.full((n_req, cap), -1, dtype=np.int64),
            sat_run=np.zeros((n_req, cap)),
            paths=np.empty((n_req, cap, self.max_edge_steps + 1, 6)),
            steps=np.zeros((n_req, cap), dtype=np.int64), count=np.ones(n_req, dtype=np.int64),
            tried=np.zeros(1, dtype=np.int64),
        )
        tree.ref[:, 0] = roots.ref
        tree.state[:, 0] = roots.state
        tree.paths[:, 0] = 0.0
        tree.paths[:, 0, 0] = roots.state
        guides = [np.asarray(r.guide, float) for r in requests]
        for g in guides:  # the compiled sampling reads guide points unchecked
            if g.ndim != 2 or g.shape[1] != 2 or len(g) == 0:
                raise ValueError(f"guide must have shape (G >= 1, 2), got {g.shape}")
        if len({len(g) for g in guides}) == 1:  # the usual case: all at once
            guides = np.ascontiguousarray(np.stack(guides))
        # ---- 2. and 3. expansions in rounds, the feasible branches appended
        budget = self.wall_clock_budget_s
        tree.tried[0] = self.ops.grow(
            self.propagator, self.checker, tree[:8], guides,
            np.ascontiguousarray(goal_refs, dtype=float), limits, rng, self.expansions,
            self.batch_size, self.sample_std_m, self.goal_bias, *self._steering,
            self.max_saturation_s, None if budget is None else started + budget)
        return tree

    def _choose(self, tree: _Tree, goals, bias, limits: _Limits, rng):
        """Step 4: the best node of every request whose branch comes to a safe stop.

        Braking to hover at its last reference point keeps the floors and, held there,
        stays apart from the others (Kuwata et al.); the ``STOP_CANDIDATES`` best nodes are
        tried at once. Returns the chosen node of every request (P,) (-1: none), the braking
        states (P, K, 6) of the chosen ones and the (P, N) node scores (inf: not a
        candidate).
        """
        # score by where the closed loop comes to rest after the safe stop (the held
        # reference's settled point), not by where the reference ends; of every slot (each
        # point on its own): only the grown nodes' are read
        rest = self.propagator.settled(tree.ref)
        return self.ops.choose(self.propagator, self.checker, rest, bias, goals, tree[:8],
                               limits, rng, self.nominal_speed, self.accel_mps2,
                               STOP_CANDIDATES, self.brake_steps, self.max_saturation_s,
                               UNSAFE_PENALTY_M)

    def _local_plan(self, tree: _Tree, i: int, chains, score, fallback,
                    request: PlanRequest) -> LocalPlan:
        """The :class:`LocalPlan` of request ``i``: its chain root to the chosen node with
        the predicted times and states (``chains`` of ``ops.plan_chains``), or the
        ``fallback`` (reference, t, x, violation)."""
        n = tree.count[i]
        tried = int(tree.tried[0])
        tree_paths = tree.paths[i, :n, :, :2]
        parent = tree.parent
        if fallback is not None:
            ref_i, pt, px, violation = fallback
            if log.isEnabledFor(logging.DEBUG):
                log.debug("CL-RRT: no feasible branch from %s; %s (violation %.3f m)",
                          np.round(request.root_state[:2], 3).tolist(),
                          "hover" if len(ref_i.times) == 1 else "escape", violation)
            return LocalPlan(ref_i, pt, px, True, np.inf, parent[i, :n].copy(), tree_paths,
                             tree.steps[i, :n].copy(), np.array([0]), tried, violation)
        flat, off, pt, px, pred_off = chains
        chain = flat[off[i] : off[i + 1]]
        rows = slice(pred_off[i], pred_off[i + 1])
        reference = PiecewiseLinearReference(tree.node_t[i, chain], tree.ref[i, chain])
        return LocalPlan(reference, pt[rows], px[rows], False, float(score[i, chain[-1]]),
                         parent[i, :n].copy(), tree_paths, tree.steps[i, :n].copy(), chain,
                         tried)

    def rest_bias(self, requests: Sequence[PlanRequest], roots: _Roots | None = None
                  ) -> np.ndarray:
        """Observed rest error (P, 2) m of each request: the planner's integral action.

        A vehicle at rest (speed < ``REST_SPEED_MPS``) within ``REST_NEAR_GOAL_M`` of its goal
        rests at ``x`` while the model predicts ``settled(root_ref)``
        (:meth:`ClosedLoopPropagator.settled`); the difference is the part of the steady
        offset D/kp the belief's mean gets wrong (typically a goal cell the vehicle never
        entered: it is still the prior, while the vehicle stops short of it in the cell it
        does observe). It is added to every predicted rest point of the request, so the goal
        reference moves upwind by it and the next rest lands on the goal (one step for a
        constant model error). Zero elsewhere and when disturbance-unaware (the ablation
        assumes D = 0 everywhere). ``roots``: the requests' stacked already.
        """
        out = np.zeros((len(requests), 2))
        if not self.propagator.aware or len(requests) == 0:
            return out
        x, root_ref, goals = _Roots.of(requests) if roots is None else roots
        off = x[:, :2] - goals
        at_rest = ((_length(x[:, 3], x[:, 4]) < REST_SPEED_MPS)
                   & (_length(off[:, 0], off[:, 1]) < REST_NEAR_GOAL_M))
        if at_rest.any():
            err = x[at_rest, :2] - self.propagator.settled(root_ref[at_rest])
            out[at_rest] = err
        return out

    @property
    def brake_steps(self) -> int:
        """Rollout steps of the braking tail of every plan (``fallback_horizon_s``)."""
        return max(1, math.ceil(self.fallback_horizon_s / self.propagator.dt - 1e-9))

    def _brake(self, x_end, ref_end, t0_step, owner, limits: _Limits, rng):
        """Brake to hover at ``ref_end`` (B, 2) from the states ``x_end`` (B, 6) reached at
        rollout step ``t0_step`` (B,) of the requests ``owner`` (B,): the rollout
        (S + 1, B, 6), safe, violation and the held end's separation shortfall
        (``ops.brake``: safe is out of collision, the clearance and separation floors kept
        and, held at its end, apart from the others; the pitch and saturation limits are a
        planning comfort, not safety, and do not apply to the stop)."""
        return self.ops.brake(self.propagator, self.checker, x_end, ref_end, t0_step, owner,
                              limits, rng, self.brake_steps, self.max_saturation_s,
                              UNSAFE_PENALTY_M)

    def _tail_shortfall(self, pos, step, owner, limits: _Limits, sep_floor) -> np.ndarray:
        """(B,) largest shortfall (m) below ``sep_floor`` (P, Q) of vehicles holding ``pos``
        (B, 2) from rollout step ``step`` (B,) on, against the other vehicles of their
        requests ``owner`` (B,) from that step to the end of ``limits.others`` (the plans
        are predicted to hold their last points: CL-RRT's branch ends and the others')."""
        if limits.others.shape[1] == 0 or len(pos) == 0:
            return np.zeros(len(pos))
        owner = np.ascontiguousarray(owner, dtype=np.int64)
        return self.ops.tail_shortfall(pos, step, owner, limits.others, limits.n_others,
                                       sep_floor, limits.index)

    @property
    def _steering(self) -> tuple[float, float, int]:
        """(max_len m, step_len m, max_steps) of the steering (``ops.steer``): a branch
        runs from its parent's reference point toward its sample at the nominal speed for
        at most ``segment_s``, in whole rollout steps of ``step_len``."""
        v = self.nominal_speed
        return v * self.segment_s, v * self.propagator.dt, self.max_edge_steps

    def _limits(self, requests, roots: np.ndarray | None = None) -> _Limits:
        """The clearance floor of every request and the other vehicles it keeps apart from
        (``roots``: their root states stacked already)."""
        n_req = len(requests)
        if roots is None:
            roots = np.array([r.root_state for r in requests], dtype=float)
        if roots.shape != (n_req, 6) or not np.isfinite(roots).all():
            raise ValueError("root_state must be finite (6,) states")
        eps = ESCAPE_EPS_M
        clear_floor = np.minimum(self.checker.clearance_m,
                                 self.ops.clearance(self.checker, roots[:, :2]) - eps)
        given = []
        for r in requests:
            o = np.zeros((0, 1, 2)) if r.others is None else np.asarray(r.others, dtype=float)
            if o.ndim != 3 or o.shape[2] != 2 or (len(o) and o.shape[1] < 1):
                raise ValueError(f"others must have shape (Q, T >= 1, 2), got {o.shape}")
            given.append(o)
        shapes = {o.shape for o in given}
        if len(shapes) == 1 and len(given[0]):  # the fleet's case: stack at once
            others = np.array(given)  # np.stack's result, built faster
            if not np.isfinite(others).all():
                raise ValueError("others must be finite")
            d0 = _length(roots[:, None, 0] - others[:, :, 0, 0],
                         roots[:, None, 1] - others[:, :, 0, 1])
            n_others = np.full(n_req, others.shape[1], dtype=np.int64)
            return _Limits(clear_floor, others, n_others,
                           np.minimum(self.checker.separation_m, d0 - eps),
                           self.ops.others_index(others, n_others))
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
        return _Limits(clear_floor, others, n_others, sep_floor,
                       self.ops.others_index(others, n_others))

    def _feasible(self, xs, sat, n_steps, run0, owner, t0_step, limits: _Limits, floor=None):
        """Per branch (B,): feasible, its thrust-saturation run at the end (s), violation (m).

        Feasible: every state of the edge's own steps 1..n_steps passes
        ``checker.valid_states`` (the root state is where the vehicle already is), keeps
        clearance >= the floor of its request ``owner`` and distance >= the separation
        floor from each other vehicle at the same instant (step ``t0_step + k`` of
        ``limits.others``), and no run of saturated steps, continuing the parent's
        ``run0``, exceeds ``max_saturation_s``. Violation: the largest shortfall below the
        floors, plus ``UNSAFE_PENALTY_M`` for entering a real collision closer than the
        floor (the fallback's ranking). ``floor``: ``limits.clear_floor[owner]`` if given.
        """
        owner = np.ascontiguousarray(owner, dtype=np.int64)
        if floor is None:
            floor = np.ascontiguousarray(limits.clear_floor[owner], dtype=float)
        return self.ops.feasible(xs, sat, n_steps, run0, self.propagator.dt, self.checker,
                                 self.max_saturation_s, floor, t0_step, owner, limits.others,
                                 limits.n_others, limits.sep_floor, UNSAFE_PENALTY_M,
                                 limits.index)

    def _fallback(self, ids, limits: _Limits, rng, roots: _Roots):
        """Fallback plans for the requests ``ids`` (of the stacked ``roots``):
        {i: (reference, t, x, violation)}.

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
        hold = roots.ref[ids]
        x0 = np.repeat(roots.state[ids], n_cand, axis=0)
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
                                                 limits, rng)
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
