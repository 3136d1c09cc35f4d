"""plan_routes against brute force, networkx min-cost flow and its own invariants.

The exact MILP oracle at the paper's size and the OR-Tools backend's tests are in
test_routing_oracle.py and test_routing_ortools.py."""

from __future__ import annotations

import itertools

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from windward.routing import NoRouteError, RoutePlan, plan_routes

inf = np.inf


def plan_cost(A, routes, interior):
    visited = {v for r in routes for v in r}
    edges = sum(A[u, v] for r in routes for u, v in zip(r[:-1], r[1:], strict=True))
    return edges + sum(A[i, i] for i in interior if i not in visited)


def brute_force(A, starts, goals):
    """Optimal cost by enumerating every system of vertex-disjoint start-goal paths."""
    N = len(A)
    interior = [v for v in range(N) if v not in starts and v not in goals]
    best = inf

    def extend(k, used, routes, free_goals):
        nonlocal best
        if k == len(starts):
            best = min(best, plan_cost(A, routes, interior))
            return
        rest = [v for v in interior if v not in used]
        for g in free_goals:
            for length in range(len(rest) + 1):
                for seq in itertools.permutations(rest, length):
                    path = [starts[k], *seq, g]
                    if all(np.isfinite(A[u, v]) for u, v in zip(path[:-1], path[1:], strict=True)):
                        extend(k + 1, used | set(seq), routes + [path], free_goals - {g})

    extend(0, set(), [], set(goals))
    return best


def random_instance(rng, N, n, p_edge, delta_scale):
    A = rng.random((N, N)) * 10
    A[rng.random((N, N)) > p_edge] = inf
    np.fill_diagonal(A, rng.random(N) * delta_scale)
    perm = rng.permutation(N)
    return A, [int(v) for v in perm[:n]], [int(v) for v in perm[n : 2 * n]]


