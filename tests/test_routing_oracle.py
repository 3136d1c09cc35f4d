"""plan_routes against an independent exact optimum (Sect. 3.1, eq. 10), delta_i > 0.

The oracle is a mixed-integer programme solved by HiGHS (``scipy.optimize.milp``)
that shares no code with the router: binary x_uv per edge, binary y_i = "interior
vertex i is visited", degree constraints (every start leaves once, every goal is
entered once, an interior vertex is entered and left y_i times) and
Miller-Tucker-Zemlin potentials on the interior-interior edges, which forbid
every cycle (starts have no in-edges and goals no out-edges in the model, so
every cycle would lie among interior vertices). Its feasible set is exactly the
set of route systems, so its optimum is the optimum of eq. (10). The MILP is
checked against a depth-first brute force over all route systems on tiny instances.

Instances are k-nearest-neighbour digraphs on random points of the paper's
20 m x 10 m domain (m targets, n vehicles as starts, n targets as goals, the
others interior), edge weights = distance times an asymmetric factor (a cost map
makes w(i, j) != w(j, i)), vertex weights delta_i = delta * lambda_i with random
traces and delta from small to large against the edge weights, so that the
assignment closes subtours on a good share of the instances.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import Bounds, LinearConstraint, milp

from windward.routing import NoRouteError, plan_routes

inf = np.inf


# --------------------------------------------------------------------------- oracles


def interior_of(N, starts, goals):
    """Vertices that are neither starts nor goals, ascending."""
    ends = set(starts) | set(goals)
    return [v for v in range(N) if v not in ends]


def route_system_cost(A, routes, interior):
    """Eq. (10): edge weights along the routes + delta_i of every unvisited interior vertex."""
    visited = {v for r in routes for v in r}
    edges = sum(A[u, v] for r in routes for u, v in zip(r[:-1], r[1:], strict=True))
    return float(edges + sum(A[i, i] for i in interior if i not in visited))


def assert_route_system(A, starts, goals, routes):
    """Routes are vertex-disjoint paths on existing edges, route k from starts[k] to a goal,
    every goal ending exactly one route, interior vertices only in between."""
    assert len(routes) == len(starts)
    ends = set(starts) | set(goals)
    seen = []
    for k, r in enumerate(routes):
        assert r[0] == starts[k] and r[-1] in goals and len(r) >= 2
        assert all(v not in ends for v in r[1:-1])
        for u, v in zip(r[:-1], r[1:], strict=True):
            assert u != v and np.isfinite(A[u, v]), f"edge {u} -> {v} does not exist"
        seen += r
    assert len(seen) == len(set(seen)), "routes share a vertex"
    assert sorted(r[-1] for r in routes) == sorted(goals)


def assert_plan_is_its_routes(A, starts, goals, plan):
    """``plan`` is a valid route system whose ``unvisited`` and ``cost`` are those of its
    routes (recomputed here, eq. (10))."""
    assert_route_system(A, starts, goals, plan.routes)
    interior = interior_of(len(A), starts, goals)
    visited = {v for r in plan.routes for v in r}
    assert plan.unvisited == [i for i in interior if i not in visited]
    assert plan.cost == pytest.approx(
        route_system_cost(A, plan.routes, interior), rel=1e-9, abs=1e-12
    )


def milp_optimum(A, starts, goals, *, allow_subtours=False):
    """Exact optimum of eq. (10) by a MILP (HiGHS, zero gap tolerance).

    HiGHS runs with presolve off: with presolve on (SciPy 1.17.1) it reported as
    optimal a plan costing 10.97 on an instance whose optimum (found by the router,
    confirmed by the brute force) is 6.35.

    Parameters
    ----------
    allow_subtours : bool
        Drop the MTZ constraints: the MILP is then the assignment relaxation of
        Sect. 3.1 (interior vertices may form cycles), whose value is eq. (7).

    Returns
    -------
    (cost, routes) or None
        ``cost`` is recomputed from the extracted routes (not the solver's objective);
        None if no route system exists. With ``allow_subtours``: (value, None), the
        solver's objective plus the constant sum of delta_i.
    """
    A = np.asarray(A, dtype=float)
    N = len(A)
    S, G = set(starts), set(goals)
    interior = interior_of(N, starts, goals)
    K = len(interior)
    pos = {v: q for q, v in enumerate(interior)}
    E = [
        (u, v)
        for u in range(N)
        for v in range(N)
        if u != v and np.isfinite(A[u, v]) and u not in G and v not in S
    ]
    nE = len(E)
    n_var = nE + 2 * K  # x_e, y_i, potential p_i
    c = np.zeros(n_var)
    c[:nE] = [A[u, v] for u, v in E]
    c[nE : nE + K] = [-A[i, i] for i in interior]  # + sum delta_i, a constant
    rows, cols, vals, lo, hi = [], [], [], [], []

    def add(entries, low, high):
        r = len(lo)
        for j, a in entries:
            rows.append(r)
            cols.append(j)
            vals.append(a)
        lo.append(low)
        hi.append(high)

    for s in starts:
        add([(e, 1.0) for e, (u, _) in enumerate(E) if u == s], 1, 1)
    for g in goals:
        add([(e, 1.0) for e, (_, v) in enumerate(E) if v == g], 1, 1)
    for i in interior:
        y = nE + pos[i]
        add([(e, 1.0) for e, (_, v) in enumerate(E) if v == i] + [(y, -1.0)], 0, 0)
        add([(e, 1.0) for e, (u, _) in enumerate(E) if u == i] + [(y, -1.0)], 0, 0)
    for e, (u, v) in enumerate(E):
        if u in pos and v in pos and not allow_subtours:
            # MTZ: x_uv = 1 forces p_v >= p_u + 1, so no cycle among interior vertices
            add([(nE + K + pos[u], 1.0), (nE + K + pos[v], -1.0), (e, float(K))], -inf, K - 1)
    M = sp.csr_matrix((vals, (rows, cols)), shape=(len(lo), n_var))
    integrality = np.r_[np.ones(nE + K), np.zeros(K)]
    ub = np.r_[np.ones(nE + K), np.full(K, max(K - 1, 0))]
    res = milp(
        c,
        constraints=LinearConstraint(M, lo, hi),
        integrality=integrality,
        bounds=Bounds(np.zeros(n_var), ub),
        options={"mip_rel_gap": 0.0, "presolve": False},
    )
    if res.status == 2:  # infeasible
        return None
    assert res.status == 0, res.message
    if allow_subtours:
        return float(res.fun + sum(A[i, i] for i in interior)), None
    succ = {}
    for e, (u, v) in enumerate(E):
        if res.x[e] > 0.5:
            assert u not in succ
            succ[u] = v
    routes = []
    for s in starts:
        r = [s]
        while r[-1] not in G:
            r.append(succ[r[-1]])
            assert len(r) <= N
        routes.append(r)
    assert_route_system(A, starts, goals, routes)
    # every used edge lies on a route: the extracted system is the MILP's whole solution
    assert sum(len(r) - 1 for r in routes) == len(succ)
    return route_system_cost(A, routes, interior), routes


def brute_force_optimum(A, starts, goals):
    """Exact optimum of eq. (10) by depth-first enumeration of every route system
    (route k from starts[k] through unused interior vertices to an unused goal); inf if none."""
    A = np.asarray(A, dtype=float)
    N = len(A)
    interior = interior_of(N, starts, goals)
    G = set(goals)
    best = inf

    def walk(k, path, used, routes, edge_cost):
        nonlocal best
        u = path[-1]
        for v in range(N):
            if v == u or v in used or not np.isfinite(A[u, v]):
                continue
            if v in G:
                done = routes + [path + [v]]
                if k + 1 == len(starts):
                    unvisited = sum(A[i, i] for i in interior if i not in used)
                    best = min(best, edge_cost + A[u, v] + unvisited)
                else:
                    s = starts[k + 1]
                    walk(k + 1, [s], used | {v, s}, done, edge_cost + A[u, v])
            elif v in interior:
                walk(k, path + [v], used | {v}, routes, edge_cost + A[u, v])

    walk(0, [starts[0]], set(starts), [], 0.0)
    return best


# --------------------------------------------------------------------------- instances


def knn_instance(rng, m, n, k, delta, asym=0.6):
    """A routing instance shaped like the mission's (targets 0..m-1, vehicles m..m+n-1).

    Every vertex has edges to its k nearest targets, weight = distance * (1 + asym * U),
    U ~ uniform(0, 1) drawn per direction; A[i, i] = delta * trace_i / sum(trace) for
    random traces; goals = n random targets.
    """
    pts = rng.random((m + n, 2)) * [20.0, 10.0]
    D = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    A = np.full((m + n, m + n), inf)
    for u in range(m + n):
        d = D[u, :m].copy()
        if u < m:
            d[u] = inf
        for v in np.argsort(d, kind="stable")[:k]:
            A[u, v] = D[u, v] * (1.0 + asym * rng.random())
    trace = rng.random(m) ** 2 + 0.05
    A[np.arange(m), np.arange(m)] = delta * trace / trace.sum()
    A[np.arange(m, m + n), np.arange(m, m + n)] = 0.0
    goals = [int(g) for g in rng.choice(m, size=n, replace=False)]
    starts = list(range(m, m + n))
    return A, starts, goals


def instances(seed, count, m_range, n_range, k_range, deltas):
    """``count`` random instances with a fixed seed."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        m = int(rng.integers(*m_range))
        n = int(rng.integers(*n_range))
        k = int(rng.integers(*k_range))
        delta = float(rng.choice(deltas))
        out.append(knn_instance(rng, m, n, k, delta))
    return out


# the paper's size: 10 targets (7 interior) and 3 vehicles, up to 13 targets / 10 interior;
# deltas from ~ one edge (a few m) to many edges, so subtours form and splicing is exercised
PAPER_SIZE = dict(
    m_range=(8, 14), n_range=(2, 4), k_range=(3, 6), deltas=[5.0, 20.0, 40.0, 80.0, 150.0]
)


# --------------------------------------------------------------------------- tests


def check_oracles_agree(cases):
    """MILP and brute force give the same optimum (or both find no route system).

    Returns
    -------
    int
        How many instances have a route system.
    """
    feasible = 0
    for A, starts, goals in cases:
        bf = brute_force_optimum(A, starts, goals)
        got = milp_optimum(A, starts, goals)
        if not np.isfinite(bf):
            assert got is None
            continue
        assert got is not None
        assert got[0] == pytest.approx(bf, rel=1e-9, abs=1e-12)
        feasible += 1
    return feasible


@pytest.mark.parametrize("seed", range(3))
def test_milp_oracle_agrees_with_brute_force_on_small_instances(seed):
    cases = instances(500 + seed, 15, (4, 8), (1, 3), (2, 5), [1.0, 4.0, 10.0, 30.0])
    assert check_oracles_agree(cases) >= 8  # most instances have a route system


def test_milp_oracle_agrees_with_brute_force_at_the_paper_size():
    # k <= 4 keeps the enumeration fast (k = 5 takes up to ~1 s an instance)
    cases = instances(600, 15, **dict(PAPER_SIZE, k_range=(3, 5)))
    assert check_oracles_agree(cases) >= 10


def check_against_oracle(cases):
    """plan_routes' cost equals the MILP optimum on every case (whatever the router claims),
    its reported cost equals the cost of its routes, its lower bound equals the
    assignment value of eq. (7) (the MILP without subtour elimination).

    Returns
    -------
    (feasible, with_subtours)
        Counts of feasible instances and of those where the assignment bound is below
        the optimum (the assignment closed a subtour, so splicing and repair mattered).
    """
    feasible = with_subtours = 0
    for A, starts, goals in cases:
        want = milp_optimum(A, starts, goals)
        if want is None:
            with pytest.raises(NoRouteError):
                plan_routes(A, starts, goals)
            continue
        feasible += 1
        plan = plan_routes(A, starts, goals)
        assert_plan_is_its_routes(A, starts, goals, plan)
        assert plan.cost == pytest.approx(want[0], rel=1e-9, abs=1e-12), (
            f"router {plan.cost} vs optimum {want[0]} (claims optimal: {plan.proven_optimal})"
        )
        bound, _ = milp_optimum(A, starts, goals, allow_subtours=True)
        assert plan.lower_bound == pytest.approx(bound, rel=1e-9, abs=1e-12)
        assert bound <= want[0] * (1 + 1e-9) + 1e-12
        if plan.lower_bound < want[0] * (1 - 1e-9):
            with_subtours += 1
    return feasible, with_subtours


@pytest.mark.parametrize("seed", range(3))
def test_router_matches_the_exact_optimum_at_the_paper_size(seed):
    cases = instances(1000 + seed, 50, **PAPER_SIZE)
    feasible, with_subtours = check_against_oracle(cases)
    # the instances exercise what is being tested: most have routes, many close subtours
    assert feasible >= 30
    assert with_subtours >= 8


@pytest.mark.slow
def test_router_matches_the_exact_optimum_many_instances():
    cases = instances(2000, 400, **PAPER_SIZE)
    feasible, with_subtours = check_against_oracle(cases)
    assert feasible >= 250 and with_subtours >= 80


@pytest.mark.slow
def test_milp_oracle_agrees_with_brute_force_many_instances():
    cases = instances(3000, 150, **PAPER_SIZE)
    assert check_oracles_agree(cases) >= 100


# 20-30 targets: beyond the perturbation round (30 interior) for some, and the branch and
# bound may stop at its node limit, so the router need not be optimal; what it claims must hold
LARGE = dict(m_range=(20, 31), n_range=(3, 6), k_range=(3, 6), deltas=[20.0, 60.0, 150.0, 300.0])


def check_claims(cases):
    """On every feasible case: a valid plan, no cheaper than the optimum, equal to it when
    the router claims ``proven_optimal``, its bound the assignment value of eq. (7).

    Returns
    -------
    (proven, unproven, suboptimal)
        Counts of plans claimed optimal, not claimed, and above the optimum.
    """
    proven = unproven = suboptimal = 0
    for A, starts, goals in cases:
        want = milp_optimum(A, starts, goals)
        if want is None:
            continue
        plan = plan_routes(A, starts, goals)
        assert_route_system(A, starts, goals, plan.routes)
        interior = interior_of(len(A), starts, goals)
        assert plan.cost == pytest.approx(
            route_system_cost(A, plan.routes, interior), rel=1e-9, abs=1e-12
        )
        bound, _ = milp_optimum(A, starts, goals, allow_subtours=True)
        assert plan.lower_bound == pytest.approx(bound, rel=1e-9, abs=1e-12)
        assert plan.cost >= want[0] * (1 - 1e-9) - 1e-12
        if plan.proven_optimal:
            assert plan.cost == pytest.approx(want[0], rel=1e-9, abs=1e-12)
            proven += 1
        else:
            unproven += 1
        suboptimal += plan.cost > want[0] * (1 + 1e-9) + 1e-12
    return proven, unproven, suboptimal


def test_router_claims_hold_on_larger_graphs():
    # measured: 14 feasible, 13 claimed optimal, 1 not claimed (and 0.8 % above the optimum)
    proven, unproven, suboptimal = check_claims(instances(77, 20, **LARGE))
    assert proven >= 8 and unproven >= 1  # both branches of the claim are exercised


@pytest.mark.slow
def test_router_claims_hold_on_larger_graphs_many_instances():
    """Measured (seed 78, 150 instances): 86 feasible, 78 claimed optimal (all are),
    8 not claimed, 3 of them above the optimum (the router's documented limits)."""
    proven, unproven, suboptimal = check_claims(instances(78, 150, **LARGE))
    assert proven >= 50 and unproven >= 1, (proven, unproven, suboptimal)
