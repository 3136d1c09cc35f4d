"""What every ``windward`` sub-command shares: the usage error, logging, the progress bar.

A :class:`UsageError` (bad command-line input) is printed by
:func:`windward.cli.main` as one line on stderr with exit code 2, like the
library's input errors (``ScenarioError``, ``RunDirError``, ``SchedulerError``).
One logging set-up (:func:`configure_logging`) and one progress bar
(:class:`Progress`: tqdm on stderr when it is a terminal) serve all commands.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from windward.experiments.spec import MAX_TASKS  # missions per experiment
from windward.scenario import MAX_SEED  # the schema's bound on mission.seed

__all__ = ["EXIT_BAD_INPUT", "MAX_TASKS", "UsageError", "Progress", "TaskBar",
           "configure_logging", "load", "add_set", "add_engine_options", "engine_errors",
           "check_duration", "check_seed", "check_workers", "check_task_count",
           "check_experiment_budget",
           "add_budget", "budget_arg", "check_scheduler", "check_out_dir",
           "check_no_silent_override", "out_file", "writing_out", "parse_strategies",
           "seeds_arg"]

EXIT_BAD_INPUT = 2


class UsageError(Exception):
    """Bad command-line input: printed as one line, exit code 2."""


class Progress:
    """A tqdm bar on stderr when stderr is a terminal; otherwise quiet.

    :meth:`write` prints a line above the bar (or plainly on stderr without one).
    """

    def __init__(self, total: float, unit: str, desc: str | None = None, initial: float = 0):
        self.bar: Any = None
        if sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit=unit, desc=desc,
                            dynamic_ncols=True, leave=False, file=sys.stderr)

    @property
    def enabled(self) -> bool:
        """Whether a bar is shown."""
        return self.bar is not None

    def update(self, n: float = 1, **postfix: Any) -> None:
        """Advance by ``n``; ``postfix`` items are shown after the bar."""
        if self.bar is not None:
            self.bar.update(n)
            if postfix:
                self.bar.set_postfix(**postfix)

    def write(self, message: str) -> None:
        """A line on stderr that does not break the bar."""
        if self.bar is not None:
            self.bar.write(message, file=sys.stderr)
        else:
            print(message, file=sys.stderr)

    def close(self) -> None:
        """Remove the bar (idempotent)."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None


class TaskBar:
    """The progress of an experiment (``compare``, ``paper``, ``sweep``): tasks done / total
    with the ETA (a :class:`Progress` made at the first call, counting the tasks finished
    earlier), and one line per failed run. Pass it as the engine's ``progress`` callback."""

    def __init__(self, desc: str | None = None):
        self.desc = desc
        self.bar: Progress | None = None

    def __call__(self, p: Any) -> None:
        if self.bar is None:
            self.bar = Progress(p.total, "task", self.desc, initial=p.done)
        rec = p.record
        if rec is None:
            return
        if rec.get("error"):
            where = [rec["group"]] if rec.get("group") else []
            where += [f"{k}={v}" for k, v in (rec.get("params") or {}).items()]
            where += [f"strategy={rec['strategy']}", f"seed={rec['seed']}"]
            self.bar.write(f"run failed ({' '.join(where)}): {rec['error']}")
        self.bar.update(1, failed=p.failed)

    def close(self) -> None:
        """Remove the bar (idempotent)."""
        if self.bar is not None:
            self.bar.close()


def configure_logging(verbose: bool) -> None:
    """windward's messages at INFO with -v (else WARNING); other libraries' (Dask's
    chatty INFO lines) only from WARNING up, whatever levels they set themselves."""
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    floor = logging.INFO if verbose else logging.WARNING
    handler.addFilter(
        lambda r: r.levelno >= logging.WARNING
        or (r.levelno >= floor and r.name.startswith("windward"))
    )
    root = logging.getLogger()
    root.addHandler(handler)
    root.setLevel(logging.WARNING)
    logging.getLogger("windward").setLevel(floor)


def load(args: argparse.Namespace, extra: tuple[str, ...] = ()):
    """The scenario named by ``args.scenario`` with ``args.set`` overrides, then ``extra``
    overrides, checked against the budget scaled by ``args.budget`` (if the command has
    the option)."""
    from windward.budget import DEFAULT_BUDGET
    from windward.scenario import load_scenario

    budget = DEFAULT_BUDGET.scaled(getattr(args, "budget", 1.0) or 1.0)
    overrides = [*(getattr(args, "set", None) or ()), *extra]
    return load_scenario(args.scenario, overrides, budget=budget)


