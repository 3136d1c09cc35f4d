"""The ``windward`` command.

Every sub-command turns bad input into one line on stderr and exit code 2
(never a traceback); library errors keep their messages.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from windward.scenario import ScenarioError

log = logging.getLogger("windward")

EXIT_BAD_INPUT = 2


class UsageError(Exception):
    """Bad command-line input: printed as one line, exit code 2."""


# --------------------------------------------------------------------------- helpers


def _load(args) -> object:
    from windward.scenario import load_scenario

    return load_scenario(args.scenario, getattr(args, "set", None) or ())


def _summary_line(s) -> str:
    b = s.world.bounds
    from windward.world import world_grid

    g = world_grid(s.world)
    return (
        f"ok: scenario {s.name!r}: {s.n_vehicles} vehicle(s), {len(s.targets)} targets, "
        f"{len(s.world.obstacles)} obstacle(s), "
        f"world {b.y_max - b.y_min:g} x {b.z_max - b.z_min:g} m "
        f"({g.shape[0]} x {g.shape[1]} cells), {len(s.field.components)} field component(s), "
        f"mission {s.mission.duration_s:g} s"
    )


def _out_file(path: str | None, default: str) -> Path:
    out = Path(path or default)
    if out.exists() and out.is_dir():
        raise UsageError(f"--out: {out} is a directory; give a file name")
    parent = out.parent if str(out.parent) else Path(".")
    if parent.exists() and not parent.is_dir():
        raise UsageError(f"--out: {parent} is not a directory")
    return out


# --------------------------------------------------------------------------- sub-commands


def cmd_validate(args) -> int:
    s = _load(args)
    print(_summary_line(s))
    return 0


def cmd_schema(args) -> int:
    from windward.scenario import scenario_json_schema

    print(json.dumps(scenario_json_schema(), indent=2))
    return 0


def cmd_show(args) -> int:
    from windward import plots

    if args.scenario == "routing-demo":
        from windward.routing.figures import routing_demo_figure

        out = _out_file(args.out, "routing-demo.png")
        routing_demo_figure(out)
        print(f"wrote {out}")
        return 0
    s = _load(args)
    what = args.what
    out = _out_file(args.out, f"{s.name}-{what}.png")
    if what == "scenario":
        plots.save(plots.scenario_figure(s), out)
    elif what == "graph":
        plots.save(plots.environment_figure_for(s), out)
    elif what == "plan":
        from windward.planning.figures import planning_step_png

        planning_step_png(out, s, seed=args.seed)
    print(f"wrote {out}")
    return 0


def _progress_bar(total: float, unit: str, desc: str):
    """A tqdm bar on a terminal; None (quiet) otherwise."""
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, desc=desc, dynamic_ncols=True, leave=False)


def _parse_seeds(text: str) -> list[int]:
    """'0-9' or '0,3,5' or '4' -> list of seeds."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                a, b = part.split("-", 1)
                lo, hi = int(a), int(b)
                if hi < lo:
                    raise ValueError
                seeds.extend(range(lo, hi + 1))
            else:
                seeds.append(int(part))
    except ValueError:
        raise UsageError(f"--seeds: {text!r} is not a seed list like 0-9 or 0,2,5") from None
    if any(s < 0 for s in seeds) or not seeds:
        raise UsageError(f"--seeds: {text!r}: seeds must be non-negative integers")
    return seeds


def _parse_strategies(text: str) -> list[str]:
    from windward.mission import STRATEGIES

    names = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in names if s not in STRATEGIES]
    if bad or not names:
        raise UsageError(
            f"--strategies: unknown strategy {', '.join(bad) or text!r} "
            f"(choose from {', '.join(STRATEGIES)})"
        )
    return names


def _check_duration(value: float | None) -> None:
    if value is not None and not (value > 0 and value < float("inf")):
        raise UsageError(f"--duration: must be a positive number of seconds, got {value}")


def _check_out_dir(path: Path) -> Path:
    from windward.rundir import RunDirError, check_target_dir

    try:
        return check_target_dir(path)
    except RunDirError as exc:
        raise UsageError(f"--out: {exc}") from None


