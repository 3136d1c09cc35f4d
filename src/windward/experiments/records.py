"""Task records and the results table: ``tasks/<id>.json`` and ``results.parquet``.

Each finished task is one JSON record (group, parameters, strategy, seed, the
raw summary or the error, per-iteration lists such as the edge cost errors of
Fig. 8) beside ``tasks/<id>.series.parquet``, the run's time series that the
comparison figures draw (``t`` and ``target_uncertainty.<j>``). Both are
written atomically (:func:`windward.io.write_atomic`), the series first: a
record exists only with its series, so an experiment killed at any moment
loses nothing and duplicates nothing. :func:`build_table` rebuilds the table
from the records, one row per task in task order. Summary metrics to columns
(:func:`flatten_summary`): numbers (and booleans, as 0/1) become one column
each; a list of numbers such as ``per_target_mean_uncertainty`` becomes
``per_target_mean_uncertainty.0``, ``.1``, ... (target order); a dict of
numbers ``key.sub``; strings and anything else stay in the record only. Failed
runs have metrics null and ``error`` set.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from windward.experiments.tasks import RECORD_FORMAT, SweepTask, canonical
from windward.io import write_atomic

if TYPE_CHECKING:
    import pyarrow as pa

    from windward.experiments.spec import SweepSpec

__all__ = ["RESERVED_COLUMNS", "record_path", "series_path", "write_record", "read_records",
           "read_series", "flatten_summary", "build_table", "n_failed_of", "is_wall_clock_metric"]

log = logging.getLogger(__name__)

RESERVED_COLUMNS = ("task_id", "group", "strategy", "seed", "warnings", "error")


def record_path(out_dir: Path, task_id: str) -> Path:
    """Where the record of task ``task_id`` lives under an experiment's output directory."""
    return Path(out_dir) / "tasks" / f"{task_id}.json"


def series_path(out_dir: Path, task_id: str) -> Path:
    """Where the time series of task ``task_id`` lives (beside its record)."""
    return Path(out_dir) / "tasks" / f"{task_id}.series.parquet"


