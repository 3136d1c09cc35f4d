"""Resource budget of a mission, estimated from the scenario's fields before anything is
allocated (issue 12, contract item 3).

:func:`estimate` turns a scenario into an :class:`Estimate` of peak memory and wall
time with pure arithmetic: grid cells (``area / cell_size^2``) times the bytes a cell
costs (belief, cost maps, navigation graph, snapshots), time steps (``duration / dt``)
times the cost of one tick per vehicle, CL-RRT work per replan (``expansions x
segment_s / rollout_dt``), record sizes (``duration / record_period x (targets +
vehicles ...)``) and routing events (cells per Dijkstra and A*, ``(m + n)^2`` per
sparse assignment and local search). :func:`check_budget` compares it with a
:class:`Budget` (default: 8 GiB and 12 h per mission, which fits a 2-core, 24 GiB
machine running two missions at once) and names the field that drives the largest part.
The per-unit costs below were measured on that machine (the mission's level timers,
``benchmarks/mission.py``; ``benchmarks/routing.py --speed`` for the assignment) and
rounded up about 1.5x: the estimate is an upper bound of the typical run, not a
promise to the byte. This module imports nothing from windward (the scenario is read
through its attributes), so :mod:`windward.scenario` can call it during validation.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

__all__ = ["Budget", "DEFAULT_BUDGET", "Estimate", "BudgetError", "estimate", "check_budget",
           "check_experiment", "machine_memory_bytes", "available_cores"]

GiB = 2**30

# measured per-unit costs (2-core machine, paper scenario, rounded up ~1.5x)
BASE_BYTES = 512 * 2**20  # interpreter, numpy/scipy/matplotlib, figures: 277-460 MB measured
BYTES_PER_CELL = 1024  # belief, cost maps, graph, snapshots: 640-780 B/cell measured
BYTES_PER_RECORD_FLOAT = 24  # list of small arrays, then Parquet columns (3 copies)
BYTES_PER_RECORD = 1000  # six small numpy arrays per record tick
BYTES_PER_PATH_SAMPLE = 160  # one (n, 2) array every 0.1 s
BYTES_PER_TREE_STATE = 2 * 6 * 8  # CL-RRT padded paths (6 floats) and temporaries
S_PER_TICK = 60e-6  # the mission loop's own work per tick
S_PER_VEHICLE_TICK = 80e-6  # dynamics (RK4), belief update, collision test: ~40 us measured
S_PER_REPLAN = 5e-3  # CL-RRT set-up and choice per vehicle and replan
S_PER_ROLLOUT_STEP = 12e-6  # one expansion step of one branch: ~7 us measured
S_PER_CELL_EVENT = 8e-6  # Dijkstra + A* per cell per routing event: ~4.4 us measured
S_PER_ASSIGN_VERTEX2 = 5e-8  # plan_routes per (m + n)^2: 27-39 ms at 1000 x 50 measured
PATH_PERIOD_S = 0.1


@dataclass(frozen=True)
class Budget:
    """What one mission may use: peak memory (bytes) and estimated wall time (s)."""

    memory_bytes: float = 8 * GiB
    wall_s: float = 12 * 3600.0

    def scaled(self, factor: float) -> Budget:
        """This budget times ``factor`` (the CLI's ``--budget``)."""
        if not (math.isfinite(factor) and factor > 0):
            raise ValueError(f"budget factor must be a positive number, got {factor}")
        return replace(self, memory_bytes=self.memory_bytes * factor,
                       wall_s=self.wall_s * factor)


DEFAULT_BUDGET = Budget()


@dataclass(frozen=True)
class Estimate:
    """Estimated peak memory and wall time of one mission, with the parts by field.

    ``memory_parts`` / ``time_parts`` map a scenario field path (the one that drives
    the part) to (bytes or seconds, a short explanation).
    """

    memory_bytes: float
    wall_s: float
    memory_parts: dict[str, tuple[float, str]] = field(default_factory=dict)
    time_parts: dict[str, tuple[float, str]] = field(default_factory=dict)


class BudgetError(ValueError):
    """A scenario exceeds the budget; ``field`` is the path of the driving field."""

    def __init__(self, field_path: str, reason: str):
        self.field = field_path
        self.reason = reason
        super().__init__(f"{field_path}: {reason}")


def _bytes(b: float) -> str:
    for unit, size in (("TiB", 2**40), ("GiB", GiB), ("MiB", 2**20)):
        if b >= size:
            return f"{b / size:.3g} {unit}"
    return f"{b:.0f} B"


def _seconds(t: float) -> str:
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if t >= size:
            return f"{t / size:.3g} {unit}"
    return f"{t:.3g} s"


def _driver(*candidates: tuple[str, float]) -> str:
    """The field whose ratio to its `paper` value is largest (the first on ties)."""
    return max(candidates, key=lambda kv: kv[1])[0]


def _parts(items: list[tuple[str, float, str]]) -> dict[str, tuple[float, str]]:
    """Parts by field; two parts driven by one field add up (the larger one's text)."""
    out: dict[str, tuple[float, str]] = {}
    for key, value, why in items:
        if key in out:
            old, old_why = out[key]
            out[key] = (old + value, why if value > old else old_why)
        else:
            out[key] = (value, why)
    return out


def estimate(s, duration_s: float | None = None) -> Estimate:
    """Memory and wall time of a mission of scenario ``s`` (duck-typed :class:`Scenario`).

    Parameters
    ----------
    s : windward.scenario.Scenario
        Validated by the schema (positive steps and sizes); nothing is allocated.
    duration_s : float, optional
        Simulated seconds; default ``s.mission.duration_s``.
    """
    b, cell = s.world.bounds, s.world.cell_size_m
    area = (b.y_max - b.y_min) * (b.z_max - b.z_min)
    cells = area / cell**2
    n, m = len(s.team.starts), len(s.targets)
    ms, rrt = s.mission, s.planning.clrrt
    duration = ms.duration_s if duration_s is None else duration_s
    ticks = duration / ms.dt_s
    records = duration / min(max(ms.record_period_s, ms.dt_s), duration) + 2
    per_record = 1 + m + 4 * n + n * (n - 1) / 2
    edge_steps = math.ceil(rrt.segment_s / rrt.rollout_dt_s) + 1
    replans = n * max(duration / ms.replan_period_s, 1.0)
    spacing = max(cell, math.sqrt(area / m))
    events = n + n * duration * s.planning.nominal_speed_mps / spacing
    # the field named for a part is the one furthest from the `paper` scenario's value
    dur = ("mission.duration_s", duration / 600)
    grid_field = _driver(("world.cell_size_m", (0.5 / cell) ** 2), ("world.bounds", area / 200))
    tick_field = _driver(("mission.dt_s", 0.01 / ms.dt_s), dur)
    tree_field = _driver(("planning.clrrt.expansions", rrt.expansions / 200),
                         ("planning.clrrt.rollout_dt_s", 0.05 / rrt.rollout_dt_s),
                         ("planning.clrrt.segment_s", rrt.segment_s / 1.0),
                         ("planning.clrrt.batch_size", rrt.batch_size / 50))
    rrt_field = _driver(("planning.clrrt.expansions", rrt.expansions / 200),
                        ("planning.clrrt.rollout_dt_s", 0.05 / rrt.rollout_dt_s),
                        ("planning.clrrt.segment_s", rrt.segment_s / 1.0),
                        ("mission.replan_period_s", 0.5 / ms.replan_period_s), dur)
    record_field = _driver(("mission.record_period_s", 0.5 / ms.record_period_s), dur)
    event_field = _driver(("world.cell_size_m", (0.5 / cell) ** 2), ("world.bounds", area / 200),
                          ("targets", ((m + n) / 13) ** 2), dur)
    memory = [
        (grid_field, cells * BYTES_PER_CELL, f"{cells:.3g} grid cells"),
        (record_field, records * (BYTES_PER_RECORD + per_record * BYTES_PER_RECORD_FLOAT)
         + duration / PATH_PERIOD_S * BYTES_PER_PATH_SAMPLE, f"{records:.3g} record ticks"),
        (tree_field, n * (1 + rrt.expansions + rrt.batch_size) * edge_steps
         * BYTES_PER_TREE_STATE,
         f"CL-RRT trees of {rrt.expansions} expansions x {edge_steps} steps"),
    ]
    time_parts = [
        (tick_field, ticks * (S_PER_TICK + n * S_PER_VEHICLE_TICK),
         f"{ticks:.3g} ticks x {n} vehicle(s)"),
        (rrt_field, replans * (S_PER_REPLAN + rrt.expansions * edge_steps * S_PER_ROLLOUT_STEP),
         f"{replans:.3g} replans x {rrt.expansions} expansions x {edge_steps} steps"),
        (event_field, events * (cells * S_PER_CELL_EVENT + (m + n) ** 2 * S_PER_ASSIGN_VERTEX2),
         f"about {events:.3g} routing events over {cells:.3g} cells"),
    ]
    mem, tim = _parts(memory), _parts(time_parts)
    return Estimate(
        memory_bytes=BASE_BYTES + sum(v for v, _ in mem.values()),
        wall_s=sum(v for v, _ in tim.values()),
        memory_parts=mem,
        time_parts=tim,
    )


def check_budget(s, budget: Budget = DEFAULT_BUDGET, duration_s: float | None = None) -> Estimate:
    """Raise :class:`BudgetError` naming the driving field if ``s`` exceeds ``budget``.

    Returns
    -------
    Estimate
        When the scenario fits.
    """
    est = estimate(s, duration_s)
    hint = "(scale the budget with --budget)"
    if est.memory_bytes > budget.memory_bytes:
        key, (value, why) = max(est.memory_parts.items(), key=lambda kv: kv[1][0])
        raise BudgetError(key, f"{why} need an estimated {_bytes(est.memory_bytes)} of memory "
                          f"({_bytes(value)} of it from this field); the budget is "
                          f"{_bytes(budget.memory_bytes)} {hint}")
    if est.wall_s > budget.wall_s:
        key, (value, why) = max(est.time_parts.items(), key=lambda kv: kv[1][0])
        raise BudgetError(key, f"{why}: an estimated {_seconds(est.wall_s)} of wall time "
                          f"({_seconds(value)} of it from this field); the budget is "
                          f"{_seconds(budget.wall_s)} {hint}")
    return est


def available_cores() -> int:
    """The cores this process may run on (its affinity where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


#: The memory limits of a container (cgroup v2, v1), read as Dask's local cluster reads
#: them (``distributed.system``) when it caps its workers: "max" or ~2^63 means none.
CGROUP_LIMITS = ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes")


def machine_memory_bytes() -> float:
    """The memory this process's missions may use (bytes): the machine's physical memory,
    or its container's limit (:data:`CGROUP_LIMITS`) where lower; 24 GiB (the 2-core
    machine the budget's unit costs were measured on) where the OS tells neither. A limit
    set on the process's own cgroup below the root is not read (nor is it by Dask)."""
    limits = []
    try:
        pages, page = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
        if pages > 0 and page > 0:  # -1: indeterminate
            limits.append(float(pages * page))
    except (AttributeError, ValueError, OSError):
        pass
    for path in CGROUP_LIMITS:
        try:
            text = Path(path).read_text(encoding="ascii").strip()
        except OSError:
            continue
        if text.isdigit() and 0 < int(text) < 2**62:
            limits.append(float(text))
    return min(limits) if limits else 24.0 * GiB


def check_experiment(est: Estimate, workers: int, total_memory_bytes: float | None = None
                     ) -> None:
    """Raise :class:`BudgetError` (field ``--workers``) if ``workers`` missions of ``est`` at
    once need more memory than ``total_memory_bytes`` (default: this machine's,
    :func:`machine_memory_bytes`)."""
    if total_memory_bytes is None:
        total_memory_bytes = machine_memory_bytes()
    if workers * est.memory_bytes > total_memory_bytes:
        raise BudgetError("--workers", f"{workers} workers x {_bytes(est.memory_bytes)} per "
                          f"mission exceed the {_bytes(total_memory_bytes)} of memory")
