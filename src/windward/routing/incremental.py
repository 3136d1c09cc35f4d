"""Exact edge costs at routing events: short searches, redone only where the map changed.

The navigation graph needs the traversal cost (:mod:`windward.routing.costs`) of its k-NN
edges only, and a vehicle's edges only to its k nearest targets: short searches, not m
full Dijkstras over the floor. :class:`EdgeCostCache` answers a list of (source cell,
query cell) pairs with A* (an octile lower bound, or towards a target the length of its
shortest free path, which sees the racks; a source's few pairs by one A* that goes on from
target to target, :func:`astar_many`), or one Dijkstra for a source with many nearby
pairs, and keeps the answers. At the next call it keeps an answer
d when no changed cell c can touch it: every path through c costs at least
``(octile(s, c) + octile(c, q)) (1 + beta min(cost))`` (a step costs at least its length
times that factor; a target's shortest free path lengths in place of octile where
longer), on the old map as on the new one, so when that bound exceeds d the
old shortest path avoided c and no path through c undercuts it. The belief's mean moves
only where a vehicle observed, so most edges are kept; the ones the vehicles fly along
are searched again (exactly: "an edge keeps its cost only if no path got cheaper").
A source with many far pairs (the routing fallback's start -> goal edges, across the
floor) gets its whole field instead, kept and repaired at its next use
(:func:`repair_field`: only the cells whose shortest path crossed a changed cell, and
those a cheaper cell now reaches, are searched again).

Distances are float sums in path order from the source, as
``scipy.sparse.csgraph.dijkstra`` forms them (``d[u] + w``, weights as
:func:`~windward.routing.costs.weighted_graph` forms them), and the A* reopens cells and
stops only with a slack no rounding bridges, so results are the very bits of the full
search: ``tests/test_routing_incremental.py`` checks that against
:meth:`~windward.routing.graph.NavigationGraph.vertex_costs` on random belief changes.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from windward.jit import jit
from windward.routing.costs import grid_structure
from windward.routing.heap import heap_make, heap_pop, heap_push

__all__ = ["EdgeCostCache", "dijkstra_to", "astar", "astar_many", "solve_pairs", "mark_changed",
           "full_field", "repair_field"]

# float64 C-contiguous arrays, int64 indices; fastmath off so the arithmetic is numpy's
_jit = jit()
_inline = jit(inline="always")

PATH_CELLS = 64  # the longest path kept per pair (cells); a longer one is searched again
RING_SLACK = 64  # _settle's bucket ring: at most len(dist) + this buckets, else a heap


@_inline
def _step_cost(length, c_u, c_v, half):
    """The cost of a step of ``length`` between cells of cost ``c_u`` and ``c_v`` (``half`` =
    beta / 2): :func:`~windward.routing.costs.weighted_graph`'s weight, in its arithmetic."""
    return length * (1.0 + half * (c_u + c_v))


@_jit
def _octile_yz(a, yq, zq, cy, cz, step, diag):
    """Length (m) of the shortest 8-connected path, no obstacle, from flat cell a (its row
    and column looked up in ``cy``, ``cz``) to the cell (yq, zq)."""
    dy = abs(cy[a] - yq)
    dz = abs(cz[a] - zq)
    lo = min(dy, dz)
    return step * (max(dy, dz) - lo) + diag * lo


@_jit
def _reset(touched, n_touched, dist, done):
    for i in range(n_touched):
        c = touched[i]
        dist[c] = np.inf
        done[c] = False


@_jit
def dijkstra_to(indptr, nbr, length, cost, beta, source, queries, out,
                dist, done, isq, touched, heap_k, heap_c):
    """Costs ``out`` from ``source`` to the ``queries`` (inf: unreachable) by a Dijkstra
    that stops once all are settled.

    Scratch ``dist`` (inf), ``done`` / ``isq`` (False), ``touched`` (N) and the heap
    (len(nbr) + 1) are left as found.
    """
    need = 0
    for q in queries:
        if not isq[q]:
            isq[q] = True
            need += 1
    dist[source] = 0.0
    touched[0] = source
    n_touched = 1
    size = heap_push(heap_k, heap_c, 0, 0.0, source)
    half = beta * 0.5
    while size > 0 and need > 0:
        d = heap_k[0]
        u = heap_c[0]
        size = heap_pop(heap_k, heap_c, size)
        if done[u] or d > dist[u]:
            continue
        done[u] = True
        if isq[u]:
            need -= 1
        cu = cost[u]
        for e in range(indptr[u], indptr[u + 1]):
            v = nbr[e]
            if done[v]:
                continue
            # weighted_graph's weight, in its order of operations
            nd = d + _step_cost(length[e], cu, cost[v], half)
            if nd < dist[v]:
                if dist[v] == np.inf:
                    touched[n_touched] = v
                    n_touched += 1
                dist[v] = nd
                size = heap_push(heap_k, heap_c, size, nd, v)
    for k in range(len(queries)):
        out[k] = dist[queries[k]] if done[queries[k]] else np.inf
    for q in queries:
        isq[q] = False
    _reset(touched, n_touched, dist, done)


