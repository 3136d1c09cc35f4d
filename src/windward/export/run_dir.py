"""The run directory of one mission, records first, pictures after, in parallel when it can.

:func:`write_run_dir` first puts the records a user cannot lose in place, atomically
(``scenario.yaml``, ``summary.json``, ``timeseries.parquet``, ``events.json``:
:func:`windward.io.atomic_run_dir`), then adds the outputs drawn from them, one task and
one atomically written file each (a failure or Ctrl-C leaves the records): the paper's
Figs. 5-10 (:data:`windward.figures.mission.MISSION_FIGURES`), ``replay.gif``,
``log.mcap`` and ``replay.html``. The outputs are independent of each other, so with
``workers`` > 1 (``windward run``: the cores available) they are written by forked
worker processes (each inherits the imported modules and reads the result from one file
it is pickled into, beside the run directory; nothing goes through their pipes but names
and paths); on one core, in a pinned benchmark or where ``fork`` is
missing, they are written one after the other in this process. The files are the same
either way. :class:`OutputWorkers` starts the workers with the mission instead
(``windward run`` does): they import the libraries, draw Fig. 6, and build and draw Fig. 7
and the GIF's canvas once without their data while it runs (and each worker the frames of
Figs. 8-10); the same workers fill them after it (the same pixels). An output that raises
is reported and the others are written all the same; a worker that dies (killed, out of
memory, a crash) or stalls is replaced by a fresh one, which writes what it had not
(:meth:`OutputWorkers.write`).
``timings`` collects the wall and CPU seconds of each file (``benchmarks/mission.py
--outputs`` prints them). A *result* is duck-typed (``windward.sim.mission.MissionResult``).
"""

from __future__ import annotations

import functools
import logging
import multiprocessing
import os
import time
from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass
from pathlib import Path

from windward import io
from windward.budget import available_cores

__all__ = ["write_run_dir", "OutputWorkers", "OutputsError", "INCOMPLETE", "output_names",
           "available_cores", "MAX_WORKERS"]

MAX_WORKERS = 4  # more processes than this only pay their start-up (9 outputs, 3 heavy)
_INHERITED: dict = {}  # what workers forked now inherit: the mission's early parts

log = logging.getLogger(__name__)


#: Present in a run directory while (or because) some of its outputs are missing.
INCOMPLETE = "OUTPUTS_INCOMPLETE.txt"


def _describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}".rstrip(": ")


def _mark_incomplete(d: Path, outputs, exc: BaseException | None = None,
                     failed: dict | None = None) -> None:
    """Write :data:`INCOMPLETE` in ``d``: the outputs not there yet and why, after ``exc``
    (an interrupt) or the outputs that ``failed`` (best effort: a directory that cannot
    take it keeps its records anyway)."""
    missing = [name for name, _ in outputs if not (d / name).is_file()]
    why = ("being written" if exc is None and not failed else
           "not all written" if exc is None else f"not written: {_describe(exc)}")
    text = (f"The outputs of this run are {why}.\nThe records (scenario.yaml, summary.json, "
            "timeseries.parquet, events.json) are complete.\n"
            + ("Failed:\n" + "".join(f"  {name}: {_describe(e)}\n"
                                     for name, e in failed.items()) if failed else "")
            + "Missing:\n" + "".join(f"  {name}\n" for name in missing))
    try:
        io.write_atomic(d / INCOMPLETE, text.encode("utf-8"))
    except OSError:
        pass


class OutputsError(Exception):
    """Outputs of a run directory failed after its records were written (they are kept in
    ``path``, with every output that did not fail). ``failed``: each failed output's own
    exception by its name; ``cause``: the first of them."""

    def __init__(self, path: Path, failed: dict[str, BaseException]):
        listed = "; ".join(f"{name} failed ({_describe(exc)})" for name, exc in failed.items())
        super().__init__(f"the records are in {path}, but {listed}")
        self.path, self.failed = path, dict(failed)
        self.cause = next(iter(failed.values()))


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


