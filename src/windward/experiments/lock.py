"""One writer per output directory: ``OUT/.lock`` holds the writer's pid, host and start.

:func:`acquire` creates the lock atomically (a complete temporary file hard-linked
to ``.lock``, which fails if one exists), so two ``compare`` / ``paper`` /
``sweep`` processes can never both write one directory. A lock whose process is
gone (same host, no such pid, or a pid reused by a younger process) is stale: it
is taken over with a warning, as after a SIGKILL. A lock held by a live process,
or by another host (whose processes this one cannot see), is refused with
:class:`OutDirBusy`, naming that process. :func:`release` removes the lock if it
is still ours.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from windward.io import RunDirError

__all__ = ["LOCK_NAME", "OutDirError", "OutDirBusy", "Lock", "acquire", "release"]

log = logging.getLogger(__name__)

LOCK_NAME = ".lock"


class OutDirError(RunDirError):
    """The output directory cannot be used (message ``out: ...``; ``reason`` without it)."""

    def __init__(self, reason: str):
        super().__init__(f"out: {reason}")
        self.reason = reason


class OutDirBusy(OutDirError):
    """Another process is writing the output directory."""


@dataclass(frozen=True)
class Lock:
    """A held lock: its file and the content that identifies this holder."""

    path: Path
    token: str


def _process_start(pid: int) -> str | None:
    """The start time of ``pid`` in clock ticks since boot (Linux), None if unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        return True
    return True


def _describe(info: dict) -> str:
    return (f"pid {info.get('pid')} on {info.get('host')} (since {info.get('started')}, "
            f"{info.get('command', '?')})")


def _is_stale(info: dict) -> bool:
    """Whether the holder described by ``info`` is certainly gone."""
    if info.get("host") != socket.gethostname():
        return False
    pid = info.get("pid")
    if not isinstance(pid, int) or not _alive(pid):
        return True
    started = info.get("proc_start")
    return started is not None and _process_start(pid) not in (None, started)


def acquire(out_dir: Path, command: str) -> Lock:
    """Take the lock of ``out_dir`` (which must exist) for this process.

    Raises
    ------
    OutDirBusy
        A live process (or one on another host) holds it; the message names it.
    OutDirError
        The lock cannot be written.
    """
    path = Path(out_dir) / LOCK_NAME
    token = uuid.uuid4().hex
    info = {"pid": os.getpid(), "host": socket.gethostname(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "command": command,
            "proc_start": _process_start(os.getpid()), "token": token}
    tmp = path.with_name(f".lock.{token}.tmp")
    try:
        tmp.write_text(json.dumps(info))
        for _ in range(3):
            try:
                os.link(tmp, path)
                return Lock(path, token)
            except FileExistsError:
                pass
            other = _read(path)
            if other is None:  # removed meanwhile: try again
                continue
            if not _is_stale(other):
                where = "" if other.get("host") == info["host"] else \
                    "; remove the lock file if that process is gone"
                raise OutDirBusy(f"{out_dir} is being written by {_describe(other)}{where}")
            log.warning("taking over the stale lock of %s: %s is gone", out_dir, _describe(other))
            _unlink_if(path, other.get("token"))
        raise OutDirBusy(f"{out_dir}: another process keeps taking its lock")
    except OSError as exc:
        raise OutDirError(f"cannot lock {out_dir}: {exc.strerror or exc}") from None
    finally:
        tmp.unlink(missing_ok=True)


def _read(path: Path) -> dict | None:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return {"pid": None, "host": socket.gethostname()}  # unreadable: stale
    return data if isinstance(data, dict) else {"pid": None, "host": socket.gethostname()}


def _unlink_if(path: Path, token: str | None) -> None:
    """Remove ``path`` if it still holds ``token`` (else another process replaced it)."""
    current = _read(path)
    if current is not None and current.get("token") == token:
        path.unlink(missing_ok=True)


def release(lock: Lock) -> None:
    """Remove the lock if this process still holds it."""
    _unlink_if(lock.path, lock.token)