@_jit
def _lower_bound(u, yq, zq, cy, cz, step, diag, lo, geo, gi):
    """Least cost (N) from flat cell u to the A* target (row ``yq``, column ``zq``): ``lo``
    times the target's obstacle-aware path length ``geo[gi, u]`` when it has one (``gi``
    >= 0), else times the octile distance."""
    if gi >= 0:
        return geo[gi, u] * lo
    return _octile_yz(u, yq, zq, cy, cz, step, diag) * lo


@_jit
def astar(indptr, nbr, length, cost, beta, lo, source, target, nz, step,
          dist, done, touched, heap_k, heap_c, cy, cz, geo, gi, parent):
    """Cost from ``source`` to ``target`` (inf: unreachable): A* with the lower bound
    ``octile * lo`` (``lo = 1 + beta min(cost)``, every step costs at least its length
    times lo), or ``geo[gi] * lo`` (the length of the shortest free path to the target,
    a far tighter bound where a rack stands between) when ``gi`` >= 0; exact to the bit.

    A cell improved after its expansion is opened again, and the search ends only when no
    open key is within a relative 1e-9 of the target's cost, which float rounding of the
    keys cannot bridge: the result is the least path-order float sum over all paths, the
    value a Dijkstra computes, whichever lower bound ordered the search. Scratch as
    :func:`dijkstra_to`; ``parent`` (N) gets the cell each touched cell was last reached from
    (-1 at the source): the chain from ``target`` is a path whose path-order float sum is
    the result (a label is never below its chain's sum, and the result is the least sum).
    """
    diag = step * math.sqrt(2.0)
    half = beta * 0.5
    dist[source] = 0.0
    parent[source] = -1
    touched[0] = source
    n_touched = 1
    yq, zq = target // nz, target % nz
    size = heap_push(heap_k, heap_c, 0,
                     _lower_bound(source, yq, zq, cy, cz, step, diag, lo, geo, gi), source)
    size, n_touched, ok = _search_to(indptr, nbr, length, cost, half, target, yq, zq, gi,
                                     np.inf, size, n_touched, dist, done, touched, heap_k,
                                     heap_c, cy, cz, step, diag, lo, geo, parent)
    out = dist[target] if ok else np.nan  # not ok: cells opened again too often (Dijkstra)
    _reset(touched, n_touched, dist, done)
    return out


@_inline
def _search_to(indptr, nbr, length, cost, half, target, yq, zq, gi, stop, size, n_touched,
               dist, done, touched, heap_k, heap_c, cy, cz, step, diag, lo, geo, parent):
    """The A* loop of :func:`astar` and :func:`astar_many` towards ``target`` (row ``yq``,
    column ``zq``, anchor row ``gi``) from the open cells queued in the heap of ``size``
    entries, until no open key is within ``stop`` (inf until the target is expanded, then
    its label times 1 + 1e-9). Returns the heap's size, the count of touched cells, and
    False if a push would overflow the heap (the search given up, labels not reset)."""
    while size > 0:
        key = heap_k[0]
        u = heap_c[0]
        if key > stop:
            break
        size = heap_pop(heap_k, heap_c, size)
        d = dist[u]
        if done[u] or key > d + _lower_bound(u, yq, zq, cy, cz, step, diag, lo, geo, gi):
            continue  # stale entry
        done[u] = True
        if u == target:
            stop = d * (1.0 + 1e-9)
        cu = cost[u]
        for e in range(indptr[u], indptr[u + 1]):
            v = nbr[e]
            nd = d + _step_cost(length[e], cu, cost[v], half)
            if nd < dist[v]:
                if dist[v] == np.inf:
                    touched[n_touched] = v
                    n_touched += 1
                if size == len(heap_k):
                    return size, n_touched, False
                dist[v] = nd
                parent[v] = u
                done[v] = False
                size = heap_push(heap_k, heap_c, size,
                                 nd + _lower_bound(v, yq, zq, cy, cz, step, diag, lo, geo, gi),
                                 v)
    return size, n_touched, True