def check_plan(plan: RoutePlan, A, starts, goals):
    """The RoutePlan contract of issue 3."""
    N = len(A)
    interior = [v for v in range(N) if v not in starts and v not in goals]
    assert len(plan.routes) == len(starts)
    seen = []
    for k, r in enumerate(plan.routes):
        assert r[0] == starts[k]
        assert r[-1] in goals
        assert all(v not in starts and v not in goals for v in r[1:-1])
        for u, v in zip(r[:-1], r[1:], strict=True):
            assert np.isfinite(A[u, v]) and u != v
        seen += r
    assert len(seen) == len(set(seen))  # no shared vertex, no repeat
    assert sorted(r[-1] for r in plan.routes) == sorted(goals)
    assert plan.unvisited == sorted(set(interior) - set(seen))
    assert plan.cost == pytest.approx(plan_cost(A, plan.routes, interior), rel=1e-9, abs=1e-12)
    assert plan.lower_bound <= plan.cost + 1e-9


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    N=st.integers(2, 7),
    n=st.integers(1, 3),
    p_edge=st.floats(0.3, 1.0),
    delta_scale=st.sampled_from([0.0, 1.0, 5.0, 30.0]),
)
def test_plan_properties_and_optimality_on_random_graphs(seed, N, n, p_edge, delta_scale):
    n = min(n, N // 2)
    rng = np.random.default_rng(seed)
    A, starts, goals = random_instance(rng, N, n, p_edge, delta_scale)
    best = brute_force(A, starts, goals)
    if not np.isfinite(best):
        with pytest.raises(NoRouteError):
            plan_routes(A, starts, goals)
        return
    plan = plan_routes(A, starts, goals)
    check_plan(plan, A, starts, goals)
    assert plan.lower_bound <= best + 1e-9
    # the optimum whatever the router claims (at this size it must find it)
    assert plan.cost == pytest.approx(best, rel=1e-9, abs=1e-12)
    raw = plan_routes(A, starts, goals, improve=False)  # spliced assignment, no local search
    check_plan(raw, A, starts, goals)
    assert raw.lower_bound == pytest.approx(plan.lower_bound)


def min_cost_disjoint_paths(A, starts, goals):
    """Minimum total weight of n vertex-disjoint start-goal paths: networkx min-cost flow
    on the node-split graph (each vertex has capacity 1)."""
    G = nx.DiGraph()
    N = len(A)
    for v in range(N):
        G.add_edge(("in", v), ("out", v), capacity=1, weight=0)
    for u, v in zip(*np.nonzero(np.isfinite(A)), strict=True):
        if u != v and u not in goals and v not in starts:
            G.add_edge(("out", int(u)), ("in", int(v)), capacity=1, weight=int(A[u, v]))
    for s in starts:
        G.add_edge("S", ("in", s), capacity=1, weight=0)
    for g in goals:
        G.add_edge(("out", g), "T", capacity=1, weight=0)
    G.nodes["S"]["demand"] = -len(starts)
    G.nodes["T"]["demand"] = len(starts)
    try:
        return nx.min_cost_flow_cost(G)
    except nx.NetworkXUnfeasible:
        return None


@pytest.mark.parametrize("seed", range(12))
def test_zero_delta_gives_minimum_cost_disjoint_paths(seed):
    """With delta = 0 the assignment closes no paying subtour, so plan_routes is exactly
    min-cost vertex-disjoint paths, on graphs too large for brute force. Subtour
    splicing with delta > 0 is compared with an exact MILP in test_routing_oracle.py."""
    rng = np.random.default_rng(100 + seed)
    N = int(rng.integers(8, 40))
    n = min(int(rng.integers(1, 6)), N // 2)
    A = rng.integers(1, 50, size=(N, N)).astype(float)
    A[rng.random((N, N)) > 0.25] = inf
    np.fill_diagonal(A, 0.0)
    perm = rng.permutation(N)
    starts, goals = [int(v) for v in perm[:n]], [int(v) for v in perm[n : 2 * n]]
    want = min_cost_disjoint_paths(A, starts, goals)
    if want is None:
        with pytest.raises(NoRouteError):
            plan_routes(A, starts, goals)
        return
    for improve in (True, False):
        plan = plan_routes(A, starts, goals, improve=improve)
        check_plan(plan, A, starts, goals)
        assert plan.cost == pytest.approx(want)
        assert plan.lower_bound == pytest.approx(want)


def test_subtour_is_spliced_when_it_pays():
    # s=0 -> 1 -> g=4 directly; interior 2, 3 form a cheap 2-cycle reachable from 1
    A = np.full((5, 5), inf)
    A[0, 1] = 1.0
    A[1, 4] = 1.0
    A[2, 3] = A[3, 2] = 0.5
    A[1, 2] = 1.0
    A[3, 4] = 1.0
    A[1, 1], A[2, 2], A[3, 3] = 10.0, 10.0, 10.0
    plan = plan_routes(A, [0], [4], improve=False)
    # matching: 0->1->4 plus the cycle 2<->3 (value 3); splicing 1->2->3->4 costs 3.5 < 20
    assert plan.lower_bound == pytest.approx(3.0)
    assert plan.routes == [[0, 1, 2, 3, 4]]
    assert plan.cost == pytest.approx(3.5)
    assert plan.unvisited == []


def test_subtour_left_unvisited_and_paid_when_splicing_does_not_pay():
    A = np.full((5, 5), inf)
    A[0, 1] = A[1, 4] = 1.0
    A[1, 2] = A[3, 4] = 50.0
    A[2, 3] = A[3, 2] = 0.5
    A[1, 1], A[2, 2], A[3, 3] = 10.0, 2.0, 2.0
    plan = plan_routes(A, [0], [4])
    assert plan.routes == [[0, 1, 4]]
    assert plan.unvisited == [2, 3]
    assert plan.cost == pytest.approx(2.0 + 4.0)  # the cycle's vertices are paid
    assert plan.lower_bound == pytest.approx(3.0)


def test_no_route_error_names_the_unserved_start():
    # starts 0 and 1 both have their only edge into vertex 2
    A = np.full((5, 5), inf)
    A[0, 2] = A[1, 2] = 1.0
    A[2, 3] = A[2, 4] = 1.0
    np.fill_diagonal(A, 1.0)
    with pytest.raises(NoRouteError, match="cannot be served") as info:
        plan_routes(A, [0, 1], [3, 4])
    assert len(info.value.unserved) == 1 and info.value.unserved[0] in (0, 1)
    assert isinstance(info.value, ValueError)
    # a start with no edge at all is always the one named
    B = np.full((4, 4), inf)
    B[0, 2] = 1.0
    with pytest.raises(NoRouteError) as info:
        plan_routes(B, [0, 1], [2, 3])
    assert info.value.unserved == [1]


@pytest.mark.parametrize(
    "A, starts, goals, match",
    [
        (np.zeros((3, 4)), [0], [1], "square"),
        (np.array([[0, np.nan], [1, 0]]), [0], [1], "NaN"),
        (np.array([[0, -1.0], [1, 0]]), [0], [1], ">= 0"),
        (np.zeros((3, 3)), [0, 0], [1, 2], "distinct"),
        (np.zeros((3, 3)), [0], [0], "disjoint"),
        (np.zeros((3, 3)), [0], [5], "out of range"),
        (np.zeros((3, 3)), [0, 1], [2], "as many"),
        (np.zeros((3, 3)), [], [], "non-empty"),
        (np.zeros((3, 3)), [0.5], [1], "integer"),
        (np.array([[0, 1, 1], [1, inf, 1], [1, 1, 0]]), [0], [2], "finite"),
    ],
)
def test_bad_input_raises_value_error(A, starts, goals, match):
    with pytest.raises(ValueError, match=match):
        plan_routes(A, starts, goals)


def test_unknown_backend():
    with pytest.raises(ValueError, match="backend"):
        plan_routes(np.zeros((2, 2)), [0], [1], backend="magic")


def max_disjoint_routes(A, starts, goals):
    """Largest number of vertex-disjoint start-goal paths, by networkx max flow on the
    vertex-split graph (each vertex v -> v' with capacity 1)."""
    G = nx.DiGraph()
    N = len(A)
    for v in range(N):
        G.add_edge(("in", v), ("out", v), capacity=1)
    for u in range(N):
        for v in range(N):
            if u != v and np.isfinite(A[u, v]) and u not in goals and v not in starts:
                G.add_edge(("out", u), ("in", v), capacity=1)
    for s in starts:
        G.add_edge("S", ("in", s), capacity=1)
    for g in goals:
        G.add_edge(("out", g), "T", capacity=1)
    return int(nx.maximum_flow_value(G, "S", "T"))


@pytest.mark.parametrize("seed", range(6))
def test_no_route_error_counts_the_routes_that_exist(seed):
    """The error's "at most k of n routes" and its unserved starts against max flow."""
    rng = np.random.default_rng(seed)
    found = 0
    for _ in range(200):
        A, starts, goals = random_instance(rng, 9, 3, 0.18, 5.0)
        k = max_disjoint_routes(A, starts, goals)
        if k == len(starts):
            continue
        with pytest.raises(NoRouteError, match=rf"at most {k} of 3 routes exist") as info:
            plan_routes(A, starts, goals)
        unserved = info.value.unserved
        assert len(unserved) == 3 - k and set(unserved) <= set(starts)
        # the other starts can all be served at once
        served = [s for s in starts if s not in unserved]
        if served:
            assert max_disjoint_routes(A, served, goals) == len(served)
        found += 1
        if found == 3:
            break
    assert found == 3


def test_negative_weight_error_names_the_negative_entry():
    # zeros and weights below 1 come first in row-major order: the message must not name them
    A = np.array([[0, 0.5, 2.0], [1.0, 0, -1.0], [1.0, 1.0, 0]])
    with pytest.raises(ValueError, match=r"A\[1, 2\] = -1$"):
        plan_routes(A, [0], [2])


@pytest.mark.parametrize("starts", [[0.0], np.array([0.0], np.float32), np.array([0])])
def test_integral_starts_of_any_numeric_dtype_are_vertex_indices(starts):
    A = np.array([[0, 1, inf], [inf, 5.0, 1], [inf, inf, 0]])
    plan = plan_routes(A, starts, np.array([2.0]))
    assert plan.routes == [[0, 1, 2]] and plan.cost == 2.0


@pytest.mark.parametrize("starts", [[True], ["0"], [0j]])
def test_non_numeric_starts_raise(starts):
    # bool and complex are not indices even when integral; a string must not reach np.round
    with pytest.raises(ValueError, match="starts must hold integer vertex indices"):
        plan_routes(np.zeros((3, 3)), starts, [2])


def spliced_assignment_cost(A, starts, goals):
    """The documented improve=False plan, rebuilt here: SciPy's optimal assignment on the
    bipartite matrix (rows interior + starts, columns interior + goals), then each subtour,
    in order of its smallest vertex, spliced at its cheapest (route edge, broken cycle edge)
    when that costs less than its vertex weights. Returns the plan's cost."""
    from scipy.optimize import linear_sum_assignment

    N = len(A)
    interior = [v for v in range(N) if v not in starts and v not in goals]
    rows, cols = interior + list(starts), interior + list(goals)
    r, c = linear_sum_assignment(A[np.ix_(rows, cols)])
    succ = {rows[i]: cols[j] for i, j in zip(r, c, strict=True)}
    routes = []
    for s in starts:
        path = [s]
        while path[-1] not in goals:
            path.append(succ[path[-1]])
        routes.append(path)
    seen = {v for p in routes for v in p}
    for v in interior:
        if v in seen or succ[v] == v:
            continue
        cyc = [v]
        while succ[cyc[-1]] != v:
            cyc.append(succ[cyc[-1]])
        seen |= set(cyc)
        L = len(cyc)
        best = (inf, None, None)
        for k, p in enumerate(routes):
            for q in range(len(p) - 1):
                u, w = p[q], p[q + 1]
                for t in range(L):  # drop the cycle edge cyc[t] -> cyc[t + 1]
                    seq = [cyc[(t + 1 + x) % L] for x in range(L)]
                    d = (A[u, seq[0]] + sum(A[a, b] for a, b in zip(seq[:-1], seq[1:], strict=True))
                         + A[seq[-1], w] - A[u, w])
                    if d < best[0]:
                        best = (d, (k, q), seq)
        if best[0] < sum(A[x, x] for x in cyc) - 1e-9:
            (k, q), seq = best[1], best[2]
            routes[k] = routes[k][: q + 1] + seq + routes[k][q + 1:]
    return plan_cost(A, routes, interior), routes


@pytest.mark.parametrize("seed", range(4))
def test_spliced_assignment_is_the_documented_construction(seed):
    """improve=False against a rebuild of the assignment and the splicing rule, on
    instances whose assignment closes subtours (dear vertices, cheap edges among them)."""
    rng = np.random.default_rng(500 + seed)
    checked = 0
    for _ in range(60):
        A, starts, goals = random_instance(rng, 9, 2, 0.8, 30.0)
        try:
            plan = plan_routes(A, starts, goals, improve=False)
        except NoRouteError:
            continue
        if plan.proven_optimal:  # no subtour: nothing to splice
            continue
        want, routes = spliced_assignment_cost(A, starts, goals)
        check_plan(plan, A, starts, goals)
        assert plan.cost == pytest.approx(want, rel=1e-9), (plan.routes, routes)
        checked += 1
    assert checked >= 5


# --------------------------------------------------------------------------- sparse assignment


def _random_cost(rng, n, density, scale, ties):
    C = np.where(rng.random((n, n)) < density, rng.random((n, n)) * scale, inf)
    return np.round(C * 4) / 4 if ties else C


@pytest.mark.parametrize("seed", range(3))
def test_sparse_assignment_reaches_scipys_optimum(seed):
    """The compiled solver (used above 256 rows) against SciPy's dense solver: the same
    optimal value, a permutation, None exactly when no perfect matching exists."""
    from scipy.optimize import linear_sum_assignment

    from windward.routing.lap import sparse_assignment

    rng = np.random.default_rng(seed)
    infeasible = 0
    for t in range(150):
        n = int(rng.integers(1, 45))
        C = _random_cost(rng, n, rng.uniform(0.05, 0.6), [1.0, 10.0, 1e3][t % 3], t % 2 == 0)
        col = sparse_assignment(C)
        try:
            r, c = linear_sum_assignment(C)
        except ValueError:
            infeasible += 1
            assert col is None
            continue
        assert sorted(col.tolist()) == list(range(n))
        np.testing.assert_allclose(C[np.arange(n), col].sum(), C[r, c].sum(), rtol=1e-12)
    assert 10 <= infeasible <= 140


def test_large_problems_reach_the_optimum_of_scipys_sparse_solver(monkeypatch):
    """Above the dense size, solve_assignment's value equals SciPy's sparse solver's on
    routing-shaped instances (k-NN edges, a self-match per target), light and heavy."""
    import sys
    from pathlib import Path

    from windward.routing.problem import (
        bipartite_matrix,
        scipy_sparse_assignment,
        solve_assignment,
        validate_problem,
    )

    # the benchmark's instance generator, imported for this test only
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parent.parent / "benchmarks"))
    monkeypatch.delitem(sys.modules, "routing", raising=False)
    from routing import feasible_instance

    for heavy in (None, 1.0):
        rng = np.random.default_rng(5)
        A, s, g = feasible_instance(rng, 400, 20, 20.0, heavy)
        C = bipartite_matrix(*validate_problem(A, s, g))[0]
        assert len(C) > 256
        mine, ref = solve_assignment(C), scipy_sparse_assignment(C)
        np.testing.assert_allclose(C[np.arange(len(C)), mine].sum(),
                                   C[np.arange(len(C)), ref].sum(), rtol=1e-12)


