"""The scenario generator, ``windward generate``, the bundled warehouse, the scaling smoke.

Oracles: the scenario loader's own validation (a generated file loads and equals the
generated scenario), brute-force distances (scipy ``pdist``, point-to-rectangle
distances written out here), networkx connected components for reachability, byte
comparison for determinism.
"""

from __future__ import annotations

import math
import os
import shlex
import subprocess
import sys
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import cdist, pdist

import windward
from windward.cli import main
from windward.generate import (
    GenerateError,
    default_size,
    floor_plan,
    generate_scenario,
    scenario_yaml,
)
from windward.geometry import occupancy_grid, world_grid
from windward.scenario import bundled_scenarios, load_scenario

ROOT = Path(__file__).resolve().parents[1]


def _rect_distance(p: np.ndarray, ob) -> np.ndarray:
    dy = np.maximum(0.0, np.maximum(ob.y_min - p[:, 0], p[:, 0] - ob.y_max))
    dz = np.maximum(0.0, np.maximum(ob.z_min - p[:, 1], p[:, 1] - ob.z_max))
    return np.hypot(dy, dz)


def _check_layout(s, plan) -> None:
    targets = np.array([t.position for t in s.targets])
    starts = np.array(s.team.starts)
    b = s.world.bounds
    v = s.vehicle
    margin = v.radius_m + s.planning.clrrt.clearance_m  # a vehicle hovering there is valid
    for pts in (targets, starts):
        for ob in s.world.obstacles:
            assert np.all(_rect_distance(pts, ob) >= margin)
        walls = np.minimum.reduce([pts[:, 0] - b.y_min, b.y_max - pts[:, 0],
                                   pts[:, 1] - b.z_min, b.z_max - pts[:, 1]])
        assert np.all(walls >= margin)
    # minimum spacing: all pairs, brute force
    if len(targets) > 1:
        assert pdist(targets).min() >= plan.target_spacing_m - 1e-9
    assert plan.target_spacing_m >= 2 * s.world.cell_size_m - 1e-9  # distinct, non-adjacent
    if len(starts) > 1:
        d = pdist(starts).min()
        assert d >= plan.start_spacing_m - 1e-9
        assert d >= max(2 * v.radius_m + s.planning.clrrt.clearance_m,
                        s.planning.clrrt.separation_m)
    # no start inside a target's visit radius
    assert cdist(starts, targets).min() > s.routing.visit_radius_m
    # every target reachable from every start: one component of the free 8-grid (no corner
    # cutting, as the planners move), by networkx
    grid = world_grid(s.world)
    free = ~occupancy_grid(grid, s.world.obstacles, v.radius_m)
    g = nx.Graph()
    ny, nz = free.shape
    for iy in range(ny):
        for iz in range(nz):
            if not free[iy, iz]:
                continue
            g.add_node((iy, iz))
            for dy, dz in ((1, 0), (0, 1), (1, 1), (1, -1)):
                jy, jz = iy + dy, iz + dz
                if 0 <= jy < ny and 0 <= jz < nz and free[jy, jz] and (
                        dy == 0 or dz == 0 or (free[iy + dy, iz] and free[iy, iz + dz])):
                    g.add_edge((iy, iz), (jy, jz))
    cells = {tuple(c) for c in grid.cell_of(np.vstack([targets, starts]))}
    comp = nx.node_connected_component(g, next(iter(cells)))
    assert cells <= comp


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(1, 8), extra=st.integers(0, 60), seed=st.integers(0, 2**20))
def test_generated_scenarios_validate_and_keep_their_promises(n, extra, seed):
    m = n + 1 + extra
    s = generate_scenario(n, m, seed=seed)
    assert s.n_vehicles == n and len(s.targets) == m
    plan = floor_plan(n, m, seed=seed)
    _check_layout(s, plan)
    # the file it writes loads (the loader's own checks) into the same scenario
    assert load_scenario_text(scenario_yaml(s)) == s
    jets = [c for c in s.field.components if c.type == "jet"]
    assert jets and all(1.0 <= c.strength_N <= 3.0 for c in jets)  # HVAC outlets of 1-3 N
    assert sum(c.type == "vortex" for c in s.field.components) == 1
    assert s.belief.prior.components != s.field.components  # a prior, not the truth


def load_scenario_text(text: str, tmp=None):
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "s.yaml"
        p.write_text(text, encoding="utf-8")
        return load_scenario(p)


def test_generator_is_deterministic_byte_for_byte():
    a = scenario_yaml(generate_scenario(5, 40, (30.0, 15.0), seed=7))
    b = scenario_yaml(generate_scenario(5, 40, (30.0, 15.0), seed=7))
    c = scenario_yaml(generate_scenario(5, 40, (30.0, 15.0), seed=8))
    assert a == b
    assert a != c


def test_default_size_grows_with_n_and_m():
    assert default_size(3, 10) == (20.0, 10.0)  # the paper's floor
    assert default_size(20, 200) == (80.0, 40.0)  # the warehouse
    y, z = default_size(50, 1000)
    assert y * z >= 16 * 1000 and y == 2 * z


def test_dense_request_shrinks_spacing_but_keeps_it():
    s = generate_scenario(2, 80, (20.0, 10.0), seed=3)
    _check_layout(s, floor_plan(2, 80, (20.0, 10.0), seed=3))


