"""``windward compare``, ``paper`` and ``sweep``: many missions (the paper's Sect. 4).

``compare`` runs every strategy and seed of one scenario; ``paper`` runs the
paper's two scenarios and writes ``report.md`` beside its claims; ``sweep``
runs a sweep file. All three are task lists on one engine
(:mod:`windward.experiments.engine`) with the same options: ``--workers``,
``--scheduler``, ``--out`` (rerun to resume), ``--force``, and a progress bar.
``--seeds`` has one syntax everywhere (:func:`windward.experiments.parse_seeds`):
``0-9``, ``0,3,7`` or ``0-3,7``.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

from windward.cli.common import (
    TaskBar,
    UsageError,
    add_engine_options,
    add_set,
    check_duration,
    check_experiment_budget,
    check_no_silent_override,
    check_scheduler,
    check_task_count,
    check_workers,
    engine_errors,
    load,
    parse_strategies,
    seeds_arg,
)
from windward.routing.strategies import STRATEGIES

__all__ = ["add_commands", "configure_sweep_parser"]

PAPER_DEFAULT_SEEDS = "0-9"  # ten seeds, as in docs/paper-results

SWEEP_DESCRIPTION = """\
Run a parameter sweep of missions on Dask and collect one row per run in
DIR/results.parquet (plus summary.md and figures/sweep.png). Each (swept
overrides, strategy, seed) is one task. Finished tasks are kept in DIR/tasks/,
so a sweep that was interrupted (Ctrl-C, or killed) and is started again with
the same arguments runs only the missing tasks; other arguments into the same
DIR are refused unless --force starts over. One process writes a DIR at a time
(DIR/.lock). Failed runs are recorded with their error and the sweep goes on;
the exit code is then 1.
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


def _interrupted(out: Path) -> int:
    print(f"interrupted; finished runs are kept in {out}/tasks; rerun the same command "
          "to resume", file=sys.stderr)
    return 130


def cmd_compare(args) -> int:
    """Run (or resume) a comparison; 0 if every run succeeded, 1 if some failed."""
    from windward.experiments import compare

    strategies = parse_strategies(args.strategies)
    seeds = seeds_arg(args.seeds)
    check_duration(args.duration)
    check_workers(args.workers)
    scheduler = check_scheduler(args.scheduler)
    check_no_silent_override(args.set, args.duration)
    s = load(args)
    check_experiment_budget(s, len(strategies) * len(seeds), args.workers, args.duration,
                            scheduler)
    out = Path(args.out or f"compare-{s.name}")
    bar = TaskBar(s.name)
    try:
        with engine_errors():
            comp = compare(s, strategies, seeds, args.duration, args.workers, out, bar,
                           scheduler=scheduler, force=args.force)
    except KeyboardInterrupt:
        bar.close()
        return _interrupted(out)
    finally:
        bar.close()
    print(comp.markdown())
    print(f"wrote {out}/comparison.png, comparison.md, comparison.json")
    if comp.failed:
        print(f"{len(comp.failed)} runs failed (listed in {out}/comparison.json); rerun the "
              "same command to retry them", file=sys.stderr)
        return 1
    return 0


def cmd_paper(args) -> int:
    """Run (or resume) the paper's experiments; 0 if every run succeeded, 1 if some failed."""
    from windward.experiments import paper_experiment, run_paper
    from windward.experiments.paper import PAPER_RUNS_PER_SEED

    check_duration(args.duration)
    seeds = seeds_arg(args.seeds)
    if len(seeds) < 2:
        raise UsageError("--seeds: need at least 2 seeds for confidence intervals")
    check_workers(args.workers)
    scheduler = check_scheduler(args.scheduler)
    check_no_silent_override(args.set, args.duration)
    check_task_count(len(seeds) * PAPER_RUNS_PER_SEED)  # before building them all
    experiment, scenarios = paper_experiment(seeds, args.duration, args.set)
    check_experiment_budget(list(scenarios.values()), len(experiment.tasks), args.workers,
                            args.duration, scheduler)
    out = Path(args.out or "paper-results")
    bar = TaskBar("paper")
    try:
        with engine_errors():
            comps, res = run_paper(seeds, out, args.duration, args.set, args.workers,
                                   scheduler, bar, force=args.force)
    except KeyboardInterrupt:
        bar.close()
        return _interrupted(out)
    finally:
        bar.close()
    if res is None:
        n = sum(len(c.failed) for c in comps.values())
        print(f"{n} runs failed (listed in {out}/*/comparison.json); no report written; "
              "rerun the same command to retry them", file=sys.stderr)
        return 1
    for key, value in res.items():
        if "met" in value:
            print(f"{key}: {'met' if value['met'] else 'NOT met'} ({value['target']})")
        elif "wording" in value:
            print(f"{key}: {value['wording']}")
    print(f"wrote {out}/report.md and paper_results.json")
    return 0