def _hostile_matrix(rng, size, n):
    """A bipartite matrix (rows interior + n starts) of a hostile kind: very sparse or
    dense, zero, tiny and huge weights, empty start rows, empty or shared goal columns."""
    density = rng.choice([0.03, 0.1, 0.25, 0.5, 0.9])
    scale = rng.choice([0.0, 1e-300, 1.0, 1e290])
    C = np.where(rng.random((size, size)) < density, rng.random((size, size)) * scale, inf)
    interior = size - n
    C[np.arange(interior), np.arange(interior)] = rng.random(interior) * scale
    kind = rng.integers(4)
    if kind == 1 and n:  # a start without any edge
        C[interior + rng.integers(n)] = inf
    elif kind == 2 and n:  # a goal column no row can enter
        C[:, interior + rng.integers(n)] = inf
    elif kind == 3 and n > 1:  # every start into one goal column only
        C[interior:] = inf
        C[interior:, interior] = 1.0
    return C


def test_route_matching_decides_as_the_assignment_on_hostile_instances():
    """route_matching's verdict (no row left at -1) against the assignment's own (a solve or
    None), dense and sparse solver; the matching is valid, covers every interior row, and
    is as large as networkx's maximum bipartite matching of the finite pattern."""
    from windward.routing.problem import route_matching, solve_assignment

    rng = np.random.default_rng(14)
    verdicts = set()
    for trial in range(600):
        size = int(rng.integers(1, 14)) if trial % 50 else int(rng.integers(257, 300))
        n = int(rng.integers(1, size + 1))
        C = _hostile_matrix(rng, size, n)
        col = route_matching(C, n)
        perfect = bool((col >= 0).all())
        assert perfect == (solve_assignment(C) is not None)
        verdicts.add(perfect)
        matched = np.flatnonzero(col >= 0)
        assert np.all(np.isfinite(C[matched, col[matched]]))
        assert len(set(col[matched].tolist())) == len(matched)
        assert np.all(col[: size - n] >= 0)
        if size < 50:
            G = nx.Graph()
            G.add_nodes_from(("r", i) for i in range(size))
            G.add_edges_from((("r", i), ("c", j)) for i, j in np.argwhere(np.isfinite(C)))
            top = [("r", i) for i in range(size)]
            best = nx.bipartite.maximum_matching(G, top_nodes=top)
            assert len(matched) == sum(1 for v in best if v[0] == "r")
    assert verdicts == {True, False}


