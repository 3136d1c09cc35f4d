"""Scaling: wall time per simulated second by planning level, and peak memory, over n x m.

Usage::

    python benchmarks/scaling.py [--vehicles 3,10,20,50] [--targets 10,50,200,1000]
                                 [--duration 60] [--timeout 900] [--out DIR]
    python benchmarks/scaling.py --smoke      # a 2 x 2 grid of 3 s missions, < 1 minute

Every point (n vehicles, m targets) is a generated scenario
(:func:`windward.generate.generate_scenario`, default floor size, seed 0) flown for
``--duration`` simulated seconds in its own subprocess, pinned to one core (BLAS threads
1), under a per-point timeout, after the first point flown once has filled numba's cache (so
that no point measures the compilation). From the mission's own timers (``summary['time_*']``) it
records the wall time per simulated second of routing, the global planner, the local
planner, the true dynamics and belief, and bookkeeping (the rest of the mission's wall
time); the set-up (scenario, navigation graph, true edge costs) apart; and the peak
resident memory of the subprocess (``ru_maxrss``). Points with n >= m cannot run
(a scenario needs more targets than vehicles) and are recorded so. Writes ``scaling.json``,
``scaling.md`` (the table and the growth exponents: least-squares slopes of log time
against log n at fixed m and against log m at fixed n) and ``scaling.png`` (log-log) into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

from compare_commits import pin_to_one_core

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

LEVELS = ("routing", "global_planner", "local_planner", "dynamics_and_belief", "bookkeeping")
SMOKE = {"vehicles": (1, 2), "targets": (3, 6), "duration": 3.0, "timeout": 50.0}


def run_point(n: int, m: int, duration: float, seed: int) -> dict:
    """One mission in this process (called in the subprocess); its timings as a dict."""
    import resource

    pin_to_one_core()
    from windward.generate import generate_scenario
    from windward.sim.mission import Mission

    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    scenario = generate_scenario(n, m, seed=seed)
    mission = Mission(scenario, "adaptive", seed)
    setup = time.perf_counter() - t0
    result = mission.run(duration)
    s = result.summary
    sim, wall = s["sim_time_s"], s["wall_time_s"]
    level = {k: s[f"time_{k}_s"] for k in LEVELS[:-1]}
    level["bookkeeping"] = max(0.0, wall - sum(level.values()))
    b = scenario.world.bounds
    return {
        "n": n, "m": m, "status": "ok", "sim_s": sim, "wall_s": wall, "setup_s": setup,
        "size_m": [b.y_max - b.y_min, b.z_max - b.z_min],
        "obstacles": len(scenario.world.obstacles),
        "per_sim_s": {k: v / sim for k, v in level.items()},
        "total_per_sim_s": wall / sim,
        "routing_iterations": s["routing_iterations"], "visits": s["visits"],
        "collisions": s["collisions"], "fallbacks": s["fallbacks"],
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "rss_after_imports_mb": rss0 / 1024.0,
    }


def warm_up(seed: int, n: int, m: int, duration: float) -> None:
    """Fill numba's on-disk cache with the grid's first point (``n`` vehicles, ``m``
    targets) flown once for ``duration`` s, outside every point's timeout, so that no point
    (the first above all) measures the compilation: on a fresh tree that is tens of
    seconds, more than a smoke point's whole budget; a kernel compiles at its first use,
    and a shorter mission misses some (after an edit of the routing modules a 1 s mission
    left the routing fallback's to the first point: 3 s of its 60)."""
    print(f"warming numba's cache (the {n} x {m} point, {duration:g} s) ...", file=sys.stderr,
          flush=True)
    subprocess.run([sys.executable, __file__, "--point", str(n), str(m), "--duration",
                    str(duration), "--seed", str(seed)], capture_output=True, check=True,
                   env={**os.environ, "PYTHONHASHSEED": "0"})


def measure(n: int, m: int, duration: float, seed: int, timeout: float,
            retry_duration: float | None = None) -> dict:
    """Run one point in a fresh subprocess (its own peak memory) under ``timeout``; on a
    timeout, once more for ``retry_duration`` simulated seconds when given."""
    if n >= m:
        return {"n": n, "m": m, "status": "skipped: n >= m (a scenario needs more targets "
                "than vehicles)"}
    cmd = [sys.executable, __file__, "--point", str(n), str(m), "--duration", str(duration),
           "--seed", str(seed)]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                              env={**os.environ, "PYTHONHASHSEED": "0"})
    except subprocess.TimeoutExpired:
        if retry_duration:  # the per-level split of a shorter mission, kept out of the fits
            row = measure(n, m, retry_duration, seed, timeout, None)
            if row["status"] == "ok":
                row["status"] = f"ok, {retry_duration:g} s mission (the {duration:g} s one " \
                    f"exceeded {timeout:g} s)"
                row["short"] = True
                return row
        return {"n": n, "m": m, "status": f"timeout after {timeout:g} s"}
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["?"])[-1]
        return {"n": n, "m": m, "status": f"failed (exit {proc.returncode}): {tail}"}
    row = json.loads(proc.stdout.strip().splitlines()[-1])
    row["process_s"] = time.perf_counter() - t0
    return row


