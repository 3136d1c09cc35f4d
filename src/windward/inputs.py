"""Reading what a user gives windward: files, YAML, and the one-line error about them.

:class:`ScenarioError` is the error of every bad scenario or sweep input: its message
starts with the dotted path of the offending field. The readers here follow PyYAML's
safe loading and add what it leaves open (issue 12): a file is read only if it is a
regular file, and the size limit holds for the bytes actually read
(:func:`read_text_file`); YAML is composed first, so an alias bomb is refused before
expansion and a key given twice in one mapping is an error instead of the last one
silently winning (:func:`safe_yaml_load`); a gridded field file is checked for type,
header, shape, size, finiteness and magnitude before it is loaded
(:func:`check_grid_file`). :func:`scenario_error_from` turns pydantic's first error
into that one line, with the field's allowed range and unit from its description.
This module imports only :mod:`windward.io` from windward.
"""

from __future__ import annotations

import math
import os
import re
import stat
import typing
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ValidationError

from windward.io import read_bounded

__all__ = ["ScenarioError", "MAX_FILE_BYTES", "MAX_YAML_NODES", "MAX_FORCE_N", "MAX_GRID_SAMPLES",
           "read_text_file", "safe_yaml_load", "parse_override", "scenario_error_from",
           "check_grid_file"]

MAX_FILE_BYTES = 1 << 20  # a scenario is a few kB; 1 MiB is generous and bounded
MAX_YAML_NODES = 200_000  # after alias expansion: guards against "billion laughs"
MAX_FORCE_N = 100.0  # any one disturbance force (N): 10x the default vehicle's thrust limit
MAX_GRID_SAMPLES = 4_000_000  # (y, z) samples of a gridded field file (64 MB of float64)


class ScenarioError(ValueError):
    """A scenario (or sweep) file or override is invalid.

    The message starts with the dotted path of the offending field, then the
    reason, e.g. ``vehicle.mass_kg: must be > 0 (got -1.0)``.
    """

    def __init__(self, path: str, reason: str):
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}" if path else reason)


