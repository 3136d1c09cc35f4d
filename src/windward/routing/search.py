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

from windward.jit import jit
from windward.routing.problem import solve_assignment

__all__ = [
    "PlanState",
    "has_edge",
    "insertion_cost",
    "local_search",
    "kick_descent",
    "matching_cycles",
    "branch_and_bound",
]

_EPS = 1e-9  # a move must gain more than this (relative to the cost scale) to be taken
_NONE, _REMOVE, _RELOCATE, _SWAP, _EXCHANGE = range(5)  # the moves of a routed vertex

_jit = jit()


class PlanState:
    """Routes as doubly linked lists over the vertices, the edges as compressed rows.

    ``nxt[v]`` / ``prv[v]`` = successor / predecessor on its route (-1 at the
    ends), ``route[v]`` = route id or -1 (unvisited interior vertex): int64 arrays, which
    the compiled moves below edit in place. An edge u -> v is a finite ``a[u, v]`` off the
    diagonal; ``out_ptr`` / ``out_idx`` list each vertex's successors in increasing order,
    ``inn_ptr`` / ``inn_idx`` its predecessors, the order in which every move scans them.
    """

    def __init__(self, a: np.ndarray, starts, goals, interior):
        a = np.ascontiguousarray(a, dtype=float)
        N = len(a)
        self.N = N
        self.a = a
        finite = np.isfinite(a)
        np.fill_diagonal(finite, False)
        # row-major: each row's columns increasing (np.nonzero's order, in a third the time)
        ri, ci = np.divmod(np.flatnonzero(finite), N)
        self.out_ptr = np.searchsorted(ri, np.arange(N + 1)).astype(np.int64)
        self.out_idx = ci.astype(np.int64)
        order = np.argsort(ci, kind="stable")  # each column's rows increasing
        self.inn_ptr = np.searchsorted(ci[order], np.arange(N + 1)).astype(np.int64)
        self.inn_idx = ri[order].astype(np.int64)
        self.vertex_weights = np.diag(a).copy()
        self.is_interior = np.zeros(N, dtype=np.bool_)
        self.is_interior[np.asarray(list(interior), dtype=np.int64)] = True
        self.starts = [int(s) for s in starts]
        self.goals = {int(g) for g in goals}
        self.nxt = np.full(N, -1, dtype=np.int64)
        self.prv = np.full(N, -1, dtype=np.int64)
        self.route = np.full(N, -1, dtype=np.int64)
        scale = float(np.max(np.abs(a[ri, ci]))) if len(ri) else 1.0
        self.eps = _EPS * max(scale, 1.0)

    def _state(self):
        """The arguments every compiled move takes, in its order."""
        return (self.a, self.out_ptr, self.out_idx, self.inn_ptr, self.inn_idx,
                self.vertex_weights, self.is_interior, self.nxt, self.prv, self.route)

    def set_route(self, rid: int, path: list[int]) -> None:
        p = np.asarray(path, dtype=np.int64)
        self.route[p] = rid
        self.prv[p[1:]] = p[:-1]
        self.nxt[p[:-1]] = p[1:]
        self.prv[p[0]] = self.nxt[p[-1]] = -1

    def paths(self) -> list[list[int]]:
        nxt = self.nxt.tolist()
        out = []
        for s in self.starts:
            p = [s]
            while nxt[p[-1]] != -1:
                p.append(nxt[p[-1]])
            out.append(p)
        return out

    def cost(self) -> float:
        return _cost(self.a, self.vertex_weights, self.is_interior, self.nxt, self.route)

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.nxt.copy(), self.prv.copy(), self.route.copy()

    def restore(self, state: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        self.nxt, self.prv, self.route = (x.copy() for x in state)

    # -- elementary edits (callers check feasibility and gain) -----------------

    def insert(self, i: int, u: int) -> None:
        """Insert unvisited i after u."""
        _insert(self.nxt, self.prv, self.route, i, u)

    def remove(self, i: int) -> None:
        _remove(self.nxt, self.prv, self.route, i)


# --------------------------------------------------------------------------- compiled moves
# Each scans the edges in the order of the rows (increasing vertex) and sums in the order
# written: the same moves, in the same order, to the same bits, whatever calls them.


@_jit
def has_edge(a, u, v):
    """Whether the edge u -> v exists (u, v may be -1: no vertex)."""
    return u >= 0 and v >= 0 and u != v and np.isfinite(a[u, v])


@_jit
def _weight_or_inf(a, u, v):
    return a[u, v] if has_edge(a, u, v) else np.inf


@_jit
def _link(nxt, prv, u, v):
    nxt[u] = v
    prv[v] = u


@_jit
def _insert(nxt, prv, route, i, u):
    v = nxt[u]
    _link(nxt, prv, u, i)
    _link(nxt, prv, i, v)
    route[i] = route[u]


@_jit
def _remove(nxt, prv, route, i):
    u, v = prv[i], nxt[i]
    _link(nxt, prv, u, v)
    nxt[i] = -1
    prv[i] = -1
    route[i] = -1


@_jit
def _relabel_from(nxt, route, v, rid):
    while v != -1:
        route[v] = rid
        v = nxt[v]


@_jit
def _cost(a, vw, interior, nxt, route):
    total = 0.0
    for v in range(len(a)):
        if route[v] >= 0:
            if nxt[v] != -1:
                total += a[v, nxt[v]]
        elif interior[v]:
            total += vw[v]
    return total


@_jit
def _insertion_cost(a, inn_ptr, inn_idx, nxt, route, i, skip_u):
    best, best_u = np.inf, -1
    for k in range(inn_ptr[i], inn_ptr[i + 1]):
        u = inn_idx[k]
        if route[u] < 0 or u == skip_u:
            continue
        v = nxt[u]
        if v == -1 or not has_edge(a, i, v):
            continue
        d = a[u, i] + a[i, v] - _weight_or_inf(a, u, v)
        if d < best:
            best, best_u = d, u
    return best, best_u


def insertion_cost(P: PlanState, i: int, skip_u: int = -1) -> tuple[float, int]:
    """Cheapest place to insert i after a routed vertex u != skip_u: (extra cost, u).

    For a routed i, pass ``skip_u = prv[i]``: the pairs touching i are then not considered.
    """
    d, u = _insertion_cost(P.a, P.inn_ptr, P.inn_idx, P.nxt, P.route, i, skip_u)
    return float(d), int(u)


@_jit
def _try_vertex_moves(a, out_ptr, out_idx, inn_ptr, inn_idx, vw, interior, nxt, prv, route,
                      i, eps):
    """Best improving move for interior vertex i; applies it. True if one was applied."""
    if route[i] < 0:
        # insertion of an unvisited vertex, alone or followed by an unvisited successor j
        d, u = _insertion_cost(a, inn_ptr, inn_idx, nxt, route, i, -1)
        best, move_x, move_j = d - vw[i], u, -1
        for kj in range(out_ptr[i], out_ptr[i + 1]):
            j = out_idx[kj]
            if route[j] >= 0 or not interior[j]:
                continue
            wij = a[i, j]
            for kx in range(inn_ptr[i], inn_ptr[i + 1]):
                x = inn_idx[kx]
                if route[x] < 0:
                    continue
                y = nxt[x]
                if not has_edge(a, j, y):
                    continue
                d2 = a[x, i] + wij + a[j, y] - a[x, y] - vw[i] - vw[j]
                if d2 < best:
                    best, move_x, move_j = d2, x, j
        if move_x >= 0 and best < -eps:
            _insert(nxt, prv, route, i, move_x)
            if move_j >= 0:
                _insert(nxt, prv, route, move_j, i)
            return True
        return False
    u, v = prv[i], nxt[i]
    removal_gain = a[u, i] + a[i, v]
    best, kind, arg = -eps, _NONE, -1
    if has_edge(a, u, v):
        wuv = a[u, v]
        # removal: leave i unvisited
        d = wuv + vw[i] - removal_gain
        if d < best:
            best, kind = d, _REMOVE
        # relocation to the cheapest other position
        ins, x = _insertion_cost(a, inn_ptr, inn_idx, nxt, route, i, u)
        if x >= 0:
            d = wuv - removal_gain + ins
            if d < best:
                best, kind, arg = d, _RELOCATE, x
    # swap with an unvisited vertex j taking i's place
    for kj in range(out_ptr[u], out_ptr[u + 1]):
        j = out_idx[kj]
        if j == i or route[j] >= 0 or not interior[j] or not has_edge(a, j, v):
            continue
        d = a[u, j] + a[j, v] + vw[i] - removal_gain - vw[j]
        if d < best:
            best, kind, arg = d, _SWAP, j
    # exchange with a visited interior vertex j (not adjacent to i)
    for kj in range(out_ptr[u], out_ptr[u + 1]):
        j = out_idx[kj]
        if j == i or j == v or route[j] < 0 or not interior[j]:
            continue
        u2, v2 = prv[j], nxt[j]
        if u2 == i or v2 == i:
            continue
        if not (has_edge(a, j, v) and has_edge(a, u2, i) and has_edge(a, i, v2)):
            continue
        d = a[u, j] + a[j, v] + a[u2, i] + a[i, v2] - removal_gain - a[u2, j] - a[j, v2]
        if d < best:
            best, kind, arg = d, _EXCHANGE, j
    if kind == _NONE:
        return False
    if kind == _REMOVE:
        _remove(nxt, prv, route, i)
    elif kind == _RELOCATE:
        _remove(nxt, prv, route, i)
        _insert(nxt, prv, route, i, arg)
    elif kind == _SWAP:
        _remove(nxt, prv, route, i)
        _insert(nxt, prv, route, arg, u)
    else:
        u2 = prv[arg]
        _remove(nxt, prv, route, i)
        _remove(nxt, prv, route, arg)
        _insert(nxt, prv, route, arg, u)
        _insert(nxt, prv, route, i, u2)
    return True


@_jit
def _try_tail_exchange(a, out_ptr, out_idx, nxt, prv, route, a_, force, eps):
    """2-opt* between routes: a_ -> b and c -> d become a_ -> d and c -> b (tails swapped).

    With ``force`` the best exchange is applied even when it does not improve (a kick).
    """
    b = nxt[a_]
    if b == -1:
        return False
    ra = route[a_]
    wab = a[a_, b]
    best, best_d = (np.inf if force else -eps), -1
    for kd in range(out_ptr[a_], out_ptr[a_ + 1]):
        d = out_idx[kd]
        rd = route[d]
        if rd < 0 or rd == ra:
            continue
        c = prv[d]
        if c == -1 or not has_edge(a, c, b):
            continue
        gain = a[a_, d] + a[c, b] - wab - a[c, d]
        if gain < best:
            best, best_d = gain, d
    if best_d < 0:
        return False
    d = best_d
    c = prv[d]
    rd = route[d]
    _link(nxt, prv, a_, d)
    _link(nxt, prv, c, b)
    _relabel_from(nxt, route, d, ra)
    _relabel_from(nxt, route, b, rd)
    return True


@_jit
def _try_or_opt(a, inn_ptr, inn_idx, vw, interior, nxt, prv, route, i, length, eps):
    """Move the segment of ``length`` interior vertices starting at i elsewhere (same
    orientation), or drop it when that is cheaper."""
    seg = np.empty(length, dtype=np.int64)
    seg[0] = i
    n = 1
    while n < length:
        x = nxt[seg[n - 1]]
        if x == -1 or not interior[x]:
            return False
        seg[n] = x
        n += 1
    first, last = seg[0], seg[length - 1]
    u, v = prv[first], nxt[last]
    if not has_edge(a, u, v):
        return False
    wuv = a[u, v]
    inner = 0.0
    for k in range(length - 1):
        inner += a[seg[k], seg[k + 1]]
    removal_gain = a[u, first] + inner + a[last, v] - wuv
    best, best_x = -eps, -1
    for kx in range(inn_ptr[first], inn_ptr[first + 1]):
        x = inn_idx[kx]
        if route[x] < 0 or x == u or _holds(seg, x):
            continue
        y = nxt[x]
        if y == -1 or _holds(seg, y) or not has_edge(a, last, y):
            continue
        d = a[x, first] + inner + a[last, y] - _weight_or_inf(a, x, y) - removal_gain
        if d < best:
            best, best_x = d, x
    drop = 0.0
    for k in range(length):
        drop += vw[seg[k]]
    drop -= removal_gain
    if drop < best:
        # dropping the whole segment (a single removal may not pay, the pair may)
        _link(nxt, prv, u, v)
        for k in range(length):
            nxt[seg[k]] = -1
            prv[seg[k]] = -1
            route[seg[k]] = -1
        return True
    if best_x < 0:
        return False
    x = best_x
    y = nxt[x]
    _link(nxt, prv, u, v)
    _link(nxt, prv, x, first)
    _link(nxt, prv, last, y)
    rid = route[x]
    for k in range(length):
        route[seg[k]] = rid
    return True


@_jit
def _holds(seg, x):
    for k in range(len(seg)):
        if seg[k] == x:
            return True
    return False


@_jit
def _local_search(a, out_ptr, out_idx, inn_ptr, inn_idx, vw, interior, nxt, prv, route,
                  order, eps, max_passes):
    passes = 0
    while passes < max_passes:
        passes += 1
        improved = False
        for i in order:
            while _try_vertex_moves(a, out_ptr, out_idx, inn_ptr, inn_idx, vw, interior, nxt,
                                    prv, route, i, eps):
                improved = True
        for i in order:
            if route[i] >= 0:
                for length in (2, 3):
                    if _try_or_opt(a, inn_ptr, inn_idx, vw, interior, nxt, prv, route, i,
                                   length, eps):
                        improved = True
        for v in range(len(a)):
            if route[v] >= 0 and nxt[v] != -1:
                while _try_tail_exchange(a, out_ptr, out_idx, nxt, prv, route, v, False, eps):
                    improved = True
        if not improved:
            break
    return passes


def local_search(P: PlanState, interior: list[int], max_passes: int = 50) -> int:
    """First-improvement descent over all move types until no move improves: insertion,
    removal, relocation, swap with an unvisited vertex, exchange of two visited ones (per
    vertex of ``interior``, in its order), or-opt of segments of 2 and 3, tail exchange
    between routes. Returns the passes made."""
    order = np.asarray(list(interior), dtype=np.int64)
    return int(_local_search(*P._state(), order, P.eps, max_passes))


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
            if P.route[i] < 0 or not _try_tail_exchange(P.a, P.out_ptr, P.out_idx, P.nxt, P.prv,
                                                        P.route, i, True, P.eps):
                continue
        elif P.route[i] < 0:
            d, u = insertion_cost(P, i)
            if u < 0:
                continue
            P.insert(i, u)
        else:
            if not has_edge(P.a, P.prv[i], P.nxt[i]):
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
