"""Goal selection and the three routing strategies of Sect. 4 (Sect. 3.3).

All three meet one interface, called by the mission loop at every routing event::

    strategy = make_strategy(name, scenario.routing, graph, rng, n_vehicles, scenario.tour)
    decision, state = strategy.decide(state, positions, arrived, target_uncertainty, cost_map)

A strategy is immutable logic (Drake: state apart from logic); its bookkeeping between
events (:class:`StrategyState`) is passed in and returned, and the mission keeps it in
``MissionState.strategy_state``. ``decision.routes[k]`` lists the targets vehicle k visits
in order; the last is its goal ``decision.goals[k]``.

- adaptive (:class:`AdaptiveStrategy`): the n most uncertain targets, vertex weights
  delta_i = delta * lambda_i (:func:`vertex_weights`), every vehicle re-routed;
- random (:class:`RandomStrategy`): as adaptive, new goals drawn uniformly;
- tour (:class:`TourStrategy`): vehicles spread evenly round a cyclic tour, each advancing
  its own pointer (:func:`tour_phases`), no router.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from windward.routing.graph import NavigationGraph
from windward.routing.problem import NoRouteError, RoutePlan, plan_routes

__all__ = [
    "RoutingDecision",
    "StrategyState",
    "make_strategy",
    "vertex_weights",
    "euclidean_tour",
    "tour_phases",
    "AdaptiveStrategy",
    "RandomStrategy",
    "TourStrategy",
    "STRATEGIES",
]

log = logging.getLogger(__name__)

#: The goal-selection strategies (Sect. 3.3 and its two baselines), the one list of names.
STRATEGIES = ("adaptive", "tour", "random")


@dataclass(frozen=True)
class RoutingDecision:
    """The outcome of one routing event.

    Attributes
    ----------
    routes : list of n lists of int
        Target indices each vehicle visits in order (start excluded); never
        empty; the last entry is the goal.
    goals : list of n int
        The goal target of each vehicle (distinct for adaptive and random).
    adjacency : (m + n, m + n) ndarray or None
        The adjacency matrix A the router used (None for tour).
    plan : RoutePlan or None
        The router's plan, over vertex indices (targets 0..m-1, vehicle k = m + k);
        None for tour.
    """

    routes: list[list[int]]
    goals: list[int]
    adjacency: np.ndarray | None
    plan: RoutePlan | None


@dataclass(frozen=True)
class StrategyState:
    """What a strategy remembers between routing events (owned by the caller).

    Attributes
    ----------
    goals : tuple of int or None
        The current goal of each vehicle (None before the first event).
    position : tuple of int or None
        Tour strategy: the index into the tour of each vehicle's goal.
    """

    goals: tuple[int, ...] | None = None
    position: tuple[int, ...] | None = None


def vertex_weights(target_uncertainty, delta: float) -> np.ndarray:
    """delta_i = delta * lambda_i, lambda_i = trace_i / sum_j trace_j (Sect. 3.3).

    The paper prints the sum to n; we sum over all m targets, so the lambda_i form a
    distribution.

    Parameters
    ----------
    target_uncertainty : (m,) array_like, N^2
        trace(Sigma_D) at each target, >= 0.
    delta : float
        The vertex weight scale delta (>= 0), ``scenario.routing.delta``.

    Returns
    -------
    (m,) ndarray
        The vertex weights; uniform delta / m when every trace is 0.

    Examples
    --------
    >>> vertex_weights([1.0, 3.0], 20.0).tolist()
    [5.0, 15.0]
    """
    t = _check_uncertainty(target_uncertainty, None)
    if not (np.isfinite(delta) and delta >= 0):
        raise ValueError(f"delta must be finite and >= 0, got {delta}")
    total = t.sum()
    lam = t / total if total > 0 else np.full(len(t), 1.0 / len(t))
    return delta * lam


def _check_uncertainty(target_uncertainty, m: int | None) -> np.ndarray:
    t = np.asarray(target_uncertainty, dtype=float)
    if t.ndim != 1 or (m is not None and len(t) != m) or len(t) == 0:
        want = f"({m},)" if m is not None else "(m,)"
        raise ValueError(f"target_uncertainty must have shape {want}, got {t.shape}")
    if not np.all(np.isfinite(t)) or np.any(t < 0):
        raise ValueError("target_uncertainty must be finite and >= 0 (a trace of a covariance)")
    return t


def euclidean_tour(points) -> list[int]:
    """A short closed tour of the points: nearest neighbour, then 2-opt and or-opt to a local
    optimum (deterministic).

    Parameters
    ----------
    points : (m, 2) array_like
        Positions (m).

    Returns
    -------
    list of int
        A permutation of 0..m-1 starting at 0; no 2-opt or segment move (1-3
        vertices) shortens the cycle.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) == 0:
        raise ValueError(f"points must be an (m >= 1, 2) array, got shape {p.shape}")
    m = len(p)
    if m <= 3:
        return list(range(m))
    D = np.linalg.norm(p[:, None] - p[None], axis=-1)
    tour = [0]
    left = set(range(1, m))
    while left:
        last = tour[-1]
        nxt = min(left, key=lambda j: (D[last, j], j))
        tour.append(nxt)
        left.remove(nxt)
    eps = 1e-12 * max(float(D.max()), 1.0)
    improved = True
    while improved:
        improved = False
        # 2-opt: reverse tour[i+1 .. j]
        for i in range(m - 1):
            for j in range(i + 2, m if i > 0 else m - 1):
                a, b = tour[i], tour[i + 1]
                c, d = tour[j], tour[(j + 1) % m]
                if D[a, c] + D[b, d] < D[a, b] + D[c, d] - eps:
                    tour[i + 1 : j + 1] = tour[i + 1 : j + 1][::-1]
                    improved = True
        # or-opt: move a segment of 1-3 vertices elsewhere (either orientation)
        for length in (1, 2, 3):
            for i in range(m):
                if length >= m - 1:
                    break
                seg = [tour[(i + k) % m] for k in range(length)]
                rest = [v for v in tour if v not in seg]
                prev_v = tour[(i - 1) % m]
                next_v = tour[(i + length) % m]
                removed = D[prev_v, seg[0]] + D[seg[-1], next_v] - D[prev_v, next_v]
                best, where = -eps, None
                for k in range(len(rest)):
                    x, y = rest[k], rest[(k + 1) % len(rest)]
                    if x == prev_v:
                        continue
                    for s in (seg, seg[::-1]):
                        gain = D[x, s[0]] + D[s[-1], y] - D[x, y] - removed
                        if gain < best:
                            best, where = gain, (k, s)
                if where is not None:
                    k, s = where
                    tour = rest[: k + 1] + list(s) + rest[k + 1 :]
                    improved = True
    start = tour.index(0)
    return tour[start:] + tour[:start]


