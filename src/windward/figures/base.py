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

__all__ = ["new_figure", "subplots", "save", "rehearse", "colormap", "vehicle_colors",
           "target_color_scale", "DPI"]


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


DPI = 120  # of a saved figure
PNG_COMPRESS_LEVEL = 3  # zlib level of a PNG: 6 (Pillow's default) took 1.5x the time


def save(fig, path: str | Path, dpi: int = DPI, *, tight: bool = True) -> Path:
    """Write ``fig`` to ``path`` atomically (parents created); the format is the suffix.

    ``tight`` crops the white margin (``bbox_inches="tight"``). Without it, a PNG whose
    pixels are all opaque is written as RGB at zlib level :data:`PNG_COMPRESS_LEVEL`
    (:func:`_write_png`: the same pixels as ``savefig``'s RGBA, a smaller file, in about
    0.6x the time). A pyplot figure (one with a manager) is closed afterwards, so pyplot
    does not keep it alive.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fmt = path.suffix.lstrip(".") or "png"
    with replacing(path) as tmp:
        if tight or fmt != "png" or not _write_png(fig, tmp, dpi):
            fig.savefig(tmp, dpi=dpi, bbox_inches="tight" if tight else None, format=fmt)
    if getattr(fig.canvas, "manager", None) is not None:
        import matplotlib.pyplot as plt

        plt.close(fig)
    return path


def rehearse(fig, dpi: int = DPI):
    """Draw ``fig`` once, ahead of its data; returns the function that undoes its layout.

    The draw loads the fonts, creates the ticks and fills the text metrics cache of the
    figure's renderer, which the final draw (by :func:`save`, at the same ``dpi``) reuses.
    The returned function puts every Axes back where it was before that draw, so that the
    final draw lays the figure out from where a new figure starts: constrained layout run
    again from its own result can land a pixel off, from the same start it gives the
    same pixels."""
    placed = [(ax, ax.get_position(original=True).frozen(), ax.get_position().frozen(),
               ax.get_in_layout()) for ax in fig.axes]
    old_dpi = fig.dpi
    fig.set_dpi(dpi)
    try:
        fig.canvas.draw()
    finally:
        fig.set_dpi(old_dpi)

    def undo_layout() -> None:
        for ax, original, active, in_layout in placed:
            ax.set_position(original, which="original")
            ax.set_position(active, which="active")
            ax.set_in_layout(in_layout)  # set_position takes an Axes out of the layout

    return undo_layout


def _write_png(fig, path: Path, dpi: int) -> bool:
    """Draw ``fig`` at ``dpi`` on its Agg canvas and write it to ``path`` as an RGB PNG,
    with the metadata ``savefig`` writes (software, dpi); False (nothing written) if the
    figure has a transparent pixel or another canvas."""
    import matplotlib
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image, PngImagePlugin

    if type(fig.canvas) is not FigureCanvasAgg:
        return False
    old_dpi = fig.dpi
    fig.set_dpi(dpi)
    try:
        fig.canvas.draw()
        rgba = fig.canvas.buffer_rgba()
        if np.asarray(rgba)[..., 3].min() < 255:
            return False
        size = fig.canvas.get_width_height(physical=True)
        im = Image.frombuffer("RGBA", size, rgba, "raw", "RGBA", 0, 1).convert("RGB")
    finally:
        fig.set_dpi(old_dpi)
    info = PngImagePlugin.PngInfo()
    info.add_text("Software", f"Matplotlib version{matplotlib.__version__}, "
                  "https://matplotlib.org/")
    im.save(path, format="png", dpi=(dpi, dpi), pnginfo=info,
            compress_level=PNG_COMPRESS_LEVEL)
    return True


def colormap(name: str):
    """A registered colormap by name (no pyplot)."""
    import matplotlib

    return matplotlib.colormaps[name]


def target_color_scale(result) -> float:
    """Upper end (N^2) of the target colour scale of the replays (``replay.gif``,
    ``replay.html``, ``log.mcap``): the 99th percentile of trace(Sigma_D) over targets and
    time; 1 when that is zero."""
    import numpy as np

    return float(np.percentile(result.timeseries["target_uncertainty"], 99)) or 1.0


def vehicle_colors(n: int) -> list:
    """One colour per vehicle (tab10; tab20 for 11-20 vehicles; cycling beyond)."""
    size = 10 if n <= 10 else 20
    cmap = colormap(f"tab{size}")
    return [cmap(i % size) for i in range(n)]
