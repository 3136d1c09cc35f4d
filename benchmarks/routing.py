"""Routing benchmark: the assignment router against OR-Tools on the same random k-NN instances.

Instances: m targets on a jittered lattice (spacing 4 m, like the paper's ten
targets in 20 m x 10 m), k-NN edges (k = 4) made symmetric so that every goal can
be entered, edge weight = Euclidean length x U(1, 2.5) (a stand-in for the
disturbance-dependent traversal cost), n vehicles at random positions joined to
their k nearest targets, goals = the n targets of largest random trace, vertex
weights delta * lambda_i (Sect. 3.3). Instances without a vertex-disjoint
route system are redrawn.

The speed cases (1000 targets x 50 vehicles, median of 5) also run on heavy vertex
weights, comparable to the edge weights (``instance(..., heavy=...)``): most interior
targets are then worth a detour, the hard case for the local search.

Run:  /work/venv/bin/python benchmarks/routing.py            (about 1-2 minutes)
      /work/venv/bin/python benchmarks/routing.py --quick    (fewer instances)
      /work/venv/bin/python benchmarks/routing.py --speed    (the speed cases only)
      /work/venv/bin/python benchmarks/routing.py --edge-costs 120   (a routing event's
          edge costs: a warehouse mission's calls recorded, then replayed pinned, CPU time)
      /work/venv/bin/python benchmarks/routing.py --events 600 [--profile]   (whole routing
          events, strategy.decide, recorded and replayed pinned: CPU time and a digest of
          the decisions, equal between commits iff their routing is bit-identical)
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial import cKDTree

from compare_commits import pin_to_one_core
from windward.routing import NoRouteError, plan_routes
from windward.routing.ortools import build_model, search_parameters
from windward.routing.problem import validate_problem


def instance(rng, m, n, k=4, delta=20.0, spacing=4.0, heavy=None):
    """One random instance (A, starts, goals); ``heavy``: vertex weights ``heavy`` x the
    median target edge weight x U(0.5, 1.5) instead of delta * lambda_i (weights
    comparable to the edges: most interior targets are worth a detour)."""
    cols = int(np.ceil(np.sqrt(2 * m)))
    cells = np.array([(i % cols, i // cols) for i in range(m)], float)
    T = (cells + 0.5 + rng.uniform(-0.35, 0.35, (m, 2))) * spacing
    lo, hi = T.min(0), T.max(0)
    V = lo + rng.random((n, 2)) * (hi - lo)
    tree = cKDTree(T)
    A = np.full((m + n, m + n), np.inf)
    _, idx = tree.query(T, k=min(k, m - 1) + 1)
    for i in range(m):
        for j in idx[i, 1:]:
            d = np.linalg.norm(T[i] - T[j])
            A[i, j] = d * rng.uniform(1, 2.5)
            A[j, i] = d * rng.uniform(1, 2.5)
    _, idx = tree.query(V, k=k)
    for v in range(n):
        for j in np.atleast_1d(idx[v]):
            A[m + v, j] = np.linalg.norm(V[v] - T[j]) * rng.uniform(1, 2.5)
    trace = rng.uniform(0.2, 2.0, m)
    A[np.arange(m), np.arange(m)] = delta * trace / trace.sum()
    if heavy is not None:
        edges = A[:m, :m][np.isfinite(A[:m, :m]) & ~np.eye(m, dtype=bool)]
        A[np.arange(m), np.arange(m)] = heavy * np.median(edges) * rng.uniform(0.5, 1.5, m)
    goals = [int(g) for g in np.argsort(-trace, kind="stable")[:n]]
    return A, list(range(m, m + n)), goals


def feasible_instance(rng, m, n, delta, heavy=None):
    for _ in range(100):
        A, s, g = instance(rng, m, n, delta=delta, heavy=heavy)
        try:
            plan_routes(A, s, g, improve=False)
            return A, s, g
        except NoRouteError:
            continue
    raise RuntimeError(f"no feasible instance for m={m}, n={n}")


def timed(fn, *args, repeat=1, **kwargs):
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn(*args, **kwargs)
        best = min(best, time.perf_counter() - t)
    return out, best


def quality(rng, trials, ortools_s):
    """Paper-size instances: 7-10 targets + 3 vehicles (10-13 vertices), k = 4."""
    rows = []
    for t in range(trials):
        m = 7 + t % 4
        delta = [0.0, 5.0, 20.0, 50.0, 100.0][t % 5]
        A, s, g = feasible_instance(rng, m, 3, delta)
        ours, t_ours = timed(plan_routes, A, s, g, repeat=3)
        peer = plan_routes(A, s, g, backend="ortools", time_limit_s=ortools_s)
        rows.append((m, delta, ours.cost, peer.cost, ours.lower_bound, t_ours, ours.proven_optimal))
    r = np.array([x[2] / x[3] for x in rows])
    gap = np.array([(x[2] - x[4]) / x[2] if x[2] > 0 else 0.0 for x in rows])
    print(f"\n## quality: paper-size instances (10-13 vertices, 3 vehicles, k = 4), {trials} "
          f"instances, delta in {{0, 5, 20, 50, 100}}, OR-Tools GLS {ortools_s:g} s")
    print(f"cost ratio ours / OR-Tools: mean {r.mean():.4f}, worst {r.max():.4f}, "
          f"best {r.min():.4f}")
    print(f"instances where ours is cheaper / equal / dearer: {(r < 1 - 1e-9).sum()} / "
          f"{(abs(r - 1) <= 1e-9).sum()} / {(r > 1 + 1e-9).sum()}")
    print(f"proven optimal by the assignment router: {sum(x[6] for x in rows)} / {trials}")
    print(f"gap to the assignment lower bound: mean {gap.mean():.2%}, max {gap.max():.2%}")
    print(f"assignment router time: median {np.median([x[5] for x in rows]) * 1e3:.2f} ms")


def ortools_first_solution(A, starts, goals, time_limit_s: float) -> dict:
    """OR-Tools' model build time and its search time to the first solution and to the
    first feasible one (no priced missing edge; None if none within ``time_limit_s``)."""
    a, s, g, interior = validate_problem(A, starts, goals)
    t0 = time.perf_counter()
    model = build_model(a, s, g, interior)
    routing = model.routing
    t1 = time.perf_counter()
    first_feasible: list[float] = []
    first_any: list[float] = []

    def on_solution():
        if not first_any:
            first_any.append(time.perf_counter())
        if not first_feasible and routing.CostVar().Value() < model.missing_edge_cost:
            first_feasible.append(time.perf_counter())
            routing.solver().FinishCurrentSearch()

    routing.AddAtSolutionCallback(on_solution)
    routing.SolveWithParameters(search_parameters(time_limit_s))
    return {
        "build_s": t1 - t0,
        "first_feasible_s": first_feasible[0] - t1 if first_feasible else None,
        "first_solution_s": first_any[0] - t1 if first_any else None,
    }


def scaling(rng, sizes, gls_s, feasible_cap_s):
    print(f"\n## scaling: OR-Tools first solution / first feasible solution (capped at "
          f"{feasible_cap_s:g} s) and GLS {gls_s:g} s for cost")
    print("| targets | vehicles | delta | ours ms | OR-Tools build ms | OR-Tools 1st sol. ms "
          "(missing edges priced) | OR-Tools 1st feasible ms | feasible / ours time "
          "| cost ours / OR-Tools GLS | ours gap to bound |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for m, n, delta in sizes:
        A, s, g = feasible_instance(rng, m, n, delta)
        ours, t_ours = timed(plan_routes, A, s, g, repeat=3 if m < 1000 else 5)
        stats = ortools_first_solution(A, s, g, feasible_cap_s)
        ff = stats.get("first_feasible_s")
        ff_txt = f"{ff * 1e3:.0f}" if ff is not None else f"> {feasible_cap_s * 1e3:.0f}"
        ratio = f"{ff / t_ours:.0f}x" if ff is not None else f"> {feasible_cap_s / t_ours:.0f}x"
        first = stats.get("first_solution_s")
        first_txt = f"{first * 1e3:.0f}" if first is not None else "none"
        if m <= 200:
            try:
                gls = plan_routes(A, s, g, backend="ortools", time_limit_s=gls_s)
                gls_ratio = f"{ours.cost / gls.cost:.4f}"
            except RuntimeError:
                gls_ratio = f"OR-Tools: no feasible plan in {gls_s:g} s"
        else:
            gls_ratio = "not run"
        gap = (ours.cost - ours.lower_bound) / ours.cost
        print(f"| {m} | {n} | {delta:g} | {t_ours * 1e3:.1f} | {stats['build_s'] * 1e3:.0f} "
              f"| {first_txt} | {ff_txt} | {ratio} | {gls_ratio} | {gap:.2%} |", flush=True)


def speed(seed, instances=3, m=1000, n=50):
    """plan_routes at m targets x n vehicles, median of 5 runs per instance: the light
    weights delta * lambda_i (delta = 20) and the heavy ones (vertex weights 1x and 2x the
    median edge weight)."""
    print(f"\n## speed: plan_routes at {m} targets x {n} vehicles, median of 5 runs, "
          f"{instances} instances per case (target <= 50 ms)")
    print("| case | median ms per instance | cost per instance | visited interior |")
    print("|---|---|---|---|")
    for name, delta, heavy in (("light, delta = 20", 20.0, None),
                               ("heavy, vertex weights ~ 1x edge", 20.0, 1.0),
                               ("heavy, vertex weights ~ 2x edge", 20.0, 2.0)):
        rng = np.random.default_rng(seed)
        ms, costs, visited = [], [], []
        for _ in range(instances):
            A, s, g = feasible_instance(rng, m, n, delta, heavy)
            times = []
            for _ in range(5):
                t = time.perf_counter()
                plan = plan_routes(A, s, g)
                times.append(time.perf_counter() - t)
            ms.append(1e3 * float(np.median(times)))
            costs.append(plan.cost)
            visited.append(sum(len(r) - 2 for r in plan.routes))
        print(f"| {name} | {', '.join(f'{x:.1f}' for x in ms)} | "
              f"{', '.join(f'{c:.4f}' for c in costs)} | {', '.join(map(str, visited))} |",
              flush=True)


def edge_costs(duration, scenario="warehouse", check_every=10):
    """The edge costs of a mission's routing events (:meth:`NavigationGraph.edge_costs`,
    the bulk of a warehouse routing event, and the fallback's
    :meth:`NavigationGraph.added_edge_costs`): fly ``duration`` s of ``scenario``
    (adaptive, seed 0) recording each call's cost map, positions and extra edges, then
    replay them on a fresh graph, pinned to one core: CPU seconds of the plain calls and of
    the fallback ones (direct start -> goal edges), pairs searched and reused, cells of kept
    fields searched again; every ``check_every``-th call checked bit for bit against
    :meth:`NavigationGraph.vertex_costs` (one full scipy Dijkstra from the targets)."""

    from windward import load_scenario
    from windward.routing import NavigationGraph
    from windward.sim.mission import run_mission

    pin_to_one_core()
    sc = load_scenario(scenario)
    calls = []
    methods = {name: getattr(NavigationGraph, name) for name in ("edge_costs", "added_edge_costs")}

    def recorder(name):
        def recording(self, cost_map, vehicle_positions, extra_edges=(), direct_edges=()):
            calls.append((name, np.array(cost_map, float), np.array(vehicle_positions, float),
                          list(extra_edges), list(direct_edges)))
            return methods[name](self, cost_map, vehicle_positions, extra_edges, direct_edges)
        return recording

    for name in methods:
        setattr(NavigationGraph, name, recorder(name))
    try:
        run_mission(sc, "adaptive", 0, duration=duration)
    finally:
        for name, method in methods.items():
            setattr(NavigationGraph, name, method)
    warm = NavigationGraph.from_scenario(sc)  # compile once, off the clock
    for name, cm, p, ex, dx in calls[:3] + [c for c in calls if c[3] or c[4]][:2]:
        getattr(warm, name)(cm, p, ex, dx)
    g = NavigationGraph.from_scenario(sc)
    cpu = {False: 0.0, True: 0.0}
    checked = 0
    for i, (name, cm, p, ex, dx) in enumerate(calls):
        t = time.process_time()
        got = getattr(g, name)(cm, p, ex, dx)
        cpu[bool(ex or dx)] += time.process_time() - t
        if i % check_every == 0:
            want = g.vertex_costs(cm, p)
            if name == "added_edge_costs":  # the extra edges' entries, then the direct ones
                got, want = got[:len(ex)], want[tuple(np.array(ex, int).reshape(-1, 2).T)]
            else:
                asked = ~np.isnan(got)
                if dx:  # searched from the start's cell: equal to float rounding only
                    asked[tuple(np.array(dx).T)] = False
                got, want = got[asked], want[asked]
            if not np.array_equal(got, want):
                raise AssertionError(f"call {i}: edge costs differ from the full search")
            checked += bool(len(got))  # a call of direct edges alone has none to compare
    c = g._cache
    n_fb = sum(bool(x[3] or x[4]) for x in calls)
    print(f"\n## edge costs: {scenario}, {duration:g} s adaptive seed 0, {len(calls)} calls "
          f"({n_fb} with the fallback's direct edges), replayed pinned, CPU time")
    print("| plain calls s | fallback calls s (the added edges alone) | pairs searched | "
          "reused | field cells searched again | checked calls (bit for bit) |")
    print("|---|---|---|---|---|---|")
    print(f"| {cpu[False]:.3f} | {cpu[True]:.3f} | {c.searched} | {c.reused} | "
          f"{c.repaired} | {checked} |")


def events(duration, scenario="warehouse", profile=False, overrides=()):
    """Whole routing events (``strategy.decide``: edge costs, the router, the fallback) of a
    mission of ``duration`` s (adaptive, seed 0), recorded with their inputs and replayed on
    a fresh strategy pinned to one core: CPU seconds, fallbacks, and a digest of every
    decision's routes, adjacency and plan cost (equal across commits iff bit-identical);
    ``profile``: the top functions of a cProfile run of the replay; ``overrides``: the
    scenario's ``--set`` overrides (a routing setting: the mission recorded and the
    replay under it)."""
    import cProfile
    import hashlib
    import pstats

    from windward import load_scenario
    from windward.routing import NavigationGraph
    from windward.routing.strategies import AdaptiveStrategy, make_strategy
    from windward.sim.mission import run_mission

    pin_to_one_core()
    sc = load_scenario(scenario, list(overrides))
    calls, plain = [], AdaptiveStrategy.decide

    def recording(self, state, positions, arrived, trace, cost_map):
        calls.append((state, np.array(positions, float), np.array(arrived),
                      np.array(trace, float), np.array(cost_map, float)))
        return plain(self, state, positions, arrived, trace, cost_map)

    AdaptiveStrategy.decide = recording
    try:
        run_mission(sc, "adaptive", 0, duration=duration)
    finally:
        AdaptiveStrategy.decide = plain

    def fresh():
        return make_strategy("adaptive", sc, NavigationGraph.from_scenario(sc),
                             np.random.default_rng(0))

    warm = fresh()  # compile once, off the clock
    for call in calls[:5]:
        warm.decide(*call)
    strategy, digest = fresh(), hashlib.sha256()
    prof = cProfile.Profile() if profile else None
    t = time.process_time()
    if prof:
        prof.enable()
    fallbacks, n = 0, sc.n_vehicles
    knn_entries = n * (min(sc.routing.k_nearest, len(sc.targets)) + 1)  # + the diagonal
    for call in calls:
        d, _ = strategy.decide(*call)
        # a fallback's adjacency holds direct start -> goal edges besides the k-NN ones
        fallbacks += int(np.isfinite(d.adjacency[-n:]).sum() > knn_entries)
        digest.update(repr((d.routes, d.plan.cost, d.plan.lower_bound)).encode())
        digest.update(d.adjacency.tobytes())
    if prof:
        prof.disable()
    cpu = time.process_time() - t
    print(f"\n## routing events: {scenario} {' '.join(overrides)}, {duration:g} s adaptive "
          f"seed 0, {len(calls)} events replayed pinned: CPU {cpu:.3f} s, "
          f"fallbacks {fallbacks}, digest {digest.hexdigest()[:16]}")
    if prof:
        pstats.Stats(prof).sort_stats("tottime").print_stats(20)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer instances, shorter OR-Tools runs")
    ap.add_argument("--speed", action="store_true",
                    help="only the 1000 x 50 speed cases (light and heavy vertex weights)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--edge-costs", type=float, metavar="DURATION",
                    help="only the edge costs of a warehouse mission of DURATION s, replayed")
    ap.add_argument("--events", type=float, metavar="DURATION",
                    help="only the routing events of a warehouse mission of DURATION s, replayed")
    ap.add_argument("--profile", action="store_true", help="with --events: cProfile the replay")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="with --events: a scenario override (repeatable)")
    args = ap.parse_args(argv)
    if args.events:
        events(args.events, profile=args.profile, overrides=args.overrides)
        return
    if args.edge_costs:
        edge_costs(args.edge_costs)
        return
    speed(args.seed)
    if args.speed:
        return
    rng = np.random.default_rng(args.seed)
    quality(rng, 10 if args.quick else 40, 1.0)
    sizes = [(10, 3, 20.0), (50, 5, 50.0), (50, 10, 200.0), (200, 10, 200.0), (200, 20, 1000.0),
             (1000, 50, 20.0), (1000, 50, 1000.0), (1000, 50, 5000.0)]
    scaling(rng, sizes, 1.0 if args.quick else 5.0, 10.0 if args.quick else 30.0)


if __name__ == "__main__":
    main()
