"""The README's "Library" snippet runs as printed (so the README cannot drift from the API).

The ```python block under "## Library" is extracted from README.md and run in a fresh
interpreter in a temporary directory, with deprecation warnings as errors (the snippet
must use the public API), the mission shortened through the snippet's own
``mission.duration_s`` override.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import windward

README = Path(__file__).resolve().parents[1] / "README.md"
SHORT_S = 3.0


def library_snippet() -> str:
    """The first ```python block of the README's "## Library" section."""
    text = README.read_text(encoding="utf-8")
    section = text.split("\n## Library\n", 1)[1].split("\n## ", 1)[0]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, 'README.md: no ```python block under "## Library"'
    return match.group(1)


def test_readme_library_snippet_runs(tmp_path):
    code, n = re.subn(r"mission\.duration_s=[0-9.]+", f"mission.duration_s={SHORT_S:g}",
                      library_snippet())
    assert n == 1, "the snippet should set the duration by one mission.duration_s override"
    env = dict(os.environ, MPLBACKEND="Agg",
               PYTHONPATH=str(Path(windward.__file__).resolve().parents[1]))
    proc = subprocess.run([sys.executable, "-W", "error::DeprecationWarning", "-c", code],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    # what it printed is the saved run's summary, and the run covers the shortened mission
    summary = json.loads((tmp_path / "runs/paper-adaptive/summary.json").read_text())
    assert float(proc.stdout.strip().splitlines()[-1]) == summary["mean_target_uncertainty"]
    assert summary["sim_time_s"] >= SHORT_S - 1e-9 and summary["strategy"] == "adaptive"
