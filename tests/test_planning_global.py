"""Global planner: path cost equals routing's grid_path_costs; the shortcut's promises; no path;
the compiled search and shortcut against SciPy's Dijkstra and the numpy segment test."""

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from windward import load_scenario
from windward.geometry import Grid, occupancy_grid, world_grid
from windward.planning.global_planner import (
    NoPathError,
    grid_path,
    plan_global,
    segment_costs,
    shortcut,
)
from windward.routing.costs import grid_path_costs, traversal_graph
from windward.sim.build import build_belief


def _random_world(seed):
    rng = np.random.default_rng(seed)
    shape = (30, 18)
    free = rng.random(shape) > 0.25
    cost = rng.exponential(1.0, shape)
    return rng, shape, free, cost


@pytest.mark.parametrize("seed", range(6))
def test_path_cost_equals_grid_path_costs(seed):
    rng, shape, free, cost = _random_world(seed)
    cells = np.argwhere(free)
    a, b = cells[rng.choice(len(cells), 2, replace=False)]
    beta = float(rng.uniform(0, 3))
    oracle = grid_path_costs(cost, free, 0.5, beta, [a], [b])[0, 0]
    if not np.isfinite(oracle):
        with pytest.raises(NoPathError):
            grid_path(cost, free, 0.5, beta, a, b)
        return
    path, cum = grid_path(cost, free, 0.5, beta, a, b)
    assert cum[-1] == pytest.approx(oracle, rel=1e-12)
    # independently: re-sum DESIGN.md's step cost along the returned cells, check legality
    steps = np.diff(path, axis=0)
    assert np.all(np.abs(steps).max(axis=1) == 1)
    assert free[path[:, 0], path[:, 1]].all()
    for (y0, z0), (dy, dz) in zip(path[:-1], steps, strict=True):
        if dy and dz:  # no corner cutting
            assert free[y0 + dy, z0] and free[y0, z0 + dz]
    m = cost[path[:, 0], path[:, 1]]
    total = np.sum(0.5 * np.linalg.norm(steps, axis=1) * (1 + beta * (m[:-1] + m[1:]) / 2))
    assert total == pytest.approx(oracle, rel=1e-12)
    assert tuple(path[0]) == tuple(a) and tuple(path[-1]) == tuple(b)


def test_plan_on_crossing_is_free_and_costs_what_routing_says():
    s = load_scenario("crossing")
    grid = world_grid(s.world)
    free = ~occupancy_grid(grid, s.world.obstacles, s.vehicle.radius_m)
    cost = build_belief(s).cost_map()
    start, goal = np.array(s.team.starts[0]), np.array(s.targets[0].position)
    plan = plan_global(grid, free, cost, s.routing.beta, start, goal, 1.0, 1.0)
    oracle = grid_path_costs(cost, free, grid.cell_size, s.routing.beta,
                             [grid.cell_of(start)], [grid.cell_of(goal)])[0, 0]
    assert plan.cost == pytest.approx(oracle, rel=1e-12)
    np.testing.assert_allclose(plan.waypoints[[0, -1]], [start, goal])
    # every point of the shortcut polyline and of the trajectory lies in a free cell
    seg = np.linspace(0, 1, 200)[:, None, None]
    pts = (plan.waypoints[:-1] + seg * np.diff(plan.waypoints, axis=0)).reshape(-1, 2)
    t = np.linspace(0, plan.trajectory.duration, 2000)
    for p in (pts, plan.trajectory.position(t)):
        c = grid.cell_of(p)
        assert free[c[:, 0], c[:, 1]].all()
    # the aware plan avoids the believed draught: lower mean cost than the straight line
    line = start + np.linspace(0, 1, 400)[:, None] * (goal - start)
    traj_pts = plan.trajectory.position(t)
    cl, ct = grid.cell_of(line), grid.cell_of(traj_pts)
    assert cost[ct[:, 0], ct[:, 1]].mean() < cost[cl[:, 0], cl[:, 1]].mean()


