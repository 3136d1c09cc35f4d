"""Per-vehicle trajectory planning (Sect. 3.2): global A*-class planner + spline, CL-RRT,
and the execution harness the mission loop reuses."""

from windward.planning.clrrt import (
    CLRRT,
    ClosedLoopPropagator,
    LocalPlan,
    PlanRequest,
    ValidityChecker,
    zero_disturbance,
)
from windward.planning.executor import Fleet, FleetState, fly_route
from windward.planning.global_planner import GlobalPlan, NoPathError, plan_global
from windward.planning.trajectory import Trajectory

__all__ = [
    "CLRRT", "ClosedLoopPropagator", "LocalPlan", "PlanRequest", "ValidityChecker",
    "zero_disturbance", "Fleet", "FleetState", "fly_route", "GlobalPlan", "NoPathError",
    "plan_global", "Trajectory",
]
