"""``windward view`` and ``windward run --no-log``: real run directories, real processes.

``view`` hands the replay's file:// URI to the browser named by ``BROWSER`` (here a
small Python script that records its argument), prints the page's path where
there is no browser, and rejects a RUN_DIR without replay.html (one line, exit 2).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import windward
from windward.cli import main
from windward.cli.view import has_browser

RUN = ["run", "paper", "--duration", "2", "--no-figures"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("view") / "run"
    assert main([*RUN, "--out", str(out)]) == 0
    return out


def test_run_writes_the_log_and_the_replay_and_no_log_skips_them(run_dir, tmp_path, capsys):
    assert (run_dir / "log.mcap").stat().st_size > 0
    assert (run_dir / "replay.html").stat().st_size > 0
    off = tmp_path / "off"
    assert main([*RUN, "--no-log", "--out", str(off)]) == 0
    assert (off / "summary.json").exists()
    assert not (off / "log.mcap").exists() and not (off / "replay.html").exists()
    capsys.readouterr()
    assert main(["view", str(off)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "replay.html" in err[0] and str(off) in err[0]


def test_view_rejects_a_missing_directory(tmp_path, capsys):
    assert main(["view", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a directory" in err[0]


def test_view_prints_the_path_where_there_is_no_browser(run_dir, monkeypatch, capsys):
    for k in ("DISPLAY", "WAYLAND_DISPLAY", "BROWSER"):
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["view", str(run_dir)]) == 0
    out = capsys.readouterr()
    assert out.out.strip() == str((run_dir / "replay.html").resolve())
    assert "no browser" in out.err


def test_has_browser():
    assert not has_browser({}, "linux")
    assert has_browser({"DISPLAY": ":0"}, "linux") and has_browser({"BROWSER": "x"}, "linux")
    assert has_browser({}, "darwin") and has_browser({}, "win32")


def test_view_opens_the_page_in_the_browser_named_by_BROWSER(run_dir, tmp_path):
    record = tmp_path / "opened.txt"
    fake = tmp_path / "browser.py"
    fake.write_text(f"import sys; open({str(record)!r}, 'w').write(sys.argv[1])\n")
    src = str(Path(windward.__file__).resolve().parents[1])
    env = {**os.environ, "BROWSER": f"{sys.executable} {fake} %s",
           "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-m", "windward.cli", "view", str(run_dir)],
                          env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    page = (run_dir / "replay.html").resolve()
    assert record.read_text() == page.as_uri()
    assert proc.stdout.strip() == f"opened {page}"
