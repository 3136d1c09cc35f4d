"""``windward view RUN_DIR``: open a run directory's ``replay.html`` in the default browser.

The replay (:mod:`windward.export.html`) is one self-contained page, so opening it
needs no server: the default browser (:mod:`webbrowser`) gets its ``file://``
URI. Where there is no browser to open (a headless machine: no ``DISPLAY`` /
``WAYLAND_DISPLAY`` and no ``BROWSER`` on Linux, or :func:`webbrowser.open`
failing), or with ``--print``, the page's path goes to stdout instead, to copy
to a machine that has one. A RUN_DIR without ``replay.html`` is bad input
(exit 2).
"""

from __future__ import annotations

import os
import sys
import webbrowser
from pathlib import Path

from windward.cli.common import UsageError

__all__ = ["add_commands", "replay_path", "has_browser"]


def replay_path(run_dir: str | Path) -> Path:
    """The absolute path of ``RUN_DIR/replay.html``; UsageError when there is none."""
    d = Path(run_dir)
    if not d.is_dir():
        raise UsageError(f"RUN_DIR: {d} is not a directory")
    page = d / "replay.html"
    if not page.is_file():
        raise UsageError(f"RUN_DIR: {d} has no replay.html (written by 'windward run' "
                         "unless --no-log)")
    return page.resolve()


def has_browser(environ=None, platform: str | None = None) -> bool:
    """Whether a browser can be shown: always on macOS and Windows; on other systems only
    with a display (``DISPLAY``, ``WAYLAND_DISPLAY``) or a ``BROWSER`` command."""
    env = os.environ if environ is None else environ
    plat = sys.platform if platform is None else platform
    if plat == "darwin" or plat.startswith("win"):
        return True
    return any(env.get(k) for k in ("DISPLAY", "WAYLAND_DISPLAY", "BROWSER"))


def cmd_view(args) -> int:
    page = replay_path(args.run_dir)
    if not args.print_only and has_browser() and webbrowser.open(page.as_uri()):
        print(f"opened {page}")
        return 0
    if not args.print_only:
        print("windward view: no browser to open here; the replay is:", file=sys.stderr)
    print(page)
    return 0


def add_commands(sub) -> None:
    """Mount ``view`` on the sub-command parsers."""
    p = sub.add_parser(
        "view", help="open a run's replay.html in the default browser",
        description="Open RUN_DIR/replay.html (the interactive replay written by 'windward "
        "run') in the default browser, or print its path where there is no browser.",
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory from 'windward run'")
    p.add_argument("--print", dest="print_only", action="store_true",
                   help="only print the page's path")
    p.set_defaults(func=cmd_view)
