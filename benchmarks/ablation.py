"""Does a setting change the mission? One override against the default, paired over seeds.

Usage::

    python benchmarks/ablation.py --set planning.clrrt.rollout_dt_s=0.1 \
        [--scenario paper] [--strategy adaptive] [--seeds 0-9] [--duration 600] [--workers 2]
    python benchmarks/ablation.py --commits BEFORE AFTER [same options]

With ``--commits`` the two arms are two commits instead (a change of code that changes
results, e.g. another draw order): each is exported with ``git archive``
(``compare_commits.export``) and its missions run in fresh interpreters on its ``src``;
"default" is BEFORE, "variant" AFTER.

Flies the scenario for every seed twice, with the scenario as it is and with the
``--set`` overrides (an ablation changes one thing; several ``--set`` are one change
only when they belong together), and prints, for every summary metric the report uses,
the mean of each arm, the paired difference (override - default) with its Student-t 95 %
interval over seeds (same seeds, same gusts: :func:`windward.experiments.stats.paired_diff_ci`),
and the CPU time of each arm. A lever that speeds a mission up by changing what it
computes (a coarser step, fewer expansions) is kept only when these intervals show the
mission does not get worse.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

from compare_commits import export, run

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

#: The summary metrics compared (the report's, issue 13); lower is better for all but
#: visits and the minimum separation.
METRICS = ("mean_target_uncertainty", "worst_target_mean_uncertainty",
           "steady_mean_target_uncertainty", "final_mean_target_uncertainty", "visits",
           "min_vehicle_separation", "mean_tracking_error", "fallbacks", "collisions",
           "edge_cost_error_last")


def fly(job):
    """One mission: (arm, seed, summary, CPU seconds)."""
    scenario_name, strategy, overrides, seed, duration, arm = job
    from windward import load_scenario, run_mission

    sc = load_scenario(scenario_name, list(overrides))
    c0 = time.process_time()
    r = run_mission(sc, strategy, seed, duration=duration)
    return arm, seed, r.summary, time.process_time() - c0


#: One mission of an exported commit, in a fresh interpreter (``--commits``).
FLY_COMMIT = r"""
import json, sys, time, warnings
warnings.simplefilter("ignore")
from windward import load_scenario, run_mission
name, strategy, seed, duration = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
sc = load_scenario(name)
c0 = time.process_time()
r = run_mission(sc, strategy, seed, duration=duration)
print(json.dumps({"summary": r.summary, "cpu": time.process_time() - c0}))
"""


def fly_commit(job):
    """One mission of an exported commit: (arm, seed, summary, CPU seconds)."""
    src, scenario_name, strategy, seed, duration, arm = job
    out = run(src, FLY_COMMIT, scenario_name, strategy, str(seed), str(duration), pin=False)
    return arm, seed, out["summary"], out["cpu"]


def run_jobs(args, seeds, tmp):
    """The missions of both arms: the ``--set`` overrides or the two ``--commits``."""
    if args.commits:
        srcs = {arm: export(commit, Path(tmp) / arm)
                for arm, commit in zip(("default", "variant"), args.commits, strict=True)}
        jobs = [(srcs[arm], args.scenario, args.strategy, s, args.duration, arm)
                for s in seeds for arm in ("default", "variant")]
        return ThreadPoolExecutor(max_workers=max(1, args.workers)), fly_commit, jobs
    jobs = [(args.scenario, args.strategy, ov, s, args.duration, arm)
            for s in seeds for arm, ov in (("default", ()), ("variant", tuple(args.overrides)))]
    return ProcessPoolExecutor(max_workers=max(1, args.workers)), fly, jobs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    arms = ap.add_mutually_exclusive_group(required=True)
    arms.add_argument("--set", dest="overrides", action="append", metavar="KEY=VALUE",
                      help="scenario override of the variant arm")
    arms.add_argument("--commits", nargs=2, metavar=("BEFORE", "AFTER"),
                      help="two commits as the arms (default BEFORE, variant AFTER)")
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--strategy", default="adaptive")
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()

    from windward import load_scenario
    from windward.experiments.spec import parse_seeds
    from windward.experiments.stats import format_ci, mean_ci, paired_diff_ci

    load_scenario(args.scenario, args.overrides or [])  # a bad override fails here
    seeds = parse_seeds(args.seeds)
    out = {"default": {}, "variant": {}}
    cpu = {"default": 0.0, "variant": 0.0}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        pool, fn, jobs = run_jobs(args, seeds, tmp)
        with pool:
            for done, (arm, seed, summary, c) in enumerate(pool.map(fn, jobs), 1):
                out[arm][seed] = summary
                cpu[arm] += c
                print(f"\r{done}/{len(jobs)} missions, {time.perf_counter() - t0:.0f} s",
                      end="", flush=True)
    print()
    print(f"{args.scenario}/{args.strategy}, seeds {args.seeds}, {args.duration:g} s: "
          + (f"{args.commits[0]} (default) vs {args.commits[1]}" if args.commits else
             f"default vs {' '.join(args.overrides)}"))
    print(f"{'metric':<32} {'default':>10} {'variant':>10}   variant - default [95 % CI]")
    for m in METRICS:
        a = [out["variant"][s].get(m) for s in seeds]
        b = [out["default"][s].get(m) for s in seeds]
        if any(v is None for v in a + b):
            continue
        d = paired_diff_ci([float(v) for v in a], [float(v) for v in b])
        print(f"{m:<32} {mean_ci(b)[0]:10.4g} {mean_ci(a)[0]:10.4g}   {format_ci(*d)}")
    print(f"CPU: default {cpu['default']:.1f} s, variant {cpu['variant']:.1f} s "
          f"-> variant {cpu['default'] / cpu['variant']:.2f}x as fast")


if __name__ == "__main__":
    main()
