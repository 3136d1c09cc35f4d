"""Sweep files: the validated spec, the seeds syntax and the bundled sweeps.

A *sweep file* (YAML) names a base scenario, the overrides to sweep (a
``grid:`` whose dotted keys are crossed, and/or a ``zip:`` whose lists advance
together), the routing strategies and the seeds (:class:`SweepSpec`).
:func:`load_sweep` reads one (a bundled name or a path), :func:`narrow_sweep`
applies the command line's ``--seeds`` / ``--set``.

:func:`parse_seeds` is the one seeds syntax of every command (``compare``,
``paper``, ``sweep``) and of sweep files: ``7``, ``0-9`` (inclusive),
``0,3,7`` or a mix such as ``0-3,7``; a seed given twice is an error.
The experiments are the paper's Sect. 4; the seeds are the independent
replications over which its means and confidence intervals are taken.
"""

from __future__ import annotations

import itertools
import logging
import math
import re
from collections.abc import Iterable, Sequence
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from windward.routing.strategies import STRATEGIES
from windward.scenario import (
    MAX_SEED,
    PlainName,
    ScenarioError,
    read_text_file,
    safe_yaml_load,
    scenario_error_from,
)

__all__ = ["SweepSpec", "load_sweep", "bundled_sweeps", "parse_seeds", "narrow_sweep",
           "MAX_TASKS", "MAX_SEED"]

log = logging.getLogger(__name__)

MAX_SWEEP_BYTES = 1 << 20
MAX_TASKS = 100_000
_SEED_ITEM = re.compile(r"(\d+)(?:\s*-\s*(\d+))?")


def parse_seeds(value: int | str | Sequence[int], what: str = "seeds") -> tuple[int, ...]:
    """Seeds from an int, a list, or text: ``"7"``, ``"A-B"`` (inclusive), ``"a,b,c"``.

    Comma-separated items may be single seeds or ranges (``"0-3,7"``).

    Parameters
    ----------
    value
        ``3``, ``[0, 4]``, ``"0-9"``, ``"1,5,7"`` or ``"0-3,7"``.
    what
        Field name used in error messages (``--seeds`` on the command line).

    Returns
    -------
    tuple of int
        Distinct seeds in ``0 .. 2**32 - 1``, in the order given.

    Raises
    ------
    ScenarioError
        On malformed text, negative, repeated or too many seeds.

    Examples
    --------
    >>> parse_seeds("0-3")
    (0, 1, 2, 3)
    >>> parse_seeds("0-2,7")
    (0, 1, 2, 7)
    """
    if isinstance(value, bool):
        raise ScenarioError(what, f"expected seeds, got {value!r}")
    if isinstance(value, int):
        seeds: list[int] = [value]
    elif isinstance(value, str):
        seeds = _seeds_from_text(value, what)
    elif isinstance(value, Sequence):
        seeds = []
        for s in value:
            if isinstance(s, bool) or not isinstance(s, int):
                raise ScenarioError(what, f"seed {s!r} is not an integer")
            seeds.append(s)
    else:
        raise ScenarioError(what, f"expected N, A-B or a list of integers, got {value!r}")
    if not seeds:
        raise ScenarioError(what, "no seeds")
    for s in seeds:
        if not 0 <= s <= MAX_SEED:
            raise ScenarioError(what, f"seed {s} is outside 0..{MAX_SEED}")
    if len(set(seeds)) != len(seeds):
        raise ScenarioError(what, "seeds repeat")
    return tuple(seeds)


def _seeds_from_text(value: str, what: str) -> list[int]:
    seeds: list[int] = []
    for item in value.split(","):
        m = _SEED_ITEM.fullmatch(item.strip())
        if not m:
            raise ScenarioError(what, f"{value!r} is not N, A-B or a,b,c (non-negative integers)")
        lo = int(m[1])
        hi = lo if m[2] is None else int(m[2])
        if hi < lo:
            raise ScenarioError(what, f"range {item.strip()!r} is empty (B < A)")
        if hi - lo + 1 + len(seeds) > MAX_TASKS:
            raise ScenarioError(what, f"{value!r} holds more than {MAX_TASKS} seeds")
        seeds.extend(range(lo, hi + 1))
    return seeds


def _check_key(key: str) -> str:
    if not key or "=" in key or any(not p for p in key.split(".")):
        raise ValueError(f"{key!r} is not a dotted scenario key such as mission.duration_s")
    return key


