"""The run directory of one mission, records first, pictures after, in parallel when it can.

:func:`write_run_dir` builds the directory atomically (:func:`windward.io.atomic_run_dir`):
first the records a user cannot lose (``scenario.yaml``, ``summary.json``,
``timeseries.parquet``, ``events.json``), then the outputs drawn from them, one task per
file: the paper's Figs. 5-10 (:data:`windward.figures.mission.MISSION_FIGURES`),
``replay.gif``, ``log.mcap`` and ``replay.html``. The outputs are independent of each
other, so with more than one core available (``os.sched_getaffinity``) they are written by
forked worker processes (each inherits the result and the imported modules, nothing is
pickled but the file names); on one core, in a pinned benchmark or where ``fork`` is
missing, they are written one after the other in this process. The files are the same
either way. ``timings`` collects the wall and CPU seconds of each file
(``benchmarks/mission.py --outputs`` prints them). A *result* is duck-typed
(``windward.sim.mission.MissionResult``).
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

from windward import io

__all__ = ["write_run_dir", "output_names", "available_cores", "MAX_WORKERS"]

MAX_WORKERS = 4  # more processes than this only pay their start-up (9 outputs, 3 heavy)
_JOB: dict = {}  # the result and directory a forked worker writes from (set before forking)


def available_cores() -> int:
    """The cores this process may run on (its affinity where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _write_figure(name: str) -> Callable:
    def write(result, d: Path) -> None:
        from windward.figures import mission as mission_figures

        mission_figures.write_mission_figure(result, name, d / "figures")

    return write


def _write_gif(result, d: Path) -> None:
    from windward.figures import mission as mission_figures

    mission_figures.replay_gif(result, d / "replay.gif")


def _write_mcap(result, d: Path) -> None:
    from windward.export.mcap import write_mcap

    write_mcap(result, d / "log.mcap")


def _write_html(result, d: Path) -> None:
    from windward.export.html import write_replay_html

    write_replay_html(result, d / "replay.html")


def _records(result) -> list[tuple[str, Callable]]:
    return [
        ("scenario.yaml", lambda r, d: (d / "scenario.yaml").write_text(
            r.scenario.to_yaml(), encoding="utf-8")),
        ("summary.json", lambda r, d: io.write_json(d / "summary.json", r.summary)),
        ("timeseries.parquet", lambda r, d: io.write_parquet(d / "timeseries.parquet",
                                                             r.timeseries_columns())),
        ("events.json", lambda r, d: io.write_json(d / "events.json",
                                                   [asdict(e) for e in r.events])),
    ]


def _outputs(figures: bool, replay: bool, log: bool) -> list[tuple[str, Callable]]:
    """The output tasks, the costliest first (so that parallel workers finish together)."""
    from windward.figures.mission import MISSION_FIGURES

    tasks = []
    if replay:
        tasks.append(("replay.gif", _write_gif))
    if figures:
        costly = ("fig7_snapshots.png", "fig6_environment.png", "fig5_planning_step.png")
        names = [*costly, *(n for n, _ in MISSION_FIGURES if n not in costly)]
        tasks += [(f"figures/{n}", _write_figure(n)) for n in names]
    if log:
        tasks[1:1] = [("log.mcap", _write_mcap)]
        tasks.append(("replay.html", _write_html))
    return tasks


def output_names(figures: bool = True, replay: bool = True, log: bool = True) -> list[str]:
    """The files :func:`write_run_dir` writes, records first (paths in the directory)."""
    return [n for n, _ in _records(None) + _outputs(figures, replay, log)]


def _timed(name: str, write: Callable, result, d: Path) -> tuple[str, float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    write(result, d)
    return name, time.perf_counter() - w0, time.process_time() - c0


def _run_forked(name: str) -> tuple[str, float, float]:
    """In a forked worker: the task ``name`` on the result of :data:`_JOB`."""
    return _timed(name, _JOB["tasks"][name], _JOB["result"], _JOB["dir"])


def _parallel(result, d: Path, tasks, workers: int) -> list[tuple[str, float, float]]:
    from concurrent.futures import ProcessPoolExecutor

    # import the drawing libraries once here, so that every worker inherits them
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401

    import windward.export.html  # noqa: F401
    import windward.export.mcap  # noqa: F401
    import windward.figures.mission  # noqa: F401

    (d / "figures").mkdir(exist_ok=True)
    _JOB.update(result=result, dir=d, tasks=dict(tasks))
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"))
    try:
        futures = [pool.submit(_run_forked, name) for name, _ in tasks]
        return [f.result() for f in futures]
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        _JOB.clear()


def write_run_dir(result, directory: str | Path, *, figures: bool = True, replay: bool = True,
                  log: bool = True, workers: int | None = None,
                  timings: dict | None = None) -> Path:
    """Write the run directory of ``result`` atomically; returns its path.

    Parameters
    ----------
    result : windward.sim.mission.MissionResult
        Duck-typed: scenario, summary, events, timeseries_columns(), and what the
        figures and exporters read.
    directory : str or Path
        The run directory (must not exist, or be empty).
    figures, replay, log : bool
        Write ``figures/`` (Figs. 5-10), ``replay.gif``, ``log.mcap`` and ``replay.html``.
    workers : int, optional
        Processes writing the outputs; default the available cores (at most
        :data:`MAX_WORKERS`). 1 writes them in this process.
    timings : dict, optional
        Filled with ``{file: (wall s, CPU s)}`` in the order written.

    Raises
    ------
    windward.io.RunDirError
        If ``directory`` exists and is not empty, or cannot be created.
    """
    outputs = _outputs(figures, replay, log)
    n = min(available_cores() if workers is None else workers, MAX_WORKERS, len(outputs))
    forked = n > 1 and "fork" in multiprocessing.get_all_start_methods()
    with io.atomic_run_dir(directory) as tmp:
        done = [_timed(name, write, result, tmp) for name, write in _records(result)]
        if forked:
            done += _parallel(result, tmp, outputs, n)
        else:
            done += [_timed(name, write, result, tmp) for name, write in outputs]
    if timings is not None:
        timings.update({name: (wall, cpu) for name, wall, cpu in done})
    return Path(directory)
