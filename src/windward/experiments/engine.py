"""The experiment engine: a list of tasks, run once each, resumable, on Dask or in-process.

An :class:`Experiment` is a list of tasks (resolved scenario, strategy, seed)
and the arguments that produced it. ``compare`` is one with no swept keys,
``paper`` a fixed list of compares, ``sweep`` the grid of a sweep file.
:func:`open_experiment` claims an output directory (one writer: ``.lock``,
:mod:`~windward.experiments.lock`) and checks that a directory being resumed
holds the same experiment (``experiment.json``; other arguments are refused
unless ``force`` starts over); :meth:`ExperimentDir.run` runs every task whose
record is missing or failed (in this process with one worker, else on a local
Dask cluster or an existing scheduler) and writes each record as it arrives.
Tables and figures are rebuilt from the records by the callers
(:mod:`~windward.experiments.driver`, :mod:`~windward.experiments.compare`,
:mod:`~windward.experiments.paper`).
"""

from __future__ import annotations

import contextlib
import json
import logging
import re
import shutil
import signal
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from windward.budget import available_cores
from windward.experiments.execute import Runner, execute_task, failed_record, run_one_mission
from windward.experiments.lock import LOCK_NAME, OutDirError, acquire, release
from windward.experiments.records import read_records, write_record
from windward.experiments.tasks import RECORD_FORMAT, SweepTask, canonical
from windward.io import write_atomic

__all__ = ["Experiment", "ExperimentDir", "EngineProgress", "SchedulerError", "open_experiment",
           "check_scheduler_address", "CONNECT_TIMEOUT_S", "MANIFEST"]

log = logging.getLogger(__name__)

MANIFEST = "experiment.json"
CONNECT_TIMEOUT_S = 5.0
_ADDRESS = re.compile(r"(?:(tcp|tls|ucx|ws|wss)://)?([A-Za-z0-9_.-]+|\[[0-9A-Fa-f:.]+\]):(\d{1,5})")


class SchedulerError(ConnectionError):
    """A Dask scheduler address that is malformed or cannot be reached
    (message ``scheduler: ...``; ``reason`` without the prefix)."""

    def __init__(self, reason: str):
        super().__init__(f"scheduler: {reason}")
        self.reason = reason


@dataclass(frozen=True)
class Experiment:
    """Tasks and the arguments that made them.

    Attributes
    ----------
    kind
        ``compare``, ``paper`` or ``sweep``.
    name
        A label for logs.
    tasks
        In report order; ids distinct.
    config
        JSON-ready arguments (scenario, strategies, seeds, duration, ...): a
        directory holding another config is not resumed.
    outputs
        Files and folders of the reports, removed when ``force`` starts over.
    """

    kind: str
    name: str
    tasks: Sequence[SweepTask]
    config: Mapping[str, Any]
    outputs: tuple[str, ...] = ()


@dataclass(frozen=True)
class EngineProgress:
    """Passed to the ``progress`` callback at start and after every finished task.

    ``done`` counts finished tasks (from earlier attempts included), ``skipped``
    the ones found finished at start, ``failed`` the failures of this attempt;
    ``record`` is the task record just finished (None for the initial call).
    """

    done: int
    total: int
    skipped: int
    failed: int
    record: Mapping[str, Any] | None = None


