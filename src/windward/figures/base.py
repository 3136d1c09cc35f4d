"""The canvas of every figure: new figures on the Agg canvas and the one save().

Figures are :class:`matplotlib.figure.Figure` objects with an Agg canvas
attached, never pyplot figures: no global backend switch, no figure manager,
nothing to close, and they render headless. :func:`save` is the one way a
figure reaches the disk: a temporary sibling, then ``os.replace``, so a reader
(or an interrupted run) never sees a truncated PNG.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from windward.io import replacing

__all__ = ["new_figure", "subplots", "save", "colormap", "vehicle_colors"]


def new_figure(figsize: tuple[float, float], *, constrained: bool = True):
    """A Figure on an Agg canvas (``constrained``: constrained layout)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained" if constrained else None)
    FigureCanvasAgg(fig)
    return fig


def subplots(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float],
             constrained: bool = True, **kwargs: Any):
    """``(fig, axes)`` like ``pyplot.subplots``, on a :func:`new_figure`."""
    fig = new_figure(figsize, constrained=constrained)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def save(fig, path: str | Path, dpi: int = 120, *, tight: bool = True) -> Path:
    """Write ``fig`` to ``path`` atomically (parents created); the format is the suffix.

    ``tight`` crops the white margin (``bbox_inches="tight"``). A pyplot figure
    (one with a manager) is closed afterwards, so pyplot does not keep it alive.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight" if tight else None,
                    format=path.suffix.lstrip(".") or "png")
    if getattr(fig.canvas, "manager", None) is not None:
        import matplotlib.pyplot as plt

        plt.close(fig)
    return path


def colormap(name: str):
    """A registered colormap by name (no pyplot)."""
    import matplotlib

    return matplotlib.colormaps[name]


def vehicle_colors(n: int) -> list:
    """One colour per vehicle (tab10; tab20 for 11-20 vehicles; cycling beyond)."""
    size = 10 if n <= 10 else 20
    cmap = colormap(f"tab{size}")
    return [cmap(i % size) for i in range(n)]
