"""Multi-vehicle routing by optimal assignment (Sect. 3.1), with subtour repair.

The problem. A is an (N, N) adjacency matrix: A[i, j] the weight of edge i -> j
(inf = no edge) and A[i, i] = delta_i, the vertex weight of interior vertex i
(Sect. 3.1, eq. 5). Given n distinct starts and n distinct goals, find n
vertex-disjoint paths, each from a start to a goal, through some interior
vertices, minimising

    cost = sum of the paths' edge weights + sum of delta_i over unvisited interior i.

The assignment. Rows = interior vertices + starts, columns = interior vertices +
goals, C[i, j] = A[i, j] and C[i, i] = delta_i (the bipartite graph of Fig. 3,
eqs. 2-6). A minimum-cost perfect matching, read as a successor map, is one
path from every start to a goal plus, for every other interior vertex, either a
self-match (unvisited, paying delta_i) or a place on a cycle among interior
vertices. Every route system is such a matching, so the matching's value (eq. 7)
is a lower bound on the optimal cost.

Subtours. With delta_i > 0 the matching may close cycles (subtours) that no
vehicle visits, and pays only their edges. The paper is silent on this; we
splice every cycle into a route where that lowers the cost, otherwise its
vertices become unvisited and are paid. A short local search (insertion,
removal, relocation, swap with an unvisited vertex, exchange of two visited
vertices, or-opt of short segments, and tail exchange between routes) then
polishes the plan, so ``cost - lower_bound`` is the plan's own optimality gap.
On small instances (the paper's size) a deterministic perturbation round and a
branch and bound on the subtours (assignment relaxation, as for the asymmetric
TSP) follow, which usually prove the plan optimal.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linear_sum_assignment
from scipy.sparse.csgraph import min_weight_full_bipartite_matching

__all__ = ["RoutePlan", "NoRouteError", "plan_routes", "route_cost", "assignment_bound"]

log = logging.getLogger(__name__)

_EPS = 1e-9  # a move must gain more than this (relative to the cost scale) to be taken
_DENSE_MAX = 256  # up to this size the dense solver is faster than the sparse one
_KICK_MAX_INTERIOR = 30  # perturbation rounds (one local search per vertex) up to this size
_BNB_MAX_INTERIOR = 60  # exact branch and bound on subtours up to this size ...
_BNB_MAX_NODES = 200  # ... within this many assignment solves


class NoRouteError(ValueError):
    """No system of vertex-disjoint paths joins every start to a distinct goal.

    Attributes
    ----------
    unserved : list of int
        Starts left without a route in a system serving as many starts as possible.
    """

    def __init__(self, message: str, unserved: Sequence[int] = ()):
        super().__init__(message)
        self.unserved = list(unserved)


@dataclass(frozen=True)
class RoutePlan:
    """Routes of the team, one per start (Sect. 3.1).

    Attributes
    ----------
    routes : list of n lists of int
        ``routes[k]`` starts at ``starts[k]`` and ends at a goal; every goal ends
        exactly one route; routes share no vertex.
    cost : float
        Sum of the routes' edge weights plus delta_i = A[i, i] of every unvisited interior vertex.
    lower_bound : float
        Optimal value of the assignment on the bipartite graph of Sect. 3.1 (eq. 7), <= cost.
    unvisited : list of int
        Interior vertices on no route, ascending.
    proven_optimal : bool
        True when the plan is known to be optimal (the assignment closed no
        subtour, or the branch and bound on subtours finished).
    """

    routes: list[list[int]]
    cost: float
    lower_bound: float
    unvisited: list[int]
    proven_optimal: bool = False

    @property
    def gap(self) -> float:
        """Relative optimality gap ``(cost - lower_bound) / max(cost, tiny)``, in [0, 1]."""
        return (self.cost - self.lower_bound) / max(abs(self.cost), 1e-300)


# --------------------------------------------------------------------------- validation


def _validate(A, starts, goals) -> tuple[np.ndarray, list[int], list[int], list[int]]:
    a = np.asarray(A, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"A must be a square (N, N) matrix, got shape {a.shape}")
    if np.isnan(a).any():
        i, j = np.argwhere(np.isnan(a))[0]
        raise ValueError(f"A holds NaN (first at A[{i}, {j}])")
    if (a < 0).any():
        i, j = np.argwhere(a < 0)[0]
        raise ValueError(f"A must be >= 0 (inf = no edge); A[{i}, {j}] = {a[i, j]:g}")
    N = len(a)

    def indices(x, name: str) -> list[int]:
        arr = np.asarray(x)
        if arr.ndim != 1 or len(arr) == 0:
            raise ValueError(f"{name} must be a non-empty 1-D sequence of vertex indices")
        if not np.issubdtype(arr.dtype, np.integer):
            if not np.issubdtype(arr.dtype, np.floating) or np.any(arr != np.round(arr)):
                raise ValueError(f"{name} must hold integer vertex indices, got {arr.tolist()}")
        out = [int(v) for v in arr]
        bad = [v for v in out if not 0 <= v < N]
        if bad:
            raise ValueError(f"{name} {bad} out of range for A with {N} vertices")
        if len(set(out)) != len(out):
            raise ValueError(f"{name} must be distinct, got {out}")
        return out

    s = indices(starts, "starts")
    g = indices(goals, "goals")
    if len(s) != len(g):
        raise ValueError(f"need as many goals as starts, got {len(s)} starts and {len(g)} goals")
    both = sorted(set(s) & set(g))
    if both:
        raise ValueError(f"starts and goals must be disjoint; both hold {both}")
    ends = set(s) | set(g)
    interior = [v for v in range(N) if v not in ends]
    if interior:
        d = a[interior, interior]
        if not np.all(np.isfinite(d)):
            bad = [interior[i] for i in np.flatnonzero(~np.isfinite(d))]
            raise ValueError(f"vertex weights A[i, i] of interior vertices {bad} must be finite")
    return a, s, g, interior


# --------------------------------------------------------------------------- assignment


def _bipartite(a: np.ndarray, starts, goals, interior) -> tuple[np.ndarray, list, list]:
    rows = interior + starts
    cols = interior + goals
    return a[np.ix_(rows, cols)], rows, cols


def _solve_assignment(C: np.ndarray) -> np.ndarray | None:
    """Column of each row in a min-cost perfect matching of C (inf = forbidden); None if none."""
    if len(C) <= _DENSE_MAX:
        try:
            r, c = linear_sum_assignment(C)
        except ValueError:
            return None
        col = np.empty(len(C), dtype=np.intp)
        col[r] = c
        return col
    finite = np.isfinite(C)
    ri, ci = np.nonzero(finite)
    # + 1: every weight strictly positive so no edge is read as an explicit zero; a perfect
    # matching has exactly len(C) edges, so the shift does not change the optimum
    biadj = sp.csr_matrix((C[ri, ci] + 1.0, (ri, ci)), shape=C.shape)
    try:
        r, c = min_weight_full_bipartite_matching(biadj)
    except ValueError:
        return None
    col = np.empty(len(C), dtype=np.intp)
    col[r] = c
    return col


def _unserved_starts(C: np.ndarray, n: int, starts: list[int]) -> list[int]:
    """Starts dropped by a route system serving as many starts as possible.

    A start may take one of n dummy columns at cost 1 (all real edges cost 0);
    the minimum number of dummies used is n minus the largest number of
    vertex-disjoint start-goal paths.
    """
    size = len(C)
    ext = np.full((size, size + n), np.inf)
    ext[:, :size] = np.where(np.isfinite(C), 0.0, np.inf)
    ext[size - n :, size:] = 1.0
    r, c = linear_sum_assignment(ext)
    return sorted(starts[ri - (size - n)] for ri, ci in zip(r, c, strict=True) if ci >= size)


def assignment_bound(A, starts, goals) -> float:
    """The optimal value of the assignment of Sect. 3.1 (eq. 7), a lower bound on any plan.

    Raises
    ------
    NoRouteError
        If no vertex-disjoint start-goal system exists.
    """
    a, s, g, interior = _validate(A, starts, goals)
    C, _, _ = _bipartite(a, s, g, interior)
    col = _solve_assignment(C)
    if col is None:
        _raise_no_route(C, s)
    return float(C[np.arange(len(C)), col].sum())


def _raise_no_route(C: np.ndarray, starts: list[int]):
    unserved = _unserved_starts(C, len(starts), starts)
    raise NoRouteError(
        f"no vertex-disjoint routes join every start to a distinct goal: starts {unserved} "
        f"cannot be served (at most {len(starts) - len(unserved)} of {len(starts)} routes exist)",
        unserved,
    )


def route_cost(A, routes: Sequence[Sequence[int]], interior_unvisited: Sequence[int]) -> float:
    """Cost of a plan: edge weights along the routes + A[i, i] of the unvisited vertices."""
    a = np.asarray(A, dtype=float)
    total = 0.0
    for r in routes:
        for u, v in zip(r[:-1], r[1:], strict=True):
            total += a[u, v]
    return float(total + sum(a[i, i] for i in interior_unvisited))


# --------------------------------------------------------------------------- plan state


class _Plan:
    """Routes as doubly linked lists over the vertices, with the edge weights in dicts.

    ``nxt[v]`` / ``prv[v]`` = successor / predecessor on its route (-1 at the
    ends), ``route[v]`` = route id or -1 (unvisited interior vertex).
    """

    def __init__(self, a: np.ndarray, starts, goals, interior):
        N = len(a)
        self.N = N
        finite = np.isfinite(a)
        np.fill_diagonal(finite, False)
        ri, ci = np.nonzero(finite)
        w = a[ri, ci]
        self.out: list[dict[int, float]] = [{} for _ in range(N)]
        self.inn: list[dict[int, float]] = [{} for _ in range(N)]
        for u, v, x in zip(ri.tolist(), ci.tolist(), w.tolist(), strict=True):
            self.out[u][v] = x
            self.inn[v][u] = x
        self.prize = np.diag(a).tolist()
        self.is_interior = [False] * N
        for v in interior:
            self.is_interior[v] = True
        self.starts = list(starts)
        self.goals = set(goals)
        self.nxt = [-1] * N
        self.prv = [-1] * N
        self.route = [-1] * N
        scale = float(np.max(np.abs(w))) if len(w) else 1.0
        self.eps = _EPS * max(scale, 1.0)

    def set_route(self, rid: int, path: list[int]) -> None:
        for k, v in enumerate(path):
            self.route[v] = rid
            self.prv[v] = path[k - 1] if k else -1
            self.nxt[v] = path[k + 1] if k + 1 < len(path) else -1

    def paths(self) -> list[list[int]]:
        out = []
        for s in self.starts:
            p = [s]
            while self.nxt[p[-1]] != -1:
                p.append(self.nxt[p[-1]])
            out.append(p)
        return out

    def cost(self) -> float:
        total = 0.0
        for v in range(self.N):
            if self.route[v] >= 0:
                if self.nxt[v] != -1:
                    total += self.out[v][self.nxt[v]]
            elif self.is_interior[v]:
                total += self.prize[v]
        return total

    def snapshot(self) -> tuple[list[int], list[int], list[int]]:
        return self.nxt[:], self.prv[:], self.route[:]

    def restore(self, state: tuple[list[int], list[int], list[int]]) -> None:
        self.nxt, self.prv, self.route = (x[:] for x in state)

    # -- elementary edits (callers check feasibility and gain) -----------------

    def _link(self, u: int, v: int) -> None:
        self.nxt[u] = v
        self.prv[v] = u

    def insert(self, i: int, u: int) -> None:
        """Insert unvisited i after u."""
        v = self.nxt[u]
        self._link(u, i)
        self._link(i, v)
        self.route[i] = self.route[u]

    def remove(self, i: int) -> None:
        u, v = self.prv[i], self.nxt[i]
        self._link(u, v)
        self.nxt[i] = self.prv[i] = self.route[i] = -1

    def relabel_from(self, v: int, rid: int) -> None:
        while v != -1:
            self.route[v] = rid
            v = self.nxt[v]


def _insertion_cost(P: _Plan, i: int, skip_u: int = -1) -> tuple[float, int]:
    """Cheapest place to insert i after a routed vertex u != skip_u: (extra cost, u).

    For a routed i, pass ``skip_u = prv[i]``: the pairs touching i are then not considered.
    """
    best, best_u = np.inf, -1
    out_i = P.out[i]
    for u, wui in P.inn[i].items():
        if P.route[u] < 0 or u == skip_u:
            continue
        v = P.nxt[u]
        if v == -1:
            continue
        wiv = out_i.get(v)
        if wiv is None:
            continue
        d = wui + wiv - P.out[u].get(v, np.inf)
        if d < best:
            best, best_u = d, u
    return best, best_u


def _try_vertex_moves(P: _Plan, i: int) -> bool:
    """Best improving move for interior vertex i; applies it. True if one was applied."""
    eps = P.eps
    if P.route[i] < 0:
        # insertion of an unvisited vertex, alone or followed by an unvisited successor j
        d, u = _insertion_cost(P, i)
        best, move = d - P.prize[i], (u, -1)
        for j, wij in P.out[i].items():
            if P.route[j] >= 0 or not P.is_interior[j]:
                continue
            out_j = P.out[j]
            for x, wxi in P.inn[i].items():
                if P.route[x] < 0:
                    continue
                y = P.nxt[x]
                wjy = out_j.get(y)
                if wjy is None:
                    continue
                d2 = wxi + wij + wjy - P.out[x][y] - P.prize[i] - P.prize[j]
                if d2 < best:
                    best, move = d2, (x, j)
        if move[0] >= 0 and best < -eps:
            P.insert(i, move[0])
            if move[1] >= 0:
                P.insert(move[1], i)
            return True
        return False
    u, v = P.prv[i], P.nxt[i]
    removal_gain = P.out[u][i] + P.out[i][v]
    wuv = P.out[u].get(v)
    best, move = -eps, None
    if wuv is not None:
        # removal: leave i unvisited
        d = wuv + P.prize[i] - removal_gain
        if d < best:
            best, move = d, ("remove",)
        # relocation to the cheapest other position
        ins, x = _insertion_cost(P, i, skip_u=u)
        if x >= 0:
            d = wuv - removal_gain + ins
            if d < best:
                best, move = d, ("relocate", x)
    # swap with an unvisited vertex j taking i's place
    out_u = P.out[u]
    for j, wuj in out_u.items():
        if j == i or P.route[j] >= 0 or not P.is_interior[j]:
            continue
        wjv = P.out[j].get(v)
        if wjv is None:
            continue
        d = wuj + wjv + P.prize[i] - removal_gain - P.prize[j]
        if d < best:
            best, move = d, ("swap", j)
    # exchange with a visited interior vertex j (not adjacent to i)
    for j, wuj in out_u.items():
        if j == i or j == v or P.route[j] < 0 or not P.is_interior[j]:
            continue
        u2, v2 = P.prv[j], P.nxt[j]
        if u2 == i or v2 == i:
            continue
        wjv = P.out[j].get(v)
        wu2i = P.out[u2].get(i)
        wiv2 = P.out[i].get(v2)
        if wjv is None or wu2i is None or wiv2 is None:
            continue
        d = wuj + wjv + wu2i + wiv2 - removal_gain - P.out[u2][j] - P.out[j][v2]
        if d < best:
            best, move = d, ("exchange", j)
    if move is None:
        return False
    kind = move[0]
    if kind == "remove":
        P.remove(i)
    elif kind == "relocate":
        P.remove(i)
        P.insert(i, move[1])
    elif kind == "swap":
        j = move[1]
        P.remove(i)
        P.insert(j, u)
    else:
        j = move[1]
        u2 = P.prv[j]
        P.remove(i)
        P.remove(j)
        P.insert(j, u)
        P.insert(i, u2)
    return True


def _try_tail_exchange(P: _Plan, a: int, force: bool = False) -> bool:
    """2-opt* between routes: a -> b and c -> d become a -> d and c -> b (tails swapped).

    With ``force`` the best exchange is applied even when it does not improve (a kick).
    """
    b = P.nxt[a]
    if b == -1:
        return False
    ra = P.route[a]
    wab = P.out[a][b]
    best, best_d = (np.inf if force else -P.eps), -1
    for d, wad in P.out[a].items():
        rd = P.route[d]
        if rd < 0 or rd == ra:
            continue
        c = P.prv[d]
        if c == -1:
            continue
        wcb = P.out[c].get(b)
        if wcb is None:
            continue
        gain = wad + wcb - wab - P.out[c][d]
        if gain < best:
            best, best_d = gain, d
    if best_d < 0:
        return False
    d = best_d
    c = P.prv[d]
    rd = P.route[d]
    P._link(a, d)
    P._link(c, b)
    P.relabel_from(d, ra)
    P.relabel_from(b, rd)
    return True


def _try_or_opt(P: _Plan, i: int, length: int) -> bool:
    """Move the segment of ``length`` interior vertices starting at i elsewhere (same
    orientation), or drop it when that is cheaper."""
    seg = [i]
    while len(seg) < length:
        x = P.nxt[seg[-1]]
        if x == -1 or not P.is_interior[x]:
            return False
        seg.append(x)
    first, last = seg[0], seg[-1]
    u, v = P.prv[first], P.nxt[last]
    wuv = P.out[u].get(v)
    if wuv is None:
        return False
    inner = sum(P.out[seg[k]][seg[k + 1]] for k in range(length - 1))
    removal_gain = P.out[u][first] + inner + P.out[last][v] - wuv
    best, best_x = -P.eps, -1
    out_last = P.out[last]
    segset = set(seg)
    for x, wxf in P.inn[first].items():
        if P.route[x] < 0 or x in segset or x == u:
            continue
        y = P.nxt[x]
        if y == -1 or y in segset:
            continue
        wly = out_last.get(y)
        if wly is None:
            continue
        d = wxf + inner + wly - P.out[x].get(y, np.inf) - removal_gain
        if d < best:
            best, best_x = d, x
    drop = sum(P.prize[s] for s in seg) - removal_gain
    if drop < best:
        # dropping the whole segment (a single removal may not pay, the pair may)
        P._link(u, v)
        for s in seg:
            P.nxt[s] = P.prv[s] = P.route[s] = -1
        return True
    if best_x < 0:
        return False
    x = best_x
    y = P.nxt[x]
    P._link(u, v)
    P._link(x, first)
    P._link(last, y)
    rid = P.route[x]
    for s in seg:
        P.route[s] = rid
    return True


def _local_search(P: _Plan, interior: list[int], max_passes: int = 50) -> int:
    """First-improvement descent over all move types until no move improves."""
    passes = 0
    while passes < max_passes:
        passes += 1
        improved = False
        for i in interior:
            while _try_vertex_moves(P, i):
                improved = True
        for i in interior:
            if P.route[i] >= 0:
                for length in (2, 3):
                    if _try_or_opt(P, i, length):
                        improved = True
        for v in range(P.N):
            if P.route[v] >= 0 and P.nxt[v] != -1:
                while _try_tail_exchange(P, v):
                    improved = True
        if not improved:
            break
    return passes


def _kick_descent(P: _Plan, interior: list[int]) -> int:
    """Deterministic perturbation: for each interior vertex, force it onto (or off) the
    routes, descend, and keep the result when it beats the best plan so far.

    Escapes the local optima where a chain of unvisited vertices only pays when
    inserted together. Returns the number of kicks that improved the plan.
    """
    best_cost = P.cost()
    best_state = P.snapshot()
    improved = 0
    kicks = [("vertex", i) for i in interior] + [("tails", v) for v in range(P.N)]
    for kind, i in kicks:
        if kind == "tails":
            if P.route[i] < 0 or not _try_tail_exchange(P, i, force=True):
                continue
        elif P.route[i] < 0:
            d, u = _insertion_cost(P, i)
            if u < 0:
                continue
            P.insert(i, u)
        else:
            u, v = P.prv[i], P.nxt[i]
            if v not in P.out[u]:
                continue
            P.remove(i)
        _local_search(P, interior)
        c = P.cost()
        if c < best_cost - P.eps:
            best_cost, best_state = c, P.snapshot()
            improved += 1
        else:
            P.restore(best_state)
    return improved


def _splice_cycles(P: _Plan, cycles: list[list[int]], a: np.ndarray) -> int:
    """Splice every subtour into the cheapest route position when that beats paying its
    vertex weights; returns how many were spliced (the rest stays unvisited)."""
    spliced = 0
    for cyc in cycles:
        L = len(cyc)
        c = np.asarray(cyc)
        entries = np.roll(c, -1)  # break the cycle at edge c[t] -> c[t+1]: enter at c[t+1]
        exits = c
        cyc_cost = float(a[c, entries].sum())
        inner = cyc_cost - a[c, entries]  # (L,) cost of the path c[t+1] .. c[t]
        unvisited_cost = float(np.diag(a)[c].sum())
        pairs = [(u, P.nxt[u]) for u in range(P.N) if P.route[u] >= 0 and P.nxt[u] != -1]
        U = np.array([p[0] for p in pairs])
        V = np.array([p[1] for p in pairs])
        delta = (
            a[U[:, None], entries[None, :]] + inner[None, :] + a[exits[None, :], V[:, None]]
            - a[U, V][:, None]
        )
        k = int(np.argmin(delta))
        e, t = divmod(k, L)
        if delta[e, t] < unvisited_cost - P.eps:
            u = int(U[e])
            order = [int(x) for x in np.roll(c, -(t + 1))]  # c[t+1], ..., c[t]
            for x in order:
                P.insert(x, u)
                u = x
            spliced += 1
    return spliced


def _matching_cycles(col: np.ndarray, n_interior: int) -> list[list[int]]:
    """Cycles of length >= 2 among the interior rows of a matching (row r -> column col[r];
    interior vertex r has row r and column r)."""
    seen = np.zeros(n_interior, dtype=bool)
    cycles = []
    for r in range(n_interior):
        if seen[r] or col[r] == r:
            continue
        path = [r]
        seen[r] = True
        x = int(col[r])
        while x < n_interior and not seen[x]:
            seen[x] = True
            path.append(x)
            x = int(col[x])
        if x < n_interior and x in path:
            cycles.append(path[path.index(x):])
    return cycles


def _branch_and_bound(
    C: np.ndarray, n_interior: int, upper: float, max_nodes: int, eps: float
) -> tuple[np.ndarray | None, bool]:
    """Assignment-based branch and bound on subtours (Carpaneto-Toth style, as for the ATSP).

    Each node solves the assignment with some bipartite edges forbidden or forced;
    a node whose matching has no subtour is a route system whose cost equals the
    matching's value. Children of a node split its shortest subtour e_1..e_L: child
    t forbids e_t and forces e_1..e_{t-1}, a partition of the node's solutions.

    Returns
    -------
    col : ndarray or None
        The best subtour-free matching found cheaper than ``upper`` (None if none).
    proven : bool
        True when the search finished: nothing cheaper than the result exists.
    """
    import heapq

    best = None
    col0 = _solve_assignment(C)
    heap = [(float(C[np.arange(len(C)), col0].sum()), 0, (), (), col0)]
    counter = 1
    nodes = 0
    while heap:
        lb, _, forbid, force, col = heapq.heappop(heap)
        if lb >= upper - eps:
            return best, True
        nodes += 1
        if nodes > max_nodes:
            return best, False
        cycles = _matching_cycles(col, n_interior)
        cyc = min(cycles, key=len)
        edges = [(cyc[t], cyc[(t + 1) % len(cyc)]) for t in range(len(cyc))]
        for t, e in enumerate(edges):
            child_forbid = forbid + (e,)
            child_force = force + tuple(edges[:t])
            Cm = C.copy()
            for r, c in child_force:
                keep = Cm[r, c]
                Cm[r, :] = np.inf
                Cm[:, c] = np.inf
                Cm[r, c] = keep
            for r, c in child_forbid:
                Cm[r, c] = np.inf
            child = _solve_assignment(Cm)
            if child is None:
                continue
            value = float(C[np.arange(len(C)), child].sum())
            if value >= upper - eps:
                continue
            if not _matching_cycles(child, n_interior):
                best, upper = child, value
            else:
                heapq.heappush(heap, (value, counter, child_forbid, child_force, child))
                counter += 1
    return best, True


# --------------------------------------------------------------------------- the router


def _assignment_plan(
    a: np.ndarray, starts: list[int], goals: list[int], interior: list[int], improve: bool
) -> RoutePlan:
    C, rows, cols = _bipartite(a, starts, goals, interior)
    col = _solve_assignment(C)
    if col is None:
        _raise_no_route(C, starts)
    lower_bound = float(C[np.arange(len(C)), col].sum())
    succ = {rows[r]: cols[c] for r, c in enumerate(col)}

    P = _Plan(a, starts, goals, interior)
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
        n_spliced = _splice_cycles(P, cycles, a)
        log.debug("assignment closed %d subtours; %d spliced", len(cycles), n_spliced)
    proven = not cycles  # a subtour-free matching is an optimal route system
    if improve and not proven:
        _local_search(P, interior)
        if len(interior) <= _KICK_MAX_INTERIOR:
            _kick_descent(P, interior)
        if len(interior) <= _BNB_MAX_INTERIOR:
            col_bb, proven = _branch_and_bound(C, len(interior), P.cost(), _BNB_MAX_NODES, P.eps)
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


def plan_routes(
    A,
    starts: Sequence[int],
    goals: Sequence[int],
    backend: str = "assignment",
    *,
    time_limit_s: float = 1.0,
    improve: bool = True,
) -> RoutePlan:
    """Interference-free routes from every start to a distinct goal (Sect. 3.1).

    Parameters
    ----------
    A : (N, N) array_like
        A[i, j] = weight of edge i -> j (>= 0, inf = no edge); A[i, i] = delta_i,
        the vertex weight of interior vertex i (eq. 5), the penalty for leaving
        it unvisited. Diagonal entries of starts and goals are ignored.
    starts, goals : sequences of n int
        Distinct vertex indices, starts disjoint from goals; every other vertex is interior.
    backend : {"assignment", "ortools"}
        "assignment": SciPy's optimal assignment on the bipartite graph of
        Sect. 3.1, subtour splicing, then local search. "ortools": the same
        prize-collecting problem solved by OR-Tools routing within ``time_limit_s``.
    time_limit_s : float
        Time limit of the OR-Tools backend (s).
    improve : bool
        Run the local search after the assignment (assignment backend only);
        False gives the spliced assignment alone.

    Returns
    -------
    RoutePlan
        ``routes[k][0] == starts[k]``; ``lower_bound`` = the assignment's optimum (eq. 7).

    Raises
    ------
    NoRouteError
        If no vertex-disjoint start-goal system exists; names the starts that cannot be served.
    ValueError
        On a non-square A, NaN or negative weights, a non-finite vertex weight of
        an interior vertex, repeated, overlapping or out-of-range starts / goals,
        or an unknown backend.

    Examples
    --------
    >>> import numpy as np
    >>> inf = np.inf
    >>> A = np.array([[0, 1, inf], [inf, 5.0, 1], [inf, inf, 0]])  # 0 -> 1 -> 2
    >>> plan_routes(A, [0], [2]).routes
    [[0, 1, 2]]
    >>> plan_routes(A, [0], [2]).cost
    2.0
    """
    a, s, g, interior = _validate(A, starts, goals)
    if backend == "assignment":
        return _assignment_plan(a, s, g, interior, improve)
    if backend == "ortools":
        from windward.routing.ortools import ortools_plan

        return ortools_plan(a, s, g, interior, time_limit_s=time_limit_s)
    raise ValueError(f"backend must be 'assignment' or 'ortools', got {backend!r}")
