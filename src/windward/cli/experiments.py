"""``windward compare``, ``paper`` and ``sweep``: many missions (the paper's Sect. 4).

``compare`` runs every strategy and seed of one scenario; ``paper`` runs the
paper's two scenarios and writes ``report.md`` beside its claims; ``sweep``
runs a sweep file on Dask, resumably. ``--seeds`` has one syntax everywhere
(:func:`windward.experiments.parse_seeds`): ``0-9``, ``0,3,7`` or ``0-3,7``.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

from windward.cli.common import (
    Progress,
    UsageError,
    add_set,
    check_duration,
    check_out_dir,
    check_workers,
    load,
    parse_strategies,
    seeds_arg,
)

__all__ = ["add_commands", "configure_sweep_parser"]

PAPER_DEFAULT_SEEDS = "0-9"  # ten seeds, as in docs/paper-results

SWEEP_DESCRIPTION = """\
Run a parameter sweep of missions on Dask and collect one row per run in
DIR/results.parquet (plus summary.md and figures/sweep.png). Each (swept
overrides, strategy, seed) is one task. Finished tasks are kept in DIR/tasks/,
so a sweep that was interrupted (Ctrl-C, or killed) and is started again with
the same arguments runs only the missing tasks. Failed runs are recorded with
their error and the sweep goes on; the exit code is then 1.
"""

SWEEP_EPILOG = """\
examples:
  windward sweep center-noise
  windward sweep center-noise --seeds 0-1 --set mission.duration_s=60
  windward sweep my-sweep.yaml --scheduler tcp://login-node:8786 --out /scratch/me/sweep1

exit status: 0 every run succeeded; 1 some run failed (its error is in the table,
a rerun retries it); 2 bad input (one line on stderr); 130 interrupted (finished
runs are kept; rerun the same command to resume)
"""


def _run_comparison(s, strategies, seeds, args):
    from windward.experiments import compare

    check_workers(args.workers)
    bar = Progress(len(strategies) * len(seeds), "run", f"{s.name}")
    try:
        return compare(s, strategies, seeds, args.duration, args.workers,
                       progress=lambda done, total: bar.update(1))
    finally:
        bar.close()


def cmd_compare(args) -> int:
    from windward.experiments import write_comparison

    strategies = parse_strategies(args.strategies)
    seeds = seeds_arg(args.seeds)
    check_duration(args.duration)
    s = load(args)
    out = Path(args.out or f"compare-{s.name}")
    check_out_dir(out)
    comp = _run_comparison(s, strategies, seeds, args)
    write_comparison(comp, out)
    print(comp.markdown())
    print(f"wrote {out}/comparison.png, comparison.md, comparison.json")
    return 0


def cmd_paper(args) -> int:
    from windward.experiments import (
        PAPER_STRATEGIES,
        PAPER_VARIANTS,
        paper_report,
        write_comparison,
    )
    from windward.scenario import load_scenario

    check_duration(args.duration)
    seeds = seeds_arg(args.seeds)
    if len(seeds) < 2:
        raise UsageError("--seeds: need at least 2 seeds for confidence intervals")
    out = Path(args.out or "paper-results")
    check_out_dir(out)
    comps = {}
    runs = {name: (name, (), strategies) for name, strategies in PAPER_STRATEGIES.items()}
    for label, (name, overrides, strategies) in {**runs, **PAPER_VARIANTS}.items():
        s = load_scenario(name, [*args.set, *overrides])
        comps[label] = _run_comparison(s, list(strategies), seeds, args)
        write_comparison(comps[label], out / label)
    res = paper_report(comps, out)
    for key, value in res.items():
        if "met" in value:
            print(f"{key}: {'met' if value['met'] else 'NOT met'} ({value['target']})")
        elif "wording" in value:
            print(f"{key}: {value['wording']}")
    print(f"wrote {out}/report.md and paper_results.json")
    return 0


def _sweep_progress(bar_holder: list[Progress | None]):
    """The ``progress`` callback of run_sweep: a bar (created at the first call, with the
    tasks finished earlier) and one line per failed run."""

    def progress(p) -> None:
        if bar_holder[0] is None:
            bar_holder[0] = Progress(p.total, "run", initial=p.done)
        bar = bar_holder[0]
        rec = p.record
        if rec is None:
            return
        if rec.get("error"):
            label = ", ".join(f"{k}={v}" for k, v in rec["params"].items())
            bar.write(f"run failed ({label} strategy={rec['strategy']} seed={rec['seed']}): "
                      f"{rec['error']}")
        bar.update(1, failed=p.failed)

    return progress


def cmd_sweep(args) -> int:
    """Run the sweep; 0 if every run in the table succeeded, 1 if any failed, 130 on Ctrl-C."""
    from windward.experiments import load_sweep, narrow_sweep, run_sweep

    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers: must be >= 1 (got {args.workers})")
    spec = load_sweep(args.sweep)
    if args.seeds is not None or args.overrides:
        spec = narrow_sweep(spec, args.seeds, args.overrides)
    out = Path(args.out) if args.out else Path("runs") / f"sweep-{spec.name}"
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out} exists and is not a directory")
    holder: list[Progress | None] = [None]
    try:
        result = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler,
                           keep_runs=args.keep_runs, progress=_sweep_progress(holder))
    except KeyboardInterrupt:
        if holder[0] is not None:
            holder[0].close()
        print(f"interrupted; finished runs are kept in {out}/tasks; rerun the same command "
              "to resume", file=sys.stderr)
        return 130
    finally:
        if holder[0] is not None:
            holder[0].close()
    ok = result.table.num_rows - result.n_failed
    print(f"{result.n_ran} runs now, {result.n_skipped} earlier; {ok} ok, {result.n_failed} "
          f"failed -> {result.results_path}")
    return 1 if result.n_failed else 0


def _add_batch_options(p: argparse.ArgumentParser, default_out: str) -> None:
    """Options shared by the commands that run many missions in processes."""
    p.add_argument("--duration", type=float, default=None, help="simulated seconds per run")
    p.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    p.add_argument("--out", metavar="DIR", help=f"output directory (default {default_out})")
    add_set(p)


def configure_sweep_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``sweep`` arguments to ``parser`` and return it.

    A description the caller already gave is kept (wrapped to 78 columns); the
    examples go in the epilog.
    """
    if parser.description:
        parser.description = "\n\n".join(
            textwrap.fill(par, 78) for par in parser.description.split("\n\n"))
    else:
        parser.description = SWEEP_DESCRIPTION
    parser.epilog = SWEEP_EPILOG
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument(
        "sweep", metavar="SWEEP",
        help="sweep file (YAML) or the name of a bundled sweep (e.g. center-noise)",
    )
    parser.add_argument(
        "--seeds", metavar="A-B", default=None,
        help="replace the sweep's seeds: A-B (inclusive), N, or a,b,c",
    )
    parser.add_argument(
        "--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
        help="override a scenario field in every run (dotted key, YAML value; repeatable); "
        "on a swept key it narrows the sweep to that value",
    )
    parser.add_argument(
        "--workers", metavar="N", type=int, default=None,
        help="worker processes of the local Dask cluster (default: one per core)",
    )
    parser.add_argument(
        "--scheduler", metavar="ADDRESS", default=None,
        help="submit to an existing Dask scheduler, e.g. tcp://host:8786 (ignores --workers)",
    )
    parser.add_argument(
        "--out", metavar="DIR", default=None,
        help="output directory; rerun with the same DIR to resume "
        "(default: runs/sweep-<name>)",
    )
    parser.add_argument(
        "--keep-runs", action="store_true",
        help="also keep each run's directory under DIR/runs/",
    )
    return parser


