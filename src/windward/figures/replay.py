"""The replay GIF of one mission (``replay.gif`` in a run directory).

Vehicles with 10 s trails over the truth cost map, targets coloured by their current
uncertainty trace(Sigma_D), current goals circled, the time and the mean uncertainty
in the title. Rendered from one Agg canvas: the static part (cost map, obstacles, axes,
colour bar) is laid out and drawn once; each frame restores it and draws only the
artists that change, the trails as one line collection and the vehicles as one scatter
(a warehouse has 20 of each). The title, the one text that changes, is stamped on each
frame by Pillow's FreeType renderer in matplotlib's own font and size at the place the
layout reserved for it (matplotlib 3.11 lays text out glyph by glyph in Python, which
was half of a frame). Each frame is read from the canvas buffer in place and copied
once, to RGB, by Pillow (no NumPy copies). The frames share one palette (the first
frame's colours, the target colour scale and the vehicles' colours), so no frame is
quantized on its own.
A *result* is duck-typed (``windward.sim.mission.MissionResult``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from windward.figures.base import (
    expected_color_scale,
    rehearse,
    subplots,
    target_color_scale,
    vehicle_colors,
)
from windward.figures.world import LABELLED_TARGETS, draw_cost_map, draw_obstacles, marker_area
from windward.io import replacing

__all__ = ["replay_gif", "ReplayCanvas", "TitleStamp", "DPI"]


class TitleStamp:
    """Draws a one-line title into RGB frames where an Axes' (blank) title sits.

    Parameters
    ----------
    title : matplotlib.text.Text
        The Axes title, already laid out (the figure drawn once); its font, size,
        colour, horizontal alignment and baseline are used.
    """

    def __init__(self, title):
        from matplotlib import font_manager
        from matplotlib.colors import to_rgba
        from PIL import ImageFont

        fig = title.figure
        prop = title.get_fontproperties()
        size_px = prop.get_size_in_points() * fig.dpi / 72.0
        # the basic layout advances by whole (hinted) pixels, as matplotlib does
        self.font = ImageFont.truetype(font_manager.findfont(prop), size_px,
                                       layout_engine=ImageFont.Layout.BASIC)
        x, y = title.get_transform().transform(title.get_unitless_position())
        self.xy = (float(x), float(fig.bbox.height - y))  # PIL: from the top, baseline
        self.anchor = {"center": "ms", "left": "ls", "right": "rs"}[title.get_ha()]
        self.fill = tuple(int(round(255 * v)) for v in to_rgba(title.get_color())[:3])

    def stamp(self, rgb: np.ndarray, text: str) -> np.ndarray:
        """``rgb`` (H, W, 3) uint8 with ``text`` drawn on it (a new array)."""
        from PIL import Image

        return np.asarray(self.stamp_image(Image.fromarray(rgb), text))

    def stamp_image(self, im, text: str):
        """The PIL image ``im`` (RGB) with ``text`` drawn on it, in place; returns ``im``."""
        from PIL import ImageDraw

        ImageDraw.Draw(im).text(self.xy, text, font=self.font, fill=self.fill,
                                anchor=self.anchor)
        return im


class ReplayCanvas:
    """The GIF's figure before the mission's data: built from the scenario, the grid and
    the truth's cost map alone, the moving artists empty and the colour scale not yet set,
    so that it can be built and drawn once (:func:`~windward.figures.base.rehearse`)
    while the mission still runs, with the colour scale a mission likely ends with
    (:func:`~windward.figures.base.expected_color_scale`); :meth:`laid_out` then sets the
    colour scale and keeps the rehearsal's layout if the colour bar takes the same room
    (:class:`~windward.figures.base.Rehearsal`), else lays it out again (the same pixels as
    a canvas built with the result).

    Parameters
    ----------
    scenario, grid, truth_cost_map
        The mission's.
    dpi : int
        Pixels per inch of the frames.
    rehearsed : bool
        Draw it once now.
    """

    def __init__(self, scenario, grid, truth_cost_map, dpi: int, rehearsed: bool = False):
        from matplotlib.collections import LineCollection

        self.scenario, self.dpi = scenario, dpi
        y0, y1, z0, z1 = grid.extent
        wide = (y1 - y0) > 40  # a large floor gets a larger frame (11 in: 770 px at 70 dpi)
        fig, ax = subplots(figsize=(11, 6.0) if wide else (7, 3.9))
        fig.set_dpi(dpi)
        draw_cost_map(ax, grid, truth_cost_map)
        draw_obstacles(ax, scenario.world.obstacles)
        tp = np.array([tg.position for tg in scenario.targets])
        art = {"targets": tp}
        art["sc"] = ax.scatter(tp[:, 0], tp[:, 1], c=np.zeros(len(tp)), cmap="cool", vmin=0,
                               vmax=1.0, marker="s", s=marker_area(len(tp), 50),
                               edgecolors="k",
                               linewidths=0.5 if len(tp) > LABELLED_TARGETS else 1.0, zorder=5)
        bar = fig.colorbar(art["sc"], ax=ax, label=r"trace($\Sigma_D$) (N$^2$)", shrink=0.8)
        n = scenario.n_vehicles
        colors = vehicle_colors(n)
        art["colors"] = colors
        art["trails"] = ax.add_collection(LineCollection([], colors=colors, linewidths=1.5),
                                          autolim=False)
        art["dots"] = ax.scatter(np.zeros(n), np.zeros(n), s=49, color=colors,
                                 edgecolors="k", linewidths=1.0, zorder=7)
        art["rings"] = ax.scatter([], [], s=marker_area(len(tp), 180), facecolors="none",
                                  edgecolors="c", lw=2 if len(tp) <= LABELLED_TARGETS else 1.5,
                                  zorder=6)
        self.title = ax.set_title(" ")
        ax.set_xlim(y0, y1)
        ax.set_ylim(z0, z1)
        moving = sorted([art[k] for k in ("trails", "dots", "sc", "rings")],
                        key=lambda a: a.get_zorder())
        for a in moving:
            a.set_animated(True)
        art["moving"] = moving
        self.fig, self.art, self.used = fig, art, False
        self.rehearsal = None
        if rehearsed:
            art["sc"].set_clim(0, expected_color_scale(scenario))
            self.rehearsal = rehearse(fig, dpi, watch=[bar])
        self.replayed = None  # after laid_out(): whether the rehearsal's layout was kept

    def fits(self, result) -> bool:
        """Whether ``result`` is a mission of this canvas's scenario, and the canvas is
        not laid out yet (it is laid out once, for one GIF)."""
        return not self.used and (result.scenario is self.scenario
                                  or result.scenario == self.scenario)

    def laid_out(self, result):
        """The figure with the colour scale of ``result``, laid out and its static part
        drawn (saved as ``art["background"]``); its moving artists and their title stamp."""
        fig, art = self.fig, self.art
        self.used = True
        art["sc"].set_clim(0, target_color_scale(result))
        if self.rehearsal is not None:
            self.replayed = self.rehearsal.restore()
        fig.set_dpi(self.dpi)
        fig.canvas.draw()  # the layout and the static part, once
        fig.set_layout_engine("none")
        art["title"] = TitleStamp(self.title)
        art["background"] = fig.canvas.copy_from_bbox(fig.bbox)
        return fig, art


def _palette(first, art):
    """One palette for all frames: the first frame's colours, the target colour scale and
    the vehicles' colours (a strip under the frame that only the palette sees)."""
    from PIL import Image

    rgb0 = np.asarray(first)
    scale = np.vstack([art["sc"].get_cmap()(np.linspace(0, 1, 64)),
                       np.repeat(art["colors"], 8, axis=0)])
    scale = np.round(255 * scale[:, :3]).astype(np.uint8)[: rgb0.shape[1]]
    atlas = np.concatenate([rgb0, np.zeros((8, rgb0.shape[1], 3), np.uint8)])
    atlas[-8:, : len(scale)] = scale[None]
    return Image.fromarray(atlas).quantize(colors=255, method=Image.Quantize.MEDIANCUT)


