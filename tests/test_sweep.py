"""Sweeps: schema, task expansion, Dask bookkeeping (resume, kill, worker count), CLI errors.

Oracles: a brute-force enumeration of the grid x zip, direct in-process calls of
the runner (no Dask, no bookkeeping) for the expected table, the set of task
records present after a SIGKILL for the set of tasks a resume must run, and
``run_mission`` called directly for the real-mission rows.

The bookkeeping tests inject a cheap deterministic runner (the only place a
runner is injected); the end-to-end tests run real short missions.
"""

from __future__ import annotations

import functools
import itertools
import json
import logging
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from windward.experiments import (
    SweepSpec,
    expand_tasks,
    is_wall_clock_metric,
    load_sweep,
    narrow_sweep,
    parse_seeds,
    read_records,
    run_sweep,
)
from windward.scenario import ScenarioError, load_scenario

STRATEGIES = ("adaptive", "tour", "random")
PYTHON = sys.executable


def _mission_import_error() -> str | None:
    try:
        from windward.sim.mission import run_mission  # noqa: F401
    except Exception as exc:  # noqa: BLE001 - any import failure means: not there yet
        return f"{type(exc).__name__}: {exc}"
    return None


MISSION_MISSING = _mission_import_error()
needs_mission = pytest.mark.skipif(
    MISSION_MISSING is not None,
    reason=f"waits for windward.mission.run_mission to import ({MISSION_MISSING})",
)


# --------------------------------------------------------------------------- helpers


def fake_runner(scenario, strategy, seed, duration, run_dir):
    """Deterministic stand-in for a mission (bookkeeping tests only)."""
    delta = scenario.routing.delta
    if strategy == "tour" and seed == 1 and delta == 20:
        raise RuntimeError("planned failure")
    rng = np.random.default_rng([seed, int(delta), STRATEGIES.index(strategy)])
    time.sleep(float(rng.uniform(0.0, 0.03)))  # tasks finish out of submission order
    if seed == 2:
        logging.getLogger("windward.fake").warning("seed 2 is noisy")
    if run_dir is not None:
        run_dir.mkdir()
        (run_dir / "summary.json").write_text("{}")
    return {
        "score": float(delta * (seed + 1) + rng.normal()),
        "per_target": [delta, seed + 0.5],
        "count": seed,
        "ok": strategy == "adaptive",
        "label": "not a number",
        "seed": 999,  # the sweep's own column wins
        "wall_time_s": time.perf_counter(),
    }


def logging_runner(log_path, scenario, strategy, seed, duration, run_dir):
    with open(log_path, "a") as fh:
        fh.write(f"{scenario.routing.delta:g} {strategy} {seed}\n")
    return fake_runner(scenario, strategy, seed, duration, run_dir)


def expected_row(delta, strategy, seed):
    """The row the table must hold, from a direct call (None for the planned failure)."""
    scenario = load_scenario("paper", [f"routing.delta={delta}"])
    try:
        s = fake_runner(scenario, strategy, seed, None, None)
    except RuntimeError:
        return None
    return {"routing.delta": delta, "strategy": strategy, "seed": seed, "score": s["score"],
            "per_target.0": s["per_target"][0], "per_target.1": s["per_target"][1],
            "count": seed, "ok": int(strategy == "adaptive")}


def comparable(table):
    """Rows without wall-clock columns."""
    keep = [c for c in table.column_names if not is_wall_clock_metric(c)]
    return table.select(keep).to_pylist()


def small_spec(**extra) -> SweepSpec:
    data = {"name": "small", "base": "paper", "grid": {"routing.delta": [10, 20]},
            "strategies": ["adaptive", "tour"], "seeds": "0-2"} | extra
    return SweepSpec.model_validate(data)


