"""Top-level routing (Sects. 2.2, 3.1, 3.3): traversal costs on the cost map, the
navigation graph and its adjacency matrix, the assignment router with subtour
repair (OR-Tools as an alternative backend), and the goal-selection strategies.
"""

from windward._deprecated import moved
from windward.routing.costs import grid_path_costs, traversal_graph
from windward.routing.graph import NavigationGraph
from windward.routing.problem import NoRouteError, RoutePlan, plan_routes
from windward.routing.strategies import STRATEGIES, RoutingDecision, make_strategy

__all__ = [
    "grid_path_costs",
    "traversal_graph",
    "NavigationGraph",
    "plan_routes",
    "RoutePlan",
    "NoRouteError",
    "make_strategy",
    "STRATEGIES",
    "RoutingDecision",
]

# edge_cost_error is a mission metric now (windward.sim.metrics)
__getattr__ = moved(__name__, "windward.sim.metrics", ("edge_cost_error",))
