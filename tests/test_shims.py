"""Old import paths (issue 10): each warns once read and returns the moved object itself."""

from __future__ import annotations

import importlib

import pytest

import windward
from windward import experiments, geometry, io
from windward.sim import fleet, metrics, mission

MOVED = [
    ("windward.world", "Grid", geometry),
    ("windward.world", "world_grid", geometry),
    ("windward.world", "occupancy_grid", geometry),
    ("windward.world", "point_in_obstacle", geometry),
    ("windward.planning.executor", "Fleet", fleet),
    ("windward.planning.executor", "FleetState", fleet),
    ("windward.planning.executor", "fly_route", mission),
    ("windward.planning.executor", "future_positions", fleet),
    ("windward.planning", "Fleet", fleet),
    ("windward.planning", "fly_route", mission),
    ("windward.sim.fleet", "fly_route", mission),
    ("windward.mission", "run_mission", mission),
    ("windward.mission", "Mission", mission),
    ("windward.mission", "MissionResult", mission),
    ("windward.mission", "mission_rngs", mission),
    ("windward.mission", "STRATEGIES", mission),
    ("windward.routing", "edge_cost_error", metrics),
    ("windward.rundir", "atomic_run_dir", io),
    ("windward.rundir", "to_jsonable", io),
    ("windward.sweep", "run_sweep", experiments),
    ("windward.sweep", "load_sweep", experiments),
]


@pytest.mark.parametrize(("old", "name", "new"), MOVED, ids=[f"{o}.{n}" for o, n, _ in MOVED])
def test_old_path_warns_and_returns_the_same_object(old, name, new):
    module = importlib.import_module(old)
    with pytest.warns(DeprecationWarning, match=f"{old}.{name} moved to"):
        value = getattr(module, name)
    assert value is getattr(new, name)


def _kernel_names():
    from windward.planning import kernels as planning_kernels
    from windward.sim import kernels as sim_kernels

    # the simulator's kernels the old module held (the ones added since never lived there)
    return ([(n, planning_kernels) for n in planning_kernels.__all__]
            + [(n, sim_kernels) for n in ("field_sample", "fly_steps", "pack_field")])


@pytest.mark.parametrize(("name", "new"), _kernel_names(), ids=[n for n, _ in _kernel_names()])
def test_old_kernels_module_forwards_each_kernel_to_its_new_room(name, new):
    """windward._kernels split in two: every public kernel of planning.kernels and of
    sim.kernels is still there, warns naming its new module, and is the very object."""
    old = importlib.import_module("windward._kernels")
    with pytest.warns(DeprecationWarning, match=rf"windward._kernels.{name} moved to "
                      rf"{new.__name__}.{name}") as record:
        value = getattr(old, name)
    assert value is getattr(new, name)
    # the warning points at the caller's line (stacklevel), not at the shim
    assert [w.filename for w in record] == [__file__]


def test_belief_from_scenario_is_the_builder():
    import windward.belief
    from windward.sim.build import build_belief

    with pytest.warns(DeprecationWarning, match="windward.belief.belief_from_scenario moved "
                      "to windward.sim.build.belief_from_scenario") as record:
        value = windward.belief.belief_from_scenario
    assert value is build_belief
    assert [w.filename for w in record] == [__file__]
    with pytest.raises(AttributeError):
        windward.belief.build_fleet  # noqa: B018  (only the one old name is forwarded)


def test_fleet_forwards_fly_route_without_importing_the_mission():
    """fly_route moved up to sim.mission; sim.fleet (below the builder and the mission)
    forwards it by name, with no import statement of either (no cycle)."""
    import ast
    from pathlib import Path

    tree = ast.parse(Path(fleet.__file__).read_text(encoding="utf-8"))
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert not imported & {"windward.sim.mission", "windward.sim.build"}
    assert "fly_route" not in vars(fleet)
    with pytest.raises(AttributeError):
        fleet.Mission  # noqa: B018  (only fly_route is forwarded)


def test_shims_do_not_invent_names():
    with pytest.raises(AttributeError):
        importlib.import_module("windward.mission").no_such_name  # noqa: B018
    with pytest.raises(AttributeError):
        importlib.import_module("windward.world").DisturbanceFieldX  # noqa: B018


def test_public_api_is_exported():
    from windward.belief import DisturbanceBelief
    from windward.routing.problem import NoRouteError, RoutePlan, plan_routes
    from windward.scenario import Scenario, ScenarioError, load_scenario

    expected = {
        "load_scenario": load_scenario, "ScenarioError": ScenarioError, "Scenario": Scenario,
        "run_mission": mission.run_mission, "MissionResult": mission.MissionResult,
        "plan_routes": plan_routes, "RoutePlan": RoutePlan, "NoRouteError": NoRouteError,
        "DisturbanceBelief": DisturbanceBelief,
    }
    assert set(windward.__all__) == set(expected) | {"__version__"}
    for name, obj in expected.items():
        assert getattr(windward, name) is obj
    # the mission's strategy names are the routing's one tuple, not a copy
    from windward.routing import STRATEGIES

    assert mission.STRATEGIES is STRATEGIES
