"""How accurate is CL-RRT's rollout step? The closed loop at ``rollout_dt_s`` against the
true dynamics' step, and what a coarser step would save.

Usage::

    python benchmarks/rollout_accuracy.py [--scenario paper] [--branches 400] [--seed 0]

CL-RRT predicts every branch by integrating eq. (1) with RK4 at ``planning.clrrt.rollout_dt_s``
(default 0.05 s), while the simulator flies the vehicles at ``mission.dt_s`` (0.01 s). This
script rolls the same branches out at several steps, with the disturbance fixed to the
belief's prior mean (so only the step differs, not the draws), and reports the largest
position difference from the 0.01 s rollout along each branch (a straight reference segment
of ``segment_s`` at the nominal speed from a perturbed state, then braking to hover for
``fallback_horizon_s``), next to the margins the plans keep (``clearance_m``,
``separation_m``) and the CPU time of the compiled rollout per step choice. The
disturbance is held over each step, so the step also delays the moment a branch feels a
new cell's force: an O(dt) effect, not RK4's O(dt^4).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

STEPS = (0.01, 0.02, 0.025, 0.05, 0.1)


def branches(scenario, belief, n: int, rng: np.random.Generator):
    """Starting states (n, 6), reference starts (n, 2) and velocities (n, 2) of n branches:
    positions uniform over the free cells, velocity N(0, 0.4^2) m/s per axis, pitch
    N(0, 0.1^2) rad, the committed reference 5 cm off, heading uniform at nominal speed."""
    from windward.geometry import occupancy_grid

    grid = belief.grid
    free = ~occupancy_grid(grid, scenario.world.obstacles, scenario.vehicle.radius_m)
    cells = np.argwhere(free)
    pick = cells[rng.integers(0, len(cells), n)]
    pos = grid.centers()[pick[:, 0], pick[:, 1]] + rng.uniform(
        -0.5, 0.5, (n, 2)) * grid.cell_size
    x0 = np.zeros((n, 6))
    x0[:, :2] = pos
    x0[:, 2] = 0.1 * rng.standard_normal(n)
    x0[:, 3:5] = 0.4 * rng.standard_normal((n, 2))
    start = pos + 0.05 * rng.standard_normal((n, 2))
    angle = rng.uniform(0, 2 * np.pi, n)
    vel = scenario.planning.nominal_speed_mps * np.column_stack([np.cos(angle), np.sin(angle)])
    return x0, start, vel


def predict(prop, x0, start, vel, segment_s: float, brake_s: float):
    """Positions (K, n, 2) at the 0.1 s marks along segment + braking, from ``prop``."""
    n = len(x0)
    k_seg = int(round(segment_s / prop.dt))
    k_brake = int(round(brake_s / prop.dt))
    rng = np.random.default_rng(0)  # the mean sampler draws nothing
    xs, _ = prop.rollout(x0, start, vel, np.full(n, k_seg), rng)
    end = start + vel * segment_s
    xb, _ = prop.rollout(xs[-1], end, np.zeros_like(end), np.full(n, k_brake), rng)
    every = int(round(0.1 / prop.dt))
    path = np.concatenate([xs, xb[1:]])[:, :, :2]
    return path[::every]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--branches", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from dataclasses import replace

    from windward import load_scenario
    from windward.planning.propagator import ClosedLoopPropagator
    from windward.quadrotor import QuadrotorParams
    from windward.sim.build import build_belief

    sc = load_scenario(args.scenario)
    belief = build_belief(sc)
    c = sc.planning.clrrt
    params = QuadrotorParams.from_config(sc.vehicle)

    def mean_sampler(points, rng):
        return belief.mean_at(points)

    rng = np.random.default_rng(args.seed)
    x0, start, vel = branches(sc, belief, args.branches, rng)
    brake_s = max(sc.mission.replan_period_s, c.rollout_dt_s)
    base = ClosedLoopPropagator(params, mean_sampler, STEPS[0], belief.grid.extent, "numpy")
    ref = predict(base, x0, start, vel, c.segment_s, brake_s)
    print(f"{args.scenario}: {args.branches} branches of {c.segment_s:g} s + {brake_s:g} s "
          f"braking, disturbance = the prior mean; margins: clearance {c.clearance_m:g} m, "
          f"separation {c.separation_m:g} m; default rollout_dt_s {c.rollout_dt_s:g} s")
    print(f"{'dt (s)':>7} {'median':>9} {'p99':>9} {'max':>9}   max |error| from the 0.01 s "
          f"rollout (m); compiled CPU per replan-size batch")
    cost = {}
    for dt in STEPS:
        prop = replace(base, dt=dt)
        err = np.linalg.norm(predict(prop, x0, start, vel, c.segment_s, brake_s) - ref,
                             axis=-1).max(axis=0)
        # the compiled rollout's CPU time, zero disturbance (the step count is the cost)
        fast = ClosedLoopPropagator(params, belief.sample, dt, belief.grid.extent, "numba")
        n_seg = np.full(150, int(round(c.segment_s / dt)))
        fast.rollout(x0[:150], start[:150], vel[:150], n_seg, rng)  # compile / warm
        t0 = time.process_time()
        for _ in range(50):
            fast.rollout(x0[:150], start[:150], vel[:150], n_seg, rng)
        cost[dt] = (time.process_time() - t0) / 50
        print(f"{dt:7.3f} {np.median(err):9.2e} {np.quantile(err, 0.99):9.2e} "
              f"{err.max():9.2e}   {1e3 * cost[dt]:.3f} ms")
    d = c.rollout_dt_s
    for dt in STEPS:
        if dt > d:
            print(f"rollout_dt_s {dt:g} instead of {d:g}: the rollout costs "
                  f"{cost[dt] / cost[d]:.2f}x")


if __name__ == "__main__":
    main()