def test_zero_cost_open_grid_gives_the_straight_line():
    g = Grid((0, 0), (20, 10), 0.5)
    free = np.ones(g.shape, bool)
    plan = plan_global(g, free, np.zeros(g.shape), 1.0, [1.1, 1.3], [8.2, 3.9], 1.0, 1.0)
    np.testing.assert_allclose(plan.waypoints, [[1.1, 1.3], [8.2, 3.9]])


def test_unreachable_goal_raises():
    g = Grid((0, 0), (10, 10), 0.5)
    free = np.ones(g.shape, bool)
    free[4, :] = False  # a wall across the grid
    with pytest.raises(NoPathError):
        plan_global(g, free, np.zeros(g.shape), 1.0, [0.5, 0.5], [4.5, 4.5], 1.0, 1.0)


# --------------------------------------------------------------------------- shortcut


def _design_cumulative_cost(path, cost, beta, cell):
    """Cost (K,) from the first cell of ``path`` (K, 2) to each, by DESIGN.md's step cost
    |c_a - c_b| (1 + beta (m_a + m_b) / 2), re-summed here step by step."""
    m = cost[path[:, 0], path[:, 1]]
    step = cell * np.linalg.norm(np.diff(path, axis=0), axis=1)
    return np.r_[0.0, np.cumsum(step * (1 + beta * (m[:-1] + m[1:]) / 2))]


def _line_through_cells(grid, a, b):
    """The cells the segment a -> b crosses: (cells (N, 2), lengths (N,), vertices (V, 2)),
    the segment cut at every grid line it meets (exact crossings, not samples); vertices
    are the grid corners it passes through."""
    o, h = np.asarray(grid.origin, float), grid.cell_size
    cuts = []
    for ax in range(2):
        if abs(b[ax] - a[ax]) > 1e-12:
            lo, hi = sorted(((a[ax] - o[ax]) / h, (b[ax] - o[ax]) / h))
            k = np.arange(np.floor(lo) + 1, np.ceil(hi))
            cuts.append((o[ax] + k * h - a[ax]) / (b[ax] - a[ax]))
        else:
            cuts.append(np.zeros(0))
    both = np.array([u for u in cuts[0] if np.any(np.abs(cuts[1] - u) < 1e-9)])
    t = np.unique(np.r_[0.0, 1.0, np.clip(np.concatenate(cuts), 0.0, 1.0)])
    t = t[np.r_[True, np.diff(t) > 1e-9]]  # a vertex cuts both axes at one t
    mid = a + 0.5 * (t[:-1] + t[1:])[:, None] * (b - a)
    cells = np.floor((mid - o) / h).astype(int)
    return cells, np.diff(t) * np.linalg.norm(b - a), a + both[:, None] * (b - a)


def _check_shortcut(grid, free, cost, beta, path):
    """Assert the shortcut's promise on a cell path: each kept segment's continuous cost
    (the line integral of 1 + beta m, computed exactly here by cutting the segment at the
    grid lines) is no more than the DESIGN cost of the grid path it replaces. Returns
    (kept indices, whether some segment crossed a blocked cell)."""
    pts = grid.center_of(path)
    cum = _design_cumulative_cost(path, cost, beta, grid.cell_size)
    keep = shortcut(grid, free, cost, beta, pts, cum)
    assert keep[0] == 0 and keep[-1] == len(path) - 1 and np.all(np.diff(keep) > 0)
    blocked = False
    for i, j in zip(keep[:-1], keep[1:], strict=True):
        cells, length, _ = _line_through_cells(grid, pts[i], pts[j])
        exact = np.sum(length * (1 + beta * cost[cells[:, 0], cells[:, 1]]))
        # the code integrates exactly too: only its own 1e-9 acceptance tolerance is left
        assert exact <= (cum[j] - cum[i]) * (1 + 1e-9) + 1e-9 + 1e-12 * exact, (i, j)
        blocked |= not free[cells[:, 0], cells[:, 1]].all()
    return keep, blocked


