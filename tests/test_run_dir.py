"""The run directory's writers: Parquet columns, the order and content of the outputs.

``arrow_column`` (the pandas-free Parquet column) is checked against
``pyarrow.array`` itself on every dtype a time series holds and a few it does not.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from windward.io import arrow_column


@pytest.mark.parametrize("values", [
    np.linspace(-1.0, 1.0, 9),
    np.array([0.5, np.nan, np.inf, -np.inf, -0.0]),
    np.arange(9, dtype=np.int64) - 4,
    np.arange(9, dtype=np.int32),
    np.arange(9, dtype=np.uint8),
    np.ones(9, dtype=np.float32),
    np.arange(18.0)[::2],  # a strided view (a column of a 2-D record)
    np.array([True, False, True]),
    np.array([], dtype=float),
])
def test_arrow_column_is_pyarrow_array(values):
    got, want = arrow_column(values), pa.array(values)
    assert got.type == want.type and len(got) == len(want)
    assert got.null_count == want.null_count == 0  # NaN stays a value, as pyarrow keeps it
    np.testing.assert_array_equal(got.to_numpy(zero_copy_only=False),
                                  want.to_numpy(zero_copy_only=False))


@pytest.fixture(scope="module")
def result():
    from windward import load_scenario
    from windward.sim.mission import run_mission

    s = load_scenario("paper", ["mission.record_period_s=0.5"])
    return run_mission(s, "adaptive", seed=0, duration=6.0)


def _files(root):
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


@pytest.fixture(scope="module")
def serial(result, tmp_path_factory):
    """(files, timings) of the run directory written in this process."""
    from windward.export.run_dir import write_run_dir

    timings: dict = {}
    out = write_run_dir(result, tmp_path_factory.mktemp("serial") / "one", workers=1,
                        timings=timings)
    return _files(out), timings


def test_forked_workers_write_the_same_files_as_one_process(result, serial, tmp_path):
    """Byte for byte: the records, every figure, the GIF, the log and the page (the workers
    draw from the pickled result exactly what this process draws); the files are those
    output_names lists, records first, and the timings name each of them."""
    from windward.export.run_dir import output_names, write_run_dir

    one, timings = serial
    three = _files(write_run_dir(result, tmp_path / "three", workers=3))
    names = output_names()
    assert sorted(one) == sorted(names) == sorted(three)
    assert list(timings) == names
    assert names[:4] == ["scenario.yaml", "summary.json", "timeseries.parquet", "events.json"]
    for name in names:
        assert one[name] == three[name], name
    assert {n for n in names if n.startswith("figures/")} == {
        f"figures/{n}" for n in ("fig5_planning_step.png", "fig6_environment.png",
                                 "fig7_snapshots.png", "fig8_edge_cost_error.png",
                                 "fig9_uncertainty.png", "fig10_separation.png")}


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_output_keeps_the_records(result, serial, tmp_path, monkeypatch, workers):
    """An output that raises (in this process or a forked worker) raises OutputsError
    naming it, and the records are in the directory, complete: the summary equals the
    result's, the time series has its rows; every other output is written, the same
    bytes as without the failure."""
    import json

    import pyarrow.parquet as pq

    from windward.export import run_dir
    from windward.figures import mission as mission_figures

    def broken(*args, **kwargs):
        raise RuntimeError("planted figure failure")

    monkeypatch.setattr(mission_figures, "separation_figure", broken)
    monkeypatch.setattr(mission_figures, "MISSION_FIGURES", tuple(
        (n, broken if n == "fig10_separation.png" else f)
        for n, f in mission_figures.MISSION_FIGURES))
    out = tmp_path / "run"
    with pytest.raises(run_dir.OutputsError, match="fig10_separation.png failed "
                       r"\(RuntimeError: planted figure failure\)"):
        run_dir.write_run_dir(result, out, workers=workers)
    from windward.io import to_jsonable

    assert json.loads((out / "summary.json").read_text()) == to_jsonable(result.summary)
    rows = len(result.timeseries_columns()["t"])
    assert pq.read_table(out / "timeseries.parquet").num_rows == rows
    assert (out / "events.json").is_file() and (out / "scenario.yaml").is_file()
    assert not (out / "figures" / "fig10_separation.png").exists()
    assert not [p for p in out.rglob("*") if p.name.startswith(".")]  # no partial file
    note = (out / run_dir.INCOMPLETE).read_text()
    assert "planted figure failure" in note and "  figures/fig10_separation.png\n" in note
    assert _files(out) == _without(serial[0], "figures/fig10_separation.png") | {
        run_dir.INCOMPLETE: note.encode()}


def _without(files: dict, *names: str) -> dict:
    return {k: v for k, v in files.items() if k not in names}


def test_workers_started_with_the_mission_write_the_same_files(result, serial, tmp_path):
    """Workers forked before the mission (Fig. 6 drawn from the mission, the rest from
    the pickled result) write byte for byte what one process writes."""
    from windward import load_scenario
    from windward.export.run_dir import OutputWorkers, write_run_dir
    from windward.sim.mission import Mission

    mission = Mission(load_scenario("paper", ["mission.record_period_s=0.5"]), "adaptive", 0)
    with OutputWorkers.start(mission, workers=2) as workers:
        started = _files(write_run_dir(result, tmp_path / "started", workers=workers))
    one = serial[0]
    assert sorted(started) == sorted(one)
    for name in one:
        assert started[name] == one[name], name


@pytest.mark.parametrize("started", [False, True])
def test_the_worker_split_writes_every_file_exactly_once(result, tmp_path, monkeypatch,
                                                         started):
    """Every file output_names lists is written by exactly one task (the records by this
    process, Fig. 6 by the early task when the workers started with the mission, the rest
    by the workers), and no task writes a file that is not listed; the outputs are handed out
    longest first (Fig. 7 before the GIF before the log, replay.html last), and naming
    them imports no matplotlib into this process."""
    import os
    import subprocess
    import sys

    from windward import load_scenario
    from windward.export import run_dir
    from windward.sim.mission import Mission

    log = tmp_path / "writes.log"
    timed = run_dir._timed

    def logged(name, write, res, d):  # forked workers inherit this; O_APPEND lines
        with open(log, "a") as fh:
            fh.write(f"{name} {os.getpid()}\n")
        return timed(name, write, res, d)

    monkeypatch.setattr(run_dir, "_timed", logged)
    out = tmp_path / "run"
    if started:
        mission = Mission(load_scenario("paper", ["mission.record_period_s=0.5"]),
                          "adaptive", 0)
        with run_dir.OutputWorkers.start(mission, workers=2) as workers:
            for future, _ in workers.early.values():  # drawn in flight, before the result
                future.result()
            run_dir.write_run_dir(result, out, workers=workers)
    else:
        run_dir.write_run_dir(result, out, workers=2)
    written = [line.split()[0] for line in log.read_text().splitlines()]
    names = run_dir.output_names()
    assert sorted(written) == sorted(names)  # each exactly once
    assert sorted(_files(out)) == sorted(names)
    outputs = names[4:]
    assert outputs[:4] == ["figures/fig7_snapshots.png", "figures/fig6_environment.png",
                           "replay.gif", "log.mcap"] and outputs[-1] == "replay.html"
    records = {pid for name, pid in map(str.split, log.read_text().splitlines())
               if name in names[:4]}
    assert records == {str(os.getpid())}  # the records: this process (the outputs are
    # drawn meanwhile, and moved in after them)
    code = ("import sys; from windward.export.run_dir import output_names; output_names(); "
            "print('matplotlib' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.stdout.strip() == "False", proc.stderr


def _paper_mission():
    from windward import load_scenario
    from windward.sim.mission import Mission

    return Mission(load_scenario("paper", ["mission.record_period_s=0.5"]), "adaptive", 0)


def test_the_worker_that_drew_ahead_fills_it(result, serial, tmp_path, monkeypatch):
    """Fig. 7 and the GIF are filled by the writers made ahead (in flight), in the worker
    that made them, and the files are those one process writes."""
    import os

    from windward.export import run_dir

    log = tmp_path / "ahead.log"

    def logged(make):
        def ahead(early):
            write = make(early)
            made = os.getpid()

            def filled(res, d):
                with open(log, "a") as fh:
                    fh.write(f"{made} {os.getpid()}\n")
                write(res, d)

            return filled

        return ahead

    monkeypatch.setattr(run_dir, "_AHEAD", {k: logged(f) for k, f in run_dir._AHEAD.items()})
    with run_dir.OutputWorkers.start(_paper_mission(), workers=2) as workers:
        files = _files(run_dir.write_run_dir(result, tmp_path / "run", workers=workers))
    pids = [line.split() for line in log.read_text().splitlines()]
    assert len(pids) == len(run_dir._AHEAD) and all(made == filled for made, filled in pids)
    assert files == serial[0]


def test_a_failure_drawing_ahead_leaves_the_output_to_be_drawn_after(result, serial, tmp_path,
                                                                    monkeypatch):
    from windward.export import run_dir

    def broken(early):
        raise RuntimeError("planted failure ahead")

    monkeypatch.setattr(run_dir, "_AHEAD", dict.fromkeys(run_dir._AHEAD, broken))
    with run_dir.OutputWorkers.start(_paper_mission(), workers=2) as workers:
        files = _files(run_dir.write_run_dir(result, tmp_path / "run", workers=workers))
    assert files == serial[0]


def test_a_failing_output_with_started_workers_keeps_the_records(result, serial, tmp_path,
                                                                 monkeypatch):
    """Two failing outputs among started workers (one drawn ahead, one not): OutputsError
    naming both, the records and every other output written (the same bytes), the list of
    what is missing; the workers are left usable for closing (no output hangs)."""
    from windward.export import run_dir
    from windward.figures import mission as mission_figures

    def broken(*args, **kwargs):
        raise RuntimeError("planted figure failure")

    monkeypatch.setattr(mission_figures, "MISSION_FIGURES", tuple(
        (n, broken if n == "fig10_separation.png" else f)
        for n, f in mission_figures.MISSION_FIGURES))
    monkeypatch.setattr(mission_figures, "replay_gif", broken)
    out = tmp_path / "run"
    with run_dir.OutputWorkers.start(_paper_mission(), workers=2) as workers:
        with pytest.raises(run_dir.OutputsError) as caught:
            run_dir.write_run_dir(result, out, workers=workers)
    assert sorted(caught.value.failed) == ["figures/fig10_separation.png", "replay.gif"]
    assert str(caught.value).count("failed (RuntimeError: planted figure failure)") == 2
    assert not [p for p in out.rglob("*") if p.name.startswith(".")]  # no partial file
    note = (out / run_dir.INCOMPLETE).read_text()
    assert "  figures/fig10_separation.png\n" in note and "  replay.gif\n" in note
    assert _files(out) == _without(serial[0], "figures/fig10_separation.png", "replay.gif") | {
        run_dir.INCOMPLETE: note.encode()}


def _die_in_workers(monkeypatch, run_dir, name: str, how: str, flag=None) -> None:
    """Test-only: a worker process that writes ``name`` really dies there (``how``:
    ``"kill"`` SIGKILLs itself, as the OOM killer does; ``"exit"`` leaves by
    ``os._exit(3)``, as a crash does), the first time only when a ``flag`` file is given
    (it is created then), this process never. Forked workers inherit the patched
    ``_timed``, through which every output is written."""
    import os
    import signal

    main, timed = os.getpid(), run_dir._timed

    def first_time() -> bool:
        try:
            os.close(os.open(flag, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            return False
        return True

    def dying(n, write, res, d):
        if n == name and os.getpid() != main and (flag is None or first_time()):
            if how == "kill":
                os.kill(os.getpid(), signal.SIGKILL)
            os._exit(3)
        return timed(n, write, res, d)

    monkeypatch.setattr(run_dir, "_timed", dying)


@pytest.mark.parametrize(("name", "how", "why"), [
    ("figures/fig6_environment.png", "kill", "was killed by SIGKILL"),  # drawn in flight
    ("figures/fig7_snapshots.png", "kill", "was killed by SIGKILL"),  # its canvas ahead
    ("log.mcap", "exit", "exited with code 3"),  # from the shared queue
])
def test_an_output_whose_worker_dies_is_written_again(result, serial, tmp_path, monkeypatch,
                                                      caplog, name, how, why):
    """A worker that really dies writing an output (in flight, filling its canvas drawn
    ahead, or after): the run directory is whole all the same, every file the same bytes
    as one process writes; one warning line names the output and how its worker ended,
    and what it had drawn ahead is drawn again (one line each)."""
    import logging

    from windward.export import run_dir

    _die_in_workers(monkeypatch, run_dir, name, how, flag=tmp_path / "died")
    with caplog.at_level(logging.WARNING, logger="windward.export.run_dir"):
        with run_dir.OutputWorkers.start(_paper_mission(), workers=2) as workers:
            held = [n for n, k in workers.ahead.items() if k == workers.early[name][1]] \
                if name in workers.early else []
            files = _files(run_dir.write_run_dir(result, tmp_path / "run", workers=workers))
    assert (tmp_path / "died").exists()  # it really died
    assert files == serial[0]
    lines = [r.getMessage() for r in caplog.records]
    assert [line for line in lines if line.startswith(f"{name} is written again: ")] == [
        line for line in lines if f" {why} " in line and line.startswith(name)]
    assert len([line for line in lines if line.startswith(name)]) == 1
    for ahead in held:  # the dead worker's canvas
        assert [line for line in lines if line.startswith(f"{ahead} is drawn again: ")]
    assert len(lines) == 1 + len(held)


def test_an_output_that_kills_every_worker_fails_alone(result, serial, tmp_path, monkeypatch):
    """An output whose worker dies each time: tried in a second (fresh) worker, then given
    up (never in this process, the next to die) with OutputsError naming it; every other
    output written, the same bytes."""
    from windward.export import run_dir

    _die_in_workers(monkeypatch, run_dir, "log.mcap", "kill")
    out = tmp_path / "run"
    with run_dir.OutputWorkers.start(_paper_mission(), workers=2) as workers:
        with pytest.raises(run_dir.OutputsError, match=r"log.mcap failed \(BrokenProcessPool: "
                           "its output worker .* was killed by SIGKILL.*second to die"):
            run_dir.write_run_dir(result, out, workers=workers)
    note = (out / run_dir.INCOMPLETE).read_text()
    assert "  log.mcap\n" in note
    assert _files(out) == _without(serial[0], "log.mcap") | {run_dir.INCOMPLETE: note.encode()}
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # nothing staged is left beside it


def test_outputs_that_cannot_be_handed_out_are_written_here(result, serial, tmp_path,
                                                            monkeypatch, caplog):
    """A result the workers cannot be given (pickling it fails): one warning, the records
    first all the same, and this process writes the outputs, the same bytes."""
    import logging
    import pickle

    from windward.export import run_dir

    def unpicklable(*args, **kwargs):
        raise pickle.PicklingError("planted")

    with run_dir.OutputWorkers.start(_paper_mission(), workers=2) as workers:
        monkeypatch.setattr(pickle, "dump", unpicklable)
        with caplog.at_level(logging.WARNING, logger="windward.export.run_dir"):
            files = _files(run_dir.write_run_dir(result, tmp_path / "run", workers=workers))
    assert files == serial[0]
    assert [r.getMessage() for r in caplog.records] == [
        "the outputs are written in this process: handing them to the workers failed "
        "(PicklingError: planted)"]


def test_with_every_worker_dead_this_process_writes_the_outputs(result, serial, tmp_path,
                                                                monkeypatch, caplog):
    """Both workers killed (idle, after drawing in flight) and their fresh replacements
    dying at their start: this process writes every output, the same bytes."""
    import logging
    import os
    import signal

    from windward.export import run_dir

    with run_dir.OutputWorkers.start(_paper_mission(), workers=2) as workers:
        for future, _ in workers.early.values():
            future.result()
        for pool in workers.pools:
            for p in run_dir._processes(pool):
                os.kill(p.pid, signal.SIGKILL)
        monkeypatch.setattr(run_dir, "_init_worker", lambda cores: os._exit(4))
        with caplog.at_level(logging.WARNING, logger="windward.export.run_dir"):
            files = _files(run_dir.write_run_dir(result, tmp_path / "run", workers=workers))
        assert workers.retired  # fresh workers were forked, and died
    assert files == serial[0]
    assert any(r.getMessage().startswith("no output worker is left: ") for r in caplog.records)


def test_a_stalled_worker_is_stopped_and_its_output_written_again(result, serial, tmp_path,
                                                                  monkeypatch, caplog):
    """An output that hangs in its worker (a sleep for an hour) past the hang guard: the
    worker is killed, the output written again, the same bytes; the line says so."""
    import logging
    import os
    import time

    from windward.export import run_dir

    main, timed, flag = os.getpid(), run_dir._timed, tmp_path / "stalled"

    def hanging(n, write, res, d):
        if n == "log.mcap" and os.getpid() != main and not flag.exists():
            flag.touch()
            time.sleep(3600)
        return timed(n, write, res, d)

    monkeypatch.setattr(run_dir, "_timed", hanging)
    with caplog.at_level(logging.WARNING, logger="windward.export.run_dir"):
        with run_dir.OutputWorkers.start(_paper_mission(), workers=2) as workers:
            workers.stall_s = 15.0  # the other outputs take about a second each
            files = _files(run_dir.write_run_dir(result, tmp_path / "run", workers=workers))
    assert flag.exists() and files == serial[0]
    assert [r.getMessage() for r in caplog.records if r.getMessage().startswith("log.mcap")]
    assert all(" was stopped after " in r.getMessage() for r in caplog.records)


def _sleep_an_hour(early, started: Path):
    """A draw ahead stuck for an hour, once it has said so (a file in ``started``)."""
    import time

    (started / str(os.getpid())).touch()
    time.sleep(3600)


def _stuck_workers(monkeypatch, stall_s: float, started: Path):
    """Two workers started with the paper mission, each stuck drawing ahead (a sleep for
    an hour, begun: a file each in ``started``), their hang guard ``stall_s``; the workers
    and their processes."""
    import functools
    import time

    from windward.export import run_dir

    stuck = functools.partial(_sleep_an_hour, started=started)
    monkeypatch.setattr(run_dir, "_AHEAD", dict.fromkeys(run_dir._AHEAD, stuck))
    workers = run_dir.OutputWorkers.start(_paper_mission(), workers=2)
    workers.stall_s = stall_s
    # the draws ahead (one per worker) begun: still queued (a loaded machine starts the
    # workers late) they would be cancelled by closing, not waited for
    deadline = time.monotonic() + 120.0
    while len(list(started.iterdir())) < len(run_dir._AHEAD):
        assert time.monotonic() < deadline, "the workers never began their draws ahead"
        time.sleep(0.01)
    return workers, [p for pool in workers.pools for p in run_dir._processes(pool)]


def test_closing_workers_never_waits_for_ever(monkeypatch, tmp_path):
    """A worker stuck drawing ahead (a sleep for an hour) when the workers close: it is
    killed after the hang guard, and closing returns."""
    workers, procs = _stuck_workers(monkeypatch, stall_s=2.0, started=tmp_path)
    workers.close()
    assert procs and not any(p.is_alive() for p in procs)


def test_an_interrupt_while_closing_kills_the_workers_at_once(monkeypatch, tmp_path):
    """Ctrl-C again while closing waits for a stuck worker (the hang guard an hour away):
    the workers are killed at once and the interrupt rises, instead of waiting out the
    guard. A real SIGINT, sent to the main thread (where Ctrl-C's interrupts the wait),
    handled as in a terminal: a process started in the background of a shell inherits it
    ignored, and the wait would then sit out the hour."""
    import signal
    import threading

    workers, procs = _stuck_workers(monkeypatch, stall_s=3600.0, started=tmp_path)
    main = threading.main_thread().ident
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(1.0, signal.pthread_kill, (main, signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            workers.close()
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
        for p in procs:  # a failed run must not leave the stuck workers behind
            p.kill()
    assert procs and not any(p.is_alive() for p in procs)


def test_a_run_directory_that_fails_to_appear_leaves_nothing_staged(result, tmp_path,
                                                                     monkeypatch):
    """The run directory refused at its very end (another process put a file into it while
    the records were written, so it cannot be renamed into place): the error raises, and
    the outputs' staging directory goes with the partial one (the workers were writing
    into it)."""
    from windward.export import run_dir

    out, records = tmp_path / "run", run_dir._records

    def intruded(res):
        def intrude(r, d):
            out.mkdir()
            (out / "intruder").write_text("not windward's")

        return records(res) + [("intruder", intrude)]

    monkeypatch.setattr(run_dir, "_records", intruded)
    with run_dir.OutputWorkers.start(_paper_mission(), workers=2) as workers:
        with pytest.raises(OSError):
            run_dir.write_run_dir(result, out, workers=workers)
    assert [p.name for p in tmp_path.iterdir()] == ["run"]
    assert [p.name for p in out.iterdir()] == ["intruder"]


@pytest.mark.parametrize("error, raised, said_first, hint", [
    (KeyboardInterrupt, "KeyboardInterrupt", "interrupted", "Ctrl-C again"),
    (RuntimeError, "OutputsError", "stopped by RuntimeError", "Ctrl-C")])
def test_an_interrupt_keeps_the_outputs_its_workers_were_writing(result, serial, tmp_path,
                                                                 monkeypatch, caplog, error,
                                                                 raised, said_first, hint):
    """Ctrl-C (or an error) while the workers write (planted as the first wait begins): the
    outputs they were writing are waited for and kept, the same bytes, and the wait is
    announced for what it is (with how to stop at once); the list names the rest as
    missing, and nothing staged is left beside the run directory."""
    from windward.export import run_dir

    def interrupted(self):
        raise error

    monkeypatch.setattr(run_dir._Handout, "until_stall", interrupted)
    out = tmp_path / "run"
    with pytest.raises(BaseException) as caught:
        run_dir.write_run_dir(result, out, workers=2)
    assert type(caught.value).__name__ == raised  # an error as any output error, at the end
    files = _files(out)
    kept = set(files) - set(run_dir.output_names()[:4]) - {run_dir.INCOMPLETE}
    assert len(kept) == 2  # the two handed out first, one per worker
    assert all(files[name] == serial[0][name] for name in kept)
    note = files[run_dir.INCOMPLETE].decode()
    assert f"not written: {error.__name__}" in note
    assert not any(f"  {name}\n" in note for name in kept)
    assert [p.name for p in tmp_path.iterdir()] == ["run"]
    said = [r.getMessage() for r in caplog.records if "output(s) being drawn" in r.message]
    assert said == [f"{said_first}: keeping the 2 output(s) being drawn "
                    f"({', '.join(sorted(kept))}); {hint} stops at once"]


def test_no_workers_where_the_pool_hides_its_processes(result, serial, tmp_path, monkeypatch):
    """A Python whose ProcessPoolExecutor keeps no ``_processes`` (the hang guard's handle on
    its workers) gets no output workers: the run directory is written in this process,
    the same bytes, instead of workers whose stall could be waited on for ever."""
    import concurrent.futures

    from windward.export import run_dir

    plain_init = concurrent.futures.ProcessPoolExecutor.__init__

    def hiding(self, *args, **kwargs):
        plain_init(self, *args, **kwargs)
        del self._processes

    monkeypatch.setattr(concurrent.futures.ProcessPoolExecutor, "__init__", hiding)
    run_dir.can_fork_workers.cache_clear()
    try:
        assert not run_dir.can_fork_workers()
        assert run_dir.OutputWorkers.start(_paper_mission(), workers=2) is None
        out = tmp_path / "run"
        run_dir.write_run_dir(result, out, workers=2)
    finally:
        monkeypatch.undo()
        run_dir.can_fork_workers.cache_clear()
    assert _files(out) == serial[0]
    assert run_dir.can_fork_workers()  # this CPython keeps them


def test_a_worker_settles_its_flight_work_out_of_later_collections():
    """After its work in flight a worker's garbage is gone (not frozen with the rest: a
    cycle such as a figure's is collected first) and what stays is frozen, out of every
    later collection. Planted: freezing without collecting keeps the garbage."""
    import gc
    import weakref

    class Node:
        pass

    def cycle():
        a, b = Node(), Node()
        a.other, b.other = b, a
        return weakref.ref(a)

    from windward.export import run_dir

    try:
        dead = cycle()
        run_dir._settle()
        assert dead() is None and gc.get_freeze_count() > 0
        gc.unfreeze()
        kept = cycle()
        gc.freeze()  # planted: what _settle does without its collection
        gc.collect()
        assert kept() is not None  # frozen garbage is never collected
    finally:
        gc.unfreeze()


def _private_dirty_kb() -> int:
    """This process's private dirty memory (kB): the pages it wrote since its fork."""
    with open("/proc/self/smaps_rollup", encoding="ascii") as fh:
        return sum(int(line.split()[1]) for line in fh if line.startswith("Private_Dirty:"))


