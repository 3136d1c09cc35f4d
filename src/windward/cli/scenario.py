"""``windward validate``, ``schema`` and ``show``: scenarios and figures without a mission.

``show`` draws the paper's Fig. 6(a)(b) (``--what scenario``), Fig. 6 with the
navigation graph (``--what graph``), one planning step, Fig. 5 (``--what plan``,
after flying the first vehicle to its first target), or Fig. 4 (``routing-demo``).
"""

from __future__ import annotations

import json

from windward.cli.common import add_budget, add_set, check_seed, load, out_file, writing_out

__all__ = ["add_commands"]


def _summary_line(s) -> str:
    from windward.geometry import world_grid

    b = s.world.bounds
    g = world_grid(s.world)
    return (
        f"ok: scenario {s.name!r}: {s.n_vehicles} vehicle(s), {len(s.targets)} targets, "
        f"{len(s.world.obstacles)} obstacle(s), "
        f"world {b.y_max - b.y_min:g} x {b.z_max - b.z_min:g} m "
        f"({g.shape[0]} x {g.shape[1]} cells), {len(s.field.components)} field component(s), "
        f"mission {s.mission.duration_s:g} s"
    )


def cmd_validate(args) -> int:
    print(_summary_line(load(args)))
    return 0


def cmd_schema(args) -> int:
    from windward.scenario import scenario_json_schema

    print(json.dumps(scenario_json_schema(), indent=2))
    return 0


def cmd_show(args) -> int:
    from windward.figures import save

    check_seed(args.seed)
    if args.scenario == "routing-demo":
        from windward.figures.routing import routing_demo_figure

        out = out_file(args.out, "routing-demo.png")
        with writing_out(out):
            routing_demo_figure(out)
        print(f"wrote {out}")
        return 0
    s = load(args)
    what = args.what
    out = out_file(args.out, f"{s.name}-{what}.png")
    if what == "scenario":
        from windward.figures.world import scenario_figure

        fig, kw = scenario_figure(s), {}
    elif what == "graph":
        from windward.figures.routing import environment_figure_for

        fig, kw = environment_figure_for(s), {}
    elif what == "plan":
        from windward.figures.planning import planning_step_figure
        from windward.sim.mission import fly_route

        flight = fly_route(s, seed=args.seed, record=True)
        fig, kw = planning_step_figure(s, flight), {"dpi": 110, "tight": False}
    with writing_out(out):
        save(fig, out, **kw)
    print(f"wrote {out}")
    return 0


def add_commands(sub) -> None:
    """Mount ``validate``, ``schema`` and ``show`` on the sub-command parsers."""
    p = sub.add_parser("validate", help="check a scenario file and print a one-line summary",
                       description="Validate SCENARIO (after --set overrides). Exit 0 and a "
                       "summary line, or exit 2 and one line naming the offending field.")
    p.add_argument("scenario", metavar="SCENARIO")
    add_set(p)
    add_budget(p)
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
    add_set(p)
    add_budget(p)
    p.set_defaults(func=cmd_show)


