"""Improvement of a route system (Sect. 3.1 polish, beyond the paper): local search and
branch and bound.

:class:`PlanState` holds routes as doubly linked lists over the vertices. The local
search applies first-improvement moves (insertion, removal, relocation, swap with an
unvisited vertex, exchange of two visited vertices, or-opt of short segments, tail
exchange between routes) until none improves; :func:`kick_descent` perturbs each
vertex in turn to escape local optima. :func:`branch_and_bound` branches on the
subtours of the assignment relaxation (Carpaneto-Toth, as for the asymmetric TSP)
and usually proves a plan optimal on the paper's instance sizes.
"""

from __future__ import annotations

import numpy as np

from windward.routing.problem import solve_assignment

__all__ = [
    "PlanState",
    "insertion_cost",
    "local_search",
    "kick_descent",
    "matching_cycles",
    "branch_and_bound",
]

_EPS = 1e-9  # a move must gain more than this (relative to the cost scale) to be taken


class PlanState:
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
        self.vertex_weights = np.diag(a).tolist()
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
                total += self.vertex_weights[v]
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


def insertion_cost(P: PlanState, i: int, skip_u: int = -1) -> tuple[float, int]:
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


def _try_vertex_moves(P: PlanState, i: int) -> bool:
    """Best improving move for interior vertex i; applies it. True if one was applied."""
    eps = P.eps
    if P.route[i] < 0:
        # insertion of an unvisited vertex, alone or followed by an unvisited successor j
        d, u = insertion_cost(P, i)
        best, move = d - P.vertex_weights[i], (u, -1)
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
                d2 = wxi + wij + wjy - P.out[x][y] - P.vertex_weights[i] - P.vertex_weights[j]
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
        d = wuv + P.vertex_weights[i] - removal_gain
        if d < best:
            best, move = d, ("remove",)
        # relocation to the cheapest other position
        ins, x = insertion_cost(P, i, skip_u=u)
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
        d = wuj + wjv + P.vertex_weights[i] - removal_gain - P.vertex_weights[j]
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


def _try_tail_exchange(P: PlanState, a: int, force: bool = False) -> bool:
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


def _try_or_opt(P: PlanState, i: int, length: int) -> bool:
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
    drop = sum(P.vertex_weights[s] for s in seg) - removal_gain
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


def local_search(P: PlanState, interior: list[int], max_passes: int = 50) -> int:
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


def kick_descent(P: PlanState, interior: list[int]) -> int:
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
            d, u = insertion_cost(P, i)
            if u < 0:
                continue
            P.insert(i, u)
        else:
            u, v = P.prv[i], P.nxt[i]
            if v not in P.out[u]:
                continue
            P.remove(i)
        local_search(P, interior)
        c = P.cost()
        if c < best_cost - P.eps:
            best_cost, best_state = c, P.snapshot()
            improved += 1
        else:
            P.restore(best_state)
    return improved


def matching_cycles(col: np.ndarray, n_interior: int) -> list[list[int]]:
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


def branch_and_bound(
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
    col0 = solve_assignment(C)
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
        cycles = matching_cycles(col, n_interior)
        if not cycles:  # a subtour-free root: its value is the bound, nothing is cheaper
            return col, True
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
            child = solve_assignment(Cm)
            if child is None:
                continue
            value = float(C[np.arange(len(C)), child].sum())
            if value >= upper - eps:
                continue
            if not matching_cycles(child, n_interior):
                best, upper = child, value
            else:
                heapq.heappush(heap, (value, counter, child_forbid, child_force, child))
                counter += 1
    return best, True
