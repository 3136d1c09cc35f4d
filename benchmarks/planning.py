"""Planning benchmarks (issues 4, 5): replan latency, batched rollouts, global planner, Fleet speed,
and the aware / unaware tracking ablation on ``crossing``.

Run: ``/work/venv/bin/python benchmarks/planning.py`` (``--seeds N`` for the ablation).
Every timing is printed with a baseline measured in the same run: the compiled kernels
(``backend="numba"``, the default) against the numpy reference (``backend="numpy"``).
The whole-mission real-time factor is ``benchmarks/mission.py``.
"""

from __future__ import annotations

import argparse
import time

import networkx as nx
import numpy as np

from windward import load_scenario
from windward.geometry import Grid, occupancy_grid, world_grid
from windward.planning.clrrt import CLRRT, ClosedLoopPropagator, PlanRequest, ValidityChecker
from windward.planning.global_planner import grid_path, plan_global
from windward.quadrotor import QuadrotorParams, hover_state
from windward.routing.costs import traversal_graph
from windward.sim.build import build_belief, build_fleet
from windward.sim.mission import fly_route
from windward.sim.seeds import mission_rngs
from windward.world import field_from_config


def _timeit(fn, repeat):
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return np.asarray(out)


def replan_latency(n_vehicles: int, backend: str = "numba", repeat: int = 40):
    s = load_scenario("paper")
    c = s.planning.clrrt
    grid = world_grid(s.world)
    belief = build_belief(s)
    v = s.vehicle
    params = QuadrotorParams.from_config(v)
    prop = ClosedLoopPropagator(params, belief.sample, c.rollout_dt_s, grid.extent, backend)
    checker = ValidityChecker(s.world.bounds, tuple(s.world.obstacles), v.radius_m,
                              v.max_pitch_rad)
    planner = CLRRT(prop, checker, s.planning.nominal_speed_mps, c.expansions, c.batch_size,
                    c.sample_std_m, c.segment_s, c.max_saturation_s)
    starts = np.asarray(s.team.starts[:n_vehicles])
    goals = np.asarray([s.targets[i + 3].position for i in range(n_vehicles)])
    reqs = []
    for a, g in zip(starts, goals, strict=True):
        d = g - a
        goal = a + d / np.linalg.norm(d) * 3.0
        reqs.append(PlanRequest(hover_state(a), a, goal, a + np.linspace(0, 1, 12)[:, None]
                                * (goal - a)))
    rng = np.random.default_rng(0)
    planner.plan(reqs, rng)
    times = _timeit(lambda: planner.plan(reqs, rng), repeat)
    return times, c.expansions


def rollout_rate(batch: int, steps: int = 20):
    """Vehicle-steps/s of the compiled rollout and of the numpy reference, same branches."""
    s = load_scenario("paper")
    grid = world_grid(s.world)
    belief = build_belief(s)
    params = QuadrotorParams.from_config(s.vehicle)
    rng = np.random.default_rng(0)
    x0 = hover_state(rng.uniform([1, 1], [19, 9], (batch, 2)))
    vel = rng.normal(0, 1, (batch, 2))
    n = np.full(batch, steps)
    rates = []
    for backend, repeat in (("numba", 7), ("numpy", 3)):
        prop = ClosedLoopPropagator(params, belief.sample, 0.05, grid.extent, backend)
        prop.rollout(x0, x0[:, :2], vel, n, rng)
        t = np.median(_timeit(lambda p=prop: p.rollout(x0, x0[:, :2], vel, n, rng), repeat))
        rates.append(batch * steps / t)
    return tuple(rates)


def global_planner_times():
    rows = []
    s = load_scenario("paper")
    grid = world_grid(s.world)
    free = ~occupancy_grid(grid, s.world.obstacles, s.vehicle.radius_m)
    cost = build_belief(s).cost_map()
    cases = [("paper 40x20", grid, free, cost, s.team.starts[0], s.targets[7].position)]
    rng = np.random.default_rng(1)
    g200 = Grid((0, 0), (200, 200), 0.5)
    free200 = rng.random((200, 200)) > 0.2
    free200[:3, :3] = free200[-3:, -3:] = True
    cost200 = rng.exponential(1.0, (200, 200))
    cases.append(("random 200x200", g200, free200, cost200, (0.25, 0.25), (99.75, 99.75)))
    for name, g, f, m, a, b in cases:
        full = np.median(_timeit(lambda g=g, f=f, m=m, a=a, b=b: plan_global(
            g, f, m, 1.0, a, b, 1.0, 1.0), 5))
        ca, cb = g.cell_of(a), g.cell_of(b)
        search = np.median(_timeit(lambda m=m, f=f, g=g, ca=ca, cb=cb: grid_path(
            m, f, g.cell_size, 1.0, ca, cb), 5))
        # peer: networkx A* (Euclidean heuristic, admissible since every step costs >= length)
        graph = traversal_graph(m, f, g.cell_size, 1.0)
        nxg = nx.from_scipy_sparse_array(graph)
        nz = g.shape[1]
        centers = g.centers().reshape(-1, 2)

        def heuristic(u, v, centers=centers):
            return float(np.hypot(*(centers[u] - centers[v])))

        src, dst = int(ca[0] * nz + ca[1]), int(cb[0] * nz + cb[1])
        peer = np.median(_timeit(lambda nxg=nxg, src=src, dst=dst, h=heuristic: nx.astar_path(
            nxg, src, dst, heuristic=h, weight="weight"), 3))
        rows.append((name, full, search, peer))
    return rows


