"""The simulation (paper Sect. 4): the fleet flying the true dynamics, the mission loop
(routing events, visits, records) and its metrics."""

from windward.sim.fleet import Fleet, FleetState
from windward.sim.mission import Mission, MissionResult, MissionState, fly_route, run_mission
from windward.sim.seeds import mission_rngs

__all__ = [
    "Fleet",
    "FleetState",
    "fly_route",
    "Mission",
    "MissionResult",
    "MissionState",
    "run_mission",
    "mission_rngs",
]