@pytest.fixture(scope="module")
def scheduler():
    """One 2-process LocalCluster shared by the bookkeeping tests (saves start-ups)."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster:
        yield cluster.scheduler_address


# --------------------------------------------------------------------------- schema


@pytest.mark.parametrize(("text", "seeds"), [
    ("0-3", (0, 1, 2, 3)), ("7", (7,)), (" 5 - 6 ", (5, 6)), ("1,5, 2", (1, 5, 2)),
    (4, (4,)), ([3, 1], (3, 1)),
])
def test_parse_seeds(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("bad", ["3-1", "-1", "a-b", "1,,2", [1, 1], True, [1.5], "", 2**32])
def test_parse_seeds_rejects(bad):
    with pytest.raises(ScenarioError, match=r"^--seeds: "):
        parse_seeds(bad, "--seeds")


def test_bundled_center_noise():
    spec = load_sweep("center-noise")
    tasks = expand_tasks(spec)
    assert spec.base == "paper-center3x"
    assert len(tasks) == 4 * 2 * 10
    assert {t.strategy for t in tasks} == {"tour", "adaptive"}
    assert sorted({t.seed for t in tasks}) == list(range(10))
    key = "belief.process_noise_regions.0.multiplier"
    for t in tasks:
        assert t.scenario.belief.process_noise_regions[0].multiplier == t.params[key]
    assert sorted({t.params[key] for t in tasks}) == [1, 2, 3, 5]
    assert len({t.task_id for t in tasks}) == len(tasks)


def test_grid_times_zip_matches_brute_force():
    grid = {"routing.delta": [5, 10, 15], "routing.beta": [0.5, 1.0]}
    zipped = {"mission.replan_period_s": [0.5, 1.0], "routing.k_nearest": [3, 5]}
    spec = SweepSpec.model_validate({"base": "paper", "grid": grid, "zip": zipped,
                                     "strategies": ["tour"], "seeds": [4]})
    brute = [
        {"routing.delta": d, "routing.beta": b, "mission.replan_period_s": r,
         "routing.k_nearest": k}
        for d, b in itertools.product(grid["routing.delta"], grid["routing.beta"])
        for r, k in zip(zipped["mission.replan_period_s"], zipped["routing.k_nearest"],
                        strict=True)
    ]
    tasks = expand_tasks(spec)
    assert [t.params for t in tasks] == brute
    for t in tasks:
        s = t.scenario
        assert (s.routing.delta, s.routing.beta, s.mission.replan_period_s,
                s.routing.k_nearest) == tuple(t.params.values())


@pytest.mark.parametrize(("data", "path", "reason"), [
    ({"gird": {}}, "gird", "unknown key"),
    ({"zip": {"routing.delta": [1, 2], "routing.beta": [1]}}, "", "one length"),
    ({"grid": {"routing.delta": [1]}, "zip": {"routing.delta": [2]}}, "", "both grid and zip"),
    ({"strategies": ["adaptive", "greedy"]}, "strategies.1", "adaptive"),
    ({"strategies": []}, "strategies", "at least 1"),
    ({"seeds": "9-2"}, "seeds", "empty"),
    ({"grid": {"routing.delta": []}}, "grid", "empty list"),
    ({"grid": {"routing..delta": [1]}}, "grid", "dotted scenario key"),
    ({"grid": {"routing.delta": 3}}, "grid.routing.delta", "valid list"),
    ({"duration": -5}, "duration", "greater than 0"),
])
def test_sweep_file_errors_name_the_field(write_yaml, data, path, reason):
    file = write_yaml({"base": "paper"} | data, "bad.yaml")
    with pytest.raises(ScenarioError) as info:
        load_sweep(file)
    assert info.value.path == path
    assert reason in info.value.reason


@pytest.mark.parametrize(("text", "reason"), [
    ("base: [unclosed", "not valid YAML"), ("- a\n- b\n", "must be a mapping"), ("", "empty"),
])
def test_unreadable_sweep_files(write_yaml, text, reason):
    with pytest.raises(ScenarioError, match=reason):
        load_sweep(write_yaml(text, "bad.yaml"))


def test_base_resolves_next_to_the_sweep_file(tmp_path, paper_data, write_yaml):
    write_yaml(paper_data | {"name": "mine"}, "sub/mine.yaml")
    spec = load_sweep(write_yaml({"base": "mine.yaml", "seeds": 1}, "sub/s.yaml"))
    assert Path(spec.base) == tmp_path / "sub" / "mine.yaml"
    assert expand_tasks(spec)[0].scenario.name == "mine"


@pytest.mark.parametrize(("grid", "path"), [
    ({"routing.delta": [10, -1]}, "routing.delta"),
    ({"routing.deltaa": [1]}, "routing.deltaa"),
    ({"team.starts.7": [[1, 1]]}, "team.starts.7"),
])
def test_bad_override_fails_before_any_run(tmp_path, grid, path):
    spec = small_spec(grid=grid)
    out = tmp_path / "out"
    with pytest.raises(ScenarioError) as info:
        run_sweep(spec, out, runner=fake_runner)
    assert info.value.path == path
    assert "sweep point" in info.value.reason
    assert not out.exists()  # nothing started, nothing written


def test_task_ids_are_stable_and_content_addressed(tmp_path):
    tasks = expand_tasks(small_spec())
    ids = [t.task_id for t in tasks]
    assert len(set(ids)) == len(ids)
    # a different process (another hash seed) derives the same ids
    code = ("from windward.experiments import SweepSpec, expand_tasks; import json; "
            "s = SweepSpec.model_validate(json.loads(input())); "
            "print(json.dumps([t.task_id for t in expand_tasks(s)]))")
    data = json.dumps({"name": "small", "base": "paper", "grid": {"routing.delta": [10, 20]},
                       "strategies": ["adaptive", "tour"], "seeds": "0-2"})
    env = os.environ | {"PYTHONHASHSEED": "123"}
    out = subprocess.run([PYTHON, "-c", code], input=data, capture_output=True, text=True,
                         env=env, check=True)
    assert json.loads(out.stdout) == ids
    # names do not matter, content does: a renamed sweep keeps its ids ...
    assert [t.task_id for t in expand_tasks(small_spec(name="other"))] == ids
    # ... a fixed override or a duration changes every id
    changed = [t.task_id for t in expand_tasks(small_spec(set={"mission.dt_s": 0.02}))]
    assert not set(changed) & set(ids)
    assert not {t.task_id for t in expand_tasks(small_spec(duration=5))} & set(ids)


def test_equal_points_are_refused():
    with pytest.raises(ScenarioError, match="same run"):
        expand_tasks(small_spec(grid={"routing.delta": [10, 10.0]}))


def test_narrow_sweep():
    spec = SweepSpec.model_validate({
        "base": "paper", "grid": {"routing.delta": [10, 20]},
        "zip": {"routing.beta": [0.5, 1.0], "routing.k_nearest": [3, 5]}, "seeds": "0-9"})
    n = narrow_sweep(spec, "2-3", ["routing.delta=30", "routing.beta=1.0",
                                  "mission.duration_s=5"])
    assert n.seeds == (2, 3)
    assert n.grid == {"routing.delta": [30]}
    assert n.zipped == {"routing.beta": [1.0], "routing.k_nearest": [5]}
    tasks = expand_tasks(n)
    assert len(tasks) == 2
    assert all(t.scenario.mission.duration_s == 5 and t.scenario.routing.k_nearest == 5
               for t in tasks)
    with pytest.raises(ScenarioError, match=r"^--set: .*not among the zip values"):
        narrow_sweep(spec, None, ["routing.beta=2"])
    with pytest.raises(ScenarioError, match=r"^--seeds: "):
        narrow_sweep(spec, "x", [])


# --------------------------------------------------------------------------- bookkeeping on Dask


def test_sweep_table_matches_direct_calls(tmp_path, scheduler):
    spec = small_spec()
    res = run_sweep(spec, tmp_path, scheduler=scheduler, runner=fake_runner)
    tasks = expand_tasks(spec)
    assert (res.n_tasks, res.n_ran, res.n_skipped, res.n_failed) == (12, 12, 0, 1)
    rows = res.table.to_pylist()
    assert [r["task_id"] for r in rows] == [t.task_id for t in tasks]  # task order
    for task, row in zip(tasks, rows, strict=True):
        want = expected_row(task.params["routing.delta"], task.strategy, task.seed)
        if want is None:
            assert row["error"] == "RuntimeError: planned failure"
            assert row["score"] is None and row["count"] is None
        else:
            assert row["error"] is None
            assert {k: row[k] for k in want} == want
            assert row["warnings"] == (task.seed == 2)  # counted, not printed
    assert "label" not in res.table.column_names
    assert pq.read_table(res.results_path).equals(res.table)
    assert sorted(p.stem for p in (tmp_path / "tasks").glob("*.json")) == sorted(
        t.task_id for t in tasks)
    assert not list(tmp_path.rglob("*.tmp"))
    text = res.summary_path.read_text()
    assert "## score" in text and "tour − adaptive (paired)" in text
    assert "RuntimeError: planned failure" in text
    assert res.figure_path.stat().st_size > 0


def test_resume_runs_only_missing_and_failed(tmp_path, scheduler):
    spec = small_spec()
    first = run_sweep(spec, tmp_path, scheduler=scheduler, runner=fake_runner)
    tasks = expand_tasks(spec)
    lost = [tasks[0], tasks[7]]
    for t in lost:
        (tmp_path / "tasks" / f"{t.task_id}.json").unlink()
    log = tmp_path / "calls.log"
    again = run_sweep(spec, tmp_path, scheduler=scheduler,
                      runner=functools.partial(logging_runner, log))
    failed = [t for t in tasks if expected_row(t.params["routing.delta"], t.strategy,
                                               t.seed) is None]
    calls = sorted(log.read_text().splitlines())
    assert calls == sorted(f"{t.params['routing.delta']:g} {t.strategy} {t.seed}"
                           for t in lost + failed)
    assert (again.n_ran, again.n_skipped) == (len(lost) + len(failed), 12 - 3)
    assert comparable(again.table) == comparable(first.table)


def test_keep_runs(tmp_path, scheduler):
    spec = small_spec(seeds=[0], strategies=["adaptive"])
    res = run_sweep(spec, tmp_path, scheduler=scheduler, runner=fake_runner, keep_runs=True)
    tasks = expand_tasks(spec)
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == sorted(
        t.task_id for t in tasks)
    # a run directory lost => its task is not finished, whatever its record says
    (tmp_path / "runs" / tasks[1].task_id / "summary.json").unlink()
    (tmp_path / "runs" / tasks[1].task_id).rmdir()
    again = run_sweep(spec, tmp_path, scheduler=scheduler, runner=fake_runner, keep_runs=True)
    assert (again.n_ran, again.n_skipped) == (1, 1)
    assert comparable(again.table) == comparable(res.table)


KILL_SCRIPT = textwrap.dedent("""
    import sys, time
    from windward.experiments import load_sweep, run_sweep

    def slow(scenario, strategy, seed, duration, run_dir):
        time.sleep(0.3)
        return {"score": scenario.routing.delta * (seed + 1) + (strategy == "tour")}

    if __name__ == "__main__":
        run_sweep(load_sweep(sys.argv[1]), sys.argv[2], workers=2, runner=slow,
                  rebuild_every_s=0.0)