def read_text_file(path: Path, max_bytes: int, what: str = "") -> str:
    """The UTF-8 text of the regular file ``path`` of at most ``max_bytes`` bytes.

    Raises
    ------
    ScenarioError
        Not a regular file (directory, device such as ``/dev/zero``, pipe), larger than
        ``max_bytes`` (counted on the bytes read), unreadable (the OS error), or not UTF-8.
    """
    try:
        raw = read_bounded(path, max_bytes)
    except ValueError as exc:
        raise ScenarioError(what, str(exc)) from None
    except OSError as exc:
        raise ScenarioError(what, f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ScenarioError(what, f"{path} is not UTF-8 text") from None


def _check_duplicate_keys(node: yaml.Node, where: str, seen: set[int]) -> None:
    """Raise on a mapping that names the same key twice (YAML would keep the last)."""
    if id(node) in seen:
        return
    seen.add(id(node))
    if isinstance(node, yaml.MappingNode):
        first: dict[tuple[str, str], int] = {}
        for key, value in node.value:
            if isinstance(key, yaml.ScalarNode) and key.tag != "tag:yaml.org,2002:merge":
                ident = (key.tag, key.value)
                line = key.start_mark.line + 1
                path = f"{where}.{key.value}" if where else str(key.value)
                if ident in first:
                    raise ScenarioError(
                        path, f"duplicate key {key.value!r} at line {line} (first at line "
                        f"{first[ident]}); YAML would silently keep the last"
                    )
                first[ident] = line
            else:
                path = where
            _check_duplicate_keys(value, path, seen)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _check_duplicate_keys(item, f"{where}.{i}" if where else str(i), seen)


def _expanded_size(node: yaml.Node, memo: dict[int, int]) -> int:
    """Node count with aliases expanded (shared nodes counted each time they are used)."""
    key = id(node)
    if key in memo:
        return memo[key]
    memo[key] = MAX_YAML_NODES + 1  # a node seen while being sized is a recursive alias
    if isinstance(node, yaml.SequenceNode):
        size = 1 + sum(_expanded_size(n, memo) for n in node.value)
    elif isinstance(node, yaml.MappingNode):
        size = 1 + sum(_expanded_size(k, memo) + _expanded_size(v, memo) for k, v in node.value)
    else:
        size = 1
    memo[key] = min(size, MAX_YAML_NODES + 1)
    return memo[key]


def safe_yaml_load(text: str, what: str = "scenario") -> Any:
    """``yaml.safe_load`` bounded in size, with alias bombs refused."""
    if len(text.encode("utf-8")) > MAX_FILE_BYTES:
        raise ScenarioError("", f"{what} is larger than {MAX_FILE_BYTES} bytes")
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ScenarioError("", f"{what} is not valid YAML{where}: {problem}") from None
    except RecursionError:
        raise ScenarioError("", f"{what} is nested too deeply") from None
    if node is None:
        raise ScenarioError("", f"{what} is empty")
    try:
        too_big = _expanded_size(node, {}) > MAX_YAML_NODES
    except RecursionError:
        raise ScenarioError("", f"{what} is nested too deeply") from None
    if too_big:
        raise ScenarioError(
            "", f"{what} expands to more than {MAX_YAML_NODES} YAML nodes (alias bomb?)"
        )
    try:
        _check_duplicate_keys(node, "", set())
    except RecursionError:
        raise ScenarioError("", f"{what} is nested too deeply") from None
    try:
        return yaml.safe_load(text)
    except (yaml.YAMLError, RecursionError, ValueError, TypeError) as exc:
        # constructors raise ValueError too (e.g. ``!!int abc``, a date 2001-13-45);
        # the message must stay on one line
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or (str(exc).splitlines() or [repr(exc)])[0]
        raise ScenarioError("", f"{what} is not valid YAML{where}: {problem}") from None


def parse_override(text: str) -> tuple[list[str], Any]:
    """Split ``a.b.c=value`` into the key path and the YAML-typed value."""
    if "=" not in text:
        raise ScenarioError("--set", f"{text!r} is not of the form key=value")
    key, _, value_text = text.partition("=")
    key = key.strip()
    parts = key.split(".")
    if not key or any(not p for p in parts):
        raise ScenarioError("--set", f"{text!r} has an empty key")
    try:
        value = yaml.safe_load(value_text) if value_text.strip() else None
    except (yaml.YAMLError, ValueError, TypeError, RecursionError):  # e.g. !!int abc
        raise ScenarioError(key, f"value {value_text!r} is not valid YAML") from None
    return parts, value


def scenario_error_from(
    exc: ValidationError, note: str = "", union_tags: frozenset[str] = frozenset(),
    model: type[BaseModel] | None = None,
) -> ScenarioError:
    """The first error of a pydantic ``ValidationError`` as a one-line :class:`ScenarioError`
    (field path without the ``union_tags`` pydantic inserts, reason, the offending scalar
    value; ``note`` appended in brackets)."""
    err = exc.errors()[0]
    msg = err["msg"]
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    elif msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    got = err.get("input")
    scalar_input = got is not None and not isinstance(got, dict | list)
    if err["type"] not in ("extra_forbidden", "missing") and scalar_input:
        msg = f"{msg} (got {got!r})"
    path = ".".join(str(p) for p in err["loc"] if not (isinstance(p, str) and p in union_tags))
    if err["type"] in _BOUND_ERRORS and model is not None:
        allowed = _allowed_range(model, err["loc"])
        if allowed:
            msg = f"{msg}; allowed {allowed}"
    return ScenarioError(path, f"{msg} [{note}]" if note else msg)


_BOUND_ERRORS = frozenset({"greater_than", "greater_than_equal", "less_than", "less_than_equal"})
_RANGE_TEXT = re.compile(r"range [\[(][^\])]*[\])][^;]*$")


def _inner_models(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models named anywhere inside a type annotation."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in typing.get_args(annotation) for m in _inner_models(arg)]


def _allowed_range(model: type[BaseModel], loc: tuple) -> str | None:
    """The "range [lo, hi] unit" of the field at ``loc`` from its description, if any."""
    info = None
    for part in loc:
        if isinstance(part, int):
            continue
        candidates = [model, *_inner_models(info.annotation)] if info is not None else [model]
        match = [m for m in candidates if part in m.model_fields]
        tagged = [m for m in candidates if getattr(m.model_fields.get("type"), "annotation",
                                                   None) == Literal[part]]
        if tagged:
            model, info = tagged[0], None
            continue
        if not match:
            return None if info is None else _range_of(info)
        model, info = match[0], match[0].model_fields[part]
        inner = _inner_models(info.annotation)
        if inner:
            model = inner[0]
    return None if info is None else _range_of(info)


def _range_of(info) -> str | None:
    found = _RANGE_TEXT.search(info.description or "")
    return found.group(0) if found else None


def check_grid_file(path_field: str, path: str) -> None:
    """A gridded field file: a regular ``.npy`` file holding one finite real (ny, nz, 2)
    array of at most ``MAX_GRID_SAMPLES`` samples; the message gives the true reason."""
    import numpy as np

    p = Path(path)
    if not p.exists():
        why = "a broken symbolic link" if p.is_symlink() else "no such file"
        raise ScenarioError(path_field, f"{path}: {why}")
    try:
        with open(p, "rb") as fh:
            mode = os.fstat(fh.fileno()).st_mode
            if not stat.S_ISREG(mode):
                raise ScenarioError(path_field, f"{path} is not a regular file")
            magic = fh.read(6)
            if magic[:4] == b"PK\x03\x04":
                raise ScenarioError(path_field, f"{path} is an .npz archive, not one .npy array")
            if magic != b"\x93NUMPY":
                raise ScenarioError(path_field, f"{path} is not a .npy file (no NumPy header)")
            fh.seek(0)
            version = np.lib.format.read_magic(fh)
            read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                           else np.lib.format.read_array_header_2_0)
            shape, _, dtype = read_header(fh)
    except OSError as exc:
        raise ScenarioError(path_field, f"cannot read {path}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise ScenarioError(path_field, f"{path} has a bad .npy header: {exc}") from None
    if dtype.kind not in "iuf":
        raise ScenarioError(path_field, f"array dtype {dtype} is not real numbers")
    if len(shape) != 3 or shape[2] != 2 or shape[0] < 2 or shape[1] < 2:
        raise ScenarioError(path_field, f"array shape {shape} is not (ny >= 2, nz >= 2, 2)")
    if math.prod(shape) > 2 * MAX_GRID_SAMPLES:
        raise ScenarioError(
            path_field, f"array shape {shape} has more than {MAX_GRID_SAMPLES} samples"
        )
    try:
        arr = np.load(p, allow_pickle=False, mmap_mode="r")
        finite = bool(np.all(np.isfinite(arr)))
        peak = float(np.max(np.abs(arr))) if finite else math.inf
    except (OSError, ValueError, EOFError) as exc:
        raise ScenarioError(path_field, f"cannot read {path} as .npy: {exc}") from None
    if not finite:
        raise ScenarioError(path_field, "array holds NaN or infinite values")
    if peak > MAX_FORCE_N:
        raise ScenarioError(
            path_field, f"array holds a force of {peak:g} N; the limit is {MAX_FORCE_N:g} N"
        )