@pytest.mark.skipif(not os.path.exists("/proc/self/smaps_rollup"), reason="Linux smaps")
def test_a_worker_does_not_copy_the_heap_it_inherits():
    """A forked output worker shares its parent's heap until it writes into it; its
    start must not (a garbage collection over the inherited objects would write into
    each). A parent holding 1.5 M more objects (~90 MB): the worker's private memory after
    its start grows by far less than that heap, against a worker forked without it.
    Planted: the initializer's collection without freezing the inherited heap first
    copies most of it."""
    from windward.export import run_dir

    def worker_dirty_kb() -> int:
        workers = run_dir.OutputWorkers.fork(1)
        try:
            return workers.submit(0, _private_dirty_kb).result(timeout=300)
        finally:
            workers.close()

    alone = worker_dirty_kb()
    heap = [(k, [k]) for k in range(750_000)]  # 1.5 M tracked objects
    heap_kb = sum(sys.getsizeof(t) + sys.getsizeof(t[1]) for t in heap) // 1024
    try:
        beside = worker_dirty_kb()
    finally:
        del heap
    assert beside - alone < heap_kb / 2, (alone, beside, heap_kb)


def test_the_working_directory_itself_can_be_the_run_directory(result, serial, tmp_path,
                                                               monkeypatch):
    """``--out .`` in an empty directory: the same files as any other run directory, in the
    working directory itself (which stays the directory this process and its shell are
    in), and nothing staged beside it."""
    from windward.export.run_dir import write_run_dir

    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    before = os.stat(".").st_ino
    write_run_dir(result, ".", workers=2)
    assert os.stat(".").st_ino == before and os.path.samefile(os.getcwd(), here)
    assert _files(here) == serial[0]
    assert [p.name for p in tmp_path.iterdir()] == ["here"]