@_jit
def astar_many(indptr, nbr, length, cost, beta, lo, source, targets, rows, nz, step, out,
               dist, done, touched, heap_k, heap_c, cy, cz, geo, parent):
    """Costs ``out`` from ``source`` to the ``targets`` (inf: unreachable): the
    :func:`astar` of each in turn (the nearest by its bound first), each one continuing
    the last's search (its labels, and its open cells keyed again on the new target's
    bound) instead of starting over; exact to the bit, as :func:`astar`. Returns False
    where the heap would overflow, as :func:`astar`'s nan: labels reset, ``out`` undefined
    (the targets answered before it written, the others not).

    :func:`astar`'s argument needs only that every open cell (labelled, not expanded at
    its label since) be queued at its label plus the current target's bound, whatever
    expanded before: a least path's first cell whose label is its prefix's sum and not
    yet expanded at it is then open with a key at most that sum plus its bound. The
    keying again (the expanded cells' entries dropped) restores that at each new target,
    and a target already expanded at its label starts with its stop. ``parent`` as
    :func:`astar` (the chain from each target sums to its cost: labels only fall, so each
    stays at least its chain's sum); scratch as :func:`dijkstra_to`.
    """
    diag = step * math.sqrt(2.0)
    half = beta * 0.5
    nt = len(targets)
    first = np.empty(nt)
    for j in range(nt):
        first[j] = _lower_bound(source, targets[j] // nz, targets[j] % nz, cy, cz, step, diag,
                                lo, geo, rows[j])
    dist[source] = 0.0
    parent[source] = -1
    touched[0] = source
    n_touched = 1
    size = 0
    ok = True
    order = np.argsort(first)
    for j in order:
        target, gi = targets[j], rows[j]
        yq, zq = target // nz, target % nz
        if j == order[0]:
            size = heap_push(heap_k, heap_c, 0, first[j], source)
        else:  # the open cells keyed on this target's bound
            kept = 0
            for i in range(size):
                u = heap_c[i]
                if not done[u]:
                    heap_c[kept] = u
                    heap_k[kept] = dist[u] + _lower_bound(u, yq, zq, cy, cz, step, diag, lo,
                                                          geo, gi)
                    kept += 1
            size = kept
            heap_make(heap_k, heap_c, size)
        stop = dist[target] * (1.0 + 1e-9) if done[target] else np.inf
        size, n_touched, ok = _search_to(indptr, nbr, length, cost, half, target, yq, zq, gi,
                                         stop, size, n_touched, dist, done, touched, heap_k,
                                         heap_c, cy, cz, step, diag, lo, geo, parent)
        if not ok:  # cells opened again too often: the caller's Dijkstra
            break
        out[j] = dist[target]
    _reset(touched, n_touched, dist, done)
    return ok


@_jit
def _chain(parent, source, target, d, row):
    """Write the parent chain from ``source`` to ``target`` into ``row``; its length, or -1
    when ``d`` is inf or the chain is longer than the row."""
    if d == np.inf:
        return -1
    n = 1
    x = target
    while x != source:
        x = parent[x]
        n += 1
        if n > len(row):
            return -1
    x = target
    for i in range(n - 1, -1, -1):
        row[i] = x
        x = parent[x]
    return n


@_jit
def path_cost(indptr, nbr, length, cost, beta, path):
    """The path-order float sum of the steps of ``path`` (cells, from the search's source)
    on ``cost``, each step weighted as the searches weigh it; inf if a step is missing."""
    half = beta * 0.5
    d = 0.0
    for i in range(len(path) - 1):
        u, v = path[i], path[i + 1]
        w = np.inf
        for e in range(indptr[u], indptr[u + 1]):
            if nbr[e] == v:
                w = _step_cost(length[e], cost[u], cost[v], half)
                break
        d = d + w
    return d


@_jit
def solve_pairs(indptr, nbr, length, cost, beta, lo, src, dst, starts, many, nz, step,
                out, dist, done, isq, touched, heap_k, heap_c, cy, cz, geo, rows,
                parent, paths, plen):
    """Costs of the pairs ``(src[k], dst[k])``, grouped by source (group g =
    ``starts[g]:starts[g + 1]``): one :func:`dijkstra_to` for a group of at least ``many``
    pairs, one :func:`astar_many` for a smaller group, one :func:`astar` for a lone pair
    (bounded by ``geo[rows[k]]`` where ``rows[k]`` >= 0). An A* pair's path, from
    ``src[k]``, goes to ``paths[k, :plen[k]]`` (``plen[k]`` = -1: none kept, the pair
    unreachable, longer than a row or not by A*); ``parent`` (N) is scratch."""
    for g in range(len(starts) - 1):
        a, b = starts[g], starts[g + 1]
        if b - a >= many:
            dijkstra_to(indptr, nbr, length, cost, beta, src[a], dst[a:b], out[a:b],
                        dist, done, isq, touched, heap_k, heap_c)
        elif b - a > 1:
            if astar_many(indptr, nbr, length, cost, beta, lo, src[a], dst[a:b], rows[a:b],
                          nz, step, out[a:b], dist, done, touched, heap_k, heap_c, cy, cz,
                          geo, parent):
                for k in range(a, b):
                    plen[k] = _chain(parent, src[k], dst[k], out[k], paths[k])
            else:
                dijkstra_to(indptr, nbr, length, cost, beta, src[a], dst[a:b], out[a:b],
                            dist, done, isq, touched, heap_k, heap_c)
        else:
            for k in range(a, b):
                out[k] = astar(indptr, nbr, length, cost, beta, lo, src[k], dst[k], nz, step,
                               dist, done, touched, heap_k, heap_c, cy, cz, geo, rows[k],
                               parent)
                if np.isnan(out[k]):
                    dijkstra_to(indptr, nbr, length, cost, beta, src[k], dst[k:k + 1],
                                out[k:k + 1], dist, done, isq, touched, heap_k, heap_c)
                else:
                    plen[k] = _chain(parent, src[k], dst[k], out[k], paths[k])


