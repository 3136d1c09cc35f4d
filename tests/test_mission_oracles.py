"""Mission metrics recomputed from the SAVED run directory (issue 9, item 1).

Every number in ``summary.json`` is recomputed here from ``timeseries.parquet``
and ``events.json`` (read back with pyarrow and json), by code written in this
file: time means by a hand-written trapezoid sum, the per-tick minimum pairwise
distance from the recorded positions, routing events by replaying the route rule on
the recorded positions and the routes of ``events.json``, visits as route targets
reached from outside their visit radius (issue 13) and each target's longest gap,
collisions from the recorded positions, and the Fig. 8 edge cost error from an
independent navigation graph (brute-force k-NN, networkx Dijkstra on the
8-connected grid with DESIGN.md's traversal cost, an independent occupancy test).

The missions record every tick (``mission.record_period_s = mission.dt_s``), so the
per-tick quantities of the summary (minimum separation, visits) have exact oracles.
"""

from __future__ import annotations

import json
import math

import networkx as nx
import numpy as np
import pyarrow.parquet as pq
import pytest

from windward import load_scenario
from windward.sim.mission import Mission
from windward.world import DisturbanceField

DURATION_S = 30.0
WARMUP_S = 10.005
STRATEGIES = ("adaptive", "tour", "random")


# --------------------------------------------------------------------------- the oracle graph


def cell_centres(scenario) -> tuple[np.ndarray, float, tuple[int, int]]:
    """Cell centres (ny, nz, 2) of the scenario's world grid, its cell size and shape."""
    b, cs = scenario.world.bounds, scenario.world.cell_size_m
    ny, nz = round((b.y_max - b.y_min) / cs), round((b.z_max - b.z_min) / cs)
    y = b.y_min + cs * (np.arange(ny) + 0.5)
    z = b.z_min + cs * (np.arange(nz) + 0.5)
    return np.stack(np.meshgrid(y, z, indexing="ij"), axis=-1), cs, (ny, nz)


def free_cells(scenario) -> np.ndarray:
    """(ny, nz) bool: a cell is free when its square keeps ``radius_m`` from every obstacle.

    Written cell by cell: the distance between two axis-aligned rectangles is the norm of
    the per-axis gaps (0 where they overlap on that axis).
    """
    centres, cs, shape = cell_centres(scenario)
    r = scenario.vehicle.radius_m
    free = np.ones(shape, dtype=bool)
    for iy in range(shape[0]):
        for iz in range(shape[1]):
            cy, cz = centres[iy, iz]
            for ob in scenario.world.obstacles:
                gy = max(0.0, ob.y_min - (cy + cs / 2), (cy - cs / 2) - ob.y_max)
                gz = max(0.0, ob.z_min - (cz + cs / 2), (cz - cs / 2) - ob.z_max)
                if math.hypot(gy, gz) < r:
                    free[iy, iz] = False
    return free


