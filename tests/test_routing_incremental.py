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
from windward.routing import incremental as inc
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


def test_a_rise_beside_its_path_keeps_a_pair():
    """Costs that rose beside a pair's path, not on it, leave the pair stored (the path still
    sums to its cost and no path got cheaper); a rise on the path, or a drop beside it,
    has it searched again; the numbers stay the full search's throughout."""
    g, rng = make_graph(3)
    cost = rng.gamma(2.0, 0.3, g.grid.shape)
    check_against_full(g, cost, np.zeros((0, 2)))
    c = g._cache
    k = int(np.argmax(c._plen))  # the longest path an A* stored
    key, path = c._keys[k], c._paths[k, :c._plen[k]].copy()
    assert len(path) >= 4
    ny, nz = g.grid.shape
    beside = sorted({y * nz + z for p in path.tolist()
                     for y in range(max(p // nz - 1, 0), min(p // nz + 2, ny))
                     for z in range(max(p % nz - 1, 0), min(p % nz + 2, nz))} - set(path.tolist()))

    def stored_after(new):
        c._forget_changed(new.ravel())
        stored = key in c._keys
        check_against_full(g, new, np.zeros((0, 2)))
        return stored

    up = cost.copy()
    up.ravel()[beside] += 1.0
    assert stored_after(up)
    on = up.copy()
    on.ravel()[path[len(path) // 2]] += 1.0
    assert not stored_after(on)
    down = on.copy()
    down.ravel()[beside] -= 0.5
    assert not stored_after(down)


def _walled_floor(rng, ny, nz, blocked, anchored):
    """Free cells (about ``blocked`` of them taken) with a closed wall down the middle
    column and, ``anchored``, rows of racks with three gaps (where the octile bound is far
    too low); costs of which about 30 % are zero."""
    free = rng.random((ny, nz)) > blocked
    free[:, nz // 2] = False
    if anchored:
        free[::4, 2:nz - 2] = False
        free[::4, rng.integers(2, nz - 2, 3)] = True
    cost = rng.gamma(1.5, 0.5, free.shape) * (rng.random(free.shape) > 0.3)
    return free, cost


@pytest.mark.parametrize(("many", "anchored"), [(1, False), (3, False), (1000, False),
                                               (1000, True), (3, True)])
def test_pair_costs_equal_scipy_dijkstra(many, anchored):
    """A* per pair and Dijkstra per source give scipy's bits, unreachable pairs inf; also
    with the anchors' path-length bound for the A* towards half the queries (racks: rows
    of walls with gaps, where the octile bound is far too low)."""
    rng = np.random.default_rng(many)
    free, cost = _walled_floor(rng, 30, 30, 0.25, anchored)
    cells = np.flatnonzero(free.ravel())
    src = rng.choice(cells, 60)
    dst = np.where(rng.random(60) < 0.5, rng.choice(cells, 60), src + rng.integers(-40, 40, 60))
    dst = np.clip(dst, 0, free.size - 1)
    dst = np.where(free.ravel()[dst], dst, src)
    anchors = dst[::2] if anchored else ()
    cache = EdgeCostCache(free, 0.4, 2.0, many=many, anchors=anchors)
    graph = weighted_graph(cost.ravel(), grid_edges(free, 0.4), 2.0, free.size)
    got = cache.costs(cost.ravel(), src, dst)
    want = dijkstra(graph, directed=True, indices=np.unique(src))
    row = np.searchsorted(np.unique(src), src)
    np.testing.assert_array_equal(got, want[row, dst])
    assert np.isinf(got).any() and np.isfinite(got).any()


@pytest.mark.parametrize(("seed", "anchored"), [(0, False), (1, True), (2, False), (3, True)])
def test_grouped_pairs_equal_scipy_dijkstra(seed, anchored):
    """Sources with several queries each (one A* continuing towards each in turn,
    :func:`~windward.routing.incremental.astar_many`): scipy's bits, unreachable ones inf
    (behind a closed wall), and each stored path a path of the grid summing to its cost."""
    rng = np.random.default_rng(200 + seed)
    free, cost = _walled_floor(rng, 32, 36, 0.2, anchored)
    cells = np.flatnonzero(free.ravel())
    sources = rng.choice(cells, 12, replace=False)
    src = np.repeat(sources, rng.integers(1, 9, len(sources)))
    near = src + rng.integers(-3, 4, len(src)) * free.shape[1] + rng.integers(-3, 4, len(src))
    dst = np.where(rng.random(len(src)) < 0.5, rng.choice(cells, len(src)),
                   np.clip(near, 0, free.size - 1))
    dst = np.where(free.ravel()[dst], dst, src)
    anchors = np.unique(dst)[::2] if anchored else ()
    cache = EdgeCostCache(free, 0.4, 2.0, many=1000, anchors=anchors)
    graph = weighted_graph(cost.ravel(), grid_edges(free, 0.4), 2.0, free.size)
    got = cache.costs(cost.ravel(), src, dst)
    want = dijkstra(graph, directed=True, indices=sources)
    row = np.searchsorted(sources, src, sorter=np.argsort(sources))
    np.testing.assert_array_equal(got, want[np.argsort(sources)[row], dst])
    assert np.isinf(got).any() and np.isfinite(got).any()
    c = cache
    n_paths = 0
    for k, key in enumerate(c._keys):
        if c._plen[k] < 0:
            continue
        path = c._paths[k, :c._plen[k]].astype(np.int64)
        assert path[0] == key // free.size and path[-1] == key % free.size
        assert inc.path_cost(c._indptr, c._nbr, c._len, cost.ravel(), 2.0, path) == c._vals[k]
        n_paths += 1
    assert n_paths > len(sources)


def test_grouped_search_gives_up_when_its_heap_is_full():
    """:func:`~windward.routing.incremental.astar_many` with a heap too small for its
    pushes reports it (the caller's Dijkstra takes over), leaving its scratch as found."""
    rng, free, cost, c = random_field_problem(0)
    cells = np.flatnonzero(free.ravel())
    targets = rng.choice(cells, 4, replace=False).astype(np.int64)
    out = np.full(4, -1.0)
    ok = inc.astar_many(c._indptr, c._nbr, c._len, cost, c.beta, 1.0 + c.beta * cost.min(),
                        int(cells[0]), targets, np.full(4, -1, np.int64), free.shape[1],
                        c.step, out, c._dist, c._done, c._touched, c._heap_k[:6],
                        c._heap_c[:6], c._cy, c._cz, c._geo, c._parent)
    assert not ok  # out is undefined (here no target was answered before the overflow)
    assert np.isinf(c._dist).all() and not c._done.any()


def random_field_problem(seed):
    rng = np.random.default_rng(100 + seed)
    free = rng.random((30, 40)) > 0.2
    if seed % 3 == 2:
        free[:, 20] = False  # a closed wall: half the floor unreachable
    cost = rng.gamma(1.5, 0.5, free.shape) * (rng.random(free.shape) > 0.2)
    cache = EdgeCostCache(free, 0.5, 1.7)
    return rng, free, cost.ravel(), cache


def scipy_field(free, cost, source, beta=1.7):
    graph = weighted_graph(cost, grid_edges(free, 0.5), beta, free.size)
    return dijkstra(graph, directed=True, indices=source)


@pytest.mark.parametrize("seed", range(6))
def test_repaired_field_equals_new_search(seed):
    """A kept field repaired after changes (up, down, at and next to its source, anywhere,
    far cheaper) is bit for bit scipy's Dijkstra on the new map, and each label is its
    parent's plus the step (the chain the next repair relies on)."""
    rng, free, cost, c = random_field_problem(seed)
    n = free.size
    source = int(rng.choice(np.flatnonzero(free.ravel())))
    dist, parent = np.empty(n), np.empty(n, np.int32)
    args = (c._indptr, c._nbr, c._len)
    inc.full_field(*args, cost, c.beta, source, dist, parent, c._heap_k, c._heap_c)
    np.testing.assert_array_equal(dist, scipy_field(free, cost, source))
    ny, nz = free.shape
    cleared = 0
    for step in range(24):
        kind = step % 6
        if kind == 0:  # a trail moving a little either way
            cells = rng.integers(0, n, 1) + np.cumsum(rng.integers(-1, 2, 12) * nz
                                                      + rng.integers(-1, 2, 12))
        elif kind == 1:  # at the source and its neighbours: the whole field behind them
            cells = source + np.array([0, 1, -1, nz, -nz, nz + 1])
        elif kind == 2:  # far cheaper: shortcuts through them
            cells = rng.integers(0, n, 6)
        elif kind == 3:  # random cells anywhere, large changes
            cells = rng.integers(0, n, 20)
        elif kind == 4:  # one cell up
            cells = rng.integers(0, n, 1)
        else:  # nothing
            cells = np.zeros(0, np.int64)
        cells = np.unique(np.clip(cells, 0, n - 1))
        old = cost.copy()
        if kind == 2:
            cost[cells] = 0.0
        elif kind in (0, 1):
            cost[cells] = np.maximum(0.0, cost[cells] + rng.normal(0.0, 0.4, len(cells)))
        else:
            cost[cells] = rng.gamma(2.0, 1.0, len(cells))
        changed = np.flatnonzero(old != cost).astype(np.int64)
        stack, gone, child, child_ptr = c._scratch
        cleared += inc.repair_field(*args, cost, c.beta, source, changed, dist, parent, c._done,
                                    stack, gone, child_ptr, child, c._heap_k, c._heap_c)
        want = scipy_field(free, cost, source)
        np.testing.assert_array_equal(dist, want)
        assert not c._done.any()
        has = parent >= 0
        u, v = parent[has], np.flatnonzero(has)
        e = {(a, b): w for a, b, w in zip(*grid_edges(free, 0.5), strict=True)}
        step_len = np.array([e.get((a, b), e.get((b, a))) for a, b in zip(u, v, strict=True)])
        np.testing.assert_array_equal(
            dist[v], dist[u] + step_len * (1.0 + c.beta * 0.5 * (cost[u] + cost[v])))
        assert set(np.flatnonzero(np.isfinite(dist) & ~has)) == {source}
    assert 0 < cleared < 24 * n / 2  # repairs searched again a part of the floor, not all


@pytest.mark.parametrize("dear", [30.0, 1e7, 1e12, 1e300])
def test_a_field_with_dear_cells_equals_scipy(dear):
    """A valid map with a few cells far dearer than the rest (the bucket ring of the
    cheapest step would not fit: the heap settles it): scipy's bits, full and repaired."""
    rng, free, cost, c = random_field_problem(1)
    n = free.size
    source = int(np.flatnonzero(free.ravel())[0])
    cells = rng.choice(np.flatnonzero(free.ravel()), 5, replace=False)
    cost[cells] = dear
    dist, parent = np.empty(n), np.empty(n, np.int32)
    args = (c._indptr, c._nbr, c._len)
    inc.full_field(*args, cost, c.beta, source, dist, parent, c._heap_k, c._heap_c)
    np.testing.assert_array_equal(dist, scipy_field(free, cost, source))
    old = cost.copy()
    cost[cells[:2]] = 0.0
    cost[rng.integers(0, n, 4)] = dear
    changed = np.flatnonzero(old != cost).astype(np.int64)
    stack, gone, child, child_ptr = c._scratch
    inc.repair_field(*args, cost, c.beta, source, changed, dist, parent, c._done, stack, gone,
                     child_ptr, child, c._heap_k, c._heap_c)
    np.testing.assert_array_equal(dist, scipy_field(free, cost, source))


@pytest.mark.parametrize("seed", range(3))
def test_far_pairs_from_kept_fields_equal_full_search(seed):
    """The routing fallback's pairs (every start to every goal, across the floor) come from
    kept fields repaired event after event: the full search's bits."""
    g, rng = make_graph(seed, shape=(48, 30), m=24, wall=seed == 2)
    cost = rng.gamma(2.0, 0.3, g.grid.shape)
    free_centres = g.grid.centers()[g.free]
    n = 10
    goals = list(rng.choice(g.m, n, replace=False))
    for event in range(12):
        vehicles = free_centres[rng.choice(len(free_centres), n)]
        goals[event % n] = int(rng.integers(g.m))  # one goal new per event, the rest kept
        extra = [(g.m + v, j) for v in range(n) for j in set(goals)]
        check_against_full(g, cost, vehicles, extra)
        flat = cost.ravel()
        for _ in range(3):
            c = trail(rng, g, 8)
            flat[c] = np.maximum(0.0, flat[c] + rng.normal(0.0, 0.3, len(c)))
    assert g._cache.repaired > 0 and len(g._cache._fields) > 0


def test_grouped_search_is_exact_under_inconsistent_bounds():
    """:func:`~windward.routing.incremental.astar_many` with its anchors' path lengths
    scaled down at random (admissible bounds that are not consistent: cells are reopened,
    and a target expanded during an earlier target's search may still get cheaper, so it
    must be searched on to its stop): scipy's bits on small random grids with many near
    ties, each target's parent chain a path summing to its cost (answering a target
    expanded earlier at once, without its stop, fails 26 of these 300 cases)."""
    for case in range(300):
        rng = np.random.default_rng(3000 + case)
        ny, nz = rng.integers(8, 30, 2)
        free = rng.random((ny, nz)) > 0.25
        cells = np.flatnonzero(free.ravel())
        if len(cells) < 3:
            continue
        cost = rng.choice([0.0, 0.1, 0.3, 1 / 3, 0.7], free.size)
        source = int(rng.choice(cells))
        targets = rng.choice(cells, int(rng.integers(2, 10))).astype(np.int64)
        c = EdgeCostCache(free, 0.5, 1.3, many=1000, anchors=np.unique(targets))
        rows = c._anchor_row[targets].copy()
        c._path_lengths(rows)
        c._geo *= rng.uniform(0.0, 1.0, c._geo.shape) ** 2  # often far below the length
        graph = weighted_graph(cost, grid_edges(free, 0.5), 1.3, free.size)
        want = dijkstra(graph, directed=True, indices=source)[targets]
        out = np.full(len(targets), np.nan)
        assert inc.astar_many(c._indptr, c._nbr, c._len, cost, 1.3, 1.0 + 1.3 * cost.min(),
                              source, targets, rows, nz, 0.5, out, c._dist, c._done,
                              c._touched, c._heap_k, c._heap_c, c._cy, c._cz, c._geo,
                              c._parent)
        np.testing.assert_array_equal(out, want, err_msg=f"case {case}")
        for j in np.flatnonzero(np.isfinite(out)):
            row = np.empty(free.size + 1, dtype=np.int64)
            n = inc._chain(c._parent, source, int(targets[j]), out[j], row)
            assert n > 0 and row[0] == source and row[n - 1] == targets[j]
            assert inc.path_cost(c._indptr, c._nbr, c._len, cost, 1.3, row[:n]) == out[j]
