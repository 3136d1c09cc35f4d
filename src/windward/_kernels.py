"""Deprecated: the kernels moved beside the code they speed up (issue 10).

CL-RRT and closed-loop kernels: :mod:`windward.planning.kernels`; the true field and the
simulator's flying loop: :mod:`windward.sim.kernels`. Reading a name here warns
(DeprecationWarning) and returns the moved object, for one release.
"""

from __future__ import annotations

from windward._deprecated import moved

# one forwarder (not two chained), so the warning points at the caller's line
__getattr__ = moved(__name__, "windward.planning.kernels", elsewhere={
    name: "windward.sim.kernels" for name in ("field_sample", "fly_steps", "pack_field")})
