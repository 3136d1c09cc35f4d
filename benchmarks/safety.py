"""Safety of the planners on whole missions: collisions, fallbacks, vehicle separation.

Usage::

    python benchmarks/safety.py [--scenario paper] [--strategies adaptive,tour,random]
                                [--seeds 0-3] [--duration 600]

Runs one mission per strategy and seed (one process, one after the other) and prints,
per run and per strategy (mean over seeds), the issue-5 safety figures next to the
mission's uncertainty and speed: obstacle collisions, CL-RRT fallbacks, minimum vehicle
separation (target >= 2 vehicle radii), mean target uncertainty, real-time factor and the
tracking error |actual - predicted| sampled every record period (its median, 99th
percentile and maximum: the numbers behind ``planning.clrrt.clearance_m`` and
``separation_m``). To compare with an older version of the code, run this script with
``PYTHONPATH`` pointing at that version's ``src`` (e.g. from ``git archive``).
"""

from __future__ import annotations

import argparse
import logging

import numpy as np

from windward.experiments import parse_seeds
from windward.routing import STRATEGIES


def _longest_stall(ts, targets, near_m: float, visit_m: float, period_s: float):
    """Longest time (s) a vehicle stays near a target, farther than ``visit_m`` (not visiting
    it) but within ``near_m`` of it, over consecutive record samples; and that target."""
    pos = np.asarray(ts["positions"])  # (T, n, 2)
    d = np.linalg.norm(pos[:, :, None, :] - targets[None, None], axis=-1)  # (T, n, M)
    near = (d > visit_m) & (d <= near_m)
    best, where = 0.0, "-"
    for i in range(pos.shape[1]):
        for g in range(len(targets)):
            run = 0
            for k in range(len(pos)):
                run = run + 1 if near[k, i, g] else 0
                if run * period_s > best:
                    best, where = run * period_s, str(g)
    return best, where


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--strategies", default=",".join(STRATEGIES))
    ap.add_argument("--seeds", default="0-3")
    ap.add_argument("--duration", type=float, default=None)
    args = ap.parse_args()
    logging.getLogger("windward").setLevel(logging.ERROR)

    import windward
    from windward import load_scenario
    from windward.geometry import world_grid
    from windward.sim.mission import run_mission

    scenario = load_scenario(args.scenario)
    radius = scenario.vehicle.radius_m
    grid = world_grid(scenario.world)
    targets = grid.center_of(grid.cell_of(np.array([t.position for t in scenario.targets])))
    period = scenario.mission.record_period_s
    print(f"windward from {windward.__file__}")
    print("| strategy | seed | collisions | fallbacks | min separation (m) | mean target "
          "uncertainty | real-time factor | tracking error p50 / p99 / max (m) | visits | "
          "longest stall 0.25-1 m from a target (s, target) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for strategy in args.strategies.split(","):
        rows = []
        for seed in parse_seeds(args.seeds):
            r = run_mission(scenario, strategy, seed, duration=args.duration)
            s = r.summary
            te = np.asarray(r.timeseries["tracking_error"])
            p50, p99 = np.percentile(te, [50, 99])
            stall, where = _longest_stall(r.timeseries, targets, 1.0,
                                         scenario.routing.visit_radius_m, period)
            rows.append((s["collisions"], s["fallbacks"], s["min_vehicle_separation"],
                         s["mean_target_uncertainty"], s["real_time_factor"], p50, p99,
                         te.max(), s["visits"], stall))
            print(f"| {strategy} | {seed} | {rows[-1][0]} | {rows[-1][1]} | {rows[-1][2]:.3f} | "
                  f"{rows[-1][3]:.3f} | {rows[-1][4]:.1f} | {p50:.3f} / {p99:.3f} / "
                  f"{te.max():.3f} | {s['visits']} | {stall:.1f} ({where}) |", flush=True)
        a = np.array(rows, dtype=float)
        print(f"| **{strategy}** | mean | {a[:, 0].mean():.2f} | {a[:, 1].mean():.1f} | "
              f"min {a[:, 2].min():.3f} | {a[:, 3].mean():.3f} | {a[:, 4].mean():.1f} | "
              f"{a[:, 5].mean():.3f} / {a[:, 6].mean():.3f} / {a[:, 7].max():.3f} | "
              f"{a[:, 8].mean():.1f} | max {a[:, 9].max():.1f} |")
    print(f"(2 vehicle radii = {2 * radius:.2f} m)")


if __name__ == "__main__":
    main()