def cmd_run(args) -> int:
    from windward.mission import STRATEGIES, Mission
    from windward.rundir import default_run_dir

    if args.strategy not in STRATEGIES:
        raise UsageError(f"--strategy: unknown strategy {args.strategy!r} "
                         f"(choose from {', '.join(STRATEGIES)})")
    _check_duration(args.duration)
    s = _load(args)
    seed = s.mission.seed if args.seed is None else args.seed
    out = Path(args.out) if args.out else default_run_dir("runs", s.name, args.strategy, seed)
    _check_out_dir(out)
    duration = args.duration or s.mission.duration_s
    bar = _progress_bar(round(duration), "sim s", f"{s.name}/{args.strategy}")
    last = [0]

    def progress(t: float, total: float) -> None:
        if bar is not None:
            bar.update(int(t) - last[0])
            last[0] = int(t)

    try:
        result = Mission(s, args.strategy, seed).run(duration, progress)
    finally:
        if bar is not None:
            bar.close()
    if bar is not None:
        print("writing figures and replay ...", file=sys.stderr)
    result.save(out, figures=not args.no_figures, replay=not args.no_figures)
    sm = result.summary
    sep = sm["min_vehicle_separation"]
    print(
        f"{s.name}/{args.strategy} seed {seed}: {sm['sim_time_s']:.0f} s simulated in "
        f"{sm['wall_time_s']:.1f} s ({sm['real_time_factor']:.1f}x real time); "
        f"mean target uncertainty {sm['mean_target_uncertainty']:.3f}, "
        f"tracking error {sm['mean_tracking_error']:.3f} m, "
        + (f"min separation {sep:.2f} m, " if sep is not None else "")
        + f"collisions {sm['collisions']}, fallbacks {sm['fallbacks']}, "
        f"routing iterations {sm['routing_iterations']}"
    )
    print(f"wrote {out}")
    return 0


def cmd_compare(args) -> int:
    from windward import experiments

    strategies = _parse_strategies(args.strategies)
    seeds = _parse_seeds(args.seeds)
    _check_duration(args.duration)
    s = _load(args)
    out = Path(args.out or f"compare-{s.name}")
    _check_out_dir(out)
    comp = _run_comparison(s, strategies, seeds, args)
    experiments.write_comparison(comp, out)
    print(comp.markdown())
    print(f"wrote {out}/comparison.png, comparison.md, comparison.json")
    return 0


def _run_comparison(s, strategies, seeds, args):
    from windward import experiments

    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers: must be >= 1, got {args.workers}")
    total = len(strategies) * len(seeds)
    bar = _progress_bar(total, "run", f"{s.name}")

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.update(1)

    try:
        return experiments.compare(s, strategies, seeds, args.duration, args.workers,
                                   progress=progress)
    finally:
        if bar is not None:
            bar.close()


def cmd_paper(args) -> int:
    from windward import experiments
    from windward.scenario import load_scenario

    _check_duration(args.duration)
    if args.seeds < 2:
        raise UsageError("--seeds: need at least 2 seeds for confidence intervals")
    out = Path(args.out or "paper-results")
    _check_out_dir(out)
    seeds = list(range(args.seeds))
    comps = {}
    for name in ("paper", "paper-center3x"):
        s = load_scenario(name, args.set)
        strategies = ["adaptive", "tour", "random"] if name == "paper" else ["adaptive", "tour"]
        comps[name] = _run_comparison(s, strategies, seeds, args)
        experiments.write_comparison(comps[name], out / name)
    res = experiments.paper_report(comps, out)
    for key, value in res.items():
        if "met" in value:
            print(f"{key}: {'met' if value['met'] else 'NOT met'} ({value['target']})")
    print(f"wrote {out}/report.md and paper_results.json")
    return 0


# --------------------------------------------------------------------------- parser


def _add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set", action="append", metavar="KEY=VALUE", default=[],
        help="override a scenario field by its dotted path, value parsed as YAML "
        "(repeatable), e.g. --set mission.duration_s=120 --set planning.disturbance_aware=false",
    )


