"""The simulator (paper Sect. 4): a team of vehicles flying CL-RRT references in the TRUE field.

:class:`Fleet` holds parameters only (Drake's System); :class:`FleetState` is the
changing state the caller owns (Drake's Context). :meth:`Fleet.advance` steps all n
vehicles at once by ``mission.dt_s``: every ``mission.replan_period_s`` the vehicles with a
goal replan with CL-RRT (Sect. 3.2) in one batched call, keeping
``planning.clrrt.separation_m`` from each other's committed plans; the true closed loop
(eq. (1), RK4) flies the committed references, pushed by the TRUE field; at the
measurement rate each vehicle's noisy observation of that force is fused into the shared
belief (Sect. 2.2); tracking error, collisions and fallbacks are counted. Between replans
the steps run as one compiled loop (:mod:`windward.sim.kernels`; ``backend="numpy"``: the
numpy reference, with the same draws).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np

from windward._deprecated import moved
from windward.belief import DisturbanceBelief
from windward.geometry import Grid
from windward.planning.clrrt import (
    CLRRT,
    ESCAPE_EPS_M,
    LocalPlan,
    PiecewiseLinearReference,
    PlanRequest,
    ValidityChecker,
    zero_disturbance,
)
from windward.planning.global_planner import GlobalPlanner, NoPathError
from windward.planning.trajectory import Trajectory
from windward.quadrotor import QuadrotorParams, hover_state, rk4_step
from windward.sim import kernels
from windward.sim.health import NonFiniteStateError
from windward.world import DisturbanceField

__all__ = ["Fleet", "FleetState", "ReferenceCache", "future_positions",
           "LONG_FALLBACK_S"]

log = logging.getLogger(__name__)

_GUIDE_POINTS = 12
_PROGRESS_STEP_S = 0.05
#: A vehicle in consecutive fallbacks for longer than this (s) is reported once at WARNING.
LONG_FALLBACK_S = 3.0


@dataclass(frozen=True)
class ReferenceCache:
    """Committed references of all vehicles at the half steps of steps ``k0 .. k1 - 1``.

    Attributes
    ----------
    k0, k1 : int
        First step covered and the step (a replan instant) where the cache ends.
    ref : (2 (k1 - k0) + 1, n, 3, 2) ndarray
        Reference rows (p_d, v_d, a_d) at ``t_k0 + j dt / 2``.
    pred : (2 (k1 - k0) + 1, n, 2) ndarray
        Positions the committed plans predicted at the same instants.
    """

    k0: int
    k1: int
    ref: np.ndarray
    pred: np.ndarray


class _PackedPlans:
    """Committed plans in the padded rows of the kernels that read many plans in one call
    (:func:`windward.sim.kernels.plans_rows` and its siblings): row i holds vehicle i's plan
    when it is a LocalPlan with a PiecewiseLinearReference (``vehicles``), the others are
    read by their own methods. :meth:`sync` repacks only the rows whose plan changed."""

    def __init__(self, n: int):
        self.plans: list = [None] * n  # the plan each row holds (None: none)
        self.in_rows = np.zeros(n, dtype=bool)  # row i holds its plan (read by the kernels)
        self.vehicles = np.zeros(0, dtype=np.int64)  # (A,) the packed rows, in order
        self.others: list = list(range(n))  # the rest, in order
        self.knot_t = np.zeros((n, 8))  # (n, K) s: the reference knots, row after row
        self.knot_p = np.zeros((n, 8, 2))  # (n, K, 2) m
        self.knot_len = np.zeros(n, dtype=np.int64)
        self.pred_t = np.zeros((n, 128))  # (n, M) s: the predicted states
        self.pred_x = np.zeros((n, 128, 2))  # (n, M, 2) m: their positions
        self.pred_len = np.zeros(n, dtype=np.int64)

    def sync(self, plans) -> _PackedPlans:
        """Pack the rows whose plan is not the one packed; returns self."""
        changed = False
        for i, plan in enumerate(plans):
            if plan is self.plans[i]:
                continue
            changed = True
            self.plans[i] = plan
            self.in_rows[i] = (type(plan) is LocalPlan
                               and type(plan.reference) is PiecewiseLinearReference)
            if self.in_rows[i]:
                self._put(i, plan)
        if changed:
            self.vehicles = np.flatnonzero(self.in_rows)
            self.others = np.flatnonzero(~self.in_rows).tolist()
        return self

    def _put(self, i: int, plan: LocalPlan) -> None:
        r = plan.reference
        k, m = len(r.times), len(plan.predicted_t)
        if k > self.knot_t.shape[1]:
            self.knot_t = _wider(self.knot_t, k)
            self.knot_p = _wider(self.knot_p, k)
        if m > self.pred_t.shape[1]:
            self.pred_t = _wider(self.pred_t, m)
            self.pred_x = _wider(self.pred_x, m)
        self.knot_t[i, :k] = r.times
        self.knot_p[i, :k] = r.points
        self.knot_len[i] = k
        self.pred_t[i, :m] = plan.predicted_t
        self.pred_x[i, :m] = plan.predicted_x[:, :2]
        self.pred_len[i] = m


def _wider(rows: np.ndarray, columns: int) -> np.ndarray:
    """``rows`` (n, C, ...) copied into rows of at least ``columns`` (twice as many)."""
    out = np.zeros((rows.shape[0], max(columns, 2 * rows.shape[1]), *rows.shape[2:]))
    out[:, : rows.shape[1]] = rows
    return out


def _packed(fs: FleetState) -> _PackedPlans:
    """``fs.packed_plans`` with the rows of the plans changed since synced."""
    if fs.packed_plans is None or len(fs.packed_plans.plans) != len(fs.plans):
        fs.packed_plans = _PackedPlans(len(fs.plans))
    return fs.packed_plans.sync(fs.plans)


@dataclass
class FleetState:
    """The changing state of n vehicles (owned by the caller; :class:`Fleet` mutates it).

    Attributes
    ----------
    t : float
        Simulation time (s).
    k : int
        Steps taken.
    x : (n, 6) ndarray
        True states.
    goal : (n, 2) ndarray
        Current goal of each vehicle (NaN: none, the vehicle hovers).
    global_trajectories : list of Trajectory or None
        Each vehicle's current global trajectory (for figures).
    progress_s : (n,) ndarray
        Time along its global trajectory of the point nearest the vehicle.
    plans : list of LocalPlan or None
        The committed CL-RRT plan of each vehicle (tree and chosen branch, Fig. 5).
    plan_t0 : (n,) ndarray
        When each plan was committed (s).
    hold : (n, 2) ndarray
        Hover point of vehicles without a plan.
    replan_due : (n,) bool
        Replan at the next step regardless of the period (after ``set_goal``).
    tracking_error : (n,) ndarray
        Latest |actual - predicted| position (m).
    tracking_error_sum : (n,) ndarray
        Sum of tracking errors over the steps flown with a plan (m).
    tracking_steps : (n,) int ndarray
        Steps counted in ``tracking_error_sum``.
    collisions : (n,) int ndarray
        Collision events so far (entering an inflated obstacle or leaving the bounds).
    in_collision : (n,) bool ndarray
    fallbacks : (n,) int ndarray
        CL-RRT fallbacks so far.
    replans : int
        CL-RRT calls so far.
    references : ReferenceCache or None
        The committed references evaluated from some step to the next replan instant
        (derived from ``plans`` / ``hold``; rebuilt when they change).
    packed_plans : _PackedPlans or None
        ``plans`` in the padded rows the kernels read (derived from them; a row is
        repacked when its plan changes).
    fallback_since : (n,) ndarray
        When each vehicle's current run of consecutive fallbacks began (s; NaN: none).
    fallback_warned : (n,) bool ndarray
        That run has been reported at WARNING.
    min_pair_d2 : float
        Smallest squared distance (m^2) between two vehicles after any step so far (inf
        for one vehicle or before the first step).
    """

    t: float
    k: int
    x: np.ndarray
    goal: np.ndarray
    global_trajectories: list
    progress_s: np.ndarray
    plans: list
    plan_t0: np.ndarray
    hold: np.ndarray
    replan_due: np.ndarray
    tracking_error: np.ndarray
    tracking_error_sum: np.ndarray
    tracking_steps: np.ndarray
    collisions: np.ndarray
    in_collision: np.ndarray
    fallbacks: np.ndarray
    replans: int = 0
    timing: dict = field(default_factory=lambda: {"replan_s": 0.0, "dynamics_s": 0.0})
    references: ReferenceCache | None = None
    packed_plans: _PackedPlans | None = None
    fallback_since: np.ndarray | None = None
    fallback_warned: np.ndarray | None = None
    min_pair_d2: float = np.inf

    def __post_init__(self):
        if self.fallback_since is None:
            self.fallback_since = np.full(len(self.x), np.nan)
        if self.fallback_warned is None:
            self.fallback_warned = np.zeros(len(self.x), dtype=bool)

    @property
    def n(self) -> int:
        return len(self.x)

    @property
    def mean_tracking_error(self) -> np.ndarray:
        """(n,) mean tracking error so far (m); NaN for a vehicle that never flew a plan."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.tracking_error_sum / self.tracking_steps


