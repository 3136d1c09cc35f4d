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
    add_set,
    check_duration,
    check_out_dir,
    check_seed,
    load,
)

__all__ = ["add_commands"]


def cmd_run(args) -> int:
    from windward.io import default_run_dir
    from windward.routing import STRATEGIES
    from windward.sim.mission import Mission

    if args.strategy not in STRATEGIES:
        raise UsageError(f"--strategy: unknown strategy {args.strategy!r} "
                         f"(choose from {', '.join(STRATEGIES)})")
    check_duration(args.duration)
    check_seed(args.seed)
    s = load(args)
    seed = s.mission.seed if args.seed is None else args.seed
    out = Path(args.out) if args.out else default_run_dir("runs", s.name, args.strategy, seed)
    check_out_dir(out)
    duration = args.duration or s.mission.duration_s
    bar = Progress(round(duration), "sim s", f"{s.name}/{args.strategy}")
    last = [0]

    def progress(t: float, total: float) -> None:
        bar.update(int(t) - last[0])
        last[0] = int(t)

    try:
        result = Mission(s, args.strategy, seed).run(duration, progress)
    finally:
        shown = bar.enabled
        bar.close()
    if shown:
        print("writing figures and replay ...", file=sys.stderr)
    result.save(out, figures=not args.no_figures, replay=not args.no_figures,
                log=not args.no_log)
    print(_summary(s.name, args.strategy, seed, result.summary))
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
        "paper's Figs. 6-10), replay.gif, log.mcap (Foxglove) and replay.html. With no "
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
    p.set_defaults(func=cmd_run)
