"""Deprecated: the mission loop moved to :mod:`windward.sim.mission` (issue 10).

``from windward.mission import run_mission`` (and Mission, MissionResult,
MissionState, mission_rngs, STRATEGIES, ...) keeps working for one release, with a
DeprecationWarning; use ``windward.run_mission`` or :mod:`windward.sim.mission`.
"""

from windward._deprecated import moved

__getattr__ = moved(__name__, "windward.sim.mission")