def test_cover_interior_keeps_the_size_and_matches_every_interior_row():
    """cover_interior on maximum matchings that leave interior rows unmatched (found with
    the rows reversed, so the starts are matched first): valid, as large, every interior
    row matched."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import maximum_bipartite_matching

    from windward.routing.problem import cover_interior

    rng = np.random.default_rng(3)
    exercised = 0
    for _ in range(400):
        size = int(rng.integers(2, 12))
        n = int(rng.integers(1, size + 1))
        C = _hostile_matrix(rng, size, n)
        flipped = maximum_bipartite_matching(csr_matrix(np.isfinite(C[::-1])),
                                             perm_type="column")
        col = flipped[::-1].copy()
        before = int((col >= 0).sum())
        exercised += bool((col[: size - n] < 0).any())
        cover_interior(col, size - n)
        matched = np.flatnonzero(col >= 0)
        assert len(matched) == before
        assert np.all(np.isfinite(C[matched, col[matched]]))
        assert len(set(col[matched].tolist())) == len(matched)
        assert np.all(col[: size - n] >= 0)
    assert exercised >= 20


@pytest.mark.parametrize("seed", range(4))
def test_direct_edges_from_the_unserved_starts_admit_a_full_system(seed):
    """The routing fallback's premise (strategies._plan): a NoRouteError's unserved starts,
    given direct edges to every goal, always admit a full route system (the other starts
    keep a maximum one; direct edges use no interior vertex): brute force and the
    router agree on it, over random instances without a system."""
    rng = np.random.default_rng(100 + seed)
    found = 0
    for _ in range(400):
        A, starts, goals = random_instance(rng, 8, 3, 0.2, 5.0)
        try:
            plan_routes(A, starts, goals)
            continue
        except NoRouteError as exc:
            unserved = exc.unserved
        assert unserved
        B = A.copy()
        for s in unserved:
            for g in goals:
                if not np.isfinite(B[s, g]):
                    B[s, g] = 50.0 + rng.random()
        assert brute_force(B, starts, goals) < inf
        check_plan(plan_routes(B, starts, goals), B, starts, goals)
        found += 1
        if found == 8:
            break
    assert found == 8