def cmd_sweep(args) -> int:
    """Run the sweep; 0 if every run in the table succeeded, 1 if any failed, 130 on Ctrl-C."""
    from windward.experiments import load_sweep, narrow_sweep, run_sweep
    from windward.experiments.tasks import expand_tasks

    check_workers(args.workers)
    scheduler = check_scheduler(args.scheduler)
    spec = load_sweep(args.sweep)
    if args.seeds is not None or args.overrides:
        spec = narrow_sweep(spec, args.seeds, args.overrides)
    tasks = expand_tasks(spec)  # expanded again by run_sweep (its points' overrides too)
    scenarios = list({id(t.scenario): t.scenario for t in tasks}.values())  # one per point
    check_experiment_budget(scenarios, len(tasks), args.workers, spec.duration, scheduler)
    out = Path(args.out) if args.out else Path("runs") / f"sweep-{spec.name}"
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out} exists and is not a directory")
    bar = TaskBar(spec.name)
    try:
        with engine_errors():
            result = run_sweep(spec, out, workers=args.workers, scheduler=scheduler,
                               keep_runs=args.keep_runs, progress=bar, force=args.force)
    except KeyboardInterrupt:
        bar.close()
        return _interrupted(out)
    finally:
        bar.close()
    ok = result.table.num_rows - result.n_failed
    print(f"{result.n_ran} runs now, {result.n_skipped} earlier; {ok} ok, {result.n_failed} "
          f"failed -> {result.results_path}")
    return 1 if result.n_failed else 0


def _add_batch_options(p: argparse.ArgumentParser, default_out: str) -> None:
    """Options of ``compare`` and ``paper`` besides the engine's."""
    p.add_argument("--duration", type=float, default=None, help="simulated seconds per run")
    add_engine_options(p, default_out)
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
    add_engine_options(parser, "runs/sweep-<name>")
    parser.add_argument(
        "--keep-runs", action="store_true",
        help="also keep each run's directory under DIR/runs/",
    )
    return parser


def add_commands(sub) -> None:
    """Mount ``compare``, ``paper`` and ``sweep`` on the sub-command parsers."""
    p = sub.add_parser(
        "compare", help="compare routing strategies over seeds (Fig. 9 with 95 %% bands)",
        description="Run SCENARIO for every strategy and seed (one task each, on a local Dask "
        "cluster or --scheduler) and write comparison.png (mean uncertainty over time, 95 %% "
        "band per strategy), comparison.md and comparison.json (summary metrics with 95 %% "
        "CIs). Finished runs are kept in DIR/tasks/: rerun the same command to resume.",
    )
    p.add_argument("scenario", metavar="SCENARIO")
    p.add_argument("--strategies", default=",".join(STRATEGIES),
                   help=f"comma-separated strategies (default {','.join(STRATEGIES)})")
    p.add_argument("--seeds", default="0-9",
                   help="seeds, e.g. 0-9, 0,3,5 or 0-3,7 (default 0-9)")
    _add_batch_options(p, "compare-SCENARIO")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser(
        "paper", help="reproduce the paper's Sect. 4 experiments and write report.md",
        description="Run paper (adaptive, tour, random), paper-center3x (adaptive, tour) and "
        "paper with the CL-RRT's separation margin off (adaptive, tour) for every seed of "
        "--seeds and write report.md and paper_results.json: the paper's "
        "claims beside ours with 95 %% CIs, plus the comparison figures and tables. "
        "Finished runs are kept in DIR/tasks/: rerun the same command to resume.",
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