class Fleet:
    """Parameters of a team's execution harness: no mutable mission state.

    The planners are built once per mission and handed in (OMPL: the problem is composed,
    not rebuilt); what changes between replans, the belief, is passed to every call.
    :func:`windward.sim.build.build_fleet` builds one from a scenario.

    Parameters
    ----------
    truth_field : DisturbanceField
        The TRUE disturbance the vehicles fly in.
    local_planner : CLRRT
        The CL-RRT every replan calls (its propagator holds the vehicle parameters, its
        checker the world and margins); the belief's sampler is passed per call.
    global_planner : GlobalPlanner
        The global planner of :meth:`set_goal` (its grid is the planning / belief grid).
    dt_s, replan_period_s : float
        ``mission.dt_s`` and ``mission.replan_period_s``.
    measurement_rate_hz : float
        ``belief.measurement_rate_hz``.
    sensor_noise_std_N : float
        ``vehicle.sensor_noise_std_N``.
    horizon_s : float
        ``planning.clrrt.horizon_s``: how far ahead along the global trajectory the local
        goal lies.
    disturbance_aware : bool
        ``planning.disturbance_aware``: plan on the belief (else on zero disturbance).
    backend : {"numba", "numpy"}
        ``"numba"`` (default): the flying loop between replans runs as a compiled kernel
        (:mod:`windward.sim.kernels`, the true field evaluated exactly); ``"numpy"``: the
        vectorized numpy reference. Same generator state, same flight (to rounding).

    Examples
    --------
    >>> from windward import load_scenario
    >>> from windward.geometry import world_grid, occupancy_grid
    >>> from windward.sim.build import build_fleet
    >>> from windward.world import field_from_config
    >>> s = load_scenario("crossing", ["planning.clrrt.expansions=20"])
    >>> g = world_grid(s.world)
    >>> fleet = build_fleet(s, field_from_config(s.field), g,
    ...                     ~occupancy_grid(g, s.world.obstacles, s.vehicle.radius_m))
    >>> fs = fleet.init_state(np.array(s.team.starts))
    >>> fs.x.shape
    (1, 6)
    """

    def __init__(self, truth_field: DisturbanceField, local_planner: CLRRT,
                 global_planner: GlobalPlanner, *, dt_s: float, replan_period_s: float,
                 measurement_rate_hz: float, sensor_noise_std_N: float, horizon_s: float,
                 disturbance_aware: bool = True, backend: str = "numba"):
        if backend not in ("numba", "numpy"):
            raise ValueError(f"backend must be 'numba' or 'numpy', got {backend!r}")
        self.backend = backend
        self.truth = truth_field
        self.planner = local_planner
        self.global_planner = global_planner
        self.grid: Grid = global_planner.grid
        self.free = np.asarray(global_planner.free, dtype=bool)
        if self.free.shape != self.grid.shape:
            raise ValueError(f"free mask shape {self.free.shape} != grid shape "
                             f"{self.grid.shape}")
        self.params: QuadrotorParams = local_planner.propagator.params
        self.checker: ValidityChecker = local_planner.checker
        self.dt = float(dt_s)
        self.replan_steps = max(1, int(round(replan_period_s / dt_s)))
        self.measure_steps = max(1, int(round(1.0 / (measurement_rate_hz * dt_s))))
        self.aware = bool(disturbance_aware)
        self.sensor_std = float(sensor_noise_std_N)
        self.horizon_s = float(horizon_s)
        self.rollout_dt = local_planner.propagator.dt
        self._ahead = np.linspace(0.0, self.horizon_s, _GUIDE_POINTS)  # guide times (s)
        # the compiled loop evaluates a DisturbanceField exactly; other fields: numpy loop
        self._compiled = backend == "numba" and isinstance(truth_field, DisturbanceField)
        if self._compiled:
            self._params = self.params.as_array()
            self._field = kernels.pack_field(truth_field)
            self._bounds, self._obstacles = self.checker.packed

    # ------------------------------------------------------------------ state

    def init_state(self, starts) -> FleetState:
        """n vehicles at rest at ``starts`` (n, 2) m, t = 0, no goals (they hover)."""
        p = np.asarray(starts, dtype=float).reshape(-1, 2)
        n = len(p)
        return FleetState(
            t=0.0, k=0, x=hover_state(p), goal=np.full((n, 2), np.nan),
            global_trajectories=[None] * n, progress_s=np.zeros(n), plans=[None] * n,
            plan_t0=np.zeros(n), hold=p.copy(), replan_due=np.zeros(n, bool),
            tracking_error=np.zeros(n), tracking_error_sum=np.zeros(n),
            tracking_steps=np.zeros(n, int), collisions=np.zeros(n, int),
            in_collision=self.checker.collides(p), fallbacks=np.zeros(n, int),
        )

    def cost_map(self, belief: DisturbanceBelief) -> np.ndarray:
        """The cost map the planners use: the belief's, or zeros when disturbance-unaware."""
        return belief.cost_map() if self.aware else np.zeros(self.grid.shape)

    def set_goal(self, fs: FleetState, i: int, goal_point, belief: DisturbanceBelief) -> FleetState:
        """Give vehicle ``i`` a global trajectory from where it is to ``goal_point`` (2,) m.

        Unreachable goals are logged and leave the vehicle hovering (no goal).
        """
        return self.set_goals(fs, [i], [goal_point], belief)

    def set_goals(self, fs: FleetState, ids, goal_points, belief: DisturbanceBelief) -> FleetState:
        """:meth:`set_goal` for the vehicles ``ids`` (P,) towards ``goal_points`` (P, 2) m,
        in that order, on one cost map (what a routing event or the visits of one instant
        hand out: the belief does not change between them)."""
        ids = [int(i) for i in ids]
        goals = np.asarray(goal_points, dtype=float).reshape(len(ids), 2)
        plans = self.global_planner.plan_many(self.cost_map(belief), fs.x[ids, :2], goals)
        for i, goal, plan in zip(ids, goals, plans, strict=True):
            if isinstance(plan, NoPathError):
                log.warning("vehicle %d: no global path to %s (%s); hovering", i,
                            goal.tolist(), plan)
                self._clear_goal(fs, i)
                continue
            fs.goal[i] = goal
            fs.global_trajectories[i] = plan.trajectory
            fs.progress_s[i] = 0.0
            fs.replan_due[i] = True
        return fs

    def _clear_goal(self, fs: FleetState, i: int) -> None:
        """Vehicle ``i`` drops its goal and hovers where it is."""
        fs.goal[i] = np.nan
        fs.global_trajectories[i] = None
        fs.plans[i] = None
        fs.hold[i] = fs.x[i, :2]
        fs.references = None

    # ------------------------------------------------------------------ stepping

    def step(self, fs: FleetState, belief: DisturbanceBelief, rng_truth: np.random.Generator,
             rng_plan: np.random.Generator) -> FleetState:
        """Advance all vehicles by one ``mission.dt_s`` (see :meth:`advance`)."""
        return self.advance(fs, belief, rng_truth, rng_plan, 1)

    def advance(self, fs: FleetState, belief: DisturbanceBelief, rng_truth: np.random.Generator,
                rng_plan: np.random.Generator, n_steps: int, watch=None,
                watch_radius_m: float = 0.0, trace: np.ndarray | None = None) -> FleetState:
        """Advance all vehicles by ``n_steps`` steps of ``mission.dt_s``.

        Per step of ``mission.dt_s``, for all n vehicles at once:

        * every ``mission.replan_period_s`` each vehicle with a goal replans with CL-RRT
          (all vehicles in one batched call), rooted at its state and committed reference.
          Each keeps ``planning.clrrt.separation_m`` from the other vehicles' committed
          predicted trajectories (:func:`future_positions`): those committed before this
          replan. Then, in vehicle order (priority), a new plan that conflicts with the new
          plan of a vehicle before it is replanned once against those new plans (the others'
          of this batch being adapted in their own turn); a vehicle left without a feasible
          branch falls back (:class:`windward.planning.clrrt.CLRRT`, step 5). Fallbacks are
          logged at INFO; one WARNING when a vehicle stays in fallback longer than
          ``LONG_FALLBACK_S``;
        * the true closed loop (RK4, batched over vehicles) flies the committed reference,
          pushed by a draw of the TRUE field (``truth_field.sample``) held over the step;
        * at the measurement rate each vehicle observes that force plus sensor noise and
          the shared belief fuses it (``belief.predict`` for the elapsed time, then
          ``belief.update``, in time order);
        * tracking error = |actual position - position the committed plan predicted|;
          collisions (entering an inflated obstacle or leaving the bounds) and fallbacks
          are counted.

        Between replans the committed references are known, so they are evaluated once for
        the whole interval (:class:`ReferenceCache`) and the steps run as one compiled loop
        (:func:`windward.sim.kernels.fly_steps`; ``Fleet(..., backend="numpy")`` runs the
        numpy reference loop instead, with the same draws from the same generators).

        Same result as ``n_steps`` calls of :meth:`step` (the belief's pending prediction is
        applied before every update and at the end). Mutates and returns ``fs``; mutates
        ``belief`` (observations are fused into it).

        With ``watch`` (n, 2) m (NaN rows: none), it stops early, after the first step that
        ends with some vehicle i within ``watch_radius_m`` of ``watch[i]`` (``fs.k`` tells
        how far it got); the generators are then left exactly where that many single
        steps leave them, so a caller that stops at events (a mission's visits) flies
        the same mission as one stepping tick by tick.

        With ``trace`` (n_steps, n, 2), ``trace[j]`` receives the positions after step j of
        the steps flown (a mission's executed paths).

        Raises
        ------
        windward.sim.health.NonFiniteStateError
            If a vehicle's simulated state becomes non-finite (when and which vehicle).
        """
        remaining = int(n_steps)
        if watch is None:
            watch, r2 = np.zeros((0, 2)), 0.0
        else:
            watch = np.ascontiguousarray(watch, dtype=float).reshape(fs.n, 2)
            r2 = float(watch_radius_m) ** 2
        if trace is None:
            trace = np.empty((remaining, fs.n, 2))
        done = 0
        while remaining > 0:
            if fs.k % self.replan_steps == 0 or fs.replan_due.any():
                self._replan(fs, belief, rng_plan, due_only=fs.k % self.replan_steps != 0)
            to_next = self.replan_steps - fs.k % self.replan_steps
            chunk = min(remaining, to_next)
            flown = self._fly(fs, belief, rng_truth, chunk, watch, r2,
                              trace[done : done + chunk])
            remaining -= flown
            done += flown
            if flown < chunk:
                break
        return fs

    def _replan(self, fs: FleetState, belief, rng_plan, due_only: bool) -> None:
        started = time.perf_counter()
        has_goal = ~np.isnan(fs.goal[:, 0])
        ids = np.flatnonzero(has_goal & (fs.replan_due if due_only else True))
        fs.replan_due[:] = False
        if len(ids) == 0:
            return
        # the others' plans committed before this replan, time-aligned on the rollout step
        rdt = self.rollout_dt
        packed = _packed(fs)
        future = future_positions(fs.plans, fs.plan_t0, fs.hold, fs.t, rdt, packed)
        others = future[_others_index(ids, fs.n)]  # (P, n - 1, T, 2): each without itself
        # the root references of the packed plans in one call (the rest: _request's own)
        kept = np.flatnonzero(packed.in_rows[ids])
        roots = [None] * len(ids)
        if len(kept):
            v = ids[kept]
            points = kernels.plans_reference_points(fs.t - fs.plan_t0[v], v, packed.knot_t,
                                                    packed.knot_p, packed.knot_len)
            for a, point in zip(kept.tolist(), points, strict=True):
                roots[a] = point
        requests = [self._request(fs, i, others[a], roots[a]) for a, i in enumerate(ids)]
        if self.aware:
            belief.apply_predictions()  # the rollouts read the covariance
        planner = self.planner
        planner.use_disturbance(belief.sample if self.aware else zero_disturbance)
        plans = planner.plan(requests, rng_plan)
        # priority within the batch: a plan conflicting with an earlier vehicle's new plan
        # is replanned against the new plans (one single-vehicle call, rare)
        new_plans = list(fs.plans)
        new_t0 = fs.plan_t0.copy()
        new_t0[ids] = fs.t
        for i, plan in zip(ids, plans, strict=True):
            new_plans[i] = plan
        sep = self.checker.separation_m
        boxes = np.empty((len(ids), 4))  # (P, 4): y, z min, y, z max
        for a, i in enumerate(ids):
            kernels.plan_box(new_plans[i].predicted_x, boxes, a)
        far = _far_apart_pairs(boxes, sep)
        for a, i in enumerate(ids):
            if a == 0 or new_plans[i].fallback:
                continue
            # broad phase: only the earlier vehicles whose predicted paths' boxes come
            # within sep (all pairs in one vectorized test); the narrow phase compares paths
            near = ~far[a, :a]
            if not near.any():
                continue
            earlier = ids[:a][near]
            mine = future_positions([new_plans[i]], fs.t, fs.x[i : i + 1, :2], fs.t, rdt)[0]
            theirs = future_positions([new_plans[j] for j in earlier], new_t0[earlier],
                                      fs.hold[earlier], fs.t, rdt)
            if not _conflicts(mine, theirs, sep):
                continue
            future = future_positions(new_plans, new_t0, fs.hold, fs.t, rdt)
            retry = replace(requests[a], others=_without(future, i))
            new_plans[i] = planner.plan([retry], rng_plan)[0]
            kernels.plan_box(new_plans[i].predicted_x, boxes, a)
            far = _far_apart_pairs(boxes, sep)
            log.debug("vehicle %d at t = %.2f s: replanned after a conflict with %s", i, fs.t,
                      earlier.tolist())
        fs.references = None
        for i in ids:
            plan = new_plans[i]
            fs.plans[i] = plan
            fs.plan_t0[i] = fs.t
            if not plan.fallback:
                fs.fallback_since[i] = np.nan
                fs.fallback_warned[i] = False
                continue
            fs.fallbacks[i] += 1
            if np.isnan(fs.fallback_since[i]):
                fs.fallback_since[i] = fs.t
            log.info("vehicle %d at t = %.2f s: CL-RRT fallback (%s, violation %.3f m)", i, fs.t,
                     "hover" if len(plan.reference.times) == 1 else "escape", plan.violation)
            since = fs.fallback_since[i]
            if fs.t - since > LONG_FALLBACK_S and not fs.fallback_warned[i]:
                fs.fallback_warned[i] = True
                log.warning("vehicle %d: in CL-RRT fallback since t = %.2f s (%.1f s) at %s",
                            i, since, fs.t - since, np.round(fs.x[i, :2], 3).tolist())
        fs.replans += 1
        fs.timing["replan_s"] += time.perf_counter() - started

    def _request(self, fs: FleetState, i: int, others: np.ndarray,
                 root_ref: np.ndarray | None = None) -> PlanRequest:
        """Vehicle ``i``'s CL-RRT request (its progress along its global trajectory updated):
        the guide points ``horizon_s`` ahead, the local goal the last of them, the root
        reference its committed reference now (``PiecewiseLinearReference.position`` has
        its own compiled one-instant path; ``root_ref``: that point, found already)."""
        traj: Trajectory = fs.global_trajectories[i]
        fs.progress_s[i], guide = self._progress(traj, fs.x[i, :2], fs.progress_s[i],
                                                 self.horizon_s, self._ahead)
        if root_ref is None:
            plan = fs.plans[i]
            root_ref = (fs.x[i, :2].copy() if plan is None
                        else plan.reference.position(fs.t - fs.plan_t0[i]))
        return PlanRequest(fs.x[i].copy(), root_ref, guide[-1], guide, others)

    @staticmethod
    def _progress(traj: Trajectory, position, previous: float, horizon: float,
                  ahead: np.ndarray) -> tuple[float, np.ndarray]:
        """Time along ``traj`` of the point nearest ``position``, searched forward of
        ``previous`` within two horizons (monotone, so loops do not jump back), and the
        points of ``traj`` ``ahead`` (G,) s after it (G, 2)."""
        return traj.track(previous, min(previous + 2 * horizon, traj.duration) + 1e-9,
                          _PROGRESS_STEP_S, position, ahead)

    def _references(self, fs: FleetState, times: np.ndarray):
        """Reference rows (T, n, 3, 2) and predicted positions (T, n, 2) at absolute times
        (a CL-RRT plan's rows by :func:`windward.sim.kernels.plan_rows` on the compiled
        backend)."""
        n = fs.n
        ref = np.zeros((len(times), n, 3, 2))
        pred = np.empty((len(times), n, 2))
        rest = range(n)
        if self._compiled:  # the plans the kernels read, in one call
            packed = _packed(fs)
            v = packed.vehicles
            kernels.plans_rows(times, fs.plan_t0[v], v, packed.knot_t, packed.knot_p,
                               packed.knot_len, packed.pred_t, packed.pred_x, packed.pred_len,
                               ref, pred)
            rest = packed.others
        for i in rest:
            plan: LocalPlan | None = fs.plans[i]
            if plan is None:
                ref[:, i, 0, :] = fs.hold[i]
                pred[:, i] = fs.hold[i]
            else:
                rel = times - fs.plan_t0[i]
                ref[:, i] = plan.reference.reference(rel)
                pred[:, i] = plan.predicted_position(rel)
        return ref, pred

    def _cached_references(self, fs: FleetState, chunk: int) -> tuple[ReferenceCache, int]:
        """The reference cache covering steps ``fs.k .. fs.k + chunk - 1`` and the half-step
        row of ``fs.k`` in it; rebuilt up to the next replan instant when it does not cover
        them (after a replan or a cleared goal)."""
        c = fs.references
        if c is None or not (c.k0 <= fs.k and fs.k + chunk <= c.k1):
            k1 = fs.k + self.replan_steps - fs.k % self.replan_steps
            k1 = max(k1, fs.k + chunk)
            half = fs.t + 0.5 * self.dt * np.arange(2 * (k1 - fs.k) + 1)
            ref, pred = self._references(fs, half)
            c = fs.references = ReferenceCache(fs.k, k1, ref, pred)
        return c, 2 * (fs.k - c.k0)

    def _fly(self, fs: FleetState, belief, rng_truth, chunk: int, watch, watch_r2,
             trace) -> int:
        """Fly up to ``chunk`` steps (fewer when a vehicle reaches its ``watch`` point, see
        :meth:`advance`): true dynamics, observations into the belief, bookkeeping.
        Returns the steps flown.

        The truth generator gives, per step, the gust draw (n, 2) and, at measurement
        steps, then the sensor noise (n, 2); both loops consume it in this order.
        """
        started = time.perf_counter()
        dt = self.dt
        cache, j0 = self._cached_references(fs, chunk)
        fly = self._fly_compiled if self._compiled else self._fly_numpy
        steps, obs_points, obs_z, finite, flown = fly(fs, cache, j0, chunk, rng_truth, watch,
                                                      watch_r2, trace)
        if not finite:
            bad = np.flatnonzero(~np.isfinite(fs.x).all(axis=1))
            raise NonFiniteStateError(fs.t + flown * dt,
                                      f"vehicle state of vehicle {int(bad[0]) if len(bad) else 0}")
        # belief: predict up to each observation instant, then fuse it (time order); one
        # prediction of dt per step, so the summed prediction time is the same float
        # however the steps are chunked
        belief.fuse_steps(dt, flown, steps, obs_points, obs_z, compiled=self._compiled)
        fs.k += flown
        fs.t = fs.k * dt
        fs.timing["dynamics_s"] += time.perf_counter() - started
        return flown

    def _fly_compiled(self, fs, cache, j0, chunk, rng_truth, watch, watch_r2, trace):
        """The flying loop as one kernel call (:func:`windward.sim.kernels.fly_steps`)."""
        n = fs.n
        m = self.measure_steps
        measures = (chunk - (-fs.k) % m + m - 1) // m  # k .. k + chunk - 1 divisible by m
        before = rng_truth.bit_generator.state if len(watch) else None
        draws = rng_truth.standard_normal((chunk + measures, n, 2))
        x = np.array(fs.x, dtype=float, order="C")
        flying = np.array([p is not None for p in fs.plans])
        table, values = self._field
        in_collision = np.array(fs.in_collision, dtype=bool)
        fs.tracking_error = np.empty(n)
        steps, obs_points, obs_z, finite, flown, rows, min_d2 = kernels.fly_steps(
            self._params, x, cache.ref, cache.pred, j0, chunk, self.dt, table, values,
            draws, fs.k, m, float(self.sensor_std), self._bounds, self._obstacles,
            float(self.checker.radius_m), flying, in_collision, fs.collisions,
            fs.tracking_error_sum, fs.tracking_steps, fs.tracking_error, watch, watch_r2,
            trace,
        )
        if rows < len(draws):  # stopped early: consume only the draws those steps used
            rng_truth.bit_generator.state = before
            rng_truth.standard_normal((rows, n, 2))
        fs.x = x
        fs.in_collision = in_collision
        fs.min_pair_d2 = min(fs.min_pair_d2, min_d2)
        return steps, obs_points, obs_z, finite, flown

    def _fly_numpy(self, fs, cache, j0, chunk, rng_truth, watch, watch_r2, trace):
        """The numpy reference of the flying loop: RK4 and ``truth.sample`` per step, then
        tracking error and collisions over the steps flown."""
        n = fs.n
        x = fs.x
        ref = cache.ref
        steps, obs_points, obs_z = [], [], []
        flown = 0
        for j in range(chunk):
            d = self.truth.sample(x[:, :2], rng_truth)
            if (fs.k + j) % self.measure_steps == 0:
                steps.append(j)
                obs_points.append(x[:, :2].copy())
                obs_z.append(d + self.sensor_std * rng_truth.standard_normal((n, 2)))
            r = j0 + 2 * j
            x, _ = rk4_step(self.params, x, ref[r], ref[r + 1], ref[r + 2], d, self.dt)
            trace[j] = x[:, :2]
            flown += 1
            if n > 1:
                gap = x[:, None, :2] - x[None, :, :2]
                d2 = gap[..., 0] ** 2 + gap[..., 1] ** 2
                fs.min_pair_d2 = min(fs.min_pair_d2, float(d2[np.triu_indices(n, 1)].min()))
            w = x[: len(watch), :2] - watch
            if (w[:, 0] ** 2 + w[:, 1] ** 2 <= watch_r2).any():
                break
        chunk = flown
        after = trace[:chunk]
        fs.x = x
        # tracking error against the committed prediction, collisions
        pred = cache.pred[j0 + 2 : j0 + 2 * chunk + 1 : 2]
        err = np.linalg.norm(after - pred, axis=-1)  # (chunk, n)
        flying = np.array([p is not None for p in fs.plans])
        fs.tracking_error = err[-1]
        fs.tracking_error_sum += np.where(flying, err.sum(axis=0), 0.0)
        fs.tracking_steps += np.where(flying, chunk, 0)
        hit = self.checker.collides(after)
        entering = hit & ~np.vstack([fs.in_collision[None], hit[:-1]])
        fs.collisions += entering.sum(axis=0)
        fs.in_collision = hit[-1]
        o = len(steps)
        return (np.array(steps, dtype=np.int64), np.reshape(obs_points, (o, n, 2)),
                np.reshape(obs_z, (o, n, 2)), bool(np.all(np.isfinite(x))), flown)


