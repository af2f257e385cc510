"""``auvjax export VEHICLE --format fossen|gazebo|stonefish --out FILE [--report FILE]``

Writes the vehicle in another tool's form (:mod:`auvjax.export`) and, next to it, a report of
what the form keeps and loses (``FILE`` with the suffix ``.report.json`` unless ``--report``
names another), and prints its summary: where the Fossen-form equivalent of the drag differs
most from auvjax's.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from auvjax.commands import arguments, outputs

HELP = "export a vehicle as a Fossen-form set (JSON), a Gazebo URDF or a Stonefish scenario"
FORMATS = ("fossen", "gazebo", "stonefish")

_EPILOG = """\
formats:
  fossen     JSON: M_RB, M_A, D_linear, D_quadratic (6 x 6), W, B, r_g, r_b, thrusters
             (position, direction, curve [command, thrust N], thrust_map over inflow);
             Fossen (2021), Handbook of Marine Craft Hydrodynamics and Motion Control
  gazebo     URDF with the UUV Simulator / DAVE plugin fields (uuv_gazebo_plugins)
  stonefish  Stonefish scenario XML: the hull, its buoyancy and the thrusters

example: auvjax export auviking --format fossen --out auviking.json
"""


def register(sub) -> None:
    p = arguments.command_parser(sub, "export", HELP, _EPILOG)
    arguments.add_vehicle_argument(p)
    arguments.add_format_and_out(p, "fossen | gazebo | stonefish", "the file to write")
    p.add_argument("--report", metavar="FILE",
                   help="the report (JSON) of what the export keeps and loses "
                   "(default: FILE with the suffix .report.json)")
    arguments.add_point_argument(p, "--origin", "the point the matrices are about, from the CG "
                                 "in body axes [m] (default: the CG)")
    p.add_argument("--supply", type=float, metavar="V",
                   help="supply voltage of the thrust curves [V] (default: the vehicle file's "
                   "supply, else 16 V for ESC thrusters, 12 V for voltage-driven ones)")
    p.add_argument("--speed-range", metavar="AXIS=LO:HI,...",
                   help="velocity ranges [m/s] over which the drag's centre-of-pressure "
                   "moments are fitted by least squares (default u=0:1,v=-1:1,w=-1:1: "
                   "surge forward only)")
    arguments.add_set_argument(p)
    p.set_defaults(func=run)


def _check_args(args) -> tuple[str, dict]:
    from auvjax.errors import UserError
    from auvjax.export import damping

    fmt = str(args.format).strip().lower()
    if fmt not in FORMATS:
        raise UserError(f"--format: unknown format {args.format!r} (one of "
                        f"{', '.join(FORMATS)})")
    if args.supply is not None and not args.supply > 0:
        raise UserError(f"--supply: must be > 0 V, got {args.supply:g}")
    try:
        ranges = damping.parse_ranges(args.speed_range)
    except ValueError as exc:
        raise UserError(f"--speed-range: {exc}") from None
    return fmt, ranges


def default_report(out: str) -> str:
    """``auviking.json`` -> ``auviking.report.json`` (beside the export)."""
    p = Path(out)
    return str(p.with_name(p.stem + ".report.json"))


def _text(fmt: str, vehicle, ff, header: str) -> tuple[str, list[str]]:
    """The exported text and what the format loses besides the Fossen form's own losses."""
    from auvjax.export import fossen, gazebo, stonefish

    if fmt == "fossen":
        return fossen.to_json(ff, {"generated_by": header}), []
    if fmt == "gazebo":
        return gazebo.to_urdf(ff, header), gazebo.losses(ff)
    centre = stonefish.box_centre(ff, vehicle.drag.cp_pos, vehicle.drag.cp_neg)
    return stonefish.to_stonefish(ff, vehicle.drag.cd, centre, header), stonefish.losses(ff)


def run(args: argparse.Namespace) -> int:
    from auvjax import __version__
    from auvjax.export import fossen, report
    from auvjax.io import atomic_write_text

    fmt, ranges = _check_args(args)
    vehicle = arguments.load_vehicle_with_overrides(args.vehicle, args.set)
    report_path = args.report or default_report(args.out)
    outputs.check_outputs([("--out", args.out), ("--report", report_path)],
                          inputs=[("the vehicle file", outputs.vehicle_input(args.vehicle))])
    ff, eq = fossen.fossen_form(vehicle, origin=args.origin, supply=args.supply, ranges=ranges)
    header = (f"auvjax {__version__}: auvjax export of {args.vehicle} ({fmt} format); SI units; "
              f"{fossen.REFERENCE}")
    text, losses = _text(fmt, vehicle, ff, header)
    rep = report.build_report(ff, eq, fmt, losses, args.out)
    atomic_write_text(args.out, text)
    atomic_write_text(report_path, json.dumps(rep, indent=1) + "\n")
    print("\n".join(report.summary_lines(rep)))
    print(f"wrote {args.out} and {report_path}")
    return 0
