"""Per-vehicle trajectory planning (Sect. 3.2): global A*-class planner + spline, CL-RRT.

The execution harness (Fleet, FleetState) moved to :mod:`windward.sim.fleet`, fly_route to
:mod:`windward.sim.mission`; ``windward.planning.Fleet`` etc. still work for one release,
with a DeprecationWarning.
"""

from windward._deprecated import moved
from windward.planning.clrrt import (
    CLRRT,
    ClosedLoopPropagator,
    LocalPlan,
    PlanRequest,
    ValidityChecker,
    zero_disturbance,
)
from windward.planning.global_planner import GlobalPlan, NoPathError, plan_global
from windward.planning.trajectory import Trajectory

__all__ = [
    "CLRRT", "ClosedLoopPropagator", "LocalPlan", "PlanRequest", "ValidityChecker",
    "zero_disturbance", "GlobalPlan", "NoPathError", "plan_global", "Trajectory",
]

__getattr__ = moved(__name__, "windward.sim.fleet", ("Fleet", "FleetState"),
                    elsewhere={"fly_route": "windward.sim.mission"})
