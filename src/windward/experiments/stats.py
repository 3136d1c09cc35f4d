"""Statistics over seeds: means, Student-t 95 % intervals, paired differences.

The one implementation behind ``compare``, ``paper`` and sweeps (the paper's
Sect. 4 compares strategies by their means over runs). Every interval is the
Student-t interval of the mean over seeds; a paired difference (or ratio) is
the one-sample interval of the per-seed differences, so two strategies flown
with the same seeds (same gusts) are compared seed by seed. One table style
for every report: :func:`format_ci`, ``mean [low, high]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["mean_ci", "paired_diff_ci", "Cell", "cell_of", "t_half_width", "format_ci"]


def t_half_width(x: np.ndarray, level: float = 0.95, axis: int = 0) -> np.ndarray | float:
    """Half-width of the Student-t interval of the mean of ``x`` along ``axis`` (n >= 2)."""
    from scipy import stats

    x = np.asarray(x, dtype=float)
    n = x.shape[axis]
    return stats.t.ppf(0.5 + level / 2, n - 1) * x.std(axis=axis, ddof=1) / math.sqrt(n)


def mean_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """Mean and Student-t confidence interval (mean, low, high) of ``values``.

    None and non-finite values are left out; no value gives NaNs; one value (or
    all equal) gives a zero-width interval.
    """
    x = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if len(x) == 0:
        return (math.nan, math.nan, math.nan)
    m = float(x.mean())
    if len(x) < 2 or np.all(x == x[0]):
        return (m, m, m)
    half = float(t_half_width(x, level))
    return (m, m - half, m + half)


def paired_diff_ci(a: Sequence[float], b: Sequence[float], level: float = 0.95):
    """Mean and CI of the paired differences a - b (same seeds)."""
    return mean_ci(np.asarray(a, float) - np.asarray(b, float), level)


@dataclass(frozen=True)
class Cell:
    """Mean and 95 % CI half-width of one metric at one group; ``n`` finite values.

    ``half_width`` is NaN for fewer than two values.
    """

    mean: float
    half_width: float
    n: int


def cell_of(values: Sequence[float]) -> Cell:
    """:func:`mean_ci` of finite ``values`` as a :class:`Cell`."""
    n = len(values)
    if n == 0:
        return Cell(math.nan, math.nan, 0)
    mean, lo, hi = mean_ci(values, 0.95)
    return Cell(mean, (hi - lo) / 2 if n >= 2 else math.nan, n)


def format_ci(mean: float, low: float, high: float, n: int | None = None) -> str:
    """A table cell: ``mean [low, high]`` (3 significant digits), ``(n=k)`` when given.

    ``n/a`` without a finite mean; the mean alone when the interval is empty or
    has zero width.
    """
    if not np.isfinite(mean):
        return "n/a"
    text = f"{mean:.3g}" if low == high or not np.isfinite(low) or not np.isfinite(high) else \
        f"{mean:.3g} [{low:.3g}, {high:.3g}]"
    return text if n is None else f"{text} (n={n})"


def format_cell(cell: Cell) -> str:
    """:func:`format_ci` of a :class:`Cell` (with its ``n``)."""
    if cell.n == 0:
        return "n/a"
    h = cell.half_width
    return format_ci(cell.mean, cell.mean - h, cell.mean + h, cell.n)