# the outputs by their CPU time on the 600 s paper mission, so that workers taking the next
# task as they get free (longest first) finish together (warm, after the mission, on a
# loaded machine: log.mcap 0.4 s, replay.gif 0.4, fig7 0.35, fig5 0.3, fig9 0.2, fig10 0.17,
# fig8 0.12, replay.html 0.02; fig6 is drawn in flight, fig7 and the GIF go first to the
# worker holding their canvas: the order of the shared ones is what counts)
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


def _timed(name: str, write: Callable, result, d: Path | None) -> tuple[str, float, float]:
    """``write(result, d)`` (``d`` None: a writer that keeps what it draws in memory), with
    its name and the wall and CPU seconds it took."""
    w0, c0 = time.perf_counter(), time.process_time()
    write(result, d)
    return name, time.perf_counter() - w0, time.process_time() - c0


def _in_process(result, d: Path, tasks) -> tuple[list, dict]:
    """The ``tasks`` written here one after the other: (name, wall s, CPU s) of each
    written, and the exception of each that raised (the others are written all the same)."""
    done, failed = [], {}
    for name, write in tasks:
        try:
            done.append(_timed(name, write, result, d))
        except Exception as exc:  # noqa: BLE001 - reported in OutputsError, the rest go on
            failed[name] = exc
    return done, failed


_EARLY = ("figures/fig6_environment.png",)  # drawn from what a mission knows before it runs
_CACHED: dict = {}  # in a worker: the last result unpickled, by its payload's identity
_AHEAD_WRITERS: dict = {}  # in a worker: the writers of the outputs it drew ahead, by name


def _snapshots_ahead(early) -> Callable:
    from windward.figures.mission import SnapshotsCanvas

    canvas = SnapshotsCanvas(early.scenario, early.grid, rehearsed=True, expected=early)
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
    import gc
    import io as _io

    # the heap inherited from the mission's process out of this worker's collections first:
    # a collection writes into every object it scans, which would copy each page of that
    # heap into this worker (a parent of 1.5 M objects: 292 MB per worker instead of 99)
    gc.freeze()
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
    _settle()


def _settle() -> None:
    """In a worker, after its work in flight: the garbage of that work collected, and what
    stays (the libraries, the canvases drawn ahead) moved out of every later collection
    (``gc.freeze``), so that the collections while the outputs are written after the
    mission scan only their own objects (a full collection scanned ~230,000 objects: 5 %
    of the outputs' CPU)."""
    import gc

    gc.collect()
    gc.freeze()


def _draw_early(name: str) -> tuple[bytes, float, float]:
    """In a worker: the figure ``name`` (in ``figures/``) drawn from the mission's early
    parts (inherited: :data:`_INHERITED`; no result yet), as bytes, in memory (the run
    directory is not known yet, and a full or read-only ``/tmp`` must not matter)."""
    from windward.figures.mission import mission_figure_bytes

    drawn = []

    def draw(early, _directory) -> None:
        drawn.append(mission_figure_bytes(early, name.removeprefix("figures/")))

    _, wall, cpu = _timed(name, draw, _INHERITED["early"], None)
    _settle()
    return drawn[0], wall, cpu


def _draw_ahead(name: str) -> None:
    """In a worker: the output ``name`` of :data:`_AHEAD` built and drawn once from the
    mission's early parts (inherited), its writer kept for :func:`_run_pickled`."""
    _AHEAD_WRITERS[name] = _AHEAD[name](_INHERITED["early"])
    _settle()


def _draw_frames() -> None:
    """In a worker: the frames of the time-series figures (Figs. 8-10, which any worker
    may be handed) built and drawn once, their writers kept for :func:`_run_pickled`."""
    from windward.figures.mission import FRAMES, PlotFrame

    for name in FRAMES:
        _AHEAD_WRITERS[f"figures/{name}"] = _write_figure(name, PlotFrame(name, rehearsed=True))
    _settle()


def _ready() -> None:
    """A task that only makes a worker start (and run its initializer) now."""


