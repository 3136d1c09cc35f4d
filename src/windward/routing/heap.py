"""A binary min-heap of (float key, int item) pairs in two flat arrays, compiled (numba).

The priority queue of the routing kernels: the edge-cost searches
(:mod:`windward.routing.incremental`, keyed on path cost or A* bound) and the sparse
assignment's shortest augmenting paths (:mod:`windward.routing.lap`, keyed on reduced
cost). The caller owns the arrays (sized for the pushes it will make) and the count of
entries; equal keys leave no promise of order (neither caller depends on one). The global
planner's Dijkstra keeps its own heap, whose tie rule copies SciPy's pop order
(:mod:`windward.planning.global_planner`).
"""

from __future__ import annotations

from windward.jit import jit

__all__ = ["heap_push", "heap_pop", "heap_make"]

_jit = jit()
_inline = jit(inline="always")


@_jit
def heap_push(keys, items, size, key, item):
    """Add (``key``, ``item``) to the heap of ``size`` entries; returns the new size."""
    i = size
    keys[i] = key
    items[i] = item
    while i > 0:
        parent = (i - 1) >> 1
        if keys[parent] <= keys[i]:
            break
        keys[parent], keys[i] = keys[i], keys[parent]
        items[parent], items[i] = items[i], items[parent]
        i = parent
    return size + 1


@_jit
def heap_pop(keys, items, size):
    """Remove the root (the least key, read it from ``keys[0]``, ``items[0]`` before) of
    the heap of ``size`` entries; returns the new size."""
    size -= 1
    keys[0] = keys[size]
    items[0] = items[size]
    _sift_down(keys, items, 0, size)
    return size


@_jit
def heap_make(keys, items, size):
    """Order the first ``size`` entries of ``keys`` / ``items`` into a heap (bottom-up)."""
    for top in range((size - 2) >> 1, -1, -1):
        _sift_down(keys, items, top, size)


@_inline
def _sift_down(keys, items, i, size):
    """Move entry ``i`` down the heap of ``size`` entries until no child has a lesser key."""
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
        items[small], items[i] = items[i], items[small]
        i = small