def write_record(
    out_dir: Path, record: Mapping[str, Any], series: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """Write one task record atomically (NaN kept: the records are read back by windward).

    ``series`` (name -> 1-D array, equal lengths) is written first, to
    :func:`series_path`; the record then names it under ``series``. Returns the
    record as written.
    """
    record = dict(record)
    record["series"] = None
    if series:
        import numpy as np
        import pyarrow as pa

        from windward.io import write_table

        path = series_path(out_dir, record["task_id"])
        write_table(pa.table({k: np.asarray(v) for k, v in series.items()}), path)
        record["series"] = path.name
    write_atomic(record_path(out_dir, record["task_id"]), json.dumps(record, allow_nan=True))
    return record


def read_series(out_dir: str | Path, record: Mapping[str, Any]) -> dict[str, Any]:
    """The time series of a record (name -> ndarray); empty if it has none."""
    if not record.get("series"):
        return {}
    from windward.io import read_parquet

    return read_parquet(Path(out_dir) / "tasks" / record["series"])


def read_records(out_dir: str | Path, tasks: Sequence[SweepTask]) -> dict[str, dict[str, Any]]:
    """The finished-task records under ``out_dir/tasks/`` that belong to ``tasks``.

    A record that cannot be read, does not match its task (different group,
    parameters, strategy or seed) or misses its time series is ignored with a
    warning, so the task reruns.
    Records of tasks not in ``tasks`` (an older version of the sweep) are ignored.
    """
    out = Path(out_dir)
    records: dict[str, dict[str, Any]] = {}
    for task in tasks:
        path = record_path(out, task.task_id)
        if not path.is_file():
            continue
        try:
            rec = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            log.warning("ignoring unreadable task record %s: %s", path, exc)
            continue
        expected = (RECORD_FORMAT, task.task_id, task.group, canonical(task.params),
                    task.strategy, task.seed)
        got = (rec.get("format"), rec.get("task_id"), rec.get("group", ""),
               canonical(rec.get("params")), rec.get("strategy"), rec.get("seed"))
        if got != expected:
            log.warning("ignoring task record %s: it does not match its task", path)
            continue
        if rec.get("series") and not (out / "tasks" / str(rec["series"])).is_file():
            log.warning("ignoring task record %s: its time series is missing", path)
            continue
        records[task.task_id] = rec
    return records


def flatten_summary(summary: Mapping[str, Any]) -> dict[str, int | float]:
    """Numeric summary metrics as flat columns.

    Numbers stay; booleans become 0/1; a list of numbers ``x`` becomes ``x.0``,
    ``x.1``, ...; a dict ``d`` becomes ``d.key``; anything else is skipped.
    Names in ``task_id``, ``strategy``, ``seed``, ``error`` are skipped (the sweep
    owns those columns).

    Examples
    --------
    >>> flatten_summary({"a": 1.5, "b": [1, 2], "c": "x", "d": True})
    {'a': 1.5, 'b.0': 1, 'b.1': 2, 'd': 1}
    """
    out: dict[str, int | float] = {}

    def visit(name: str, value: Any) -> None:
        if isinstance(value, bool):
            out[name] = int(value)
        elif isinstance(value, int | float):
            out[name] = value
        elif isinstance(value, list | tuple):
            for i, v in enumerate(value):
                if isinstance(v, bool | int | float):
                    visit(f"{name}.{i}", v)
        elif isinstance(value, Mapping):
            for k, v in value.items():
                visit(f"{name}.{k}", v)

    for key, value in summary.items():
        if key not in RESERVED_COLUMNS:
            visit(str(key), value)
    return out


def _param_array(values: list[Any]) -> pa.Array:
    import pyarrow as pa

    if all(isinstance(v, bool) for v in values):
        return pa.array(values, pa.bool_())
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return pa.array(values, pa.int64())
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return pa.array([float(v) for v in values], pa.float64())
    if all(isinstance(v, str) for v in values):
        return pa.array(values, pa.string())
    return pa.array([canonical(v) for v in values], pa.string())  # lists, mixed: JSON text


def build_table(
    spec: SweepSpec | Sequence[str],
    tasks: Sequence[SweepTask],
    records: Mapping[str, Mapping[str, Any]],
) -> pa.Table:
    """One row per finished task, in task order (whatever order they finished in).

    ``spec`` is the sweep, or just its swept parameters (none for a comparison).
    Columns: ``task_id``, ``group`` (only when some task has one: ``paper``),
    one per swept parameter (dotted key), ``strategy``,
    ``seed``, every flattened numeric metric (see :func:`flatten_summary`; int64
    when every value is an integer, else float64; null for failed runs), ``error``
    (null for successful runs).
    """
    import pyarrow as pa

    parameters = list(getattr(spec, "parameters", spec))
    rows = [(t, records[t.task_id]) for t in tasks if t.task_id in records]
    metrics: dict[str, dict[str, int | float]] = {}
    names: dict[str, None] = {}
    for task, rec in rows:
        flat = flatten_summary(rec["summary"]) if rec.get("summary") is not None else {}
        metrics[task.task_id] = flat
        for k in flat:
            if k not in parameters:
                names.setdefault(k)
    columns: dict[str, pa.Array] = {"task_id": pa.array([t.task_id for t, _ in rows], pa.string())}
    if any(t.group for t in tasks):
        columns["group"] = pa.array([t.group for t, _ in rows], pa.string())
    for key in parameters:
        columns[key] = _param_array([t.params[key] for t, _ in rows]) if rows else pa.array(
            [], pa.float64())
    columns["strategy"] = pa.array([t.strategy for t, _ in rows], pa.string())
    columns["seed"] = pa.array([t.seed for t, _ in rows], pa.int64())
    for name in names:
        vals = [metrics[t.task_id].get(name) for t, _ in rows]
        present = [v for v in vals if v is not None]
        is_int = all(isinstance(v, int) for v in present)
        columns[name] = pa.array(
            [None if v is None else (v if is_int else float(v)) for v in vals],
            pa.int64() if is_int else pa.float64(),
        )
    columns["warnings"] = pa.array([rec.get("warnings") for _, rec in rows], pa.int64())
    columns["error"] = pa.array([rec.get("error") for _, rec in rows], pa.string())
    return pa.table(columns)


def n_failed_of(table: pa.Table) -> int:
    """Number of failed runs (non-null ``error``) in a results table."""
    return table.num_rows - table.column("error").null_count


def is_wall_clock_metric(name: str) -> bool:
    """Metrics measured on the wall clock, which differ between otherwise equal runs.

    ``wall_time_s``, ``real_time_factor`` and the per-level timers ``time_*``;
    they are kept in the table but left out of ``summary.md`` and the figure by
    default, and out of the "same results" guarantee.
    """
    return name in ("wall_time_s", "real_time_factor") or name.startswith("time_")


