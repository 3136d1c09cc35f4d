"""Health of a running mission: stop cleanly when a state stops being a number (issue 12).

A scenario that validates should never produce NaN or infinity (the schema's ranges and
the budget are there for that), but if one ever does, the mission must not go on to
write a run directory that looks complete. :func:`check_finite` looks at what a mission
carries forward, the vehicles' states and tracking errors, the belief's mean and the
last recorded target uncertainty (the belief's covariance at the targets), and raises
:class:`NonFiniteStateError` saying what and when. :meth:`Mission.run
<windward.sim.mission.Mission.run>` calls it after every stretch the fleet flies (up to
the next record tick, 0.5 s in the paper; the fleet itself raises it for a vehicle state
that diverges inside a stretch, at the end of its flight between two replans) and, for
the belief, once per simulated second and at the end (a few array scans: negligible
beside the ticks). The CLI turns the error into one line, exit 1, and
a run directory whose ``summary.json`` says ``"status": "failed"`` with the reason.
"""

from __future__ import annotations

import numpy as np

__all__ = ["NonFiniteStateError", "check_finite"]


class NonFiniteStateError(RuntimeError):
    """A mission state became NaN or infinite.

    Attributes
    ----------
    t : float
        Simulated time of the check that found it (s).
    what : str
        Which state, e.g. ``"vehicle state of vehicle 1"``.
    """

    def __init__(self, t: float, what: str):
        self.t = float(t)
        self.what = what
        super().__init__(f"{what} is not finite at t = {self.t:.2f} s; the mission was stopped")


def _first_bad(values) -> int | None:
    a = np.asarray(values, dtype=float)
    ok = np.isfinite(a)
    if ok.all():
        return None
    return int(np.argwhere(~ok)[0][0]) if a.ndim else 0


def check_finite(state, belief: bool = True) -> None:
    """Raise :class:`NonFiniteStateError` if any carried state of ``state`` (a
    :class:`~windward.sim.mission.MissionState`) is NaN or infinite.

    The vehicles' (n, 6) states and errors cost a few microseconds (every tick, before
    the next replan can see them); ``belief=True`` also scans the belief's mean over
    the grid and the last recorded target uncertainty (once per simulated second).
    """
    fleet = state.fleet
    per_vehicle = (("vehicle state", fleet.x), ("tracking error", fleet.tracking_error))
    for what, values in per_vehicle:
        i = _first_bad(values)
        if i is not None:
            raise NonFiniteStateError(state.t, f"{what} of vehicle {i}")
    if not belief:
        return
    if _first_bad(state.belief.mean.reshape(-1)) is not None:
        raise NonFiniteStateError(state.t, "the belief's mean disturbance")
    recorded = state.records.get("target_uncertainty")
    if recorded:
        j = _first_bad(recorded[-1])
        if j is not None:
            raise NonFiniteStateError(state.t, f"the belief's uncertainty at target {j}")