@pytest.mark.parametrize("seed", range(8))
def test_shortcut_never_costs_more_than_the_grid_path_it_replaces(seed):
    """Random cost maps and obstacles: every kept segment costs (exact line integral) at
    most the DESIGN cost of the path it replaces."""
    rng, shape, free, cost = _random_world(seed)
    grid = Grid((0.0, 0.0), shape, 0.5)
    cells = np.argwhere(free)
    for _ in range(4):
        a, b = cells[rng.choice(len(cells), 2, replace=False)]
        beta = float(rng.uniform(0.5, 3))
        try:
            path, _ = grid_path(cost, free, 0.5, beta, a, b)
        except NoPathError:
            continue
        _check_shortcut(grid, free, cost, beta, path)


def test_shortcut_goes_around_a_costly_blob_it_could_cut_through():
    """An L-shaped grid path around a high-cost blob in an open, otherwise free grid: the
    diagonal shortcut through the blob is free of obstacles but dearer, so it is not taken
    (corners may be cut where that is cheaper); with beta = 0 (cost ignored) the same path
    becomes the straight diagonal."""
    grid = Grid((0.0, 0.0), (12, 12), 0.5)
    free = np.ones(grid.shape, bool)
    cost = np.zeros(grid.shape)
    cost[3:10, 3:10] = 5.0
    corner = [(i, 0) for i in range(12)] + [(11, j) for j in range(1, 12)]
    path = np.array(corner)  # along two free, zero-cost sides of the blob
    keep, _ = _check_shortcut(grid, free, cost, 1.0, path)
    assert len(keep) > 2  # not the diagonal: 7 of its 11 cells cost 5 N
    keep0, _ = _check_shortcut(grid, free, cost, 0.0, path)
    np.testing.assert_array_equal(keep0, [0, len(path) - 1])  # cost ignored: the diagonal


def test_shortcut_segments_stay_in_free_cells_exactly():
    """The docstring's other promise, checked by exact cell crossings: no kept segment
    enters a blocked cell (samples every cell / 4, the rule before, stepped over corners)."""
    crossed = False
    for seed in range(8):
        rng, shape, free, cost = _random_world(seed)
        grid = Grid((0.0, 0.0), shape, 0.5)
        cells = np.argwhere(free)
        for _ in range(4):
            a, b = cells[rng.choice(len(cells), 2, replace=False)]
            try:
                path, _ = grid_path(np.zeros(shape), free, 0.5, 0.0, a, b)
            except NoPathError:
                continue
            crossed |= _check_shortcut(grid, free, np.zeros(shape), 0.0, path)[1]
    assert not crossed


def _segment_kept(grid, free, cost, beta, a, b, budget):
    """Whether ``shortcut`` replaces a 3-point path a -> (a + b) / 2 -> b whose cost to b
    is ``budget`` by the straight segment a -> b: the public probe of the segment test
    (kept iff the segment touches only free cells and costs at most ``budget``)."""
    pts = np.array([a, (np.asarray(a) + b) / 2, b], float)
    keep = shortcut(grid, free, cost, beta, pts, [0.0, budget / 2, budget])
    return len(keep) == 2


@pytest.mark.parametrize("seed", range(4))
def test_shortcut_prices_a_segment_by_its_exact_line_integral(seed):
    """Random segments with arbitrary end points in random cost maps: the segment is taken
    for a budget 1e-7 above its exact line integral (the oracle cuts it at every grid
    line) and refused for one 1e-7 below, so the code's cost is that integral."""
    rng, shape, _, cost = _random_world(seed)
    grid = Grid((0.0, 0.0), shape, 0.5)
    free = np.ones(shape, bool)
    hi = np.array(shape) * 0.5
    for _ in range(20):
        a, b = rng.uniform(0, hi, 2), rng.uniform(0, hi, 2)
        beta = float(rng.uniform(0.5, 3))
        cells, length, _ = _line_through_cells(grid, a, b)
        exact = np.sum(length * (1 + beta * cost[cells[:, 0], cells[:, 1]]))
        assert _segment_kept(grid, free, cost, beta, a, b, exact * (1 + 1e-7))
        assert not _segment_kept(grid, free, cost, beta, a, b, exact * (1 - 1e-7))


