"""Top-level routing (Sects. 2.2, 3.1, 3.3): traversal costs on the cost map, the
navigation graph and its adjacency matrix, the assignment router with subtour
repair (OR-Tools as an alternative backend), and the goal-selection strategies.
"""

from windward.routing.costs import grid_path_costs, traversal_graph
from windward.routing.graph import NavigationGraph, edge_cost_error
from windward.routing.problem import NoRouteError, RoutePlan, plan_routes
from windward.routing.strategies import RoutingDecision, make_strategy

__all__ = [
    "grid_path_costs",
    "traversal_graph",
    "NavigationGraph",
    "edge_cost_error",
    "plan_routes",
    "RoutePlan",
    "NoRouteError",
    "make_strategy",
    "RoutingDecision",
]