@_jit
def mark_changed(src, dst, d, changed, lo, nz, step, fresh, geo, src_rows, dst_rows,
                 fell, paths, plen, indptr, nbr, length, cost, beta):
    """Clear ``fresh[k]`` for each stored cost ``d[k]`` (src -> dst) that a change of the
    ``changed`` cells may have altered: a path through c costs at least
    ``(octile(src, c) + octile(c, dst)) lo``, and a stored path through c costs no more
    than d (``lo`` valid for the maps before and after). An unreachable pair stays so.
    An end with a row of shortest free path lengths (``src_rows[k]``, ``dst_rows[k]`` >=
    0: an anchor's ``geo`` row) uses that length where it exceeds the octile distance
    (checked only where the octile bound admits c, so the rows are seldom read).

    A pair that only cells whose cost rose (``fell[i]`` False) may touch keeps its cost
    when its stored path (``paths[k, :plen[k]]``, ``plen[k]`` >= 0) still sums to d on the
    new ``cost``: no path got cheaper (a path avoiding the cells whose cost dropped sums to
    no less than before, float rounding being monotone, and none through them undercuts d
    by the bound above), and that one still costs d."""
    diag = step * math.sqrt(2.0)
    yc, zc = changed // nz, changed % nz
    for k in range(len(src)):
        if not fresh[k] or d[k] == np.inf:
            continue
        s, q = src[k], dst[k]
        ys, zs, yq, zq = s // nz, s % nz, q // nz, q % nz
        rs, rq = src_rows[k], dst_rows[k]
        bound = d[k] * (1.0 + 1e-9) / lo
        rose = False  # a cell whose cost rose may touch the pair
        for i in range(len(changed)):
            to_s = _octile_yz(i, ys, zs, yc, zc, step, diag)
            to_q = _octile_yz(i, yq, zq, yc, zc, step, diag)
            if to_s + to_q > bound:
                continue
            if rs >= 0:
                to_s = max(to_s, geo[rs, changed[i]])
            if rq >= 0:
                to_q = max(to_q, geo[rq, changed[i]])
            if to_s + to_q <= bound:
                if fell[i] or plen[k] < 0:
                    fresh[k] = False
                    break
                rose = True
        if fresh[k] and rose:
            fresh[k] = path_cost(indptr, nbr, length, cost, beta, paths[k, :plen[k]]) == d[k]


@_jit
def full_field(indptr, nbr, length, cost, beta, source, dist, parent, heap_k, heap_c):
    """Fill ``dist`` with the cost from ``source`` to every cell (inf: unreachable) and
    ``parent`` with the cell each was reached from (-1: the source, unreachable): a Dijkstra
    over the whole grid, the arithmetic of :func:`dijkstra_to`. ``heap_k`` / ``heap_c``
    (len(nbr) + len(dist) + 1 slots) hold :func:`_settle`'s queue."""
    dist[:] = np.inf
    parent[:] = -1
    dist[source] = 0.0
    seeds = np.full(1, source, np.int64)
    _settle(indptr, nbr, length, cost, beta, dist, parent, heap_k, heap_c, seeds)


@_inline
def _relax(indptr, nbr, length, cost, half, dist, parent, u, d, dropped):
    """The steps from ``u`` (settled at ``d``): every neighbour whose label they lower gets
    the new label and ``u`` as its parent, and is listed in ``dropped``, in the order of
    the steps; returns how many. The one relaxation of :func:`_settle`'s two queues."""
    n = 0
    cu = cost[u]
    for e in range(indptr[u], indptr[u + 1]):
        v = nbr[e]
        nd = d + _step_cost(length[e], cu, cost[v], half)
        if nd < dist[v]:
            dist[v] = nd
            parent[v] = u
            dropped[n] = v
            n += 1
    return n


@_inline
def _bucket_push(pool_k, pool_c, nxt, head, used, slot, key, cell):
    """Queue ``cell`` at ``key`` into the bucket ``slot`` of :func:`_settle`'s ring (the
    entry ``used`` of the pool, put at the head of the bucket's list); the entries used."""
    if used == len(pool_k):
        raise RuntimeError("bucket queue overflow")
    pool_k[used] = key
    pool_c[used] = cell
    nxt[used] = head[slot]
    head[slot] = used
    return used + 1


