"""Mission metrics (paper Sect. 4, Figs. 8-9) and the run's summary.

The summary of a run (:class:`MissionSummary`, built by :func:`mission_summary`)
is built from these: the time-averaged target uncertainty trace(Sigma_D(v_i))
(Fig. 9) over the whole run, per target, for the worst target and after a
warm-up (:func:`time_mean_after`); the edge cost error between the believed and
the true target adjacency (Fig. 8); the smallest vehicle separation; the mean
tracking error (kept by the fleet); and the visits. A *visit* is a vehicle
reaching the next target of its route from outside that target's visit radius
(:func:`inside_radius` at the tick before; counted by the mission), so a vehicle
re-routed while it sits inside a radius does not count again; per target, the
longest time without a visit counts from the mission's start to its end
(:func:`longest_gaps`). The separation of a mission is taken every step inside the
fleet's flying loop; :func:`min_pair_distance` is the same minimum for one instant.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["time_mean", "time_mean_after", "min_pair_distance", "pair_distances",
           "edge_cost_error", "inside_radius", "longest_gaps", "MissionSummary",
           "mission_summary"]


def time_mean(t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Time average over axis 0 of samples at times ``t`` (trapezoid rule)."""
    if len(t) < 2:
        return values[0].astype(float)
    return np.trapezoid(values, t, axis=0) / (t[-1] - t[0])


