"""Sweep tasks: one (swept point, strategy, seed) triple, one mission, one stable id.

:func:`expand_tasks` turns a :class:`~windward.experiments.spec.SweepSpec` into
its tasks, each with the fully resolved and validated scenario, before any run
starts. A task's id is a hash of that scenario, the strategy, the seed and the
duration, so a restarted sweep recognises finished tasks whatever the number of
workers or the order they finished in, and a changed sweep file reruns exactly
the tasks whose inputs changed. The randomness of a run comes from its seed only
(DESIGN.md: seeds derive from the task seed by ``SeedSequence``).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import yaml

from windward.experiments.spec import SweepSpec
from windward.scenario import ScenarioError

if TYPE_CHECKING:
    from windward.scenario import Scenario

__all__ = ["SweepTask", "task_id_of", "expand_tasks", "canonical", "RECORD_FORMAT"]

RECORD_FORMAT = 1  # bump when the meaning of a task record changes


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


def canonical(obj: Any) -> str:
    """Compact, key-sorted JSON text of ``obj`` (NaN allowed): the form ids and
    comparisons of parameters use."""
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
    return hashlib.sha256(canonical(payload).encode()).hexdigest()[:16]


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