def _first_difference(a: Any, b: Any, path: str = "") -> str | None:
    """The dotted path of the first place two JSON values differ, None if equal."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in [*a, *(k for k in b if k not in a)]:
            if k not in a or k not in b:
                return f"{path}{k}"
            d = _first_difference(a[k], b[k], f"{path}{k}.")
            if d is not None:
                return d
        return None
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            d = _first_difference(x, y, f"{path}{i}.")
            if d is not None:
                return d
        return None
    return None if canonical(a) == canonical(b) else path.rstrip(".") or "(all)"


def _lookup(data: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        if isinstance(data, dict) and part in data:
            data = data[part]
        elif isinstance(data, list) and part.isdigit() and int(part) < len(data):
            data = data[int(part)]
        else:
            return "(absent)"
    return data


@dataclass
class ExperimentDir:
    """An output directory claimed by :func:`open_experiment` (lock held)."""

    out: Path
    experiment: Experiment
    records: dict[str, dict[str, Any]] = field(default_factory=dict)
    n_ran: int = 0
    n_skipped: int = 0

    def run(
        self,
        workers: int | None = None,
        scheduler: str | None = None,
        keep_runs: bool = False,
        progress: Callable[[EngineProgress], None] | None = None,
        runner: Runner | None = None,
        rebuild: Callable[[dict[str, dict[str, Any]]], Any] | None = None,
        rebuild_every_s: float = 30.0,
        connect_timeout_s: float = CONNECT_TIMEOUT_S,
    ) -> dict[str, dict[str, Any]]:
        """Run every task without a successful record; return all records by task id.

        Parameters
        ----------
        workers
            Processes of the local Dask cluster (default: one per available core,
            at most one per task); 1 runs the tasks in this process. Ignored with
            ``scheduler``.
        scheduler
            Address of an existing Dask scheduler (``tcp://host:8786``).
        keep_runs
            Also save each run's directory to ``out/runs/<task_id>/``; a task
            counts as finished only when its run directory exists too.
        progress
            Called with an :class:`EngineProgress` at start and after every task.
        runner
            ``runner(scenario, strategy, seed, duration, run_dir)``; default
            :func:`~windward.experiments.execute.run_one_mission` (the real mission).
        rebuild
            Called with the records at most every ``rebuild_every_s`` seconds while
            running and once at the end (also after Ctrl-C): the caller's table.
        connect_timeout_s
            How long to try reaching ``scheduler`` (s).

        Raises
        ------
        SchedulerError
            An unreachable scheduler (nothing was run).
        KeyboardInterrupt
            Re-raised after the finished tasks are saved and ``rebuild`` called.
        """
        tasks = list(self.experiment.tasks)
        pending = self._pending(keep_runs)
        self.n_skipped = len(tasks) - len(pending)
        log.info("%s %s: %d tasks, %d finished earlier, %d to run", self.experiment.kind,
                 self.experiment.name, len(tasks), self.n_skipped, len(pending))
        if progress:
            progress(EngineProgress(self.n_skipped, len(tasks), self.n_skipped, 0))
        failed = 0
        last = time.monotonic()

        def arrived(task: SweepTask, rec: dict[str, Any], series: Mapping[str, Any]) -> None:
            nonlocal failed, last
            rec = self.records[task.task_id] = write_record(self.out, rec, series)
            self.n_ran += 1
            failed += rec["error"] is not None
            if progress:
                progress(EngineProgress(self.n_skipped + self.n_ran, len(tasks),
                                        self.n_skipped, failed, rec))
            if rebuild and time.monotonic() - last >= rebuild_every_s:
                rebuild(self.records)
                last = time.monotonic()

        runner = run_one_mission if runner is None else runner
        run_dir = (lambda t: str(self.out / "runs" / t.task_id)) if keep_runs else (
            lambda t: None)
        try:
            if pending and scheduler is None and min(workers or available_cores(),
                                                     len(pending)) == 1:
                for task in pending:
                    arrived(task, *execute_task(task, runner, run_dir(task)))
            elif pending:
                _run_on_dask(pending, runner, run_dir, workers, scheduler, connect_timeout_s,
                             arrived)
        finally:
            if rebuild:
                rebuild(self.records)
        return self.records


    def _pending(self, keep_runs: bool) -> list[SweepTask]:
        """Read the records; the tasks without a successful one (or without their run
        directory, with ``keep_runs``), in task order."""
        for tmp in (self.out / "tasks").glob(".*.tmp*"):  # of a writer killed mid-write
            tmp.unlink(missing_ok=True)
        self.records = read_records(self.out, self.experiment.tasks)
        if keep_runs:
            (self.out / "runs").mkdir(exist_ok=True)

        def finished(task: SweepTask) -> bool:
            rec = self.records.get(task.task_id)
            if rec is None or rec.get("error") is not None:
                return False  # failed tasks are retried
            return not keep_runs or (self.out / "runs" / task.task_id).is_dir()

        return [t for t in self.experiment.tasks if not finished(t)]


def check_scheduler_address(address: str) -> str:
    """``address`` if it looks like ``[tcp://]host:port`` (also tls, ucx, ws, wss).

    Raises
    ------
    SchedulerError
        Not such an address.
    """
    m = _ADDRESS.fullmatch(address.strip())
    if not m or not 0 < int(m[3]) < 65536:
        raise SchedulerError(f"{address!r} is not a scheduler address such as "
                             "tcp://host:8786")
    return address.strip()


@contextmanager
def _dask_client(workers: int | None, scheduler: str | None, n_tasks: int,
                 timeout_s: float) -> Iterator[Any]:
    """A client of ``scheduler``, or of a local cluster of ``workers`` processes."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=f"{timeout_s}s")
        except (OSError, TimeoutError, ValueError) as exc:
            reason = " ".join(str(exc).split())[:300]
            raise SchedulerError(f"cannot connect to {scheduler} within {timeout_s:g} s "
                                 f"({type(exc).__name__}: {reason})") from None
        with client:
            n = len(client.scheduler_info().get("workers", {}))
            log.info("submitting to %s (%d workers now)", scheduler, n)
            if n == 0:
                log.warning("the scheduler %s has no workers yet; tasks wait for some", scheduler)
            yield client
        return
    n = min(workers or available_cores(), n_tasks)
    # Ctrl-C in a terminal signals the whole process group. The worker processes
    # ignore SIGINT (inherited at spawn) so that only this process handles it: it
    # saves what has finished and closes the cluster, instead of every worker
    # dying with a traceback while tasks are in flight.
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if in_main else None
    try:
        # ":0": a free port for the dashboard, so concurrent runs do not fight over 8787
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.WARNING)
    finally:
        if in_main:
            signal.signal(signal.SIGINT, previous)
    with cluster, Client(cluster) as client:
        log.info("local Dask cluster with %d worker processes: %s", n, client.dashboard_link)
        yield client


def _run_on_dask(
    pending: list[SweepTask],
    runner: Runner,
    run_dir: Callable[[SweepTask], str | None],
    workers: int | None,
    scheduler: str | None,
    timeout_s: float,
    arrived: Callable[[SweepTask, dict[str, Any], Mapping[str, Any]], None],
) -> None:
    """Submit ``pending``; hand each result to ``arrived`` as it comes back."""
    from distributed import as_completed

    nonce = uuid.uuid4().hex[:8]
    with _dask_client(workers, scheduler, len(pending), timeout_s) as client:
        futures = [client.submit(execute_task, t, runner, run_dir(t),
                                 key=f"windward-{t.task_id}-{nonce}", pure=False)
                   for t in pending]
        by_key = {f.key: t for f, t in zip(futures, pending, strict=True)}
        waiting = dict.fromkeys(futures)
        try:
            for future in as_completed(futures):
                task = by_key[future.key]
                try:
                    rec, series = future.result()
                except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: record it
                    rec, series = failed_record(task, exc), {}
                del waiting[future]
                future.release()
                arrived(task, rec, series)
        except BaseException:
            # Ctrl-C: cancel what is still queued before the cluster closes, so its
            # shutdown does not race the running tasks
            with contextlib.suppress(Exception):
                client.cancel(list(waiting), force=True)
            raise


def _manifest(experiment: Experiment) -> dict[str, Any]:
    return {"format": RECORD_FORMAT, "kind": experiment.kind, "config": experiment.config}


def _check_manifest(out: Path, experiment: Experiment, force: bool) -> bool:
    """Whether ``out`` holds an earlier attempt to clear; raise if it may not be used."""
    path = out / MANIFEST
    others = [p.name for p in out.iterdir() if not p.name.startswith(LOCK_NAME)]
    if not path.is_file():
        if others:
            raise OutDirError(f"{out} is not empty and holds no {MANIFEST} of an earlier "
                              "compare, paper or sweep; refusing to write into it")
        return False
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise OutDirError(f"cannot read {path}: {exc}") from None
    new = json.loads(json.dumps(_manifest(experiment), allow_nan=True))
    where = _first_difference(old, new)
    if where is None:
        return False
    if force:
        log.warning("--force: starting %s over (it held other arguments: %s)", out, where)
        return True
    what = old.get("kind", "?") if where == "kind" else where.removeprefix("config.")
    raise OutDirError(
        f"{out} holds a {old.get('kind', '?')} with other arguments ({what}: "
        f"{_lookup(old, where)!r:.80} there, {_lookup(new, where)!r:.80} now); rerun with the "
        "same arguments to resume, or add --force to start over")


def _clear(out: Path, experiment: Experiment) -> None:
    """Remove the records and reports of an earlier attempt (only windward's own files)."""
    for name in ("tasks", "runs", "results.parquet", MANIFEST, *experiment.outputs):
        p = out / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        elif p.exists() or p.is_symlink():
            p.unlink()


@contextmanager
def open_experiment(
    out_dir: str | Path, experiment: Experiment, force: bool = False
) -> Iterator[ExperimentDir]:
    """Claim ``out_dir`` for ``experiment``: created if needed, locked, checked.

    Parameters
    ----------
    out_dir
        Output directory: new, empty, or holding the same experiment (resumed).
    experiment
        What will run there.
    force
        Start over if ``out_dir`` holds the experiment with other arguments: its
        records and reports are removed first.

    Raises
    ------
    OutDirBusy
        Another live process writes ``out_dir`` (message names it).
    OutDirError
        ``out_dir`` is a file, a foreign non-empty directory, holds other
        arguments (without ``force``), or cannot be written.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OutDirError(f"{out} exists and is not a directory")
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutDirError(f"cannot create {out}: {exc.strerror or exc}") from None
    try:
        lock = acquire(out, " ".join(sys.argv[:1] + sys.argv[1:6])[:200])
    except OutDirError:
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise
    try:
        try:
            if _check_manifest(out, experiment, force):
                _clear(out, experiment)
            (out / "tasks").mkdir(exist_ok=True)
            write_atomic(out / MANIFEST, json.dumps(_manifest(experiment), indent=1,
                                                    allow_nan=True))
        except OSError as exc:
            raise OutDirError(f"cannot write to {out}: {exc.strerror or exc}") from None
        yield ExperimentDir(out, experiment)
    except BaseException:
        # a directory this call created and no task wrote into (bad scheduler, Ctrl-C
        # at once) is removed: the failed attempt leaves nothing behind
        if created and not any((out / "tasks").glob("*.json")):
            release(lock)
            shutil.rmtree(out, ignore_errors=True)
        raise
    finally:
        release(lock)
