"""Goal rules of the adaptive, random and tour strategies (Sect. 3.3): hand-made states,
independent re-computations on random traces, chi-square tests of the random draws."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.stats import chisquare

from windward import load_scenario
from windward.routing import NavigationGraph, make_strategy
from windward.routing.strategies import euclidean_tour, tour_phases, vertex_weights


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


@pytest.mark.parametrize("seed", range(3))
def test_adaptive_goals_follow_the_traces_over_many_events(paper, seed):
    """Sect. 3.3 computed independently: goals of the vehicles that did not arrive are kept
    (as a set: the router may swap them between vehicles); the new goals are the largest
    trace(Sigma_D) among the other targets, a target a vehicle sits on only if needed."""
    s, g = paper
    n, m = s.n_vehicles, g.m
    zero = np.zeros(g.grid.shape)
    rng = np.random.default_rng(40 + seed)
    strat = make_strategy("adaptive", s, g, np.random.default_rng(0))
    pos = np.array(s.team.starts, float)
    goals = None
    for _ in range(12):
        trace = rng.gamma(2.0, 1.0, m)  # distinct with probability 1: no ties to break
        arrived = np.ones(n, bool) if goals is None else rng.random(n) < 0.5
        d = strat.route(pos, arrived, trace, zero)
        check_decision(d, n, m)
        kept = set() if goals is None else {x for k, x in enumerate(goals) if not arrived[k]}
        sat_on = np.linalg.norm(g.targets[:, None] - pos[None], axis=-1).min(axis=1)
        sat_on = sat_on <= s.routing.visit_radius_m
        free = [i for i in range(m) if i not in kept]
        order = [i for i in np.argsort(-trace) if i in free and not sat_on[i]]
        order += [i for i in np.argsort(-trace) if i in free and sat_on[i]]
        assert set(d.goals) == kept | set(order[: n - len(kept)])
        np.testing.assert_allclose(np.diag(d.adjacency)[:m], s.routing.delta * trace / trace.sum())
        goals = d.goals
        # arrived vehicles sit on their goal at the next event, the others are under way
        pos = np.array(
            [g.targets[x] if rng.random() < 0.5 else pos[k] * 0.5 + g.targets[x] * 0.5
             for k, x in enumerate(goals)]
        )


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


ALPHA = 1e-3  # false-alarm rate of each chi-square test (fixed seeds: a failure is reproducible)


def test_random_first_goals_are_a_uniform_subset(paper):
    """First event, no vehicle on a target: the goal set is uniform over the C(10, 3) subsets."""
    s, g = paper
    n, m = s.n_vehicles, g.m
    zero = np.zeros(g.grid.shape)
    pos = np.array(s.team.starts, float)
    assert np.linalg.norm(g.targets[:, None] - pos[None], axis=-1).min() > s.routing.visit_radius_m
    subsets = list(itertools.combinations(range(m), n))
    index = {c: q for q, c in enumerate(subsets)}
    counts = np.zeros(len(subsets))
    rng = np.random.default_rng(2024)  # one stream shared by every strategy object
    draws = 10 * len(subsets)  # 10 expected per cell (chi-square needs >= 5)
    for _ in range(draws):
        d = make_strategy("random", s, g, rng).route(pos, np.ones(n, bool), np.ones(m), zero)
        check_decision(d, n, m)
        counts[index[tuple(sorted(d.goals))]] += 1
    assert chisquare(counts).pvalue > ALPHA


def test_random_new_goal_is_uniform_over_the_non_goals_and_seeded(paper):
    """Vehicle 1 arrives at every event: the two other goals are kept, and the new one is
    uniform over the 7 targets that are neither kept nor the goal just reached."""
    s, g = paper
    n, m = s.n_vehicles, g.m
    zero = np.zeros(g.grid.shape)
    pos = np.array(s.team.starts, float)  # on no target: no target is excluded as "sat on"
    arrived = np.array([False, True, False])

    def run(seed, events):
        strat = make_strategy("random", s, g, np.random.default_rng(seed))
        d = strat.route(pos, np.ones(n, bool), np.ones(m), zero)
        out = []
        for _ in range(events):
            before = d.goals
            d = strat.route(pos, arrived, np.ones(m), zero)
            out.append((before, d.goals))
        return out

    assert run(3, 5) == run(3, 5)  # same seed, same goals
    ranks = np.zeros(m - n)
    for before, after in run(7, 100 * (m - n)):
        kept = {x for k, x in enumerate(before) if not arrived[k]}
        assert kept <= set(after) and len(set(after)) == n
        (new,) = set(after) - kept
        eligible = sorted(set(range(m)) - set(before))
        ranks[eligible.index(new)] += 1  # fails (ValueError) if a current goal is drawn
    assert chisquare(ranks).pvalue > ALPHA


def tour_positions(strat):
    """The tour strategy's pointers (its state after the last ``route``)."""
    return list(strat._state.position)


