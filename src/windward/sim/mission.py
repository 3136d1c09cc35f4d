"""The mission loop: the three levels of the paper's Fig. 1 wired into one simulation.

:class:`Mission` holds the parts and parameters (world, truth, navigation
graph, fleet) and no changing state; :class:`MissionState` holds all
that changes (time, vehicles, the shared belief, goals and routes, the
strategy's bookkeeping, the records), and :meth:`Mission.step` advances it by
one simulation tick (STYLE.md's Drake example). :func:`run_mission` is the
one-call entry point; :func:`fly_route` flies one vehicle along a fixed route.

Per tick: every vehicle flies its committed CL-RRT reference in the TRUE field
and observes it into the shared belief (:class:`windward.sim.fleet.Fleet`);
a vehicle within the visit radius of the next target of its route moves on to
the one after, and that is a *visit* when the vehicle was outside the radius the
tick before (re-routing a vehicle that sits inside a radius does not count it
again); when ``n'`` vehicles have reached their goals a routing event
(Sect. 3.3) re-selects goals, recomputes the edge weights from the current cost
map and the vertex weights from the current uncertainty, and re-routes every
vehicle from where it is.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from windward.belief import DisturbanceBelief
from windward.geometry import occupancy_grid, world_grid
from windward.routing import STRATEGIES, NavigationGraph, make_strategy
from windward.routing.strategies import StrategyState
from windward.scenario import Scenario
from windward.sim.build import build_belief, build_fleet
from windward.sim.fleet import FleetState
from windward.sim.health import check_finite
from windward.sim.metrics import edge_cost_error, inside_radius, mission_summary, pair_distances
from windward.sim.seeds import mission_rngs
from windward.world import field_from_config

__all__ = ["STRATEGIES", "Mission", "MissionState", "MissionResult", "run_mission", "fly_route",
           "mission_rngs"]

log = logging.getLogger(__name__)

REACHED_SPEED_MPS = 0.3  # fly_route: a waypoint counts as reached only when nearly at rest
PATH_RECORD_PERIOD_S = 0.1  # executed paths for figures and the replay


@dataclass
class RoutingEvent:
    """One run of the routing algorithm (a point of the paper's Fig. 8)."""

    t: float
    arrived: list[int]
    goals: list[int]
    routes: list[list[int]]
    edge_cost_error: float
    plan_cost: float | None
    plan_lower_bound: float | None
    wall_time_s: float


@dataclass
class Snapshot:
    """What Fig. 7 shows at one instant."""

    t: float
    cost_map: np.ndarray
    target_edges: np.ndarray  # (m, m) edge weights on the belief, inf = no edge
    goals: list[int]
    routes: list[list[int]]
    positions: np.ndarray  # (n, 2)
    uncertainty_map: np.ndarray | None = None  # (ny, nz) trace(Sigma_D), N^2


@dataclass
class MissionState:
    """Everything that changes during a mission."""

    t: float
    fleet: FleetState
    belief: DisturbanceBelief
    strategy: object  # the goal-selection logic (immutable; holds the routing generator)
    routes: list[list[int]]  # remaining target indices per vehicle; last = goal
    goals: list[int]
    rngs: dict[str, np.random.Generator]
    tick: int = 0
    events: list[RoutingEvent] = field(default_factory=list)
    snapshots: list[Snapshot] = field(default_factory=list)
    visits: int = 0  # route targets reached from outside their visit radius
    inside: np.ndarray | None = None  # (n, m) bool at the last tick: i within j's radius
    visit_times: list[list[float]] = field(default_factory=list)  # per target (s)
    min_separation: float = np.inf
    routing_wall_s: float = 0.0
    global_wall_s: float = 0.0
    records: dict[str, list] = field(default_factory=dict)
    paths: list[np.ndarray] = field(default_factory=list)  # (n, 2) every PATH_RECORD_PERIOD_S
    strategy_state: StrategyState = field(default_factory=StrategyState)  # its bookkeeping


class Mission:
    """The parts of a mission for one scenario and strategy (no mutable state).

    Parameters
    ----------
    scenario : Scenario
    strategy : {"adaptive", "tour", "random"}
        Routing goal selection of Sect. 3.3 (``tour``: manual tour; ``random``:
        uniformly drawn goals).
    seed : int
        Seed of every random stream of the run (see :func:`mission_rngs`).
    """

    def __init__(self, scenario: Scenario, strategy: str = "adaptive", seed: int = 0):
        if strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {', '.join(STRATEGIES)}; got {strategy!r}")
        self.scenario = scenario
        self.strategy_name = strategy
        self.seed = int(seed)
        self.grid = world_grid(scenario.world)
        self.free = ~occupancy_grid(self.grid, scenario.world.obstacles, scenario.vehicle.radius_m)
        self.truth = field_from_config(scenario.field)
        self.truth_cost_map = np.linalg.norm(self.truth.on_grid(self.grid), axis=-1)
        raw = np.array([t.position for t in scenario.targets], dtype=float)
        # the graph snaps the targets to their cell centres (see NavigationGraph)
        self.graph = NavigationGraph(
            self.grid, self.free, raw, scenario.routing.k_nearest, scenario.routing.beta
        )
        self.targets = self.graph.targets
        self.target_cells = self.grid.cell_of(self.targets)
        self.truth_target_edges = self.graph.target_adjacency(self.truth_cost_map)
        self.fleet = build_fleet(scenario, self.truth, self.grid, self.free)
        self.dt = scenario.mission.dt_s
        self.record_every = max(1, int(round(scenario.mission.record_period_s / self.dt)))
        self.path_every = max(1, int(round(PATH_RECORD_PERIOD_S / self.dt)))
        #: Visit checks (see :meth:`advance`): every path, record and progress tick.
        self.check_every = math.gcd(self.path_every, self.record_every,
                                    max(1, int(round(1.0 / self.dt))))
        self.visit_radius = scenario.routing.visit_radius_m

    # ------------------------------------------------------------------ state

    def initial_state(self) -> MissionState:
        """Vehicles at rest at their starts, the prior belief, first routes planned."""
        rngs = mission_rngs(self.seed)
        starts = np.array(self.scenario.team.starts, dtype=float)
        n = len(starts)
        state = MissionState(
            t=0.0,
            fleet=self.fleet.init_state(starts),
            belief=build_belief(self.scenario, self.grid),
            strategy=make_strategy(self.strategy_name, self.scenario.routing, self.graph,
                                   rngs["routing"], n, self.scenario.tour),
            routes=[[] for _ in range(n)],
            goals=[-1] * n,
            rngs=rngs,
        )
        state.inside = inside_radius(state.fleet.x[:, :2], self.targets, self.visit_radius)
        state.visit_times = [[] for _ in range(len(self.targets))]
        self._route(state, np.ones(n, dtype=bool))
        state.snapshots.append(self._snapshot(state))
        self._record(state)
        state.paths.append(state.fleet.x[:, :2].copy())
        return state

    def target_uncertainty(self, state: MissionState) -> np.ndarray:
        """trace(Sigma_D) at every target, (m,) N^2 (Sect. 2.2); applies the belief's
        pending predictions first (an explicit step: reading the belief never mutates)."""
        state.belief.apply_predictions()
        return state.belief.cell_uncertainty(self.target_cells)

    # ------------------------------------------------------------------ routing

    def _route(self, state: MissionState, arrived: np.ndarray) -> None:
        """A routing event (Sect. 3.3) for the vehicles in ``arrived``."""
        t0 = time.perf_counter()
        positions = state.fleet.x[:, :2].copy()
        cost_map = state.belief.cost_map()
        decision, state.strategy_state = state.strategy.decide(
            state.strategy_state, positions, arrived.copy(), self.target_uncertainty(state),
            cost_map,
        )
        m = len(self.targets)
        if decision.adjacency is not None:
            # the router's A holds the same target edges (same cost map, same Dijkstra);
            # edge_cost_error ignores the diagonal (vertex weights)
            belief_edges = decision.adjacency[:m, :m]
        else:
            belief_edges = self.graph.target_adjacency(cost_map)
        error = edge_cost_error(belief_edges, self.truth_target_edges)
        old_next = [r[0] if r else None for r in state.routes]
        state.routes = [list(r) for r in decision.routes]
        state.goals = list(decision.goals)
        wall = time.perf_counter() - t0
        self._set_goals(state, [i for i, route in enumerate(state.routes)
                                if route[0] != old_next[i]])
        state.routing_wall_s += wall
        plan = getattr(decision, "plan", None)
        state.events.append(
            RoutingEvent(
                t=state.t,
                arrived=[int(i) for i in np.flatnonzero(arrived)],
                goals=[int(g) for g in state.goals],
                routes=[[int(v) for v in r] for r in state.routes],
                edge_cost_error=float(error),
                plan_cost=None if plan is None else float(plan.cost),
                plan_lower_bound=None if plan is None else float(plan.lower_bound),
                wall_time_s=wall,
            )
        )
        log.info("t=%.1f s routing #%d: goals %s, edge cost error %.3f",
                 state.t, len(state.events), state.goals, error)

    def _visit(self, state: MissionState, nxt: np.ndarray, inside) -> np.ndarray:
        """Advance routes past targets within the visit radius; which vehicles reached goals.

        ``nxt`` (n,) is each vehicle's next target (-1: none). A target passed is a visit
        (``state.visits``, ``state.visit_times``) when the vehicle was outside its radius
        at the previous check (``inside()``, (n, m) bool, called only when some vehicle is
        near its target; see :meth:`advance`): a vehicle re-routed to a target it sits on
        does not visit it again.
        """
        pos = state.fleet.x[:, :2]
        d = pos - self.targets[nxt]
        near = (d[:, 0] ** 2 + d[:, 1] ** 2 <= self.visit_radius**2) | (nxt < 0)
        arrived = np.zeros(len(state.routes), dtype=bool)
        if not near.any():  # the common case: one vectorized test per call
            return arrived
        inside = inside()
        moved_on = []
        for i in np.flatnonzero(near):
            route = state.routes[i]
            moved = False
            while route and np.hypot(*(pos[i] - self.targets[route[0]])) <= self.visit_radius:
                j = route.pop(0)
                if not inside[i, j]:
                    state.visits += 1
                    state.visit_times[j].append(state.t)
                moved = True
            if not route:
                arrived[i] = True
            elif moved:
                moved_on.append(i)
        self._set_goals(state, moved_on)
        return arrived

    def _set_goals(self, state: MissionState, ids: list[int]) -> None:
        """Global planning (Sect. 3.2) for the vehicles ``ids`` towards their routes' next
        targets (one cost map for all)."""
        if not ids:
            return
        t0 = time.perf_counter()
        goals = self.targets[[state.routes[i][0] for i in ids]]
        state.fleet = self.fleet.set_goals(state.fleet, ids, goals, state.belief)
        state.global_wall_s += time.perf_counter() - t0

    # ------------------------------------------------------------------ records

    def _snapshot(self, state: MissionState) -> Snapshot:
        cost_map = state.belief.cost_map()
        return Snapshot(
            t=state.t,
            cost_map=cost_map,
            target_edges=self.graph.target_adjacency(cost_map),
            goals=list(state.goals),
            routes=[list(r) for r in state.routes],
            positions=state.fleet.x[:, :2].copy(),
            uncertainty_map=state.belief.uncertainty_map(),
        )

    def _record(self, state: MissionState) -> None:
        rec = state.records
        pos = state.fleet.x[:, :2]
        rec.setdefault("t", []).append(state.t)
        rec.setdefault("target_uncertainty", []).append(self.target_uncertainty(state))
        rec.setdefault("positions", []).append(pos.copy())
        rec.setdefault("tracking_error", []).append(np.asarray(state.fleet.tracking_error).copy())
        rec.setdefault("pair_distance", []).append(pair_distances(pos))
        rec.setdefault("goals", []).append(np.array(state.goals))

    # ------------------------------------------------------------------ the tick

    def step(self, state: MissionState) -> MissionState:
        """Advance the mission by one simulation tick of ``mission.dt_s``."""
        return self.advance(state, 1)

    def advance(self, state: MissionState, max_ticks: int) -> MissionState:
        """Advance by up to ``max_ticks`` ticks in one call of the fleet's compiled loop,
        stopping after the first tick at which a vehicle comes within the visit radius of
        its next target (the only event decided tick by tick); the same mission as
        ``max_ticks`` calls of :meth:`step` (ticks without a visit change nothing else).
        The executed paths of the path ticks flown come from the fleet's trace; record
        ticks must not fall inside the interval (:meth:`run` ends its intervals there).

        Whether a target passed is a visit is decided against ``state.inside`` (who was
        within which target's radius) at the previous *check*: the end of the previous
        call or, if later, the last multiple of ``check_every`` ticks before this one (the
        boundaries of the 0.1 s intervals the mission once flew, so the count is that
        mission's whatever the intervals)."""
        fs = state.fleet
        nxt = np.array([r[0] if r else -1 for r in state.routes])
        if (nxt < 0).any():  # a vehicle without a route is an event every tick
            max_ticks, watch = 1, None
        else:
            watch = self.targets[nxt]
        k0, tick0 = fs.k, state.tick
        trace = np.empty((max_ticks, fs.n, 2))
        state.fleet = fs = self.fleet.advance(
            fs, state.belief, state.rngs["truth"], state.rngs["plan"], max_ticks, watch=watch,
            watch_radius_m=self.visit_radius, trace=trace)
        state.tick += fs.k - k0
        state.t = state.tick * self.dt
        pos = fs.x[:, :2]
        if len(pos) > 1:
            state.min_separation = min(state.min_separation, fs.min_pair_d2**0.5)
        check = max(tick0, (state.tick - 1) // self.check_every * self.check_every)
        before = state.inside

        def inside():
            if check == tick0:
                return before
            return inside_radius(trace[check - tick0 - 1], self.targets, self.visit_radius)

        arrived = self._visit(state, nxt, inside)
        if arrived.any():
            self._route(state, arrived)
        # the interval stops at the first tick a vehicle is within its next target's radius,
        # so a vehicle outside a target now and inside it at the next call has entered it
        state.inside = inside_radius(pos, self.targets, self.visit_radius)
        every = self.path_every
        for tick in range((tick0 // every + 1) * every, state.tick + 1, every):
            state.paths.append(trace[tick - tick0 - 1].copy())
        if state.tick % self.record_every == 0:
            self._record(state)
        return state

    def run(
        self,
        duration_s: float | None = None,
        progress: Callable[[float, float], None] | None = None,
    ) -> MissionResult:
        """Run from the initial state for ``duration_s`` (default: the scenario's).

        ``progress(t, duration)`` is called about once per simulated second.
        """
        duration = float(duration_s if duration_s is not None else self.scenario.mission.duration_s)
        if not (np.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be > 0 s, got {duration}")
        wall0 = time.perf_counter()
        state = self.initial_state()
        n_ticks = int(round(duration / self.dt))
        every = max(1, int(round(1.0 / self.dt)))
        mid = n_ticks // 2
        stride = math.gcd(self.record_every, every)
        while state.tick < n_ticks:
            k = state.tick
            # up to the next tick where something is recorded (or a visit: advance stops)
            end = min(n_ticks, (k // stride + 1) * stride, mid if k < mid else n_ticks)
            self.advance(state, end - k)
            k = state.tick
            if k == mid:
                state.snapshots.append(self._snapshot(state))
            # issue 12: stop cleanly on a NaN (vehicles every tick, belief once per second)
            check_finite(state, belief=k % every == 0 or k == n_ticks)
            if progress is not None and k % every == 0:
                progress(state.t, duration)
        state.snapshots.append(self._snapshot(state))
        if state.tick % self.record_every != 0:
            self._record(state)
        return MissionResult.from_state(self, state, time.perf_counter() - wall0)


# --------------------------------------------------------------------------- results


@dataclass
class MissionResult:
    """The outcome of a mission: summary metrics, time series, routing events, snapshots.

    Attributes
    ----------
    summary : dict
        :meth:`windward.sim.metrics.MissionSummary.as_dict`:
        ``mean_target_uncertainty`` (time average of the mean trace(Sigma_D) over
        targets, N^2), ``per_target_mean_uncertainty`` (list in target order),
        ``edge_cost_error_first`` / ``_last`` (Fig. 8), ``min_vehicle_separation`` (m),
        ``mean_tracking_error`` (m), ``collisions``, ``fallbacks``,
        ``routing_iterations``, ``visits`` (route targets reached from outside their
        radius), ``sim_time_s``, ``wall_time_s``, the wall time spent in each planning
        level, then ``per_target_visits``, ``per_target_longest_gap_s``,
        ``worst_target_mean_uncertainty``, ``steady_mean_target_uncertainty`` and
        ``warmup_s``.
    timeseries : dict of ndarray
        Per record tick: ``t`` (T,), ``target_uncertainty`` (T, m), ``positions``
        (T, n, 2), ``tracking_error`` (T, n), ``pair_distance`` (T, n (n-1)/2).
    events : list of RoutingEvent
    snapshots : list of Snapshot
        Start, middle and end of the mission (Fig. 7).
    paths : (P, n, 2) ndarray
        Executed positions every ``path_period_s``.
    path_period_s : float
    """

    scenario: Scenario
    strategy: str
    seed: int
    summary: dict
    timeseries: dict
    events: list
    snapshots: list
    paths: np.ndarray
    truth_cost_map: np.ndarray
    truth_target_edges: np.ndarray
    grid: object
    path_period_s: float = PATH_RECORD_PERIOD_S
    global_trajectories: list = field(default_factory=list)
    final_plans: list = field(default_factory=list)
    final_routes: list = field(default_factory=list)

    @classmethod
    def from_state(cls, mission: Mission, state: MissionState, wall_time_s: float):
        rec = {k: np.asarray(v) for k, v in state.records.items()}
        fs = state.fleet
        n = len(state.routes)
        summary = mission_summary(
            names=(mission.scenario.name, mission.strategy_name, mission.seed),
            t=rec["t"],
            target_uncertainty=rec["target_uncertainty"],
            visit_times=state.visit_times,
            edge_cost_errors=[e.edge_cost_error for e in state.events],
            min_separation=state.min_separation if n > 1 else None,
            mean_tracking_error=float(np.sum(fs.tracking_error_sum))
            / max(int(np.sum(fs.tracking_steps)), 1),
            counts={"n_vehicles": n, "collisions": int(np.sum(fs.collisions)),
                    "fallbacks": int(np.sum(fs.fallbacks))},
            sim_time_s=state.t,
            wall_time_s=wall_time_s,
            timers={
                "routing_s": state.routing_wall_s,
                "global_planner_s": state.global_wall_s,
                "local_planner_s": fs.timing.get("replan_s", 0.0),
                "dynamics_and_belief_s": fs.timing.get("dynamics_s", 0.0),
            },
            warmup_s=mission.scenario.metrics.warmup_s,
        )
        return cls(
            scenario=mission.scenario,
            strategy=mission.strategy_name,
            seed=mission.seed,
            summary=summary.as_dict(),
            timeseries=rec,
            events=state.events,
            snapshots=state.snapshots,
            paths=np.asarray(state.paths),
            truth_cost_map=mission.truth_cost_map,
            truth_target_edges=mission.truth_target_edges,
            grid=mission.grid,
            path_period_s=mission.path_every * mission.dt,
            global_trajectories=list(fs.global_trajectories),
            final_plans=list(fs.plans),
            final_routes=[list(r) for r in state.routes],
        )

    def timeseries_columns(self) -> dict[str, np.ndarray]:
        """The time series as flat columns (the ``timeseries.parquet`` table)."""
        ts = self.timeseries
        cols = {"t": ts["t"]}
        m = ts["target_uncertainty"].shape[1]
        for j in range(m):
            cols[f"uncertainty_target_{j}"] = ts["target_uncertainty"][:, j]
        cols["uncertainty_mean"] = ts["target_uncertainty"].mean(axis=1)
        n = ts["positions"].shape[1]
        for i in range(n):
            cols[f"y_{i}"] = ts["positions"][:, i, 0]
            cols[f"z_{i}"] = ts["positions"][:, i, 1]
            cols[f"tracking_error_{i}"] = ts["tracking_error"][:, i]
            cols[f"goal_{i}"] = ts["goals"][:, i]
        ii, jj = np.triu_indices(n, k=1)
        for k, (a, b) in enumerate(zip(ii, jj, strict=True)):
            cols[f"distance_{a}_{b}"] = ts["pair_distance"][:, k]
        return cols

    def save(self, directory: str | Path, figures: bool = True, replay: bool = True,
             log: bool = True, workers: int | None = 1) -> Path:
        """Write the run directory (DESIGN.md Outputs); returns its path.

        The records (scenario, summary, time series, events) first, at once, then the
        figures, ``replay.gif`` and, with ``log``, ``log.mcap`` (Foxglove) and
        ``replay.html``: :func:`windward.export.run_dir.write_run_dir` with ``workers``
        forked processes (default 1 or None: in this process, as inside an experiment's
        worker).

        Raises
        ------
        windward.io.RunDirError
            If ``directory`` exists and is not empty, or cannot be created.
        windward.export.run_dir.OutputsError
            If an output failed after the records were written (they are kept).
        """
        from windward.export.run_dir import write_run_dir

        return write_run_dir(self, directory, figures=figures, replay=replay, log=log,
                             workers=workers)


def run_mission(
    scenario: Scenario,
    strategy: str = "adaptive",
    seed: int = 0,
    duration: float | None = None,
    progress: Callable[[float, float], None] | None = None,
) -> MissionResult:
    """Run one persistent-surveillance mission.

    Parameters
    ----------
    scenario : Scenario
        From :func:`windward.load_scenario`.
    strategy : {"adaptive", "tour", "random"}
        Routing goal selection (Sect. 3.3; Fig. 9 compares the three).
    seed : int
        Seed of every random stream (gusts, sensor noise, planner samples, random goals).
    duration : float, optional
        Simulated seconds; default ``scenario.mission.duration_s``.
    progress : callable, optional
        ``progress(t, duration)`` about once per simulated second.

    Returns
    -------
    MissionResult

    Examples
    --------
    >>> from windward import load_scenario, run_mission
    >>> r = run_mission(load_scenario("paper"), "adaptive", seed=0, duration=5.0)
    >>> sorted(r.summary)[:3]
    ['collisions', 'edge_cost_error_first', 'edge_cost_error_last']
    """
    return Mission(scenario, strategy, seed).run(duration, progress)


def fly_route(scenario: Scenario, waypoints=None, seed: int | None = None,
              max_time_s: float | None = None, record: bool = False) -> dict:
    """Fly one vehicle (the scenario's first start) through ``waypoints``: no routing.

    The simulator of a mission (:class:`~windward.sim.fleet.Fleet`, built by
    :func:`~windward.sim.build.build_fleet`) on a fixed route, with the generators a mission
    with this seed uses for its truth and its planner. It lives here because, like the
    mission, it reads the whole scenario.

    Parameters
    ----------
    scenario : Scenario
    waypoints : (W, 2) array_like, optional
        Goals in order (m); default: the scenario's first target.
    seed : int, optional
        Default ``scenario.mission.seed``; truth and planner generators are spawned from it.
    max_time_s : float, optional
        Time limit (default ``mission.duration_s``).
    record : bool
        Also return the executed path, the first global trajectory and the first plan.

    Returns
    -------
    dict
        ``mean_tracking_error`` (m), ``collisions``,
        ``fallbacks``, ``reached`` (each waypoint reached within ``routing.visit_radius_m``
        at a speed under :data:`REACHED_SPEED_MPS`, in order),
        ``sim_time_s``, ``wall_time_s``, ``replans``; with ``record``: ``path`` (K, 2),
        ``global_trajectory``, ``plans`` (list of (t, LocalPlan)), ``belief``.
    """
    started = time.perf_counter()
    seed = scenario.mission.seed if seed is None else int(seed)
    # the first two of the mission streams: spawn children are indexed, so these are the
    # generators a mission with this seed uses for its truth and its planner
    rngs = mission_rngs(seed)
    rng_truth, rng_plan = rngs["truth"], rngs["plan"]
    grid = world_grid(scenario.world)
    free = ~occupancy_grid(grid, scenario.world.obstacles, scenario.vehicle.radius_m)
    fleet = build_fleet(scenario, field_from_config(scenario.field), grid, free)
    belief = build_belief(scenario, grid)
    fs = fleet.init_state(np.asarray(scenario.team.starts[:1], dtype=float))
    goals = (np.asarray([scenario.targets[0].position]) if waypoints is None
             else np.asarray(waypoints, dtype=float).reshape(-1, 2))
    t_max = scenario.mission.duration_s if max_time_s is None else float(max_time_s)
    radius = scenario.routing.visit_radius_m
    path, plans, first_traj = [fs.x[0, :2].copy()], [], None
    reached = 0
    for goal in goals:
        fleet.set_goal(fs, 0, goal, belief)
        if first_traj is None:
            first_traj = fs.global_trajectories[0]
        while fs.t < t_max:
            fleet.advance(fs, belief, rng_truth, rng_plan, fleet.replan_steps)
            if record:
                path.append(fs.x[0, :2].copy())
                plans.append((fs.plan_t0[0], fs.plans[0]))
            at_rest = np.linalg.norm(fs.x[0, 3:5]) < REACHED_SPEED_MPS
            if np.linalg.norm(fs.x[0, :2] - goal) <= radius and at_rest:
                reached += 1
                break
        else:
            break
    out = {
        "mean_tracking_error": float(fs.mean_tracking_error[0]),
        "collisions": int(fs.collisions[0]),
        "fallbacks": int(fs.fallbacks[0]),
        "reached": reached == len(goals),
        "sim_time_s": fs.t,
        "wall_time_s": time.perf_counter() - started,
        "replans": fs.replans,
        "replan_wall_s": fs.timing["replan_s"],
        "dynamics_wall_s": fs.timing["dynamics_s"],
    }
    if record:
        out.update(path=np.asarray(path), global_trajectory=first_traj, plans=plans,
                   belief=belief)
    return out
