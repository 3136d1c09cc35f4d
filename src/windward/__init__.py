"""windward: multi-vehicle adaptive planning under online-estimated disturbance forces.

An implementation of Desaraju, Liu and Michael, "Multi-Vehicle Adaptive Planning
with Online Estimated Cost due to Disturbance Forces": a team of 2-D quadrotors
keeps a shared Kalman-filter belief of an unknown disturbance, routes by optimal
assignment on a bipartite graph, and plans A* + spline global trajectories and
CL-RRT local plans that simulate the disturbance.
"""

from windward.scenario import Scenario, ScenarioError, load_scenario

__version__ = "0.1.0"

__all__ = [
    "load_scenario",
    "ScenarioError",
    "Scenario",
    "run_mission",
    "MissionResult",
    "plan_routes",
    "RoutePlan",
    "NoRouteError",
    "DisturbanceBelief",
    "__version__",
]

# The heavy parts (numba kernels, scipy, the simulator) load on first use, so that
# ``import windward`` for loading a scenario stays fast.
_LAZY = {
    "run_mission": "windward.sim.mission",
    "MissionResult": "windward.sim.mission",
    "plan_routes": "windward.routing",
    "RoutePlan": "windward.routing",
    "NoRouteError": "windward.routing",
    "DisturbanceBelief": "windward.belief",
}


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'windward' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