def tour_phases(tour_points, positions) -> list[int]:
    """Evenly spaced tour positions for the vehicles: the tour strategy's phase slots.

    Parameters
    ----------
    tour_points : (m, 2) array_like
        The tour's vertices in tour order (m).
    positions : (n, 2) array_like
        The vehicles' positions (m), n <= m.

    Returns
    -------
    list of n int
        Vehicle k's tour position (an index into the tour). The set is
        ``{(r + round(j m / n)) mod m : j = 0..n-1}``; the rotation r and the
        assignment of slots to vehicles minimise the total distance from each
        vehicle to its slot vertex (ties: the smallest r).

    Examples
    --------
    >>> tour_phases([[0, 0], [1, 0], [2, 0], [3, 0]], [[2.9, 0], [1.1, 0]])
    [3, 1]
    """
    pts = np.asarray(tour_points, dtype=float)
    p = np.asarray(positions, dtype=float)
    m, n = len(pts), len(p)
    if pts.ndim != 2 or pts.shape[1] != 2 or m == 0:
        raise ValueError(f"tour_points must be an (m >= 1, 2) array, got shape {pts.shape}")
    if p.ndim != 2 or p.shape[1] != 2 or not 1 <= n <= m:
        raise ValueError(f"positions must be an (n, 2) array with 1 <= n <= {m}, got {p.shape}")
    offsets = np.array([round(j * m / n) for j in range(n)])
    d = np.linalg.norm(p[:, None] - pts[None], axis=-1)  # (n, m)
    best, best_total = None, np.inf
    for r in range(m):
        slots = (r + offsets) % m
        rows, cols = linear_sum_assignment(d[:, slots])
        total = float(d[rows, slots[cols]].sum())
        if total < best_total - 1e-9:
            best, best_total = [int(q) for q in slots[cols]], total
    return best


# --------------------------------------------------------------------------- strategies


