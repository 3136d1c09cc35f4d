"""Sweep throughput and the overhead Dask adds per task.

    /work/venv/bin/python benchmarks/sweep.py                 # everything
    /work/venv/bin/python benchmarks/sweep.py --no-missions   # overhead part only

Part 1 (overhead): an empty task called directly vs. submitted to a 2-process
LocalCluster one at a time (round trip latency) and all at once (amortised),
and run_sweep's whole bookkeeping (records, table, summary, figure) with a
no-op runner, per task.

Part 2 (missions): real missions of the ``paper`` scenario, run in-process one
after another (the baseline), and through run_sweep with 1 and 2 workers;
runs per minute, speed-up and scaling efficiency = speed-up / workers.
Cluster start-up is included in the run_sweep timings (it is what a user waits
for) and reported separately.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path


def empty(x):
    return x


def noop_runner(scenario, strategy, seed, duration, run_dir):
    return {"value": float(seed)}


def overhead(n_tasks: int) -> None:
    from distributed import Client, LocalCluster

    from windward.experiments import SweepSpec, run_sweep

    t = time.perf_counter()
    for i in range(n_tasks):
        empty(i)
    direct_us = (time.perf_counter() - t) / n_tasks * 1e6

    t = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        startup_s = time.perf_counter() - t
        client.submit(empty, -1, pure=False).result()  # warm up
        lat = []
        for i in range(min(n_tasks, 200)):
            t = time.perf_counter()
            client.submit(empty, i, pure=False).result()
            lat.append(time.perf_counter() - t)
        t = time.perf_counter()
        futures = [client.submit(empty, i, pure=False) for i in range(n_tasks)]
        client.gather(futures)
        amortised_ms = (time.perf_counter() - t) / n_tasks * 1e3

    spec = SweepSpec.model_validate({"name": "bench", "base": "paper",
                                     "strategies": ["adaptive"], "seeds": f"0-{n_tasks - 1}"})
    stamps: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        run_sweep(spec, Path(tmp) / "o", workers=2, runner=noop_runner,
                  progress=lambda p: stamps.append(time.perf_counter() - t))
        sweep_total_s = time.perf_counter() - t
    steady_ms = (stamps[-1] - stamps[n_tasks // 4]) / (len(stamps) - 1 - n_tasks // 4) * 1e3
    print("## Dask overhead per task (2-process LocalCluster)")
    print(f"cluster start-up:                      {startup_s:8.2f} s")
    print(f"direct call of an empty function:      {direct_us:8.3f} us")
    print(f"submit+result, one at a time (median): {statistics.median(lat) * 1e3:8.2f} ms"
          f"  ({statistics.median(lat) * 1e6 / direct_us:,.0f}x the direct call)")
    print(f"submit all {n_tasks}, gather (amortised):  {amortised_ms:8.2f} ms per task")
    print(f"run_sweep, no-op runner, {n_tasks} tasks:     {sweep_total_s:8.2f} s total")
    print(f"  expand + validate tasks, before Dask:  {stamps[0]:8.2f} s")
    print(f"  to the first finished task:            {stamps[1]:8.2f} s (cluster start, imports)")
    print(f"  steady state per task:                 {steady_ms:8.2f} ms (Dask + record + fsync)")
    print(f"  after the last task:                   {sweep_total_s - stamps[-1]:8.2f} s "
          "(cluster close, parquet, summary.md, figure)")


def missions(duration: float, n_runs: int) -> None:
    from windward.experiments import SweepSpec, expand_tasks, run_sweep
    from windward.sim.mission import run_mission

    spec = SweepSpec.model_validate({"name": "bench", "base": "paper",
                                     "strategies": ["adaptive"], "seeds": f"0-{n_runs - 1}",
                                     "duration": duration})
    tasks = expand_tasks(spec)
    t = time.perf_counter()
    for task in tasks:
        run_mission(task.scenario, task.strategy, task.seed, task.duration)
    serial_s = time.perf_counter() - t
    times = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            t = time.perf_counter()
            res = run_sweep(spec, Path(tmp) / f"w{workers}", workers=workers)
            times[workers] = time.perf_counter() - t
            assert res.n_failed == 0, res.table.column("error")
    print(f"\n## Missions: paper, {duration:g} s simulated, {n_runs} runs")
    print(f"in-process loop (baseline):  {serial_s:7.1f} s  {n_runs / serial_s * 60:6.1f} runs/min")
    for w, s in times.items():
        print(f"run_sweep, {w} worker(s):      {s:7.1f} s  {n_runs / s * 60:6.1f} runs/min"
              f"  ({serial_s / s:.2f}x the baseline)")
    speedup = times[1] / times[2]
    print(f"speed-up 2 vs 1 workers: {speedup:.2f}x, scaling efficiency {speedup / 2:.0%}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", type=int, default=400, help="empty tasks for the overhead part")
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds per mission")
    p.add_argument("--runs", type=int, default=6, help="missions per configuration")
    p.add_argument("--no-missions", action="store_true", help="overhead part only")
    args = p.parse_args(argv)
    overhead(args.tasks)
    if not args.no_missions:
        try:
            from windward.sim.mission import run_mission  # noqa: F401
        except ImportError as exc:
            print(f"\nmissions: skipped, windward.sim.mission does not import ({exc})")
            return 0
        missions(args.duration, args.runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
