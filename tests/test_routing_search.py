"""The router's improvement steps (windward.routing.search) against oracles written here.

The final plan of ``plan_routes`` is checked against an exact optimum elsewhere
(test_routing_oracle.py); there the branch and bound hides a weak local search. Here:

- ``local_search`` ends in a local optimum: no plan in its neighbourhood, enumerated
  here on plain route lists and priced by an independent cost function, is cheaper;
- ``kick_descent`` never returns a worse plan, and returns a local optimum;
- ``matching_cycles`` finds the cycles of a hand-made matching;
- ``branch_and_bound`` finds the best subtour-free matching, by brute force over all
  permutations of a small bipartite matrix.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from windward.routing.problem import bipartite_matrix, solve_assignment
from windward.routing.search import (
    PlanState,
    branch_and_bound,
    insertion_cost,
    kick_descent,
    local_search,
    matching_cycles,
)

inf = math.inf


def system_cost(A, routes, interior):
    """Edge weights along the routes plus the vertex weight of every unvisited interior one."""
    visited = {v for r in routes for v in r}
    edges = sum(A[u][v] for r in routes for u, v in zip(r[:-1], r[1:], strict=True))
    return edges + sum(A[i][i] for i in interior if i not in visited)


def neighbours(routes, interior):
    """Every route system one move away (the move types the search documents).

    Insertion of one unvisited vertex or of two consecutive ones, removal, relocation,
    swap with an unvisited vertex, exchange of two visited vertices, moving or dropping a
    segment of 2 or 3 interior vertices, and swapping the tails of two routes.
    """
    visited = {v for r in routes for v in r}
    unvisited = [i for i in interior if i not in visited]

    def with_route(k, r):
        return [r if q == k else list(routes[q]) for q in range(len(routes))]

    def insertions(rs, seq):
        for k, r in enumerate(rs):
            for p in range(1, len(r)):
                yield [x if q != k else r[:p] + list(seq) + r[p:] for q, x in enumerate(rs)]

    for i in unvisited:
        yield from insertions(routes, [i])
        for j in unvisited:
            if j != i:
                yield from insertions(routes, [i, j])
    for k, r in enumerate(routes):
        for p in range(1, len(r) - 1):
            i = r[p]
            removed = with_route(k, r[:p] + r[p + 1:])
            yield removed  # removal
            yield from insertions(removed, [i])  # relocation (or back in place)
            for j in unvisited:
                yield with_route(k, r[:p] + [j] + r[p + 1:])  # swap
            for length in (2, 3):
                seg = r[p:p + length]
                if len(seg) < length or p + length > len(r) - 1:
                    continue
                cut = with_route(k, r[:p] + r[p + length:])
                yield cut  # drop the segment
                yield from insertions(cut, seg)  # move it, same orientation
    # exchange of two visited interior vertices (same or different routes)
    slots = [(k, p) for k, r in enumerate(routes) for p in range(1, len(r) - 1)]
    for (k1, p1), (k2, p2) in itertools.combinations(slots, 2):
        rs = [list(r) for r in routes]
        rs[k1][p1], rs[k2][p2] = rs[k2][p2], rs[k1][p1]
        yield rs
    # tails: r1 = head1 + tail1, r2 = head2 + tail2 -> head1 + tail2, head2 + tail1
    for k1, k2 in itertools.permutations(range(len(routes)), 2):
        r1, r2 = routes[k1], routes[k2]
        for c1 in range(1, len(r1)):
            for c2 in range(1, len(r2)):
                rs = [list(r) for r in routes]
                rs[k1], rs[k2] = r1[:c1] + r2[c2:], r2[:c2] + r1[c1:]
                yield rs


def feasible(A, routes):
    return all(math.isfinite(A[u][v]) for r in routes for u, v in zip(r[:-1], r[1:], strict=True))


def best_neighbour(A, routes, interior):
    costs = [system_cost(A, rs, interior) for rs in neighbours(routes, interior)
             if feasible(A, rs)]
    return min(costs, default=inf)


def random_state(seed, N=9, n=2, p_edge=0.75):
    """A random problem and a random feasible route system in a :class:`PlanState`."""
    rng = np.random.default_rng(seed)
    A = rng.uniform(0.5, 10.0, (N, N))
    A[rng.random((N, N)) > p_edge] = inf
    np.fill_diagonal(A, rng.uniform(0.0, 25.0, N))
    perm = [int(v) for v in rng.permutation(N)]
    starts, goals, interior = perm[:n], perm[n:2 * n], sorted(perm[2 * n:])
    # a random initial system: some interior vertices dealt to the routes, edges made finite
    dealt = [int(v) for v in rng.permutation(interior)[: int(rng.integers(0, len(interior)))]]
    routes = [[s] for s in starts]
    for v in dealt:
        routes[int(rng.integers(n))].append(v)
    for k, g in enumerate(goals):
        routes[k].append(g)
    for r in routes:
        for u, v in zip(r[:-1], r[1:], strict=True):
            A[u, v] = rng.uniform(0.5, 10.0)
    P = PlanState(A, starts, goals, interior)
    for k, r in enumerate(routes):
        P.set_route(k, r)
    return A, P, interior


def check_state(A, P, interior):
    """The linked lists are a valid route system and ``P.cost()`` is its cost."""
    routes = P.paths()
    seen = [v for r in routes for v in r]
    assert len(seen) == len(set(seen))
    assert sorted(r[-1] for r in routes) == sorted(P.goals)
    assert feasible(A, routes)
    for k, r in enumerate(routes):
        assert all(P.route[v] == k for v in r)
        assert all(P.prv[b] == a for a, b in zip(r[:-1], r[1:], strict=True))
    assert all(P.route[i] == -1 for i in interior if i not in seen)
    assert P.cost() == pytest.approx(system_cost(A, routes, interior), rel=1e-12)
    return routes


@pytest.mark.parametrize("seed", range(25))
def test_local_search_ends_in_a_local_optimum(seed):
    A, P, interior = random_state(seed)
    before = P.cost()
    local_search(P, interior)
    routes = check_state(A, P, interior)
    cost = P.cost()
    assert cost <= before + 1e-12
    assert best_neighbour(A, routes, interior) >= cost - 1e-9 * max(1.0, cost)


@pytest.mark.parametrize("seed", range(25, 35))
def test_kick_descent_never_worsens_and_ends_in_a_local_optimum(seed):
    A, P, interior = random_state(seed, N=10)
    local_search(P, interior)
    descended = P.cost()
    kick_descent(P, interior)
    routes = check_state(A, P, interior)
    assert P.cost() <= descended + 1e-12
    assert best_neighbour(A, routes, interior) >= P.cost() - 1e-9 * max(1.0, P.cost())


def test_kick_descent_escapes_where_only_a_chain_of_insertions_pays():
    """0 -> 4 direct; interior 1, 2, 3 of weight 1.5 with the chain 0 -> 3 -> 1 -> 2 -> 4.
    Inserting 3 alone costs 2 (> 1.5) and no other single or pair insertion is feasible, so
    the descent stays at 1 + 4.5; forcing 3 in (a kick) lets the pair 1, 2 follow: cost 4."""
    A = np.full((5, 5), inf)
    A[0, 4] = 1.0
    A[0, 3] = A[3, 1] = A[1, 2] = A[2, 4] = 1.0
    A[3, 4] = 2.0
    np.fill_diagonal(A, [0.0, 1.5, 1.5, 1.5, 0.0])
    P = PlanState(A, [0], [4], [1, 2, 3])
    P.set_route(0, [0, 4])
    local_search(P, [1, 2, 3])
    assert P.paths() == [[0, 4]] and P.cost() == 5.5
    assert kick_descent(P, [1, 2, 3]) == 1
    assert P.paths() == [[0, 3, 1, 2, 4]]
    assert P.cost() == 4.0


def test_swap_with_an_unvisited_vertex_when_it_is_the_only_move():
    """0 -> 1 -> 3 with 2 unvisited: 1 cannot be removed (no 0 -> 3) and 2 fits nowhere
    else, but 2 taking 1's place trades the weight 5 for 0.5."""
    A = np.full((4, 4), inf)
    A[0, 1] = A[1, 3] = A[0, 2] = A[2, 3] = 1.0
    np.fill_diagonal(A, [0.0, 0.5, 5.0, 0.0])
    P = PlanState(A, [0], [3], [1, 2])
    P.set_route(0, [0, 1, 3])
    local_search(P, [1, 2])
    assert P.paths() == [[0, 2, 3]] and P.cost() == 2.5


