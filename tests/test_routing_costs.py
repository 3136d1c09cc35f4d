"""Traversal cost (DESIGN.md) against an independent Dijkstra written from the definition."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest

from windward.routing import grid_path_costs, traversal_graph


def reference_costs(cost_map, free, cell, beta, source):
    """Textbook heapq Dijkstra over the 8-connected grid, straight from DESIGN.md."""
    ny, nz = cost_map.shape
    dist = np.full((ny, nz), np.inf)
    if not free[source]:
        dist[source] = 0.0
        return dist
    dist[source] = 0.0
    heap = [(0.0, source)]
    while heap:
        d, (y, z) = heapq.heappop(heap)
        if d > dist[y, z]:
            continue
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                if dy == dz == 0:
                    continue
                ty, tz = y + dy, z + dz
                if not (0 <= ty < ny and 0 <= tz < nz) or not free[ty, tz]:
                    continue
                if dy and dz and not (free[y + dy, z] and free[y, z + dz]):
                    continue  # no corner cutting
                mean_cost = (cost_map[y, z] + cost_map[ty, tz]) / 2
                step = cell * math.hypot(dy, dz) * (1 + beta * mean_cost)
                if d + step < dist[ty, tz]:
                    dist[ty, tz] = d + step
                    heapq.heappush(heap, (d + step, (ty, tz)))
    return dist


@pytest.mark.parametrize("seed", range(8))
def test_matches_reference_dijkstra_on_random_maps(seed):
    rng = np.random.default_rng(seed)
    ny, nz = rng.integers(3, 14, size=2)
    cost_map = rng.random((ny, nz)) * rng.choice([0.5, 3.0])
    free = rng.random((ny, nz)) > rng.choice([0.1, 0.3])
    cell, beta = float(rng.choice([0.25, 0.5, 1.0])), float(rng.choice([0.0, 1.0, 2.5]))
    sources = np.stack([rng.integers(0, ny, 5), rng.integers(0, nz, 5)], axis=1)
    targets = np.stack([rng.integers(0, ny, 7), rng.integers(0, nz, 7)], axis=1)
    got = grid_path_costs(cost_map, free, cell, beta, sources, targets)
    assert got.shape == (5, 7)
    for i, s in enumerate(sources):
        ref = reference_costs(cost_map, free, cell, beta, tuple(s))
        for j, t in enumerate(targets):
            want = 0.0 if tuple(s) == tuple(t) else ref[tuple(t)]
            if np.isinf(want):
                assert np.isinf(got[i, j])
            else:
                assert got[i, j] == pytest.approx(want, rel=1e-12)


def test_octile_distance_on_an_empty_zero_cost_grid():
    # beta = 0 or a zero cost map: the cost is the octile distance between the cells
    ny, nz, cell = 9, 6, 0.5
    free = np.ones((ny, nz), bool)
    cells = np.array([(y, z) for y in range(ny) for z in range(nz)])
    got = grid_path_costs(np.full((ny, nz), 7.0), free, cell, 0.0, [[0, 0], [4, 3]], cells)
    for i, (sy, sz) in enumerate([(0, 0), (4, 3)]):
        dy, dz = np.abs(cells[:, 0] - sy), np.abs(cells[:, 1] - sz)
        lo, hi = np.minimum(dy, dz), np.maximum(dy, dz)
        octile = cell * (hi - lo + math.sqrt(2) * lo)
        np.testing.assert_allclose(got[i], octile, rtol=1e-12)


def test_no_corner_cutting_and_obstacles_impassable():
    free = np.ones((3, 3), bool)
    free[1, 0] = False
    c = grid_path_costs(np.zeros((3, 3)), free, 1.0, 1.0, [[0, 0]], [[1, 1], [1, 0], [2, 0]])
    assert c[0, 0] == pytest.approx(2.0)  # diagonal cuts past the blocked (1, 0)
    assert np.isinf(c[0, 1])  # obstacle cell unreachable
    assert c[0, 2] == pytest.approx(4.0)
    wall = np.ones((4, 4), bool)
    wall[2, :] = False
    assert np.isinf(grid_path_costs(np.zeros((4, 4)), wall, 1.0, 1.0, [[0, 0]], [[3, 3]])[0, 0])


def test_uniform_cost_scales_every_step():
    free = np.ones((5, 5), bool)
    base = grid_path_costs(np.zeros((5, 5)), free, 1.0, 2.0, [[0, 0]], [[4, 2]])
    scaled = grid_path_costs(np.full((5, 5), 1.5), free, 1.0, 2.0, [[0, 0]], [[4, 2]])
    assert scaled[0, 0] == pytest.approx(base[0, 0] * (1 + 2.0 * 1.5))


def test_traversal_graph_structure():
    rng = np.random.default_rng(3)
    cost_map = rng.random((6, 5))
    free = rng.random((6, 5)) > 0.25
    g = traversal_graph(cost_map, free, 0.5, 1.0)
    assert g.shape == (30, 30)
    dense = g.toarray()
    np.testing.assert_allclose(dense, dense.T)
    assert np.all(g.data > 0)
    blocked = np.flatnonzero(~free.ravel())
    assert not dense[blocked].any() and not dense[:, blocked].any()
    # a horizontal step between free neighbours (iy, iz) -> (iy, iz + 1)
    ys, zs = np.nonzero(free[:, :-1] & free[:, 1:])
    a, b = ys[0] * 5 + zs[0], ys[0] * 5 + zs[0] + 1
    want = 0.5 * (1 + (cost_map[ys[0], zs[0]] + cost_map[ys[0], zs[0] + 1]) / 2)
    assert dense[a, b] == pytest.approx(want)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"cost_map": np.full((3, 3), np.nan)}, "NaN"),
        ({"cost_map": -np.ones((3, 3))}, ">= 0"),
        ({"free": np.ones((3, 4), bool)}, "shape"),
        ({"free": np.ones((3, 3))}, "boolean"),
        ({"cell_size": 0.0}, "cell_size"),
        ({"beta": -1.0}, "beta"),
        ({"sources": [[3, 0]]}, "outside"),
        ({"targets": [0, 1]}, r"\(k, 2\)"),
    ],
)
def test_bad_input_raises(kwargs, match):
    args = dict(cost_map=np.zeros((3, 3)), free=np.ones((3, 3), bool), cell_size=1.0, beta=1.0,
                sources=[[0, 0]], targets=[[2, 2]])
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        grid_path_costs(**args)


# --------------------------------------------------------------------------- mutation gaps
# Tests written from the surviving mutants of TESTING.md's first mutation record: the
# cell lists of grid_path_costs beyond the one out-of-grid source and 1-D target list above.

MAPS = dict(cost_map=np.zeros((4, 5)), free=np.ones((4, 5), bool), cell_size=1.0, beta=1.0)


@pytest.mark.parametrize("empty", [[], np.empty((0, 2)), np.empty((0,), dtype=np.intp)])
def test_empty_sources_or_targets_give_an_empty_side(empty):
    assert grid_path_costs(**MAPS, sources=empty, targets=[[0, 0]]).shape == (0, 1)
    assert grid_path_costs(**MAPS, sources=[[0, 0], [1, 2]], targets=empty).shape == (2, 0)
    assert grid_path_costs(**MAPS, sources=empty, targets=empty).shape == (0, 0)


def test_integral_float_cells_are_the_integer_cells():
    targets = [[3, 4], [0, 0]]
    want = grid_path_costs(**MAPS, sources=[[1, 2]], targets=targets)
    got = grid_path_costs(**MAPS, sources=[[1.0, 2.0]], targets=np.array(targets, float))
    np.testing.assert_array_equal(got, want)
    # the octile distance from (1, 2): (3, 4) is 2 diagonals; (0, 0) is 1 diagonal + 1 step
    np.testing.assert_allclose(want, [[2 * math.sqrt(2), 1 + math.sqrt(2)]], rtol=1e-12)


@pytest.mark.parametrize("cell", [[0.5, 1.0], [1.0, 0.5], [np.nan, 0.0], [np.inf, 0.0]])
def test_non_integral_cells_raise(cell):
    # 0.5 must not be truncated to cell 0 silently
    with pytest.raises(ValueError, match="sources must hold integer cell indices"):
        grid_path_costs(**MAPS, sources=[cell], targets=[[0, 0]])
    with pytest.raises(ValueError, match="targets must hold integer cell indices"):
        grid_path_costs(**MAPS, sources=[[0, 0]], targets=[[1, 1], cell])


@pytest.mark.parametrize("cell", [[-1, 0], [4, 0], [0, -1], [0, 5], [-1, 5], [4, -1]])
def test_cells_past_each_grid_edge_raise_naming_the_list(cell):
    # a negative or too large iz would otherwise read another cell (iy * nz + iz wraps)
    with pytest.raises(ValueError, match=rf"sources cell \[{cell[0]}, {cell[1]}\] is outside"):
        grid_path_costs(**MAPS, sources=[[1, 1], cell], targets=[[0, 0]])
    with pytest.raises(ValueError, match=rf"targets cell \[{cell[0]}, {cell[1]}\] is outside"):
        grid_path_costs(**MAPS, sources=[[0, 0]], targets=[cell])


def test_the_last_row_and_column_are_inside():
    got = grid_path_costs(**MAPS, sources=[[3, 4]], targets=[[3, 0], [0, 4], [3, 4]])
    np.testing.assert_allclose(got, [[4.0, 3.0, 0.0]], rtol=1e-12)


@pytest.mark.parametrize("cost_map", [np.zeros(9), np.zeros((3, 3, 1)), 0.0])
def test_cost_map_must_be_2d(cost_map):
    with pytest.raises(ValueError, match=r"cost_map must be a 2-D \(ny, nz\) array"):
        grid_path_costs(cost_map, np.ones((3, 3), bool), 1.0, 1.0, [[0, 0]], [[2, 2]])


def test_traversal_graph_is_weighted_graph_laid_out_directly():
    """traversal_graph builds its CSR from a per-mask cached layout: the very arrays
    weighted_graph's COO construction gives, for new masks, repeated ones (a cache hit with
    another cost map) and after the cache has dropped old masks."""
    from windward.routing.costs import grid_edges, weighted_graph

    rng = np.random.default_rng(11)
    masks = [rng.random((int(rng.integers(1, 25)), int(rng.integers(1, 25)))) > 0.3
             for _ in range(12)]
    for t in range(36):
        free = masks[t % 12] if t < 24 else masks[int(rng.integers(12))]
        cost = rng.random(free.shape) * 3.0
        beta = [0.0, 0.7, 2.0][t % 3]
        got = traversal_graph(cost, free, 0.4, beta)
        want = weighted_graph(cost.ravel(), grid_edges(free, 0.4), beta, cost.size)
        for attr in ("indptr", "indices", "data"):
            np.testing.assert_array_equal(getattr(got, attr), getattr(want, attr))
        assert got.shape == want.shape