def test_tour_starts_evenly_spread_at_the_cheapest_phases(paper):
    """From the bundled starts: n slots round(j m / n) apart (m = 10, n = 3: gaps 3, 3, 4 in
    cyclic order), rotation and assignment minimising the total distance, checked by brute
    force over every rotation and every assignment of the slots."""
    s, g = paper
    n, m = s.n_vehicles, g.m
    zero = np.zeros(g.grid.shape)
    pos = np.array(s.team.starts, float)
    strat = make_strategy("tour", s, g, np.random.default_rng(0))
    d = strat.route(pos, np.ones(n, bool), np.ones(m), zero)
    assert d.adjacency is None and d.plan is None
    assert d.routes == [[x] for x in d.goals]
    tour = list(s.tour)
    q = tour_positions(strat)
    assert d.goals == [tour[k] for k in q]
    ring = sorted(q)
    gaps = sorted((ring[(i + 1) % n] - ring[i]) % m for i in range(n))
    assert gaps == [3, 3, 4]
    pts = g.targets[tour]
    dist = np.linalg.norm(pos[:, None] - pts[None], axis=-1)
    offsets = [0, 3, 7]  # round(j * 10 / 3)
    best = min(
        sum(dist[k, c] for k, c in enumerate(perm))
        for r in range(m)
        for perm in itertools.permutations([(r + o) % m for o in offsets])
    )
    assert sum(dist[k, c] for k, c in enumerate(q)) == pytest.approx(best, abs=1e-12)


def test_tour_each_vehicle_advances_its_own_pointer(paper):
    """At each event an arrived vehicle moves exactly one tour vertex on, the others stay."""
    s, g = paper
    n, m = s.n_vehicles, g.m
    zero = np.zeros(g.grid.shape)
    strat = make_strategy("tour", s, g, np.random.default_rng(0))
    d = strat.route(np.array(s.team.starts, float), np.ones(n, bool), np.ones(m), zero)
    tour = list(s.tour)
    rng = np.random.default_rng(11)
    for _ in range(30):
        before = tour_positions(strat)
        arrived = rng.random(n) < 0.6
        d = strat.route(g.targets[d.goals], arrived, np.ones(m), zero)
        want = [(q + 1) % m if a else q for q, a in zip(before, arrived, strict=True)]
        assert tour_positions(strat) == want
        assert d.goals == [tour[q] for q in want] and d.routes == [[x] for x in d.goals]


