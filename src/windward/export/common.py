"""What both exporters read from a mission result: frames, plans, routes, maps.

The MCAP log (:mod:`windward.export.mcap`) and the HTML replay
(:mod:`windward.export.html`) draw the same records the figures use
(:mod:`windward.figures.mission`): the record-tick time series, the executed
paths, the routing events, the snapshots (start, middle, end) and the plans
committed at the end of the mission. These helpers read them from a duck-typed
``windward.sim.mission.MissionResult`` and hold no copy of the mission's data
model.

What a result does not record, the exporters cannot show: the CL-RRT plans and
global trajectories exist only as committed at the end of the mission, and the
belief's cost and uncertainty maps only at the snapshots (a snapshot without an
``uncertainty_map`` attribute has no uncertainty map).
"""

from __future__ import annotations

import numpy as np

from windward.figures.base import target_color_scale  # the GIF's, shared

__all__ = [
    "frame_indices",
    "path_index",
    "event_positions",
    "final_plan_lines",
    "snapshot_maps",
    "target_color_scale",
    "json_list",
]

PLAN_SAMPLE_S = 0.1  # the global trajectory sampled every 0.1 s for its polyline


def frame_indices(n_records: int, max_frames: int | None) -> np.ndarray:
    """Evenly spaced record indices, at most ``max_frames``, first and last included.

    Examples
    --------
    >>> frame_indices(5, None).tolist(), frame_indices(5, 3).tolist()
    ([0, 1, 2, 3, 4], [0, 2, 4])
    """
    if n_records < 1:
        raise ValueError(f"a result needs at least one record tick, got {n_records}")
    if max_frames is None or max_frames >= n_records:
        return np.arange(n_records)
    if max_frames < 2:
        raise ValueError(f"max_frames must be >= 2, got {max_frames}")
    return np.unique(np.linspace(0, n_records - 1, max_frames).round().astype(int))


def path_index(result, t) -> np.ndarray:
    """Index into ``result.paths`` of the executed positions at times ``t`` (s)."""
    k = np.rint(np.asarray(t, dtype=float) / result.path_period_s).astype(int)
    return np.clip(k, 0, len(result.paths) - 1)


def event_positions(result) -> np.ndarray:
    """(E, n, 2) vehicle positions (m) at each routing event, from the executed paths."""
    if not result.events:
        return np.empty((0, result.paths.shape[1], 2))
    return result.paths[path_index(result, [e.t for e in result.events])]


def final_plan_lines(result) -> list[tuple[np.ndarray | None, np.ndarray | None]]:
    """Per vehicle: (CL-RRT predicted positions (K, 2), global trajectory (G, 2)) in m,
    as committed at the end of the mission; None where the vehicle had none."""
    n = result.paths.shape[1]
    plans = list(result.final_plans) or [None] * n
    globals_ = list(result.global_trajectories) or [None] * n
    out = []
    for plan, traj in zip(plans, globals_, strict=True):
        pred = None if plan is None else np.asarray(plan.predicted_x)[:, :2]
        glob = None
        if traj is not None:
            ts = np.linspace(0.0, traj.duration, max(2, int(traj.duration / PLAN_SAMPLE_S) + 1))
            glob = np.asarray(traj.position(ts)).reshape(-1, 2)
        out.append((pred, glob))
    return out


def snapshot_maps(result) -> list[tuple[float, np.ndarray, np.ndarray | None]]:
    """Per snapshot: (t s, belief cost map (ny, nz) N, uncertainty map (ny, nz) N^2 or None)."""
    return [(float(s.t), np.asarray(s.cost_map), getattr(s, "uncertainty_map", None))
            for s in result.snapshots]


def json_list(a) -> list:
    """A flat list of the numbers in ``a``, non-finite ones as None (JSON-ready).

    The same as ``windward.io.to_jsonable(np.ravel(a))`` of a numeric array, without a
    Python call per element.

    Examples
    --------
    >>> json_list(np.array([[1.5, np.nan], [np.inf, 2.0]]))
    [1.5, None, None, 2.0]
    """
    a = np.asarray(a).ravel()
    if a.dtype.kind in "biu":
        return a.tolist()
    finite = np.isfinite(a)
    if finite.all():
        return a.tolist()
    out = np.array(a.tolist(), dtype=object)
    out[~finite] = None
    return out.tolist()
