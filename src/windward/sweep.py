"""Experiment sweeps on Dask: many missions, one resumable Parquet table.

A *sweep file* (YAML) names a base scenario, the overrides to sweep (a
``grid:`` whose dotted keys are crossed, and/or a ``zip:`` whose lists advance
together), the routing strategies and the seeds. Every (overrides, strategy,
seed) triple is one *task*: one call of :func:`windward.mission.run_mission`.
:func:`run_sweep` fans the tasks out on a Dask cluster (a local one by default,
or an existing scheduler, e.g. one started on SLURM by dask-jobqueue) and
gathers one row per run into ``results.parquet``.

Bookkeeping, so a sweep killed at any moment loses nothing and duplicates
nothing::

    OUT/
      sweep.yaml          the resolved sweep (for the record)
      tasks/<id>.json     one finished task: parameters, strategy, seed, the raw
                          summary (or the error); written to a temporary name and
                          os.replace'd, so a file is either complete or absent
      results.parquet     rebuilt from tasks/ (atomically) periodically and at the end
      summary.md          mean and 95 % CI per point and strategy, paired differences
      figures/sweep.png   each metric against each swept parameter, one line per strategy
      runs/<id>/          with keep_runs: each run's directory (MissionResult.save)

``<id>`` is a hash of the fully resolved scenario of the task (base + fixed
overrides + swept overrides), the strategy, the seed and the duration, so a
restarted sweep recognises finished tasks whatever the number of workers or the
order they finished in, and a changed sweep file reruns exactly the tasks whose
inputs changed. The randomness of a run comes from its seed only (DESIGN.md:
seeds derive from the task seed by ``SeedSequence``), so the table is the same
with 1 or N workers and across resumes; only the wall-clock metrics
(``wall_time_s``, ``real_time_factor``, ``time_*``) differ.

Failed runs are recorded (``error`` column, metrics null) and the sweep goes
on; a restarted sweep retries them. Warnings a run logs are counted in the
``warnings`` column (the first messages kept in its record) instead of filling
the terminal.

Summary metrics to columns: numbers (and booleans, as 0/1) become one column
each; a list of numbers such as ``per_target_mean_uncertainty`` is expanded
into ``per_target_mean_uncertainty.0``, ``.1``, ... (target order); a dict of
numbers into ``key.sub``; strings and anything else are left out of the table
(they stay in ``tasks/<id>.json``).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
import math
import os
import re
import shutil
import signal
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from windward.scenario import ScenarioError, safe_yaml_load, scenario_error_from

if TYPE_CHECKING:
    import pyarrow as pa

    from windward.scenario import Scenario

__all__ = [
    "SweepSpec",
    "SweepTask",
    "SweepProgress",
    "SweepResult",
    "load_sweep",
    "bundled_sweeps",
    "parse_seeds",
    "narrow_sweep",
    "expand_tasks",
    "run_sweep",
    "run_one_mission",
    "flatten_summary",
    "is_wall_clock_metric",
    "read_records",
    "build_table",
    "aggregate",
    "write_summary_md",
    "plot_sweep",
]

log = logging.getLogger(__name__)

MAX_SWEEP_BYTES = 1 << 20
MAX_TASKS = 100_000
MAX_SEED = 2**32 - 1
RECORD_FORMAT = 1  # bump when the meaning of a task record changes
RESERVED_COLUMNS = ("task_id", "strategy", "seed", "warnings", "error")
MAX_KEPT_WARNINGS = 20
Runner = Callable[..., Mapping[str, Any]]

# --------------------------------------------------------------------------- schema


def parse_seeds(value: int | str | Sequence[int], what: str = "seeds") -> tuple[int, ...]:
    """Seeds from an int, a list, ``"A-B"`` (inclusive) or ``"a,b,c"``.

    Parameters
    ----------
    value
        ``3``, ``[0, 4]``, ``"0-9"`` or ``"1,5,7"``.
    what
        Field name used in error messages.

    Returns
    -------
    tuple of int
        Distinct seeds in ``0 .. 2**32 - 1``, in the order given.

    Raises
    ------
    ScenarioError
        On malformed text, negative, duplicate or too many seeds.

    Examples
    --------
    >>> parse_seeds("0-3")
    (0, 1, 2, 3)
    """
    if isinstance(value, bool):
        raise ScenarioError(what, f"expected seeds, got {value!r}")
    if isinstance(value, int):
        seeds: list[int] = [value]
    elif isinstance(value, str):
        text = value.strip()
        m = re.fullmatch(r"(\d+)\s*-\s*(\d+)", text)
        if m:
            lo, hi = int(m[1]), int(m[2])
            if hi < lo:
                raise ScenarioError(what, f"range {text!r} is empty (B < A)")
            if hi - lo + 1 > MAX_TASKS:
                raise ScenarioError(what, f"range {text!r} holds more than {MAX_TASKS} seeds")
            seeds = list(range(lo, hi + 1))
        elif re.fullmatch(r"\d+(\s*,\s*\d+)*", text):
            seeds = [int(s) for s in text.split(",")]
        else:
            raise ScenarioError(what, f"{value!r} is not N, A-B or a,b,c (non-negative integers)")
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


def _check_key(key: str) -> str:
    if not key or "=" in key or any(not p for p in key.split(".")):
        raise ValueError(f"{key!r} is not a dotted scenario key such as mission.duration_s")
    return key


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

    name: str = "unnamed"
    description: str = ""
    base: str = Field(min_length=1)
    fixed: dict[str, Any] = Field(default_factory=dict, alias="set")
    grid: dict[str, list[Any]] = Field(default_factory=dict)
    zipped: dict[str, list[Any]] = Field(default_factory=dict, alias="zip")
    strategies: list[Literal["adaptive", "tour", "random"]] = Field(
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
        if path.is_dir():
            raise ScenarioError("", f"{path} is a directory, not a sweep file")
        try:
            if path.stat().st_size > MAX_SWEEP_BYTES:
                raise ScenarioError("", f"{path} is larger than {MAX_SWEEP_BYTES} bytes")
            text = path.read_bytes().decode("utf-8")
        except OSError as exc:
            raise ScenarioError("", f"cannot read {path}: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise ScenarioError("", f"{path} is not UTF-8 text") from None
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
        raise AssertionError("unreachable") from None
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
        raise AssertionError("unreachable") from None


# --------------------------------------------------------------------------- tasks


@dataclass(frozen=True)
class SweepTask:
    """One run of a sweep: a point of the swept overrides, a strategy and a seed.

    Attributes
    ----------
    index
        Position in the sweep's task order (points, then strategies, then seeds).
    task_id
        Stable 16-hex-digit id (see the module docstring).
    params
        Swept key -> value of this point.
    strategy, seed, duration
        Arguments of ``run_mission``.
    scenario
        The validated scenario with every override applied.
    """

    index: int
    task_id: str
    params: dict[str, Any]
    strategy: str
    seed: int
    duration: float | None
    scenario: Scenario = field(repr=False)


def _yaml_value(key: str, value: Any) -> str:
    """``key=value`` text whose value parses back (as YAML) to exactly ``value``."""
    text = yaml.safe_dump(value, default_flow_style=True, width=1 << 30).strip()
    text = text.removesuffix("\n...").strip()
    if "\n" in text or yaml.safe_load(text) != value:
        raise ScenarioError(key, f"value {value!r} cannot be written as a one-line override")
    return f"{key}={text}"


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def task_id_of(scenario: Scenario, strategy: str, seed: int, duration: float | None) -> str:
    """Stable id of a task: SHA-256 of the resolved scenario, strategy, seed and duration."""
    payload = {
        "format": RECORD_FORMAT,
        "scenario": scenario.model_dump(mode="json"),
        "strategy": strategy,
        "seed": seed,
        "duration": duration,
    }
    return hashlib.sha256(_canonical(payload).encode()).hexdigest()[:16]


def expand_tasks(spec: SweepSpec) -> list[SweepTask]:
    """Every task of the sweep, each with its scenario validated.

    Parameters
    ----------
    spec
        The sweep.

    Returns
    -------
    list of SweepTask
        In order: swept points (grid product, then zip rows), strategies, seeds.

    Raises
    ------
    ScenarioError
        A bad base scenario, fixed override or swept override; the message names
        the scenario field and the sweep point. Raised before any run starts.
    """
    from windward.scenario import apply_overrides, load_scenario

    fixed = [_yaml_value(k, v) for k, v in spec.fixed.items()]
    base = load_scenario(spec.base, fixed)
    tasks: list[SweepTask] = []
    seen: dict[str, int] = {}
    for point in spec.points():
        overrides = [_yaml_value(k, v) for k, v in point.items()]
        try:
            scenario = apply_overrides(base, overrides) if overrides else base
        except ScenarioError as exc:
            label = ", ".join(f"{k}={v!r}" for k, v in point.items())
            raise ScenarioError(exc.path, f"{exc.reason} (sweep point {label})") from None
        for strategy in spec.strategies:
            for seed in spec.seeds:
                tid = task_id_of(scenario, strategy, seed, spec.duration)
                if tid in seen:
                    # two points resolve to the same scenario (e.g. 1 and 1.0): one run
                    # would stand for both and the table would hold it twice
                    raise ScenarioError(
                        "grid", f"sweep points {seen[tid]} and {len(tasks)} resolve to the same run"
                    )
                seen[tid] = len(tasks)
                tasks.append(SweepTask(len(tasks), tid, dict(point), strategy, seed,
                                       spec.duration, scenario))
    return tasks


# --------------------------------------------------------------------------- running one task


def run_one_mission(
    scenario: Scenario,
    strategy: str,
    seed: int,
    duration: float | None,
    run_dir: Path | None = None,
) -> dict[str, Any]:
    """The default sweep runner: one real mission; its summary.

    Parameters
    ----------
    scenario, strategy, seed, duration
        Passed to :func:`windward.mission.run_mission`.
    run_dir
        If given, the run directory is saved there (``MissionResult.save``).

    Returns
    -------
    dict
        ``MissionResult.summary``.
    """
    from windward.mission import run_mission

    result = run_mission(scenario, strategy=strategy, seed=seed, duration=duration)
    if run_dir is not None:
        result.save(run_dir)
    return dict(result.summary)


def _plain(obj: Any) -> Any:
    """numpy scalars / arrays and tuples to plain JSON-able Python."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if hasattr(obj, "tolist") and callable(obj.tolist):  # numpy scalar or array
        return _plain(obj.tolist())
    return obj