@pytest.mark.parametrize("args, param", [
    ((0, 10), "n_vehicles"), ((3, 1), "n_targets"), ((11, 10), "n_vehicles"),
    ((3, 10, (5.0, 10.0)), "size_m"), ((3, 10, (20.2, 10.0)), "size_m"),
    ((3, 10, (float("nan"), 10.0)), "size_m"), ((3, 10, "big"), "size_m"),
    ((3, 1000, (10.0, 10.0)), "size_m"), ((3, 10, None, -1), "seed"),
])
def test_bad_arguments_name_the_parameter(args, param):
    with pytest.raises(GenerateError) as err:
        generate_scenario(*args)
    assert err.value.param == param and str(err.value).startswith(param)


def test_cli_writes_a_loadable_file_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "w.yaml"
    assert main(["generate", "--vehicles", "4", "--targets", "30", "--seed", "2",
                 "--out", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("# ") and "windward generate --vehicles 4 --targets 30" in text
    assert load_scenario(out) == generate_scenario(4, 30, seed=2)
    capsys.readouterr()
    assert main(["generate", "--vehicles", "4", "--targets", "31", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert out.read_text() == text  # kept
    assert main(["generate", "--vehicles", "4", "--targets", "31", "--out", str(out),
                 "--force"]) == 0
    assert len(load_scenario(out).targets) == 31


@pytest.mark.parametrize("argv, flag", [
    (["--vehicles", "0", "--targets", "5"], "--vehicles"),
    (["--vehicles", "6", "--targets", "5"], "--vehicles"),
    (["--vehicles", "2", "--targets", "1"], "--targets"),
    (["--vehicles", "2", "--targets", "5", "--size", "4,4"], "--size"),
    (["--vehicles", "2", "--targets", "5", "--size", "20x10"], "--size"),
    (["--vehicles", "2", "--targets", "5", "--size", "20.3,10"], "--size"),
    (["--vehicles", "2", "--targets", "5", "--seed", "-3"], "--seed"),
])
def test_cli_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, argv, flag):
    out = tmp_path / "x.yaml"
    assert main(["generate", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and flag in err and "Traceback" not in err
    assert not out.exists()


def test_bundled_warehouse_is_what_its_header_command_makes(tmp_path, monkeypatch):
    assert "warehouse" in bundled_scenarios()
    bundled = ROOT / "src" / "windward" / "scenarios" / "warehouse.yaml"
    text = bundled.read_text()
    command = next(line for line in text.splitlines() if "windward generate" in line)
    argv = shlex.split(command.lstrip("# "))[1:]
    out_rel = argv[argv.index("--out") + 1]
    monkeypatch.chdir(tmp_path)
    (tmp_path / out_rel).parent.mkdir(parents=True)
    assert main(argv) == 0
    assert (tmp_path / out_rel).read_text() == text
    s = load_scenario("warehouse")
    assert (s.n_vehicles, len(s.targets)) == (20, 200)
    b = s.world.bounds
    assert (b.y_max - b.y_min, b.z_max - b.z_min) == (80.0, 40.0)
    assert s.mission.duration_s == 600.0
    assert s.routing.fallback == "unserved"


def test_warehouse_runs_20_s():
    from windward.sim.mission import run_mission

    r = run_mission(load_scenario("warehouse"), "adaptive", seed=0, duration=20.0)
    sm = r.summary
    assert sm["sim_time_s"] == pytest.approx(20.0)
    assert sm["n_vehicles"] == 20 and sm["n_targets"] == 200
    assert sm["visits"] > 0 and sm["routing_iterations"] >= 1
    assert sm["collisions"] == 0
    assert sm["min_vehicle_separation"] > 2 * r.scenario.vehicle.radius_m
    assert math.isfinite(sm["mean_target_uncertainty"])


def test_scaling_benchmark_smoke(tmp_path):
    # the windward this process imported (in CI the installed copy, not the clone's src/):
    # the subprocesses then load the kernels this session compiled from numba's cache
    # beside that copy instead of compiling every kernel again (minutes on a fresh tree)
    env = {**os.environ, "PYTHONPATH": str(Path(windward.__file__).resolve().parents[1])}
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "scaling.py"), "--smoke",
                           "--out", str(tmp_path)], capture_output=True, text=True, env=env,
                          timeout=600)  # a hang guard: the warm-up compiles on a fresh tree
    assert proc.returncode == 0, proc.stderr
    import json

    data = json.loads((tmp_path / "scaling.json").read_text())
    rows = data["rows"]
    assert {(r["n"], r["m"]) for r in rows} == {(1, 3), (2, 3), (1, 6), (2, 6)}
    for r in rows:
        assert r["status"] == "ok", r
        parts = sum(r["per_sim_s"].values())
        assert parts == pytest.approx(r["total_per_sim_s"], rel=1e-6)  # levels add up
        assert r["peak_rss_mb"] >= r["rss_after_imports_mb"] > 0
    assert data["exponents"]["vs_n"] and data["exponents"]["vs_m"]
    assert (tmp_path / "scaling.png").stat().st_size > 0
    assert "growth exponents" in (tmp_path / "scaling.md").read_text()