def _run_pickled(name: str, token: str, payload: str,
                 out: str) -> tuple[str, float, float, str]:
    """In a worker: the task ``name`` on the result pickled in the file ``payload``
    (loaded once per worker and ``token``), from what this worker drew ahead for it, if
    anything (:func:`_draw_ahead`), written into the new directory ``out`` (staged: the
    run directory may not be there yet, :func:`_place` moves it in; made first, it also
    tells that the task started); with the path."""
    import pickle

    os.mkdir(out)
    if _CACHED.get("token") != token:
        with open(payload, "rb") as fh:
            _CACHED.update(token=token, result=pickle.load(fh))
    write = _AHEAD_WRITERS.pop(name, None) or _task(name)
    return (*_timed(name, write, _CACHED["result"], Path(out)), str(Path(out) / name))


def _place(staged: Path, target: Path) -> None:
    """Move an output a worker wrote under its staging directory into the run directory,
    whole: one rename (the staging directory is made beside the run directory, on its file
    system)."""
    target.parent.mkdir(exist_ok=True)
    os.replace(staged, target)


def _remove(stage: Path) -> None:
    import shutil

    shutil.rmtree(stage, ignore_errors=True)


def _fork_pool(cores) -> object:
    """A pool of one worker process (forked at its first task), on ``cores``."""
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork"),
                               initializer=_init_worker, initargs=(cores,))


@functools.cache
def can_fork_workers() -> bool:
    """Output workers are possible here: ``fork`` exists, and CPython's pool keeps its worker
    processes in ``_processes`` (the hang guard kills a stalled worker and names a dead one
    through it; without it a stalled output would be waited on for ever, so the outputs are
    written in this process instead)."""
    if "fork" not in multiprocessing.get_all_start_methods():
        return False
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork"))
    try:  # nothing is forked before a first task
        return isinstance(getattr(pool, "_processes", None), dict)
    finally:
        pool.shutdown()


def _processes(pool) -> list:
    """The worker processes of ``pool``: CPython's ``ProcessPoolExecutor`` keeps them by pid
    in ``_processes`` from the fork to its shutdown; there is no public accessor."""
    return list((getattr(pool, "_processes", None) or {}).values())


def _exit_status(code: int | None) -> str:
    """A worker's end, for the user, from its exit code (negative: the signal)."""
    import signal

    if code is None:
        return "died"
    if code >= 0:
        return f"exited with code {code}"
    try:
        name = signal.Signals(-code).name
    except ValueError:
        name = f"signal {-code}"
    return f"was killed by {name}" + (" (out of memory?)" if name == "SIGKILL" else "")


def _gone(pool, stalled_s: float | None) -> str:
    """How the worker of ``pool`` ended: its pid, and its exit status or its stall."""
    procs = _processes(pool)
    if not procs:
        return "died"
    p = procs[0]
    if stalled_s is not None:
        return f"(pid {p.pid}) was stopped after {stalled_s:.0f} s without finishing"
    # the pool's own thread may be reaping it right now: its exit code comes just after
    deadline = time.monotonic() + 1.0
    while p.exitcode is None and time.monotonic() < deadline:
        time.sleep(0.01)
    return f"(pid {p.pid}) {_exit_status(p.exitcode)}"


