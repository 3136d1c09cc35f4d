"""windward: multi-vehicle adaptive planning under online-estimated disturbance forces.

An implementation of Desaraju, Liu and Michael, "Multi-Vehicle Adaptive Planning
with Online Estimated Cost due to Disturbance Forces": a team of 2-D quadrotors
keeps a shared Kalman-filter belief of an unknown disturbance, routes by optimal
assignment on a bipartite graph, and plans A* + spline global trajectories and
CL-RRT local plans that simulate the disturbance.
"""

from windward.scenario import Scenario, ScenarioError, load_scenario

__version__ = "0.1.0"

__all__ = ["Scenario", "ScenarioError", "load_scenario", "__version__"]
