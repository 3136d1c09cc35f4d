"""The canvas of every figure: new figures on the Agg canvas and the one save().

Figures are :class:`matplotlib.figure.Figure` objects with an Agg canvas
attached, never pyplot figures: no global backend switch, no figure manager,
nothing to close, and they render headless. :func:`save` is the one way a
figure reaches the disk: a temporary sibling, then ``os.replace``, so a reader
(or an interrupted run) never sees a truncated PNG.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from windward.io import replacing

__all__ = ["new_figure", "subplots", "save", "figure_bytes", "rehearse", "Rehearsal",
           "colormap", "vehicle_colors", "target_color_scale", "expected_color_scale", "DPI"]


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
    with replacing(path) as tmp:
        _write(fig, tmp, path.suffix.lstrip(".") or "png", dpi, tight)
    return path


def figure_bytes(fig, fmt: str = "png", dpi: int = DPI, *, tight: bool = True) -> bytes:
    """The file :func:`save` writes of ``fig`` in the format ``fmt``, as bytes (in memory)."""
    import io

    buffer = io.BytesIO()
    _write(fig, buffer, fmt, dpi, tight)
    return buffer.getvalue()


def _write(fig, target, fmt: str, dpi: int, tight: bool) -> None:
    """:func:`save`'s drawing of ``fig`` into ``target`` (a path or a binary file)."""
    if tight or fmt != "png" or not _write_png(fig, target, dpi):
        fig.savefig(target, dpi=dpi, bbox_inches="tight" if tight else None, format=fmt)
    if getattr(fig.canvas, "manager", None) is not None:
        import matplotlib.pyplot as plt

        plt.close(fig)


def rehearse(fig, dpi: int = DPI, watch=()) -> Rehearsal:
    """Draw ``fig`` once, ahead of its data (:class:`Rehearsal`); ``watch``: its colour bars
    whose scale comes with the data."""
    return Rehearsal(fig, dpi, watch)


class Rehearsal:
    """A figure drawn once ahead of its data, and what its final draw needs of that draw.

    The draw loads the fonts, creates the ticks and fills the text metrics cache of the
    figure's renderer, which the final draw (by :func:`save`, at the same ``dpi``) reuses.
    :meth:`restore` then either keeps the rehearsal's layout (:meth:`replay`) or puts every
    Axes back where it was before that draw (:meth:`undo_layout`), so that the final draw
    lays the figure out from where a new figure starts: constrained layout run again from
    its own result can land a pixel off, from the same start it gives the same pixels.

    The rehearsal's layout is the layout of the filled figure when nothing it was computed
    from has changed. A fill changes the artists inside the Axes (clipped to them: no room
    taken), the titles (compared as text), and the scale of a colour bar, whose tick labels
    take room: each colour bar in ``watch`` has its tight box recomputed after the fill at
    every position the layout asked for it, and compared with the rehearsal's, to the bit,
    across the bar (all constrained layout reads of it: a vertical bar's left and right
    edges, a horizontal bar's bottom and top; a tick label beyond its end takes no room).
    A fill must not change anything else that takes room (limits, axis labels, legends).

    Parameters
    ----------
    fig : Figure
        On an Agg canvas, with constrained layout (or none).
    dpi : int
        The dpi of its final draw.
    watch : sequence of matplotlib.colorbar.Colorbar
        The colour bars of ``fig`` whose scale may change with the fill.
    """

    def __init__(self, fig, dpi: int = DPI, watch=()):
        self.fig, self.dpi = fig, dpi
        self.before = _placement(fig)
        # (Axes, its original and active position, the edges across it) per layout call
        self.asked: list = []
        for bar in watch:
            bar.ax.get_tightbbox = functools.partial(_recorded_tightbbox, bar.ax,
                                                     _across(bar), self.asked)
        old_dpi = fig.dpi
        fig.set_dpi(dpi)
        try:
            fig.canvas.draw()
        finally:
            fig.set_dpi(old_dpi)
            for bar in watch:
                del bar.ax.get_tightbbox  # the class's method again
        self.after = _placement(fig)
        # where the layout put the suptitle (matplotlib keeps it in a private attribute;
        # suptitle() puts it back at its default, and the layout moves it from there)
        self.suptitle = None if fig._suptitle is None else fig._suptitle.get_position()
        self.titles = _titles(fig)

    def undo_layout(self) -> None:
        """Every Axes back where it was before the rehearsal (the final draw lays it out)."""
        _place(self.before)

    def replay(self) -> bool:
        """Lay the filled figure out as rehearsed, its layout engine turned off, if that is
        its layout (True, see above); else leave it (False)."""
        fig = self.fig
        if _titles(fig) != self.titles or (fig._suptitle is None) != (self.suptitle is None):
            return False
        # the layout asks at a few positions, several times each (once per parent of a
        # bar): each position computed once (two answers at one position: laid out again)
        asked: dict = {}
        for ax, across, original, active, edges in self.asked:
            key = (ax, across, _corners(original), _corners(active))
            asked.setdefault(key, (ax, across, original, active, set()))[-1].add(edges)
        old_dpi = fig.dpi
        fig.set_dpi(self.dpi)
        try:
            renderer = fig.canvas.get_renderer()
            same = all({_edges_at(ax, across, original, active, renderer)} == edges
                       for ax, across, original, active, edges in asked.values())
        finally:
            fig.set_dpi(old_dpi)
        _place(self.after)
        if not same:
            return False
        if self.suptitle is not None:
            fig._suptitle.set_position(self.suptitle)
        fig.set_layout_engine("none")
        return True

    def restore(self) -> bool:
        """:meth:`replay`, else :meth:`undo_layout`; whether the layout was replayed."""
        if self.replay():
            return True
        self.undo_layout()
        return False