class _Strategy:
    """Common input checks and the routing section's settings (immutable after __init__)."""

    def __init__(self, routing, graph: NavigationGraph, rng: np.random.Generator,
                 n_vehicles: int):
        self.graph = graph
        self.rng = rng
        self.n = int(n_vehicles)
        self.m = graph.m
        self.delta = float(routing.delta)
        self.backend = routing.backend
        self.time_limit_s = float(routing.ortools_time_limit_s)
        self.visit_radius_m = float(routing.visit_radius_m)
        self.fallback = routing.fallback
        self._state = StrategyState()  # only for route(), the stateful convenience

    def initial_state(self) -> StrategyState:
        """The state before the first routing event."""
        return StrategyState()

    def route(self, positions, arrived, target_uncertainty, cost_map) -> RoutingDecision:
        """:meth:`decide` on the state of the previous ``route`` call (for callers that keep
        no state; the mission passes its own)."""
        decision, self._state = self.decide(self._state, positions, arrived,
                                            target_uncertainty, cost_map)
        return decision

    @property
    def goals(self) -> list[int] | None:
        """The goals of the last :meth:`route` call (None before the first)."""
        g = self._state.goals
        return None if g is None else list(g)

    def _check(self, state, positions, arrived, target_uncertainty, cost_map):
        p = np.asarray(positions, dtype=float)
        if p.shape != (self.n, 2):
            raise ValueError(f"positions must have shape ({self.n}, 2), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError("positions hold NaN or infinite values")
        a = np.asarray(arrived)
        if a.shape != (self.n,) or a.dtype != bool:
            raise ValueError(f"arrived must be a bool array of shape ({self.n},), got "
                             f"{a.dtype} {a.shape}")
        t = _check_uncertainty(target_uncertainty, self.m)
        c = np.asarray(cost_map, dtype=float)
        if c.shape != self.graph.grid.shape:
            raise ValueError(f"cost_map must have the grid's shape {self.graph.grid.shape}, "
                             f"got {c.shape}")
        if state.goals is None:
            a = np.ones(self.n, dtype=bool)  # first event: no vehicle has a goal yet
        return p, a, t, c

    def _sitting(self, positions: np.ndarray) -> np.ndarray:
        """(m,) bool: targets some vehicle is sitting on (within the visit radius)."""
        d = self.graph.targets[:, None] - positions[None]
        d *= d  # np.linalg.norm(..., axis=-1)'s sum of squares, in half the time
        return np.any(np.sqrt(d[..., 0] + d[..., 1]) <= self.visit_radius_m, axis=1)


class _RoutedStrategy(_Strategy):
    """Keep unvisited goals, choose new ones, re-route everyone with :func:`plan_routes`.

    When n' vehicles reach their goals, n' new goals are chosen among the targets that are
    not kept goals, and the other vehicles' unvisited goals are kept (Sect. 3.3). Every
    vehicle is then re-routed from its current position. The router decides which vehicle
    serves which goal: the *set* of goals is kept, but a vehicle that has not arrived may
    be given another goal of the set when that lowers the team's cost (the paper re-routes
    all vehicles too).

    Goal rules shared by adaptive and random: goals are distinct, and a target a vehicle is
    currently sitting on (within ``routing.visit_radius_m``) is chosen only when no other
    target is available.
    """

    def decide(self, state: StrategyState, positions, arrived, target_uncertainty,
               cost_map) -> tuple[RoutingDecision, StrategyState]:
        """One routing event (Sect. 3.3).

        Parameters
        ----------
        state : StrategyState
            The state the previous event returned (:meth:`initial_state` at first).
        positions : (n, 2), m
            Current vehicle positions.
        arrived : (n,) bool
            Vehicles that reached their goal (all True on the first call).
        target_uncertainty : (m,), N^2
            trace(Sigma_D) at each target.
        cost_map : (ny, nz), N
            Current belief cost map.

        Returns
        -------
        RoutingDecision
        StrategyState
            The state for the next event.

        Raises
        ------
        ValueError
            On inputs of the wrong shape or value.
        NoRouteError
            If even with direct edges from every start to every goal no route system
            exists (a goal walled off from the vehicles). Where the k-NN graph has
            none, ``routing.fallback`` chooses the direct edges: from every start
            (``all``) or from the starts a maximum system leaves unserved
            (``unserved``; every start again if those admit none).
        """
        p, a, trace, cost_map = self._check(state, positions, arrived, target_uncertainty,
                                            cost_map)
        if state.goals is None:
            kept: list[int] = []
            previous: list[int] = []
        else:
            kept = [g for g, done in zip(state.goals, a, strict=True) if not done]
            previous = [g for g, done in zip(state.goals, a, strict=True) if done]
        new = self._new_goals(self.n - len(kept), kept, previous, trace, self._sitting(p))
        goals = kept + new
        weights = vertex_weights(trace, self.delta)
        plan, A = self._plan(p, goals, weights, cost_map)
        routes = [list(r[1:]) for r in plan.routes]
        chosen = [r[-1] for r in routes]
        return RoutingDecision(routes, chosen, A, plan), replace(state, goals=tuple(chosen))

    def _new_goals(self, count, kept, previous, trace, sitting) -> list[int]:
        raise NotImplementedError

    def _plan(self, positions, goals, weights, cost_map) -> tuple[RoutePlan, np.ndarray]:
        g = self.graph
        costs = g.edge_costs(cost_map, positions)
        A = g.adjacency_from_costs(costs, positions, weights)
        starts = list(range(self.m, self.m + self.n))
        try:
            return self._solve(A, starts, goals), A
        except NoRouteError as exc:
            # the k-NN graph has no vertex-disjoint system to these goals (a goal with
            # few in-edges, vehicles sharing their nearest targets)
            if self.fallback == "unserved":
                # direct edges from the unserved starts to every goal admit one (the
                # others keep a maximum system; a direct edge uses no interior vertex),
                # searched from those few starts
                log.info("routing: %s; adding direct edges from the unserved starts", exc)
                pairs = np.array([(s, goal) for s in exc.unserved for goal in goals
                                  if not np.isfinite(A[s, goal])], dtype=np.intp)
                try:
                    return self._direct(A, pairs, positions, cost_map, starts, goals,
                                        from_starts=True)
                except NoRouteError:
                    pass  # an unserved start walled off from a free goal
            # direct edges from every start to every goal, which always admit one
            log.info("routing: %s; adding direct start -> goal edges", exc)
            pairs = np.array([(s, goal) for s in starts for goal in goals], dtype=np.intp)
            return self._direct(A, pairs, positions, cost_map, starts, goals,
                                from_starts=False)

    def _direct(self, A, pairs, positions, cost_map, starts, goals, *,
                from_starts) -> tuple[RoutePlan, np.ndarray]:
        """The plan on the k-NN adjacency ``A`` with the direct edges ``pairs`` (start, goal)
        added; their costs searched from the starts' cells (``from_starts``: few starts,
        many goals) or, as the k-NN edges, from the goals'. The adjacency
        :meth:`~NavigationGraph.adjacency_from_costs` gives with these extra edges, without
        building it again."""
        pairs = pairs.reshape(-1, 2)
        edges = {"direct_edges" if from_starts else "extra_edges": pairs}
        found = self.graph.added_edge_costs(cost_map, positions, **edges)
        reachable = np.isfinite(found)
        A = A.copy()
        A[pairs[reachable, 0], pairs[reachable, 1]] = found[reachable]
        return self._solve(A, starts, goals), A

    def _solve(self, A, starts, goals) -> RoutePlan:
        return plan_routes(A, starts, goals, backend=self.backend, time_limit_s=self.time_limit_s)


class AdaptiveStrategy(_RoutedStrategy):
    """Goals = the most uncertain targets (Sect. 3.3); unvisited goals kept.

    New goals: the targets with the largest trace(Sigma_D) (ties by index); vertex weights
    delta_i = delta * lambda_i (:func:`vertex_weights`).
    """

    def _new_goals(self, count, kept, previous, trace, sitting) -> list[int]:
        candidates = np.ones(self.m, bool)
        candidates[kept] = False
        candidates = np.flatnonzero(candidates)
        # not sitting first, then the largest trace(Sigma_D), ties by index (a stable sort)
        order = np.lexsort((-trace[candidates], sitting[candidates]))
        return candidates[order[:count]].tolist()


class RandomStrategy(_RoutedStrategy):
    """Goals drawn uniformly from the targets that are not current goals (Sect. 4 baseline).

    As adaptive otherwise. The draw (with the strategy's generator) prefers the targets
    that were not the arrived vehicles' goals and that no vehicle sits on.
    """

    def _new_goals(self, count, kept, previous, trace, sitting) -> list[int]:
        if count == 0:
            return []
        kept_set, prev_set = set(kept), set(previous)
        eligible = [i for i in range(self.m) if i not in kept_set]
        first = [i for i in eligible if i not in prev_set and not sitting[i]]
        if len(first) >= count:
            return [int(i) for i in self.rng.choice(first, size=count, replace=False)]
        # too few: all of them, the rest drawn from the remaining eligible targets
        rest = [i for i in eligible if i not in set(first)]
        more = self.rng.choice(rest, size=count - len(first), replace=False)
        return first + [int(i) for i in more]


class TourStrategy(_Strategy):
    """Vehicles spread evenly round a cyclic tour, each advancing its own pointer.

    The tour is the scenario's manual tour or, when none is given, a 2-opt / or-opt tour of
    the Euclidean distances computed once (:func:`euclidean_tour`). The rule:

    * *Phases.* With m tour vertices and n vehicles the phase slots are the tour positions
      ``(r + round(j m / n)) mod m``, j = 0..n-1 (offsets of about m / n vertices). The
      rotation r and the assignment of slots to vehicles are those minimising the total
      Euclidean distance from the vehicles to their slot vertices
      (:func:`scipy.optimize.linear_sum_assignment` per rotation; ties: the smallest r),
      see :func:`tour_phases`. Each vehicle first heads to its slot vertex.
    * *Own pointer.* Each vehicle then owns a pointer into the tour and, at each of its own
      arrivals, advances it by exactly one vertex; no other vehicle's arrival or position
      ever moves it, and it never skips a vertex. So a vehicle that falls behind (a long
      detour, a wait for another vehicle) delays only itself: the others keep their
      spacing and do not skip towards the vehicle ahead. Two vehicles share a goal only if
      one has caught up with another; nothing corrects drift in time (unequal leg times
      can still close the spacing over a long mission).

    No router is involved: the route is the next vertex only (a single-vertex route, flown
    by the global and local planners).
    """

    def __init__(self, routing, graph: NavigationGraph, rng: np.random.Generator,
                 n_vehicles: int, tour=None):
        super().__init__(routing, graph, rng, n_vehicles)
        if tour is not None:
            self.tour = [int(i) for i in tour]
            if sorted(self.tour) != list(range(self.m)):
                raise ValueError(f"scenario.tour must be a permutation of 0..{self.m - 1}")
        else:
            self.tour = euclidean_tour(graph.targets)

    def decide(self, state: StrategyState, positions, arrived, target_uncertainty,
               cost_map) -> tuple[RoutingDecision, StrategyState]:
        """Next tour vertex for each arrived vehicle (see :meth:`_RoutedStrategy.decide`
        for the parameters); ``adjacency`` and ``plan`` are None."""
        p, a, _, _ = self._check(state, positions, arrived, target_uncertainty, cost_map)
        m = self.m
        if state.position is None:
            position = tour_phases(self.graph.targets[self.tour], p)
        else:
            # each arrived vehicle advances its own pointer by one (see the class docstring)
            position = [(q + 1) % m if done else q
                        for q, done in zip(state.position, a, strict=True)]
        goals = [self.tour[q] for q in position]
        return (RoutingDecision([[g] for g in goals], list(goals), None, None),
                StrategyState(goals=tuple(goals), position=tuple(position)))


def make_strategy(name: str, routing, graph: NavigationGraph, rng: np.random.Generator,
                  n_vehicles: int | None = None, tour=None):
    """The routing strategy ``name`` (Sect. 3.3, Sect. 4's baselines).

    Parameters
    ----------
    name : {"adaptive", "tour", "random"}
    routing : RoutingConfig
        The routing section (``scenario.routing``): delta, backend,
        ortools_time_limit_s, visit_radius_m, fallback. A whole scenario still works
        (its routing section, team size and tour are read; its targets checked against
        the graph).
    graph : NavigationGraph
        The navigation graph (its targets, k and beta).
    rng : numpy.random.Generator
        The only source of randomness (random strategy's goal draws).
    n_vehicles : int
        Team size (required with a routing section).
    tour : sequence of int, optional
        The manual tour (``scenario.tour``) of the tour strategy.

    Returns
    -------
    AdaptiveStrategy, TourStrategy or RandomStrategy
        Immutable logic with ``decide(state, positions, arrived, target_uncertainty,
        cost_map) -> (RoutingDecision, StrategyState)`` (and the stateful ``route``).

    Raises
    ------
    ValueError
        For an unknown name, a graph whose targets do not match the scenario,
        or an rng that is not a ``numpy.random.Generator``.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if hasattr(routing, "routing"):  # a whole scenario
        scenario = routing
        if graph.m != len(scenario.targets):
            raise ValueError(f"graph has {graph.m} targets, the scenario "
                             f"{len(scenario.targets)}")
        routing, n_vehicles, tour = scenario.routing, scenario.n_vehicles, scenario.tour
    if n_vehicles is None:
        raise ValueError("n_vehicles is required with a routing section")
    if n_vehicles > graph.m:
        raise ValueError(f"{n_vehicles} vehicles need at least as many targets")
    if name == "tour":
        return TourStrategy(routing, graph, rng, n_vehicles, tour)
    classes = {"adaptive": AdaptiveStrategy, "random": RandomStrategy}
    if name not in classes:
        raise ValueError(f"strategy must be one of {', '.join(STRATEGIES)}; got {name!r}")
    return classes[name](routing, graph, rng, n_vehicles)