class OutputWorkers:
    """Processes that write a run directory's outputs, started before its mission runs.

    :meth:`start` forks them when more than one core is available, one single-process
    pool each (so that a task can go to the worker holding what it needs); while the
    mission runs they import the drawing libraries, load the fonts, draw Fig. 6 (the
    truth, its cost map and navigation graph: all known before the first step) and build
    and draw Fig. 7 and the GIF's canvas once without their data (:data:`_AHEAD`), and
    each worker the frames of Figs. 8-10 (:func:`_draw_frames`), on the cores the mission
    leaves idle. :meth:`write` then hands them the result (pickled
    once into a temporary file: about 1 MB and 10 ms for the paper mission): a worker
    holding a canvas fills it first, and the other outputs go to the workers as they get
    free, longest first. Close them (or use ``with``) when done.

    Only names and paths go through a worker's pipe, never the result or the mission's
    parts (inherited at the fork or read from the file): a pipe another worker inherited
    stays open when its reader dies, and a large message on it would block for ever.
    Every wait is bounded by :attr:`stall_s`.
    """

    #: the hang guard (s): an output running longer than this in a worker is taken from
    #: it (the worker killed, then replaced); the heaviest output takes seconds
    stall_s = 600.0

    def __init__(self, pools: list, early: dict, ahead: dict, cores=None):
        self.pools, self.early, self.ahead, self.cores = pools, early, ahead, cores
        self.n = len(pools)  # the number of processes
        self.retired: list = []  # pools whose worker died, shut down by close()
        self.futures: list = []  # every task handed out, for close()'s bounded wait

    @classmethod
    def fork(cls, n: int, cores=None) -> OutputWorkers:
        """``n`` workers forked now (they inherit this process's modules and
        :data:`_INHERITED`), on ``cores`` (default: inherited)."""
        workers = cls([_fork_pool(cores) for _ in range(n)], {}, {}, cores)
        for k in range(n):
            workers.submit(k, _ready)
        return workers

    @classmethod
    def start(cls, mission, workers: int | None = None, cores=None) -> OutputWorkers | None:
        """Workers for the run directory of ``mission`` (scenario, strategy_name, seed, grid,
        truth_cost_map, truth_target_edges); None on one core or where
        :func:`can_fork_workers` is False.
        ``cores``: the cores they run on (default: inherited)."""
        from types import SimpleNamespace

        n = min(available_cores() if workers is None else workers, MAX_WORKERS)
        if n < 2 or not can_fork_workers():
            return None
        # the jobs of the flight round robin, the outputs drawn ahead first (each on its
        # own worker while there are workers: they fill them first after the mission)
        jobs = [(_draw_ahead, name) for name in _AHEAD] + [(_draw_early, name)
                                                             for name in _EARLY]
        slot = {name: k % n for k, (_, name) in enumerate(jobs)}
        _INHERITED["early"] = SimpleNamespace(
            scenario=mission.scenario, strategy=mission.strategy_name, seed=mission.seed,
            grid=mission.grid, truth_cost_map=mission.truth_cost_map,
            truth_target_edges=mission.truth_target_edges)
        try:
            self = cls.fork(n, cores)  # every worker starts now, the early parts inherited
        finally:
            _INHERITED.clear()
        futures = {name: self.submit(slot[name], job, name) for job, name in jobs}
        self.early = {name: (futures[name], slot[name]) for name in _EARLY}
        self.ahead = {name: slot[name] for name in _AHEAD}
        for k in range(n):  # last: every worker, since either may be handed these
            self.submit(k, _draw_frames)
        return self

    def submit(self, k: int, fn: Callable, *args):
        """Hand ``fn(*args)`` to worker ``k``; its future."""
        future = self.pools[k].submit(fn, *args)
        self.futures.append(future)
        return future

    def write(self, result, d: Path, outputs) -> tuple[list, dict]:
        """Write ``outputs`` of ``result`` into ``d`` (:meth:`hand_out`, then its
        ``finish``).

        An output that raises fails alone: the others are written. A worker that dies
        (killed, out of memory, a crash) or stalls past :attr:`stall_s` is replaced by a
        fresh one (once per worker), which writes what the dead one had not: the output
        it was writing, and what it drew ahead, drawn from scratch (the same bytes); with
        no worker left, this process writes them. Each output written again is one
        warning line saying why. An output whose worker died twice while writing it is
        not tried again (it fails: this process would be the next to die).

        Returns
        -------
        list of (str, float, float), dict
            (name, wall s, CPU s) of each output written, in the order of ``outputs``;
            the exception of each that failed, by its name.
        """
        return self.hand_out(result, d, outputs).finish()

    def hand_out(self, result, d: Path, outputs) -> _Handout:
        """Start the workers on ``outputs`` of ``result`` (``d`` need not exist yet: they
        write under a staging directory beside it); the handout's ``finish()`` moves each output
        into ``d`` as it comes and returns what :meth:`write` does, ``abandon()`` drops
        them."""
        import pickle
        import tempfile

        # beside the run directory: on its file system (each output renamed in, not copied;
        # no reliance on /tmp's free space) and removed with the handout
        d.parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{d.name}.outputs-", dir=d.parent))
        try:
            with open(stage / "result.pickle", "wb") as fh:
                pickle.dump(result, fh, protocol=5)
            handout = _Handout(self, result, d, outputs, stage)
            handout.dispatch()
        except BaseException:
            _remove(stage)
            raise
        return handout

    def close(self) -> None:
        """Stop the workers: what is pending is cancelled, what runs gets :attr:`stall_s`
        to finish (then its worker is killed), so that closing never waits for ever. An
        interrupt while it waits (a second Ctrl-C) kills the workers at once, then rises."""
        from concurrent.futures import wait

        pending = [f for f in self.futures if not f.cancel() and not f.done()]
        stuck = pending
        try:
            _, stuck = wait(pending, timeout=self.stall_s)
        finally:
            if stuck:
                for pool in self.pools:
                    for p in _processes(pool):
                        p.kill()
            for pool in self.pools + self.retired:
                pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> OutputWorkers:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class _Task:
    """An output handed to worker ``slot`` (its ``pool`` then), since ``started``, to be
    written under ``out`` (None: drawn before the result, its bytes written here)."""

    name: str
    slot: int
    pool: object
    started: float
    out: Path | None = None

    def begun(self) -> bool | None:
        """Whether the worker started writing it (a death before is not its own); None
        when drawn before the result (unknown)."""
        return None if self.out is None else self.out.exists()


