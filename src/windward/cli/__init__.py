"""The ``windward`` command: one entry point for every sub-command.

``validate``, ``schema``, ``show`` (:mod:`windward.cli.scenario`), ``run``
(:mod:`windward.cli.run`), ``compare``, ``paper``, ``sweep``
(:mod:`windward.cli.experiments`). Every sub-command turns bad input into one
line on stderr and exit code 2 (never a traceback); library errors keep their
messages. Ctrl-C exits 130. The console script ``windward`` and
``python -m windward.cli`` both call :func:`main`.
"""

from __future__ import annotations

import argparse
import sys
import traceback

from windward.cli import experiments, generate, run, scenario, view
from windward.cli.common import EXIT_BAD_INPUT, UsageError, configure_logging

__all__ = ["main", "build_parser", "UsageError", "EXIT_BAD_INPUT"]


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``windward`` and all its sub-commands."""
    parser = argparse.ArgumentParser(
        prog="windward",
        description=(
            "Multi-vehicle adaptive planning under an online-estimated disturbance force "
            "(Desaraju, Liu, Michael). A team of 2-D quadrotors watches fixed targets while "
            "learning the disturbance; routing, global A* and CL-RRT all adapt to the belief. "
            "SCENARIO is a bundled name (paper, paper-center3x, crossing, warehouse) or a "
            "YAML file."
        ),
        epilog="Run 'windward COMMAND --help' for the options of one command.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    scenario.add_commands(sub)
    run.add_commands(sub)
    experiments.add_commands(sub)
    generate.add_commands(sub)
    view.add_commands(sub)
    return parser


def _input_errors() -> tuple[type[BaseException], ...]:
    """The exceptions that mean bad input: one line on stderr, exit 2."""
    from windward.experiments import SchedulerError
    from windward.io import RunDirError
    from windward.scenario import ScenarioError

    return (ScenarioError, UsageError, RunDirError, SchedulerError)


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default: the command line), run the sub-command, return its exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(args.verbose)
    bad_input = _input_errors()
    try:
        return int(args.func(args) or 0)
    except bad_input as exc:
        print(f"windward {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"windward {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a library failure: one line (the traceback only with -v)
        if args.verbose:
            traceback.print_exc()
        print(f"windward {args.command}: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