def _check_no_silent_override(spec: SweepSpec) -> None:
    """Refuse overrides the run's own arguments would replace without a word.

    ``run_mission`` takes the duration and the seed as arguments; they win over
    the scenario's ``mission.duration_s`` and ``mission.seed``.
    """
    for section, keys in (("grid", spec.grid), ("zip", spec.zipped), ("set", spec.fixed)):
        if "mission.seed" in keys:
            raise ValueError(
                f"{section}: mission.seed is replaced by the sweep's seeds in every run "
                "(seeds win); give the seeds as `seeds:` instead")
        if "mission.duration_s" in keys and spec.duration is not None:
            raise ValueError(
                f"{section}: mission.duration_s is "
                f"{'set' if section == 'set' else 'swept'} but the sweep sets duration: "
                f"{spec.duration:g}, which would win in every run; drop one of them")


class SweepSpec(BaseModel):
    """A validated sweep file. Build one with :func:`load_sweep`.

    Fields (YAML keys)
    ------------------
    name, description
        Labels; ``name`` names the default output directory.
    base
        Bundled scenario name or scenario path (relative: to the sweep file).
    set
        Dotted key -> value applied to every task (like ``--set``), before the
        swept overrides.
    grid
        Dotted key -> list of values; the tasks cover their cartesian product.
    zip
        Dotted key -> list of values, all lists of one length; the i-th values
        go together. Crossed with ``grid``.
    strategies
        Routing strategies (``adaptive``, ``tour``, ``random``).
    seeds
        ``N``, ``"A-B"`` (inclusive) or a list; normalised to a tuple.
    duration
        Mission duration (s) passed to ``run_mission``; ``null``: the scenario's.
    metrics
        Columns shown in ``summary.md`` and the figure; default: every top-level
        numeric summary metric except the wall-clock ones (:func:`is_wall_clock_metric`).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    name: PlainName = "unnamed"  # names the default output directory runs/sweep-NAME
    description: str = ""
    base: str = Field(min_length=1)
    fixed: dict[str, Any] = Field(default_factory=dict, alias="set")
    grid: dict[str, list[Any]] = Field(default_factory=dict)
    zipped: dict[str, list[Any]] = Field(default_factory=dict, alias="zip")
    strategies: list[Literal[STRATEGIES]] = Field(  # the names of routing.strategies
        default_factory=lambda: ["adaptive"], min_length=1
    )
    seeds: tuple[int, ...] = (0,)
    duration: float | None = Field(None, gt=0)
    metrics: list[str] | None = None

    @field_validator("seeds", mode="before")
    @classmethod
    def _seeds(cls, v):
        try:
            return parse_seeds(v)
        except ScenarioError as exc:
            raise ValueError(exc.reason) from None

    @field_validator("fixed", "grid", "zipped")
    @classmethod
    def _keys(cls, v):
        for key, values in v.items():
            _check_key(key)
            if isinstance(values, list) and not values:
                raise ValueError(f"{key}: empty list of values")
        return v

    @field_validator("strategies")
    @classmethod
    def _unique_strategies(cls, v):
        if len(set(v)) != len(v):
            raise ValueError("strategies repeat")
        return v

    def model_post_init(self, __context: Any) -> None:
        both = set(self.grid) & set(self.zipped)
        if both:
            raise ValueError(f"key {sorted(both)[0]!r} is in both grid and zip")
        lengths = {len(v) for v in self.zipped.values()}
        if len(lengths) > 1:
            raise ValueError(f"zip lists must have one length, got {sorted(lengths)}")
        _check_no_silent_override(self)
        n = math.prod(len(v) for v in self.grid.values()) * (max(lengths) if lengths else 1)
        total = n * len(self.strategies) * len(self.seeds)
        if total > MAX_TASKS:
            raise ValueError(f"the sweep has {total} tasks; the limit is {MAX_TASKS}")

    @property
    def parameters(self) -> list[str]:
        """Swept keys, grid keys first, in file order."""
        return [*self.grid, *self.zipped]

    def points(self) -> list[dict[str, Any]]:
        """Every combination of swept values (grid product x zip rows), in order."""
        grid_keys = list(self.grid)
        zip_keys = list(self.zipped)
        zip_rows = list(zip(*self.zipped.values(), strict=True)) if zip_keys else [()]
        out = []
        for combo in itertools.product(*self.grid.values()):
            for row in zip_rows:
                out.append(dict(zip(grid_keys, combo, strict=True)) | dict(
                    zip(zip_keys, row, strict=True)))
        return out

    def to_yaml(self) -> str:
        """The sweep as YAML (round-trips through :func:`load_sweep`)."""
        data = self.model_dump(mode="json", by_alias=True)
        data["seeds"] = list(self.seeds)
        return yaml.safe_dump(data, sort_keys=False)


def bundled_sweeps() -> list[str]:
    """Names of the sweeps shipped inside the package (``windward/sweeps/*.yaml``)."""
    root = resources.files("windward") / "sweeps"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def load_sweep(name_or_path: str | Path) -> SweepSpec:
    """Read and validate a sweep file.

    Parameters
    ----------
    name_or_path
        A bundled sweep name (e.g. ``center-noise``, see :func:`bundled_sweeps`) or
        the path of a YAML file. A relative ``base`` path in the file is resolved
        against the file's folder (if it exists there).

    Returns
    -------
    SweepSpec

    Raises
    ------
    ScenarioError
        Unreadable file, bad YAML, unknown key, bad value: the message starts
        with the field path (``grid``, ``seeds``, ...). Scenario-level problems of
        the overrides surface in :func:`expand_tasks`.

    Examples
    --------
    >>> spec = load_sweep("center-noise")
    >>> spec.base, len(spec.seeds)
    ('paper-center3x', 10)
    """
    path = Path(name_or_path)
    base_dir: Path | None = None
    if not path.exists() and str(name_or_path) in bundled_sweeps():
        text = (resources.files("windward") / "sweeps" / f"{name_or_path}.yaml").read_text(
            encoding="utf-8")
        where = f"bundled sweep {name_or_path}"
    else:
        if not path.exists():
            known = ", ".join(bundled_sweeps())
            raise ScenarioError("", f"no sweep file or bundled sweep named "
                                f"{str(name_or_path)!r} (bundled: {known})")
        text = read_text_file(path, MAX_SWEEP_BYTES)  # regular files only, bytes counted
        base_dir = path.resolve().parent
        where = str(path)
    data = safe_yaml_load(text, "sweep file")
    if not isinstance(data, dict):
        raise ScenarioError("", f"a sweep file must be a mapping, got {type(data).__name__}")
    base = data.get("base")
    if base_dir is not None and isinstance(base, str) and not Path(base).is_absolute():
        candidate = base_dir / base
        if candidate.exists():
            data["base"] = str(candidate)
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as exc:
        raise scenario_error_from(exc) from None
    log.debug("loaded sweep %s", where)
    return spec


def narrow_sweep(
    spec: SweepSpec, seeds: int | str | Sequence[int] | None = None, overrides: Iterable[str] = ()
) -> SweepSpec:
    """The sweep with its seeds replaced and ``key=value`` overrides applied (CLI).

    An override of a swept ``grid`` key replaces its list by the one value; one
    of a ``zip`` key keeps the zip rows holding that value; any other key is
    added to the fixed overrides (``set``) of every task.

    Raises
    ------
    ScenarioError
        Bad seeds (path ``--seeds``), a bad override or a value absent from a zip
        (path ``--set``).
    """
    from windward.scenario import parse_override

    update: dict[str, Any] = {}
    if seeds is not None:
        update["seeds"] = parse_seeds(seeds, "--seeds")
    grid = dict(spec.grid)
    zipped = {k: list(v) for k, v in spec.zipped.items()}
    fixed = dict(spec.fixed)
    for text in overrides:
        parts, value = parse_override(text)
        key = ".".join(parts)
        if key in grid:
            grid[key] = [value]
        elif key in zipped:
            keep = [i for i, v in enumerate(zipped[key]) if v == value]
            if not keep:
                raise ScenarioError("--set", f"{key}={value!r} is not among the zip values "
                                    f"{zipped[key]!r}")
            zipped = {k: [v[i] for i in keep] for k, v in zipped.items()}
        else:
            fixed[key] = value
    update |= {"grid": grid, "zipped": zipped, "fixed": fixed}
    data = spec.model_dump(by_alias=False) | update
    try:
        return SweepSpec.model_validate(
            {("set" if k == "fixed" else "zip" if k == "zipped" else k): v for k, v in data.items()}
        )
    except ValidationError as exc:
        raise scenario_error_from(exc, "after --seeds/--set") from None