def test_tour_delayed_vehicle_does_not_bunch_the_others(paper):
    """Vehicle 0 is held up for 6 events while 1 and 2 arrive at every one: 1 and 2 keep
    their spacing and step through every vertex, including the one vehicle 0 holds (no
    skip, which would close up on the vehicle ahead); vehicle 0 then resumes one vertex on."""
    s, g = paper
    n, m = s.n_vehicles, g.m
    zero = np.zeros(g.grid.shape)
    strat = make_strategy("tour", s, g, np.random.default_rng(0))
    d = strat.route(np.array(s.team.starts, float), np.ones(n, bool), np.ones(m), zero)
    start = tour_positions(strat)
    held = list(s.tour)[start[0]]
    seen = {1: [], 2: []}
    for step in range(1, 7):
        d = strat.route(g.targets[d.goals], np.array([False, True, True]), np.ones(m), zero)
        q = tour_positions(strat)
        assert q == [start[0], (start[1] + step) % m, (start[2] + step) % m]
        assert (q[2] - q[1]) % m == (start[2] - start[1]) % m
        seen[1].append(d.goals[1])
        seen[2].append(d.goals[2])
    # the delay is long enough that a follower reached the held vertex and did not skip it
    assert held in seen[1] + seen[2]
    d = strat.route(g.targets[d.goals], np.array([True, False, False]), np.ones(m), zero)
    assert tour_positions(strat)[0] == (start[0] + 1) % m


@pytest.mark.parametrize("m, n", [(10, 3), (7, 2), (5, 5), (6, 1), (9, 4)])
def test_tour_phases_spacing_and_optimal_total(m, n):
    """tour_phases on random points: the slots are a rotation of round(j m / n), and no
    rotation and assignment has a smaller total distance (brute force)."""
    rng = np.random.default_rng(100 * m + n)
    pts, pos = rng.random((m, 2)) * 10, rng.random((n, 2)) * 10
    q = tour_phases(pts, pos)
    offsets = [round(j * m / n) for j in range(n)]
    rots = [sorted((r + o) % m for o in offsets) for r in range(m)]
    assert sorted(q) in rots
    dist = np.linalg.norm(pos[:, None] - pts[None], axis=-1)
    best = min(sum(dist[k, c] for k, c in enumerate(perm))
               for r in range(m) for perm in itertools.permutations([(r + o) % m
                                                                      for o in offsets]))
    assert sum(dist[k, c] for k, c in enumerate(q)) == pytest.approx(best, abs=1e-12)


def cycle_length(D, t):
    """Length of the closed tour t under distance matrix D."""
    return sum(D[t[i], t[(i + 1) % len(t)]] for i in range(len(t)))


@pytest.mark.parametrize("m", [4, 5, 8, 12, 15])
def test_euclidean_tour_is_2opt_and_or_opt_optimal(m):
    """The docstring's promise: a permutation starting at 0 that no 2-opt move and no
    move of a segment of 1-3 vertices (either orientation) shortens."""
    rng = np.random.default_rng(5 + m)
    for _ in range(4):
        pts = rng.random((m, 2)) * 10
        tour = euclidean_tour(pts)
        assert sorted(tour) == list(range(m)) and tour[0] == 0
        D = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
        base = cycle_length(D, tour) - 1e-9
        for i, j in itertools.combinations(range(m), 2):  # every 2-opt move of the cycle
            assert cycle_length(D, tour[:i] + tour[i : j + 1][::-1] + tour[j + 1 :]) >= base
        for length in (1, 2, 3):
            if length > m - 2:
                continue
            for i in range(m):
                seg = [tour[(i + q) % m] for q in range(length)]
                rest = [v for v in tour if v not in seg]
                for k in range(len(rest)):
                    for piece in (seg, seg[::-1]):
                        moved = rest[: k + 1] + piece + rest[k + 1 :]
                        assert cycle_length(D, moved) >= base


def test_tour_without_manual_order_uses_the_computed_tour():
    s = load_scenario("paper", ["tour=null"])
    g = NavigationGraph.from_scenario(s)
    strat = make_strategy("tour", s, g, np.random.default_rng(0))
    assert strat.tour == euclidean_tour(g.targets)


