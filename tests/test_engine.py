"""The experiment engine: resume after SIGKILL, a real Dask scheduler, content-addressed ids,
one writer per directory, no silent overrides, scheduler errors.

Oracles: a clean in-process ``compare`` (workers=1, no Dask) for the killed-and-resumed
one and the one sent to a real ``dask scheduler`` + ``dask worker`` started here; a clean
sweep with the changed field file for the resumed one; the set of records on disk for
the set of tasks a resume must run. Every process is real and torn down by the test.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

import windward
from windward.experiments import (
    SweepSpec,
    compare,
    expand_tasks,
    is_wall_clock_metric,
    load_sweep,
    run_sweep,
)
from windward.scenario import ScenarioError, load_scenario

PYTHON = sys.executable
SRC = str(Path(windward.__file__).resolve().parents[1])
ENV = os.environ | {"PYTHONPATH": os.pathsep.join(
    [SRC, *filter(None, [os.environ.get("PYTHONPATH")])])}
# a small comparison: 2 strategies x 3 seeds of paper, 2 s each
COMPARE = ["compare", "paper", "--strategies", "adaptive,tour", "--seeds", "0-2",
           "--duration", "2"]


def cli(*args: str, cwd=None, timeout=180) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, "-m", "windward.cli", *args], capture_output=True, text=True,
                          env=ENV, cwd=cwd, timeout=timeout)


def n_records(out: Path) -> int:
    tasks = out / "tasks"
    return len(list(tasks.glob("[!.]*.json"))) if tasks.is_dir() else 0


def comparable_table(out: Path) -> dict:
    """comparison.json's table without the wall-clock metrics (they differ between runs)."""
    table = json.loads((out / "comparison.json").read_text())["table"]
    return {s: {m: v for m, v in cells.items() if not is_wall_clock_metric(m)}
            for s, cells in table.items()}


def comparable_rows(path: Path) -> list[dict]:
    t = pq.read_table(path)
    return t.select([c for c in t.column_names if not is_wall_clock_metric(c)]).to_pylist()