def add_commands(sub) -> None:
    """Mount ``compare``, ``paper`` and ``sweep`` on the sub-command parsers."""
    p = sub.add_parser(
        "compare", help="compare routing strategies over seeds (Fig. 9 with 95 %% bands)",
        description="Run SCENARIO for every strategy and seed (in parallel processes) and "
        "write comparison.png (mean uncertainty over time, 95 %% band per strategy), "
        "comparison.md and comparison.json (summary metrics with 95 %% CIs).",
    )
    p.add_argument("scenario", metavar="SCENARIO")
    p.add_argument("--strategies", default="adaptive,tour,random",
                   help="comma-separated strategies (default adaptive,tour,random)")
    p.add_argument("--seeds", default="0-9",
                   help="seeds, e.g. 0-9, 0,3,5 or 0-3,7 (default 0-9)")
    _add_batch_options(p, "compare-SCENARIO")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser(
        "paper", help="reproduce the paper's Sect. 4 experiments and write report.md",
        description="Run paper (adaptive, tour, random) and paper-center3x (adaptive, tour) "
        "for every seed of --seeds and write report.md and paper_results.json: the paper's "
        "claims beside ours with 95 %% CIs, plus the comparison figures and tables.",
    )
    p.add_argument("--seeds", default=PAPER_DEFAULT_SEEDS,
                   help=f"seeds, at least 2, e.g. 0-9 or 0,3,5 (default {PAPER_DEFAULT_SEEDS})")
    _add_batch_options(p, "paper-results")
    p.set_defaults(func=cmd_paper)

    p = sub.add_parser(
        "sweep", help="parameter sweeps over scenarios, strategies and seeds on Dask",
        description="Run a sweep file (a base scenario, a grid or zip of --set-style "
        "overrides, strategies, seeds) as one Dask task per run: a local cluster by default, "
        "or an existing scheduler with --scheduler. Results land in DIR/results.parquet with "
        "an aggregate figure and table; a sweep started again with the same arguments runs "
        "only the missing tasks. Bundled sweep: center-noise.",
    )
    configure_sweep_parser(p)
    p.set_defaults(func=cmd_sweep)
