"""Experiment tasks: one (scenario, strategy, seed) mission, one content-addressed id.

Every experiment (``compare``, ``paper``, ``sweep``) is a list of tasks.
:func:`expand_tasks` turns a :class:`~windward.experiments.spec.SweepSpec` into
its tasks, :func:`comparison_tasks` one scenario's strategies x seeds (a sweep
with no swept keys); each task carries its fully resolved, validated scenario.

A task's id (:func:`task_id_of`) is a hash of everything that changes its
result: the resolved scenario, the bytes of every file it references (the
``.npy`` of a gridded field, found through the schema: :func:`referenced_files`),
the strategy, the seed, the duration and the package version. A restarted
experiment recognises finished tasks whatever the number of workers or the
order they finished in; a changed field file reruns exactly the tasks that read
it. The randomness of a run comes from its seed only (DESIGN.md: seeds derive
from the task seed by ``SeedSequence``).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml
from pydantic import BaseModel

from windward.experiments.spec import SweepSpec, parse_seeds
from windward.scenario import GridComponent, ScenarioError

if TYPE_CHECKING:
    from windward.scenario import Scenario

__all__ = ["SweepTask", "task_id_of", "expand_tasks", "comparison_tasks", "canonical",
           "referenced_files", "file_digests", "RECORD_FORMAT", "FILE_FIELDS"]

RECORD_FORMAT = 2  # bump when the meaning of a task record changes

#: Schema models whose fields name files a run reads: model -> the path fields.
FILE_FIELDS: dict[type[BaseModel], tuple[str, ...]] = {GridComponent: ("path",)}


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
    group
        The comparison a task belongs to (``paper`` runs two: ``paper`` and
        ``paper-center3x``); empty for sweeps and single comparisons.
    """

    index: int
    task_id: str
    params: dict[str, Any]
    strategy: str
    seed: int
    duration: float | None
    scenario: Scenario = field(repr=False)
    group: str = ""


def _yaml_value(key: str, value: Any) -> str:
    """``key=value`` text whose value parses back (as YAML) to exactly ``value``."""
    text = yaml.safe_dump(value, default_flow_style=True, width=1 << 30).strip()
    text = text.removesuffix("\n...").strip()
    if "\n" in text or yaml.safe_load(text) != value:
        raise ScenarioError(key, f"value {value!r} cannot be written as a one-line override")
    return f"{key}={text}"


def canonical(obj: Any) -> str:
    """Compact, key-sorted JSON text of ``obj`` (NaN allowed): the form ids and
    comparisons of parameters use."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)


def _models(obj: Any) -> Iterator[BaseModel]:
    """Every pydantic model inside ``obj`` (itself included), depth first."""
    if isinstance(obj, BaseModel):
        yield obj
        for name in type(obj).model_fields:
            yield from _models(getattr(obj, name))
    elif isinstance(obj, list | tuple):
        for item in obj:
            yield from _models(item)
    elif isinstance(obj, Mapping):
        for item in obj.values():
            yield from _models(item)


def referenced_files(scenario: Scenario) -> list[str]:
    """Paths of the files a run of ``scenario`` reads (the fields of :data:`FILE_FIELDS`),
    in schema order, each once."""
    paths: dict[str, None] = {}
    for model in _models(scenario):
        for name in FILE_FIELDS.get(type(model), ()):
            paths.setdefault(str(getattr(model, name)))
    return list(paths)


def file_digests(scenario: Scenario, cache: dict[str, str] | None = None) -> dict[str, str]:
    """SHA-256 of the bytes of every referenced file, by path (``cache``: path -> digest,
    filled as files are read, so a sweep reads each file once)."""
    out: dict[str, str] = {}
    for path in referenced_files(scenario):
        if cache is not None and path in cache:
            out[path] = cache[path]
            continue
        try:
            digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        except OSError as exc:
            raise ScenarioError("field", f"cannot read {path}: {exc.strerror or exc}") from None
        out[path] = digest
        if cache is not None:
            cache[path] = digest
    return out


def task_id_of(
    scenario: Scenario,
    strategy: str,
    seed: int,
    duration: float | None,
    digests: Mapping[str, str] | None = None,
) -> str:
    """Stable id of a task: SHA-256 of the resolved scenario, the bytes of its files,
    the strategy, seed, duration and ``windward.__version__``.

    ``digests`` (path -> SHA-256, :func:`file_digests`) saves reading the files again.
    """
    from windward import __version__

    payload = {
        "format": RECORD_FORMAT,
        "version": __version__,
        "scenario": scenario.model_dump(mode="json"),
        "files": dict(file_digests(scenario) if digests is None else digests),
        "strategy": strategy,
        "seed": seed,
        "duration": duration,
    }
    return hashlib.sha256(canonical(payload).encode()).hexdigest()[:16]


def comparison_tasks(
    scenario: Scenario,
    strategies: Sequence[str],
    seeds: int | str | Sequence[int],
    duration: float | None = None,
    group: str = "",
    start: int = 0,
) -> list[SweepTask]:
    """The tasks of a comparison: every strategy (outer) and seed of one scenario.

    Parameters
    ----------
    scenario
        The resolved scenario.
    strategies
        Routing strategies, distinct.
    seeds
        Any form :func:`~windward.experiments.spec.parse_seeds` takes (repeats refused).
    duration
        Simulated seconds per run (s); None: the scenario's ``mission.duration_s``.
    group
        Label of the comparison (``paper`` holds two).
    start
        Index of the first task (when several comparisons form one experiment).

    Raises
    ------
    ScenarioError
        Repeated or bad seeds (``seeds``), repeated strategies (``strategies``).
    """
    seeds = parse_seeds(seeds)
    if len(set(strategies)) != len(strategies) or not strategies:
        raise ScenarioError("strategies", f"need distinct strategies, got {list(strategies)}")
    digests = file_digests(scenario)
    return [
        SweepTask(start + k, task_id_of(scenario, s, seed, duration, digests), {}, s, seed,
                  duration, scenario, group)
        for k, (s, seed) in enumerate((s, seed) for s in strategies for seed in seeds)
    ]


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
    cache: dict[str, str] = {}
    for point in spec.points():
        overrides = [_yaml_value(k, v) for k, v in point.items()]
        try:
            scenario = apply_overrides(base, overrides) if overrides else base
        except ScenarioError as exc:
            label = ", ".join(f"{k}={v!r}" for k, v in point.items())
            raise ScenarioError(exc.path, f"{exc.reason} (sweep point {label})") from None
        digests = file_digests(scenario, cache)
        for strategy in spec.strategies:
            for seed in spec.seeds:
                tid = task_id_of(scenario, strategy, seed, spec.duration, digests)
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