DPI = 70  # of the replay's frames


def replay_gif(result, path, max_frames: int = 80, fps: int = 8, dpi: int = DPI,
               canvas: ReplayCanvas | None = None) -> Path:
    """Write the replay animation of ``result`` to ``path`` (a GIF, replaced atomically).

    Parameters
    ----------
    result : windward.sim.mission.MissionResult
    path : str or Path
    max_frames : int
        Record ticks shown at most, evenly spaced.
    fps : int
        Frames per second of the animation.
    dpi : int
        Pixels per inch of the frame (7 x 3.9 in, 11 x 6 in on a floor wider than 40 m).
    canvas : ReplayCanvas, optional
        Built (and drawn once) ahead at this ``dpi``; used if it fits ``result`` (the
        same pixels), else a new one is built.
    """
    from PIL import Image

    ts = result.timeseries
    t, pos, unc, goals = ts["t"], ts["positions"], ts["target_uncertainty"], ts["goals"]
    frames = np.unique(np.linspace(0, len(t) - 1, min(max_frames, len(t))).astype(int))
    trail = max(1, int(round(10.0 / max(result.scenario.mission.record_period_s, 1e-9))))
    if canvas is None or canvas.dpi != dpi or not canvas.fits(result):
        canvas = ReplayCanvas(result.scenario, result.grid, result.truth_cost_map, dpi)
    fig, art = canvas.laid_out(result)
    canvas, tp = fig.canvas, art["targets"]
    name = f"{result.scenario.name} / {result.strategy}"

    def render(k):
        art["trails"].set_segments(list(pos[max(0, k - trail): k + 1].transpose(1, 0, 2)))
        art["dots"].set_offsets(pos[k])
        art["sc"].set_array(unc[k])
        g = [int(v) for v in goals[k] if v >= 0]
        art["rings"].set_offsets(tp[g] if g else np.empty((0, 2)))
        canvas.restore_region(art["background"])
        for a in art["moving"]:
            fig.draw_artist(a)
        # the canvas's RGBA buffer read in place, its RGB copied once (C), titled
        im = Image.frombuffer("RGBA", size, canvas.buffer_rgba(), "raw", "RGBA", 0, 1)
        return art["title"].stamp_image(im.convert("RGB"), f"{name}: t = {t[k]:5.1f} s, "
                                        f"mean uncertainty {unc[k].mean():.2f}")

    size = canvas.get_width_height(physical=True)
    first = render(frames[0])
    palette = _palette(first, art)
    images = [first.quantize(palette=palette, dither=Image.Dither.NONE)]
    images += [render(k).quantize(palette=palette, dither=Image.Dither.NONE)
               for k in frames[1:]]
    path = Path(path)
    with replacing(path) as tmp:  # a killed run leaves no truncated GIF
        _write_gif(images, tmp, int(round(1000 / fps)))
    return path


