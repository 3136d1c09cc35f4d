"""``windward sweep``: the command-line face of :mod:`windward.sweep`.

``windward.cli`` mounts it with ``configure_parser(sub.add_parser("sweep"))``
and calls :func:`run_from_args`; ``python -m windward.cli_sweep`` runs it alone.
"""

from __future__ import annotations

import argparse
import logging
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from windward.scenario import ScenarioError

__all__ = ["configure_parser", "run_from_args", "main"]

DESCRIPTION = """\
Run a parameter sweep of missions on Dask and collect one row per run in
DIR/results.parquet (plus summary.md and figures/sweep.png). Each (swept
overrides, strategy, seed) is one task. Finished tasks are kept in DIR/tasks/,
so a sweep that was interrupted (Ctrl-C, or killed) and is started again with
the same arguments runs only the missing tasks. Failed runs are recorded with
their error and the sweep goes on; the exit code is then 1.
"""

EPILOG = """\
examples:
  windward sweep center-noise
  windward sweep center-noise --seeds 0-1 --set mission.duration_s=60
  windward sweep my-sweep.yaml --scheduler tcp://login-node:8786 --out /scratch/me/sweep1

exit status: 0 every run succeeded; 1 some run failed (its error is in the table,
a rerun retries it); 2 bad input (one line on stderr); 130 interrupted (finished
runs are kept; rerun the same command to resume)
"""


def configure_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``sweep`` arguments to ``parser`` (a sub-command parser) and return it.

    A description the caller already gave is kept (wrapped to 78 columns); the
    examples go in the epilog.
    """
    if parser.description:
        parser.description = "\n\n".join(
            textwrap.fill(par, 78) for par in parser.description.split("\n\n"))
    else:
        parser.description = DESCRIPTION
    parser.epilog = EPILOG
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


class _Bar:
    """tqdm progress bar with ETA on a terminal; one line per failure in any case."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.bar: Any = None

    def __call__(self, p) -> None:
        from tqdm import tqdm

        if self.bar is None and self.enabled:
            self.bar = tqdm(total=p.total, initial=p.done, unit="run", dynamic_ncols=True,
                            file=sys.stderr)
        rec = p.record
        if rec is not None:
            if rec.get("error"):
                label = ", ".join(f"{k}={v}" for k, v in rec["params"].items())
                msg = (f"run failed ({label} strategy={rec['strategy']} seed={rec['seed']}): "
                       f"{rec['error']}")
                if self.bar is not None:
                    self.bar.write(msg, file=sys.stderr)
                else:
                    print(msg, file=sys.stderr)
            if self.bar is not None:
                self.bar.update(1)
                self.bar.set_postfix(failed=p.failed)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_from_args(args: argparse.Namespace) -> int:
    """Run the sweep the parsed arguments describe.

    Returns
    -------
    int
        0 if every run in the table succeeded, 1 if any failed, 130 on Ctrl-C
        (finished runs are kept; rerun to resume).

    Raises
    ------
    ScenarioError
        Bad sweep file, override, seeds, worker count, output directory or an
        unreachable scheduler; the caller prints it on one line and exits 2.
    """
    from windward.sweep import load_sweep, narrow_sweep, run_sweep

    if args.workers is not None and args.workers < 1:
        raise ScenarioError("--workers", f"must be >= 1 (got {args.workers})")
    spec = load_sweep(args.sweep)
    if args.seeds is not None or args.overrides:
        spec = narrow_sweep(spec, args.seeds, args.overrides)
    out = Path(args.out) if args.out else Path("runs") / f"sweep-{spec.name}"
    if out.exists() and not out.is_dir():
        raise ScenarioError("--out", f"{out} exists and is not a directory")
    bar = _Bar(sys.stderr.isatty())
    try:
        result = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler,
                           keep_runs=args.keep_runs, progress=bar)
    except KeyboardInterrupt:
        bar.close()
        print(f"interrupted; finished runs are kept in {out}/tasks; rerun the same command "
              "to resume", file=sys.stderr)
        return 130
    finally:
        bar.close()
    ok = result.table.num_rows - result.n_failed
    print(f"{result.n_ran} runs now, {result.n_skipped} earlier; {ok} ok, {result.n_failed} "
          f"failed -> {result.results_path}")
    return 1 if result.n_failed else 0


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry point: ``python -m windward.cli_sweep SWEEP ...``."""
    parser = configure_parser(argparse.ArgumentParser(prog="windward sweep"))
    args = parser.parse_args(argv)
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter("windward sweep: %(levelname)s: %(message)s"))
    logger = logging.getLogger("windward")
    logger.addHandler(handler)
    logger.setLevel(logging.WARNING)
    try:
        return run_from_args(args)
    except ScenarioError as exc:
        print(f"windward sweep: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
