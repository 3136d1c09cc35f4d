"""The experiment engine: its overhead per task, and ``paper`` from 1 to 2 workers.

    /work/venv/bin/python benchmarks/engine.py                    # everything
    /work/venv/bin/python benchmarks/engine.py --no-paper         # overhead part only
    /work/venv/bin/python benchmarks/engine.py --duration 20 --seeds 0-3

Part 1 (overhead): a no-op runner (returns a summary, no mission) called
directly in a loop (the baseline), then the same tasks through ``compare`` on
the engine: in this process (``workers=1``: record + series-less JSON + fsync per
task, the table at the end) and on a 2-process local Dask cluster (steady state
between the first quarter and the last task, plus the cluster start-up). The
figure is milliseconds per task above the baseline.

Part 2 (scaling): ``run_paper`` (5 tasks per seed: paper x 3 strategies,
paper-center3x x 2) with short missions, 1 worker (in-process) and 2 workers
(local cluster, start-up included), each into a fresh directory; speed-up and
efficiency = speed-up / 2.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path


def noop_runner(scenario, strategy, seed, duration, run_dir):
    return {"value": float(seed)}


def overhead(n_tasks: int) -> None:
    from windward.experiments import compare, comparison_tasks
    from windward.scenario import load_scenario

    scenario = load_scenario("crossing")
    seeds = f"0-{n_tasks - 1}"
    tasks = comparison_tasks(scenario, ["adaptive"], seeds)
    t = time.perf_counter()
    for task in tasks:
        noop_runner(task.scenario, task.strategy, task.seed, task.duration, None)
    direct_ms = (time.perf_counter() - t) / n_tasks * 1e3
    print(f"## Engine overhead per task ({n_tasks} no-op tasks)")
    print(f"direct call of the no-op runner:      {direct_ms * 1e3:9.3f} us per task")
    for workers in (1, 2):
        stamps: list[float] = []
        t = time.perf_counter()  # out_dir=None: a temporary directory, no reports
        compare(scenario, ["adaptive"], seeds, workers=workers, out_dir=None,
                runner=noop_runner,
                progress=lambda p, t=t, s=stamps: s.append(time.perf_counter() - t))
        total = time.perf_counter() - t
        q = n_tasks // 4
        steady_ms = (stamps[-1] - stamps[1 + q]) / (n_tasks - 1 - q) * 1e3
        where = "in-process (workers=1)" if workers == 1 else "2-process local cluster"
        print(f"engine, {where}:")
        print(f"  to the first finished task:         {stamps[1]:9.2f} s "
              "(expand, lock, cluster start)")
        print(f"  steady state:                       {steady_ms:9.2f} ms per task "
              f"({steady_ms - direct_ms:.2f} ms above the direct call)")
        print(f"  whole command:                      {total:9.2f} s "
              f"({total / n_tasks * 1e3:.2f} ms per task, everything included)")


def paper_scaling(duration: float, seeds: str) -> None:
    from windward.experiments import paper_experiment, run_paper

    n = len(paper_experiment(seeds, duration)[0].tasks)
    times = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            t = time.perf_counter()
            comps, res = run_paper(seeds, Path(tmp) / f"w{workers}", duration, workers=workers)
            times[workers] = time.perf_counter() - t
            assert res is not None, [c.failed for c in comps.values()]
    print(f"\n## paper, {duration:g} s missions, seeds {seeds} ({n} tasks), "
          f"{len(os.sched_getaffinity(0))} cores")
    for w, s in times.items():
        print(f"{w} worker(s): {s:7.1f} s  {n / s * 60:6.1f} runs/min")
    speedup = times[1] / times[2]
    print(f"speed-up 2 vs 1 workers: {speedup:.2f}x, scaling efficiency {speedup / 2:.0%}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", type=int, default=400, help="no-op tasks for the overhead part")
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds per mission")
    p.add_argument("--seeds", default="0-3", help="seeds of the paper part (e.g. 0-3)")
    p.add_argument("--no-paper", action="store_true", help="overhead part only")
    args = p.parse_args(argv)
    overhead(args.tasks)
    if not args.no_paper:
        paper_scaling(args.duration, args.seeds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
