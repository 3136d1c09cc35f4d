"""The soak of issue 12: many short missions of randomly generated valid scenarios.

Each mission draws n vehicles (1-4), m targets (n+1 to 12), a strategy and a seed from
one numpy Generator, builds the scenario with :func:`windward.generate.generate_scenario`
(racks, HVAC jets, a vortex, a biased prior; it validates), re-validates its YAML
through :func:`windward.load_scenario` (the user's path) and runs it for ``--duration``
simulated seconds. A failure is a traceback (any exception), a non-finite summary value
or a collision with an obstacle or wall (obstacles the planner was told about; the
``collisions`` metric). Prints the count and every failure; record them in
RELIABILITY.md.

    PYTHONPATH=src python benchmarks/soak.py --missions 200 --duration 5 --seed 0
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np


def one_mission(rng: np.random.Generator, duration: float, tmp: Path) -> tuple[str, str]:
    from windward import load_scenario
    from windward.generate import generate_scenario
    from windward.sim.mission import Mission

    n = int(rng.integers(1, 5))
    m = int(rng.integers(n + 1, 13))
    seed = int(rng.integers(0, 2**31))
    label = f"n={n} m={m} seed={seed}"
    s = generate_scenario(n, m, seed=seed)
    path = tmp / "soak.yaml"
    path.write_text(s.to_yaml())
    s = load_scenario(path, [f"mission.duration_s={duration}"])
    strategies = ["adaptive", "random"] + (["tour"] if s.tour is not None else [])
    strategy = strategies[int(rng.integers(len(strategies)))]
    label += f" {strategy}"
    summary = Mission(s, strategy, seed).run().summary
    bad = [k for k, v in summary.items()
           if isinstance(v, float) and not math.isfinite(v)]
    if bad:
        return "failed", f"{label}: non-finite {bad}"
    if summary["collisions"]:
        return "failed", f"{label}: {summary['collisions']} collision(s) with obstacles"
    return "ok", label


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--missions", type=int, default=200)
    ap.add_argument("--duration", type=float, default=5.0, help="simulated s per mission")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    tmp = Path(tempfile.mkdtemp(prefix="windward-soak-"))
    failures, t0 = [], time.perf_counter()
    for k in range(args.missions):
        try:
            outcome, text = one_mission(rng, args.duration, tmp)
        except Exception as exc:
            where = traceback.extract_tb(exc.__traceback__)[-1]
            outcome, text = "failed", (f"mission {k}: {type(exc).__name__}: {exc} "
                                       f"({Path(where.filename).name}:{where.lineno})")
        if outcome != "ok":
            failures.append(text)
            print("FAIL", text, flush=True)
    print(f"missions {args.missions}, failed {len(failures)}, {args.duration:g} s each, "
          f"seed {args.seed}, {time.perf_counter() - t0:.0f} s wall")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
