"""Goal rules of the adaptive, random and tour strategies (Sect. 3.3) on hand-made states."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from windward import load_scenario
from windward.routing import NavigationGraph, make_strategy
from windward.routing.strategies import euclidean_tour, vertex_weights


@pytest.fixture(scope="module")
def paper():
    s = load_scenario("paper")
    return s, NavigationGraph.from_scenario(s)


def check_decision(decision, n, m):
    assert len(decision.routes) == len(decision.goals) == n
    for r, g in zip(decision.routes, decision.goals, strict=True):
        assert r and r[-1] == g and all(0 <= v < m for v in r)


def test_adaptive_goals_are_the_most_uncertain_and_kept(paper):
    s, g = paper
    n, m = s.n_vehicles, g.m
    zero = np.zeros(g.grid.shape)
    trace = np.array([1.0, 9.0, 2.0, 8.0, 3.0, 7.0, 4.0, 0.5, 6.0, 5.0])
    pos = np.array(s.team.starts, float)
    strat = make_strategy("adaptive", s, g, np.random.default_rng(0))
    d = strat.route(pos, np.ones(n, bool), trace, zero)
    check_decision(d, n, m)
    assert sorted(d.goals) == [1, 3, 5]  # the three largest traces
    # vertex weights on the diagonal: delta * lambda_i
    np.testing.assert_allclose(np.diag(d.adjacency)[:m], s.routing.delta * trace / trace.sum())
    assert d.plan.routes[0][0] == m and [r[1:] for r in d.plan.routes] == d.routes
    # vehicle 0 reaches its goal; its target is now well observed
    reached = d.goals[0]
    pos2 = pos.copy()
    pos2[0] = g.targets[reached]
    trace2 = trace.copy()
    trace2[reached] = 0.01
    arrived = np.array([True, False, False])
    d2 = strat.route(pos2, arrived, trace2, zero)
    check_decision(d2, n, m)
    kept = set(d.goals) - {reached}
    assert kept <= set(d2.goals)  # unvisited goals are kept
    new = (set(d2.goals) - kept).pop()
    assert new == 8  # the most uncertain target that is not a kept goal
    assert len(set(d2.goals)) == n


def test_adaptive_avoids_the_target_a_vehicle_sits_on(paper):
    s, g = paper
    n = s.n_vehicles
    trace = np.ones(g.m)
    trace[4] = 100.0  # the most uncertain target ...
    pos = np.array(s.team.starts, float)
    pos[2] = g.targets[4]  # ... but a vehicle is sitting on it
    d = make_strategy("adaptive", s, g, np.random.default_rng(0)).route(
        pos, np.ones(n, bool), trace, np.zeros(g.grid.shape)
    )
    assert 4 not in d.goals


def test_random_goals_are_uniform_over_non_goals_and_seeded(paper):
    s, g = paper
    n, m = s.n_vehicles, g.m
    zero = np.zeros(g.grid.shape)
    trace = np.ones(m)
    pos = np.array(s.team.starts, float)

    def run(seed):
        strat = make_strategy("random", s, g, np.random.default_rng(seed))
        first = strat.route(pos, np.ones(n, bool), trace, zero)
        pos2 = pos.copy()
        pos2[1] = g.targets[first.goals[1]]
        second = strat.route(pos2, np.array([False, True, False]), trace, zero)
        return first, second

    a1, a2 = run(3)
    b1, b2 = run(3)
    assert a1.goals == b1.goals and a2.goals == b2.goals  # same seed, same goals
    drawn = []
    for seed in range(150):
        first, second = run(seed)
        check_decision(second, n, m)
        kept = set(first.goals) - {first.goals[1]}
        assert kept <= set(second.goals)
        new = (set(second.goals) - kept).pop()
        assert new not in first.goals  # never a current goal
        drawn.append(new)
    # every eligible target is drawn (7 of them each time), a current goal never
    assert len(set(drawn)) >= 7


def test_tour_spreads_vehicles_and_advances(paper):
    s, g = paper
    n, m = s.n_vehicles, g.m
    zero = np.zeros(g.grid.shape)
    pos = np.array(s.team.starts, float)
    strat = make_strategy("tour", s, g, np.random.default_rng(0))
    d = strat.route(pos, np.ones(n, bool), np.ones(m), zero)
    assert d.adjacency is None and d.plan is None
    # initial goals: distinct tour vertices minimising the total distance (brute force)
    dist = np.linalg.norm(pos[:, None] - g.targets[None], axis=-1)
    best = min(itertools.permutations(range(m), n), key=lambda c: dist[range(n), c].sum())
    assert dist[range(n), d.goals].sum() == pytest.approx(dist[range(n), best].sum())
    assert d.routes == [[x] for x in d.goals]
    tour = list(s.tour)
    for _ in range(5):
        before = list(d.goals)
        arrived = np.array([True, False, True])
        pos = g.targets[before]
        d = strat.route(pos, arrived, np.ones(m), zero)
        for k in range(n):
            if arrived[k]:
                step = (tour.index(d.goals[k]) - tour.index(before[k])) % m
                # the next tour vertex, or further on if another vehicle holds it
                skipped = [tour[(tour.index(before[k]) + q) % m] for q in range(1, step)]
                assert step >= 1 and all(v in d.goals for v in skipped)
            else:
                assert d.goals[k] == before[k]
        assert len(set(d.goals)) == n


def test_euclidean_tour_is_a_2opt_local_optimum():
    rng = np.random.default_rng(5)
    pts = rng.random((12, 2)) * 10
    tour = euclidean_tour(pts)
    assert sorted(tour) == list(range(12)) and tour[0] == 0
    D = np.linalg.norm(pts[:, None] - pts[None], axis=-1)

    def length(t):
        return sum(D[t[i], t[(i + 1) % len(t)]] for i in range(len(t)))

    base = length(tour)
    for i, j in itertools.combinations(range(12), 2):
        t = tour[:i] + tour[i : j + 1][::-1] + tour[j + 1 :]
        assert length(t) >= base - 1e-9
    # on 7 points the brute-force optimum is no shorter than a strict improvement would allow
    small = rng.random((7, 2))
    Ds = np.linalg.norm(small[:, None] - small[None], axis=-1)
    opt = min(sum(Ds[p[i], p[(i + 1) % 7]] for i in range(7))
              for p in ((0, *q) for q in itertools.permutations(range(1, 7))))
    t = euclidean_tour(small)
    assert sum(Ds[t[i], t[(i + 1) % 7]] for i in range(7)) >= opt - 1e-9


def test_tour_without_manual_order_uses_the_computed_tour():
    s = load_scenario("paper", ["tour=null"])
    g = NavigationGraph.from_scenario(s)
    strat = make_strategy("tour", s, g, np.random.default_rng(0))
    assert strat.tour == euclidean_tour(g.targets)


@pytest.mark.parametrize("name", ["adaptive", "tour", "random"])
def test_single_vehicle_two_targets(name):
    s = load_scenario("crossing")
    g = NavigationGraph.from_scenario(s)
    strat = make_strategy(name, s, g, np.random.default_rng(1))
    pos = np.array(s.team.starts, float)
    zero = np.zeros(g.grid.shape)
    d = strat.route(pos, np.ones(1, bool), np.ones(2), zero)
    check_decision(d, 1, 2)
    if name == "tour":
        assert d.goals == [1]  # the nearest tour vertex, then on along the tour
        assert strat.route(g.targets[[1]], np.ones(1, bool), np.ones(2), zero).goals == [0]
        return
    assert d.goals == [0]  # the vehicle sits on target 1 (within the visit radius)
    d2 = strat.route(g.targets[[0]], np.ones(1, bool), np.array([0.1, 1.0]), zero)
    assert d2.goals == [1]


def test_sparse_graph_falls_back_to_direct_goal_edges():
    # k = 1: every vertex has one out-edge, so three disjoint routes rarely exist
    s = load_scenario("paper", ["routing.k_nearest=1"])
    g = NavigationGraph.from_scenario(s)
    trace = np.arange(1.0, 11.0)
    d = make_strategy("adaptive", s, g, np.random.default_rng(0)).route(
        np.array(s.team.starts, float), np.ones(3, bool), trace, np.zeros(g.grid.shape)
    )
    check_decision(d, 3, 10)
    assert sorted(d.goals) == [7, 8, 9]


def test_ortools_backend_through_the_strategy():
    pytest.importorskip("ortools")
    s = load_scenario("paper", ["routing.backend=ortools", "routing.ortools_time_limit_s=0.2"])
    g = NavigationGraph.from_scenario(s)
    d = make_strategy("adaptive", s, g, np.random.default_rng(0)).route(
        np.array(s.team.starts, float), np.ones(3, bool), np.arange(1.0, 11.0),
        np.zeros(g.grid.shape),
    )
    check_decision(d, 3, 10)
    assert d.plan.lower_bound <= d.plan.cost


def test_bad_arguments(paper):
    s, g = paper
    with pytest.raises(ValueError, match="strategy must be"):
        make_strategy("greedy", s, g, np.random.default_rng(0))
    with pytest.raises(ValueError, match="Generator"):
        make_strategy("random", s, g, 0)
    strat = make_strategy("adaptive", s, g, np.random.default_rng(0))
    pos = np.array(s.team.starts, float)
    with pytest.raises(ValueError, match="target_uncertainty"):
        strat.route(pos, np.ones(3, bool), np.ones(4), np.zeros(g.grid.shape))
    with pytest.raises(ValueError, match="positions"):
        strat.route(pos[:2], np.ones(3, bool), np.ones(10), np.zeros(g.grid.shape))
    with pytest.raises(ValueError, match=">= 0"):
        vertex_weights([-1.0, 1.0], 1.0)
    assert vertex_weights([0.0, 0.0], 4.0).tolist() == [2.0, 2.0]
