"""Deprecated: run directories and file formats moved to :mod:`windward.io`.

``windward.rundir.X`` keeps working for one release with a DeprecationWarning.
"""

from __future__ import annotations

import warnings

from windward import io as _io

_NAMES = ("RunDirError", "atomic_run_dir", "check_target_dir", "default_run_dir", "write_json",
          "write_parquet", "read_parquet", "to_jsonable")
__all__ = list(_NAMES)


def __getattr__(name: str):
    if name in _NAMES:
        warnings.warn(f"windward.rundir.{name} moved to windward.io.{name}",
                      DeprecationWarning, stacklevel=2)
        return getattr(_io, name)
    raise AttributeError(f"module 'windward.rundir' has no attribute {name!r}")
