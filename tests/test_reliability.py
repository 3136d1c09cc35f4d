"""Reliability contract of issue 12: files, names, CLI numbers, ranges, budgets,
reachability, the record, write failures and non-finite states.

Each "example found" of the issue is a test here (named after it); each class of
bad input has a test beside it. Oracles: the OS (``stat``, real devices, pipes,
symlinks), PyYAML's composer (line numbers), an independent flood fill for
reachability, and a second run of the recorded scenario for the record.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from windward.cli import main
from windward.scenario import ScenarioError, load_scenario

PY = [sys.executable, "-m", "windward.cli"]


def run_cli(*args: str, cwd=None, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*PY, *args], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout)


def one_line(proc: subprocess.CompletedProcess, code: int = 2, *fragments: str) -> str:
    assert proc.returncode == code, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for f in fragments:
        assert f in lines[0], lines[0]
    return lines[0]


def rejected(path: str, *args, **kwargs) -> ScenarioError:
    """``load_scenario(*args)`` raises a one-line ScenarioError at field ``path``."""
    with pytest.raises(ScenarioError) as info:
        load_scenario(*args, **kwargs)
    err = info.value
    assert err.path == path, f"expected {path!r}, got {err.path!r}: {err}"
    assert "\n" not in str(err)
    return err


# --------------------------------------------------------------------------- 5. files


def test_example_validate_dev_zero_is_refused_at_once():
    """``windward validate /dev/zero`` used to read until MemoryError."""
    proc = run_cli("validate", "/dev/zero", timeout=30)
    one_line(proc, 2, "/dev/zero", "character device")


@pytest.mark.parametrize("device", ["/dev/zero", "/dev/urandom", "/dev/null"])
def test_devices_and_symlinks_to_them_are_not_scenarios(device, tmp_path):
    if not Path(device).exists():
        pytest.skip(f"no {device}")
    err = rejected("", device)
    assert "not a regular file" in str(err)
    link = tmp_path / "s.yaml"
    link.symlink_to(device)
    assert "not a regular file" in str(rejected("", link))


def test_a_named_pipe_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    assert "named pipe" in str(rejected("", fifo))


def test_the_size_limit_counts_the_bytes_read_not_st_size(tmp_path, monkeypatch, paper_data):
    from windward import io
    from windward.scenario import MAX_FILE_BYTES

    path = tmp_path / "big.yaml"
    paper_data["description"] = "x" * (MAX_FILE_BYTES + 10)
    path.write_text(yaml.safe_dump(paper_data))
    real_fstat = os.fstat

    def lying_fstat(fd):  # a /proc-like file: st_size says 0
        st = real_fstat(fd)
        return os.stat_result((*st[:6], 0, *st[7:]))

    monkeypatch.setattr(io.os, "fstat", lying_fstat)
    assert "larger than" in str(rejected("", path))


def test_a_sweep_file_must_be_a_regular_file():
    from windward.experiments import load_sweep

    with pytest.raises(ScenarioError, match="not a regular file"):
        load_sweep("/dev/zero")


def test_example_duplicate_mission_key_is_an_error(write_yaml):
    text = (Path(load_scenario.__code__.co_filename).parent / "scenarios" / "crossing.yaml")
    body = text.read_text() + "mission:\n  duration_s: 5.0\n"
    err = rejected("mission", write_yaml(body))
    assert "duplicate key 'mission'" in str(err) and "line" in str(err)


@pytest.mark.parametrize(
    "text, path",
    [
        ("a: 1\nb: 2\na: 3\n", "a"),
        ("mission:\n  dt_s: 0.01\n  dt_s: 0.02\n", "mission.dt_s"),
        ("targets:\n  - {position: [1, 1], position: [2, 2]}\n", "targets.0.position"),
        ("1: a\n1: b\n", "1"),
    ],
)
def test_duplicate_keys_anywhere_are_errors(text, path, write_yaml):
    err = rejected(path, write_yaml(text))
    assert "duplicate key" in str(err)


def test_equal_values_under_different_keys_and_merges_are_fine(write_yaml, paper_data):
    from windward.scenario import safe_yaml_load

    assert safe_yaml_load("a: 1\nb: 1\n'1': x\n1: y\n") == {"a": 1, "b": 1, "1": "x", 1: "y"}
    assert safe_yaml_load("base: &b {x: 1}\nc:\n  <<: *b\n  y: 2\n")["c"] == {"x": 1, "y": 2}


def _grid_scenario(write_yaml, paper_data, npy_path) -> Path:
    paper_data["field"]["components"].append(
        {"type": "grid", "path": str(npy_path), "origin": [0.0, 0.0], "spacing_m": 1.0})
    return write_yaml(paper_data)


@pytest.mark.parametrize(
    "make, reason",
    [
        ("directory", "is a directory"),
        ("broken_link", "broken symbolic link"),
        ("device", "not a regular file"),
        ("huge_header", "samples"),
        ("too_strong", "limit is"),
        ("text", "not a .npy file"),
    ],
)
def test_grid_field_files_give_the_true_reason(make, reason, tmp_path, write_yaml, paper_data):
    f = tmp_path / "f.npy"
    if make == "directory":
        f.mkdir()
    elif make == "broken_link":
        f.symlink_to(tmp_path / "gone.npy")
    elif make == "device":
        f.symlink_to("/dev/zero")
    elif make == "huge_header":  # a header claiming 1e8 samples; no data is read
        with open(f, "wb") as fh:
            np.lib.format.write_array_header_1_0(
                fh, {"descr": "<f8", "fortran_order": False, "shape": (10_000, 10_000, 2)})
    elif make == "too_strong":
        np.save(f, np.full((3, 3, 2), 1e6))
    elif make == "text":
        f.write_text("y, z, fy, fz\n")
    err = rejected("field.components.3.path", _grid_scenario(write_yaml, paper_data, f))
    assert reason in str(err).lower(), str(err)


# --------------------------------------------------------------------------- 6. names


@pytest.mark.parametrize(
    "name",
    ["../escape_dir/evil", "..", ".", ".hidden", "a/b", "/abs", "a\\b", "", "x" * 65,
     "a b", "a\nb", "naïve", "-rf"],
)
def test_scenario_names_must_be_plain(name):
    err = rejected("name", "crossing", [f"name={json.dumps(name)}"])
    assert "plain name" in str(err)


@pytest.mark.parametrize("name", ["crossing", "a", "x" * 64, "run_1.v2-b", "0day"])
def test_plain_names_are_accepted(name):
    assert load_scenario("crossing", [f"name={name}"]).name == name


def test_example_name_escape_writes_nothing_outside(tmp_path, write_yaml):
    """``name: "../escape_dir/evil"``: show, run and compare used to write outside."""
    data = yaml.safe_load(
        (Path(load_scenario.__code__.co_filename).parent / "scenarios" / "crossing.yaml")
        .read_text())
    data["name"] = "../escape_dir/evil"
    work = tmp_path / "work"
    work.mkdir()
    path = write_yaml(data)
    for cmd in (["show", str(path)], ["run", str(path), "--duration", "1"],
                ["compare", str(path), "--seeds", "0", "--duration", "1"]):
        one_line(run_cli(*cmd, cwd=work), 2, "name", "plain name")
    assert not (tmp_path / "escape_dir").exists()
    assert list(work.iterdir()) == []


def test_sweep_names_must_be_plain(tmp_path):
    from windward.experiments import load_sweep

    f = tmp_path / "s.yaml"
    f.write_text("name: ../../evil\nbase: crossing\nseeds: [0]\n")
    with pytest.raises(ScenarioError, match="plain name"):
        load_sweep(f)


@pytest.mark.parametrize("label", ["x" * 65, "bad\x00label", "new\nline"])
def test_labels_are_bounded_and_printable(label):
    err = rejected("targets.0.name", "crossing", [f"targets.0.name={json.dumps(label)}"])
    assert "characters" in str(err)


def test_default_run_dir_refuses_path_parts(tmp_path):
    from windward.io import RunDirError, default_run_dir

    for bad in ("../x", ".x", "a/b", ""):
        with pytest.raises(RunDirError):
            default_run_dir(tmp_path, bad, "adaptive", 0)
    assert default_run_dir(tmp_path, "ok", "adaptive", 0).parent == tmp_path


# --------------------------------------------------------------------------- 7. CLI numbers


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["run", "crossing", "--seed", "-1"], "--seed"),
        (["run", "crossing", "--seed", str(2**32)], "--seed"),
        (["show", "crossing", "--what", "plan", "--seed", "-3"], "--seed"),
        (["run", "crossing", "--duration", "0"], "--duration"),
        (["run", "crossing", "--duration", "-5"], "--duration"),
        (["run", "crossing", "--duration", "nan"], "--duration"),
        (["run", "crossing", "--duration", "inf"], "--duration"),
        (["run", "crossing", "--duration", "1e9"], "--duration"),
        (["compare", "crossing", "--seeds", "0", "--workers", "0"], "--workers"),
        (["compare", "crossing", "--seeds", "0", "--workers", "100000"], "--workers"),
        (["compare", "crossing", "--seeds", "0", "--duration", "-1"], "--duration"),
        (["validate", "crossing", "--budget", "0"], "--budget"),
        (["validate", "crossing", "--budget", "-1"], "--budget"),
        (["validate", "crossing", "--budget", "nan"], "--budget"),
        (["validate", "crossing", "--budget", "1e9"], "--budget"),
        (["run", "crossing", "--budget", "abc"], "--budget"),
    ],
)
def test_every_numeric_option_is_range_checked(args, fragment, tmp_path, capsys):
    """``--seed -1`` used to give a numpy traceback; every numeric option has a range."""
    with pytest.raises(SystemExit) if "--budget" in args else _no_raise():
        code = main([*args, "--out", str(tmp_path / "o")] if args[0] in ("run", "compare")
                    else args)
        assert code == 2
    text = capsys.readouterr().err
    err = text.strip().splitlines()
    assert "Traceback" not in text and fragment in err[-1], err  # argparse: usage lines too
    if "--budget" not in args:
        assert len(err) == 1, err
    assert not (tmp_path / "o").exists()


class _no_raise:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


# --------------------------------------------------------------------------- 1-3. ranges, budget


def _numeric_properties(schema: dict):
    """(path, property) for every number or integer in the JSON schema, through $refs."""
    defs = schema.get("$defs", {})

    def walk(node, path, seen):
        if "$ref" in node:
            name = node["$ref"].split("/")[-1]
            if name in seen:
                return
            yield from walk(defs[name], path, seen | {name})
            return
        for key in ("anyOf", "oneOf", "allOf"):
            for sub in node.get(key, []):
                yield from walk(sub, path, seen)
        if node.get("type") in ("number", "integer"):
            yield path, node
        for name, sub in node.get("properties", {}).items():
            yield from walk(sub, f"{path}.{name}" if path else name, seen)
        items = node.get("items") or {}
        if isinstance(items, dict) and items:
            yield from walk(items, path, seen)
        for sub in node.get("prefixItems", []):
            yield from walk(sub, path, seen)

    yield from walk(schema, "", frozenset())


def test_every_number_in_the_schema_has_a_range():
    from windward.scenario import scenario_json_schema

    props = list(_numeric_properties(scenario_json_schema()))
    assert len(props) > 60
    unbounded = [p for p, node in props
                 if not (("minimum" in node or "exclusiveMinimum" in node)
                         and ("maximum" in node or "exclusiveMaximum" in node))]
    assert unbounded == [], unbounded


def test_schema_descriptions_state_ranges_with_units():
    from windward.scenario import Scenario

    s = Scenario.model_json_schema()["$defs"]
    desc = {k: v["properties"] for k, v in s.items()}
    assert desc["VehicleConfig"]["mass_kg"]["description"].endswith("range [0.01, 100] kg")
    assert "N^2/s" in desc["BeliefConfig"]["process_noise_N2_per_s"]["description"]
    assert desc["MissionConfig"]["dt_s"]["description"].endswith("range [0.0001, 0.05] s")


def test_example_huge_strength_is_rejected_with_its_range():
    """``--set field.components.1.strength_N=1.0e300`` on crossing validated, then crashed."""
    proc = run_cli("validate", "crossing", "--set", "field.components.1.strength_N=1.0e300")
    one_line(proc, 2, "field.components.1.strength_N", "1.0e300", "[-100, 100] N")


def test_example_tiny_cells_rejected_without_allocating():
    """``--set world.cell_size_m=0.0002`` gave a MemoryError traceback."""
    proc = run_cli("validate", "crossing", "--set", "world.cell_size_m=0.0002")
    one_line(proc, 2, "world.cell_size_m", "0.0002", "[0.01, 100] m")


def test_the_budget_is_checked_before_the_grid_is_allocated():
    """A 20 km square of 1 cm cells (4e12 cells, 32 TB of float64) must be refused by
    arithmetic: validation allocates almost nothing."""
    import tracemalloc

    over = ["world.bounds={y_min: -10000, y_max: 10000, z_min: -10000, z_max: 10000}",
            "world.cell_size_m=0.01", "routing.visit_radius_m=0.005"]
    tracemalloc.start()
    try:
        err = rejected("world.bounds", "crossing", over)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert "memory" in str(err) and "--budget" in str(err)
    assert peak < 20 * 2**20, peak


@pytest.mark.parametrize(
    "overrides, field, what",
    [
        (["world.bounds.y_max=10000", "world.bounds.z_max=10000"], "world.bounds", "memory"),
        (["world.bounds.y_max=200", "world.bounds.z_max=100", "world.cell_size_m=0.01",
          "routing.visit_radius_m=0.005"], "world.cell_size_m", "memory"),
        (["mission.duration_s=1e6"], "mission.duration_s", "wall time"),
        (["planning.clrrt.expansions=100000", "planning.clrrt.segment_s=60",
          "planning.clrrt.rollout_dt_s=0.001"], "planning.clrrt.expansions", "memory"),
        (["mission.duration_s=20000", "planning.clrrt.expansions=20000"],
         "planning.clrrt.expansions", "wall time"),
    ],
)
def test_the_budget_names_the_field_that_drives_it(overrides, field, what):
    err = rejected(field, "crossing", overrides)
    assert what in str(err)


def test_the_budget_option_raises_the_budget(capsys):
    over = ["--set", "mission.duration_s=1e6"]
    assert main(["validate", "crossing", *over]) == 2
    assert "mission.duration_s" in capsys.readouterr().err
    assert main(["validate", "crossing", *over, "--budget", "10"]) == 0


def test_the_estimate_grows_with_every_driver():
    """Oracle: the estimate is monotone in each size (more cells, ticks, expansions, targets
    cost more), and the bundled scenarios fit the default budget."""
    from windward.budget import DEFAULT_BUDGET, estimate
    from windward.scenario import bundled_scenarios

    base = estimate(load_scenario("paper"))
    for o in (["world.cell_size_m=0.25", "routing.visit_radius_m=0.1"],
              ["mission.duration_s=1200"], ["mission.dt_s=0.005"],
              ["planning.clrrt.expansions=400"], ["mission.record_period_s=0.1"],
              ["planning.clrrt.rollout_dt_s=0.02"]):
        e = estimate(load_scenario("paper", o))
        assert e.memory_bytes >= base.memory_bytes and e.wall_s >= base.wall_s, o
        assert e.memory_bytes > base.memory_bytes or e.wall_s > base.wall_s, o
    for name in bundled_scenarios():
        e = estimate(load_scenario(name))
        assert e.memory_bytes < DEFAULT_BUDGET.memory_bytes and e.wall_s < DEFAULT_BUDGET.wall_s


def test_more_observations_than_ticks_is_rejected():
    err = rejected("belief.measurement_rate_hz", "crossing", ["belief.measurement_rate_hz=500"])
    assert "mission.dt_s" in str(err)
    rejected("mission.record_period_s", "crossing", ["mission.record_period_s=0.001"])


# --------------------------------------------------------------------------- 4. reachability

WALLED = ["world.obstacles=[{y_min: 17, y_max: 19.5, z_min: 4, z_max: 4.5}, "
          "{y_min: 17, y_max: 19.5, z_min: 6, z_max: 6.5}, "
          "{y_min: 17, y_max: 17.5, z_min: 4, z_max: 6.5}, "
          "{y_min: 19, y_max: 19.5, z_min: 4, z_max: 6.5}]"]


@pytest.mark.parametrize("strategy", ["adaptive", "random", "tour"])
def test_example_walled_in_target_is_rejected_by_validate_and_run(strategy, tmp_path):
    """A target walled in by obstacles: validate said ok, run crashed with NoRouteError
    (adaptive, random) or hovered and exited 0 (tour)."""
    args = ["--set", WALLED[0]]
    line = one_line(run_cli("validate", "crossing", *args), 2, "targets.0.position",
                    "team.starts.0")
    assert "cannot be reached" in line
    one_line(run_cli("run", "crossing", "--strategy", strategy, "--duration", "1",
                     "--out", str(tmp_path / "r"), *args), 2, "targets.0.position")
    assert not (tmp_path / "r").exists()


def test_example_stacked_starts_are_rejected():
    """``team.starts=[[1,5],[1,5],[1,5]]`` on paper: accepted, separation 0.00 m reported."""
    err = rejected("team.starts.1", "paper", ["team.starts=[[1,5],[1,5],[1,5]]"])
    assert "team.starts.0" in str(err) and "0.65 m" in str(err)


def test_starts_just_beyond_the_least_distance_are_accepted():
    s = load_scenario("paper", ["team.starts=[[1,5],[1.66,5],[10,1]]"])
    assert s.n_vehicles == 3
    rejected("team.starts.1", "paper", ["team.starts=[[1,5],[1.64,5],[10,1]]"])


def _independent_reachable(s) -> bool:
    """Oracle: networkx connectivity of the 8-connected free grid with the no-corner-
    cutting rule, built here cell by cell (not the router's arrays, not ndimage)."""
    import networkx as nx

    from windward.geometry import occupancy_grid, world_grid

    grid = world_grid(s.world)
    free = ~occupancy_grid(grid, s.world.obstacles, s.vehicle.radius_m)
    ny, nz = free.shape
    g = nx.Graph()
    for y in range(ny):
        for z in range(nz):
            if not free[y, z]:
                continue
            g.add_node((y, z))
            for dy, dz in ((1, 0), (0, 1), (1, 1), (1, -1)):
                y2, z2 = y + dy, z + dz
                if not (0 <= y2 < ny and 0 <= z2 < nz) or not free[y2, z2]:
                    continue
                if dy and dz and not (free[y2, z] and free[y, z2]):
                    continue
                g.add_edge((y, z), (y2, z2))
    cells = [tuple(grid.cell_of(p)) for p in [*s.team.starts, *(t.position for t in s.targets)]]
    return all(nx.has_path(g, cells[0], c) for c in cells[1:])


def test_reachability_agrees_with_an_independent_graph_search():
    """Random walls on a 6 x 4 m world: validate accepts exactly the scenarios in which
    every target is connected to every start in the oracle's graph."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    rect = st.tuples(st.integers(0, 11), st.integers(0, 7), st.integers(1, 12), st.integers(1, 8))

    @settings(max_examples=60, deadline=None)
    @given(st.lists(rect, min_size=1, max_size=5))
    def check(rects):
        obstacles = [{"y_min": a * 0.5, "y_max": min(6.0, (a + w) * 0.5),
                      "z_min": b * 0.5, "z_max": min(4.0, (b + h) * 0.5)} for a, b, w, h in rects]
        obstacles = [o for o in obstacles if o["y_max"] > o["y_min"] and o["z_max"] > o["z_min"]]
        data = {"name": "walls", "world": {"bounds": {"y_min": 0, "y_max": 6, "z_min": 0,
                                                      "z_max": 4}, "obstacles": obstacles},
                "team": {"starts": [[0.75, 0.75]]},
                "targets": [{"position": [5.25, 3.25]}, {"position": [5.25, 0.75]}],
                "routing": {"k_nearest": 1}}
        text = yaml.safe_dump(data)
        from windward.scenario import Scenario, check_consistency

        try:
            scenario = Scenario.model_validate(yaml.safe_load(text))
            check_consistency(scenario)
        except ScenarioError as exc:
            if "cannot be reached" in str(exc):
                assert not _independent_reachable(scenario), str(exc)
            return  # a point inside an obstacle: another rule
        except ValueError:
            return
        assert _independent_reachable(scenario)

    check()


# --------------------------------------------------------------------------- 9. the record

WALL_CLOCK = ("wall_time_s", "real_time_factor")


def _comparable(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in WALL_CLOCK and not k.startswith("time_")}


def test_example_the_record_reproduces_the_run(tmp_path, capsys):
    """``run --seed 5 --duration 3`` recorded seed 0 and duration 40; the recorded
    scenario must rerun to the same summary (wall-clock fields aside)."""
    first, second = tmp_path / "first", tmp_path / "second"
    assert main(["run", "crossing", "--seed", "5", "--duration", "3", "--no-figures",
                 "--set", "planning.clrrt.expansions=60", "--out", str(first)]) == 0
    recorded = yaml.safe_load((first / "scenario.yaml").read_text())
    assert recorded["mission"]["seed"] == 5 and recorded["mission"]["duration_s"] == 3.0
    assert recorded["planning"]["clrrt"]["expansions"] == 60
    assert main(["run", str(first / "scenario.yaml"), "--no-figures", "--out", str(second)]) == 0
    a = json.loads((first / "summary.json").read_text())
    b = json.loads((second / "summary.json").read_text())
    assert a["seed"] == 5 and a["sim_time_s"] == pytest.approx(3.0)
    assert _comparable(a) == _comparable(b)
    assert a["status"] == "completed"


# --------------------------------------------------------------------------- 8. write failures


def test_example_out_under_proc_is_refused_before_the_mission(capsys):
    """``run crossing --out /proc/x`` gave a traceback after the mission, results gone:
    now the directory is probed first (exit 2, nothing simulated)."""
    if not Path("/proc").is_dir():
        pytest.skip("no /proc")
    assert main(["run", "crossing", "--duration", "1", "--out", "/proc/x/run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "/proc" in err[0]


def test_example_show_to_dev_full_does_not_report_success(capsys):
    """``show crossing --out /dev/full`` printed "wrote /dev/full" and exited 0."""
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full")
    assert main(["show", "crossing", "--out", "/dev/full"]) == 2
    captured = capsys.readouterr()
    assert "wrote" not in captured.out and "/dev/full" in captured.err
    assert Path("/dev/full").is_char_device()


def test_atomic_replace_never_replaces_a_device(tmp_path):
    from windward.io import write_atomic

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(OSError, match="not a regular file"):
        write_atomic(fifo, "x")
    assert fifo.is_fifo() and [p.name for p in tmp_path.iterdir()] == ["pipe"]


def test_out_symlink_is_refused(tmp_path, capsys):
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    assert main(["run", "crossing", "--duration", "1", "--out", str(tmp_path / "link")]) == 2
    assert "symbolic link" in capsys.readouterr().err


def _run_then(monkeypatch, sabotage):
    """Run missions as usual, then call ``sabotage()`` before the run directory is written."""
    from windward.sim.mission import Mission

    real_run = Mission.run

    def run(self, *args, **kwargs):
        result = real_run(self, *args, **kwargs)
        sabotage()
        return result

    monkeypatch.setattr(Mission, "run", run)


@pytest.mark.parametrize("failure", ["vanished_parent_is_now_a_file", "disk_full"])
def test_a_finished_result_survives_a_failed_write(failure, tmp_path, monkeypatch, capsys):
    """The run directory cannot be written after the mission: one line naming the path
    and the OS error, exit 1, and summary.json kept where the message says."""
    import errno

    from windward import io

    parent = tmp_path / "gone"
    out = parent / "run"
    if failure == "vanished_parent_is_now_a_file":
        _run_then(monkeypatch, lambda: parent.write_text("a file where the directory was"))
    else:  # the first write into the run directory hits ENOSPC
        real = io.write_atomic

        def full(path, data):
            if ".partial-" in str(path):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
            return real(path, data)

        monkeypatch.setattr(io, "write_atomic", full)
    monkeypatch.chdir(tmp_path)
    code = main(["run", "crossing", "--duration", "1", "--no-figures", "--out", str(out)])
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out) in err[0] and "saved to" in err[0], err
    kept = Path(err[0].split("saved to ")[1])
    summary = json.loads(kept.read_text())
    assert summary["sim_time_s"] == pytest.approx(1.0) and summary["status"] == "completed"
    assert not out.exists() or not out.is_dir() or not any(out.iterdir())


def test_the_summary_is_printed_when_nothing_can_be_written(tmp_path, monkeypatch, capsys):
    from windward import io

    def refuse(path, data):
        raise OSError(30, "Read-only file system", str(path))

    monkeypatch.setattr(io, "write_atomic", refuse)
    assert main(["run", "crossing", "--duration", "1", "--no-figures",
                 "--out", str(tmp_path / "r")]) == 1
    captured = capsys.readouterr()
    assert "printed on stdout" in captured.err and "Read-only file system" in captured.err
    printed = json.loads(captured.out.strip().splitlines()[-1])
    assert printed["sim_time_s"] == pytest.approx(1.0)


# --------------------------------------------------------------------------- 10. non-finite state


def test_a_nan_state_stops_the_run_and_marks_it_failed(tmp_path, monkeypatch, capsys):
    """A NaN injected in vehicle 0's state at t = 1.5 s (no valid scenario produces one),
    just before a replan would have choked on it:
    one line saying what and when, exit 1, summary.json with status failed."""
    from windward.sim.fleet import Fleet

    real_advance = Fleet.advance  # the mission flies the fleet in stretches of ticks

    def poisoned(self, fs, *args, **kwargs):
        fs = real_advance(self, fs, *args, **kwargs)
        if fs.t >= 1.5 - 1e-9:
            fs.x[0, 1] = np.nan
        return fs

    monkeypatch.setattr(Fleet, "advance", poisoned)
    out = tmp_path / "r"
    assert main(["run", "crossing", "--duration", "4", "--no-figures", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "vehicle state of vehicle 0" in err[0] and "t = 1.50 s" in err[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["failed_at_s"] == pytest.approx(1.5)
    assert (out / "scenario.yaml").exists() and not (out / "timeseries.parquet").exists()


@pytest.mark.parametrize("where", ["belief", "tracking"])
def test_check_finite_names_what_broke(where):
    from windward.sim.health import NonFiniteStateError, check_finite
    from windward.sim.mission import Mission

    mission = Mission(load_scenario("crossing"))
    state = mission.initial_state()
    check_finite(state)  # a fresh state is healthy
    if where == "belief":
        state.belief.mean[3, 4, 1] = np.inf
        match = "belief's mean"
    else:
        state.fleet.tracking_error[0] = np.nan
        match = "tracking error of vehicle 0"
    with pytest.raises(NonFiniteStateError, match=match):
        check_finite(state)


def test_an_experiment_is_budgeted_before_it_starts(tmp_path):
    """Tasks per experiment are capped, and the missions run at once must fit in memory:
    both refused with one line and exit 2 before anything is written."""
    from windward.cli.common import MAX_TASKS, UsageError, check_experiment_budget

    out = tmp_path / "c"
    proc = subprocess.run(
        [sys.executable, "-m", "windward.cli", "compare", "crossing", "--strategies",
         "adaptive,random", "--seeds", f"0-{MAX_TASKS // 2}", "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--seeds" in lines[0] and str(MAX_TASKS) in lines[0]
    assert not out.exists()
    s = load_scenario("crossing")
    check_experiment_budget(s, 2, 2, 3.0)  # the machine's own size fits
    with pytest.raises(UsageError, match="--workers: 50000 workers"):
        check_experiment_budget(s, 50_000, 50_000, 3.0)  # 50000 x >= 512 MiB: no machine
    check_experiment_budget(s, 2, 100_000, 3.0)  # 2 missions: 2 run at once, not 100000
    check_experiment_budget(s, 50_000, 50_000, 3.0, "tcp://cluster:8786")  # their memory


def test_the_machine_memory_is_the_ram_or_the_containers_limit(tmp_path, monkeypatch):
    """The experiments' memory check is against this machine's RAM (MemTotal of
    /proc/meminfo, to the page), or its container's cgroup limit where lower ("max" and
    v1's ~2^63 mean none), not a constant."""
    import windward.budget
    from windward.budget import machine_memory_bytes

    meminfo = Path("/proc/meminfo")
    if not meminfo.is_file():
        pytest.skip("no /proc/meminfo here")
    ram = 1024 * next(int(line.split()[1]) for line in meminfo.read_text().splitlines()
                      if line.startswith("MemTotal:"))
    v2, v1 = tmp_path / "memory.max", tmp_path / "memory.limit_in_bytes"
    monkeypatch.setattr(windward.budget, "CGROUP_LIMITS", (str(v2), str(v1)))
    assert abs(machine_memory_bytes() - ram) <= 4096  # no cgroup files
    v2.write_text("max\n")
    v1.write_text("9223372036854771712\n")
    assert abs(machine_memory_bytes() - ram) <= 4096  # no limit set
    v1.write_text(f"{2**30}\n")
    assert machine_memory_bytes() == 2**30
    v2.write_text(f"{2**29}\n")
    assert machine_memory_bytes() == 2**29  # the least of them
    v1.unlink()
    v2.write_text(f"{10 * ram}\n")
    assert abs(machine_memory_bytes() - ram) <= 4096  # a limit above the RAM


def test_the_largest_mission_and_the_default_workers_are_budgeted(monkeypatch):
    """The missions at once are each as large as the largest scenario's, and without
    ``--workers`` as many as the available cores (said in the message)."""
    import windward.budget
    from windward.budget import estimate
    from windward.cli.common import UsageError, check_experiment_budget

    small = load_scenario("crossing")
    big = small.model_copy(update={"world": small.world.model_copy(update={
        "cell_size_m": 0.025})})
    assert estimate(big, 1.0).memory_bytes > 1.2 * estimate(small, 1.0).memory_bytes
    limit = 2.1 * estimate(small, 1.0).memory_bytes  # two small missions fit, two big not
    monkeypatch.setattr(windward.budget, "machine_memory_bytes", lambda: limit)
    check_experiment_budget([small, small], 4, 2, 1.0)
    for scenarios in ([small, big], [big, small]):
        with pytest.raises(UsageError, match="--workers: 2 workers"):
            check_experiment_budget(scenarios, 4, 2, 1.0)
    monkeypatch.setattr(windward.budget, "available_cores", lambda: 2)
    with pytest.raises(UsageError, match=r"2 workers .*\(the default: one per available core"):
        check_experiment_budget(big, 4, None, 1.0)
    monkeypatch.setattr(windward.budget, "available_cores", lambda: 1)
    check_experiment_budget(big, 4, None, 1.0)


@pytest.mark.parametrize("command", [
    ["compare", "paper", "--seeds", "0-1", "--duration", "3"],
    ["paper", "--seeds", "0-1", "--duration", "3"],
    ["sweep", "SWEEP"],
])
def test_every_experiment_command_budgets_its_own_missions(command, tmp_path, monkeypatch,
                                                          capsys):
    """Each command hands the check its scenarios, task count, ``--workers``, duration (the
    sweep file's) and ``--scheduler`` (with which the check is skipped)."""
    import windward.cli.experiments
    from windward.cli.common import UsageError

    sweep = tmp_path / "s.yaml"
    sweep.write_text("name: s\nbase: paper\ngrid: {routing.k_nearest: [3, 4]}\n"
                     "seeds: 0-1\nduration: 3.0\n")
    command = [str(sweep) if c == "SWEEP" else c for c in command]
    seen = {}

    def spy(scenarios, n_tasks, workers, duration_s, scheduler=None):
        seen.update(scenarios=scenarios, n_tasks=n_tasks, workers=workers,
                    duration=duration_s, scheduler=scheduler)
        raise UsageError("--workers: spied")

    monkeypatch.setattr(windward.cli.experiments, "check_experiment_budget", spy)
    out = tmp_path / "out"
    code = main([*command, "--workers", "3", "--scheduler", "tcp://127.0.0.1:8786",
                 "--out", str(out)])
    assert code == 2 and "spied" in capsys.readouterr().err and not out.exists()
    assert seen["workers"] == 3 and seen["scheduler"] == "tcp://127.0.0.1:8786"
    assert seen["duration"] == 3.0 and seen["n_tasks"] >= 2
    scenarios = seen["scenarios"] if isinstance(seen["scenarios"], list) else [seen["scenarios"]]
    assert scenarios and all(hasattr(s, "world") for s in scenarios)


@pytest.mark.parametrize("command", [
    ["compare", "paper", "--seeds", "0-1", "--duration", "1"],
    ["paper", "--seeds", "0-1", "--duration", "1"],
    ["sweep", "center-noise", "--seeds", "0-1"],
])
def test_every_experiment_command_refuses_more_missions_at_once_than_memory(
        command, tmp_path, monkeypatch, capsys):
    """``compare``, ``paper`` and ``sweep`` check the missions they would run at once
    against the machine's memory (here said to be 1 GiB: two missions of >= 512 MiB
    do not fit, one does) before they write anything: one line naming ``--workers``,
    exit 2."""
    import windward.budget

    monkeypatch.setattr(windward.budget, "machine_memory_bytes", lambda: 1.0 * 2**30)
    out = tmp_path / "out"
    code = main([*command, "--workers", "2", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--workers: 2 workers x" in err[0], err
    assert "exceed the 1 GiB of memory" in err[0] and not out.exists()


def test_paper_refuses_too_many_missions_before_building_them(tmp_path, monkeypatch, capsys):
    """``windward paper`` counts its missions (:data:`PAPER_RUNS_PER_SEED` per seed, the
    experiment's own count) before it builds the tasks: 0-99999 is refused at once."""
    import windward.experiments
    from windward.experiments.paper import PAPER_RUNS_PER_SEED, paper_experiment

    experiment, _ = paper_experiment([0, 1, 2], 1.0)
    assert len(experiment.tasks) == 3 * PAPER_RUNS_PER_SEED

    def built(*_args, **_kwargs):
        raise AssertionError("the tasks were built before they were counted")

    monkeypatch.setattr(windward.experiments, "paper_experiment", built)
    out = tmp_path / "p"
    assert main(["paper", "--seeds", "0-99999", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--seeds: 700000 missions exceed" in err[0] and not out.exists()
