"""The run directory of one mission, records first, pictures after, in parallel when it can.

:func:`write_run_dir` first puts the records a user cannot lose in place, atomically
(``scenario.yaml``, ``summary.json``, ``timeseries.parquet``, ``events.json``:
:func:`windward.io.atomic_run_dir`), then adds the outputs drawn from them, one task and
one atomically written file each (a failure or Ctrl-C leaves the records): the paper's
Figs. 5-10 (:data:`windward.figures.mission.MISSION_FIGURES`), ``replay.gif``,
``log.mcap`` and ``replay.html``. The outputs are independent of each other, so with
``workers`` > 1 (``windward run``: the cores available) they are written by forked
worker processes (each inherits the result and the imported modules, nothing is
pickled but the file names); on one core, in a pinned benchmark or where ``fork`` is
missing, they are written one after the other in this process. The files are the same
either way. :class:`OutputWorkers` starts the workers with the mission instead
(``windward run`` does): they import the libraries, draw Fig. 6, and build and draw Fig. 7
and the GIF's canvas once without their data while it runs; the same workers fill them
after it (the same pixels).
``timings`` collects the wall and CPU seconds of each file (``benchmarks/mission.py
--outputs`` prints them). A *result* is duck-typed (``windward.sim.mission.MissionResult``).
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

from windward import io

__all__ = ["write_run_dir", "OutputWorkers", "OutputsError", "INCOMPLETE", "output_names",
           "available_cores", "MAX_WORKERS"]

MAX_WORKERS = 4  # more processes than this only pay their start-up (9 outputs, 3 heavy)
_JOB: dict = {}  # the result and directory a forked worker writes from (set before forking)


#: Present in a run directory while (or because) some of its outputs are missing.
INCOMPLETE = "OUTPUTS_INCOMPLETE.txt"


def _mark_incomplete(d: Path, outputs, exc: BaseException | None) -> None:
    """Write :data:`INCOMPLETE` in ``d``: the outputs not there yet and, after ``exc``,
    why (best effort: a directory that cannot take it keeps its records anyway)."""
    missing = [name for name, _ in outputs if not (d / name).is_file()]
    why = ("being written" if exc is None else
           f"not written: {type(exc).__name__}: {exc}".rstrip(": "))
    text = (f"The outputs of this run are {why}.\nThe records (scenario.yaml, summary.json, "
            "timeseries.parquet, events.json) are complete.\nMissing:\n"
            + "".join(f"  {name}\n" for name in missing))
    try:
        io.write_atomic(d / INCOMPLETE, text.encode("utf-8"))
    except OSError:
        pass


class OutputsError(Exception):
    """An output of a run directory failed after its records were written (they are kept
    in ``path``; ``cause`` is the output's own exception)."""

    def __init__(self, path: Path, cause: BaseException):
        super().__init__(f"the records are in {path}, but an output failed: "
                         f"{type(cause).__name__}: {cause}")
        self.path, self.cause = path, cause


def available_cores() -> int:
    """The cores this process may run on (its affinity where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def _write_figure(name: str, canvas=None) -> Callable:
    """The writer of the figure ``name`` (``canvas``: drawn ahead, filled here)."""
    def write(result, d: Path) -> None:
        from windward.figures import mission as mission_figures

        mission_figures.write_mission_figure(result, name, d / "figures", canvas)

    return write


def _write_gif(result, d: Path, canvas=None) -> None:
    from windward.figures import mission as mission_figures

    mission_figures.replay_gif(result, d / "replay.gif", canvas=canvas)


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


# the outputs by their CPU time on the 600 s paper mission (warm: fig7 0.50 s, fig6 0.41,
# replay.gif 0.39, log.mcap 0.27, fig5 0.17, fig9 0.13, fig10 0.11, fig8 0.08, replay.html
# 0.01), so that workers taking the next task as they get free (longest first) finish
# together
_BY_COST = ("figures/fig7_snapshots.png", "figures/fig6_environment.png", "replay.gif",
            "log.mcap", "figures/fig5_planning_step.png", "figures/fig9_uncertainty.png",
            "figures/fig10_separation.png", "figures/fig8_edge_cost_error.png",
            "replay.html")


def _outputs(figures: bool, replay: bool, log: bool) -> list[tuple[str, Callable]]:
    """The output tasks, the costliest first (so that parallel workers finish together).

    Named without importing matplotlib (:data:`windward.figures.MISSION_FIGURE_FILES`):
    the process handing them to workers never draws."""
    from windward.figures import MISSION_FIGURE_FILES

    tasks = {}
    if replay:
        tasks["replay.gif"] = _write_gif
    if figures:
        tasks.update({f"figures/{n}": _write_figure(n) for n in MISSION_FIGURE_FILES})
    if log:
        tasks.update({"log.mcap": _write_mcap, "replay.html": _write_html})
    rank = {name: k for k, name in enumerate(_BY_COST)}
    return sorted(tasks.items(), key=lambda kv: rank.get(kv[0], -1))


def _task(name: str) -> Callable:
    """The writer of the output ``name`` (in a worker, which is handed names only)."""
    return dict(_outputs(True, True, True))[name]


def output_names(figures: bool = True, replay: bool = True, log: bool = True) -> list[str]:
    """The files :func:`write_run_dir` writes, records first (paths in the directory)."""
    return [n for n, _ in _records(None) + _outputs(figures, replay, log)]


def _timed(name: str, write: Callable, result, d: Path) -> tuple[str, float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    write(result, d)
    return name, time.perf_counter() - w0, time.process_time() - c0


def _run_forked(name: str) -> tuple[str, float, float]:
    """In a forked worker: the task ``name`` on the result of :data:`_JOB`."""
    return _timed(name, _task(name), _JOB["result"], _JOB["dir"])


def _parallel(result, d: Path, tasks, workers: int) -> list[tuple[str, float, float]]:
    from concurrent.futures import ProcessPoolExecutor

    _import_writers()  # once here, so that every worker inherits them
    (d / "figures").mkdir(exist_ok=True)
    _JOB.update(result=result, dir=d)
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"),
                               initializer=_ignore_interrupt)
    try:
        futures = [pool.submit(_run_forked, name) for name, _ in tasks]
        return [f.result() for f in futures]
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        _JOB.clear()


_EARLY = ("figures/fig6_environment.png",)  # drawn from what a mission knows before it runs
_CACHED: dict = {}  # in a worker: the last result unpickled, by its payload's identity
_AHEAD_WRITERS: dict = {}  # in a worker: the writers of the outputs it drew ahead, by name


def _snapshots_ahead(early) -> Callable:
    from windward.figures.mission import SnapshotsCanvas

    canvas = SnapshotsCanvas(early.scenario, early.grid, rehearsed=True)
    return _write_figure("fig7_snapshots.png", canvas)


def _gif_ahead(early) -> Callable:
    from windward.figures.replay import DPI, ReplayCanvas

    canvas = ReplayCanvas(early.scenario, early.grid, early.truth_cost_map, DPI, rehearsed=True)
    return lambda result, d: _write_gif(result, d, canvas)


# the outputs whose figure is built and drawn once from what a mission knows before it
# runs, then filled with the result after it by the same worker (the same pixels): the
# writer of each, made from the mission's early parts
_AHEAD = {"figures/fig7_snapshots.png": _snapshots_ahead, "replay.gif": _gif_ahead}


def _import_writers() -> None:
    """Import the drawing libraries and the exporters the outputs are written with."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401

    import windward.export.html  # noqa: F401
    import windward.export.mcap  # noqa: F401
    import windward.figures.mission  # noqa: F401


def _ignore_interrupt() -> None:
    """A worker leaves Ctrl-C to its parent, which cancels the pending outputs and waits
    for the running ones (each under a second); the records stay."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _init_worker(cores) -> None:
    """A worker's start: its cores, the drawing libraries imported, the fonts loaded, the
    compiled spline evaluation loaded (the plans' lines in log.mcap, replay.html and Fig. 5:
    0.17 s from numba's cache on first use, which a worker forked before the mission's
    first plan would otherwise pay after it)."""
    import io as _io

    _ignore_interrupt()
    if cores and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, cores)
    _import_writers()
    from windward.figures.base import subplots
    from windward.planning.trajectory import Trajectory

    Trajectory([0.0, 1.0], [[0.0, 0.0], [1.0, 0.0]]).position([0.5])

    fig, ax = subplots(figsize=(1, 1))
    ax.set_title(r"$\Sigma_D$ 0.5")
    fig.savefig(_io.BytesIO(), format="png")


def _draw_early(name: str, early) -> tuple[bytes, float, float]:
    """In a worker: the figure ``name`` drawn from ``early`` (no result yet), as bytes."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        _, wall, cpu = _timed(name, _task(name), early, Path(tmp))
        return (Path(tmp) / name).read_bytes(), wall, cpu


def _draw_ahead(name: str, early) -> None:
    """In a worker: the output ``name`` of :data:`_AHEAD` built and drawn once from
    ``early``, its writer kept for :func:`_run_pickled`."""
    _AHEAD_WRITERS[name] = _AHEAD[name](early)


def _ready() -> None:
    """A task that only makes a worker start (and run its initializer) now."""


def _run_pickled(name: str, token: str, payload: bytes, d: Path) -> tuple[str, float, float]:
    """In a worker: the task ``name`` on the pickled result (unpickled once per worker),
    from what this worker drew ahead for it, if anything (:func:`_draw_ahead`)."""
    import pickle

    if _CACHED.get("token") != token:
        _CACHED.update(token=token, result=pickle.loads(payload))
    write = _AHEAD_WRITERS.pop(name, None) or _task(name)
    return _timed(name, write, _CACHED["result"], d)


class OutputWorkers:
    """Processes that write a run directory's outputs, started before its mission runs.

    :meth:`start` forks them when more than one core is available, one single-process
    pool each (so that a task can go to the worker holding what it needs); while the
    mission runs they import the drawing libraries, load the fonts, draw Fig. 6 (the
    truth, its cost map and navigation graph: all known before the first step) and build
    and draw Fig. 7 and the GIF's canvas once without their data (:data:`_AHEAD`), on
    the cores the mission leaves idle. :meth:`write` then hands them the result (pickled:
    about 1 MB and 10 ms for the paper mission): a worker holding a canvas fills it
    first, and the other outputs go to the workers as they get free, longest first.
    Close them (or use ``with``) when done.
    """

    def __init__(self, pools: list, early: dict, ahead: dict):
        self.pools, self.early, self.ahead = pools, early, ahead
        self.n = len(pools)  # the number of processes

    @classmethod
    def start(cls, mission, workers: int | None = None, cores=None) -> OutputWorkers | None:
        """Workers for the run directory of ``mission`` (scenario, grid, truth_cost_map,
        truth_target_edges); None on one core or without ``fork``. ``cores``: the cores
        they run on (default: inherited)."""
        from concurrent.futures import ProcessPoolExecutor
        from types import SimpleNamespace

        n = min(available_cores() if workers is None else workers, MAX_WORKERS)
        if n < 2 or "fork" not in multiprocessing.get_all_start_methods():
            return None
        pools = [ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork"),
                                     initializer=_init_worker, initargs=(cores,))
                 for _ in range(n)]
        early = SimpleNamespace(scenario=mission.scenario, grid=mission.grid,
                                truth_cost_map=mission.truth_cost_map,
                                truth_target_edges=mission.truth_target_edges)
        # the jobs of the flight round robin, the outputs drawn ahead first (each on its
        # own worker while there are workers: they fill them first after the mission);
        # every worker starts now
        jobs = [(_draw_ahead, name) for name in _AHEAD] + [(_draw_early, name)
                                                             for name in _EARLY]
        worker = {name: k % n for k, (_, name) in enumerate(jobs)}
        futures = {name: pools[worker[name]].submit(job, name, early) for job, name in jobs}
        for pool in pools[len(jobs):]:
            pool.submit(_ready)
        return cls(pools, {name: futures[name] for name in _EARLY},
                   {name: worker[name] for name in _AHEAD})

    def write(self, result, d: Path, outputs) -> list[tuple[str, float, float]]:
        """Write ``outputs`` of ``result`` into ``d``; (name, wall s, CPU s) of each."""
        import pickle
        import uuid
        from concurrent.futures import FIRST_COMPLETED, wait

        (d / "figures").mkdir(exist_ok=True)
        payload, token = pickle.dumps(result, protocol=5), uuid.uuid4().hex
        todo = [name for name, _ in outputs if name not in self.early]
        own = {k: [name for name in todo if self.ahead.get(name) == k] for k in range(self.n)}
        shared = [name for name in todo if name not in self.ahead]
        running: dict = {}  # future -> (output, worker)

        def submit(k: int) -> None:  # worker k's next task: its own first, then longest
            queue = own[k] or shared
            if queue:
                name = queue.pop(0)
                running[self.pools[k].submit(_run_pickled, name, token, payload, d)] = (name, k)

        done = {}
        try:
            for k in range(self.n):
                submit(k)
            for name, _ in outputs:
                if name in self.early:
                    data, wall, cpu = self.early[name].result()
                    io.write_atomic(d / name, data)
                    done[name] = (name, wall, cpu)
            while running:
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for f in finished:
                    name, k = running.pop(f)
                    done[name] = f.result()
                    submit(k)
        except BaseException:
            # a failure or Ctrl-C: nothing more is handed out and the running outputs
            # (each under a second) finish before the caller goes on
            wait(running)
            raise
        return [done[name] for name, _ in outputs]

    def close(self) -> None:
        """Stop the workers (pending tasks cancelled)."""
        for pool in self.pools:
            pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> OutputWorkers:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_run_dir(result, directory: str | Path, *, figures: bool = True, replay: bool = True,
                  log: bool = True, workers: int | None = None,
                  timings: dict | None = None) -> Path:
    """Write the run directory of ``result``, records first; returns its path.

    The records (``scenario.yaml``, ``summary.json``, ``timeseries.parquet``,
    ``events.json``) appear at once (:func:`windward.io.atomic_run_dir`) with
    :data:`INCOMPLETE`, which lists the outputs to come; they are then added one whole file
    at a time and the list removed at the end. A failure or an interrupt while drawing them
    never takes the records with it, and the list stays, saying what is missing and why.

    Parameters
    ----------
    result : windward.sim.mission.MissionResult
        Duck-typed: scenario, summary, events, timeseries_columns(), and what the
        figures and exporters read.
    directory : str or Path
        The run directory (must not exist, or be empty).
    figures, replay, log : bool
        Write ``figures/`` (Figs. 5-10), ``replay.gif``, ``log.mcap`` and ``replay.html``.
    workers : int or OutputWorkers, optional
        Processes writing the outputs, forked now (at most :data:`MAX_WORKERS`; default
        1: this process, which is safe in a threaded caller). Or workers started with
        the mission (:meth:`OutputWorkers.start`).
    timings : dict, optional
        Filled with ``{file: (wall s, CPU s)}`` in the order written.

    Raises
    ------
    windward.io.RunDirError
        If ``directory`` exists and is not empty, or cannot be created (nothing written).
    OutputsError
        If an output failed after the records were written (they are kept).
    """
    outputs = _outputs(figures, replay, log)
    started = workers if isinstance(workers, OutputWorkers) else None
    n = 1 if started else min(1 if workers is None else workers, MAX_WORKERS, len(outputs))
    forked = n > 1 and "fork" in multiprocessing.get_all_start_methods()
    with io.atomic_run_dir(directory) as tmp:
        done = [_timed(name, write, result, tmp) for name, write in _records(result)]
        if outputs:  # the directory appears with its records and says what is to come
            _mark_incomplete(tmp, outputs, None)
    # the records are in place: whatever happens to the outputs from here on (a failure,
    # Ctrl-C) leaves them, and every output file is written atomically (whole or absent)
    path = Path(directory)
    try:
        if started is not None:
            done += started.write(result, path, outputs)
        elif forked:
            done += _parallel(result, path, outputs, n)
        else:
            done += [_timed(name, write, result, path) for name, write in outputs]
    except BaseException as exc:
        _mark_incomplete(path, outputs, exc)
        if isinstance(exc, Exception):
            raise OutputsError(path, exc) from exc
        raise
    (path / INCOMPLETE).unlink(missing_ok=True)
    if timings is not None:
        timings.update({name: (wall, cpu) for name, wall, cpu in done})
    return path
