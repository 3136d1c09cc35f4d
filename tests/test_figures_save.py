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