def add_set(p: argparse.ArgumentParser) -> None:
    """The repeatable ``--set KEY=VALUE`` scenario override."""
    p.add_argument(
        "--set", action="append", metavar="KEY=VALUE", default=[],
        help="override a scenario field by its dotted path, value parsed as YAML "
        "(repeatable), e.g. --set mission.duration_s=120 --set planning.disturbance_aware=false",
    )


def seeds_arg(text: str) -> tuple[int, ...]:
    """``--seeds`` in the one seeds syntax (:func:`windward.experiments.parse_seeds`)."""
    from windward.experiments import parse_seeds

    return parse_seeds(text, "--seeds")


def parse_strategies(text: str) -> list[str]:
    """``--strategies a,b``: known strategy names, at least one."""
    from windward.routing import STRATEGIES

    names = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in names if s not in STRATEGIES]
    if bad or not names:
        raise UsageError(
            f"--strategies: unknown strategy {', '.join(bad) or text!r} "
            f"(choose from {', '.join(STRATEGIES)})"
        )
    return names


MAX_DURATION_S = 1e7  # the schema's bound on mission.duration_s (about 116 days)
MAX_BUDGET_FACTOR = 1000.0


def max_workers() -> int:
    """The most worker processes a local run may start: 4 per core."""
    import os

    return 4 * (os.cpu_count() or 1)


def check_duration(value: float | None) -> None:
    """``--duration``: a finite number of seconds in (0, 1e7], or absent."""
    if value is not None and not (0 < value <= MAX_DURATION_S):
        raise UsageError(
            f"--duration: must be a number of seconds in (0, {MAX_DURATION_S:g}], got {value}")


def check_seed(value: int | None, flag: str = "--seed") -> None:
    """``--seed``: an integer in [0, 2**32 - 1] (numpy's SeedSequence takes no negative
    entropy; the schema's mission.seed and the sweeps' seeds have the same range)."""
    if value is not None and not 0 <= value <= MAX_SEED:
        raise UsageError(f"{flag}: must be an integer in [0, {MAX_SEED}], got {value}")


def check_workers(value: int | None) -> None:
    """``--workers``: in [1, 4 x the cores], or absent (more processes than that only
    thrash the machine)."""
    if value is not None and not 1 <= value <= max_workers():
        raise UsageError(f"--workers: must be in [1, {max_workers()}] (4 per core), "
                         f"got {value}")




def check_task_count(n_tasks: int) -> None:
    """At most :data:`MAX_TASKS` missions in an experiment."""
    if n_tasks > MAX_TASKS:
        raise UsageError(f"--seeds: {n_tasks} missions exceed the {MAX_TASKS} an experiment "
                         "may hold; split it")


def check_experiment_budget(scenarios, n_tasks: int, workers: int | None,
                            duration_s: float | None, scheduler: str | None = None) -> None:
    """An experiment fits before it starts: at most :data:`MAX_TASKS` missions, and the
    missions run at once on this machine (``workers``, default one per available core, at
    most ``n_tasks``) fit its memory, each as large as the largest of ``scenarios`` (one
    scenario or several). On a cluster (``scheduler``) its workers' memory is theirs."""
    from windward.budget import BudgetError, available_cores, check_experiment, estimate

    check_task_count(n_tasks)
    if scheduler is not None or n_tasks == 0:
        return
    if not isinstance(scenarios, (list, tuple)):
        scenarios = [scenarios]
    largest = max((estimate(s, duration_s) for s in scenarios), key=lambda e: e.memory_bytes)
    try:
        check_experiment(largest, min(workers or available_cores(), n_tasks))
    except BudgetError as exc:
        default = "" if workers else " (the default: one per available core)"
        raise UsageError(f"{exc}{default}") from None


