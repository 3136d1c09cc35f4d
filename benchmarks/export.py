"""Overhead of the run directory's log.mcap and replay.html on a whole ``windward run``.

Usage::

    python benchmarks/export.py [--rounds 2] [--scenario paper] [--duration 600]
    python benchmarks/export.py --commits BEFORE [AFTER] [--rounds 3] [--scenario paper]

Runs ``python -m windward.cli run SCENARIO --out DIR`` with and without
``--no-log``, alternately (``--rounds`` times each), in fresh processes, and prints
each wall time, the mean of each kind and their ratio (the baseline is the run
without the writers, measured in the same session; the target is <= 1.10). It then
prints the size of the two files and the time of each writer on the last run's
result.

``--commits``: the whole run directory (``MissionResult.save``) of one mission of this
tree, written by the code of two commits alternately (B A B A ...), each in a fresh
interpreter pinned to one core (``git archive`` of each commit, as in
``benchmarks/compare_commits.py``); the figure is the CPU time of the save, first-use
imports included (as after a ``windward run``), and the ratio of the medians. The
mission's result is handed over pickled, so both commits must share the fields of
``MissionResult``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _run(scenario: str, duration: float, out: Path, log: bool) -> float:
    cmd = [sys.executable, "-m", "windward.cli", "run", scenario, "--duration", str(duration),
           "--out", str(out)] + ([] if log else ["--no-log"])
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    return time.perf_counter() - t0


SAVE = r"""
import json, pickle, sys, time, warnings
warnings.simplefilter("ignore")
with open(sys.argv[1], "rb") as fh:
    result = pickle.load(fh)
w0, c0 = time.perf_counter(), time.process_time()
result.save(sys.argv[2])
print(json.dumps({"cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - w0}))
"""


def compare_commits(before: str, after: str, scenario: str, duration: float,
                    rounds: int) -> None:
    """The run directory of one mission written by two commits alternately (CPU s)."""
    import pickle
    import statistics

    from compare_commits import export, run
    from windward import load_scenario
    from windward.sim.mission import run_mission

    result = run_mission(load_scenario(scenario), "adaptive", seed=0, duration=duration)
    cpu: dict[str, list[float]] = {"before": [], "after": []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with open(tmp / "result.pkl", "wb") as fh:
            pickle.dump(result, fh)
        srcs = {label: export(commit, tmp / label)
                for label, commit in (("before", before), ("after", after))}
        for k in range(rounds):
            for label in ("before", "after") if k % 2 == 0 else ("after", "before"):
                res = run(srcs[label], SAVE, str(tmp / "result.pkl"), str(tmp / f"run-{label}-{k}"))
                cpu[label].append(res["cpu_s"])
                print(f"{label} ({before if label == 'before' else after}) round {k}: "
                      f"cpu {res['cpu_s']:.3f} s, wall {res['wall_s']:.3f} s", flush=True)
    med = {k: statistics.median(v) for k, v in cpu.items()}
    print(f"{scenario} {duration:g} s: run directory median cpu before {med['before']:.3f} s, "
          f"after {med['after']:.3f} s, ratio {med['before'] / med['after']:.2f}x "
          f"(mission wall {result.summary['wall_time_s']:.1f} s in this process)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--commits", nargs="+", metavar="COMMIT",
                    help="BEFORE [AFTER (default HEAD)]: time the run directory of both")
    args = ap.parse_args()
    if args.commits:
        before, after = (*args.commits, "HEAD")[:2]
        compare_commits(before, after, args.scenario, args.duration, args.rounds)
        return
    walls: dict[bool, list[float]] = {True: [], False: []}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.rounds):
            for log in (True, False) if k % 2 == 0 else (False, True):
                out = Path(tmp) / f"run-{k}-{'log' if log else 'nolog'}"
                walls[log].append(_run(args.scenario, args.duration, out, log))
                print(f"round {k}: {'with log   ' if log else '--no-log   '} "
                      f"{walls[log][-1]:7.1f} s", flush=True)
        last = Path(tmp) / f"run-{args.rounds - 1}-log"
        sizes = {n: (last / n).stat().st_size for n in ("log.mcap", "replay.html")}
    mean = {k: sum(v) / len(v) for k, v in walls.items()}
    print(f"mean with log {mean[True]:.1f} s, --no-log {mean[False]:.1f} s, "
          f"ratio {mean[True] / mean[False]:.3f} (target <= 1.10)")
    print("sizes: " + ", ".join(f"{n} {s / 1e6:.3f} MB" for n, s in sizes.items()))

    from windward import load_scenario
    from windward.export import write_mcap, write_replay_html
    from windward.sim.mission import run_mission

    result = run_mission(load_scenario(args.scenario), "adaptive", seed=0,
                         duration=args.duration)
    with tempfile.TemporaryDirectory() as tmp:
        for name, writer in (("log.mcap", write_mcap), ("replay.html", write_replay_html)):
            t0 = time.perf_counter()
            writer(result, Path(tmp) / name)
            print(f"{name}: written in {time.perf_counter() - t0:.2f} s "
                  f"(mission {result.summary['wall_time_s']:.1f} s)")


if __name__ == "__main__":
    main()
