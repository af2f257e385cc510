"""``auvjax import-vehicle FILE --format fossen --out vehicle.toml [--thrusters FILE]``

Turns a Fossen-form parameter set (the JSON ``auvjax export --format fossen`` writes, e.g. a
paper's numbers typed into it) into a vehicle file that ``simulate`` and ``fit`` take, every
approximation stated in the file's comments (:mod:`auvjax.export.importer`).
"""

from __future__ import annotations

import argparse

from auvjax.commands import arguments, outputs

HELP = "turn a Fossen-form parameter set (JSON) into an auvjax vehicle file"

_EPILOG = """\
The thrusters are copies of --thrusters (a [[thrusters]] file; default the shipped T200,
auvjax/data/thrusters/t200.toml) at the set's positions and directions. Linear damping goes
into the optional drag.linear keys where this auvjax has them, else it is folded into the
quadratic terms over 0..--fold-speed.

example: auvjax import-vehicle docs/bluerov2/von_benzon_2022.json --format fossen --out vb.toml
"""


def register(sub) -> None:
    p = arguments.command_parser(sub, "import-vehicle", HELP, _EPILOG)
    p.add_argument("file", metavar="FILE", help="the parameter set (JSON)")
    arguments.add_format_and_out(p, "fossen (the only input format)", "vehicle TOML to write")
    p.add_argument("--thrusters", metavar="FILE",
                   help="the thruster every thruster copies: a [[thrusters]] file (its first "
                   "table; default the shipped T200)")
    arguments.add_point_argument(p, "--box", "hull box [m] (default: the set's dimensions)",
                                 names=("L", "W", "H"))
    p.add_argument("--fold-speed", type=float, default=1.0, metavar="U",
                   help="range 0..U [m/s] of the least-squares fold of linear damping into "
                   "quadratic, where this auvjax has no linear damping (default 1)")
    p.add_argument("--name", help="vehicle name (default: the set's)")
    p.set_defaults(func=run)


def _template(path: str | None):
    from importlib import resources

    from auvjax.vehicle_file import load_thrusters

    if path:
        return load_thrusters(path)[0], path
    shipped = resources.files("auvjax") / "data" / "thrusters" / "t200.toml"
    return load_thrusters(str(shipped))[0], "the shipped T200 (auvjax/data/thrusters/t200.toml)"


def _thruster_notes(ff, template, source: str) -> dict:
    """Per thruster: the set's curve at full command against the template's bollard."""
    from auvjax.export import thrust

    supply = next((t.supply for t in ff.thrusters if t.supply), None)
    supply = supply or (16.0 if template.has_esc else 12.0)
    mine = thrust.thrust_curve(template, ff.rho, supply, inflow=(0.0,))
    notes = {}
    for t in ff.thrusters:
        notes[f"thrusters.{t.name}.name"] = (
            f"{source} at the set's position and direction; the set's curve gives "
            f"{t.curve[-1, 1]:.4g} N at its largest command ({t.curve[-1, 0]:g} {t.command}) "
            f"and {t.curve[0, 1]:.4g} N at its smallest, this thruster {mine.thrust[-1]:.4g} "
            f"and {mine.thrust[0]:.4g} N at {mine.command[-1]:g} / {mine.command[0]:g} "
            f"{mine.unit} on {supply:g} V")
    return notes


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import tomllib

    from auvjax import __version__
    from auvjax.errors import UserError
    from auvjax.export import fossen, importer
    from auvjax.io import atomic_write_text
    from auvjax.vehicle_file import dump_vehicle, parse_vehicle

    if str(args.format).strip().lower() != "fossen":
        raise UserError(f"--format: unknown format {args.format!r} (import-vehicle reads fossen)")
    if not args.fold_speed > 0:
        raise UserError(f"--fold-speed: must be > 0, got {args.fold_speed:g}")
    if args.box is not None and not all(x > 0 for x in args.box):
        raise UserError(f"--box: every size must be > 0, got {args.box}")
    outputs.check_outputs([("--out", args.out)],
                          inputs=[("the parameter set", args.file),
                                 ("the --thrusters file", args.thrusters)])
    ff = fossen.load_fossen(args.file)
    template, source = _template(args.thrusters)
    vehicle, notes = importer.vehicle_from_fossen(ff, template, args.box, args.fold_speed)
    if args.name:
        vehicle = dataclasses.replace(vehicle, name=args.name)
    notes.update(_thruster_notes(ff, template, source))
    header = "\n".join([
        f"Vehicle imported from a Fossen-form set by auvjax import-vehicle (auvjax {__version__}):",
        f"  auvjax import-vehicle {args.file} --format fossen --out {args.out}",
        "Each comment says how its number was obtained (auvjax.export.importer); SI units, body",
        "axes at the CG (x fwd, y stbd, z down).",
        *[f"Approximation: {v}" for k, v in notes.items() if k.startswith("drag.") and
          ("folded" in k or "dropped" in k)],
    ])
    text = dump_vehicle(vehicle, comments=notes, header=header)
    parse_vehicle(tomllib.loads(text), args.out)  # the file must load (same rules as simulate)
    atomic_write_text(args.out, text)
    print(f"wrote {args.out} (vehicle {vehicle.name!r}, {vehicle.n_thrusters} thrusters)")
    for k, v in notes.items():
        if "folded" in k or "dropped" in k:
            print(f"  approximation: {v}")
    return 0
