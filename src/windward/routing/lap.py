"""A sparse min-cost perfect matching (linear assignment) in compiled code.

Shortest augmenting paths (Jonker & Volgenant; the dual updates of Crouse, "On
implementing 2D rectangular assignment algorithms", IEEE TAES 2016, which
``scipy.optimize.linear_sum_assignment`` implements densely), with a binary heap over the
columns so that one augmentation costs O(E log N) on the edges it reaches instead of a
scan of every column. For the routing problem's bipartite graph (Fig. 3: k-NN edges and
one self-match per target) at 1000 targets this is several times faster than
``scipy.sparse.csgraph.min_weight_full_bipartite_matching``: each interior row finds its
own column at once, and only the starts search along the graph towards a free goal.

The value is the optimum (the reduced costs stay >= 0 up to round-off, as in SciPy's
dense solver); among optimal matchings the one returned may differ from SciPy's.
``tests/test_routing_assignment.py`` compares the optimum with SciPy's on random sparse
instances, feasible and infeasible.
"""

from __future__ import annotations

import numpy as np

from windward.jit import jit
from windward.routing.heap import heap_pop, heap_push

__all__ = ["sparse_assignment"]

_jit = jit()


@_jit
def _augment(indptr, cols, w, start, u, v, row4col, col4row, spc, path, done, scanned,
             touched, heap_k, heap_c):
    """One shortest augmenting path from the free row ``start``; updates the duals and
    the matching. Returns False when no free column is reachable (no perfect matching)."""
    n_touched = 0
    n_scanned = 0
    size = 0
    i = start
    min_val = 0.0
    sink = -1
    while sink < 0:
        scanned[n_scanned] = i
        n_scanned += 1
        for e in range(indptr[i], indptr[i + 1]):
            j = cols[e]
            if done[j]:
                continue
            r = min_val + w[e] - u[i] - v[j]
            if r < spc[j]:
                if spc[j] == np.inf:
                    touched[n_touched] = j
                    n_touched += 1
                spc[j] = r
                path[j] = i
                size = heap_push(heap_k, heap_c, size, r, j)
        j = -1
        while size > 0:
            key = heap_k[0]
            c = heap_c[0]
            size = heap_pop(heap_k, heap_c, size)
            if not done[c] and key == spc[c]:
                j = c
                break
        if j < 0:
            for k in range(n_touched):
                spc[touched[k]] = np.inf
                done[touched[k]] = False
            return False
        min_val = spc[j]
        done[j] = True
        if row4col[j] < 0:
            sink = j
        else:
            i = row4col[j]
    u[start] += min_val
    for k in range(1, n_scanned):
        r = scanned[k]
        u[r] += min_val - spc[col4row[r]]
    for k in range(n_touched):
        j = touched[k]
        if done[j]:
            v[j] -= min_val - spc[j]
    j = sink
    while True:
        i = path[j]
        row4col[j] = i
        col4row[i], j = j, col4row[i]
        if i == start:
            break
    for k in range(n_touched):
        spc[touched[k]] = np.inf
        done[touched[k]] = False
    return True


@_jit
def _solve(indptr, cols, w, n):
    u = np.zeros(n)
    v = np.zeros(n)
    row4col = np.full(n, -1, np.int64)
    col4row = np.full(n, -1, np.int64)
    spc = np.full(n, np.inf)
    path = np.full(n, -1, np.int64)
    done = np.zeros(n, np.bool_)
    scanned = np.zeros(n, np.int64)
    touched = np.zeros(n, np.int64)
    heap_k = np.zeros(len(cols) + 1)
    heap_c = np.zeros(len(cols) + 1, np.int64)
    for r in range(n):
        if not _augment(indptr, cols, w, r, u, v, row4col, col4row, spc, path, done,
                        scanned, touched, heap_k, heap_c):
            return col4row, False
    return col4row, True


def sparse_assignment(C: np.ndarray) -> np.ndarray | None:
    """Column of each row in a min-cost perfect matching of the square ``C`` (inf =
    forbidden, finite entries >= 0); None if no perfect matching exists.

    Examples
    --------
    >>> import numpy as np
    >>> sparse_assignment(np.array([[1.0, 2.0], [1.0, np.inf]])).tolist()
    [1, 0]
    """
    C = np.asarray(C, dtype=float)
    n = len(C)
    finite = np.isfinite(C)
    ri, ci = np.nonzero(finite)
    indptr = np.zeros(n + 1, np.int64)
    np.cumsum(np.bincount(ri, minlength=n), out=indptr[1:])
    col, ok = _solve(indptr, ci.astype(np.int64), np.ascontiguousarray(C[ri, ci]), n)
    return col.astype(np.intp) if ok else None