""")


def n_records(out) -> int:
    """Finished task records under ``out/tasks`` (not the hidden temporary files of a write
    in progress)."""
    tasks = Path(out) / "tasks"
    return len([p for p in tasks.glob("[!.]*.json")]) if tasks.is_dir() else 0


def _kill_group_when(proc, predicate, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert proc.poll() is None, "the sweep ended before it could be interrupted"
        assert time.monotonic() < deadline, "the sweep made no progress"
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    for _ in range(200):  # wait until every worker of the group is gone
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.05)
    raise AssertionError("processes of the killed sweep are still alive")


def test_sigkill_then_resume_loses_and_duplicates_nothing(tmp_path, scheduler, write_yaml):
    data = {"name": "kill", "base": "paper", "grid": {"routing.delta": [10, 20, 30]},
            "strategies": ["adaptive", "tour"], "seeds": "0-2"}
    sweep_file = write_yaml(data, "kill.yaml")
    script = tmp_path / "kill_me.py"
    script.write_text(KILL_SCRIPT)
    out = tmp_path / "out"
    tasks = expand_tasks(load_sweep(sweep_file))
    proc = subprocess.Popen([PYTHON, str(script), str(sweep_file), str(out)],
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    _kill_group_when(proc, lambda: n_records(out) >= 4)

    survivors = read_records(out, tasks)
    assert 4 <= len(survivors) < len(tasks)
    assert not [p for p in (out / "tasks").iterdir() if p.suffix == ".json"
                and not p.name.startswith(".") and p.stem not in survivors]  # no torn record
    if (out / "results.parquet").exists():  # the periodic table is complete, if there
        partial = pq.read_table(out / "results.parquet").to_pylist()
        ids = [r["task_id"] for r in partial]
        assert len(ids) == len(set(ids)) and set(ids) <= set(survivors)
        assert all(r["score"] is not None and r["error"] is None for r in partial)

    log = tmp_path / "calls.log"
    res = run_sweep(load_sweep(sweep_file), out, scheduler=scheduler,
                    runner=functools.partial(logging_runner, log))
    missing = [t for t in tasks if t.task_id not in survivors]
    assert sorted(log.read_text().splitlines()) == sorted(
        f"{t.params['routing.delta']:g} {t.strategy} {t.seed}" for t in missing)
    rows = res.table.to_pylist()
    assert [r["task_id"] for r in rows] == [t.task_id for t in tasks]
    for t, r in zip(tasks, rows, strict=True):
        if t.task_id in survivors:  # written by the killed run's own runner
            want = t.params["routing.delta"] * (t.seed + 1) + (t.strategy == "tour")
            assert r["score"] == want
        else:
            want = expected_row(t.params["routing.delta"], t.strategy, t.seed)
            assert r["score"] == (None if want is None else want["score"])


INTERRUPT_SCRIPT = textwrap.dedent("""
    import signal, sys, time
    from windward.experiments import load_sweep, run_sweep

    def slow(scenario, strategy, seed, duration, run_dir):
        time.sleep(0.3)
        return {"score": float(seed)}

    if __name__ == "__main__":
        signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal
        try:
            run_sweep(load_sweep(sys.argv[1]), sys.argv[2], workers=2, runner=slow)
        except KeyboardInterrupt:
            sys.exit(130)