class _Collect(logging.Handler):
    """Keeps the warnings a run logs (they go into its record, not the worker's stderr)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.count = 0
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1
        if len(self.messages) < MAX_KEPT_WARNINGS:
            self.messages.append(f"{record.name}: {record.getMessage()}"[:500])


@contextmanager
def _collect_warnings() -> Iterator[_Collect]:
    # a sweep's terminal would otherwise fill with every run's warnings; one worker
    # thread per process (the default cluster) keeps the runs' messages apart
    logger = logging.getLogger("windward")
    handler, propagate = _Collect(), logger.propagate
    logger.addHandler(handler)
    logger.propagate = False
    try:
        yield handler
    finally:
        logger.removeHandler(handler)
        logger.propagate = propagate


def _execute_task(task: SweepTask, runner: Runner, run_dir: str | None) -> dict[str, Any]:
    """Run one task on a worker; a failure becomes a record with ``error``.

    Warnings logged under ``windward`` during the run are counted in the record's
    ``warnings`` (the first few messages kept in ``warning_messages``).
    """
    with _collect_warnings() as collected:
        record = _execute_quietly(task, runner, run_dir)
    record["warnings"] = collected.count
    record["warning_messages"] = collected.messages
    return record


def _execute_quietly(task: SweepTask, runner: Runner, run_dir: str | None) -> dict[str, Any]:
    record: dict[str, Any] = {
        "format": RECORD_FORMAT,
        "task_id": task.task_id,
        "params": task.params,
        "strategy": task.strategy,
        "seed": task.seed,
        "summary": None,
        "error": None,
    }
    try:
        target = None
        if run_dir is not None:
            target = Path(run_dir)
            if target.exists():  # left by an earlier attempt whose record was lost
                shutil.rmtree(target)
        summary = runner(task.scenario, task.strategy, task.seed, task.duration, target)
        record["summary"] = _plain(dict(summary))
        json.dumps(record["summary"], allow_nan=True)  # fail here, not in the client
    except Exception as exc:  # noqa: BLE001 - any failure of one run is recorded
        log.info("task %s failed:\n%s", task.task_id, traceback.format_exc())
        record["summary"] = None
        record["error"] = _error_text(exc)
    return record


def _error_text(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}".strip()
    return " ".join(text.split())[:2000]


# --------------------------------------------------------------------------- records and table


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _record_path(out_dir: Path, task_id: str) -> Path:
    return out_dir / "tasks" / f"{task_id}.json"


def read_records(out_dir: str | Path, tasks: Sequence[SweepTask]) -> dict[str, dict[str, Any]]:
    """The finished-task records under ``out_dir/tasks/`` that belong to ``tasks``.

    A record that cannot be read or does not match its task (different
    parameters, strategy or seed) is ignored with a warning, so the task reruns.
    Records of tasks not in ``tasks`` (an older version of the sweep) are ignored.
    """
    out = Path(out_dir)
    records: dict[str, dict[str, Any]] = {}
    for task in tasks:
        path = _record_path(out, task.task_id)
        if not path.is_file():
            continue
        try:
            rec = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            log.warning("ignoring unreadable task record %s: %s", path, exc)
            continue
        expected = (RECORD_FORMAT, task.task_id, _canonical(task.params), task.strategy, task.seed)
        got = (rec.get("format"), rec.get("task_id"), _canonical(rec.get("params")),
               rec.get("strategy"), rec.get("seed"))
        if got != expected:
            log.warning("ignoring task record %s: it does not match its task", path)
            continue
        records[task.task_id] = rec
    return records


def flatten_summary(summary: Mapping[str, Any]) -> dict[str, int | float]:
    """Numeric summary metrics as flat columns.

    Numbers stay; booleans become 0/1; a list of numbers ``x`` becomes ``x.0``,
    ``x.1``, ...; a dict ``d`` becomes ``d.key``; anything else is skipped.
    Names in ``task_id``, ``strategy``, ``seed``, ``error`` are skipped (the sweep
    owns those columns).

    Examples
    --------
    >>> flatten_summary({"a": 1.5, "b": [1, 2], "c": "x", "d": True})
    {'a': 1.5, 'b.0': 1, 'b.1': 2, 'd': 1}
    """
    out: dict[str, int | float] = {}

    def visit(name: str, value: Any) -> None:
        if isinstance(value, bool):
            out[name] = int(value)
        elif isinstance(value, int | float):
            out[name] = value
        elif isinstance(value, list | tuple):
            for i, v in enumerate(value):
                if isinstance(v, bool | int | float):
                    visit(f"{name}.{i}", v)
        elif isinstance(value, Mapping):
            for k, v in value.items():
                visit(f"{name}.{k}", v)

    for key, value in summary.items():
        if key not in RESERVED_COLUMNS:
            visit(str(key), value)
    return out


def _param_array(values: list[Any]) -> pa.Array:
    import pyarrow as pa

    if all(isinstance(v, bool) for v in values):
        return pa.array(values, pa.bool_())
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return pa.array(values, pa.int64())
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return pa.array([float(v) for v in values], pa.float64())
    if all(isinstance(v, str) for v in values):
        return pa.array(values, pa.string())
    return pa.array([_canonical(v) for v in values], pa.string())  # lists, mixed: JSON text


def build_table(
    spec: SweepSpec, tasks: Sequence[SweepTask], records: Mapping[str, Mapping[str, Any]]
) -> pa.Table:
    """One row per finished task, in task order (whatever order they finished in).

    Columns: ``task_id``, one per swept parameter (dotted key), ``strategy``,
    ``seed``, every flattened numeric metric (see :func:`flatten_summary`; int64
    when every value is an integer, else float64; null for failed runs), ``error``
    (null for successful runs).
    """
    import pyarrow as pa

    rows = [(t, records[t.task_id]) for t in tasks if t.task_id in records]
    metrics: dict[str, dict[str, int | float]] = {}
    names: dict[str, None] = {}
    for task, rec in rows:
        flat = flatten_summary(rec["summary"]) if rec.get("summary") is not None else {}
        metrics[task.task_id] = flat
        for k in flat:
            if k not in spec.parameters:
                names.setdefault(k)
    columns: dict[str, pa.Array] = {"task_id": pa.array([t.task_id for t, _ in rows], pa.string())}
    for key in spec.parameters:
        columns[key] = _param_array([t.params[key] for t, _ in rows]) if rows else pa.array(
            [], pa.float64())
    columns["strategy"] = pa.array([t.strategy for t, _ in rows], pa.string())
    columns["seed"] = pa.array([t.seed for t, _ in rows], pa.int64())
    for name in names:
        vals = [metrics[t.task_id].get(name) for t, _ in rows]
        present = [v for v in vals if v is not None]
        is_int = all(isinstance(v, int) for v in present)
        columns[name] = pa.array(
            [None if v is None else (v if is_int else float(v)) for v in vals],
            pa.int64() if is_int else pa.float64(),
        )
    columns["warnings"] = pa.array([rec.get("warnings") for _, rec in rows], pa.int64())
    columns["error"] = pa.array([rec.get("error") for _, rec in rows], pa.string())
    return pa.table(columns)


def _write_table(table: pa.Table, path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    _write_atomic(path, sink.getvalue().to_pybytes())


# --------------------------------------------------------------------------- aggregation


def _mean_ci(values: Sequence[float]) -> tuple[float, float, int]:
    """Mean, half-width of the 95 % Student-t interval (nan for n < 2), n.

    The interval is :func:`windward.experiments.mean_ci` (one definition for
    ``compare``, ``paper`` and sweeps).
    """
    from windward.experiments import mean_ci

    n = len(values)
    if n == 0:
        return math.nan, math.nan, 0
    mean, lo, hi = mean_ci(values, 0.95)
    return mean, (hi - lo) / 2 if n >= 2 else math.nan, n


def is_wall_clock_metric(name: str) -> bool:
    """Metrics measured on the wall clock, which differ between otherwise equal runs.

    ``wall_time_s``, ``real_time_factor`` and the per-level timers ``time_*``;
    they are kept in the table but left out of ``summary.md`` and the figure by
    default, and out of the "same results" guarantee.
    """
    return name in ("wall_time_s", "real_time_factor") or name.startswith("time_")


def _default_metrics(table: pa.Table, spec: SweepSpec) -> list[str]:
    fixed = set(spec.parameters) | set(RESERVED_COLUMNS)
    return [c for c in table.column_names
            if c not in fixed and "." not in c and not is_wall_clock_metric(c)]


def _metrics_of(table: pa.Table, spec: SweepSpec) -> list[str]:
    if spec.metrics is None:
        return _default_metrics(table, spec)
    return [m for m in spec.metrics if m in table.column_names]


@dataclass(frozen=True)
class Cell:
    """Mean and 95 % CI half-width of one metric at one group; ``n`` finite values."""

    mean: float
    half_width: float
    n: int


def aggregate(
    table: pa.Table, spec: SweepSpec, by: Sequence[str] | None = None
) -> dict[tuple[Any, ...], dict[str, dict[str, Cell]]]:
    """Mean and 95 % CI of every metric per group and strategy.

    Parameters
    ----------
    table
        :func:`build_table` output.
    spec
        The sweep (parameters, strategies, metrics).
    by
        Parameters to group by; default all swept parameters (pooling over none).
        Runs of the other parameters and all seeds are pooled. Failed runs and
        non-finite values are left out (``n`` counts what is used).

    Returns
    -------
    dict
        ``{group values: {strategy: {metric: Cell}}}``, groups in sweep order.
    """
    by = list(spec.parameters if by is None else by)
    rows = table.to_pylist()
    metrics = _metrics_of(table, spec)
    out: dict[tuple[Any, ...], dict[str, dict[str, Cell]]] = {}
    for point in spec.points():
        key = tuple(_cell_key(point[k]) for k in by)
        out.setdefault(key, {})
    for key in out:
        for strategy in spec.strategies:
            sel = [r for r in rows if r["error"] is None and r["strategy"] == strategy
                   and tuple(_cell_key(r[k]) for k in by) == key]
            out[key][strategy] = {
                m: Cell(*_mean_ci([float(r[m]) for r in sel
                                   if r.get(m) is not None and math.isfinite(r[m])]))
                for m in metrics
            }
    return out


def _cell_key(v: Any) -> Any:
    """A parameter value as it appears in the table (lists are stored as JSON)."""
    if isinstance(v, bool | str) or v is None:
        return v
    if isinstance(v, int | float):
        return float(v)
    return _canonical(v)


def _paired_difference(
    rows: list[dict[str, Any]], metric: str, a: str, b: str
) -> tuple[float, float, int]:
    """Mean and 95 % CI of (b - a), paired by seed, over the given rows of one point."""
    by_seed: dict[str, dict[int, float]] = {a: {}, b: {}}
    for r in rows:
        v = r.get(metric)
        if r["error"] is None and r["strategy"] in by_seed and v is not None and math.isfinite(v):
            by_seed[r["strategy"]][r["seed"]] = float(v)
    common = sorted(set(by_seed[a]) & set(by_seed[b]))
    return _mean_ci([by_seed[b][s] - by_seed[a][s] for s in common])


def _fmt(mean: float, half: float, n: int) -> str:
    if n == 0:
        return "–"
    if math.isnan(half):
        return f"{mean:.4g} (n={n})"
    return f"{mean:.4g} ± {half:.2g} (n={n})"


def write_summary_md(table: pa.Table, spec: SweepSpec, path: str | Path) -> str:
    """``summary.md``: per metric, mean ± 95 % CI for every point and strategy.

    With two or more strategies, a column per further strategy gives its
    difference to the first, paired by seed (mean ± 95 % CI of the per-seed
    differences). Failed runs are listed at the end. The text is also returned.
    """
    rows = table.to_pylist()
    metrics = _metrics_of(table, spec)
    params = spec.parameters
    failed = [r for r in rows if r["error"] is not None]
    lines = [
        f"# Sweep `{spec.name}`",
        "",
        spec.description or "",
        "",
        f"Base scenario `{spec.base}`; strategies {', '.join(spec.strategies)}; "
        f"{len(spec.seeds)} seeds; {len(rows)} runs in the table, {len(failed)} failed. "
        "Cells: mean ± half-width of the 95 % Student-t interval over seeds.",
        "",
    ]
    first, others = spec.strategies[0], spec.strategies[1:]
    for m in metrics:
        lines += [f"## {m}", ""]
        head = [*params, *spec.strategies, *(f"{s} − {first} (paired)" for s in others)]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for point in spec.points():
            key = {k: _cell_key(v) for k, v in point.items()}
            sel = [r for r in rows if all(_cell_key(r[k]) == key[k] for k in params)]
            cells = [repr(point[k]) if not isinstance(point[k], int | float) else f"{point[k]:g}"
                     for k in params]
            for s in spec.strategies:
                vals = [float(r[m]) for r in sel if r["strategy"] == s and r["error"] is None
                        and r.get(m) is not None and math.isfinite(r[m])]
                cells.append(_fmt(*_mean_ci(vals)))
            for s in others:
                cells.append(_fmt(*_paired_difference(sel, m, first, s)))
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    if failed:
        lines += ["## Failed runs", "", "| task_id | " + " | ".join(params) + " | strategy | seed "
                  "| error |", "|" + "---|" * (len(params) + 4)]
        for r in failed:
            err = str(r["error"]).replace("|", "\\|")
            lines.append(f"| {r['task_id']} | " + " | ".join(str(r[k]) for k in params)
                         + f" | {r['strategy']} | {r['seed']} | {err} |")
        lines.append("")
    text = "\n".join(lines)
    _write_atomic(Path(path), text.encode("utf-8"))
    return text


def plot_sweep(table: pa.Table, spec: SweepSpec, path: str | Path) -> Path:
    """Each metric against each swept parameter, one line per strategy, 95 % CI band.

    A panel for parameter p pools the runs over the other swept parameters.
    Without swept parameters, each panel shows one point per strategy with its
    interval. Non-numeric parameter values are placed at equal spacing.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    metrics = _metrics_of(table, spec)
    params = spec.parameters or [None]
    panels = [(m, p) for m in metrics for p in params]
    ncols = max(1, min(3, len(panels)))
    nrows = max(1, math.ceil(len(panels) / ncols))
    fig = Figure(figsize=(4.2 * ncols, 3.0 * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    for i, (metric, param) in enumerate(panels):
        ax = fig.add_subplot(nrows, ncols, i + 1)
        if param is None:
            agg = aggregate(table, spec, by=[])[()]
            for j, s in enumerate(spec.strategies):
                c = agg[s][metric]
                ax.errorbar([j], [c.mean], yerr=None if math.isnan(c.half_width) else
                            [c.half_width], fmt="o", capsize=4, label=s)
            ax.set_xticks(range(len(spec.strategies)), spec.strategies)
        else:
            agg = aggregate(table, spec, by=[param])
            keys = list(agg)
            numeric = all(isinstance(k[0], float) for k in keys)
            xs = [k[0] for k in keys] if numeric else list(range(len(keys)))
            for s in spec.strategies:
                cells = [agg[k][s][metric] for k in keys]
                mean = [c.mean for c in cells]
                half = [0.0 if math.isnan(c.half_width) else c.half_width for c in cells]
                (line,) = ax.plot(xs, mean, marker="o", label=s)
                ax.fill_between(xs, [m - h for m, h in zip(mean, half, strict=True)],
                                [m + h for m, h in zip(mean, half, strict=True)],
                                color=line.get_color(), alpha=0.2, linewidth=0)
            if not numeric:
                ax.set_xticks(xs, [str(k[0]) for k in keys])
            ax.set_xlabel(param)
        ax.set_ylabel(metric)
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(fontsize="small")
    if not panels:
        fig.add_subplot(1, 1, 1).text(0.5, 0.5, "no finished runs", ha="center", va="center")
    fig.suptitle(f"sweep {spec.name}: mean and 95 % CI over seeds")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, out)
    return out


# --------------------------------------------------------------------------- the sweep


@dataclass(frozen=True)
class SweepProgress:
    """Passed to the ``progress`` callback of :func:`run_sweep` after every change.

    ``done`` counts finished tasks (from earlier attempts included), ``skipped``
    the ones found finished at start, ``failed`` the failures of this attempt;
    ``record`` is the task record just finished (None for the initial call).
    """

    done: int
    total: int
    skipped: int
    failed: int
    record: Mapping[str, Any] | None = None


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did and where it wrote it."""

    out_dir: Path
    table: Any  # pyarrow.Table
    n_tasks: int
    n_ran: int
    n_skipped: int
    n_failed: int  # failed rows in the final table
    results_path: Path
    summary_path: Path
    figure_path: Path


def n_failed_of(table: pa.Table) -> int:
    """Number of failed runs (non-null ``error``) in a results table."""
    return table.num_rows - table.column("error").null_count


def _available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@contextmanager
def _dask_client(workers: int | None, scheduler: str | None) -> Iterator[Any]:
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise ScenarioError("scheduler", f"cannot connect to {scheduler}: {exc}") from None
        with client:
            log.info("submitting to %s", scheduler)
            yield client
        return
    n = workers or _available_cores()
    # Ctrl-C in a terminal signals the whole process group. The worker processes
    # ignore SIGINT (inherited at spawn) so that only this process handles it: it
    # saves what has finished and closes the cluster, instead of every worker
    # dying with a traceback while tasks are in flight.
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if in_main else None
    try:
        # ":0": a free port for the scheduler's HTTP server (and the dashboard if bokeh
        # is installed), so concurrent sweeps on one machine do not fight over 8787
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.WARNING)
    finally:
        if in_main:
            signal.signal(signal.SIGINT, previous)
    with cluster, Client(cluster) as client:
        log.info("local Dask cluster with %d worker processes: %s", n, client.dashboard_link)
        yield client


def run_sweep(
    spec: SweepSpec | str | Path,
    out_dir: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    keep_runs: bool = False,
    progress: Callable[[SweepProgress], None] | None = None,
    runner: Runner | None = None,
    *,
    rebuild_every_s: float = 30.0,
) -> SweepResult:
    """Run every missing task of a sweep on Dask; write the table, summary and figure.

    Parameters
    ----------
    spec
        A :class:`SweepSpec`, or a bundled sweep name / sweep file path.
    out_dir
        Output directory (created); rerunning with the same one resumes.
    workers
        Worker processes of the local cluster (one thread each); default: one
        per available core. Ignored with ``scheduler``.
    scheduler
        Address of an existing Dask scheduler (``tcp://host:8786``), e.g. one
        started by dask-jobqueue on SLURM. The workers must be able to import
        windward, and with ``keep_runs`` to write to ``out_dir``.
    keep_runs
        Also save each run's directory to ``out_dir/runs/<task_id>/``; a task
        counts as finished only when its run directory exists too.
    progress
        Called with a :class:`SweepProgress` at start and after every task.
    runner
        ``runner(scenario, strategy, seed, duration, run_dir) -> summary``;
        default :func:`run_one_mission` (the real mission). Only for isolating
        unit tests of the bookkeeping.
    rebuild_every_s
        Rebuild ``results.parquet`` at most this often (s) while running.

    Returns
    -------
    SweepResult

    Raises
    ------
    ScenarioError
        A bad sweep, override or output directory, before any run starts, or an
        unreachable scheduler.
    KeyboardInterrupt
        Re-raised after the finished tasks are saved and the table rebuilt.
    """
    import pyarrow.parquet  # noqa: F401 - fail early if the table cannot be written

    if not isinstance(spec, SweepSpec):
        spec = load_sweep(spec)
    if workers is not None and workers < 1:
        raise ScenarioError("workers", f"must be >= 1 (got {workers})")
    runner = run_one_mission if runner is None else runner
    tasks = expand_tasks(spec)
    out = Path(out_dir)
    try:
        (out / "tasks").mkdir(parents=True, exist_ok=True)
        if keep_runs:
            (out / "runs").mkdir(exist_ok=True)
        _write_atomic(out / "sweep.yaml", spec.to_yaml().encode("utf-8"))
    except OSError as exc:
        raise ScenarioError("out", f"cannot write to {out}: {exc.strerror or exc}") from None

    records = read_records(out, tasks)

    def finished(task: SweepTask) -> bool:
        rec = records.get(task.task_id)
        if rec is None or rec.get("error") is not None:
            return False  # failed tasks are retried
        return not keep_runs or (out / "runs" / task.task_id).is_dir()

    pending = [t for t in tasks if not finished(t)]
    skipped = len(tasks) - len(pending)
    failed = 0
    log.info("sweep %s: %d tasks, %d finished earlier, %d to run",
             spec.name, len(tasks), skipped, len(pending))
    if progress:
        progress(SweepProgress(skipped, len(tasks), skipped, 0))

    def rebuild() -> pa.Table:
        table = build_table(spec, tasks, records)
        _write_table(table, out / "results.parquet")
        return table

    ran = 0
    try:
        if pending:
            from distributed import as_completed

            nonce = uuid.uuid4().hex[:8]
            with _dask_client(workers, scheduler) as client:
                futures = [
                    client.submit(_execute_task, t, runner,
                                  str(out / "runs" / t.task_id) if keep_runs else None,
                                  key=f"windward-sweep-{t.task_id}-{nonce}", pure=False)
                    for t in pending
                ]
                by_key = {f.key: t for f, t in zip(futures, pending, strict=True)}
                last_rebuild = time.monotonic()
                for future in as_completed(futures):
                    task = by_key[future.key]
                    try:
                        rec = future.result()
                    except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: record it
                        rec = {"format": RECORD_FORMAT, "task_id": task.task_id,
                               "params": task.params, "strategy": task.strategy,
                               "seed": task.seed, "summary": None, "error": _error_text(exc)}
                    future.release()
                    _write_atomic(_record_path(out, task.task_id),
                                  json.dumps(rec, allow_nan=True).encode("utf-8"))
                    records[task.task_id] = rec
                    ran += 1
                    failed += rec["error"] is not None
                    if progress:
                        progress(SweepProgress(skipped + ran, len(tasks), skipped, failed, rec))
                    if time.monotonic() - last_rebuild >= rebuild_every_s:
                        rebuild()
                        last_rebuild = time.monotonic()
    finally:
        table = rebuild()  # also after Ctrl-C: the table holds every finished task
    missing = [m for m in spec.metrics or () if m not in table.column_names]
    if missing and table.num_rows > n_failed_of(table):
        log.warning("metrics named by the sweep but not in the results, left out of summary.md "
                    "and the figure: %s", ", ".join(missing))
    summary_path = out / "summary.md"
    write_summary_md(table, spec, summary_path)
    figure_path = plot_sweep(table, spec, out / "figures" / "sweep.png")
    return SweepResult(out, table, len(tasks), ran, skipped, n_failed_of(table),
                       out / "results.parquet", summary_path, figure_path)