def test_single_vehicle_two_targets():
    """crossing: the vehicle starts 0.79 m from target 1 (home), outside the 0.25 m visit
    radius, and 16 m from target 0 (goal)."""
    s = load_scenario("crossing")
    g = NavigationGraph.from_scenario(s)
    pos = np.array(s.team.starts, float)
    zero = np.zeros(g.grid.shape)
    dist = np.linalg.norm(g.targets - pos[0], axis=1)
    assert s.routing.visit_radius_m < dist[1] < dist[0]
    one = np.ones(1, bool)
    # tour: the nearest tour vertex (1), then on along the tour and round again
    tour = make_strategy("tour", s, g, np.random.default_rng(1))
    assert tour.route(pos, one, np.ones(2), zero).goals == [1]
    assert tour.route(g.targets[[1]], one, np.ones(2), zero).goals == [0]
    assert tour.route(g.targets[[0]], one, np.ones(2), zero).goals == [1]
    # adaptive: the larger trace, unless the vehicle sits on that target
    for trace, want in (([1.0, 3.0], 1), ([3.0, 1.0], 0)):
        ad = make_strategy("adaptive", s, g, np.random.default_rng(1))
        d = ad.route(pos, one, np.array(trace), zero)
        check_decision(d, 1, 2)
        assert d.goals == [want]
        assert ad.route(g.targets[[want]], one, np.array(trace), zero).goals == [1 - want]
    # random: after reaching a target, the other one (the only target not sat on)
    for seed in range(5):
        rd = make_strategy("random", s, g, np.random.default_rng(seed))
        first = rd.route(pos, one, np.ones(2), zero).goals[0]
        assert rd.route(g.targets[[first]], one, np.ones(2), zero).goals == [1 - first]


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


def test_unserved_fallback_adds_direct_edges_from_the_unserved_starts_only():
    """routing.fallback=unserved: where the k-NN graph has no system, direct edges only
    from the starts its NoRouteError names unserved (each to every goal it has no edge
    to), the plan a full system on them; fallback=all: from every start to every goal."""
    from windward.routing.problem import NoRouteError, plan_routes

    cases = 0
    for seed in range(6):
        s = load_scenario("paper", ["routing.k_nearest=1"])
        g = NavigationGraph.from_scenario(s)
        rng = np.random.default_rng(seed)
        trace = rng.random(g.m) + 0.1
        pos = np.array(s.team.starts, float)
        zero = np.zeros(g.grid.shape)
        one = np.ones(3, bool)
        starts = list(range(g.m, g.m + 3))
        d_all = make_strategy("adaptive", s, g, rng).route(pos, one, trace, zero)
        goals = d_all.goals
        knn = g.adjacency(zero, pos, vertex_weights(trace, s.routing.delta))
        try:
            plan_routes(knn, starts, goals)
            continue
        except NoRouteError as exc:
            unserved = set(exc.unserved)
        cases += 1
        assert np.all(np.isfinite(d_all.adjacency[np.ix_(starts, goals)]))
        s_u = load_scenario("paper", ["routing.k_nearest=1", "routing.fallback=unserved"])
        d = make_strategy("adaptive", s_u, g, rng).route(pos, one, trace, zero)
        check_decision(d, 3, g.m)
        assert sorted(d.goals) == sorted(goals)
        added = np.isfinite(d.adjacency) & ~np.isfinite(knn)
        assert added.any()
        rows, cols = np.nonzero(added)
        assert set(rows.tolist()) <= unserved and set(cols.tolist()) <= set(goals)
        for v in unserved:
            assert np.all(np.isfinite(d.adjacency[v, goals]))
    assert cases >= 2


