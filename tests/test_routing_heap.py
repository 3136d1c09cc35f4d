"""The binary min-heap of the routing searches (:mod:`windward.routing.heap`) against
sorting: the heap order after :func:`heap_make` and after pushes, and pops in key order
with each item staying with its key."""

from __future__ import annotations

import numpy as np

from windward.routing.heap import heap_make, heap_pop, heap_push


def _cases():
    """Keys with many ties (a few distinct values) or none, sizes 0 to 50."""
    rng = np.random.default_rng(0)
    for case in range(400):
        n = int(rng.integers(0, 51))
        keys = (rng.integers(0, 4, n) / 3.0 if case % 2 else rng.normal(0.0, 1.0, n))
        yield keys, rng.permutation(n).astype(np.int64)


def _is_heap(keys, size) -> bool:
    return all(keys[(i - 1) // 2] <= keys[i] for i in range(1, size))


def _pop_all(keys, items, size):
    popped = []
    while size > 0:
        popped.append((keys[0], items[0]))
        size = heap_pop(keys, items, size)
        assert _is_heap(keys, size)
    return popped


def test_heap_make_orders_any_array_and_pops_in_key_order():
    for keys, items in _cases():
        want = dict(zip(items.tolist(), keys.tolist(), strict=True))
        k, c = keys.copy(), items.copy()
        heap_make(k, c, len(k))
        assert _is_heap(k, len(k)), keys
        popped = _pop_all(k, c, len(k))
        assert [key for key, _ in popped] == sorted(keys.tolist())
        assert all(want[int(item)] == key for key, item in popped)  # items kept their keys


def test_pushes_keep_the_heap_order_and_pop_in_key_order():
    for keys, items in _cases():
        k, c = np.empty(len(keys) + 1), np.empty(len(keys) + 1, dtype=np.int64)
        size = 0
        for key, item in zip(keys, items, strict=True):
            size = heap_push(k, c, size, key, item)
            assert _is_heap(k, size)
        popped = _pop_all(k, c, size)
        assert [key for key, _ in popped] == sorted(keys.tolist())
        want = dict(zip(items.tolist(), keys.tolist(), strict=True))
        assert all(want[int(item)] == key for key, item in popped)  # items kept their keys


def test_heap_make_of_a_prefix_leaves_the_rest():
    """Only the first ``size`` entries are ordered (the searches' arrays are longer)."""
    k = np.array([3.0, 1.0, 2.0, -5.0, -6.0])
    c = np.arange(5, dtype=np.int64)
    heap_make(k, c, 3)
    assert k[0] == 1.0 and c[0] == 1 and _is_heap(k, 3)
    assert k[3:].tolist() == [-5.0, -6.0] and c[3:].tolist() == [3, 4]