def time_mean_after(t: np.ndarray, values: np.ndarray, t0: float) -> np.ndarray | None:
    """Time average over ``[t0, t[-1]]`` of the piecewise-linear interpolant of the samples.

    Parameters
    ----------
    t : (T,) ndarray, s
        Increasing sample times.
    values : (T, ...) ndarray
        Samples at ``t``.
    t0 : float, s
        Start of the window (a warm-up ``metrics.warmup_s`` from ``t[0]`` = 0).

    Returns
    -------
    ndarray of shape values.shape[1:], or None
        The trapezoid integral over ``[t0, t[-1]]`` (the value at ``t0`` interpolated)
        divided by ``t[-1] - t0``; None when ``t0 >= t[-1]`` (no window).

    Examples
    --------
    >>> import numpy as np
    >>> float(time_mean_after(np.array([0.0, 2.0, 4.0]), np.array([4.0, 0.0, 2.0]), 1.0))
    1.0
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(values, dtype=float)
    if t0 >= t[-1]:
        return None
    if t0 <= t[0]:
        return time_mean(t, v)
    k = int(np.searchsorted(t, t0, side="right"))  # t[k - 1] <= t0 < t[k]
    w = (t0 - t[k - 1]) / (t[k] - t[k - 1])
    first = v[k - 1] + w * (v[k] - v[k - 1])
    tt = np.concatenate([[t0], t[k:]])
    vv = np.concatenate([first[None], v[k:]], axis=0)
    return np.trapezoid(vv, tt, axis=0) / (tt[-1] - t0)


def inside_radius(positions: np.ndarray, targets: np.ndarray, radius: float) -> np.ndarray:
    """(n, m) bool: vehicle i is within ``radius`` (m) of target j (boundary included)."""
    # one coordinate at a time: no (n, m, 2) temporary to slice strided
    dy = positions[:, 0, None] - targets[None, :, 0]
    dz = positions[:, 1, None] - targets[None, :, 1]
    return dy * dy + dz * dz <= radius**2


def longest_gaps(visit_times: Sequence[Sequence[float]], t_end: float,
                 t_start: float = 0.0) -> np.ndarray:
    """Per target, the longest time without a visit, the mission's start and end included.

    Parameters
    ----------
    visit_times : sequence of m sequences of float, s
        The times of each target's visits.
    t_end : float, s
        End of the mission.
    t_start : float, s
        Start of the mission.

    Returns
    -------
    (m,) ndarray, s
        ``max(diff([t_start, *sorted(times), t_end]))``; ``t_end - t_start`` for a target
        never visited.

    Examples
    --------
    >>> longest_gaps([[10.0, 30.0], [], [59.0]], 60.0).tolist()
    [30.0, 60.0, 59.0]
    """
    out = np.empty(len(visit_times))
    for j, times in enumerate(visit_times):
        edges = np.concatenate([[t_start], np.sort(np.asarray(times, dtype=float)), [t_end]])
        out[j] = np.max(np.diff(edges))
    return out


def min_pair_distance(pos: np.ndarray) -> float:
    """Smallest distance between two vehicles (called every tick: plain Python for a few
    vehicles is several times faster than numpy's fancy indexing)."""
    if len(pos) > 8:
        return float(pair_distances(pos).min())
    p = pos.tolist()
    best = min(
        (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2
        for k, a in enumerate(p) for b in p[k + 1:]
    )
    return best**0.5


@functools.cache
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(n, k=1)


def pair_distances(pos: np.ndarray) -> np.ndarray:
    """Distances of all vehicle pairs (i < j), (n (n - 1) / 2,)."""
    i, j = _pairs(len(pos))
    d = pos[i] - pos[j]
    return np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)


def edge_cost_error(A, A_truth) -> float:
    """Mean absolute edge-cost error over the graph's edges (the paper's Fig. 8 metric).

    Parameters
    ----------
    A, A_truth : (N, N) array_like
        Adjacency matrices of the same graph (inf = no edge), e.g. from the
        belief and from the true cost map. The diagonal (vertex weights) is ignored.

    Returns
    -------
    float
        mean over off-diagonal entries finite in both of ``|A - A_truth|``.

    Raises
    ------
    ValueError
        If the shapes differ, an entry is NaN, the two disagree on which edges
        exist, or there is no edge.

    Examples
    --------
    >>> import numpy as np
    >>> inf = np.inf
    >>> edge_cost_error([[0, 1.0], [inf, 0]], [[0, 1.5], [inf, 0]])
    0.5
    """
    a = np.asarray(A, dtype=float)
    b = np.asarray(A_truth, dtype=float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"A {a.shape} and A_truth {b.shape} must be equal square matrices")
    if np.isnan(a).any() or np.isnan(b).any():
        raise ValueError("adjacency matrices hold NaN")
    off = ~np.eye(len(a), dtype=bool)
    fa, fb = np.isfinite(a) & off, np.isfinite(b) & off
    if np.any(fa != fb):
        raise ValueError("A and A_truth disagree on which edges exist")
    if not fa.any():
        raise ValueError("the graph has no edge")
    return float(np.mean(np.abs(a[fa] - b[fa])))


# --------------------------------------------------------------------------- the summary


@dataclass(frozen=True)
class MissionSummary:
    """The summary metrics of one mission (``summary.json``; :meth:`as_dict`).

    Attributes
    ----------
    scenario, strategy : str
    seed, n_vehicles, n_targets : int
    mean_target_uncertainty : float, N^2
        Time average (whole run) of the mean over targets of trace(Sigma_D) (Fig. 9).
    per_target_mean_uncertainty : tuple of float, N^2
        Each target's time-mean trace, in target order.
    final_mean_target_uncertainty : float, N^2
        Mean over targets of trace(Sigma_D) at the end.
    edge_cost_error_first, edge_cost_error_last : float
        Fig. 8's edge cost error at the first and the last routing event.
    min_vehicle_separation : float or None, m
        Smallest per-tick distance between two vehicles (None for one vehicle).
    mean_tracking_error : float, m
    collisions, fallbacks, routing_iterations : int
    visits : int
        Route targets reached from outside their visit radius (see the module docstring).
    sim_time_s, wall_time_s : float, s
    real_time_factor : float or None
    time_routing_s, time_global_planner_s, time_local_planner_s, time_dynamics_and_belief_s
        Wall time (s) in each level.
    per_target_visits : tuple of int
        Visits of each target, in target order (sums to ``visits``).
    per_target_longest_gap_s : tuple of float, s
        Each target's longest time without a visit, mission start and end included.
    worst_target_mean_uncertainty : float, N^2
        max of ``per_target_mean_uncertainty``.
    steady_mean_target_uncertainty : float or None, N^2
        As ``mean_target_uncertainty`` over ``[warmup_s, sim_time_s]`` (None if the run is
        no longer than the warm-up).
    warmup_s : float, s
        The warm-up used (``scenario.metrics.warmup_s``).
    """

    scenario: str
    strategy: str
    seed: int
    n_vehicles: int
    n_targets: int
    mean_target_uncertainty: float
    per_target_mean_uncertainty: tuple[float, ...]
    final_mean_target_uncertainty: float
    edge_cost_error_first: float
    edge_cost_error_last: float
    min_vehicle_separation: float | None
    mean_tracking_error: float
    collisions: int
    fallbacks: int
    routing_iterations: int
    visits: int
    sim_time_s: float
    wall_time_s: float
    real_time_factor: float | None
    time_routing_s: float
    time_global_planner_s: float
    time_local_planner_s: float
    time_dynamics_and_belief_s: float
    per_target_visits: tuple[int, ...]
    per_target_longest_gap_s: tuple[float, ...]
    worst_target_mean_uncertainty: float
    steady_mean_target_uncertainty: float | None
    warmup_s: float

    def as_dict(self) -> dict:
        """The summary as a plain dict in field order, tuples as lists (JSON-ready)."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


def mission_summary(
    *,
    names: tuple[str, str, int],
    t: np.ndarray,
    target_uncertainty: np.ndarray,
    visit_times: Sequence[Sequence[float]],
    edge_cost_errors: Sequence[float],
    min_separation: float | None,
    mean_tracking_error: float,
    counts: Mapping[str, int],
    sim_time_s: float,
    wall_time_s: float,
    timers: Mapping[str, float],
    warmup_s: float,
) -> MissionSummary:
    """Build the summary of a run from its records.

    Parameters
    ----------
    names : (scenario, strategy, seed)
    t : (T,) ndarray, s
        Record times (from 0).
    target_uncertainty : (T, m) ndarray, N^2
        trace(Sigma_D) at each target at each record time.
    visit_times : m sequences of float, s
        Each target's visit times (see :func:`arrivals`).
    edge_cost_errors : sequence of float
        Fig. 8's error at each routing event (>= 1 event).
    min_separation : float or None, m
    mean_tracking_error : float, m
    counts : mapping
        ``n_vehicles``, ``collisions``, ``fallbacks``.
    sim_time_s, wall_time_s : float, s
    timers : mapping
        ``routing_s``, ``global_planner_s``, ``local_planner_s``, ``dynamics_and_belief_s``.
    warmup_s : float, s
        Start of the steady window.

    Returns
    -------
    MissionSummary
    """
    per_target = time_mean(t, target_uncertainty)
    steady = time_mean_after(t, target_uncertainty, warmup_s)
    per_visits = tuple(len(v) for v in visit_times)
    scenario, strategy, seed = names
    return MissionSummary(
        scenario=scenario,
        strategy=strategy,
        seed=int(seed),
        n_vehicles=int(counts["n_vehicles"]),
        n_targets=int(target_uncertainty.shape[1]),
        mean_target_uncertainty=float(np.mean(per_target)),
        per_target_mean_uncertainty=tuple(float(v) for v in per_target),
        final_mean_target_uncertainty=float(target_uncertainty[-1].mean()),
        edge_cost_error_first=float(edge_cost_errors[0]),
        edge_cost_error_last=float(edge_cost_errors[-1]),
        min_vehicle_separation=None if min_separation is None else float(min_separation),
        mean_tracking_error=float(mean_tracking_error),
        collisions=int(counts["collisions"]),
        fallbacks=int(counts["fallbacks"]),
        routing_iterations=len(edge_cost_errors),
        visits=sum(per_visits),
        sim_time_s=float(sim_time_s),
        wall_time_s=float(wall_time_s),
        real_time_factor=sim_time_s / wall_time_s if wall_time_s > 0 else None,
        **{f"time_{k}": float(timers[k]) for k in
           ("routing_s", "global_planner_s", "local_planner_s", "dynamics_and_belief_s")},
        per_target_visits=per_visits,
        per_target_longest_gap_s=tuple(float(g) for g in longest_gaps(visit_times, sim_time_s)),
        worst_target_mean_uncertainty=float(np.max(per_target)),
        steady_mean_target_uncertainty=None if steady is None else float(np.mean(steady)),
        warmup_s=float(warmup_s),
    )