def test_ortools_backend_through_the_strategy(monkeypatch):
    """The scenario's backend and time limit reach plan_routes; the plan is a valid route
    system on the decision's adjacency, to the most uncertain targets."""
    pytest.importorskip("ortools")
    import windward.routing.strategies as strategies

    calls = []
    real = strategies.plan_routes

    def spy(A, starts, goals, **kw):
        calls.append(kw)
        return real(A, starts, goals, **kw)

    monkeypatch.setattr(strategies, "plan_routes", spy)
    s = load_scenario("paper", ["routing.backend=ortools", "routing.ortools_time_limit_s=0.2"])
    g = NavigationGraph.from_scenario(s)
    d = make_strategy("adaptive", s, g, np.random.default_rng(0)).route(
        np.array(s.team.starts, float), np.ones(3, bool), np.arange(1.0, 11.0),
        np.zeros(g.grid.shape),
    )
    assert calls == [{"backend": "ortools", "time_limit_s": 0.2}]
    check_decision(d, 3, 10)
    assert sorted(d.goals) == [7, 8, 9]
    A, m = d.adjacency, g.m
    seen = []
    for k, r in enumerate(d.plan.routes):
        assert r[0] == m + k and r[1:] == d.routes[k]
        assert all(np.isfinite(A[u, v]) for u, v in zip(r[:-1], r[1:], strict=True))
        seen += r
    assert len(seen) == len(set(seen))
    unvisited = [i for i in range(m) if i not in seen]
    edges = sum(A[u, v] for r in d.plan.routes for u, v in zip(r[:-1], r[1:], strict=True))
    assert d.plan.cost == pytest.approx(edges + sum(A[i, i] for i in unvisited))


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


def _with_edges(g, cost_map, pos, w, pairs, kind):
    """``adjacency_from_costs`` on ``edge_costs`` with the edges ``pairs`` (searched as
    ``kind``), the reachable ones added as ``extra_edges``."""
    costs = g.edge_costs(cost_map, pos, **{kind: pairs})
    finite = pairs[np.isfinite(costs[pairs[:, 0], pairs[:, 1]])]
    return g.adjacency_from_costs(costs, pos, w, extra_edges=finite)


@pytest.mark.parametrize("fallback", ["all", "unserved"])
def test_fallback_adjacency_is_adjacency_from_costs_with_the_direct_edges(fallback):
    """The fallback writes its direct edges' costs into the k-NN adjacency it holds: the
    very bits of ``adjacency_from_costs`` on ``edge_costs`` with those edges
    (``extra_edges``: searched from the goals, fallback ``all``; ``direct_edges``: from the
    unserved starts, fallback ``unserved``), on a cost map that is not flat."""
    from windward.routing.problem import NoRouteError, plan_routes

    cases = 0
    for seed in range(8):
        s = load_scenario("paper", ["routing.k_nearest=1", f"routing.fallback={fallback}"])
        g = NavigationGraph.from_scenario(s)
        rng = np.random.default_rng(seed)
        trace = rng.random(g.m) + 0.1
        cost_map = rng.random(g.grid.shape) * 2.0
        pos = np.array(s.team.starts, float)
        starts = list(range(g.m, g.m + 3))
        d = make_strategy("adaptive", s, g, np.random.default_rng(seed)).route(
            pos, np.ones(3, bool), trace, cost_map)
        w = vertex_weights(trace, s.routing.delta)
        knn = g.adjacency(cost_map, pos, w)
        try:
            plan_routes(knn, starts, d.goals)
            continue  # no fallback
        except NoRouteError as exc:
            unserved = exc.unserved
        cases += 1
        every = np.array([(v, j) for v in starts for j in d.goals])
        want = _with_edges(g, cost_map, pos, w, every, "extra_edges")
        if fallback == "unserved":
            pairs = np.array([(v, j) for v in unserved for j in d.goals
                              if not np.isfinite(knn[v, j])]).reshape(-1, 2)
            first = _with_edges(g, cost_map, pos, w, pairs, "direct_edges")
            try:
                plan_routes(first, starts, d.goals)
                want = first
            except NoRouteError:
                pass  # the retry from every start, as fallback "all"
        np.testing.assert_array_equal(d.adjacency, want)
        assert not np.array_equal(d.adjacency, knn)
    assert cases >= 2
