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


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--strategies", default="adaptive,tour,random")
    ap.add_argument("--seeds", default="0-3")
    ap.add_argument("--duration", type=float, default=None)
    args = ap.parse_args()
    logging.getLogger("windward").setLevel(logging.ERROR)

    import windward
    from windward import load_scenario
    from windward.mission import run_mission

    scenario = load_scenario(args.scenario)
    radius = scenario.vehicle.radius_m
    print(f"windward from {windward.__file__}")
    print("| strategy | seed | collisions | fallbacks | min separation (m) | mean target "
          "uncertainty | real-time factor | tracking error p50 / p99 / max (m) |")
    print("|---|---|---|---|---|---|---|---|")
    for strategy in args.strategies.split(","):
        rows = []
        for seed in _seeds(args.seeds):
            r = run_mission(scenario, strategy, seed, duration=args.duration)
            s = r.summary
            te = np.asarray(r.timeseries["tracking_error"])
            p50, p99 = np.percentile(te, [50, 99])
            rows.append((s["collisions"], s["fallbacks"], s["min_vehicle_separation"],
                         s["mean_target_uncertainty"], s["real_time_factor"], p50, p99,
                         te.max()))
            print(f"| {strategy} | {seed} | {rows[-1][0]} | {rows[-1][1]} | {rows[-1][2]:.3f} | "
                  f"{rows[-1][3]:.3f} | {rows[-1][4]:.1f} | {p50:.3f} / {p99:.3f} / "
                  f"{te.max():.3f} |", flush=True)
        a = np.array(rows, dtype=float)
        print(f"| **{strategy}** | mean | {a[:, 0].mean():.2f} | {a[:, 1].mean():.1f} | "
              f"min {a[:, 2].min():.3f} | {a[:, 3].mean():.3f} | {a[:, 4].mean():.1f} | "
              f"{a[:, 5].mean():.3f} / {a[:, 6].mean():.3f} / {a[:, 7].max():.3f} |")
    print(f"(2 vehicle radii = {2 * radius:.2f} m)")


if __name__ == "__main__":
    main()
