"""Deprecated: the simulator moved to :mod:`windward.sim.fleet`, fly_route to sim.mission.

``from windward.planning.executor import Fleet`` (and FleetState, fly_route,
future_positions, ...) keeps working for one release, with a DeprecationWarning.
"""

from windward._deprecated import moved

__getattr__ = moved(__name__, "windward.sim.fleet",
                    elsewhere={"fly_route": "windward.sim.mission"})
