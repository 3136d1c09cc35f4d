"""Deprecated: run directories and file formats moved to :mod:`windward.io`.

``windward.rundir.X`` keeps working for one release with a DeprecationWarning.
"""

from windward._deprecated import moved

_NAMES = ("RunDirError", "atomic_run_dir", "check_target_dir", "default_run_dir", "write_json",
          "write_parquet", "read_parquet", "to_jsonable")

__getattr__ = moved(__name__, "windward.io", _NAMES)