def test_a_failed_run_in_the_working_directory_leaves_it_empty(tmp_path, monkeypatch):
    """The partial directory is staged beside the working directory (not inside it, where
    the renames would move it into itself) and goes on failure."""
    from windward.io import atomic_run_dir

    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    with pytest.raises(RuntimeError), atomic_run_dir(".") as tmp:
        assert tmp.parent == tmp_path
        (tmp / "summary.json").write_text("{}")
        raise RuntimeError("the mission failed")
    assert list(here.iterdir()) == [] and [p.name for p in tmp_path.iterdir()] == ["here"]


def test_the_working_directory_named_through_a_symlink_stays(tmp_path, monkeypatch):
    """``--out`` naming the (empty) working directory by a path through a symlink (a
    shell's logical ``$PWD``): it is still the working directory, filled in place, not
    removed and made anew (which strands this process and its shell in a deleted one)."""
    from windward.io import atomic_run_dir

    real = tmp_path / "real"
    here = real / "here"
    here.mkdir(parents=True)
    (tmp_path / "link").symlink_to(real)
    monkeypatch.chdir(here)
    before = os.stat(".").st_ino
    with atomic_run_dir(tmp_path / "link" / "here") as tmp:
        (tmp / "summary.json").write_text("{}")
    assert os.stat(".").st_ino == before and os.path.samefile(os.getcwd(), here)
    assert [p.name for p in here.iterdir()] == ["summary.json"]
    assert [p.name for p in real.iterdir()] == ["here"]


