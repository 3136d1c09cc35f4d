"""``windward generate``: write a generated warehouse scenario (:mod:`windward.generate`).

``windward generate --vehicles N --targets M [--size Y,Z] [--seed S] --out FILE.yaml``
writes a validated scenario whose header comment is the command that made it (the
same arguments give the same file byte for byte). Bad N, M, size or seed: one line on
stderr, exit 2; an existing file is kept unless ``--force``.
"""

from __future__ import annotations

import shlex

from windward.cli.common import UsageError, check_duration, check_seed, out_file, writing_out

__all__ = ["add_commands", "parse_size"]

_FLAGS = {"n_vehicles": "--vehicles", "n_targets": "--targets", "size_m": "--size",
          "seed": "--seed"}


def parse_size(text: str) -> tuple[float, float]:
    """``--size Y,Z`` in metres."""
    parts = [p.strip() for p in text.split(",")]
    try:
        if len(parts) != 2:
            raise ValueError
        return (float(parts[0]), float(parts[1]))
    except ValueError:
        raise UsageError(f"--size: expected two numbers Y,Z in metres, got {text!r}") from None


def command_line(args) -> str:
    """The canonical ``windward generate`` command of these arguments."""
    words = ["windward", "generate", "--vehicles", str(args.vehicles), "--targets",
             str(args.targets)]
    if args.size is not None:
        words += ["--size", args.size]
    words += ["--seed", str(args.seed)]
    if args.name:
        words += ["--name", args.name]
    if args.duration is not None:
        words += ["--duration", f"{args.duration:g}"]
    words += ["--out", args.out]
    return shlex.join(words)


def cmd_generate(args) -> int:
    from windward.generate import GenerateError, generate_scenario, scenario_yaml
    from windward.io import write_atomic

    check_seed(args.seed)
    check_duration(args.duration)
    size = parse_size(args.size) if args.size is not None else None
    out = out_file(args.out, "generated.yaml")
    if out.exists() and not args.force:
        raise UsageError(f"--out: {out} exists (use --force to overwrite it)")
    try:
        scenario = generate_scenario(args.vehicles, args.targets, size, args.seed)
    except GenerateError as exc:
        raise UsageError(f"{_FLAGS.get(exc.param, exc.param)}: {exc.reason}") from None
    update = {}
    if args.name:
        update["name"] = args.name
    if args.duration is not None:
        update["mission"] = scenario.mission.model_copy(update={"duration_s": args.duration})
    if update:
        scenario = scenario.model_copy(update=update)
    header = (f"{scenario.description}.\nMade by (deterministic: the same command writes the "
              f"same file):\n  {command_line(args)}")
    if out.parent and not out.parent.exists():
        raise UsageError(f"--out: the folder {out.parent} does not exist")
    with writing_out(out):
        write_atomic(out, scenario_yaml(scenario, header))
    print(f"wrote {out}: {scenario.n_vehicles} vehicles, {len(scenario.targets)} targets, "
          f"{scenario.world.bounds.y_max:g} x {scenario.world.bounds.z_max:g} m")
    return 0


def add_commands(sub) -> None:
    """Mount ``generate`` on the sub-command parsers."""
    p = sub.add_parser(
        "generate", help="write a generated warehouse scenario (racks, HVAC draughts, targets)",
        description="Write a valid scenario: a warehouse floor with shelf rows, HVAC outlets "
        "(1-3 N jets) and a vortex as the true field, a biased prior, M targets in free cells "
        "with a minimum spacing and N starts apart. Deterministic in its arguments.",
    )
    p.add_argument("--vehicles", type=int, required=True, metavar="N", help="team size N")
    p.add_argument("--targets", type=int, required=True, metavar="M",
                   help="number of targets M (N <= M)")
    p.add_argument("--size", metavar="Y,Z", default=None,
                   help="floor size in metres (multiples of 0.5, each 8-400); default grows "
                   "with N and M (16 m^2 per target, 60 m^2 per vehicle, 2:1)")
    p.add_argument("--seed", type=int, default=0, help="layout, field and mission seed (0)")
    p.add_argument("--name", default=None, help="scenario name (default generated-nN-mM-sS)")
    p.add_argument("--duration", type=float, default=None,
                   help="mission duration in seconds (default 600)")
    p.add_argument("--out", metavar="FILE.yaml", required=True, help="the file to write")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    p.set_defaults(func=cmd_generate)