def mission_speed(sim_s: float = 60.0, backend: str = "numba"):
    s = load_scenario("paper")
    grid = world_grid(s.world)
    free = ~occupancy_grid(grid, s.world.obstacles, s.vehicle.radius_m)
    fleet = build_fleet(s, field_from_config(s.field), grid, free, backend)
    belief = build_belief(s)
    rt, rp = (mission_rngs(0)[k] for k in ("truth", "plan"))
    fs = fleet.init_state(np.asarray(s.team.starts))
    targets = [s.targets[i].position for i in (3, 7, 0, 5, 9, 1)]
    for i in range(fs.n):
        fleet.set_goal(fs, i, targets[i], belief)
    t = time.perf_counter()
    steps = int(round(sim_s / s.mission.dt_s))
    done = 0
    while done < steps:
        fleet.advance(fs, belief, rt, rp, fleet.replan_steps)
        done += fleet.replan_steps
        for i in range(fs.n):  # new goal when reached, as a mission would
            if np.linalg.norm(fs.x[i, :2] - fs.goal[i]) < 0.5:
                fleet.set_goal(fs, i, targets[(i + 3 * (fs.replans % 2)) % 6], belief)
    wall = time.perf_counter() - t
    return sim_s, wall, fs.timing, fs.replans


def ablation(seeds: int):
    res = {}
    for flag in ("true", "false"):
        s = load_scenario("crossing", [f"planning.disturbance_aware={flag}"])
        res[flag] = [fly_route(s, seed=k) for k in range(seeds)]
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=10)
    args = ap.parse_args()

    print("## CL-RRT replan latency (paper scenario, default budget, belief sampler)")
    for n in (1, 3):
        (tk, exp), (tn, _) = (replan_latency(n, b) for b in ("numba", "numpy"))
        print(f"  {n} vehicle(s) x {exp} expansions in one batched call: "
              f"median {1e3 * np.median(tk):.2f} ms, p95 {1e3 * np.percentile(tk, 95):.2f} ms; "
              f"numpy reference median {1e3 * np.median(tn):.1f} ms; "
              f"ratio {np.median(tn) / np.median(tk):.1f}x")

    print("## closed-loop rollout rate (belief.sample at every step, 20 steps of 0.05 s)")
    for batch in (1_000, 10_000, 50_000):
        rate, base = rollout_rate(batch)
        print(f"  batch {batch:6d}: {rate / 1e6:.2f} M vehicle-steps/s; numpy reference "
              f"{base / 1e6:.2f} M/s; ratio {rate / base:.1f}x")

    print("## global planner (Dijkstra on routing's traversal graph + shortcut + spline)")
    for name, full, search, peer in global_planner_times():
        print(f"  {name}: plan_global {1e3 * full:.1f} ms (search {1e3 * search:.1f} ms); "
              f"networkx A* search {1e3 * peer:.1f} ms; search ratio {peer / search:.1f}x")

    print("## Fleet speed (paper, 3 vehicles, dt 0.01, replan 0.5 s, fixed goals)")
    walls = {}
    for backend in ("numba", "numpy"):
        sim_s, wall, timing, replans = mission_speed(backend=backend)
        walls[backend] = wall
        print(f"  {backend}: {sim_s:.0f} s simulated in {wall:.2f} s wall: "
              f"{sim_s / wall:.1f}x real time (replans {timing['replan_s']:.2f} s over {replans} "
              f"calls, dynamics {timing['dynamics_s']:.2f} s)")
    print(f"  ratio numpy / numba wall {walls['numpy'] / walls['numba']:.1f}x")

    print(f"## tracking ablation on crossing, {args.seeds} seeds")
    res = ablation(args.seeds)
    for flag, rows in res.items():
        e = np.array([r["mean_tracking_error"] for r in rows])
        print(f"  aware={flag}: mean tracking error {e.mean():.4f} m (per seed min {e.min():.4f},"
              f" max {e.max():.4f}); collisions {sum(r['collisions'] for r in rows)}; fallbacks "
              f"{sum(r['fallbacks'] for r in rows)}; reached {sum(r['reached'] for r in rows)}"
              f"/{len(rows)}")
    ratio = np.mean([r["mean_tracking_error"] for r in res["true"]]) / np.mean(
        [r["mean_tracking_error"] for r in res["false"]])
    print(f"  ratio aware / unaware = {ratio:.3f} (target <= 0.70)")


if __name__ == "__main__":
    main()
