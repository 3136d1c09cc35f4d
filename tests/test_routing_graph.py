"""NavigationGraph: k-NN structure by brute force, weights by grid_path_costs, Fig. 8 metric."""

from __future__ import annotations

import numpy as np
import pytest

from windward import load_scenario
from windward.geometry import Grid
from windward.routing import NavigationGraph, grid_path_costs
from windward.sim.metrics import edge_cost_error


def make_graph(seed, k=3, m=9, blocked=0.15):
    rng = np.random.default_rng(seed)
    grid = Grid((0.0, 0.0), (16, 10), 0.5)
    free = rng.random(grid.shape) > blocked
    centres = grid.centers()[free]
    targets = centres[rng.choice(len(centres), m, replace=False)] + rng.uniform(-0.2, 0.2, (m, 2))
    return NavigationGraph(grid, free, targets, k, beta=1.5), rng


@pytest.mark.parametrize("seed", range(4))
def test_knn_structure_matches_brute_force(seed):
    g, _ = make_graph(seed)
    d = np.linalg.norm(g.targets[:, None] - g.targets[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    for i in range(g.m):
        want = set(np.argsort(d[i], kind="stable")[: g.k])
        assert set(g.neighbors[i]) == want
        assert set(np.flatnonzero(g.edge_mask[i])) == want
    assert not g.edge_mask.diagonal().any()


@pytest.mark.parametrize("seed", range(4))
def test_adjacency_weights_are_grid_path_costs(seed):
    g, rng = make_graph(seed)
    cost_map = rng.random(g.grid.shape) * 2
    vehicles = g.grid.centers()[g.free][rng.choice(int(g.free.sum()), 3, replace=False)]
    weights = rng.random(g.m)
    A = g.adjacency(cost_map, vehicles, weights)
    m, n = g.m, 3
    assert A.shape == (m + n, m + n)
    np.testing.assert_array_equal(np.diag(A)[:m], weights)
    cells = np.concatenate([g.target_cells, g.grid.cell_of(vehicles)])
    ref = grid_path_costs(cost_map, g.free, g.grid.cell_size, g.beta, cells, g.target_cells)
    dv = np.linalg.norm(vehicles[:, None] - g.targets[None], axis=-1)
    for i in range(m + n):
        if i < m:
            edges = set(g.neighbors[i])
        else:
            edges = set(np.argsort(dv[i - m], kind="stable")[: g.k])
        for j in range(m + n):
            if i == j:
                continue
            if j in edges:
                np.testing.assert_allclose(A[i, j], ref[i, j], rtol=1e-12)
            else:
                assert np.isinf(A[i, j])
    assert np.all(np.isinf(A[:, m:][~np.eye(m + n, dtype=bool)[:, m:]]))  # nothing enters a start
    # target_adjacency agrees with the target block of A, diagonal excluded
    T = g.target_adjacency(cost_map)
    off = ~np.eye(m, dtype=bool)
    np.testing.assert_array_equal(T[off], A[:m, :m][off])
    assert np.all(np.isinf(np.diag(T)))


@pytest.mark.parametrize("seed", range(4))
def test_direct_edges_are_searched_from_the_vertex(seed):
    """edge_costs' direct_edges (searched from vertex i's cell) against grid_path_costs,
    to float rounding; the other entries keep the bits of the plain call."""
    g, rng = make_graph(seed)
    cost_map = rng.random(g.grid.shape) * 2
    vehicles = g.grid.centers()[g.free][rng.choice(int(g.free.sum()), 3, replace=False)]
    m = g.m
    direct = [(m + v, j) for v in (0, 2) for j in range(m)]
    plain = g.edge_costs(cost_map, vehicles)
    got = g.edge_costs(cost_map, vehicles, direct_edges=direct)
    cells = np.concatenate([g.target_cells, g.grid.cell_of(vehicles)])
    ref = grid_path_costs(cost_map, g.free, g.grid.cell_size, g.beta, cells, g.target_cells)
    i, j = np.array(direct).T
    np.testing.assert_allclose(got[i, j], ref[i, j], rtol=1e-12)
    kept = ~np.isnan(plain)
    kept[i, j] = False
    np.testing.assert_array_equal(got[kept], plain[kept])
    with pytest.raises(ValueError, match="extra edges"):
        g.edge_costs(cost_map, vehicles, direct_edges=[(0, m)])


@pytest.mark.parametrize("seed", range(4))
def test_added_edge_costs_are_the_entries_of_edge_costs(seed):
    """added_edge_costs after a plain edge_costs: bit for bit the entries edge_costs gives
    for the same extra and direct edges; the plain call's pairs stay stored (the next
    plain call on the same map searches nothing)."""
    g, rng = make_graph(seed)
    cost_map = rng.random(g.grid.shape) * 2
    vehicles = g.grid.centers()[g.free][rng.choice(int(g.free.sum()), 3, replace=False)]
    m = g.m
    extra = [(m + 1, j) for j in range(0, m, 3)]
    direct = [(m + v, j) for v in (0, 2) for j in range(m)]
    plain = g.edge_costs(cost_map, vehicles)
    added = g.added_edge_costs(cost_map, vehicles, extra, direct)
    searched = g._cache.searched
    np.testing.assert_array_equal(g.edge_costs(cost_map, vehicles), plain)
    assert g._cache.searched == searched
    want = g.edge_costs(cost_map, vehicles, extra, direct)
    i, j = np.array(extra + direct).T
    np.testing.assert_array_equal(added, want[i, j])
    assert len(g.added_edge_costs(cost_map, vehicles)) == 0


def test_vehicle_in_blocked_cell_starts_from_nearest_free_cell():
    grid = Grid((0.0, 0.0), (6, 6), 1.0)
    free = np.ones(grid.shape, bool)
    free[2, 2] = False
    g = NavigationGraph(grid, free, [[0.5, 0.5], [5.5, 5.5], [0.5, 5.5]], 2, 0.0)
    cells = g.vehicle_cells([[2.4, 2.9]])  # inside blocked (2, 2); nearest free centre (2, 3)
    assert cells.tolist() == [2 * 6 + 3]
    A = g.adjacency(np.zeros(grid.shape), [[2.4, 2.9]], np.zeros(3))
    assert np.isfinite(A[3, :3]).sum() == 2


def test_rejects_targets_in_obstacles_and_bad_k():
    grid = Grid((0.0, 0.0), (4, 4), 1.0)
    free = np.ones(grid.shape, bool)
    free[0, 0] = False
    with pytest.raises(ValueError, match="blocked"):
        NavigationGraph(grid, free, [[0.5, 0.5], [3.5, 3.5]], 1, 1.0)
    with pytest.raises(ValueError, match="k must"):
        NavigationGraph(grid, np.ones((4, 4), bool), [[0.5, 0.5], [3.5, 3.5]], 0, 1.0)


def test_paper_scenario_graph_and_truth_error():
    s = load_scenario("paper")
    g = NavigationGraph.from_scenario(s)
    assert g.m == 10 and g.neighbors.shape == (10, 4)
    zero = g.target_adjacency(np.zeros(g.grid.shape))
    assert edge_cost_error(zero, zero) == 0.0
    cm = np.full(g.grid.shape, 0.5)
    # a uniform cost map multiplies every optimal path by (1 + beta * 0.5)
    scaled = g.target_adjacency(cm)
    finite = np.isfinite(zero)
    np.testing.assert_allclose(scaled[finite], zero[finite] * (1 + s.routing.beta * 0.5))
    assert edge_cost_error(scaled, zero) == pytest.approx(
        np.mean(zero[finite]) * s.routing.beta * 0.5
    )


def test_edge_cost_error_contract():
    inf = np.inf
    A = np.array([[5.0, 1.0, inf], [2.0, 0.0, 3.0], [inf, inf, 9.0]])
    B = np.array([[0.0, 2.0, inf], [2.5, 7.0, 1.0], [inf, inf, 0.0]])
    assert edge_cost_error(A, B) == pytest.approx((1.0 + 0.5 + 2.0) / 3)  # diagonal ignored
    with pytest.raises(ValueError, match="disagree"):
        edge_cost_error(A, np.where(np.isinf(B), 1.0, B))
    with pytest.raises(ValueError, match="NaN"):
        edge_cost_error(A, np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="square"):
        edge_cost_error(A, B[:2])


def test_graph_snaps_targets_to_cell_centres_as_the_mission_flies():
    """``show --what graph`` and the mission must draw and fly one graph (issue 10 bug)."""
    from windward.scenario import load_scenario
    from windward.sim.mission import Mission

    # target 0 moved off its cell centre (2.25, 2.25), inside the same cell
    s = load_scenario("paper", ["targets.0.position=[2.1, 2.4]"])
    cell = s.world.cell_size_m
    y0, z0 = s.world.bounds.y_min, s.world.bounds.z_min
    raw = np.array([t.position for t in s.targets], dtype=float)
    # independent oracle: centre of the cell holding each target
    expected = np.array([y0, z0]) + (np.floor((raw - [y0, z0]) / cell) + 0.5) * cell
    assert not np.array_equal(raw, expected)
    graph = NavigationGraph.from_scenario(s)
    np.testing.assert_array_equal(graph.targets, expected)
    np.testing.assert_array_equal(Mission(s, "adaptive", seed=0).graph.targets, graph.targets)
