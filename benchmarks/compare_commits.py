"""Code against code in the same minutes: the mission and the router of two commits, alternately.

Usage::

    python benchmarks/compare_commits.py BEFORE [AFTER] [--runs 3] [--duration 600]
        [--what mission,routing] [--scenario paper] [--before-scenario NAME]

Each commit is exported with ``git archive`` into a temporary directory and run in a
fresh interpreter with ``PYTHONPATH`` pointing at its ``src``, pinned to one core,
BEFORE and AFTER alternately (B A B A ...), so slow drift of a shared machine hits both.
The figure is **CPU time** (``time.process_time``) of the process, which other load on
the machine inflates far less than wall time; the load average is printed beside each
run. ``mission``: one adaptive mission of ``--scenario`` (default ``paper``) of
``--duration`` s (after a 2 s warm-up for the JIT). ``routing``: ``plan_routes`` on fixed
random k-NN instances (the generator of this tree's ``benchmarks/routing.py``, handed to
both commits so that they see the same instances).
Results that must be equal (the mission summary, the total routing cost) are compared.
``--before-scenario`` flies another scenario on BEFORE (e.g. ``552f63e``'s ``paper``
against HEAD's ``warehouse``): no results to compare, but each side's real-time factor
(simulated / CPU seconds) measured in the same minutes, so that a target stated on
another machine ("20x where 552f63e's paper runs at 29x") scales by their ratio.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

MISSION = r"""
import json, sys, time, warnings
warnings.simplefilter("ignore")
import windward
try:
    from windward import run_mission
except ImportError:  # commits before the public export
    from windward.mission import run_mission
sc = windward.load_scenario(sys.argv[2])
run_mission(sc, "adaptive", 0, duration=2.0)
c0 = time.process_time()
r = run_mission(sc, "adaptive", 0, duration=float(sys.argv[1]))
cpu = time.process_time() - c0
keep = {k: v for k, v in r.summary.items()
        if not k.startswith("time_") and k not in ("wall_time_s", "real_time_factor")}
print(json.dumps({"cpu_s": cpu, "check": keep}))
"""

ROUTING = r"""
import json, time, warnings
warnings.simplefilter("ignore")
import numpy as np
from scipy.spatial import cKDTree
from windward.routing import plan_routes

INSTANCE_SOURCE

rng = np.random.default_rng(0)
out = {}
for m, n, delta, reps in ((10, 3, 20, 200), (50, 10, 200, 20), (200, 20, 1000, 5),
                          (1000, 50, 1000, 3)):
    times, cost = [], 0.0
    for _ in range(reps):
        A, starts, goals = instance(rng, m, n, delta=delta)
        c0 = time.process_time()
        try:
            cost += plan_routes(A, starts, goals).cost
        except ValueError:  # NoRouteError: the same instance fails in both commits
            pass
        times.append(time.process_time() - c0)
    out[f"{m}x{n}"] = {"median_ms": 1e3 * float(np.median(times)), "cost": cost}
print(json.dumps({"cpu_s": sum(v["median_ms"] for v in out.values()) / 1e3, "cases": out,
                  "check": {k: round(v["cost"], 9) for k, v in out.items()}}))
"""


def instance_source() -> str:
    """The source of ``instance()`` in this tree's ``benchmarks/routing.py``."""
    path = Path(__file__).with_name("routing.py")
    text = path.read_text(encoding="utf-8")
    fn = next(n for n in ast.parse(text).body
              if isinstance(n, ast.FunctionDef) and n.name == "instance")
    return ast.get_source_segment(text, fn)


def export(commit: str, into: Path) -> Path:
    """``git archive`` of ``commit`` unpacked into ``into`` (created); returns its ``src``."""
    into.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(REPO), "archive", commit],
                             check=True, capture_output=True).stdout
    tar_path = into / "tree.tar"
    tar_path.write_bytes(archive)
    with tarfile.open(tar_path) as tar:
        tar.extractall(into, filter="data")
    return into / "src"


def pin_to_one_core() -> None:
    """Pin this process to the first core it may run on (where the OS can)."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})


def run(src: Path, code: str, *args: str, pin: bool = True) -> dict:
    """``code`` run with ``args`` in a fresh interpreter on ``src`` (one BLAS thread, pinned
    to this process's last core unless ``pin`` is False); the JSON of its last line."""
    env = dict(os.environ, PYTHONPATH=str(src), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    pinned = ["taskset", "-c", str(sorted(os.sched_getaffinity(0))[-1])] if pin else []
    proc = subprocess.run([*pinned, sys.executable, "-c", code, *args],
                          env=env, check=True, capture_output=True, text=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before")
    ap.add_argument("after", nargs="?", default="HEAD")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--what", default="mission,routing")
    ap.add_argument("--scenario", default="paper", help="the mission's scenario")
    ap.add_argument("--before-scenario", default=None,
                    help="BEFORE's scenario when it differs from --scenario (results then not "
                    "compared; real-time factors printed)")
    args = ap.parse_args()
    scenarios = {"before": args.before_scenario or args.scenario, "after": args.scenario}
    with tempfile.TemporaryDirectory() as tmp:
        trees = {label: export(getattr(args, label), Path(tmp) / label)
                 for label in ("before", "after")}
        for what in args.what.split(","):
            mission = what == "mission"
            code = MISSION if mission else ROUTING.replace("INSTANCE_SOURCE", instance_source())
            cpu = {"before": [], "after": []}
            checks = {}
            for i in range(args.runs):
                for label in ("before", "after"):
                    load = os.getloadavg()[0]
                    extra = [str(args.duration), scenarios[label]] if mission else []
                    res = run(trees[label], code, *extra)
                    cpu[label].append(res["cpu_s"])
                    checks[label] = res["check"]
                    detail = ", ".join(f"{k} {v['median_ms']:.2f} ms"
                                       for k, v in res.get("cases", {}).items())
                    print(f"{what} {label} run {i + 1}: cpu {res['cpu_s']:.3f} s "
                          f"(load {load:.1f}) {detail}", flush=True)
            med = {label: statistics.median(cpu[label]) for label in cpu}
            if mission and scenarios["before"] != scenarios["after"]:
                rtf = {label: args.duration / med[label] for label in med}
                print(f"{what}: median cpu before ({scenarios['before']}) {med['before']:.3f} s "
                      f"= {rtf['before']:.1f}x real time, after ({scenarios['after']}) "
                      f"{med['after']:.3f} s = {rtf['after']:.1f}x real time; after / before "
                      f"real-time factor {rtf['after'] / rtf['before']:.3f} (results of "
                      "different scenarios: not compared)")
                continue
            same = checks["before"] == checks["after"]
            print(f"{what}: median cpu before {med['before']:.3f} s, after "
                  f"{med['after']:.3f} s -> after is {med['before'] / med['after']:.2f}x as fast; "
                  f"results {'identical' if same else 'DIFFER'}")


if __name__ == "__main__":
    main()
