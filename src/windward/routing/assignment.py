"""Multi-vehicle routing by optimal assignment (Sect. 3.1), with subtour repair.

The assignment. A minimum-cost perfect matching of the bipartite matrix
(:func:`~windward.routing.problem.bipartite_matrix`, Fig. 3, eqs. 2-6), read as a
successor map, is one path from every start to a goal plus, for every other
interior vertex, either a self-match (unvisited, paying its vertex weight) or a
place on a cycle among interior vertices. Every route system is such a matching,
so the matching's value (eq. 7) is a lower bound on the optimal cost.

Subtours. With positive vertex weights the matching may close cycles (subtours)
that no vehicle visits, and pays only their edges. The paper is silent on this; we
splice every cycle into a route where that lowers the cost, otherwise its vertices
become unvisited and are paid. The search of :mod:`~windward.routing.search` then
polishes the plan, so ``cost - lower_bound`` is the plan's own optimality gap.
"""

from __future__ import annotations

import logging

import numpy as np

from windward.jit import jit
from windward.routing.problem import (
    NoRouteError,
    RoutePlan,
    bipartite_matrix,
    no_route_error,
    plan_routes,
    route_cost,
    solve_assignment,
)
from windward.routing.search import (
    PlanState,
    branch_and_bound,
    has_edge,
    kick_descent,
    local_search,
)

# RoutePlan, NoRouteError, plan_routes and route_cost are re-exported: their home was
# this module before the restructure (issue 10).
__all__ = ["assignment_plan", "splice_cycles", "RoutePlan", "NoRouteError", "plan_routes",
           "route_cost"]

log = logging.getLogger(__name__)
_jit = jit()

_KICK_MAX_INTERIOR = 30  # perturbation rounds (one local search per vertex) up to this size
_BNB_MAX_INTERIOR = 60  # exact branch and bound on subtours up to this size ...
_BNB_MAX_NODES = 200  # ... within this many assignment solves


def splice_cycles(P: PlanState, cycles: list[list[int]], a: np.ndarray) -> int:
    """Splice every subtour into the cheapest route position when that beats paying its
    vertex weights; returns how many were spliced (the rest stays unvisited)."""
    spliced = 0
    diag = np.diag(a)
    for cyc in cycles:
        c = np.asarray(cyc)
        # break the cycle at edge c[t] -> c[t+1]: enter at c[t+1]
        entries = np.concatenate((c[1:], c[:1]))
        cyc_cost = float(a[c, entries].sum())
        inner = cyc_cost - a[c, entries]  # (L,) cost of the path c[t+1] .. c[t]
        unvisited_cost = float(diag[c].sum())
        best, best_u, best_t = _cheapest_splice(P.a, P.inn_ptr, P.inn_idx, P.nxt, P.route, c,
                                                entries, inner)
        if best < unvisited_cost - P.eps:
            u = int(best_u)
            for x in np.roll(c, -(best_t + 1)).tolist():  # c[t+1], ..., c[t]
                P.insert(x, u)
                u = x
            spliced += 1
    return spliced


@_jit
def _cheapest_splice(a, inn_ptr, inn_idx, nxt, route, cyc, entries, inner):
    """The cheapest routed edge u -> v to put the path ``entries[t]`` .. ``cyc[t]`` of a
    cycle between (its cost added, t): only the routed in-neighbours u of an entry can take
    it (other insertions cost inf); ties go to the smallest u, then the smallest t."""
    best, best_u, best_t = np.inf, -1, -1
    for t in range(len(cyc)):
        x, y = entries[t], cyc[t]  # enter at x, exit from y to v
        for k in range(inn_ptr[x], inn_ptr[x + 1]):
            u = inn_idx[k]
            v = nxt[u]
            if route[u] < 0 or v == -1 or not has_edge(a, y, v):
                continue
            d = a[u, x] + inner[t] + a[y, v] - a[u, v]
            if d < best or (d == best and (u < best_u or (u == best_u and t < best_t))):
                best, best_u, best_t = d, u, t
    return best, best_u, best_t


def assignment_plan(
    a: np.ndarray, starts: list[int], goals: list[int], interior: list[int], *, improve: bool = True
) -> RoutePlan:
    """The paper's router on a validated problem: assignment, subtour splicing and (with
    ``improve``) the local search and branch and bound of :mod:`windward.routing.search`."""
    C, rows, cols = bipartite_matrix(a, starts, goals, interior)
    # solved first: a matching test before it (route_matching, 0.3 ms at 200 targets, most
    # of it building the sparse pattern) costs more on the events that succeed than it
    # saves on those that fail (a failing dense solve is about as cheap)
    col = solve_assignment(C)
    if col is None:
        raise no_route_error(C, starts)
    lower_bound = float(C[np.arange(len(C)), col].sum())
    succ = {rows[r]: cols[c] for r, c in enumerate(col)}

    P = PlanState(a, starts, goals, interior)
    for rid, s in enumerate(starts):
        path = [s]
        while path[-1] not in P.goals:
            path.append(succ[path[-1]])
        P.set_route(rid, path)
    # what is left among the interior vertices: self-matches (unvisited) and cycles
    seen = {v for v in interior if P.route[v] >= 0}
    cycles = []
    for v in interior:
        if v in seen or succ[v] == v:
            continue
        cyc = [v]
        seen.add(v)
        x = succ[v]
        while x != v:
            cyc.append(x)
            seen.add(x)
            x = succ[x]
        cycles.append(cyc)
    if cycles:
        n_spliced = splice_cycles(P, cycles, a)
        log.debug("assignment closed %d subtours; %d spliced", len(cycles), n_spliced)
    proven = not cycles  # a subtour-free matching is an optimal route system
    if improve and not proven:
        local_search(P, interior)
        if len(interior) <= _KICK_MAX_INTERIOR:
            kick_descent(P, interior)
        if len(interior) <= _BNB_MAX_INTERIOR:
            col_bb, proven = branch_and_bound(C, len(interior), P.cost(), _BNB_MAX_NODES, P.eps)
            if col_bb is not None:
                succ = {rows[r]: cols[c] for r, c in enumerate(col_bb)}
                for v in interior:
                    P.nxt[v] = P.prv[v] = P.route[v] = -1
                for rid, s in enumerate(starts):
                    path = [s]
                    while path[-1] not in P.goals:
                        path.append(succ[path[-1]])
                    P.set_route(rid, path)
    routes = P.paths()
    unvisited = [v for v in interior if P.route[v] < 0]
    cost = route_cost(a, routes, unvisited)
    # the bound holds exactly; guard against float round-off in the sums
    return RoutePlan(routes, cost, min(lower_bound, cost), unvisited, proven)
