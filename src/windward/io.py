"""Files: run directories, atomic writes, JSON conversion, Parquet tables.

Every file windward writes goes through here, so a reader never sees a
truncated file: :func:`write_atomic` writes a temporary sibling, fsyncs and
``os.replace``-s it; :func:`atomic_run_dir` builds a run directory in a hidden
sibling ``.RUN.partial-<pid>`` and renames it when complete (DESIGN.md,
Outputs)::

    RUN/
      scenario.yaml        the resolved scenario (loads back with load_scenario)
      summary.json         scalar and per-target metrics
      timeseries.parquet   one row per record tick
      events.json          routing iterations (time, goals, routes, edge cost error)
      figures/*.png        the paper's figures for this run
      replay.gif           an animation of the mission

An existing non-empty ``RUN`` is never overwritten, and a symlink or a place where a
directory cannot really be created is refused before a mission runs
(:func:`check_target_dir`); :func:`rescue_json` keeps a finished summary when its run
directory cannot be written; :func:`read_bounded` reads regular files only, counting
the bytes read (issue 12). This module imports nothing else from windward (the
bottom of the layers).
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import shutil
import stat
import time
import uuid
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "RunDirError",
    "atomic_run_dir",
    "check_target_dir",
    "default_run_dir",
    "write_atomic",
    "rescue_json",
    "temp_sibling",
    "write_json",
    "write_parquet",
    "arrow_column",
    "write_table",
    "read_parquet",
    "read_bounded",
    "to_jsonable",
]


class RunDirError(ValueError):
    """The run directory cannot be created (exists and is not empty, unwritable parent)."""


_FILE_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a named pipe"),
    (stat.S_ISSOCK, "a socket"),
)


def read_bounded(path: str | Path, max_bytes: int) -> bytes:
    """The bytes of the regular file ``path``, refusing anything else or more than
    ``max_bytes``.

    The file is opened once (non-blocking, so a named pipe cannot hang the open),
    checked with ``fstat`` on that descriptor to be a regular file, and read at most
    ``max_bytes + 1`` bytes: the limit holds for the bytes actually read, whatever
    ``st_size`` says (``/proc`` files report 0, a growing file lies).

    Raises
    ------
    ValueError
        ``path`` is not a regular file (directory, device, pipe, socket) or holds more
        than ``max_bytes`` bytes; the message names the path and the reason.
    OSError
        The file cannot be opened or read (missing, permission denied, ...).
    """
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = next((name for test, name in _FILE_KINDS if test(mode)), "not a file")
            raise ValueError(f"{path} is {kind}, not a regular file")
        chunks, total = [], 0
        while total <= max_bytes:
            chunk = os.read(fd, min(1 << 16, max_bytes + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > max_bytes:
            raise ValueError(f"{path} is larger than the limit of {max_bytes} bytes")
        return b"".join(chunks)
    finally:
        os.close(fd)


def default_run_dir(root: str | Path, scenario_name: str, strategy: str, seed: int) -> Path:
    """A new, unused directory name under ``root``: ``NAME-STRATEGY-sSEED-YYYYmmdd-HHMMSS[-k]``."""
    for part in (scenario_name, strategy):
        if not part or part.startswith(".") or "/" in part or os.sep in part or "\0" in part:
            raise RunDirError(f"{part!r} cannot be part of a run directory name under {root}")
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path(root) / f"{scenario_name}-{strategy}-s{seed}-{stamp}"
    path, k = base, 1
    while path.exists():
        path = base.with_name(f"{base.name}-{k}")
        k += 1
    return path


def check_target_dir(path: str | Path) -> Path:
    """Raise :class:`RunDirError` unless ``path`` can become a new run directory.

    Refused: an existing file, a non-empty directory, a symbolic link (the run would land
    elsewhere), and a place where a directory cannot actually be created: the nearest
    existing ancestor is probed by creating and removing a hidden directory, so a
    read-only file system, ``/proc`` or a foreign directory is found before the mission
    runs, not after.
    """
    path = Path(path)
    if path.is_symlink():
        raise RunDirError(f"{path} is a symbolic link; give a real directory")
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
    trial = probe / f".windward-probe-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        trial.mkdir()
        trial.rmdir()
    except OSError as exc:
        raise RunDirError(f"cannot create {path}: {probe}: {exc.strerror or exc}") from None
    return path


def rescue_json(data: Any, name: str, places: tuple[str | Path, ...] = ()) -> Path | None:
    """Write ``data`` as JSON to the first of ``places``, the working directory or the
    temporary directory that takes it, as ``name`` (made unique); its path, or None.

    For a finished result whose run directory could not be written (full disk, vanished
    or foreign directory): the caller names the returned path in its error message, or
    prints the JSON when every place failed.
    """
    import tempfile

    stamp = time.strftime("%Y%m%d-%H%M%S")
    stem = Path(name).stem
    for place in (*places, Path.cwd(), tempfile.gettempdir()):
        target = Path(place) / f"{stem}-{stamp}-{uuid.uuid4().hex[:6]}.json"
        try:
            return write_json(target, data)
        except OSError:
            continue
    return None


@contextlib.contextmanager
def atomic_run_dir(path: str | Path) -> Iterator[Path]:
    """Yield a temporary directory that becomes ``path`` when the block completes.

    On any exception the temporary directory is removed and ``path`` is untouched.
    ``path`` may be the working directory itself (``"."``, empty): its entries are then
    moved into it one rename each, since removing it would leave this process and the
    user's shell in a deleted directory.
    """
    path = Path(os.path.abspath(check_target_dir(path)))  # "." has no name to hide beside
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.partial-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        yield tmp
        if path.exists() and _holds_cwd(path):
            _move_entries(tmp, path)
            tmp.rmdir()
            return
        if path.exists():  # an empty directory we were allowed to fill
            path.rmdir()
        os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _move_entries(src: Path, dst: Path) -> None:
    """Move every entry of ``src`` into ``dst``, one rename each, or none: a name ``dst``
    holds already (written there during the run) is refused, not replaced, and a rename
    that fails moves the ones before it back, so ``dst`` is as it was."""
    entries = sorted(src.iterdir())
    for entry in entries:
        if os.path.lexists(dst / entry.name):
            raise FileExistsError(errno.EEXIST, "appeared during the run, not replaced",
                                  str(dst / entry.name))
    moved = []
    try:
        for entry in entries:
            os.replace(entry, dst / entry.name)
            moved.append(entry)
    except BaseException:
        for entry in reversed(moved):
            os.replace(dst / entry.name, entry)
        raise


def _holds_cwd(path: Path) -> bool:
    """Whether the working directory is ``path`` or lies inside it (resolved: a path
    through a symlink, as a shell's logical ``$PWD``, names it too)."""
    cwd = os.path.realpath(os.getcwd())
    target = os.path.realpath(path)
    return os.path.commonpath([cwd, target]) == target


def temp_sibling(path: str | Path) -> Path:
    """A unique hidden name beside ``path`` with the same suffix (writers that infer the
    format from the suffix, such as matplotlib, need it)."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}")


@contextlib.contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """Yield a temporary sibling of ``path`` to write; it replaces ``path`` on success.

    On any exception the temporary file is removed and ``path`` is untouched, so a
    reader sees the old file or the complete new one, never a truncated one.
    """
    path = Path(path)
    if path.exists() and not path.is_file():  # never replace a device, pipe or directory
        raise OSError(errno.EINVAL, "not a regular file, refusing to replace it", str(path))
    tmp = temp_sibling(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_atomic(path: str | Path, data: bytes | str) -> Path:
    """Write ``data`` (str as UTF-8) to ``path``: a temporary sibling, fsync, os.replace."""
    path = Path(path)
    raw = data.encode("utf-8") if isinstance(data, str) else data
    with replacing(path) as tmp, open(tmp, "wb") as fh:
        fh.write(raw)
        fh.flush()
        os.fsync(fh.fileno())
    return path


def to_jsonable(value: Any, *, finite: bool = True) -> Any:
    """numpy scalars / arrays and tuples (recursively) to JSON-ready Python.

    Parameters
    ----------
    value
        Anything; mappings get string keys, sequences become lists.
    finite
        True (run directories): a non-finite float becomes None, so the file is
        strict JSON. False (sweep task records, read back by windward itself):
        NaN and infinities are kept, for ``json.dumps(allow_nan=True)``.
    """
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v, finite=finite) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v, finite=finite) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist(), finite=finite)
    if isinstance(value, np.bool_ | bool):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if math.isfinite(v) or not finite else None
    if isinstance(value, np.generic):  # other numpy scalars (complex, str_, ...)
        return value.item()
    return value


def write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` as indented strict JSON (numpy values converted, non-finite -> null)."""
    return write_atomic(path, json.dumps(to_jsonable(data), indent=2) + "\n")


def write_table(table: Any, path: str | Path) -> Path:
    """Write a ``pyarrow.Table`` as Parquet, atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return write_atomic(path, sink.getvalue().to_pybytes())


def arrow_column(values: np.ndarray):
    """A ``pyarrow.Array`` of the 1-D array ``values``, the same as ``pyarrow.array(values)``.

    A numeric column (signed / unsigned integers, floats) is wrapped from its buffer
    without a copy; ``pyarrow.array`` on a numpy array imports pandas to look for pandas
    types (about 0.3 s, more than the whole table takes to write), so only other dtypes
    (bool, strings, objects) go through it.
    """
    import pyarrow as pa

    a = np.asarray(values)
    if a.ndim == 1 and a.dtype.kind in "iuf" and a.dtype.isnative:
        a = np.ascontiguousarray(a)
        return pa.Array.from_buffers(pa.from_numpy_dtype(a.dtype), len(a),
                                     [None, pa.py_buffer(a)])
    return pa.array(a)


def write_parquet(path: str | Path, columns: Mapping[str, np.ndarray]) -> Path:
    """Write equal-length 1-D columns as a Parquet table, atomically."""
    import pyarrow as pa

    names = list(columns)
    table = pa.Table.from_arrays([arrow_column(columns[k]) for k in names], names=names)
    return write_table(table, path)


def read_parquet(path: str | Path) -> dict[str, np.ndarray]:
    """Read a Parquet table into a dict of numpy columns."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    return {name: table.column(name).to_numpy() for name in table.column_names}