def test_a_segment_touching_a_blocked_corner_or_edge_is_refused():
    """The documented rule: touching a blocked cell's corner or edge counts as entering it
    (as the grid path's diagonal steps may not cut a blocked corner); missing the corner
    by 1e-6 cells does not; a stretch along a grid line is priced at the dearer side."""
    grid = Grid((0.0, 0.0), (4, 4), 1.0)
    open_ = np.ones(grid.shape, bool)
    zero = np.zeros(grid.shape)
    blocked = open_.copy()
    blocked[0, 1] = False  # touches the diagonal (0.5, 0.5) -> (2.5, 2.5) at corner (1, 1)
    a, b = [0.5, 0.5], [2.5, 2.5]
    assert _segment_kept(grid, open_, zero, 1.0, a, b, 10.0)
    assert not _segment_kept(grid, blocked, zero, 1.0, a, b, 10.0)
    assert _segment_kept(grid, blocked, zero, 1.0, a, [2.5, 2.5 - 4e-6], 10.0)
    assert not _segment_kept(grid, blocked, zero, 1.0, a, [1.0, 1.0], 10.0)  # ends on it
    # along the grid line z = 1 between rows z in [0, 1) and [1, 2)
    a, b = [0.2, 1.0], [3.8, 1.0]
    for cell in ((2, 0), (2, 1)):
        edge = open_.copy()
        edge[cell] = False
        assert not _segment_kept(grid, edge, zero, 1.0, a, b, 10.0)
    cost = np.zeros(grid.shape)
    cost[:, 0], cost[:, 1] = 1.0, 3.0
    dear = 3.6 * (1 + 0.5 * 3.0)
    assert _segment_kept(grid, open_, cost, 0.5, a, b, dear * (1 + 1e-9))
    assert not _segment_kept(grid, open_, cost, 0.5, a, b, dear * (1 - 1e-7))


# --------------------------------------------------------------------------- references
# The compiled search and shortcut against the code they replace: SciPy's Dijkstra on
# routing's traversal graph (the very path, ties included) and the vectorized numpy
# segment test (the very kept indices).