def future_positions(plans, plan_t0, hold, t: float, dt: float,
                     packed: _PackedPlans | None = None) -> np.ndarray:
    """Predicted positions (n, T, 2) of n vehicles at ``t + k dt``, k = 0 .. T - 1.

    Parameters
    ----------
    plans : sequence of LocalPlan or None
        Each vehicle's committed plan (None: it hovers at its ``hold`` point).
    plan_t0 : (n,) array_like or float
        When each plan was committed (s).
    hold : (n, 2) array_like
        Hover points of the vehicles without a plan (m).
    t : float
        Now (s).
    dt : float
        Time step (s), the CL-RRT rollout step.
    packed : _PackedPlans, optional
        ``plans`` packed already (a fleet keeps its own).

    Returns
    -------
    (n, T, 2) ndarray
        T covers the longest remaining plan (at least 1); each plan holds its last
        predicted position after its end (:meth:`LocalPlan.predicted_position`).
    """
    n = len(plans)
    if packed is None:
        packed = _PackedPlans(n).sync(plans)
    t0 = np.broadcast_to(np.asarray(plan_t0, dtype=float).reshape(-1), (n,))
    hold = np.asarray(hold, dtype=float).reshape(n, 2)
    v = packed.vehicles
    rel0 = t - t0[v]  # (A,): how long ago the packed plans were committed
    # their remaining time, then the others' (in vehicle order, as one list: max's order)
    remaining = (packed.pred_t[v, packed.pred_len[v] - 1] - rel0).tolist()
    remaining += [plans[i].predicted_t[-1] - (t - float(t0[i])) for i in packed.others
                  if plans[i] is not None]
    steps = int(np.ceil(max([0.0, *remaining]) / dt - 1e-9)) + 1
    tau = dt * np.arange(steps)
    out = np.empty((n, steps, 2))
    kernels.plans_predicted_rows(rel0, tau, v, packed.pred_t, packed.pred_x, packed.pred_len,
                                 out)  # their predicted_position, compiled
    for i in packed.others:
        plan = plans[i]
        if plan is None:
            out[i] = hold[i]
        else:
            out[i] = plan.predicted_position(t - float(t0[i]) + tau)
    return out


