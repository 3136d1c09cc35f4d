"""Run directories, written atomically, and the table formats they hold.

Layout (DESIGN.md, Outputs)::

    RUN/
      scenario.yaml        the resolved scenario (loads back with load_scenario)
      summary.json         scalar and per-target metrics
      timeseries.parquet   one row per record tick
      events.json          routing iterations (time, goals, routes, edge cost error)
      figures/*.png        the paper's figures for this run
      replay.gif           an animation of the mission

Everything is written into a hidden sibling ``.RUN.partial-<pid>`` and renamed
to ``RUN`` only when complete, so an interrupted run never leaves a directory
that looks complete. An existing non-empty ``RUN`` is never overwritten.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import time
from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np

__all__ = [
    "RunDirError",
    "atomic_run_dir",
    "check_target_dir",
    "default_run_dir",
    "write_json",
    "write_parquet",
    "read_parquet",
    "to_jsonable",
]


class RunDirError(ValueError):
    """The run directory cannot be created (exists and is not empty, unwritable parent)."""


def default_run_dir(root: str | Path, scenario_name: str, strategy: str, seed: int) -> Path:
    """A new, unused directory name under ``root``: ``NAME-STRATEGY-sSEED-YYYYmmdd-HHMMSS[-k]``."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path(root) / f"{scenario_name}-{strategy}-s{seed}-{stamp}"
    path, k = base, 1
    while path.exists():
        path = base.with_name(f"{base.name}-{k}")
        k += 1
    return path


def check_target_dir(path: str | Path) -> Path:
    """Raise :class:`RunDirError` unless ``path`` can become a new run directory."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise RunDirError(f"{path} exists and is not a directory")
        if any(path.iterdir()):
            raise RunDirError(f"{path} exists and is not empty; refusing to overwrite it")
    parent = path.resolve().parent
    probe = parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise RunDirError(f"cannot create {path}: {probe} is not a writable directory")
    return path


@contextlib.contextmanager
def atomic_run_dir(path: str | Path) -> Iterator[Path]:
    """Yield a temporary directory that becomes ``path`` when the block completes.

    On any exception the temporary directory is removed and ``path`` is untouched.
    """
    path = check_target_dir(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.partial-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        yield tmp
        if path.exists():  # an empty directory we were allowed to fill
            path.rmdir()
        os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def to_jsonable(value):
    """Convert numpy scalars/arrays (recursively) to JSON-ready Python; non-finite -> None."""
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.bool_ | bool):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


def write_json(path: str | Path, data) -> None:
    """Write ``data`` as indented JSON (numpy values converted)."""
    Path(path).write_text(json.dumps(to_jsonable(data), indent=2) + "\n", encoding="utf-8")


def write_parquet(path: str | Path, columns: Mapping[str, np.ndarray]) -> None:
    """Write equal-length 1-D columns as a Parquet table."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({k: np.asarray(v) for k, v in columns.items()})
    pq.write_table(table, path)


def read_parquet(path: str | Path) -> dict[str, np.ndarray]:
    """Read a Parquet table into a dict of numpy columns."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    return {name: table.column(name).to_numpy() for name in table.column_names}
