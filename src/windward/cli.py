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
        f"{len(s.world.obstacles)} obstacle(s), world {b.y_max - b.y_min:g} x {b.z_max - b.z_min:g} m "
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
        plots.save(plots.navigation_figure(s), out)
    elif what == "plan":
        from windward.planning.figures import planning_step_figure

        planning_step_figure(s, out, seed=args.seed)
    print(f"wrote {out}")
    return 0


# --------------------------------------------------------------------------- parser


def _add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set", action="append", metavar="KEY=VALUE", default=[],
        help="override a scenario field by its dotted path, value parsed as YAML "
        "(repeatable), e.g. --set mission.duration_s=120 --set planning.disturbance_aware=false",
    )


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

    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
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
