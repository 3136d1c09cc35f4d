"""Figures of the experiments: strategies over seeds (Fig. 9 with bands), sweeps.

:func:`bands_figure` draws curves with their confidence bands (the comparison
figure: mean target uncertainty over time per strategy, 95 % band over seeds);
:func:`sweep_figure` draws each metric against each swept parameter, one line
per strategy. The statistics are computed by :mod:`windward.experiments` and
passed in (figures sit below the experiments and never import them).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from windward.figures.base import new_figure, subplots

__all__ = ["bands_figure", "sweep_figure"]


def bands_figure(bands: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray | None]],
                 ylabel: str, title: str):
    """Curves ``label -> (t, mean, half_width or None)``, each with its band (Fig. 9)."""
    fig, ax = subplots(figsize=(7, 3.6))
    for label, (t, m, half) in bands.items():
        if half is not None:
            ax.fill_between(t, m - half, m + half, alpha=0.25)
        ax.plot(t, m, lw=1.5, label=label)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return fig


def sweep_figure(name: str, strategies: Sequence[str], metrics: Sequence[str],
                 parameters: Sequence[str], aggregate: Callable[[list[str]], Mapping[Any, Any]]):
    """Each metric against each swept parameter, one line per strategy, 95 % CI band.

    ``aggregate(by)`` returns ``{group values: {strategy: {metric: cell}}}`` with
    cells carrying ``mean`` and ``half_width`` (NaN: no interval). A panel for
    parameter p pools the runs over the other swept parameters. Without swept
    parameters, each panel shows one point per strategy with its interval.
    Non-numeric parameter values are placed at equal spacing.
    """
    params = list(parameters) or [None]
    panels = [(m, p) for m in metrics for p in params]
    ncols = max(1, min(3, len(panels)))
    nrows = max(1, math.ceil(len(panels) / ncols))
    fig = new_figure((4.2 * ncols, 3.0 * nrows))
    for i, (metric, param) in enumerate(panels):
        ax = fig.add_subplot(nrows, ncols, i + 1)
        if param is None:
            _strategy_points(ax, aggregate([])[()], strategies, metric)
        else:
            _parameter_lines(ax, aggregate([param]), strategies, metric)
            ax.set_xlabel(param)
        ax.set_ylabel(metric)
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(fontsize="small")
    if not panels:
        fig.add_subplot(1, 1, 1).text(0.5, 0.5, "no finished runs", ha="center", va="center")
    fig.suptitle(f"sweep {name}: mean and 95 % CI over seeds")
    return fig


def _strategy_points(ax, agg: Mapping[str, Any], strategies: Sequence[str], metric: str) -> None:
    for j, s in enumerate(strategies):
        c = agg[s][metric]
        ax.errorbar([j], [c.mean], yerr=None if math.isnan(c.half_width) else
                    [c.half_width], fmt="o", capsize=4, label=s)
    ax.set_xticks(range(len(strategies)), strategies)


def _parameter_lines(ax, agg: Mapping[Any, Any], strategies: Sequence[str], metric: str) -> None:
    keys = list(agg)
    numeric = all(isinstance(k[0], float) for k in keys)
    xs = [k[0] for k in keys] if numeric else list(range(len(keys)))
    for s in strategies:
        cells = [agg[k][s][metric] for k in keys]
        mean = [c.mean for c in cells]
        half = [0.0 if math.isnan(c.half_width) else c.half_width for c in cells]
        (line,) = ax.plot(xs, mean, marker="o", label=s)
        ax.fill_between(xs, [m - h for m, h in zip(mean, half, strict=True)],
                        [m + h for m, h in zip(mean, half, strict=True)],
                        color=line.get_color(), alpha=0.2, linewidth=0)
    if not numeric:
        ax.set_xticks(xs, [str(k[0]) for k in keys])
