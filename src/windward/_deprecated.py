"""Re-exports of names that moved in the restructure (issue 10), for one release.

A shim module sets ``__getattr__ = moved(__name__, "new.module")``: reading a public
name warns (DeprecationWarning) and returns the object of the new module. The new
module is imported by name on first use (:func:`importlib.import_module`), so a
shim below the new module in the layering adds no import edge to it.
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable, Iterable, Mapping


def moved(old: str, new: str, names: Iterable[str] | None = None,
          elsewhere: Mapping[str, str] | None = None) -> Callable[[str], object]:
    """A module ``__getattr__`` forwarding ``names`` (default: every public name) of ``new``,
    and each name of ``elsewhere`` to the module it maps to."""
    allowed = None if names is None else frozenset(names)
    other = dict(elsewhere or {})

    def __getattr__(name: str):
        if name.startswith("_") or (
            allowed is not None and name not in allowed and name not in other
        ):
            raise AttributeError(f"module {old!r} has no attribute {name!r}")
        where = other.get(name, new)
        target = importlib.import_module(where)
        try:
            value = getattr(target, name)
        except AttributeError:
            raise AttributeError(f"module {old!r} has no attribute {name!r}") from None
        warnings.warn(
            f"{old}.{name} moved to {where}.{name}; the old path will be removed in the next "
            "release",
            DeprecationWarning,
            stacklevel=2,
        )
        return value

    return __getattr__