def _placement(fig) -> list:
    return [(ax, ax.get_position(original=True).frozen(), ax.get_position().frozen(),
             ax.get_in_layout()) for ax in fig.axes]


def _place(placement) -> None:
    for ax, original, active, in_layout in placement:
        ax.set_position(original, which="original")
        ax.set_position(active, which="active")
        ax.set_in_layout(in_layout)  # set_position takes an Axes out of the layout


def _titles(fig) -> tuple:
    """Every title of ``fig`` (its Axes', left, centre and right, and the suptitle)."""
    return (fig.get_suptitle(), *(ax.get_title(loc) for ax in fig.axes
                                  for loc in ("left", "center", "right")))


def _across(bar) -> tuple[int, int]:
    """The edges across colour bar ``bar`` in a box's (x0, y0, x1, y1)."""
    return (0, 2) if bar.orientation == "vertical" else (1, 3)


def _recorded_tightbbox(ax, across, asked: list, renderer=None, *args, **kwargs):
    """``ax``'s tight box, its edges ``across`` recorded with its positions when the layout
    asks for it."""
    original, active = ax.get_position(original=True).frozen(), ax.get_position().frozen()
    bbox = type(ax).get_tightbbox(ax, renderer, *args, **kwargs)
    if kwargs.get("for_layout_only"):
        asked.append((ax, across, original, active, _edges(bbox, across)))
    return bbox


def _edges_at(ax, across, original, active, renderer) -> tuple | None:
    """The edges ``across`` ``ax``'s tight box for the layout, at the given positions."""
    ax.set_position(original, which="original")
    ax.set_position(active, which="active")
    return _edges(ax.get_tightbbox(renderer, for_layout_only=True), across)


def _corners(bbox) -> tuple:
    return tuple(bbox.get_points().ravel().tolist())


def _edges(bbox, across) -> tuple | None:
    if bbox is None:
        return None
    points = bbox.get_points().ravel()
    return tuple(float(points[k]) for k in across)


def _write_png(fig, path, dpi: int) -> bool:
    """Draw ``fig`` at ``dpi`` on its Agg canvas and write it to ``path`` (a path or a
    binary file) as an RGB PNG, with the metadata ``savefig`` writes (software, dpi); False
    (nothing written) if the figure has a transparent pixel or another canvas."""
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


def expected_color_scale(scenario) -> float:
    """The target colour scale (:func:`target_color_scale`) a mission of ``scenario`` likely
    has, known before it runs: the prior's trace(Sigma_D), where every target starts."""
    return 2.0 * scenario.belief.prior_std_N ** 2


def vehicle_colors(n: int) -> list:
    """One colour per vehicle (tab10; tab20 for 11-20 vehicles; cycling beyond)."""
    size = 10 if n <= 10 else 20
    cmap = colormap(f"tab{size}")
    return [cmap(i % size) for i in range(n)]