@_jit
def _settle_heap(indptr, nbr, length, cost, beta, dist, parent, heap_k, heap_c, seeds,
                 dropped):
    """:func:`_settle` with a binary heap (``heap_k`` / ``heap_c``, one slot per push):
    for maps whose dearest step spans more buckets than the grid has cells. The same labels
    (the least path-order float sums, whatever order ties settle in); ``dropped``: scratch
    of a cell's steps, as :func:`_relax` takes it."""
    half = beta * 0.5
    size = 0
    for s in seeds:
        size = heap_push(heap_k, heap_c, size, dist[s], s)
    while size > 0:
        d = heap_k[0]
        u = heap_c[0]
        size = heap_pop(heap_k, heap_c, size)
        if d > dist[u]:
            continue
        for j in range(_relax(indptr, nbr, length, cost, half, dist, parent, u, d, dropped)):
            v = dropped[j]
            size = heap_push(heap_k, heap_c, size, dist[v], v)


@_jit
def _settle(indptr, nbr, length, cost, beta, dist, parent, pool_k, pool_c, seeds):
    """Dijkstra from the ``seeds`` (cells, sorted by label) until no label drops: a bucket
    queue (Dial's) of width w_min / 2, w_min = the least step cost on this map, whose
    entries live in ``pool_k`` (key) / ``pool_c`` (cell), one slot per push; a binary heap
    (:func:`_settle_heap`) where the dearest step spans more than ``len(dist) + RING_SLACK``
    buckets (the ring would not fit: a finite cost map may hold 1e12 beside 0).

    A step raises a label by at least two widths, so every step from a cell lands in a
    later bucket than the cell's: a bucket's cells are final when it is reached, in any
    order (label-setting, at most one push per step and seed). A key above the cell's
    label is stale. Every label is a path-order float sum along its parent chain, and at
    the end ``d[v] <= d[u] + w(u, v)`` on every step, so each is the least path-order float
    sum over all paths: the bits of any Dijkstra, whatever order it settles ties in (only
    ``parent`` may name another of equally cheap cells)."""
    half = beta * 0.5
    n_seeds = len(seeds)
    if n_seeds == 0 or len(nbr) == 0:
        return
    c_lo, c_hi = cost.min(), cost.max()
    l_lo, l_hi = length.min(), length.max()
    width = 0.5 * l_lo * (1.0 + beta * c_lo)
    inv_w = 1.0 / width
    # live keys span at most the dearest step: a ring of buckets covering it
    span = l_hi * (1.0 + beta * c_hi) * inv_w
    dropped = np.empty((indptr[1:] - indptr[:-1]).max(), np.int64)  # one cell's steps
    if not span < len(dist) + RING_SLACK:  # dear steps beside cheap ones: too many buckets
        _settle_heap(indptr, nbr, length, cost, beta, dist, parent, pool_k, pool_c, seeds,
                     dropped)
        return
    ring = int(span) + 3
    head = np.full(ring, -1, np.int64)
    nxt = np.empty(len(pool_k), np.int64)
    used = 0
    live = 0
    k = 0  # seeds queued
    b = int(dist[seeds[0]] * inv_w)
    while live > 0 or k < n_seeds:
        if live == 0:  # skip the empty buckets to the next seed
            b = max(b, int(dist[seeds[k]] * inv_w))
        while k < n_seeds and int(dist[seeds[k]] * inv_w) <= b:
            used = _bucket_push(pool_k, pool_c, nxt, head, used, b % ring, dist[seeds[k]],
                                seeds[k])
            live += 1
            k += 1
        slot = b % ring
        while head[slot] != -1:
            i = head[slot]
            head[slot] = nxt[i]
            live -= 1
            d = pool_k[i]
            u = pool_c[i]
            if d > dist[u]:
                continue
            for j in range(_relax(indptr, nbr, length, cost, half, dist, parent, u, d, dropped)):
                v = dropped[j]
                nd = dist[v]
                bv = max(int(nd * inv_w), b)  # later than b (see above); b at worst
                used = _bucket_push(pool_k, pool_c, nxt, head, used, bv % ring, nd, v)
                live += 1
        b += 1


@_jit
def _subtrees(changed, parent, inv, stack, gone, child_ptr, child):
    """Mark (``inv``) and list (``gone``) the ``changed`` cells and every cell whose parent
    chain passes through one; returns how many. The children of each cell come from the
    parent array as a CSR (``child_ptr``, ``child``); ``stack`` is scratch."""
    n = len(parent)
    child_ptr[:] = 0
    for v in range(n):  # the children of each cell, a CSR built from the parent array
        if parent[v] >= 0:
            child_ptr[parent[v] + 1] += 1
    for v in range(n):
        child_ptr[v + 1] += child_ptr[v]
    for v in range(n):
        u = parent[v]
        if u >= 0:
            child[child_ptr[u]] = v
            child_ptr[u] += 1
    for v in range(n - 1, 0, -1):  # the fill moved each start to the next: move back
        child_ptr[v] = child_ptr[v - 1]
    child_ptr[0] = 0
    top = 0
    n_gone = 0
    for c in changed:  # the changed cells and their subtrees
        if not inv[c]:
            inv[c] = True
            stack[top] = c
            top += 1
    while top > 0:
        top -= 1
        u = stack[top]
        gone[n_gone] = u
        n_gone += 1
        for k in range(child_ptr[u], child_ptr[u + 1]):
            v = child[k]
            if not inv[v]:
                inv[v] = True
                stack[top] = v
                top += 1
    return n_gone


