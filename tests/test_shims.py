"""Old import paths (issue 10): each warns once read and returns the moved object itself."""

from __future__ import annotations

import importlib

import pytest

import windward
from windward import geometry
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
]


@pytest.mark.parametrize(("old", "name", "new"), MOVED, ids=[f"{o}.{n}" for o, n, _ in MOVED])
def test_old_path_warns_and_returns_the_same_object(old, name, new):
    module = importlib.import_module(old)
    with pytest.warns(DeprecationWarning, match=f"{old}.{name} moved to"):
        value = getattr(module, name)
    assert value is getattr(new, name)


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
