"""Deprecated: the kernels moved beside the code they speed up (issue 10).

CL-RRT and closed-loop kernels: :mod:`windward.planning.kernels`; the true field and the
simulator's flying loop: :mod:`windward.sim.kernels`. Reading a name here warns
(DeprecationWarning) and returns the moved object, for one release.
"""

from __future__ import annotations

from windward._deprecated import moved

_SIM_NAMES = frozenset({"field_sample", "fly_steps", "pack_field"})
_planning = moved(__name__, "windward.planning.kernels")
_sim = moved(__name__, "windward.sim.kernels", _SIM_NAMES)


def __getattr__(name: str):
    return _sim(name) if name in _SIM_NAMES else _planning(name)
