"""Exact edge costs at routing events: bounded searches, recomputed only where the map changed.

The navigation graph needs the traversal cost (:mod:`windward.routing.costs`) of its k-NN
edges only, and a vehicle's edges only to its k nearest targets: short searches, not m
full Dijkstras over the floor. :class:`EdgeCostCache` runs one Dijkstra per source cell
that stops once its query cells are settled (plus a margin, so a vehicle's next cell is
often inside already), keeps the settled ball (distances and shortest-path tree), and at
the next event reuses a source's costs when they provably did not change:

* the cost map changed only in some cells C (the belief's mean moves only where a vehicle
  observed); an edge's weight changes only if an end lies in C;
* a query's stored shortest path avoids C, so its cost is unchanged and still an upper
  bound; any other path that touches C first enters it at some c from an unchanged cell u,
  and costs at least ``lb(u) + w(u, c) + h(c, q)`` (``lb`` = the stored distance, or the
  search's frontier key for a cell beyond the ball; ``h`` = the octile length, since a step
  costs at least its length); if no such bound undercuts the stored cost, it is the cost.

Distances are float sums in path order from the source, exactly as
``scipy.sparse.csgraph.dijkstra`` forms them (``d[u] + w``, weights as
:func:`~windward.routing.costs.weighted_graph` forms them), so the results are the very
bits of the full search: ``tests/test_routing_incremental.py`` checks that against
:meth:`~windward.routing.graph.NavigationGraph.vertex_costs` on random belief changes.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from windward.routing.costs import grid_edges

__all__ = ["EdgeCostCache", "bounded_dijkstra", "still_exact"]

# float64 C-contiguous arrays, int64 indices; fastmath off so the arithmetic is numpy's
_jit = numba.njit(cache=True, fastmath=False, nogil=True)

# a bound undercuts a stored cost only by more than this relative slack: a float path sum
# of K steps is at least (1 - K eps) times its real value, K <= 1e6 cells here
_SLACK = 1.0 - 1e-9


@_jit
def _push(keys, cells, size, key, cell):
    i = size
    keys[i] = key
    cells[i] = cell
    while i > 0:
        parent = (i - 1) >> 1
        if keys[parent] <= keys[i]:
            break
        keys[parent], keys[i] = keys[i], keys[parent]
        cells[parent], cells[i] = cells[i], cells[parent]
        i = parent
    return size + 1


@_jit
def _pop(keys, cells, size):
    """Remove the root of the binary heap of ``size`` entries; returns the new size."""
    size -= 1
    keys[0] = keys[size]
    cells[0] = cells[size]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        small = left
        if left + 1 < size and keys[left + 1] < keys[left]:
            small = left + 1
        if keys[i] <= keys[small]:
            break
        keys[small], keys[i] = keys[i], keys[small]
        cells[small], cells[i] = cells[i], cells[small]
        i = small
    return size


@_jit
def bounded_dijkstra(indptr, nbr, length, cost, beta, source, queries, rel, extra,
                     dist, pred, done, isq, touched, heap_k, heap_c):
    """Dijkstra from ``source`` until every query cell is settled, then on to
    ``d_last (1 + rel) + extra`` (cost units, ~m).

    Scratch ``dist`` (inf), ``pred``, ``done`` / ``isq`` (False), ``touched`` (N) and the heap
    (len(nbr) + 1) are left as found. Returns the settled cells sorted, their distances and
    predecessor cells (-1 at the source), and the frontier key: every unsettled cell's
    distance is at least it (inf when the source's whole component is settled).
    """
    need = 0
    for q in queries:
        if not isq[q]:
            isq[q] = True
            need += 1
    n_touched = 0
    dist[source] = 0.0
    pred[source] = -1
    touched[n_touched] = source
    n_touched += 1
    size = _push(heap_k, heap_c, 0, 0.0, source)
    limit = np.inf
    half = beta * 0.5
    n_done = 0
    while size > 0:
        d = heap_k[0]
        u = heap_c[0]
        if done[u] or d > dist[u]:
            size = _pop(heap_k, heap_c, size)
            continue
        if d > limit:
            break
        size = _pop(heap_k, heap_c, size)
        done[u] = True
        n_done += 1
        if isq[u]:
            need -= 1
        if need == 0 and limit == np.inf:
            limit = d * (1.0 + rel) + extra
        cu = cost[u]
        for e in range(indptr[u], indptr[u + 1]):
            v = nbr[e]
            if done[v]:
                continue
            # weighted_graph's weight, in its order of operations
            nd = d + length[e] * (1.0 + half * (cu + cost[v]))
            if nd < dist[v]:
                if dist[v] == np.inf:
                    touched[n_touched] = v
                    n_touched += 1
                dist[v] = nd
                pred[v] = u
                size = _push(heap_k, heap_c, size, nd, v)
    frontier = heap_k[0] if size > 0 else np.inf
    out_c = np.empty(n_done, np.int64)
    k = 0
    for i in range(n_touched):
        c = touched[i]
        if done[c]:
            out_c[k] = c
            k += 1
    out_c.sort()
    out_d = np.empty(n_done)
    out_p = np.empty(n_done, np.int64)
    for i in range(n_done):
        out_d[i] = dist[out_c[i]]
        out_p[i] = pred[out_c[i]]
    for i in range(n_touched):
        c = touched[i]
        dist[c] = np.inf
        done[c] = False
    for q in queries:
        isq[q] = False
    return out_c, out_d, out_p, frontier


@_jit
def _find(cells, c):
    """Index of ``c`` in the sorted ``cells``, or -1."""
    i = np.searchsorted(cells, c)
    if i < len(cells) and cells[i] == c:
        return i
    return -1


@_jit
def _octile(a, b, nz, step, diag):
    """Lower bound (m) of an 8-connected path's length between flat cells a and b."""
    dy = abs(a // nz - b // nz)
    dz = abs(a % nz - b % nz)
    lo = min(dy, dz)
    return step * (max(dy, dz) - lo) + diag * lo


@_jit
def _stored_costs(cells, dists, preds, frontier, version, source, queries, stamp, out):
    """Stored costs of the queries whose shortest paths avoid the cells changed since
    ``version``; returns their largest finite cost, or -1 when one must be searched anew."""
    if stamp[source] > version:
        return -1.0
    worst = 0.0
    for k in range(len(queries)):
        i = _find(cells, queries[k])
        if i < 0:
            if frontier == np.inf:  # not in the source's component: unreachable for ever
                out[k] = np.inf
                continue
            return -1.0
        out[k] = dists[i]
        worst = max(worst, dists[i])
        while i >= 0:  # the stored path, back to the source
            if stamp[cells[i]] > version:
                return -1.0
            p = preds[i]
            i = _find(cells, p) if p >= 0 else -1
    return worst


@_jit
def still_exact(cells, dists, preds, frontier, version, source, queries, stamp, recent,
                cost, beta, indptr, nbr, length, nz, step, out):
    """True if a stored search (:func:`bounded_dijkstra` at ``version``) still gives the
    exact costs of ``queries`` on ``cost``; then ``out`` holds them.

    ``stamp[c]`` is the version at which cell c last changed; ``recent`` lists every cell
    that changed since ``version`` (and maybe more). See the module docstring for the bound.
    """
    worst = _stored_costs(cells, dists, preds, frontier, version, source, queries, stamp,
                          out)
    if worst < 0.0:
        return False
    diag = step * math.sqrt(2.0)
    half = beta * 0.5
    for c in recent:
        if stamp[c] <= version:
            continue
        if _octile(source, c, nz, step, diag) * _SLACK > worst:
            continue  # every path through c costs more than any query
        entry = np.inf  # lower bound of a path's cost up to its first changed cell c
        for e in range(indptr[c], indptr[c + 1]):
            u = nbr[e]
            if stamp[u] > version:
                continue
            i = _find(cells, u)
            lb = dists[i] if i >= 0 else frontier
            entry = min(entry, lb + length[e] * (1.0 + half * (cost[u] + cost[c])))
        if entry == np.inf:
            continue
        for k in range(len(queries)):
            d = out[k]
            if d < np.inf and d > (entry + _octile(c, queries[k], nz, step, diag)) * _SLACK:
                return False
    return True


class EdgeCostCache:
    """Exact traversal costs from source cells to query cells, searched only where needed.

    Parameters
    ----------
    free : (ny, nz) bool
        Passable cells.
    cell_size : float
        Cell edge (m).
    beta : float
        Weight of the cost map, 1/N.
    margin : (float, float)
        A search goes on past its last query to ``d (1 + margin[0]) + margin[1]`` (cost
        units, ~m), so that a vehicle's next position is often inside the stored ball.
    refresh : int
        A stored search older than this many cost-map versions is redone (bounds the list
        of changed cells each check reads).

    Notes
    -----
    The results are a function of (cost map, sources, queries) alone: the cache only
    decides which searches to redo. Not thread-safe.
    """

    def __init__(self, free, cell_size: float, beta: float, margin=(0.25, 2.0),
                 refresh: int = 64):
        f = np.asarray(free, dtype=bool)
        self.shape = f.shape
        n = f.size
        a, b, length = grid_edges(f, float(cell_size))
        rows = np.concatenate([a, b]).astype(np.int64)
        cols = np.concatenate([b, a]).astype(np.int64)
        lens = np.concatenate([length, length])
        order = np.argsort(rows, kind="stable")
        self._nbr = np.ascontiguousarray(cols[order])
        self._len = np.ascontiguousarray(lens[order])
        self._indptr = np.zeros(n + 1, np.int64)
        np.cumsum(np.bincount(rows, minlength=n), out=self._indptr[1:])
        self.step = float(cell_size)
        self.beta = float(beta)
        self.margin = (float(margin[0]), float(margin[1]))
        self.refresh = int(refresh)
        self._dist = np.full(n, np.inf)
        self._pred = np.zeros(n, np.int64)
        self._done = np.zeros(n, bool)
        self._isq = np.zeros(n, bool)
        self._touched = np.zeros(n, np.int64)
        self._heap_k = np.zeros(len(self._nbr) + 1)
        self._heap_c = np.zeros(len(self._nbr) + 1, np.int64)
        self._cost: np.ndarray | None = None
        self._stamp = np.zeros(n, np.int64)
        self._version = 0
        self._store: dict[int, tuple] = {}
        self.searches = 0  # searches run (for benchmarks and tests)
        self.reused = 0  # stored searches reused

    def _update(self, cost: np.ndarray) -> None:
        if self._cost is None or self._cost.shape != cost.shape:
            self._version += 1
            self._stamp[:] = self._version
        else:
            changed = np.flatnonzero(cost != self._cost)
            if len(changed) == 0:
                return
            self._version += 1
            self._stamp[changed] = self._version
        self._cost = cost.copy()

    def distances(self, cost_flat, sources, queries) -> list[np.ndarray]:
        """Traversal cost from each source cell to each of its query cells.

        Parameters
        ----------
        cost_flat : (ny * nz,) float
            The validated cost map, flat (N).
        sources : (S,) int
            Flat source cells.
        queries : list of S int arrays
            Flat query cells of each source.

        Returns
        -------
        list of S float arrays
            ``out[s][k]`` = cost from ``sources[s]`` to ``queries[s][k]`` (inf: unreachable),
            bit for bit the value of a full ``scipy.sparse.csgraph.dijkstra``.
        """
        cost = np.ascontiguousarray(cost_flat, dtype=float)
        self._update(cost)
        versions = [st[4] for st in self._store.values()]
        oldest = min(versions) if versions else self._version
        recent = np.flatnonzero(self._stamp > oldest).astype(np.int64)
        out = []
        for s, q in zip(sources, queries, strict=True):
            s = int(s)
            q = np.ascontiguousarray(q, dtype=np.int64)
            res = np.empty(len(q))
            st = self._store.get(s)
            if (st is not None and st[4] >= self._version - self.refresh
                    and still_exact(st[0], st[1], st[2], st[3], st[4], s, q, self._stamp,
                                    recent, cost, self.beta, self._indptr, self._nbr,
                                    self._len, self.shape[1], self.step, res)):
                self.reused += 1
                out.append(res)
                continue
            cells, dists = self._search(cost, s, q)[:2]
            # an unreachable query is never settled: inf
            i = np.minimum(np.searchsorted(cells, q), len(cells) - 1)
            out.append(np.where(cells[i] == q, dists[i], np.inf))
        return out

    def _search(self, cost, s, q) -> tuple:
        cells, dists, preds, frontier = bounded_dijkstra(
            self._indptr, self._nbr, self._len, cost, self.beta, s, q, self.margin[0],
            self.margin[1], self._dist, self._pred, self._done, self._isq, self._touched,
            self._heap_k, self._heap_c)
        st = (cells, dists, preds, frontier, self._version)
        self._store[s] = st
        self.searches += 1
        return st
