"""Statistics over seeds: means, Student-t 95 % intervals, paired differences, tables.

The one implementation behind ``compare``, ``paper`` and sweeps (the paper's
Sect. 4 compares strategies by their means over runs). Every interval is the
Student-t interval of the mean over seeds; a paired difference (or ratio) is
the one-sample interval of the per-seed differences, so two strategies flown
with the same seeds (same gusts) are compared seed by seed
(:func:`paired_by_seed`). One table style for every report: a cell is
``mean [low, high]`` (:func:`format_ci`), followed by ``(n=k)`` only where k
differs from the table's nominal number of runs (failed or non-finite runs
left out); the JSON form of a cell is ``{mean, ci_low, ci_high, n}``
(:func:`ci_dict`); :func:`markdown_table` lays the cells out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

__all__ = ["mean_ci", "paired_diff_ci", "paired_by_seed", "Cell", "cell_of", "t_half_width",
           "format_ci", "format_cell", "ci_dict", "format_ci_dict", "markdown_table"]


def t_half_width(x: np.ndarray, level: float = 0.95, axis: int = 0) -> np.ndarray | float:
    """Half-width of the Student-t interval of the mean of ``x`` along ``axis`` (n >= 2)."""
    from scipy import stats

    x = np.asarray(x, dtype=float)
    n = x.shape[axis]
    return stats.t.ppf(0.5 + level / 2, n - 1) * x.std(axis=axis, ddof=1) / math.sqrt(n)


def _finite(values: Sequence[float | None]) -> np.ndarray:
    return np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)


def mean_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """Mean and Student-t confidence interval (mean, low, high) of ``values``.

    None and non-finite values are left out; no value gives NaNs; one value (or
    all equal) gives a zero-width interval.
    """
    x = _finite(values)
    if len(x) == 0:
        return (math.nan, math.nan, math.nan)
    m = float(x.mean())
    if len(x) < 2 or np.all(x == x[0]):
        return (m, m, m)
    half = float(t_half_width(x, level))
    return (m, m - half, m + half)


def paired_diff_ci(a: Sequence[float], b: Sequence[float], level: float = 0.95):
    """Mean and CI of the paired differences a - b (same seeds, same order)."""
    return mean_ci(np.asarray(a, float) - np.asarray(b, float), level)


def paired_by_seed(
    a: Mapping[int, float | None],
    b: Mapping[int, float | None],
    op: Literal["difference", "ratio"] = "difference",
) -> list[float]:
    """Per-seed ``a - b`` (or ``a / b``) over the seeds both hold with finite values,
    in increasing seed order: the sample of a paired interval."""
    def ok(v: Any) -> bool:
        return v is not None and math.isfinite(v)

    seeds = sorted(s for s in set(a) & set(b) if ok(a[s]) and ok(b[s]))
    if op == "ratio":
        return [a[s] / b[s] if b[s] != 0 else math.nan for s in seeds]
    return [a[s] - b[s] for s in seeds]


@dataclass(frozen=True)
class Cell:
    """Mean and 95 % CI half-width of one metric at one group; ``n`` finite values.

    ``half_width`` is NaN for fewer than two values.
    """

    mean: float
    half_width: float
    n: int


def cell_of(values: Sequence[float]) -> Cell:
    """:func:`mean_ci` of the finite ``values`` as a :class:`Cell`."""
    x = _finite(values)
    n = len(x)
    if n == 0:
        return Cell(math.nan, math.nan, 0)
    mean, lo, hi = mean_ci(x, 0.95)
    return Cell(mean, (hi - lo) / 2 if n >= 2 else math.nan, n)


def format_ci(mean: float, low: float, high: float, n: int | None = None) -> str:
    """A table cell: ``mean [low, high]`` (3 significant digits), ``(n=k)`` when given.

    ``n/a`` without a finite mean; the mean alone when the interval is empty or
    has zero width.
    """
    if mean is None or not np.isfinite(mean):
        return "n/a"
    text = f"{mean:.3g}" if low == high or not np.isfinite(low) or not np.isfinite(high) else \
        f"{mean:.3g} [{low:.3g}, {high:.3g}]"
    return text if n is None else f"{text} (n={n})"


def format_cell(cell: Cell, nominal: int | None = None) -> str:
    """:func:`format_ci` of a :class:`Cell`; its ``n`` shown unless it equals ``nominal``."""
    if cell.n == 0:
        return "n/a"
    h = 0.0 if math.isnan(cell.half_width) else cell.half_width
    return format_ci(cell.mean, cell.mean - h, cell.mean + h,
                     None if cell.n == nominal else cell.n)


def ci_dict(values: Sequence[float | None]) -> dict[str, float | int]:
    """The JSON form of a cell: ``{mean, ci_low, ci_high, n}`` of the finite ``values``."""
    m, lo, hi = mean_ci(values)
    return {"mean": m, "ci_low": lo, "ci_high": hi, "n": len(_finite(values))}


def format_ci_dict(d: Mapping[str, Any], nominal: int | None = None) -> str:
    """:func:`format_ci` of a :func:`ci_dict` (its ``n`` shown unless it equals ``nominal``;
    a dict without ``n`` shows none)."""
    n = d.get("n")
    return format_ci(d["mean"], d["ci_low"], d["ci_high"],
                     None if n is None or n == nominal else n)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """The lines of a markdown table (``|`` inside cells escaped)."""
    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"

    return [line(header), "|" + "---|" * len(header), *(line(r) for r in rows)]
