"""The one save() of every figure is atomic, and importing figures leaves pyplot alone."""

from __future__ import annotations

import subprocess
import sys

import pytest

from windward.figures import new_figure, save


def test_failed_save_keeps_the_old_file_and_leaves_no_temp(tmp_path, monkeypatch):
    out = tmp_path / "fig.png"
    out.write_bytes(b"old figure")
    fig = new_figure((2, 2))
    fig.add_subplot().plot([0, 1], [1, 0])

    def half_then_fail(fname, **kwargs):
        with open(fname, "wb") as fh:
            fh.write(b"\x89PNG truncated")
        raise OSError("disk full")

    monkeypatch.setattr(fig, "savefig", half_then_fail)
    with pytest.raises(OSError, match="disk full"):
        save(fig, out)
    assert out.read_bytes() == b"old figure"
    assert [p.name for p in tmp_path.iterdir()] == ["fig.png"]


def test_save_writes_the_format_of_the_suffix(tmp_path):
    fig = new_figure((2, 2))
    fig.add_subplot().plot([0, 1], [1, 0])
    assert save(fig, tmp_path / "a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert save(fig, tmp_path / "a.pdf").read_bytes()[:5] == b"%PDF-"


def test_importing_figures_does_not_choose_a_backend():
    # a user's interactive backend must survive `import windward.figures...` (no
    # matplotlib.use at import); pyplot is not even imported
    code = ("import sys, windward.figures.mission, windward.figures.experiments, windward.plots;"
            "print('matplotlib.pyplot' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "False"


def _pixels(path):
    import numpy as np
    from PIL import Image

    with Image.open(path) as im:
        return im.mode, np.asarray(im.convert("RGBA"))


def test_an_opaque_png_is_written_as_rgb_with_the_pixels_of_savefig(tmp_path):
    """Oracle: matplotlib's own savefig (RGBA, zlib 6) of the same figure, pixel for
    pixel; the fast path writes RGB, keeps the dpi, and leaves the figure's dpi as it was;
    a figure with transparent pixels is left to savefig (RGBA, its alpha kept)."""
    import numpy as np

    def figure(alpha=1.0):
        fig = new_figure((3, 2))
        fig.patch.set_alpha(alpha)
        ax = fig.add_subplot()
        ax.plot([0, 1, 2], [1, 0, 2], "o-")
        ax.set_title(r"$\Sigma_D$ per target")
        return fig

    fig = figure()
    dpi_before = fig.dpi
    fast = save(fig, tmp_path / "fast.png", dpi=90, tight=False)
    assert fig.dpi == dpi_before
    ref = tmp_path / "ref.png"
    figure().savefig(ref, dpi=90, format="png")
    (mode, got), (ref_mode, want) = _pixels(fast), _pixels(ref)
    assert (mode, ref_mode) == ("RGB", "RGBA")
    assert got.shape == want.shape and np.array_equal(got, want)
    from PIL import Image

    with Image.open(fast) as im:
        assert [round(v) for v in im.info["dpi"]] == [90, 90]
    clear = save(figure(alpha=0.0), tmp_path / "clear.png", dpi=90, tight=False)
    mode, px = _pixels(clear)
    assert mode == "RGBA" and px[..., 3].min() == 0