def slope(xs, ys) -> float | None:
    """Least-squares slope of log y against log x (None for < 2 usable points)."""
    import numpy as np

    pts = [(math.log(x), math.log(y)) for x, y in zip(xs, ys, strict=True) if y and y > 0]
    if len(pts) < 2 or len({p[0] for p in pts}) < 2:
        return None
    a = np.array(pts)
    return float(np.polyfit(a[:, 0], a[:, 1], 1)[0])


def exponents(rows: list[dict]) -> dict:
    """Growth exponents per level: vs n at each fixed m, vs m at each fixed n."""
    ok = [r for r in rows if r["status"] == "ok"]  # short retries excluded
    out: dict = {"vs_n": {}, "vs_m": {}}
    keys = (*LEVELS, "total", "total_per_vehicle", "peak_rss")

    def value(r, k):
        if k == "total":
            return r["total_per_sim_s"]
        if k == "total_per_vehicle":
            return r["total_per_sim_s"] / r["n"]
        if k == "peak_rss":
            return r["peak_rss_mb"] - r["rss_after_imports_mb"]
        return r["per_sim_s"][k]

    for fixed, var, name in (("m", "n", "vs_n"), ("n", "m", "vs_m")):
        for f in sorted({r[fixed] for r in ok}):
            sel = sorted((r for r in ok if r[fixed] == f), key=lambda r: r[var])
            if len(sel) < 2:
                continue
            out[name][f"{fixed}={f}"] = {
                k: slope([r[var] for r in sel], [value(r, k) for r in sel]) for k in keys}
    return out