def kill_group(proc: subprocess.Popen) -> None:
    """SIGKILL the process group of ``proc`` and wait until every member is gone."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=30)
    for _ in range(200):
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.05)
    raise AssertionError("processes of the killed group are still alive")


def wait_for(predicate, proc: subprocess.Popen | None, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert proc is None or proc.poll() is None, f"the process ended before {what}"
        assert time.monotonic() < deadline, f"no {what} within {timeout_s} s"
        time.sleep(0.01)


def written_address(sched_file: Path) -> str | None:
    """The scheduler's address once its file is complete: the scheduler creates the file
    before it writes the JSON, so a file that exists may still be empty."""
    try:
        return json.loads(sched_file.read_text())["address"]
    except (FileNotFoundError, json.JSONDecodeError, KeyError):
        return None


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> Path:
    """The oracle: the same comparison run in this process, one task after another."""
    out = tmp_path_factory.mktemp("clean") / "cmp"
    comp = compare(load_scenario("paper"), ["adaptive", "tour"], "0-2", 2.0, workers=1,
                   out_dir=out)
    assert not comp.failed and sum(len(r) for r in comp.runs.values()) == 6
    return out


# --------------------------------------------------------------------------- resume, cluster


def test_compare_sigkilled_then_resumed_equals_a_clean_compare(tmp_path, clean):
    out = tmp_path / "cmp"
    args = [*COMPARE, "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen([PYTHON, "-m", "windward.cli", *args], env=ENV,
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        wait_for(lambda: n_records(out) >= 2, proc, 120, "two finished tasks")
    finally:
        kill_group(proc)
    survivors = {p.stem: p.stat().st_mtime_ns for p in (out / "tasks").glob("[!.]*.json")}
    assert 2 <= len(survivors) < 6, "the kill must land mid-way"
    assert (out / ".lock").is_file()  # left by the killed writer

    # resumed with the same arguments (in this process: the worker count is no argument of
    # the results, and 1 runs without a cluster)
    done = cli(*COMPARE, "--workers", "1", "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert "stale lock" in done.stderr  # taken over, with a warning
    assert not (out / ".lock").exists()
    after = {p.stem: p.stat().st_mtime_ns for p in (out / "tasks").glob("[!.]*.json")}
    assert len(after) == 6
    assert {k: after[k] for k in survivors} == survivors  # finished tasks did not run again
    assert comparable_table(out) == comparable_table(clean)
    assert comparable_rows(out / "results.parquet") == comparable_rows(clean / "results.parquet")
    assert (out / "comparison.md").read_text().splitlines()[0] == \
        (clean / "comparison.md").read_text().splitlines()[0]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_compare_on_a_real_scheduler_equals_a_local_run(tmp_path, clean):
    sched_file = tmp_path / "scheduler.json"
    port = _free_port()
    scheduler = subprocess.Popen(
        [PYTHON, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port",
         str(port), "--no-dashboard", "--scheduler-file", str(sched_file)],
        env=ENV, cwd=tmp_path, start_new_session=True, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)
    worker = None
    try:
        wait_for(lambda: written_address(sched_file) is not None, scheduler, 60,
                 "scheduler file")
        worker = subprocess.Popen(
            [PYTHON, "-m", "distributed.cli.dask_worker", "--scheduler-file", str(sched_file),
             "--nthreads", "1", "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1",
             "--local-directory", str(tmp_path / "dask")],
            env=ENV, cwd=tmp_path, start_new_session=True, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL)
        address = written_address(sched_file)
        assert address == f"tcp://127.0.0.1:{port}"
        out = tmp_path / "cmp"
        done = cli(*COMPARE, "--scheduler", address, "--out", str(out))
        assert done.returncode == 0, done.stderr
        assert comparable_table(out) == comparable_table(clean)
        assert comparable_rows(out / "results.parquet") == comparable_rows(
            clean / "results.parquet")
    finally:
        for proc in (worker, scheduler):
            if proc is not None:
                kill_group(proc)


@pytest.mark.parametrize(("address", "needle"), [
    ("not-an-address", "is not a scheduler address"),
    ("tcp://127.0.0.1:0", "is not a scheduler address"),
    ("tcp://127.0.0.1:{free}", "cannot connect to"),
])
def test_bad_scheduler_one_line_exit_2(tmp_path, address, needle, capsys):
    from windward.cli import main

    out = tmp_path / "o"
    start = time.monotonic()
    code = main(["compare", "crossing", "--seeds", "0-1", "--duration", "1", "--out", str(out),
                 "--scheduler", address.format(free=_free_port())])
    assert code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("windward compare: error: --scheduler: ")
    assert needle in lines[0]
    assert time.monotonic() - start < 60  # the connect timeout is short
    assert not out.exists()  # nothing ran: the directory it made is gone


# --------------------------------------------------------------------------- identity


def _grid_scenario(tmp_path: Path, paper_data_crossing: dict) -> Path:
    rng = np.random.default_rng(3)
    for name in ("a", "b"):  # 21 x 11 samples every 1 m: the crossing's 20 x 10 m world
        np.save(tmp_path / f"{name}.npy", rng.normal(0.0, 0.4, (21, 11, 2)))
    data = paper_data_crossing | {"name": "gridded"}
    data["field"] = {"components": [{"type": "grid", "path": "a.npy", "origin": [0.0, 0.0],
                                     "spacing_m": 1.0}]}
    path = tmp_path / "gridded.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture
def crossing_data() -> dict:
    from importlib import resources

    return yaml.safe_load((resources.files("windward") / "scenarios" / "crossing.yaml")
                          .read_text(encoding="utf-8"))


def test_a_changed_field_file_reruns_exactly_its_tasks(tmp_path, crossing_data):
    scenario = _grid_scenario(tmp_path, crossing_data)
    files = [str(tmp_path / "a.npy"), str(tmp_path / "b.npy")]
    spec = SweepSpec.model_validate({
        "name": "fields", "base": str(scenario), "grid": {"field.components.0.path": files},
        "strategies": ["adaptive"], "seeds": "0-1", "duration": 1.0})
    out = tmp_path / "out"
    first = run_sweep(spec, out, workers=1)
    assert (first.n_ran, first.n_failed) == (4, 0)
    before = {p.stem: p.stat().st_mtime_ns for p in (out / "tasks").glob("[!.]*.json")}

    # the same bytes written again (a new mtime): nothing reruns
    (tmp_path / "b.npy").write_bytes((tmp_path / "b.npy").read_bytes())
    same = run_sweep(spec, out, workers=1)
    assert (same.n_ran, same.n_skipped) == (0, 4)

    # other bytes at the same path: exactly the two tasks reading b.npy rerun
    np.save(tmp_path / "b.npy", np.random.default_rng(4).normal(0.0, 0.4, (21, 11, 2)))
    again = run_sweep(spec, out, workers=1)
    tasks = expand_tasks(spec)
    assert (again.n_ran, again.n_skipped) == (2, 2)
    kept = {t.task_id for t in tasks if t.params["field.components.0.path"] == files[0]}
    assert kept <= set(before) and not (set(before) - kept) & {t.task_id for t in tasks}
    now = {p.stem: p.stat().st_mtime_ns for p in (out / "tasks").glob("[!.]*.json")}
    assert {k: now[k] for k in kept} == {k: before[k] for k in kept}
    # the table holds the new results only, as a clean sweep with the new file does
    clean = run_sweep(spec, tmp_path / "clean", workers=1)
    assert comparable_rows(again.results_path) == comparable_rows(clean.results_path)
    assert [r["task_id"] for r in again.table.to_pylist()] == [t.task_id for t in tasks]


def test_task_id_covers_version_and_strategy_and_seed(monkeypatch):
    from windward.experiments import task_id_of

    s = load_scenario("crossing")
    base = task_id_of(s, "adaptive", 0, 1.0)
    assert task_id_of(s, "tour", 0, 1.0) != base
    assert task_id_of(s, "adaptive", 1, 1.0) != base
    assert task_id_of(s, "adaptive", 0, 2.0) != base
    monkeypatch.setattr(windward, "__version__", windward.__version__ + ".post1")
    assert task_id_of(s, "adaptive", 0, 1.0) != base


# --------------------------------------------------------------------------- one writer, arguments


def test_a_second_writer_is_refused_and_a_stale_lock_taken_over(tmp_path, caplog):
    from windward.cli import main

    out = tmp_path / "cmp"
    first = subprocess.Popen(  # a long comparison, in-process: holds the lock for minutes
        [PYTHON, "-m", "windward.cli", "compare", "paper", "--seeds", "0-1", "--duration",
         "600", "--workers", "1", "--out", str(out)],
        env=ENV, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for((out / ".lock").is_file, first, 60, "lock")
        second = cli("compare", "paper", "--seeds", "0-1", "--duration", "600", "--out",
                     str(out))
        assert second.returncode == 2, second.stderr
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1 and f"is being written by pid {first.pid} on " \
            f"{socket.gethostname()}" in lines[0] and "--out: " in lines[0]
        assert first.poll() is None  # the first writer is undisturbed
    finally:
        kill_group(first)
    # the killed writer's lock is stale now: a resume takes it over
    assert (out / ".lock").is_file()
    with caplog.at_level(logging.WARNING, "windward"):
        assert main(["compare", "paper", "--seeds", "0-1", "--duration", "1", "--out",
                     str(out), "--force", "--workers", "1"]) == 0
    assert "taking over the stale lock" in caplog.text and "--force" in caplog.text


def test_a_lock_of_another_host_is_refused(tmp_path):
    from windward.experiments.lock import OutDirBusy, acquire

    (tmp_path / ".lock").write_text(json.dumps({"pid": 1, "host": "elsewhere.invalid",
                                                "started": "then", "command": "windward"}))
    with pytest.raises(OutDirBusy, match="pid 1 on elsewhere.invalid.*remove the lock"):
        acquire(tmp_path, "test")


def test_resume_with_other_arguments_is_refused_unless_force(tmp_path, capsys):
    from windward.cli import main

    out = tmp_path / "cmp"
    base = ["compare", "crossing", "--strategies", "adaptive", "--seeds", "0-1", "--duration",
            "1", "--workers", "1", "--out", str(out)]
    assert main(base) == 0
    table = (out / "results.parquet").read_bytes()
    capsys.readouterr()
    assert main([a if a != "0-1" else "0-2" for a in base]) == 2
    line = capsys.readouterr().err.strip()
    assert "--out: " in line and "seeds" in line and "--force" in line and "\n" not in line
    assert (out / "results.parquet").read_bytes() == table  # not overwritten
    assert main([*(a if a != "0-1" else "0-2" for a in base), "--force"]) == 0
    assert pq.read_table(out / "results.parquet").column("seed").to_pylist() == [0, 1, 2]
    assert n_records(out) == 3  # the old records went with the start-over


def test_foreign_directory_is_refused(tmp_path, capsys):
    from windward.cli import main

    (tmp_path / "notes.txt").write_text("mine")
    assert main(["compare", "crossing", "--seeds", "0-1", "--out", str(tmp_path),
                 "--force"]) == 2
    assert "holds no experiment.json" in capsys.readouterr().err
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_repeated_seeds_refused_before_anything_is_written(tmp_path):
    with pytest.raises(ScenarioError, match="seeds repeat"):
        compare(load_scenario("crossing"), ["adaptive"], [1, 1], 1.0, out_dir=tmp_path / "o")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("data", "needle"), [
    ({"grid": {"mission.duration_s": [5, 10]}, "duration": 3}, "duration: 3, which would win"),
    ({"zip": {"mission.seed": [1, 2]}}, "replaced by the sweep's seeds"),
    ({"set": {"mission.duration_s": 5}, "duration": 3}, "mission.duration_s is set"),
])
def test_sweep_overrides_that_would_be_ignored_are_errors(write_yaml, data, needle):
    with pytest.raises(ScenarioError, match=needle):
        load_sweep(write_yaml({"base": "paper"} | data, "s.yaml"))


@pytest.mark.parametrize("args", [
    ["compare", "crossing", "--seeds", "0-1", "--duration", "2", "--set",
     "mission.duration_s=5"],
    ["paper", "--seeds", "0-1", "--set", "mission.seed=4"],
])
def test_cli_overrides_that_would_be_ignored_are_errors(args, tmp_path, capsys):
    from windward.cli import main

    assert main([*args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "wins" in err[0] and "--set: mission." in err[0]
    assert not (tmp_path / "o").exists()


def test_progress_bar_counts_tasks_with_an_eta(tmp_path, monkeypatch):
    import io

    from windward.cli.common import TaskBar
    from windward.experiments.engine import EngineProgress

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    err = Tty()
    monkeypatch.setattr(sys, "stderr", err)
    bar = TaskBar("demo")
    bar(EngineProgress(2, 5, 2, 0))
    bar(EngineProgress(3, 5, 2, 0, {"error": None}))
    bar(EngineProgress(4, 5, 2, 1, {"error": "RuntimeError: x", "strategy": "tour", "seed": 3}))
    bar.bar.bar.refresh()
    text = err.getvalue()
    bar.close()
    assert "4/5" in text and "<" in text  # done/total and the remaining-time estimate
    assert "run failed (strategy=tour seed=3): RuntimeError: x" in text


def test_records_hold_the_series_the_figure_draws(clean):
    rec = json.loads(next((clean / "tasks").glob("[!.]*.json")).read_text())
    series = pq.read_table(clean / "tasks" / rec["series"])
    m = len(load_scenario("paper").targets)
    assert series.column_names == ["t", *(f"target_uncertainty.{j}" for j in range(m))]
    assert series.column("t").to_pylist()[-1] == pytest.approx(2.0)
    assert rec["summary"]["routing_iterations"] == len(rec["per_iteration"]["edge_cost_error"])
