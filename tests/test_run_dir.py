"""The run directory's writers: Parquet columns, the order and content of the outputs.

``arrow_column`` (the pandas-free Parquet column) is checked against
``pyarrow.array`` itself on every dtype a time series holds and a few it does not.
"""

from __future__ import annotations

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
    draw from the inherited result exactly what this process draws); the files are those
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
def test_a_failing_output_keeps_the_records(result, tmp_path, monkeypatch, workers):
    """An output that raises (in this process or a forked worker) raises OutputsError
    naming it, and the records are in the directory, complete: the summary equals the
    result's, the time series has its rows; the other outputs are whole or absent."""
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
    with pytest.raises(run_dir.OutputsError, match="planted figure failure"):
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
    by the pool), and no task writes a file that is not listed; the outputs are handed out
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
    main = {line.split()[1] for line in log.read_text().splitlines()[:4]}
    assert main == {str(os.getpid())}  # the records: this process, first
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


def test_a_failing_output_with_started_workers_keeps_the_records(result, tmp_path,
                                                                 monkeypatch):
    """A failing output among started workers: OutputsError, the records complete, the list
    of what is missing; the workers are left usable for closing (no output hangs)."""
    from windward.export import run_dir
    from windward.figures import mission as mission_figures

    def broken(*args, **kwargs):
        raise RuntimeError("planted figure failure")

    monkeypatch.setattr(mission_figures, "MISSION_FIGURES", tuple(
        (n, broken if n == "fig10_separation.png" else f)
        for n, f in mission_figures.MISSION_FIGURES))
    out = tmp_path / "run"
    with run_dir.OutputWorkers.start(_paper_mission(), workers=2) as workers:
        with pytest.raises(run_dir.OutputsError, match="planted figure failure"):
            run_dir.write_run_dir(result, out, workers=workers)
    for name in ("scenario.yaml", "summary.json", "timeseries.parquet", "events.json"):
        assert (out / name).is_file()
    assert not (out / "figures" / "fig10_separation.png").exists()
    assert not [p for p in out.rglob("*") if p.name.startswith(".")]  # no partial file
    assert "  figures/fig10_separation.png\n" in (out / run_dir.INCOMPLETE).read_text()