def table(rows: list[dict], expo: dict, meta: dict) -> str:
    lines = [f"# Scaling ({meta['date']}, commit {meta['commit']}, {meta['duration']:g} s "
             f"missions, one core, shared machine)", "",
             "wall seconds per simulated second, by level; peak RSS of the point's process", "",
             "| n | m | floor (m) | routing | global | local | dyn+belief | bookkeeping | total "
             "| total/n | setup (s) | peak RSS (MB) | status |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if not r["status"].startswith("ok"):
            lines.append(f"| {r['n']} | {r['m']} | | | | | | | | | | | {r['status']} |")
            continue
        p = r["per_sim_s"]
        lines.append(
            f"| {r['n']} | {r['m']} | {r['size_m'][0]:g} x {r['size_m'][1]:g} | "
            + " | ".join(f"{p[k]:.3f}" for k in LEVELS)
            + f" | {r['total_per_sim_s']:.3f} | {r['total_per_sim_s'] / r['n']:.4f} | "
            f"{r['setup_s']:.1f} | {r['peak_rss_mb']:.0f} | {r['status']} |")
    lines += ["", "growth exponents (slope of log time vs log n at fixed m; vs log m at fixed n)",
              ""]
    cols = (*LEVELS, "total", "total_per_vehicle", "peak_rss")
    lines += ["| fit | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for name in ("vs_n", "vs_m"):
        for fixed, ks in expo[name].items():
            cells = ["" if ks[k] is None else f"{ks[k]:.2f}" for k in cols]
            lines.append(f"| {name} at {fixed} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def figure(rows: list[dict], path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter

    ok = [r for r in rows if r["status"] == "ok"]
    keys = ("total", *LEVELS)
    fig = Figure(figsize=(3.0 * len(keys), 6.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, len(keys), squeeze=False)
    for row, (fixed, var) in enumerate((("m", "n"), ("n", "m"))):
        for col, k in enumerate(keys):
            ax = axes[row, col]
            for f in sorted({r[fixed] for r in ok}):
                sel = sorted((r for r in ok if r[fixed] == f), key=lambda r: r[var])
                ys = [r["total_per_sim_s"] if k == "total" else r["per_sim_s"][k] for r in sel]
                ax.plot([r[var] for r in sel], ys, "o-", ms=3, label=f"{fixed} = {f}")
            ax.set_xscale("log")
            ax.set_yscale("log")
            xs = sorted({r[var] for r in ok})
            ax.set_xticks(xs, [str(x) for x in xs])
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_xlabel(f"{var} ({'vehicles' if var == 'n' else 'targets'})")
            ax.set_title(k.replace("_", " "), fontsize=9)
            ax.grid(alpha=0.3, which="both")
            if col == 0:
                ax.set_ylabel("wall s per simulated s")
                ax.legend(fontsize=7)
    fig.suptitle("windward scaling: wall time per simulated second by level (log-log)")
    fig.savefig(path, dpi=80)


def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, cwd=Path(__file__).parent, timeout=10)
        return out.stdout.strip() or "?"
    except (OSError, subprocess.SubprocessError):
        return "?"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", default="3,10,20,50")
    ap.add_argument("--targets", default="10,50,200,1000")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated s per point")
    ap.add_argument("--timeout", type=float, default=300.0, help="wall s per point")
    ap.add_argument("--retry-duration", type=float, default=6.0,
                    help="simulated s of the retry of a point that timed out (0: none)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/output/scaling")
    ap.add_argument("--smoke", action="store_true", help="a tiny grid, < 1 minute (CI)")
    ap.add_argument("--point", nargs=2, type=int, metavar=("N", "M"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.point:
        print(json.dumps(run_point(*args.point, args.duration, args.seed)))
        return 0
    if args.smoke:
        vehicles, targets = SMOKE["vehicles"], SMOKE["targets"]
        duration, timeout = SMOKE["duration"], SMOKE["timeout"]
        args.retry_duration = 0.0
    else:
        vehicles = tuple(int(v) for v in args.vehicles.split(","))
        targets = tuple(int(v) for v in args.targets.split(","))
        duration, timeout = args.duration, args.timeout
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"date": time.strftime("%Y-%m-%d"), "commit": _git_commit(), "duration": duration,
            "timeout": timeout, "retry_duration": args.retry_duration, "seed": args.seed}
    first = next(((n, m) for m in targets for n in vehicles if n < m), None)
    if first is not None:
        warm_up(args.seed, *first, duration)
    rows = []
    for m in targets:
        for n in vehicles:
            row = measure(n, m, duration, args.seed, timeout, args.retry_duration or None)
            rows.append(row)
            tot = f"{row['total_per_sim_s']:.3f} s/s" if "total_per_sim_s" in row else ""
            print(f"n={n:>3} m={m:>5}: {row['status']} {tot}", file=sys.stderr, flush=True)
            (out / "scaling.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    expo = exponents(rows)
    (out / "scaling.json").write_text(
        json.dumps({"meta": meta, "rows": rows, "exponents": expo}, indent=1))
    text = table(rows, expo, meta)
    (out / "scaling.md").write_text(text)
    figure(rows, out / "scaling.png")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