def budget_arg(text: str) -> float:
    """``--budget FACTOR``: a number in (0, 1000] that scales the resource budget."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0 < value <= MAX_BUDGET_FACTOR:
        raise argparse.ArgumentTypeError(f"must be in (0, {MAX_BUDGET_FACTOR:g}], got {text}")
    return value


def add_budget(p: argparse.ArgumentParser) -> None:
    """The ``--budget FACTOR`` option: scales the memory and wall-time budget that
    validation checks a scenario against (see :mod:`windward.budget`)."""
    from windward.budget import DEFAULT_BUDGET

    p.add_argument(
        "--budget", type=budget_arg, default=1.0, metavar="FACTOR",
        help=f"scale the resource budget a scenario must fit (default 1: "
        f"{DEFAULT_BUDGET.memory_bytes / 2**30:g} GiB of memory and "
        f"{DEFAULT_BUDGET.wall_s / 3600:g} h of estimated wall time per mission)",
    )


def check_scheduler(address: str | None) -> str | None:
    """``--scheduler``: ``[tcp://]host:port`` (reachability is checked when connecting)."""
    from windward.experiments.engine import SchedulerError, check_scheduler_address

    if address is None:
        return None
    try:
        return check_scheduler_address(address)
    except SchedulerError as exc:
        raise UsageError(f"--scheduler: {exc.reason}") from None


def add_engine_options(p: argparse.ArgumentParser, default_out: str) -> None:
    """``--workers``, ``--scheduler``, ``--out``, ``--force``: the options every experiment
    command (``compare``, ``paper``, ``sweep``) shares."""
    p.add_argument(
        "--workers", metavar="N", type=int, default=None,
        help="worker processes of the local Dask cluster (default: one per available core; "
        "1: in this process); refused before anything is written when that many missions "
        "at once (at most one per task) would not fit this machine's memory",
    )
    p.add_argument(
        "--scheduler", metavar="ADDRESS", default=None,
        help="submit to an existing Dask scheduler, e.g. tcp://host:8786 (ignores --workers "
        "and its memory check: the cluster's workers have their own)",
    )
    p.add_argument(
        "--out", metavar="DIR", default=None,
        help=f"output directory; rerun with the same arguments and DIR to resume "
        f"(default {default_out})",
    )
    p.add_argument(
        "--force", action="store_true",
        help="DIR holds this command with other arguments: start over (its records are "
        "deleted) instead of refusing",
    )


@contextmanager
def engine_errors() -> Iterator[None]:
    """The engine's refusals as usage errors: ``--out: ...`` (busy, other arguments) and
    ``--scheduler: ...`` (unreachable)."""
    from windward.experiments import OutDirError, SchedulerError

    try:
        yield
    except OutDirError as exc:
        raise UsageError(f"--out: {exc.reason}") from None
    except SchedulerError as exc:
        raise UsageError(f"--scheduler: {exc.reason}") from None


def check_no_silent_override(overrides: Iterable[str], duration: float | None) -> None:
    """``--set`` keys that ``--duration`` / ``--seeds`` would replace in every run."""
    keys = {text.split("=", 1)[0].strip() for text in overrides}
    if "mission.seed" in keys:
        raise UsageError("--set: mission.seed is replaced by --seeds in every run (--seeds "
                         "wins); give the seeds with --seeds")
    if "mission.duration_s" in keys and duration is not None:
        raise UsageError("--set: mission.duration_s is replaced by --duration in every run "
                         "(--duration wins); give one of them")


def check_out_dir(path: Path) -> Path:
    """``--out DIR``: a directory that can become a new run directory."""
    from windward.io import RunDirError, check_target_dir

    try:
        return check_target_dir(path)
    except RunDirError as exc:
        raise UsageError(f"--out: {exc}") from None


def out_file(path: str | None, default: str) -> Path:
    """``--out FILE``: a file name whose parent can hold it."""
    out = Path(path or default)
    if out.exists() and out.is_dir():
        raise UsageError(f"--out: {out} is a directory; give a file name")
    if out.exists() and not out.is_file():
        raise UsageError(f"--out: {out} is not a regular file (a device or pipe); "
                         "give a file name")
    parent = out.parent if str(out.parent) else Path(".")
    if parent.exists() and not parent.is_dir():
        raise UsageError(f"--out: {parent} is not a directory")
    return out


@contextmanager
def writing_out(out: Path) -> Iterator[None]:
    """Writing the ``--out`` file ``out``: an OS error (a folder that cannot hold files,
    no permission, a full disk) is bad input, one line naming the file the user gave
    (not the temporary name it is written under), exit 2."""
    try:
        yield
    except OSError as exc:
        raise UsageError(f"--out: cannot write {out}: {exc.strerror or exc}") from None