class _Handout:
    """One :meth:`OutputWorkers.write`: which worker writes what, and what is done when an
    output fails or a worker dies."""

    def __init__(self, workers: OutputWorkers, result, d: Path, outputs, stage: Path):
        import uuid

        self.workers, self.result, self.d, self.stage = workers, result, d, stage
        self.payload = (uuid.uuid4().hex, str(stage / "result.pickle"))
        self.handed = 0  # the outputs handed out so far (each its own staging directory)
        self.order = [name for name, _ in outputs]  # the longest first
        todo = [name for name in self.order if name not in workers.early]
        self.own = {k: [name for name in todo if workers.ahead.get(name) == k]
                    for k in range(workers.n)}
        self.shared = [name for name in todo if name not in workers.ahead]
        self.live, self.fresh = set(range(workers.n)), set()  # fresh: replaced once
        self.deaths = dict.fromkeys(self.order, 0)  # workers that died writing each
        self.why: dict = {}  # how each dead pool's worker ended
        self.stalled: dict = {}  # the pools killed by the hang guard: after how long
        self.done: dict = {}
        self.failed: dict = {}
        now = time.monotonic()
        self.running = {f: _Task(name, k, workers.pools[k], now)
                        for name, (f, k) in workers.early.items() if name in self.deaths}

    def finish(self) -> tuple[list, dict]:
        """Collect the outputs (into the run directory, which is there now) as the
        workers finish them; what :meth:`OutputWorkers.write` returns."""
        from concurrent.futures import FIRST_COMPLETED, wait

        try:
            while self.running:
                finished, _ = wait(self.running, timeout=self.until_stall(),
                                   return_when=FIRST_COMPLETED)
                for f in finished:
                    self.collect(f)
                self.stop_stalled()
                self.dispatch()
        except BaseException as exc:
            # Ctrl-C (or an error here): nothing more is handed out and the running outputs
            # (each a few seconds) finish, within the hang guard, and are moved in before
            # the caller goes on (the staging directory is removed after)
            if self.running:
                why, hint = (("interrupted", "Ctrl-C again") if isinstance(exc, KeyboardInterrupt)
                             else (f"stopped by {type(exc).__name__}", "Ctrl-C"))
                log.warning("%s: keeping the %d output(s) being drawn (%s); %s stops at once",
                            why, len(self.running),
                            ", ".join(sorted(t.name for t in self.running.values())), hint)
            finished, _ = wait(self.running, timeout=self.workers.stall_s)
            for f in finished:
                self.collect(f)
            raise
        finally:
            _remove(self.stage)
        self.in_this_process()
        return [self.done[name] for name in self.order if name in self.done], self.failed

    def abandon(self) -> None:
        """Drop the outputs (the records could not be written): nothing more handed out,
        what is staged removed once the running outputs are done with it (within the hang
        guard: a worker writing into it as it is removed would leave part of it)."""
        from concurrent.futures import wait

        wait([f for f in self.running if not f.cancel()], timeout=self.workers.stall_s)
        self.running.clear()
        self.shared.clear()
        self.own.clear()
        _remove(self.stage)

    def dispatch(self) -> None:
        """Each idle worker's next output: its own first, then the longest left; a dead
        worker's place taken by a fresh worker while outputs wait (once per place)."""
        for k in range(self.workers.n):
            if self.shared and k not in self.live and k not in self.fresh:
                self.workers.retired.append(self.workers.pools[k])
                self.workers.pools[k] = _fork_pool(self.workers.cores)
                self.live.add(k)
                self.fresh.add(k)
        busy = {task.slot for f, task in self.running.items() if not f.done()}
        for k in sorted(self.live - busy):
            queue = self.own.get(k) or self.shared
            if not queue:
                continue
            name, pool = queue.pop(0), self.workers.pools[k]
            self.handed += 1
            out = self.stage / str(self.handed)
            try:
                f = self.workers.submit(k, _run_pickled, name, *self.payload, str(out))
            except BrokenProcessPool:  # it died idle: its outputs to the others
                queue.insert(0, name)
                self.lost(k, pool, None)
                return self.dispatch()
            self.running[f] = _Task(name, k, pool, time.monotonic(), out)

    def collect(self, f) -> None:
        """The end of a handed-out output: written, failed, or its worker dead."""
        task = self.running.pop(f)
        try:
            value = f.result()
        except BrokenProcessPool:
            self.lost(task.slot, task.pool, task.name, task.begun())
            return
        except Exception as exc:  # noqa: BLE001 - reported in OutputsError, the rest go on
            if task.out is None:  # drawn again from the result, as a failure drawing ahead is
                log.warning("%s is drawn again from the result: drawing it in flight failed "
                            "(%s)", task.name, _describe(exc))
                self.requeue(task.name)
            else:
                self.failed[task.name] = exc
            return
        try:
            if task.out is None:  # drawn before the result: its bytes written here
                data, wall, cpu = value
                (self.d / task.name).parent.mkdir(exist_ok=True)
                io.write_atomic(self.d / task.name, data)
            else:  # written under the staging directory: moved in
                _, wall, cpu, staged = value
                _place(Path(staged), self.d / task.name)
        except Exception as exc:  # noqa: BLE001 - the run directory refused it
            self.failed[task.name] = exc
            return
        self.done[task.name] = (task.name, wall, cpu)

    def lost(self, k: int, pool, name: str | None, begun: bool | None = False) -> None:
        """Worker ``k`` (``pool``) died, ``name`` unwritten (``begun``: while writing it):
        the outputs it held to others."""
        if pool is self.workers.pools[k] and k in self.live:
            self.live.discard(k)
            self.why[pool] = _gone(pool, self.stalled.get(pool))
            for ahead in self.own.pop(k, []):
                log.warning("%s is drawn again: its output worker %s before filling it",
                            ahead, self.why[pool])
                self.requeue(ahead)
        if name is None:
            return
        self.deaths[name] += bool(begun)
        if self.deaths[name] > 1:
            self.failed[name] = BrokenProcessPool(
                f"its output worker {self.why[pool]}, the second to die writing it")
        else:
            when = {True: "while writing", False: "before writing", None: "holding"}[begun]
            log.warning("%s is written again: its output worker %s %s it", name,
                        self.why[pool], when)
            self.requeue(name)

    def requeue(self, name: str) -> None:
        self.shared.append(name)
        self.shared.sort(key=self.order.index)  # the longest first, as before

    def until_stall(self) -> float:
        """Seconds until the first running output reaches the hang guard."""
        first = min(task.started for task in self.running.values())
        return max(0.0, first + self.workers.stall_s - time.monotonic())

    def stop_stalled(self) -> None:
        """Kill the workers whose output ran past the hang guard (then seen as dead)."""
        now = time.monotonic()
        for task in self.running.values():
            if now - task.started > self.workers.stall_s and task.pool not in self.stalled:
                self.stalled[task.pool] = now - task.started
                for p in _processes(task.pool):
                    p.kill()

    def in_this_process(self) -> None:
        """The outputs no worker is left to write, written here."""
        if self.shared:
            log.warning("no output worker is left: %s written in this process",
                        ", ".join(self.shared))
        done, failed = _in_process(self.result, self.d, [(name, _task(name))
                                                         for name in self.shared])
        self.done.update((value[0], value) for value in done)
        self.failed.update(failed)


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
        If outputs failed after the records were written (they are kept, with the other
        outputs); it names each failed output with its exception.
    """
    outputs = _outputs(figures, replay, log)
    directory = Path(os.path.abspath(directory))  # "." too: staging goes beside it, not in it
    if isinstance(workers, OutputWorkers):
        return _write(result, directory, outputs, workers, timings)
    n = min(1 if workers is None else workers, MAX_WORKERS, len(outputs))
    if n < 2 or not can_fork_workers():
        return _write(result, directory, outputs, None, timings)
    with OutputWorkers.fork(n) as forked:
        return _write(result, directory, outputs, forked, timings)


def _write(result, directory, outputs, workers: OutputWorkers | None,
           timings: dict | None) -> Path:
    """:func:`write_run_dir` with ``workers`` (or in this process)."""
    handout = None
    try:
        with io.atomic_run_dir(directory) as tmp:
            # the workers start on the outputs (under a staging directory) while the
            # records are written here; each output is moved in after them
            handout = _hand_out(workers, result, Path(directory), outputs)
            done = [_timed(name, write, result, tmp) for name, write in _records(result)]
            if outputs:  # the directory appears with its records and says what is to come
                _mark_incomplete(tmp, outputs, None)
    except BaseException:  # also when the directory itself fails to appear at the end
        if handout is not None:
            handout.abandon()
        raise
    # the records are in place: whatever happens to the outputs from here on (a failure,
    # Ctrl-C) leaves them, and every output file is written atomically (whole or absent)
    path = Path(directory)
    try:
        if handout is not None:
            written, failed = handout.finish()
        else:
            written, failed = _in_process(result, path, outputs)
    except BaseException as exc:
        _mark_incomplete(path, outputs, exc)
        if isinstance(exc, Exception):
            raise OutputsError(path, {"writing the outputs": exc}) from exc
        raise
    done += written
    if timings is not None:
        timings.update({name: (wall, cpu) for name, wall, cpu in done})
    if failed:
        _mark_incomplete(path, outputs, failed=failed)
        raise OutputsError(path, failed) from next(iter(failed.values()))
    (path / INCOMPLETE).unlink(missing_ok=True)
    return path


def _hand_out(workers: OutputWorkers | None, result, d: Path, outputs):
    """The outputs handed to ``workers`` (None: to be written in this process, also when
    handing them out fails: the records come first)."""
    if workers is None or not outputs:
        return None
    try:
        return workers.hand_out(result, d, outputs)
    except Exception as exc:  # noqa: BLE001 - e.g. a result that cannot be pickled
        log.warning("the outputs are written in this process: handing them to the workers "
                    "failed (%s)", _describe(exc))
        return None