def _add_batch_options(p: argparse.ArgumentParser, default_out: str) -> None:
    """Options shared by the commands that run many missions."""
    p.add_argument("--duration", type=float, default=None, help="simulated seconds per run")
    p.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    p.add_argument("--out", metavar="DIR", help=f"output directory (default {default_out})")
    _add_set(p)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="windward",
        description=(
            "Multi-vehicle adaptive planning under an online-estimated disturbance force "
            "(Desaraju, Liu, Michael). A team of 2-D quadrotors watches fixed targets while "
            "learning the disturbance; routing, global A* and CL-RRT all adapt to the belief. "
            "SCENARIO is a bundled name (paper, paper-center3x, crossing) or a YAML file."
        ),
        epilog="Run 'windward COMMAND --help' for the options of one command.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("validate", help="check a scenario file and print a one-line summary",
                       description="Validate SCENARIO (after --set overrides). Exit 0 and a "
                       "summary line, or exit 2 and one line naming the offending field.")
    p.add_argument("scenario", metavar="SCENARIO")
    _add_set(p)
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("schema", help="print the JSON Schema of scenario files",
                       description="Print the JSON Schema of scenario files (units in the "
                       "field descriptions).")
    p.set_defaults(func=cmd_schema)

    p = sub.add_parser(
        "show", help="draw a scenario (the paper's Fig. 6), its navigation graph, a planning "
        "step (Fig. 5), or the routing demo (Fig. 4)",
        description="Draw a figure without running a mission. SCENARIO 'routing-demo' draws "
        "the paper's Fig. 4 (routes from the assignment on a grid graph).",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="scenario name or file, or routing-demo")
    p.add_argument("--what", choices=["scenario", "graph", "plan"], default="scenario",
                   help="scenario: true field and its cost map, obstacles, targets, starts "
                   "(Fig. 6(a)(b)); graph: navigation graph and adjacency matrix (Fig. 6(c)(d)); "
                   "plan: one global + CL-RRT planning step (Fig. 5). Default: scenario")
    p.add_argument("--seed", type=int, default=0, help="seed for --what plan (default 0)")
    p.add_argument("--out", metavar="FILE", help="PNG file to write (default NAME-WHAT.png)")
    _add_set(p)
    p.set_defaults(func=cmd_show)

    p = sub.add_parser(
        "run", help="run one mission and write its run directory",
        description="Run a persistent-surveillance mission and write a run directory: the "
        "resolved scenario, summary.json, timeseries.parquet, events.json, figures/ (the "
        "paper's Figs. 6-10) and replay.gif. With no arguments: the bundled 'paper' scenario, "
        "adaptive routing, into a new directory under ./runs/.",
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
    _add_set(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser(
        "compare", help="compare routing strategies over seeds (Fig. 9 with 95 %% bands)",
        description="Run SCENARIO for every strategy and seed (in parallel processes) and "
        "write comparison.png (mean uncertainty over time, 95 %% band per strategy), "
        "comparison.md and comparison.json (summary metrics with 95 %% CIs).",
    )
    p.add_argument("scenario", metavar="SCENARIO")
    p.add_argument("--strategies", default="adaptive,tour,random",
                   help="comma-separated strategies (default adaptive,tour,random)")
    p.add_argument("--seeds", default="0-9", help="seed list, e.g. 0-9 or 0,3,5 (default 0-9)")
    _add_batch_options(p, "compare-SCENARIO")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser(
        "paper", help="reproduce the paper's Sect. 4 experiments and write report.md",
        description="Run paper (adaptive, tour, random) and paper-center3x (adaptive, tour) "
        "over --seeds seeds and write report.md and paper_results.json: the paper's claims "
        "beside ours with 95 %% CIs, plus the comparison figures and tables.",
    )
    p.add_argument("--seeds", type=int, default=10, help="number of seeds, 0..N-1 (default 10)")
    _add_batch_options(p, "paper-results")
    p.set_defaults(func=cmd_paper)

    from windward import cli_sweep

    p = sub.add_parser(
        "sweep", help="parameter sweeps over scenarios, strategies and seeds on Dask",
        description="Run a sweep file (a base scenario, a grid or zip of --set-style "
        "overrides, strategies, seeds) as one Dask task per run: a local cluster by default, "
        "or an existing scheduler with --scheduler. Results land in DIR/results.parquet with "
        "an aggregate figure and table; a sweep started again with the same arguments runs "
        "only the missing tasks. Bundled sweep: center-noise.",
    )
    cli_sweep.configure_parser(p)
    p.set_defaults(func=cli_sweep.run_from_args)

    return parser


def _configure_logging(verbose: bool) -> None:
    """windward's messages at INFO with -v (else WARNING); other libraries' (Dask's
    chatty INFO lines) only from WARNING up, whatever levels they set themselves."""
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    floor = logging.INFO if verbose else logging.WARNING
    handler.addFilter(
        lambda r: r.levelno >= logging.WARNING
        or (r.levelno >= floor and r.name.startswith("windward"))
    )
    root = logging.getLogger()
    root.addHandler(handler)
    root.setLevel(logging.WARNING)
    logging.getLogger("windward").setLevel(floor)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _configure_logging(args.verbose)
    try:
        return int(args.func(args) or 0)
    except (ScenarioError, UsageError) as exc:
        print(f"windward {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"windward {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