def test_filling_the_working_directory_moves_all_or_nothing(tmp_path, monkeypatch):
    """Filling the working directory in place: a name written there during the run is
    refused, not replaced, and a rename that fails halfway moves the entries before it
    back; either way the directory is as it was and the error rises."""
    from windward import io

    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    with pytest.raises(FileExistsError, match="b.json"), io.atomic_run_dir(".") as tmp:
        for name in ("a.json", "b.json", "c.json"):
            (tmp / name).write_text(name)
        (here / "b.json").write_text("theirs")
    assert {p.name: p.read_text() for p in here.iterdir()} == {"b.json": "theirs"}
    (here / "b.json").unlink()
    real_replace = os.replace

    def fails_on_the_second(src, dst):
        if Path(dst).name == "b.json":
            raise OSError(28, "No space left on device", str(dst))
        real_replace(src, dst)

    monkeypatch.setattr(io.os, "replace", fails_on_the_second)
    with pytest.raises(OSError, match="No space"), io.atomic_run_dir(".") as tmp:
        for name in ("a.json", "b.json", "c.json"):
            (tmp / name).write_text(name)
    assert list(here.iterdir()) == [] and [p.name for p in tmp_path.iterdir()] == ["here"]


def test_fig6_drawn_in_flight_needs_no_temporary_directory(result, serial, tmp_path,
                                                           monkeypatch, caplog):
    """Fig. 6, drawn by a worker while the mission runs, is drawn in memory: with no usable
    temporary directory (``tempfile``'s missing: a full or read-only /tmp) it is still drawn
    in flight, not again after the mission, and the files are those one process writes."""
    import logging
    import tempfile

    from windward.export import run_dir

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "no-such-tmp"))  # the workers too
    monkeypatch.setenv("TMPDIR", str(tmp_path / "no-such-tmp"))
    caplog.set_level(logging.WARNING, logger=run_dir.__name__)
    with run_dir.OutputWorkers.start(_paper_mission(), workers=2) as workers:
        files = _files(run_dir.write_run_dir(result, tmp_path / "run", workers=workers))
    assert not [r for r in caplog.records if "drawn again" in r.getMessage()], caplog.text
    assert files == serial[0]


def test_a_figure_drawn_in_memory_is_the_file_written(result, tmp_path):
    from windward.figures import mission

    for name in ("fig6_environment.png", "fig9_uncertainty.png"):
        path = mission.write_mission_figure(result, name, tmp_path)
        assert mission.mission_figure_bytes(result, name) == path.read_bytes(), name