@_jit
def repair_field(indptr, nbr, length, cost, beta, source, changed, dist, parent,
                 inv, stack, gone, child_ptr, child, heap_k, heap_c):
    """Bring a :func:`full_field` up to date after the costs of the ``changed`` cells moved:
    the very bits :func:`full_field` gives on the new map, searching only what moved.

    A cell whose parent chain avoids the changed cells keeps its label (that path's steps
    and their float sum are unchanged, so the label is still a path's cost, an upper
    bound); the changed cells and their descendants are cleared and seeded from their kept
    neighbours; a Dijkstra from the seeds lowers every label a cheaper path now reaches,
    kept ones included. At the end every step satisfies ``d[v] <= d[u] + w(u, v)`` and
    every label is its parent chain's float sum, so each is the least path-order float
    sum over all paths: the one value any Dijkstra computes (a step costs at least half a
    cell, far above an ulp, so labels rise strictly along a chain). Scratch ``inv``
    (False, left so), ``stack`` / ``gone`` / ``child`` (N), ``child_ptr`` (N + 1); the heap
    as :func:`full_field`. Returns the number of cells cleared.
    """
    n_gone = _subtrees(changed, parent, inv, stack, gone, child_ptr, child)
    for k in range(n_gone):
        v = gone[k]
        dist[v] = np.inf
        parent[v] = -1
    half = beta * 0.5
    for k in range(n_gone):  # seeds: the best step in from a kept neighbour
        v = gone[k]
        if v == source:
            dist[v] = 0.0
            continue
        cv = cost[v]
        for e in range(indptr[v], indptr[v + 1]):
            u = nbr[e]
            if inv[u] or dist[u] == np.inf:
                continue
            # the step u -> v in dijkstra_to's order of operations (cost[u] first)
            nd = dist[u] + _step_cost(length[e], cost[u], cv, half)
            if nd < dist[v]:
                dist[v] = nd
                parent[v] = u
    for k in range(n_gone):
        inv[gone[k]] = False
    seeds = gone[:n_gone][dist[gone[:n_gone]] < np.inf]
    seeds = seeds[np.argsort(dist[seeds])]
    _settle(indptr, nbr, length, cost, beta, dist, parent, heap_k, heap_c, seeds)
    return n_gone


