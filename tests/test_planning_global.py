"""Global planner: path cost equals routing's grid_path_costs; shortcut stays free; no path."""

import numpy as np
import pytest

from windward import load_scenario
from windward.belief import belief_from_scenario
from windward.geometry import Grid, occupancy_grid, world_grid
from windward.planning.global_planner import NoPathError, grid_path, plan_global
from windward.routing.costs import grid_path_costs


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
    cost = belief_from_scenario(s).cost_map()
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