def _scipy_grid_path(cost, free, cell_size, beta, a, b):
    graph = traversal_graph(cost, free, cell_size, beta)
    nz = cost.shape[1]
    s, g = a[0] * nz + a[1], b[0] * nz + b[1]
    dist, pred = dijkstra(graph, directed=True, indices=s, return_predecessors=True)
    if not np.isfinite(dist[g]):
        return None, None
    path = [g]
    while path[-1] != s:
        path.append(int(pred[path[-1]]))
    flat = np.asarray(path[::-1])
    return np.stack([flat // nz, flat % nz], axis=1), dist[flat]


def _reference_shortcut(grid, free, cost, beta, p, c, lookahead=48):
    keep, i, last = [0], 0, len(p) - 1
    while i < last:
        j = np.arange(i + 1, min(last, i + lookahead) + 1)
        ok, seg = segment_costs(grid, free, cost, beta, np.repeat(p[i : i + 1], len(j), 0), p[j])
        ok &= seg <= (c[j] - c[i]) * (1 + 1e-9) + 1e-9
        ok[0] = True
        i = int(j[np.flatnonzero(ok)[-1]])
        keep.append(i)
    return np.asarray(keep)


@pytest.mark.parametrize("kind", ["random", "zero", "levels", "maze"])
def test_grid_path_is_scipys_dijkstra_path_ties_included(kind):
    """Continuous random costs, a zero cost map, costs on 3 levels and a dense maze with
    zero cost (straight corridors: many equal-cost paths, so the tie-breaking of SciPy's
    queue decides): the very cells and distances."""
    for seed in range(6):
        rng, shape, free, cost = _random_world(seed)
        if kind == "maze":
            free = rng.random(shape) > 0.4
        cost = {"random": cost, "zero": np.zeros(shape), "maze": np.zeros(shape),
                "levels": rng.integers(0, 3, shape).astype(float)}[kind]
        cells = np.argwhere(free)
        for _ in range(4):
            a, b = cells[rng.choice(len(cells), 2, replace=False)]
            beta = float(rng.choice([0.0, 0.5, 1.0]))
            ref_cells, ref_cum = _scipy_grid_path(cost, free, 0.5, beta, a, b)
            if ref_cells is None:
                with pytest.raises(NoPathError):
                    grid_path(cost, free, 0.5, beta, a, b)
                continue
            path, cum = grid_path(cost, free, 0.5, beta, a, b)
            np.testing.assert_array_equal(path, ref_cells)
            np.testing.assert_array_equal(cum, ref_cum)


def test_grid_path_breaks_ties_as_scipy_does():
    """Around a blocked centre cell (no corner cutting): two paths of exactly 2.0 m; SciPy's
    queue pops the greater cell index first among equal distances, so the path runs on
    the high-index side, z = 2."""
    free = np.ones((3, 3), bool)
    free[1, 1] = False
    path, cum = grid_path(np.zeros((3, 3)), free, 0.5, 1.0, (0, 1), (2, 1))
    np.testing.assert_array_equal(path, [[0, 1], [0, 2], [1, 2], [2, 2], [2, 1]])
    np.testing.assert_array_equal(path, _scipy_grid_path(np.zeros((3, 3)), free, 0.5, 1.0,
                                                         (0, 1), (2, 1))[0])
    assert cum[-1] == 2.0


@pytest.mark.parametrize("seed", range(4))
def test_grid_path_on_mirror_symmetric_maps_is_scipys(seed):
    """Maps mirror-symmetric about the column of both end cells: every path has a twin of
    exactly equal cost, so each predecessor is decided by the queue's tie-breaking."""
    rng, _, free, cost = _random_world(seed)
    free, cost = free[:, :17].copy(), cost[:, :17].copy()
    free[:, 9:], cost[:, 9:] = free[:, 7::-1], cost[:, 7::-1]
    rows = np.flatnonzero(free[:, 8])
    for _ in range(6):
        a, b = [(int(r), 8) for r in rng.choice(rows, 2, replace=False)]
        for m in (np.zeros_like(cost), cost):
            ref_cells, ref_cum = _scipy_grid_path(m, free, 0.5, 1.0, a, b)
            if ref_cells is None:
                continue
            path, cum = grid_path(m, free, 0.5, 1.0, a, b)
            np.testing.assert_array_equal(path, ref_cells)
            np.testing.assert_array_equal(cum, ref_cum)


def test_grid_path_from_a_blocked_or_to_the_same_cell():
    free = np.ones((5, 5), bool)
    free[2, 2] = False
    with pytest.raises(NoPathError):
        grid_path(np.zeros((5, 5)), free, 1.0, 1.0, (2, 2), (0, 0))
    path, cum = grid_path(np.zeros((5, 5)), free, 1.0, 1.0, (1, 3), (1, 3))
    np.testing.assert_array_equal(path, [[1, 3]])
    np.testing.assert_array_equal(cum, [0.0])


@pytest.mark.parametrize("seed", range(6))
def test_shortcut_keeps_what_the_numpy_segment_test_keeps(seed):
    """Grid paths (some with exact end points off the centres) on random maps, zero-cost
    maps too (straight runs sit exactly at the 1e-9 acceptance margin): the same indices."""
    rng, shape, free, cost = _random_world(seed)
    grid = Grid((0.0, 0.0), shape, 0.5)
    cells = np.argwhere(free)
    for k in range(6):
        m = cost if k % 2 else np.zeros(shape)
        a, b = cells[rng.choice(len(cells), 2, replace=False)]
        try:
            path, cum = grid_path(m, free, 0.5, 1.0, a, b)
        except NoPathError:
            continue
        pts = grid.center_of(path)
        if k % 3 == 0:
            pts[[0, -1]] += rng.uniform(-0.2, 0.2, (2, 2))  # still inside the end cells
        ref = _reference_shortcut(grid, free, m, 1.0, pts, cum)
        np.testing.assert_array_equal(shortcut(grid, free, m, 1.0, pts, cum), ref)
        np.testing.assert_array_equal(shortcut(grid, free, m, 1.0, pts, cum, 5),
                                      _reference_shortcut(grid, free, m, 1.0, pts, cum, 5))