UNCHANGED = 255  # the palette index a frame's unchanged pixels take (the palette has 255)


def _write_gif(images, path, duration_ms: int) -> None:
    """The frames (P images of one 255-colour palette) as a looping GIF at ``path``.

    A frame the same as the one before lengthens it; every later frame keeps only the
    pixels that changed, the others :data:`UNCHANGED` (transparent: the frame before shows
    through), which the encoder then crops to the box around what differs. This is what
    Pillow's ``optimize`` does, computed here with NumPy on the palette indices (a third of
    the time: Pillow also re-derives a palette per frame); the frames decoded are the
    same."""
    from PIL import Image

    shown, durations = np.asarray(images[0]), [duration_ms]  # shown: the last frame kept
    out = [images[0]]
    for im in images[1:]:
        idx = np.asarray(im)
        if np.array_equal(idx, shown):
            durations[-1] += duration_ms
            continue
        delta = Image.fromarray(np.where(idx == shown, UNCHANGED, idx).astype(np.uint8), "P")
        delta.putpalette(im.getpalette())
        shown = idx
        out.append(delta)
        durations.append(duration_ms)
    out[0].save(path, format="GIF", save_all=True, append_images=out[1:], optimize=False,
                transparency=UNCHANGED, duration=durations if len(out) > 1 else durations[0],
                loop=0)