def target_cells(scenario) -> list[tuple[int, int]]:
    """The grid cell holding each target (floor of the offset over the cell size)."""
    b, cs = scenario.world.bounds, scenario.world.cell_size_m
    return [
        (int((t.position[0] - b.y_min) // cs), int((t.position[1] - b.z_min) // cs))
        for t in scenario.targets
    ]


def knn_edges(scenario) -> list[tuple[int, int]]:
    """Directed k-NN edges between targets (flown to their cell centres), brute force."""
    centres, _, _ = cell_centres(scenario)
    pts = np.array([centres[c] for c in target_cells(scenario)])
    k = scenario.routing.k_nearest
    edges = []
    for i, p in enumerate(pts):
        d = np.hypot(*(pts - p).T)
        d[i] = np.inf
        order = np.argsort(d, kind="stable")
        # a tie at the k-th neighbour would make the edge set ambiguous
        assert d[order[k - 1]] < d[order[k]], f"k-NN tie at target {i}"
        edges += [(i, int(j)) for j in order[:k]]
    return edges


def grid_graph(scenario, cost_map: np.ndarray) -> nx.Graph:
    """DESIGN.md's traversal graph: 8-connected free cells, no corner cutting, step a -> b
    costs ``|c_a - c_b| (1 + beta (m_a + m_b) / 2)``."""
    centres, _, shape = cell_centres(scenario)
    free = free_cells(scenario)
    beta = scenario.routing.beta
    g = nx.Graph()
    for iy in range(shape[0]):
        for iz in range(shape[1]):
            if not free[iy, iz]:
                continue
            for dy, dz in ((1, 0), (0, 1), (1, 1), (1, -1)):
                jy, jz = iy + dy, iz + dz
                if not (0 <= jy < shape[0] and 0 <= jz < shape[1] and free[jy, jz]):
                    continue
                if dy and dz and not (free[jy, iz] and free[iy, jz]):
                    continue
                length = math.dist(centres[iy, iz], centres[jy, jz])
                w = length * (1 + beta * (cost_map[iy, iz] + cost_map[jy, jz]) / 2)
                g.add_edge((iy, iz), (jy, jz), weight=w)
    return g


def edge_costs(scenario, cost_map: np.ndarray) -> dict[tuple[int, int], float]:
    """Optimal traversal cost of every k-NN target edge on ``cost_map`` (networkx Dijkstra)."""
    g = grid_graph(scenario, cost_map)
    cells = target_cells(scenario)
    dist = {i: nx.single_source_dijkstra_path_length(g, c) for i, c in enumerate(cells)}
    return {(i, j): dist[i][cells[j]] for i, j in knn_edges(scenario)}


def fig8_error(belief_costs: dict, truth_costs: dict) -> float:
    """Fig. 8: the mean difference between the current edge costs and the costs computed
    with perfect information, over the graph's edges (absolute, or over- and under-
    estimates would cancel)."""
    return sum(abs(belief_costs[e] - truth_costs[e]) for e in truth_costs) / len(truth_costs)


def magnitude_on_cells(components, scenario) -> np.ndarray:
    """|mean force| at the cell centres of a field given by its components (a cost map)."""
    centres, _, _ = cell_centres(scenario)
    return np.linalg.norm(DisturbanceField(components).mean(centres), axis=-1)


# --------------------------------------------------------------------------- the missions


@pytest.fixture(scope="module")
def scenario():
    dt = load_scenario("paper").mission.dt_s
    return load_scenario("paper", [f"mission.record_period_s={dt}", f"metrics.warmup_s={WARMUP_S}"])


@pytest.fixture(scope="module")
def truth_costs(scenario):
    return edge_costs(scenario, magnitude_on_cells(scenario.field.components, scenario))


@pytest.fixture(scope="module", params=STRATEGIES)
def run(request, scenario, tmp_path_factory):
    """One saved 30 s mission per strategy, read back from disk, plus the belief cost map
    the routing saw at each event (captured by a spy around ``Mission._route``)."""
    mission = Mission(scenario, request.param, seed=0)
    maps = []
    route = mission._route

    def spy(state, arrived):
        maps.append(state.belief.cost_map().copy())
        route(state, arrived)

    mission._route = spy
    result = mission.run(DURATION_S)
    out = result.save(tmp_path_factory.mktemp(request.param) / "run", figures=False, replay=False)
    table = pq.read_table(out / "timeseries.parquet")
    return {
        "strategy": request.param,
        "summary": json.loads((out / "summary.json").read_text()),
        "events": json.loads((out / "events.json").read_text()),
        "ts": {name: table.column(name).to_numpy() for name in table.column_names},
        "maps": maps,
    }


def trapezoid_mean(t: np.ndarray, u: np.ndarray) -> float:
    """Time average of samples ``u`` at times ``t``: the trapezoid sum over the span."""
    total = 0.0
    for k in range(len(t) - 1):
        total += (t[k + 1] - t[k]) * (u[k] + u[k + 1]) / 2
    return total / (t[-1] - t[0])


def positions(ts: dict, n: int) -> np.ndarray:
    """(T, n, 2) recorded positions."""
    return np.stack([np.stack([ts[f"y_{i}"], ts[f"z_{i}"]], axis=-1) for i in range(n)], axis=1)


# --------------------------------------------------------------------------- the tests


def test_counts_and_time(run, scenario):
    s, ts = run["summary"], run["ts"]
    assert s["strategy"] == run["strategy"] and s["scenario"] == "paper" and s["seed"] == 0
    assert s["n_vehicles"] == len(scenario.team.starts)
    assert s["n_targets"] == len(scenario.targets)
    assert s["sim_time_s"] == pytest.approx(DURATION_S, abs=1e-9)
    # one row per tick, t = k dt
    n_ticks = round(DURATION_S / scenario.mission.dt_s)
    np.testing.assert_allclose(ts["t"], np.arange(n_ticks + 1) * scenario.mission.dt_s,
                               rtol=0, atol=1e-9)


def test_uncertainty_means_by_the_trapezoid_rule(run, scenario):
    s, ts = run["summary"], run["ts"]
    m = len(scenario.targets)
    per_target = [trapezoid_mean(ts["t"], ts[f"uncertainty_target_{j}"]) for j in range(m)]
    np.testing.assert_allclose(s["per_target_mean_uncertainty"], per_target, rtol=1e-10)
    assert s["mean_target_uncertainty"] == pytest.approx(sum(per_target) / m, rel=1e-10)
    final = sum(ts[f"uncertainty_target_{j}"][-1] for j in range(m)) / m
    assert s["final_mean_target_uncertainty"] == pytest.approx(final, rel=1e-12)
    np.testing.assert_allclose(
        ts["uncertainty_mean"],
        np.mean([ts[f"uncertainty_target_{j}"] for j in range(m)], axis=0), rtol=1e-12,
    )
    # at t = 0 every target holds the prior: trace(prior_std^2 I)
    assert ts["uncertainty_target_0"][0] == pytest.approx(2 * scenario.belief.prior_std_N**2)


def test_uncertainty_grows_by_process_noise_unless_a_vehicle_observes_the_cell(run, scenario):
    """Between two ticks a target's trace(Sigma) grows by exactly trace(Sigma_w) dt unless a
    vehicle in the target's cell took a measurement at the first tick; then it falls."""
    ts, n = run["ts"], len(scenario.team.starts)
    dt = scenario.mission.dt_s
    every = round(1 / (scenario.belief.measurement_rate_hz * dt))
    cs, b = scenario.world.cell_size_m, scenario.world.bounds
    pos = positions(ts, n)
    cells = np.floor((pos - [b.y_min, b.z_min]) / cs).astype(int)
    growth = 2 * scenario.belief.process_noise_N2_per_s * dt
    k = np.arange(len(ts["t"]) - 1)
    observed_any = False
    for j, cell in enumerate(target_cells(scenario)):
        u = ts[f"uncertainty_target_{j}"]
        seen = (k % every == 0) & np.any(np.all(cells[:-1] == cell, axis=-1), axis=1)
        np.testing.assert_allclose(np.diff(u)[~seen], growth, rtol=1e-6)
        assert np.all(np.diff(u)[seen] < 0)
        observed_any |= seen.any()
    assert observed_any


def test_min_separation_is_the_per_tick_minimum_of_the_positions(run, scenario):
    ts, n = run["ts"], len(scenario.team.starts)
    pos = positions(ts, n)
    best = np.inf
    for a in range(n):
        for c in range(a + 1, n):
            d = np.hypot(*(pos[:, a] - pos[:, c]).T)
            np.testing.assert_allclose(ts[f"distance_{a}_{c}"], d, rtol=1e-12)
            best = min(best, d[1:].min())  # the summary's minimum starts after the first tick
    assert run["summary"]["min_vehicle_separation"] == pytest.approx(best, rel=1e-12)


def oracle_targets(scenario) -> np.ndarray:
    """The targets as flown: their cell centres."""
    centres, _, _ = cell_centres(scenario)
    return np.array([centres[c] for c in target_cells(scenario)])


def test_routing_events_replayed_from_positions(run, scenario):
    """Replay the route rule on the recorded positions: a vehicle within the visit radius of
    the next target of its route moves on (several in one tick if they are near); a vehicle
    whose route empties has arrived, and that tick must hold a routing event for exactly the
    arrived vehicles, whose routes (events.json) then replace every vehicle's route."""
    ts, events, s = run["ts"], run["events"], run["summary"]
    n = len(scenario.team.starts)
    targets = oracle_targets(scenario)
    radius = scenario.routing.visit_radius_m
    pos = positions(ts, n)
    dt = scenario.mission.dt_s
    assert events[0]["t"] == 0.0 and events[0]["arrived"] == list(range(n))
    routes = [list(r) for r in events[0]["routes"]]
    goal_rows = [list(events[0]["goals"])]
    e = 1
    for k in range(1, len(ts["t"])):
        arrived = []
        for i in range(n):
            while routes[i] and math.dist(pos[k, i], targets[routes[i][0]]) <= radius:
                routes[i].pop(0)
            if not routes[i]:
                arrived.append(i)
        if arrived:
            assert e < len(events), f"arrival at t = {ts['t'][k]} without a routing event"
            assert round(events[e]["t"] / dt) == k
            assert events[e]["arrived"] == arrived
            routes = [list(r) for r in events[e]["routes"]]
            e += 1
        goal_rows.append([r[-1] for r in routes])
    assert e == len(events), "routing events without an arrival"
    assert s["routing_iterations"] == len(events)
    for ev in events:
        assert ev["goals"] == [r[-1] for r in ev["routes"]]
    np.testing.assert_array_equal(
        np.stack([ts[f"goal_{i}"] for i in range(n)], axis=1), np.array(goal_rows)
    )


def test_visits_are_route_targets_reached_from_outside_replayed(run, scenario):
    """A visit: a vehicle passes the next target of its route (the route rule replayed as in
    the test above) and was outside that target's visit radius at the previous tick, so a
    vehicle re-routed to the target it sits on does not visit it again. Per target: the
    count and the longest time without a visit from t = 0 to the end."""
    ts, events, s = run["ts"], run["events"], run["summary"]
    n, m = len(scenario.team.starts), len(scenario.targets)
    targets = oracle_targets(scenario)
    radius = scenario.routing.visit_radius_m
    pos = positions(ts, n)
    dt = scenario.mission.dt_s
    routes = [list(r) for r in events[0]["routes"]]
    times = [[] for _ in range(m)]
    passed = 0
    e = 1
    for k in range(1, len(ts["t"])):
        arrived = []
        for i in range(n):
            while routes[i] and math.dist(pos[k, i], targets[routes[i][0]]) <= radius:
                j = routes[i].pop(0)
                passed += 1
                if math.dist(pos[k - 1, i], targets[j]) > radius:
                    times[j].append(ts["t"][k])
            if not routes[i]:
                arrived.append(i)
        if arrived:
            assert round(events[e]["t"] / dt) == k
            routes = [list(r) for r in events[e]["routes"]]
            e += 1
    assert s["per_target_visits"] == [len(v) for v in times]
    assert s["visits"] == sum(len(v) for v in times) == sum(s["per_target_visits"])
    assert s["visits"] <= passed
    end = ts["t"][-1]
    gaps = []
    for v in times:
        marks = [0.0, *sorted(v), end]
        gaps.append(max(b - a for a, b in zip(marks, marks[1:], strict=False)))
    np.testing.assert_allclose(s["per_target_longest_gap_s"], gaps, rtol=0, atol=1e-9)


def test_worst_and_steady_uncertainty(run, scenario):
    """worst = max over targets of the trapezoid time mean; steady = the trapezoid time mean
    of the target mean over [warmup, end], its value at the warm-up interpolated on the line
    between the two samples around it (the module's missions set a 10.005 s warm-up, between
    two ticks, as the 30 s missions are shorter than the default 60 s)."""
    s, ts = run["summary"], run["ts"]
    m = len(scenario.targets)
    per_target = [trapezoid_mean(ts["t"], ts[f"uncertainty_target_{j}"]) for j in range(m)]
    assert s["worst_target_mean_uncertainty"] == pytest.approx(max(per_target), rel=1e-12)
    w = scenario.metrics.warmup_s
    assert s["warmup_s"] == w == WARMUP_S
    t, u = list(ts["t"]), list(ts["uncertainty_mean"])
    k = next(i for i, x in enumerate(t) if x > w)  # t[k - 1] <= w < t[k]
    at_w = u[k - 1] + (u[k] - u[k - 1]) * (w - t[k - 1]) / (t[k] - t[k - 1])
    steady = trapezoid_mean(np.array([w, *t[k:]]), np.array([at_w, *u[k:]]))
    assert s["steady_mean_target_uncertainty"] == pytest.approx(steady, rel=1e-10)


def test_edge_cost_errors_from_an_independent_graph(run, scenario, truth_costs):
    """Fig. 8's error recomputed for every event from the belief cost map the routing saw;
    the first event sees the prior (no observation at t = 0), known from the scenario."""
    events, s, maps = run["events"], run["summary"], run["maps"]
    assert len(maps) == len(events)
    prior = magnitude_on_cells(scenario.belief.prior.components, scenario)
    np.testing.assert_allclose(maps[0], prior, rtol=1e-12)
    first = fig8_error(edge_costs(scenario, prior), truth_costs)
    assert events[0]["edge_cost_error"] == pytest.approx(first, rel=1e-9)
    # every later event (a few, to keep the test fast: the last one and two between)
    picks = sorted({len(events) - 1, len(events) // 3, 2 * len(events) // 3} - {0})
    for e in picks:
        expected = fig8_error(edge_costs(scenario, maps[e]), truth_costs)
        assert events[e]["edge_cost_error"] == pytest.approx(expected, rel=1e-9), e
    assert s["edge_cost_error_first"] == events[0]["edge_cost_error"]
    assert s["edge_cost_error_last"] == events[-1]["edge_cost_error"]


def test_tracking_error_and_collisions_from_the_time_series(run, scenario):
    """Every vehicle flies from the first tick, so the summary's mean tracking error is the
    mean of the per-tick errors; a collision is an entry into the bounds' outside or into
    an obstacle inflated by the vehicle radius, counted from the recorded positions."""
    ts, s = run["ts"], run["summary"]
    n = len(scenario.team.starts)
    err = np.stack([ts[f"tracking_error_{i}"][1:] for i in range(n)])
    assert s["mean_tracking_error"] == pytest.approx(err.mean(), rel=1e-9)
    pos = positions(ts, n)
    b, r = scenario.world.bounds, scenario.vehicle.radius_m
    hit = (pos[..., 0] < b.y_min) | (pos[..., 0] > b.y_max)
    hit |= (pos[..., 1] < b.z_min) | (pos[..., 1] > b.z_max)
    for ob in scenario.world.obstacles:
        dy = np.maximum(0, np.maximum(ob.y_min - pos[..., 0], pos[..., 0] - ob.y_max))
        dz = np.maximum(0, np.maximum(ob.z_min - pos[..., 1], pos[..., 1] - ob.z_max))
        hit |= dy**2 + dz**2 <= r**2
    entries = int(np.sum(hit[1:] & ~hit[:-1]) + np.sum(hit[0]))
    assert s["collisions"] == entries
    assert isinstance(s["fallbacks"], int) and s["fallbacks"] >= 0


def test_default_record_period_summary_against_the_samples(tmp_path):
    """At the scenario's record period (0.5 s) the time series is a subsample: the summary's
    per-tick minimum separation can only be <= the minimum over the recorded rows, and the
    time means are the trapezoid rule over the recorded (here unequal: a 20.25 s mission
    ends with a 0.25 s interval) sampling times."""
    scenario = load_scenario("paper")
    out = Mission(scenario, "tour", seed=2).run(20.25).save(
        tmp_path / "run", figures=False, replay=False
    )
    s = json.loads((out / "summary.json").read_text())
    table = pq.read_table(out / "timeseries.parquet")
    ts = {name: table.column(name).to_numpy() for name in table.column_names}
    np.testing.assert_allclose(ts["t"], [*np.arange(41) * 0.5, 20.25], rtol=0, atol=1e-9)
    n = len(scenario.team.starts)
    sampled = min(ts[f"distance_{a}_{c}"][1:].min() for a in range(n) for c in range(a + 1, n))
    assert s["min_vehicle_separation"] <= sampled
    m = len(scenario.targets)
    per_target = [trapezoid_mean(ts["t"], ts[f"uncertainty_target_{j}"]) for j in range(m)]
    np.testing.assert_allclose(s["per_target_mean_uncertainty"], per_target, rtol=1e-10)