def test_exchange_of_two_visited_vertices_when_it_is_the_only_move():
    """0 -> 1 -> 2 -> 3 -> 5 costs 1 + 2 + 1 + 2; exchanging 1 and 3 (not adjacent) gives
    0 -> 3 -> 2 -> 1 -> 5 with every edge 1. No vertex can be removed or relocated (no
    shortcut edges) and the one route has no tail to trade, so no other move applies."""
    A = np.full((6, 6), inf)
    A[0, 1] = A[2, 3] = 1.0
    A[1, 2] = A[3, 5] = 2.0
    A[0, 3] = A[3, 2] = A[2, 1] = A[1, 5] = 1.0
    np.fill_diagonal(A, [0.0, 50.0, 50.0, 50.0, 50.0, 0.0])
    A[4, 4] = 0.0  # 4 is interior, unreachable and free to leave out
    P = PlanState(A, [0], [5], [1, 2, 3, 4])
    P.set_route(0, [0, 1, 2, 3, 5])
    assert P.cost() == 6.0
    local_search(P, [1, 2, 3, 4])
    assert P.paths() == [[0, 3, 2, 1, 5]] and P.cost() == 4.0


@pytest.mark.parametrize("segment", [[1, 2], [1, 2, 6]])
def test_segment_moves_to_another_route_when_it_is_the_only_move(segment):
    """0 -> segment -> 4 and 3 -> 5; the segment's ends are dear (5 each) in its route and
    cheap in the other: 0 -> 4 and 3 -> segment -> 5 cost 4 in all. No vertex of the
    segment can leave or move alone, no tail trade is feasible, and dropping it costs 50
    per vertex, so only moving the whole segment (or-opt, same orientation) improves."""
    A = np.full((7, 7), inf)
    first, last = segment[0], segment[-1]
    for a, b in zip(segment[:-1], segment[1:], strict=True):
        A[a, b] = 1.0
    A[0, first] = A[last, 4] = 5.0
    A[0, 4] = A[3, 5] = A[3, first] = A[last, 5] = 1.0
    np.fill_diagonal(A, 50.0)
    if 6 not in segment:
        A[6, 6] = 0.0  # an isolated interior vertex, free to leave out
    interior = [1, 2, 6]
    P = PlanState(A, [0, 3], [4, 5], interior)
    P.set_route(0, [0, *segment, 4])
    P.set_route(1, [3, 5])
    local_search(P, interior)
    assert P.paths() == [[0, 4], [3, *segment, 5]]
    assert P.cost() == len(segment) + 2  # 0 -> 4, then 3 -> first, the segment, last -> 5