def _others_index(ids: np.ndarray, n: int) -> np.ndarray:
    """(P, n - 1) int: row a lists the n vehicles but ``ids[a]``, in order (``rows[index]``
    stacks :func:`_without` of each id in one gather)."""
    keep = np.arange(n - 1)
    return keep[None, :] + (keep[None, :] >= np.asarray(ids)[:, None])


def _without(rows: np.ndarray, i: int) -> np.ndarray:
    """A copy of ``rows`` without row ``i`` (two slices: cheaper than a boolean mask)."""
    return np.concatenate((rows[:i], rows[i + 1:]))


def _boxes_far_apart(box: np.ndarray, others: np.ndarray, distance: float) -> np.ndarray:
    """(...) bool: the boxes ``box`` (..., 4) are more than ``distance`` from the boxes
    ``others`` (..., 4), broadcast against each other (y_min, z_min, y_max, z_max,
    :func:`windward.sim.kernels.plan_box`), so no two of their points can be closer."""
    gap = np.maximum(box[..., :2] - others[..., 2:], others[..., :2] - box[..., 2:])
    gap = np.maximum(gap, 0.0)
    return np.hypot(gap[..., 0], gap[..., 1]) > distance


def _far_apart_pairs(boxes: np.ndarray, distance: float) -> np.ndarray:
    """(P, P) bool: entry (a, b) is :func:`_boxes_far_apart` of box a against box b of the
    (P, 4) boxes, all pairs in one broadcast test."""
    return _boxes_far_apart(boxes[:, None], boxes[None], distance)


def _conflicts(mine: np.ndarray, theirs: np.ndarray, separation_m: float) -> bool:
    """Whether the (T, 2) predicted positions come closer to any of ``theirs`` (Q, T', 2)
    (same time grid, each held after its end) than the separation floor of the CL-RRT:
    min(separation_m, distance at k = 0 - ESCAPE_EPS_M)."""
    t_len = max(len(mine), theirs.shape[1])
    a = np.concatenate([mine, np.repeat(mine[-1:], t_len - len(mine), axis=0)])
    b = np.concatenate([theirs, np.repeat(theirs[:, -1:], t_len - theirs.shape[1], axis=1)],
                       axis=1)
    d = np.linalg.norm(a[None] - b, axis=-1)  # (Q, T)
    floor = np.minimum(separation_m, d[:, 0] - ESCAPE_EPS_M)
    return bool((d < floor[:, None]).any())


# fly_route moved to windward.sim.mission (it reads the whole scenario, as the mission does);
# forwarded by name, so this module imports nothing above it
__getattr__ = moved(__name__, "windward.sim.mission", ("fly_route",))
