"""A sweep's aggregate: per point and strategy, mean and 95 % CI of each metric.

:func:`aggregate` groups the results table by swept parameters and strategy;
:func:`write_summary_md` writes ``summary.md`` (one table per metric, a paired
difference column per further strategy, the failed runs); :func:`plot_sweep`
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
from windward.experiments.stats import Cell, cell_of, format_cell
from windward.experiments.tasks import canonical
from windward.io import write_atomic

if TYPE_CHECKING:
    import pyarrow as pa

    from windward.experiments.spec import SweepSpec

__all__ = ["aggregate", "metrics_of", "write_summary_md", "plot_sweep"]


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


def _paired_difference(rows: list[dict[str, Any]], metric: str, a: str, b: str) -> Cell:
    """Mean and 95 % CI of (b - a), paired by seed, over the given rows of one point."""
    by_seed: dict[str, dict[int, float]] = {a: {}, b: {}}
    for r in rows:
        v = r.get(metric)
        if r["error"] is None and r["strategy"] in by_seed and v is not None and math.isfinite(v):
            by_seed[r["strategy"]][r["seed"]] = float(v)
    common = sorted(set(by_seed[a]) & set(by_seed[b]))
    return cell_of([by_seed[b][s] - by_seed[a][s] for s in common])


def write_summary_md(table: pa.Table, spec: SweepSpec, path: str | Path) -> str:
    """``summary.md``: per metric, mean ± 95 % CI for every point and strategy.

    With two or more strategies, a column per further strategy gives its
    difference to the first, paired by seed (mean ± 95 % CI of the per-seed
    differences). Failed runs are listed at the end. The text is also returned.
    """
    rows = table.to_pylist()
    metrics = metrics_of(table, spec)
    params = spec.parameters
    failed = [r for r in rows if r["error"] is not None]
    lines = [
        f"# Sweep `{spec.name}`",
        "",
        spec.description or "",
        "",
        f"Base scenario `{spec.base}`; strategies {', '.join(spec.strategies)}; "
        f"{len(spec.seeds)} seeds; {len(rows)} runs in the table, {len(failed)} failed. "
        "Cells: mean [95 % Student-t interval over seeds] (n runs).",
        "",
    ]
    first, others = spec.strategies[0], spec.strategies[1:]
    for m in metrics:
        lines += [f"## {m}", ""]
        head = [*params, *spec.strategies, *(f"{s} − {first} (paired)" for s in others)]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for point in spec.points():
            key = {k: _cell_key(v) for k, v in point.items()}
            sel = [r for r in rows if all(_cell_key(r[k]) == key[k] for k in params)]
            cells = [repr(point[k]) if not isinstance(point[k], int | float) else f"{point[k]:g}"
                     for k in params]
            for s in spec.strategies:
                cells.append(format_cell(cell_of(_finite(
                    [r for r in sel if r["strategy"] == s and r["error"] is None], m))))
            for s in others:
                cells.append(format_cell(_paired_difference(sel, m, first, s)))
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    if failed:
        lines += ["## Failed runs", "", "| task_id | " + " | ".join(params) + " | strategy | seed "
                  "| error |", "|" + "---|" * (len(params) + 4)]
        for r in failed:
            err = str(r["error"]).replace("|", "\\|")
            lines.append(f"| {r['task_id']} | " + " | ".join(str(r[k]) for k in params)
                         + f" | {r['strategy']} | {r['seed']} | {err} |")
        lines.append("")
    text = "\n".join(lines)
    write_atomic(Path(path), text)
    return text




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