def test_insertion_cost_is_the_cheapest_position():
    A, P, interior = random_state(3, N=9)
    for i in interior:
        if P.route[i] >= 0:
            continue
        d, u = insertion_cost(P, i)
        want = inf
        for r in P.paths():
            for a, b in zip(r[:-1], r[1:], strict=True):
                want = min(want, A[a, i] + A[i, b] - A[a, b])
        assert d == pytest.approx(want) if math.isfinite(want) else d == inf
        if u >= 0:
            assert A[u, i] + A[i, P.nxt[u]] - A[u, P.nxt[u]] == pytest.approx(d)


def test_matching_cycles_of_a_hand_made_matching():
    # interior rows 0..5, columns >= 6 are goals: 0 -> 2 -> 0 is a cycle, 1 -> 1 unvisited,
    # 3 -> 4 -> 5 -> 3 a cycle, and a path 7 (a start row) would reach none of them
    col = np.array([2, 1, 0, 4, 5, 3, 6, 7])
    assert matching_cycles(col, 6) == [[0, 2], [3, 4, 5]]
    # a path into a goal column is no cycle
    assert matching_cycles(np.array([1, 6, 0, 3]), 3) == []
    assert matching_cycles(np.arange(4), 4) == []


def brute_best_subtour_free(C, n_interior):
    """Cheapest perfect matching of C (all permutations) whose interior rows close no cycle."""
    best, best_col = inf, None
    for perm in itertools.permutations(range(len(C))):
        col = np.array(perm)
        value = sum(C[r, col[r]] for r in range(len(C)))
        if value < best and not matching_cycles(col, n_interior):
            best, best_col = value, col
    return best, best_col


def subtour_instance(seed):
    """A bipartite matrix (5 interior + 1 start rows) and its interior count; the vertices are
    dear, so the optimal matching usually closes cycles."""
    rng = np.random.default_rng(100 + seed)
    N = 7
    A = rng.uniform(0.0, 1.0, (N, N))
    np.fill_diagonal(A, rng.uniform(3.0, 6.0, N))
    C, _, _ = bipartite_matrix(A, [0], [1], list(range(2, N)))
    return C, N - 2


