"""Running one sweep task on a worker: the mission, its warnings, its failure.

:func:`execute_task` is what a Dask worker calls. It never raises: a failure
becomes a task record with ``error`` set (the sweep goes on; a restarted sweep
retries it), and the warnings a run logs under ``windward`` are counted in the
record (the first messages kept) instead of filling the terminal.
:func:`run_one_mission` is the default runner: one real mission of the paper's
Sect. 3 loop (:func:`windward.sim.mission.run_mission`).
"""

from __future__ import annotations

import json
import logging
import shutil
import traceback
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from windward.experiments.tasks import RECORD_FORMAT, SweepTask
from windward.io import to_jsonable

if TYPE_CHECKING:
    from windward.scenario import Scenario

__all__ = ["Runner", "run_one_mission", "execute_task", "failed_record", "error_text"]

log = logging.getLogger(__name__)

MAX_KEPT_WARNINGS = 20
Runner = Callable[..., Mapping[str, Any]]


def run_one_mission(
    scenario: Scenario,
    strategy: str,
    seed: int,
    duration: float | None,
    run_dir: Path | None = None,
) -> dict[str, Any]:
    """The default sweep runner: one real mission; its summary.

    Parameters
    ----------
    scenario, strategy, seed, duration
        Passed to :func:`windward.sim.mission.run_mission`.
    run_dir
        If given, the run directory is saved there (``MissionResult.save``).

    Returns
    -------
    dict
        ``MissionResult.summary``.
    """
    from windward.sim.mission import run_mission

    result = run_mission(scenario, strategy=strategy, seed=seed, duration=duration)
    if run_dir is not None:
        result.save(run_dir)
    return dict(result.summary)


def failed_record(task: SweepTask, exc: BaseException) -> dict[str, Any]:
    """The record of a task that failed outside the runner (e.g. a killed worker)."""
    return {"format": RECORD_FORMAT, "task_id": task.task_id, "params": task.params,
            "strategy": task.strategy, "seed": task.seed, "summary": None,
            "error": error_text(exc)}


class _Collect(logging.Handler):
    """Keeps the warnings a run logs (they go into its record, not the worker's stderr)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.count = 0
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1
        if len(self.messages) < MAX_KEPT_WARNINGS:
            self.messages.append(f"{record.name}: {record.getMessage()}"[:500])


@contextmanager
def _collect_warnings() -> Iterator[_Collect]:
    # a sweep's terminal would otherwise fill with every run's warnings; one worker
    # thread per process (the default cluster) keeps the runs' messages apart
    logger = logging.getLogger("windward")
    handler, propagate = _Collect(), logger.propagate
    logger.addHandler(handler)
    logger.propagate = False
    try:
        yield handler
    finally:
        logger.removeHandler(handler)
        logger.propagate = propagate


def execute_task(task: SweepTask, runner: Runner, run_dir: str | None) -> dict[str, Any]:
    """Run one task on a worker; a failure becomes a record with ``error``.

    Warnings logged under ``windward`` during the run are counted in the record's
    ``warnings`` (the first few messages kept in ``warning_messages``).
    """
    with _collect_warnings() as collected:
        record = _execute_quietly(task, runner, run_dir)
    record["warnings"] = collected.count
    record["warning_messages"] = collected.messages
    return record


def _execute_quietly(task: SweepTask, runner: Runner, run_dir: str | None) -> dict[str, Any]:
    """The record of one run; any exception of the runner is caught into ``error``."""
    record: dict[str, Any] = {
        "format": RECORD_FORMAT,
        "task_id": task.task_id,
        "params": task.params,
        "strategy": task.strategy,
        "seed": task.seed,
        "summary": None,
        "error": None,
    }
    try:
        target = None
        if run_dir is not None:
            target = Path(run_dir)
            if target.exists():  # left by an earlier attempt whose record was lost
                shutil.rmtree(target)
        summary = runner(task.scenario, task.strategy, task.seed, task.duration, target)
        record["summary"] = to_jsonable(dict(summary), finite=False)
        json.dumps(record["summary"], allow_nan=True)  # fail here, not in the client
    except Exception as exc:  # noqa: BLE001 - any failure of one run is recorded
        log.info("task %s failed:\n%s", task.task_id, traceback.format_exc())
        record["summary"] = None
        record["error"] = error_text(exc)
    return record


def error_text(exc: BaseException) -> str:
    """``Type: message`` on one line, at most 2000 characters."""
    text = f"{type(exc).__name__}: {exc}".strip()
    return " ".join(text.split())[:2000]


