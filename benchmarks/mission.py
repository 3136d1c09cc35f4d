"""Mission speed: simulated seconds per wall second on one core, and where the time goes.

Usage::

    python benchmarks/mission.py [--duration 600] [--scenario paper] [--strategy adaptive]
        [--outputs [--workers N]]

Runs one mission pinned to one core (``os.sched_setaffinity``; BLAS threads
limited to 1) and prints the real-time factor (simulated / wall seconds: the
baseline is real time itself), the wall time of each planning level from the
mission's own timers, and the top functions of a cProfile run of the same mission.
``--outputs`` also writes the run directory of that mission (the first-use imports of
matplotlib, pyarrow and foxglove included, as in ``windward run``) and prints its time
against the simulation and each file's; ``--workers N`` writes it with N worker
processes on every core, started with the mission (as ``windward run`` does on a
user's machine; the mission itself stays on one core).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import time

from compare_commits import pin_to_one_core

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")


#: The real-time factor asked of each bundled scenario (paper: an earlier issue's >= 50x on
#: one core; warehouse: issue 14's >= 20x).
TARGETS = {"paper": 50, "warehouse": 20}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--strategy", default="adaptive")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--outputs", action="store_true",
                    help="also time the run directory (figures, GIF, replay.html, log.mcap) "
                    "against the simulation")
    ap.add_argument("--workers", type=int, default=1,
                    help="with --outputs: processes writing them (default 1: this pinned "
                    "process; N > 1: N workers on every core, started with the mission as "
                    "`windward run` does on a machine with cores to spare)")
    ap.add_argument("--profile-duration", type=float, default=60.0,
                    help="simulated seconds of the profiled run (profiling slows it)")
    args = ap.parse_args()
    pin_to_one_core()

    from windward import load_scenario
    from windward.sim.mission import Mission, run_mission

    scenario = load_scenario(args.scenario)
    run_mission(scenario, args.strategy, args.seed, duration=2.0)  # warm up (JIT, imports)
    t0 = time.perf_counter()
    mission, workers = Mission(scenario, args.strategy, args.seed), None
    if args.outputs and args.workers > 1:  # as `windward run` does on a machine with cores
        from windward.export.run_dir import OutputWorkers

        workers = OutputWorkers.start(mission, args.workers, cores=range(os.cpu_count() or 1))
    result = mission.run(args.duration)
    wall = time.perf_counter() - t0
    s = result.summary
    print(f"{args.scenario}/{args.strategy} seed {args.seed}: {s['sim_time_s']:.0f} s simulated "
          f"in {wall:.2f} s wall on one core -> {s['sim_time_s'] / wall:.1f}x real time "
          + (f"(target >= {TARGETS[args.scenario]}x)" if args.scenario in TARGETS else ""))
    levels = {k: v for k, v in s.items() if k.startswith("time_")}
    for k, v in sorted(levels.items(), key=lambda kv: -kv[1]):
        print(f"  {k[5:]:<22} {v:8.2f} s  {100 * v / wall:5.1f} %")
    print(f"  routing iterations {s['routing_iterations']}, visits {s['visits']}, "
          f"fallbacks {s['fallbacks']}")

    if args.outputs:
        _time_outputs(result, wall, workers or 1)
        if workers is not None:
            workers.close()

    prof = cProfile.Profile()
    prof.enable()
    run_mission(scenario, args.strategy, args.seed, duration=args.profile_duration)
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(15)
    print(f"\ncProfile of a {args.profile_duration:g} s mission, top functions by own time:")
    print("\n".join(buf.getvalue().splitlines()[6:26]))


def _time_outputs(result, sim_wall: float, workers) -> None:
    """Write the run directory once (in this process, or by the started ``workers``);
    print its time against the simulation and each file's."""
    import tempfile

    from windward.export.run_dir import write_run_dir

    timings: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        w0, c0 = time.perf_counter(), time.process_time()
        write_run_dir(result, os.path.join(tmp, "run"), workers=workers, timings=timings)
        save_s, save_cpu = time.perf_counter() - w0, time.process_time() - c0
    how = "1 process" if workers == 1 else f"{workers.n} workers"
    print(f"  outputs (run directory, {how}) {save_s:6.2f} s wall = {save_s / sim_wall:.2f} x "
          f"the simulation (target < 0.25); this process's CPU {save_cpu:.2f} s")
    for name, (w, c) in timings.items():
        print(f"    {name:<32} {w:6.3f} s wall {c:6.3f} s CPU")
    if workers != 1:  # what the wall time cannot go under on idle cores (a loaded machine
        # stretches the wall time, much less the CPU time)
        after = sum(c for name, (_, c) in timings.items() if name not in workers.early)
        print(f"  outputs' CPU after the simulation {after:.2f} s in all = {after / workers.n:.2f}"
              f" s per worker on {workers.n} idle cores = {after / workers.n / sim_wall:.2f} x "
              "the simulation")


if __name__ == "__main__":
    main()