""")


def test_ctrl_c_saves_every_finished_task(tmp_path, write_yaml):
    sweep_file = write_yaml({"base": "paper", "seeds": "0-29"}, "s.yaml")
    script = tmp_path / "interrupt_me.py"
    script.write_text(INTERRUPT_SCRIPT)
    out = tmp_path / "out"
    proc = subprocess.Popen([PYTHON, str(script), str(sweep_file), str(out)],
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while n_records(out) < 3:
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err  # the workers ignore SIGINT; the client shuts down
    tasks = expand_tasks(load_sweep(sweep_file))
    records = read_records(out, tasks)
    table = pq.read_table(out / "results.parquet").to_pylist()
    assert 3 <= len(records) < len(tasks)
    assert sorted(r["task_id"] for r in table) == sorted(records)  # the table is up to date
    assert all(r["error"] is None for r in table)


# --------------------------------------------------------------------------- CLI


def _cli(args, cwd):
    return subprocess.run([PYTHON, "-m", "windward.cli", "sweep", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=120)


@pytest.mark.parametrize(("content", "args", "needle"), [
    ({"base": "paper", "gird": {}}, [], "gird: unknown key"),
    ({"base": "paper", "grid": {"routing.delta": [10, -1]}}, [], "routing.delta:"),
    (None, [], "no sweep file or bundled sweep"),
])
def test_cli_bad_sweep_file_exit_2_one_line(tmp_path, write_yaml, content, args, needle):
    path = write_yaml(content, "s.yaml") if content is not None else tmp_path / "none.yaml"
    proc = _cli([str(path), *args], tmp_path)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1
    assert needle in proc.stderr
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize(("args", "needle"), [
    (["--seeds", "5-1"], "--seeds: "),
    (["--set", "routing.delta"], "--set: "),
    (["--set", "routing.delta=-3"], "routing.delta: "),
    (["--workers", "0"], "--workers: "),
])
def test_cli_bad_arguments_exit_2_one_line(tmp_path, capsys, args, needle):
    from windward.cli import main

    assert main(["sweep", "center-noise", "--out", str(tmp_path / "o"), *args]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and needle in err
    assert not (tmp_path / "o").exists()


def test_cli_out_is_a_file(tmp_path, capsys):
    from windward.cli import main

    (tmp_path / "f").write_text("")
    assert main(["sweep", "center-noise", "--out", str(tmp_path / "f")]) == 2
    assert "--out: " in capsys.readouterr().err


def test_cli_help_lists_every_option():
    proc = subprocess.run([PYTHON, "-m", "windward.cli", "sweep", "--help"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.startswith("usage: windward sweep")
    text = proc.stdout
    for opt in ("SWEEP", "--seeds", "--set", "--workers", "--scheduler", "--out",
                "--keep-runs"):
        assert opt in text


# --------------------------------------------------------------------------- real missions

REAL = {"name": "tiny", "base": "paper", "grid": {"routing.delta": [10, 20]},
        "strategies": ["adaptive", "tour"], "seeds": "0-1", "duration": 4.0}


@needs_mission
def test_real_missions_two_workers_match_direct_runs_and_one_worker(tmp_path):
    from windward.sim.mission import run_mission

    spec = SweepSpec.model_validate(REAL)
    two = run_sweep(spec, tmp_path / "two", workers=2)
    assert two.table.num_rows == 8 and two.n_failed == 0, two.table.column("error")
    one = run_sweep(spec, tmp_path / "one", workers=1)
    assert comparable(one.table) == comparable(two.table)
    task = expand_tasks(spec)[5]
    direct = run_mission(task.scenario, task.strategy, task.seed, task.duration).summary
    row = two.table.to_pylist()[5]
    for key in ("mean_target_uncertainty", "edge_cost_error_first", "collisions",
                "routing_iterations", "sim_time_s"):
        assert row[key] == direct[key]
    for j, v in enumerate(direct["per_target_mean_uncertainty"]):
        assert row[f"per_target_mean_uncertainty.{j}"] == v


@needs_mission
def test_real_missions_cli_killed_and_resumed(tmp_path, write_yaml):
    sweep_file = write_yaml(REAL | {"seeds": "0-2"}, "tiny.yaml")
    out = tmp_path / "out"
    args = [str(sweep_file), "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen([PYTHON, "-m", "windward.cli", "sweep", *args], cwd=tmp_path,
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    _kill_group_when(proc, lambda: n_records(out) >= 2, timeout_s=120)
    tasks = expand_tasks(load_sweep(sweep_file))
    survivors = read_records(out, tasks)
    before = {tid: (out / "tasks" / f"{tid}.json").stat().st_mtime_ns for tid in survivors}
    done = _cli(args, tmp_path)
    assert done.returncode == 0, done.stderr
    assert f"{len(tasks) - len(survivors)} runs now, {len(survivors)} earlier" in done.stdout
    after = {tid: (out / "tasks" / f"{tid}.json").stat().st_mtime_ns for tid in survivors}
    assert after == before  # finished tasks were not run again
    table = pq.read_table(out / "results.parquet")
    assert [r["task_id"] for r in table.to_pylist()] == [t.task_id for t in tasks]
    assert table.column("error").null_count == len(tasks)
    assert (out / "summary.md").is_file() and (out / "figures" / "sweep.png").is_file()
    summary = yaml.safe_load((out / "sweep.yaml").read_text())
    assert summary["name"] == "tiny"


# --------------------------------------------------------------------------- old import path


def test_windward_sweep_shim_warns_and_reexports_the_same_objects():
    import windward.experiments as experiments
    import windward.sweep as old

    for name in ("run_sweep", "load_sweep", "SweepSpec", "parse_seeds", "expand_tasks"):
        with pytest.warns(DeprecationWarning, match=f"windward.experiments.{name}"):
            assert getattr(old, name) is getattr(experiments, name)
    with pytest.raises(AttributeError):
        old.no_such_name  # noqa: B018 - the attribute access is the test


@pytest.mark.parametrize(("text", "seeds"), [("0-2,7", (0, 1, 2, 7)), ("4,0-1", (4, 0, 1))])
def test_parse_seeds_mixes_ranges_and_lists(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("bad", ["0-3,2", "0-2,1-4", "5,5"])
def test_parse_seeds_rejects_repeats_across_items(bad):
    with pytest.raises(ScenarioError, match=r"^--seeds: seeds repeat"):
        parse_seeds(bad, "--seeds")