class EdgeCostCache:
    """Exact traversal costs between pairs of cells, searched again only where needed.

    Parameters
    ----------
    free : (ny, nz) bool
        Passable cells.
    cell_size : float
        Cell edge (m).
    beta : float
        Weight of the cost map, 1/N.
    many : int
        A source with at least this many pairs to search gets its whole field (the cost to
        every cell), kept and repaired where the map changed (:func:`repair_field`); fewer
        get one A* (:func:`astar_many` for several, :func:`astar` for one).
    fields : int
        Fields kept (the ones used last): 0.12 MB each per 10^4 cells, and the map each
        is exact on (shared by the fields of one call).
    anchors : (A,) int, optional
        Flat cells often asked for as a pair's query (the navigation graph's targets): an
        A* towards one is bounded by its shortest free path length to every cell (found
        once, at its first use, on the static obstacles), not by the octile distance,
        which does not see a rack between; kept only if they take at most
        ``anchor_bytes`` (8 bytes per anchor and cell), else the octile bound throughout.

    Notes
    -----
    The results are a function of (cost map, pairs) alone: the cache only decides which
    searches to redo. Pairs not asked for in a call are forgotten (unless it passes
    ``keep``). Not thread-safe.
    """

    def __init__(self, free, cell_size: float, beta: float, many: int = 8,
                 fields: int = 64, anchors=(), anchor_bytes: int = 2**25):
        f = np.asarray(free, dtype=bool)
        self.shape = f.shape
        n = f.size
        # traversal_graph's CSR layout (int64 for the kernels), the step lengths in its order
        (_, _, length), indptr, nbr, order = grid_structure(f, float(cell_size))
        self._indptr = indptr.astype(np.int64)
        self._nbr = nbr.astype(np.int64)
        self._len = np.concatenate([length, length])[order]
        self.step = float(cell_size)
        self.beta = float(beta)
        self.many = int(many)
        self._dist = np.full(n, np.inf)
        self._done = np.zeros(n, bool)
        self._isq = np.zeros(n, bool)
        self._touched = np.zeros(n, np.int64)
        self._cy, self._cz = np.divmod(np.arange(n, dtype=np.int64), f.shape[1])
        self._heap_k = np.zeros(len(self._nbr) + n + 1)
        self._heap_c = np.zeros(len(self._nbr) + n + 1, np.int64)
        self._scratch = [np.zeros(n, np.int64) for _ in range(3)] + [np.zeros(n + 1, np.int64)]
        # source cell -> (dist, parent, the map they are exact on), the last used last
        self._fields: OrderedDict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = OrderedDict()
        self.max_fields = int(fields)
        self.repaired = 0  # cells searched again by field repairs (for benchmarks and tests)
        self._cost: np.ndarray | None = None
        self._keys = np.zeros(0, np.int64)  # stored pairs, src * N + dst, sorted
        self._vals = np.zeros(0)
        # each stored pair's path (cells from its source) where an A* found it: a pair only
        # cells whose cost rose can touch keeps its cost if that path still sums to it
        self._paths = np.zeros((0, PATH_CELLS), np.int32)
        self._plen = np.zeros(0, np.int64)  # -1: none
        self._parent = np.zeros(n, np.int64)
        self.searched = 0  # pairs searched (for benchmarks and tests)
        self.reused = 0  # pairs answered from the store
        anchors = np.unique(np.asarray(anchors, np.int64))
        if len(anchors) * n * 8 > anchor_bytes:
            anchors = anchors[:0]
        # anchor cell -> its row of self._geo (-1: none); a row is searched at first use
        self._anchors = anchors
        self._anchor_row = np.full(n, -1, np.int64)
        self._anchor_row[anchors] = np.arange(len(anchors))
        self._geo = np.empty((len(anchors), n))
        self._geo_ready = np.zeros(len(anchors), bool)

    def _forget_changed(self, cost: np.ndarray) -> None:
        """Drop the stored costs that the change from the previous map may have altered."""
        prev, self._cost = self._cost, cost.copy()
        if prev is None or prev.shape != cost.shape:
            self._keep(np.zeros(len(self._keys), bool))
            return
        changed = np.flatnonzero(cost != prev).astype(np.int64)
        if len(changed) == 0 or len(self._keys) == 0:
            return
        if len(changed) > cost.size // 8:  # a new map rather than a belief update
            self._keep(np.zeros(len(self._keys), bool))
            return
        lo = 1.0 + self.beta * min(float(prev.min()), float(cost.min()))
        n = cost.size
        fresh = np.ones(len(self._keys), bool)
        src, dst = self._keys // n, self._keys % n
        src_rows, dst_rows = self._anchor_row[src], self._anchor_row[dst]
        self._path_lengths(np.concatenate([src_rows, dst_rows]))
        mark_changed(src, dst, self._vals, changed, lo, self.shape[1], self.step, fresh,
                     self._geo, src_rows, dst_rows, cost[changed] < prev[changed],
                     self._paths, self._plen, self._indptr, self._nbr, self._len, cost,
                     self.beta)
        self._keep(fresh)

    def _keep(self, fresh: np.ndarray) -> None:
        """Keep the stored pairs where ``fresh``."""
        self._keys, self._vals = self._keys[fresh], self._vals[fresh]
        self._paths, self._plen = self._paths[fresh], self._plen[fresh]

    def costs(self, cost_flat, src, dst, keep: bool = False) -> np.ndarray:
        """Traversal cost of each pair ``src[k] -> dst[k]`` of flat cells.

        Parameters
        ----------
        cost_flat : (ny * nz,) float
            The validated cost map, flat (N).
        src, dst : (P,) int
            Flat cells.
        keep : bool
            Keep the stored pairs this call does not ask for (a call that adds pairs to
            the previous one's, on the same map); by default they are forgotten.

        Returns
        -------
        (P,) float
            Bit for bit what a full ``scipy.sparse.csgraph.dijkstra`` from ``src[k]`` gives
            at ``dst[k]`` on :func:`~windward.routing.costs.weighted_graph` (inf: unreachable).
        """
        cost = np.ascontiguousarray(cost_flat, dtype=float)
        n = cost.size
        self._forget_changed(cost)
        keys = np.asarray(src, np.int64) * n + np.asarray(dst, np.int64)
        uniq, inverse = np.unique(keys, return_inverse=True)
        if len(self._keys):
            at = np.minimum(np.searchsorted(self._keys, uniq), len(self._keys) - 1)
            hit = self._keys[at] == uniq
            vals, paths, plen = self._vals[at], self._paths[at], self._plen[at]
        else:
            hit = np.zeros(len(uniq), bool)
            vals = np.empty(len(uniq))
            paths = np.empty((len(uniq), PATH_CELLS), np.int32)
            plen = np.empty(len(uniq), np.int64)
        todo = uniq[~hit]  # sorted, so grouped by source
        if len(todo):
            vals[~hit], paths[~hit], plen[~hit] = self._search(cost, todo // n, todo % n)
        self.searched += int(len(todo))
        self.reused += int(hit.sum())
        found = vals[inverse.ravel()]
        if keep and len(self._keys):
            old = np.ones(len(self._keys), bool)
            old[at[hit]] = False
            keys = np.concatenate([uniq, self._keys[old]])
            order = np.argsort(keys)
            uniq, vals = keys[order], np.concatenate([vals, self._vals[old]])[order]
            paths = np.concatenate([paths, self._paths[old]])[order]
            plen = np.concatenate([plen, self._plen[old]])[order]
        self._keys, self._vals, self._paths, self._plen = uniq, vals, paths, plen
        return found

    def _search(self, cost: np.ndarray, s: np.ndarray,
                q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Costs of the pairs s[k] -> q[k] (sorted by source): a source with at least
        ``many`` pairs from its kept field, the others by A*; and the pairs' paths (as
        :func:`solve_pairs` gives them; none from a field)."""
        starts = np.flatnonzero(np.r_[True, s[1:] != s[:-1], True]).astype(np.int64)
        big = [g for g in np.flatnonzero(np.diff(starts) >= self.many)
               if self._far(int(s[starts[g]]), q[starts[g]:starts[g + 1]])]
        out = np.empty(len(s))
        paths = np.empty((len(s), PATH_CELLS), np.int32)
        plen = np.full(len(s), -1, np.int64)
        small = np.ones(len(s), bool)
        for g in big:
            a, b = starts[g], starts[g + 1]
            out[a:b] = self._field(cost, int(s[a]))[q[a:b]]
            small[a:b] = False
        if small.any():
            ss, qs = s[small], q[small]
            st = np.flatnonzero(np.r_[True, ss[1:] != ss[:-1], True]).astype(np.int64)
            res = np.empty(len(ss))
            res_paths = np.empty((len(ss), PATH_CELLS), np.int32)
            res_plen = np.full(len(ss), -1, np.int64)
            lo = 1.0 + self.beta * float(cost.min())
            rows = self._anchor_row[qs]
            self._path_lengths(rows)
            solve_pairs(self._indptr, self._nbr, self._len, cost, self.beta, lo, ss, qs, st,
                        self.many, self.shape[1], self.step, res, self._dist, self._done,
                        self._isq, self._touched, self._heap_k, self._heap_c, self._cy,
                        self._cz, self._geo, rows, self._parent, res_paths, res_plen)
            if not big:
                return res, res_paths, res_plen
            out[small], paths[small], plen[small] = res, res_paths, res_plen
        return out, paths, plen

    def _path_lengths(self, rows: np.ndarray) -> None:
        """Search the anchors' rows of shortest free path lengths not yet found: a
        :func:`full_field` on a zero cost map, whose steps cost their lengths exactly."""
        if self._geo_ready.all():  # every row found (the first routing events find them)
            return
        todo = np.unique(rows[rows >= 0])
        todo = todo[~self._geo_ready[todo]]
        if len(todo) == 0:
            return
        zero = np.zeros(self.shape[0] * self.shape[1])
        parent = np.empty(len(zero), np.int32)  # the fields' type: one compiled full_field
        for r in todo:
            full_field(self._indptr, self._nbr, self._len, zero, self.beta,
                       int(self._anchors[r]), self._geo[r], parent, self._heap_k,
                       self._heap_c)
        self._geo_ready[todo] = True

    def _far(self, source: int, queries: np.ndarray) -> bool:
        """Whether a search from ``source`` to ``queries`` reaches over a quarter of the
        floor (the box of the farthest query's Chebyshev radius), so that a whole field,
        kept and repaired, is worth it; or whether ``source`` has a field already."""
        if source in self._fields:
            return True
        nz = self.shape[1]
        r = int(max(np.abs(queries // nz - source // nz).max(),
                    np.abs(queries % nz - source % nz).max()))
        ys = min(source // nz + r, self.shape[0] - 1) - max(source // nz - r, 0) + 1
        zs = min(source % nz + r, nz - 1) - max(source % nz - r, 0) + 1
        return 4 * ys * zs >= self.shape[0] * nz

    def _field(self, cost: np.ndarray, source: int) -> np.ndarray:
        """The cost from ``source`` to every cell on ``cost`` (the map this call stored in
        ``self._cost``): the kept field repaired, or a new one."""
        args = (self._indptr, self._nbr, self._len, cost, self.beta, source)
        kept = self._fields.pop(source, None)
        if kept is not None and kept[2].shape == cost.shape:
            dist, parent, old = kept
            if old is not self._cost:
                changed = np.flatnonzero(old != cost).astype(np.int64)
                if len(changed) > cost.size // 8:  # a new map: search it all
                    full_field(*args, dist, parent, self._heap_k, self._heap_c)
                elif len(changed):
                    stack, gone, child, child_ptr = self._scratch
                    self.repaired += repair_field(*args, changed, dist, parent, self._done,
                                                  stack, gone, child_ptr, child, self._heap_k,
                                                  self._heap_c)
        else:
            dist, parent = np.empty(cost.size), np.empty(cost.size, np.int32)
            full_field(*args, dist, parent, self._heap_k, self._heap_c)
        self._fields[source] = (dist, parent, self._cost)
        while len(self._fields) > self.max_fields:
            self._fields.popitem(last=False)
        return dist
