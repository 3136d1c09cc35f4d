"""``windward run``: one mission, its run directory (the paper's Sect. 4 set-up).

The run directory (:mod:`windward.io`) holds the resolved scenario,
``summary.json``, ``timeseries.parquet``, ``events.json``, the paper's Figs. 5-10,
``replay.gif``, ``log.mcap`` (Foxglove) and ``replay.html``; a one-line summary
of the metrics goes to stdout.
"""

from __future__ import annotations

import sys
from pathlib import Path

from windward.cli.common import (
    Progress,
    UsageError,
    add_budget,
    add_set,
    check_duration,
    check_out_dir,
    check_seed,
    load,
)

__all__ = ["add_commands"]


def cmd_run(args) -> int:
    from windward.export.run_dir import OutputWorkers
    from windward.io import default_run_dir
    from windward.routing import STRATEGIES
    from windward.sim.mission import Mission

    if args.strategy not in STRATEGIES:
        raise UsageError(f"--strategy: unknown strategy {args.strategy!r} "
                         f"(choose from {', '.join(STRATEGIES)})")
    check_duration(args.duration)
    check_seed(args.seed)
    # the run directory records the effective scenario: --seed and --duration become
    # overrides, so RUN/scenario.yaml runs the same mission again (and is budget-checked)
    extra = []
    if args.seed is not None:
        extra.append(f"mission.seed={args.seed}")
    if args.duration is not None:
        extra.append(f"mission.duration_s={args.duration!r}")
    s = load(args, tuple(extra))
    seed = s.mission.seed
    out = Path(args.out) if args.out else default_run_dir("runs", s.name, args.strategy, seed)
    check_out_dir(out)
    mission = Mission(s, args.strategy, seed)
    # with cores to spare, the outputs' workers start now (before the progress bar's
    # thread): they import the drawing libraries and draw Fig. 6 while the mission runs
    workers = None if args.no_figures else OutputWorkers.start(mission)
    try:
        return _run_and_save(args, mission, out, workers)
    finally:
        if workers is not None:
            workers.close()


def _run_and_save(args, mission, out: Path, workers) -> int:
    from windward.sim.health import NonFiniteStateError

    s, seed, duration = mission.scenario, mission.seed, mission.scenario.mission.duration_s
    bar = Progress(round(duration), "sim s", f"{s.name}/{args.strategy}")
    last = [0]

    def progress(t: float, total: float) -> None:
        bar.update(int(t) - last[0])
        last[0] = int(t)

    try:
        result = mission.run(duration, progress)
    except NonFiniteStateError as exc:
        return _save_failed(s, args.strategy, seed, out, exc)
    finally:
        shown = bar.enabled
        bar.close()
    result.summary["status"] = "completed"
    if shown:
        print("writing figures and replay ...", file=sys.stderr)
    print(_summary(s.name, args.strategy, seed, result.summary))
    return _save(result, out, not args.no_figures, not args.no_log, workers)


def _save_failed(s, strategy: str, seed: int, out: Path, exc) -> int:
    """A mission stopped on a non-finite state: a run directory holding the scenario and a
    ``summary.json`` marked ``"status": "failed"`` with the reason; one line; exit 1."""
    import json

    from windward import io

    summary = {"status": "failed", "reason": str(exc), "failed_at_s": exc.t,
               "scenario": s.name, "strategy": strategy, "seed": seed}
    try:
        with io.atomic_run_dir(out) as tmp:
            io.write_atomic(tmp / "scenario.yaml", s.to_yaml())
            io.write_json(tmp / "summary.json", summary)
        where = f"run directory {out} marked failed"
    except (OSError, io.RunDirError) as write_exc:
        kept = io.rescue_json(summary, "windward-failed-summary")
        if kept is None:
            print(json.dumps(io.to_jsonable(summary)))
        where = (f"{out} could not be written ({write_exc}); the failure record is "
                 + (f"in {kept}" if kept is not None else "printed on stdout"))
    print(f"windward run: error: {exc}; {where}", file=sys.stderr)
    return 1


def _save(result, out: Path, figures: bool, log: bool, workers=None) -> int:
    """Write the run directory (with the started ``workers``, if any); if that fails,
    never lose the finished result: one line naming the path and the error, exit 1, and
    where the directory could not be made the summary written elsewhere (named) or
    printed; where only an output failed, the records are in the directory."""
    import json

    from windward.export.run_dir import OutputsError, write_run_dir
    from windward.io import RunDirError, rescue_json, to_jsonable

    try:
        write_run_dir(result, out, figures=figures, replay=figures, log=log, workers=workers)
    except OutputsError as exc:  # the records are written: say which output failed
        print(f"windward run: error: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # noqa: BLE001 - whatever broke the save, keep the finished result
        if isinstance(exc, OSError) and exc.strerror:
            reason = f"{exc.strerror} ({exc.filename or out})"
        elif isinstance(exc, RunDirError):
            reason = str(exc)
        else:  # a figure or an export failed: the numbers are still kept below
            reason = f"{type(exc).__name__}: {exc}"
        kept = rescue_json(result.summary, "windward-summary")
        where = (f"the summary was saved to {kept}" if kept is not None
                 else "the summary is printed on stdout")
        if kept is None:
            print(json.dumps(to_jsonable(result.summary)))
        print(f"windward run: error: cannot write the run directory {out}: {reason}; {where}",
              file=sys.stderr)
        return 1
    print(f"wrote {out}")
    return 0


def _summary(name: str, strategy: str, seed: int, sm) -> str:
    sep = sm["min_vehicle_separation"]
    return (
        f"{name}/{strategy} seed {seed}: {sm['sim_time_s']:.0f} s simulated in "
        f"{sm['wall_time_s']:.1f} s ({sm['real_time_factor']:.1f}x real time); "
        f"mean target uncertainty {sm['mean_target_uncertainty']:.3f}, "
        f"tracking error {sm['mean_tracking_error']:.3f} m, "
        + (f"min separation {sep:.2f} m, " if sep is not None else "")
        + f"collisions {sm['collisions']}, fallbacks {sm['fallbacks']}, "
        f"routing iterations {sm['routing_iterations']}"
    )


def add_commands(sub) -> None:
    """Mount ``run`` on the sub-command parsers."""
    p = sub.add_parser(
        "run", help="run one mission and write its run directory",
        description="Run a persistent-surveillance mission and write a run directory: the "
        "resolved scenario, summary.json, timeseries.parquet, events.json, figures/ (the "
        "paper's Figs. 5-10), replay.gif, log.mcap (Foxglove) and replay.html. With no "
        "arguments: the bundled 'paper' scenario, adaptive routing, into a new directory "
        "under ./runs/.",
    )
    p.add_argument("scenario", metavar="SCENARIO", nargs="?", default="paper",
                   help="bundled name or YAML file (default: paper)")
    p.add_argument("--strategy", default="adaptive",
                   help="routing goal selection: adaptive, tour or random (default adaptive)")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of every random stream (default: the scenario's mission.seed)")
    p.add_argument("--duration", type=float, default=None,
                   help="simulated seconds (default: the scenario's mission.duration_s)")
    p.add_argument("--out", metavar="DIR",
                   help="the run directory itself (must not exist or be empty)")
    p.add_argument("--no-figures", action="store_true", help="skip figures and the replay")
    p.add_argument("--no-log", action="store_true",
                   help="skip log.mcap (Foxglove) and replay.html")
    add_set(p)
    add_budget(p)
    p.set_defaults(func=cmd_run)