@pytest.mark.parametrize("seed", [0, 2, 3, 4, 7, 9])  # seeds whose root matching has a cycle
def test_branch_and_bound_finds_the_best_subtour_free_matching(seed):
    C, m = subtour_instance(seed)
    root = solve_assignment(C)
    assert matching_cycles(root, m), "the instance must exercise the branching"
    want, _ = brute_best_subtour_free(C, m)  # 720 permutations
    col, proven = branch_and_bound(C, m, inf, 10_000, 1e-12)
    assert proven and col is not None
    assert not matching_cycles(col, m)
    assert sorted(col.tolist()) == list(range(len(C)))
    assert float(C[np.arange(len(C)), col].sum()) == pytest.approx(want, rel=1e-12)
    assert want > float(C[np.arange(len(C)), root].sum())  # the bound had to be raised
    # an upper bound at the optimum: nothing cheaper exists, and the search says so
    col2, proven2 = branch_and_bound(C, m, want, 10_000, 1e-9)
    assert col2 is None and proven2
    # no node allowed: the search stops unproven, with nothing found
    assert branch_and_bound(C, m, inf, 0, 1e-12) == (None, False)


def test_branch_and_bound_on_a_subtour_free_root_returns_it():
    """A root assignment without subtours is the optimum (its value is the bound); the search
    used to raise 'min() arg is an empty sequence' there."""
    C, m = subtour_instance(1)
    root = solve_assignment(C)
    assert not matching_cycles(root, m)
    col, proven = branch_and_bound(C, m, inf, 10_000, 1e-12)
    assert proven and col is not None
    assert float(C[np.arange(len(C)), col].sum()) == float(C[np.arange(len(C)), root].sum())


def test_branch_and_bound_against_brute_force_on_many_instances_and_upper_bounds():
    """The product passes the local search's cost as ``upper``; below it, every child of a
    node must still be searched (the children partition the node's matchings)."""
    checked = 0
    for seed in range(10, 70):
        C, m = subtour_instance(seed)
        if not matching_cycles(solve_assignment(C), m):
            continue
        want, _ = brute_best_subtour_free(C, m)
        for upper in (inf, want * 1.02 + 1e-6, want * 1.3):
            col, proven = branch_and_bound(C, m, upper, 10_000, 1e-12)
            assert proven and col is not None, (seed, upper)
            assert not matching_cycles(col, m)
            assert float(C[np.arange(len(C)), col].sum()) == pytest.approx(want, rel=1e-12)
        checked += 1
    assert checked >= 20


@pytest.mark.parametrize("seed", range(20))
def test_splice_cycles_puts_each_cycle_where_it_costs_least(seed):
    """Subtours of unvisited interior vertices (as the assignment closes them), spliced one
    after another: each goes to the cheapest of all (routed edge, break point) positions
    when that beats leaving it out, against every position tried by rebuilding the routes
    and pricing the system whole."""
    from windward.routing.assignment import splice_cycles

    rng = np.random.default_rng(seed)
    N = 14
    A, P, interior = random_state(seed, N=N, n=2, p_edge=0.8)
    free = [v for v in interior if P.route[v] < 0]
    rng.shuffle(free)
    cycles, k = [], 0
    while len(free) - k >= 2:
        size = int(rng.integers(2, min(4, len(free) - k) + 1))
        cycles.append([int(v) for v in free[k : k + size]])
        k += size
    for cyc in cycles:  # the cycle's own edges exist, as in a matching
        for x, y in zip(cyc, cyc[1:] + cyc[:1], strict=True):
            if not math.isfinite(A[x, y]):
                A[x, y] = rng.uniform(0.5, 10.0)
    routes = P.paths()
    P = PlanState(A, P.starts, sorted(P.goals), interior)
    for r, path in enumerate(routes):
        P.set_route(r, path)
    for cyc in cycles:
        before = system_cost(A, routes, interior)
        best = before
        for r, path in enumerate(routes):
            for p in range(len(path) - 1):
                for t in range(len(cyc)):
                    chain = cyc[t + 1 :] + cyc[: t + 1]  # enter at c[t+1], leave from c[t]
                    trial = [list(q) for q in routes]
                    trial[r] = path[: p + 1] + chain + path[p + 1 :]
                    if feasible(A, trial):
                        best = min(best, system_cost(A, trial, interior))
        assert splice_cycles(P, [cyc], A) == (best < before - P.eps)
        routes = check_state(A, P, interior)
        assert system_cost(A, routes, interior) == pytest.approx(best, rel=1e-12)
