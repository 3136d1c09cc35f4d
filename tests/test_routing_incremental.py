"""Edge costs searched only where the map changed: bit for bit the full Dijkstra.

Oracle: :meth:`NavigationGraph.vertex_costs` (one ``scipy.sparse.csgraph.dijkstra`` over
the whole grid per routing event, the code before the cache). The cached
:meth:`NavigationGraph.edge_costs` must give exactly its numbers on every entry the
adjacency reads, through sequences of belief changes of the kind a mission makes (a few
cells along a trail, up or down), random ones, and large ones.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from windward.geometry import Grid
from windward.routing import NavigationGraph
from windward.routing.costs import grid_edges, weighted_graph
from windward.routing.incremental import EdgeCostCache


def make_graph(seed, shape=(40, 24), m=30, k=4, blocked=0.12, wall=False):
    rng = np.random.default_rng(seed)
    grid = Grid((0.0, 0.0), shape, 0.5)
    free = rng.random(grid.shape) > blocked
    if wall:  # a closed wall: the cells right of it are unreachable from the left
        free[:, shape[1] // 2] = False
    centres = grid.centers()[free]
    targets = centres[rng.choice(len(centres), m, replace=False)]
    return NavigationGraph(grid, free, targets, k, beta=1.3), rng


def check_against_full(g, cost_map, vehicles, extra=()):
    got = g.edge_costs(cost_map, vehicles, extra)
    want = g.vertex_costs(cost_map, vehicles)
    asked = ~np.isnan(got)
    m = g.m
    # every entry the adjacency reads was computed ...
    assert asked[:m][g.edge_mask].all()
    for v, row in enumerate(g.vehicle_neighbors(vehicles) if len(vehicles) else []):
        assert asked[m + v, row].all()
    for i, j in extra:
        assert asked[i, j]
    # ... and is the full search's number, bit for bit (inf where unreachable)
    np.testing.assert_array_equal(got[asked], want[asked])
    return got


def trail(rng, g, length):
    """Flat cells of a random walk on free cells: where a vehicle observed."""
    free = np.argwhere(g.free)
    y, z = free[rng.integers(len(free))]
    cells = []
    for _ in range(length):
        y = int(np.clip(y + rng.integers(-1, 2), 0, g.free.shape[0] - 1))
        z = int(np.clip(z + rng.integers(-1, 2), 0, g.free.shape[1] - 1))
        cells.append(y * g.free.shape[1] + z)
    return np.array(cells)


@pytest.mark.parametrize("seed", range(6))
def test_edge_costs_equal_full_search_through_belief_changes(seed):
    g, rng = make_graph(seed, wall=seed % 3 == 2)
    cost = rng.gamma(2.0, 0.3, g.grid.shape)
    free_centres = g.grid.centers()[g.free]
    for event in range(25):
        vehicles = free_centres[rng.choice(len(free_centres), 4)] + rng.uniform(-0.2, 0.2, (4, 2))
        extra = [(g.m + v, int(j)) for v in range(4) for j in rng.choice(g.m, 3)] \
            if event % 5 == 4 else ()
        check_against_full(g, cost, vehicles, extra)
        flat = cost.ravel()
        kind = event % 4
        if kind == 0:  # mission-like: trails, the mean moving a little either way
            for _ in range(3):
                c = trail(rng, g, 8)
                flat[c] = np.maximum(0.0, flat[c] + rng.normal(0.0, 0.3, len(c)))
        elif kind == 1:  # a cell far cheaper: shortcuts through it
            flat[trail(rng, g, 4)] = 0.0
        elif kind == 2:  # random cells anywhere, large changes
            c = rng.integers(0, flat.size, 15)
            flat[c] = rng.gamma(2.0, 1.0, len(c))
        # kind 3: nothing changed, everything is reused
    assert g._cache.reused > 0


def test_reuse_is_local():
    """One changed cell far from a pair leaves it stored; the pairs near it are searched."""
    g, rng = make_graph(7)
    cost = rng.gamma(2.0, 0.3, g.grid.shape)
    check_against_full(g, cost, np.zeros((0, 2)))
    before = g._cache.searched
    cost.ravel()[g._target_flat[0]] += 0.5  # at target 0's own cell
    check_against_full(g, cost, np.zeros((0, 2)))
    redone = g._cache.searched - before
    touching = g.edge_mask[0].sum() + g.edge_mask[:, 0].sum()
    assert touching <= redone < g.edge_mask.sum()
    before = g._cache.searched
    check_against_full(g, cost, np.zeros((0, 2)))  # same map: nothing searched
    assert g._cache.searched == before


@pytest.mark.parametrize("many", [1, 3, 1000])
def test_pair_costs_equal_scipy_dijkstra(many):
    """A* per pair and Dijkstra per source give scipy's bits, unreachable pairs inf."""
    rng = np.random.default_rng(many)
    free = rng.random((30, 30)) > 0.25
    free[:, 15] = False
    cost = rng.gamma(1.5, 0.5, free.shape) * (rng.random(free.shape) > 0.3)
    cache = EdgeCostCache(free, 0.4, 2.0, many=many)
    graph = weighted_graph(cost.ravel(), grid_edges(free, 0.4), 2.0, free.size)
    cells = np.flatnonzero(free.ravel())
    src = rng.choice(cells, 60)
    dst = np.where(rng.random(60) < 0.5, rng.choice(cells, 60), src + rng.integers(-40, 40, 60))
    dst = np.clip(dst, 0, free.size - 1)
    dst = np.where(free.ravel()[dst], dst, src)
    got = cache.costs(cost.ravel(), src, dst)
    want = dijkstra(graph, directed=True, indices=np.unique(src))
    row = np.searchsorted(np.unique(src), src)
    np.testing.assert_array_equal(got, want[row, dst])
    assert np.isinf(got).any() and np.isfinite(got).any()
