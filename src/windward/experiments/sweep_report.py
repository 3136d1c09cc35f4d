"""A sweep's aggregate: per point and strategy, mean and 95 % CI of each metric.

:func:`aggregate` groups the results table by swept parameters and strategy;
:func:`write_summary_md` writes ``summary.md`` (one table per metric, a paired
difference column per further strategy, the failed runs) and
:func:`write_summary_json` the same cells as JSON; :func:`plot_sweep`
draws ``figures/sweep.png`` through :mod:`windward.figures.experiments`. The
statistics are :mod:`windward.experiments.stats` (the paper's Sect. 4 style:
means over seeds, Student-t intervals, differences paired by seed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from windward.experiments.records import RESERVED_COLUMNS, is_wall_clock_metric
from windward.experiments.stats import (
    Cell,
    cell_of,
    ci_dict,
    format_cell,
    markdown_table,
    paired_by_seed,
)
from windward.experiments.tasks import canonical
from windward.io import write_atomic, write_json

if TYPE_CHECKING:
    import pyarrow as pa

    from windward.experiments.spec import SweepSpec

__all__ = ["aggregate", "metrics_of", "write_summary_md", "write_summary_json", "plot_sweep"]


def _default_metrics(table: pa.Table, spec: SweepSpec) -> list[str]:
    fixed = set(spec.parameters) | set(RESERVED_COLUMNS)
    return [c for c in table.column_names
            if c not in fixed and "." not in c and not is_wall_clock_metric(c)]


def metrics_of(table: pa.Table, spec: SweepSpec) -> list[str]:
    """The metrics a sweep reports: its ``metrics`` present in the table, else the default
    (top-level numeric metrics except the wall-clock ones)."""
    if spec.metrics is None:
        return _default_metrics(table, spec)
    return [m for m in spec.metrics if m in table.column_names]


def _finite(rows: list[dict[str, Any]], metric: str) -> list[float]:
    return [float(r[metric]) for r in rows if r.get(metric) is not None
            and math.isfinite(r[metric])]


def aggregate(
    table: pa.Table, spec: SweepSpec, by: Sequence[str] | None = None
) -> dict[tuple[Any, ...], dict[str, dict[str, Cell]]]:
    """Mean and 95 % CI of every metric per group and strategy.

    Parameters
    ----------
    table
        :func:`build_table` output.
    spec
        The sweep (parameters, strategies, metrics).
    by
        Parameters to group by; default all swept parameters (pooling over none).
        Runs of the other parameters and all seeds are pooled. Failed runs and
        non-finite values are left out (``n`` counts what is used).

    Returns
    -------
    dict
        ``{group values: {strategy: {metric: Cell}}}``, groups in sweep order.
    """
    by = list(spec.parameters if by is None else by)
    rows = table.to_pylist()
    metrics = metrics_of(table, spec)
    out: dict[tuple[Any, ...], dict[str, dict[str, Cell]]] = {}
    for point in spec.points():
        key = tuple(_cell_key(point[k]) for k in by)
        out.setdefault(key, {})
    for key in out:
        for strategy in spec.strategies:
            sel = [r for r in rows if r["error"] is None and r["strategy"] == strategy
                   and tuple(_cell_key(r[k]) for k in by) == key]
            out[key][strategy] = {m: cell_of(_finite(sel, m)) for m in metrics}
    return out


def _cell_key(v: Any) -> Any:
    """A parameter value as it appears in the table (lists are stored as JSON)."""
    if isinstance(v, bool | str) or v is None:
        return v
    if isinstance(v, int | float):
        return float(v)
    return canonical(v)


def _by_seed(rows: list[dict[str, Any]], metric: str, strategy: str) -> dict[int, float]:
    return {r["seed"]: r[metric] for r in rows
            if r["error"] is None and r["strategy"] == strategy and r.get(metric) is not None}


def _paired_sample(rows: list[dict[str, Any]], metric: str, a: str, b: str) -> list[float]:
    """Per-seed b - a over the given rows of one point (the sample of the paired CI)."""
    return paired_by_seed(_by_seed(rows, metric, b), _by_seed(rows, metric, a))


def _point_rows(rows: list[dict[str, Any]], spec: SweepSpec, point: dict[str, Any]):
    key = {k: _cell_key(v) for k, v in point.items()}
    return [r for r in rows if all(_cell_key(r[k]) == key[k] for k in spec.parameters)]


def _ok(rows: list[dict[str, Any]], strategy: str) -> list[dict[str, Any]]:
    return [r for r in rows if r["strategy"] == strategy and r["error"] is None]


def write_summary_md(table: pa.Table, spec: SweepSpec, path: str | Path) -> str:
    """``summary.md``: per metric, mean [95 % CI] for every point and strategy.

    With two or more strategies, a column per further strategy gives its
    difference to the first, paired by seed (mean and 95 % CI of the per-seed
    differences). A cell built from fewer runs than the sweep has seeds shows
    its ``(n=k)``. Failed runs are listed at the end. The text is also returned.
    """
    rows = table.to_pylist()
    metrics = metrics_of(table, spec)
    params = spec.parameters
    nominal = len(spec.seeds)
    failed = [r for r in rows if r["error"] is not None]
    lines = [
        f"# Sweep `{spec.name}`",
        "",
        spec.description or "",
        "",
        f"Base scenario `{spec.base}`; strategies {', '.join(spec.strategies)}; "
        f"{nominal} seeds; {len(rows)} runs in the table, {len(failed)} failed. "
        "Cells: mean [95 % Student-t interval over seeds]; (n=k) where fewer runs count.",
        "",
    ]
    first, others = spec.strategies[0], spec.strategies[1:]
    for m in metrics:
        head = [*params, *spec.strategies, *(f"{s} − {first} (paired)" for s in others)]
        body = []
        for point in spec.points():
            sel = _point_rows(rows, spec, point)
            cells = [repr(point[k]) if not isinstance(point[k], int | float) else f"{point[k]:g}"
                     for k in params]
            cells += [format_cell(cell_of(_finite(_ok(sel, s), m)), nominal)
                      for s in spec.strategies]
            cells += [format_cell(cell_of(_paired_sample(sel, m, first, s)), nominal)
                      for s in others]
            body.append(cells)
        lines += [f"## {m}", "", *markdown_table(head, body), ""]
    if failed:
        body = [[r["task_id"], *(str(r[k]) for k in params), r["strategy"], str(r["seed"]),
                 str(r["error"])] for r in failed]
        lines += ["## Failed runs", "",
                  *markdown_table(["task_id", *params, "strategy", "seed", "error"], body), ""]
    text = "\n".join(lines)
    write_atomic(Path(path), text)
    return text


def write_summary_json(table: pa.Table, spec: SweepSpec, path: str | Path) -> dict[str, Any]:
    """``summary.json``: the cells of ``summary.md`` (``{mean, ci_low, ci_high, n}``).

    ``{"points": [{"params": ..., "strategies": {s: {metric: cell}},
    "paired": {"b - a": {metric: cell}}}], "n_failed": k}``; also returned.
    """
    rows = table.to_pylist()
    metrics = metrics_of(table, spec)
    first, others = spec.strategies[0], spec.strategies[1:]
    points = []
    for point in spec.points():
        sel = _point_rows(rows, spec, point)
        points.append({
            "params": point,
            "strategies": {s: {m: ci_dict(_finite(_ok(sel, s), m)) for m in metrics}
                           for s in spec.strategies},
            "paired": {f"{s} - {first}": {m: ci_dict(_paired_sample(sel, m, first, s))
                                          for m in metrics} for s in others},
        })
    data = {"sweep": spec.name, "points": points,
            "n_failed": sum(r["error"] is not None for r in rows)}
    write_json(Path(path), data)
    return data


def plot_sweep(table: pa.Table, spec: SweepSpec, path: str | Path) -> Path:
    """``figures/sweep.png``: each metric against each swept parameter, one line per
    strategy with its 95 % CI band (see :func:`windward.figures.experiments.sweep_figure`)."""
    from windward.figures import save
    from windward.figures.experiments import sweep_figure

    fig = sweep_figure(spec.name, spec.strategies, metrics_of(table, spec), spec.parameters,
                       lambda by: aggregate(table, spec, by=by))
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    return save(fig, out, dpi=110, tight=False)
