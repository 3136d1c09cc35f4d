"""The routing problem of Sect. 3.1 solved by OR-Tools routing: a peer and a backend.

Same problem as :mod:`windward.routing.assignment`: n vertex-disjoint paths,
each from a start to a distinct goal, interior vertices optional at penalty
the vertex weight A[i, i]. The model: one vehicle per start; all vehicles end at one
extra dummy node; a goal's only successor is the dummy end, so every goal ends
exactly one route (goals are mandatory and a vehicle cannot pass a goal);
starts cannot go straight to the end; interior vertices are optional
(disjunction with the vertex weight as penalty); a missing edge costs more than any real
route system (removing it from the successor domains makes OR-Tools'
first-solution search fail on sparse graphs), and a plan that still uses one
is rejected. Costs are scaled to integers (OR-Tools works in int64); the
returned plan's cost is recomputed in floating point from A.

OR-Tools is imported here only, so the package works without it
(``pip install windward[ortools]``).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from windward.routing.problem import (
    RoutePlan,
    bipartite_matrix,
    no_route_error,
    route_cost,
    solve_assignment,
)

__all__ = ["ortools_plan", "OrToolsModel", "build_model", "search_parameters"]

log = logging.getLogger(__name__)

_INT_SCALE = 1e7  # largest finite weight maps to this many integer units


@dataclass(frozen=True)
class OrToolsModel:
    """An OR-Tools routing model of a validated problem (see the module docstring).

    Attributes
    ----------
    manager, routing
        OR-Tools' ``RoutingIndexManager`` and ``RoutingModel``.
    finite : (N, N) bool ndarray
        The real edges (a route that uses any other edge is infeasible).
    missing_edge_cost : int
        The integer cost of a missing edge: a solution costing less uses none.
    """

    manager: object
    routing: object
    finite: np.ndarray
    missing_edge_cost: int

    def routes(self, solution) -> list[list[int]]:
        """The n routes (vertex lists, start first) of an OR-Tools solution."""
        routing, manager = self.routing, self.manager
        routes = []
        for k in range(routing.vehicles()):
            index = routing.Start(k)
            path = []
            while not routing.IsEnd(index):
                path.append(int(manager.IndexToNode(index)))
                index = solution.Value(routing.NextVar(index))
            routes.append(path)
        return routes

    def missing_edges(self, routes) -> int:
        """How many edges of the routes are not real edges."""
        f = self.finite
        return sum(1 for r in routes for u, v in zip(r[:-1], r[1:], strict=True) if not f[u, v])


def _import_ortools():
    try:
        from ortools.constraint_solver import pywrapcp, routing_enums_pb2
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError(
            "backend='ortools' needs OR-Tools: pip install 'windward[ortools]'"
        ) from exc
    return pywrapcp, routing_enums_pb2


def build_model(
    a: np.ndarray, starts: list[int], goals: list[int], interior: list[int]
) -> OrToolsModel:
    """The OR-Tools routing model of a validated problem (arguments as :func:`ortools_plan`)."""
    pywrapcp, _ = _import_ortools()
    N, n = len(a), len(starts)
    end = N
    finite = np.isfinite(a)
    np.fill_diagonal(finite, False)
    finite[:, starts] = False  # nothing enters a start
    scale_ref = max(float(a[finite].max()) if finite.any() else 1.0,
                    float(np.diag(a)[interior].max()) if interior else 1.0, 1e-12)
    scale = _INT_SCALE / scale_ref
    # a missing edge is not removed from the successor domains but costs more than any
    # real route system: with hard domains OR-Tools' first-solution search fails on
    # sparse k-NN graphs (measured: no solution in 5 s on 50 targets); a plan that
    # still uses one is rejected by ortools_plan
    big = int(10 * (N + 2) * _INT_SCALE)
    M = np.full((N + 1, N + 1), big, dtype=np.int64)
    M[:N, :N][finite] = np.rint(a[finite] * scale).astype(np.int64)
    M[:, end] = 0  # X -> dummy end: only goals may take it (domains below)

    manager = pywrapcp.RoutingIndexManager(N + 1, n, list(starts), [end] * n)
    routing = pywrapcp.RoutingModel(manager)
    transit = routing.RegisterTransitMatrix(M.tolist())
    routing.SetArcCostEvaluatorOfAllVehicles(transit)
    for i in interior:
        penalty = int(np.rint(a[i, i] * scale))
        routing.AddDisjunction([manager.NodeToIndex(i)], penalty)
    end_indices = [routing.End(k) for k in range(n)]
    goal_set = set(goals)
    start_set = set(starts)
    interior_set = set(interior)
    successors = [manager.NodeToIndex(v) for v in range(N) if v not in start_set]
    for u in range(N):
        idx = manager.NodeToIndex(u)
        if u in goal_set:
            routing.NextVar(idx).SetValues(end_indices)  # a goal ends its route
        else:
            # never straight to the end; an inactive (dropped) interior node points to itself
            routing.NextVar(idx).SetValues([v for v in successors if v != idx or u in interior_set])
    return OrToolsModel(manager, routing, finite, big)


def search_parameters(time_limit_s: float, first_solution_strategy: str = "PATH_CHEAPEST_ARC"):
    """OR-Tools search parameters: the first-solution strategy, then guided local search
    within ``time_limit_s``."""
    pywrapcp, routing_enums_pb2 = _import_ortools()
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = getattr(
        routing_enums_pb2.FirstSolutionStrategy, first_solution_strategy
    )
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    )
    params.time_limit.FromMilliseconds(max(1, int(round(time_limit_s * 1000))))
    return params


def ortools_plan(
    a: np.ndarray,
    starts: list[int],
    goals: list[int],
    interior: list[int],
    *,
    time_limit_s: float = 1.0,
    first_solution_strategy: str = "PATH_CHEAPEST_ARC",
) -> RoutePlan:
    """Solve the prize-collecting multi-path problem with OR-Tools routing.

    Parameters
    ----------
    a : (N, N) ndarray
        Validated adjacency matrix (see :func:`windward.routing.plan_routes`).
    starts, goals, interior : lists of int
        Vertex roles (validated, disjoint).
    time_limit_s : float
        Search time limit (s), guided local search after the first solution.
    first_solution_strategy : str
        Name of an OR-Tools ``FirstSolutionStrategy`` (default path-cheapest-arc).

    Returns
    -------
    RoutePlan
        With the assignment's optimum (eq. 7) as ``lower_bound``.

    Raises
    ------
    NoRouteError
        If no vertex-disjoint start-goal system exists (checked by the assignment first).
    RuntimeError
        If OR-Tools finds no solution within the time limit, or its best one
        still uses a missing edge (missing edges are priced, not forbidden, see
        :func:`build_model`).
    ImportError
        If OR-Tools is not installed.
    """
    if not (np.isfinite(time_limit_s) and time_limit_s > 0):
        raise ValueError(f"time_limit_s must be finite and > 0, got {time_limit_s}")
    _import_ortools()
    C, _, _ = bipartite_matrix(a, starts, goals, interior)
    col = solve_assignment(C)
    if col is None:
        raise no_route_error(C, starts)
    lower_bound = float(C[np.arange(len(C)), col].sum())

    model = build_model(a, starts, goals, interior)
    params = search_parameters(time_limit_s, first_solution_strategy)
    t1 = time.perf_counter()
    solution = model.routing.SolveWithParameters(params)
    t2 = time.perf_counter()
    if solution is None:
        raise RuntimeError(
            f"OR-Tools found no routing solution within {time_limit_s:g} s "
            f"(status {model.routing.status()}) although the assignment shows one exists"
        )
    routes = model.routes(solution)
    missing = model.missing_edges(routes)
    if missing:
        raise RuntimeError(
            f"OR-Tools' best plan within {time_limit_s:g} s still uses {missing} missing "
            "edge(s); give it more time"
        )
    visited = {v for r in routes for v in r}
    unvisited = [v for v in interior if v not in visited]
    cost = route_cost(a, routes, unvisited)
    log.debug("OR-Tools: cost %.6g, bound %.6g, %.3f s", cost, lower_bound, t2 - t1)
    return RoutePlan(routes, cost, min(lower_bound, cost), unvisited)
