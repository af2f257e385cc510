"""``auvjax estimate --box L W H --mass M [--thrusters FILE] [overrides] [--out vehicle.toml]``

Writes a complete vehicle file from a hull box and a mass (``auvjax.hull``: strip-theory added
mass, drag areas and centres of pressure, rotational drag, a uniform-box rigid body), with an
end-of-line comment on each number saying how it was obtained. Without ``--out`` the TOML goes
to stdout.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import tomllib

from auvjax.commands import arguments, outputs

HELP = "estimate a vehicle file from a hull box and a mass (strip theory, drag tables)"

_EPILOG = """\
All positions given here (--cg, --cb, --fore-cp-z, thruster positions in --thrusters) are box
coordinates: origin at the box centre, x forward, y starboard, z down [m]. The file written
has them relative to the CG, as vehicle files define them. Defaults are the seed's choices
(shared/reference/model.md): surge Ca F = 2.0, Cd 1.07, fore-plane centre of pressure 1 in
above the centre, CG at the centre, CB 2 cm above it, B = m g, the AUViking thrusters.

example: auvjax estimate --box 0.5969 0.4445 0.14605 --mass 32 --out vehicle.toml
"""


def _ca(text: str) -> float | None:
    if text.strip().lower() == "table":
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'table', got {text!r}") from None


def register(sub) -> None:
    p = sub.add_parser(
        "estimate",
        help=HELP,
        description=HELP + ".",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    # bad arguments fail with one line, like other errors
    p.error = arguments.one_line_error(p.prog)
    _add_box_arguments(p)
    _add_coefficient_arguments(p)
    _add_body_arguments(p)
    arguments.add_set_argument(p)
    p.set_defaults(func=run)


def _add_box_arguments(p: argparse.ArgumentParser) -> None:
    """The box, the mass, the thrusters and the file: what every estimate names."""
    p.add_argument(
        "--box",
        nargs=3,
        type=float,
        required=True,
        metavar=("L", "W", "H"),
        help="hull box length (x), width (y), height (z) [m]",
    )
    p.add_argument("--mass", type=float, required=True, metavar="M", help="vehicle mass [kg]")
    p.add_argument(
        "--thrusters",
        metavar="FILE",
        help="TOML file of [[thrusters]] tables in the vehicle-file format "
        "(default: the AUViking thrusters)",
    )
    p.add_argument("--out", metavar="FILE", help="vehicle TOML to write (default: stdout)")
    p.add_argument("--name", default="estimate", help="vehicle name (default: estimate)")


def _add_coefficient_arguments(p: argparse.ArgumentParser) -> None:
    """The fluid and the hydrodynamic choices (defaults: the seed's)."""
    p.add_argument(
        "--rho", type=float, default=1000.0, help="water density [kg/m^3] (default 1000)"
    )
    p.add_argument("--g", type=float, default=9.81, help="gravity [m/s^2] (default 9.81)")
    p.add_argument(
        "--ca-surge",
        type=_ca,
        default=2.0,
        metavar="CA|table",
        help="2D added-mass coefficient of the surge section (X_udot and N_rdot's "
        "surge strips): default 2.0 (the seed's chart); 'table' interpolates "
        "model.md's table (1.938 for AUViking)",
    )
    p.add_argument(
        "--cd",
        nargs="+",
        type=float,
        metavar="CD",
        help="translational drag coefficient: one for all axes or three (default 1.07, a cube)",
    )
    p.add_argument(
        "--fore-cp-z",
        type=float,
        default=-0.0254,
        metavar="Z",
        help="z of the fore-plane centre of pressure, box coordinates, z down [m] "
        "(default -0.0254: 1 in above the centre; the seed's variant -0.0508)",
    )


def _add_body_arguments(p: argparse.ArgumentParser) -> None:
    """Measured rigid-body values that replace the box's estimates."""
    arguments.add_point_argument(
        p, "--cg", "measured CG, box coordinates [m] (default: the box centre)")
    arguments.add_point_argument(
        p, "--cb", "centre of buoyancy, box coordinates [m] (default 0 0 -0.02)")
    p.add_argument(
        "--inertia",
        nargs="+",
        type=float,
        metavar="I",
        help="measured inertia about the CG [kg m^2]: Ixx Iyy Izz, or 9 numbers "
        "(row-major 3x3) (default: the uniform box)",
    )
    p.add_argument(
        "--buoyancy", type=float, metavar="B", help="buoyancy [N] (default m g: neutral)"
    )


def _command_line(args: argparse.Namespace) -> str:
    """The command as a canonical, re-runnable line (for the file's header)."""
    words = ["auvjax", "estimate", "--box", *(f"{x:g}" for x in args.box)]
    words += ["--mass", f"{args.mass:g}"]
    if args.thrusters:
        words += ["--thrusters", args.thrusters]
    for flag, value, default in (
        ("--name", args.name, "estimate"),
        ("--rho", args.rho, 1000.0),
        ("--g", args.g, 9.81),
        ("--fore-cp-z", args.fore_cp_z, -0.0254),
        ("--buoyancy", args.buoyancy, None),
    ):
        if value != default:
            words += [flag, value if isinstance(value, str) else f"{value:g}"]
    if args.ca_surge != 2.0:
        words += ["--ca-surge", "table" if args.ca_surge is None else f"{args.ca_surge:g}"]
    for flag, values in (
        ("--cd", args.cd),
        ("--cg", args.cg),
        ("--cb", args.cb),
        ("--inertia", args.inertia),
    ):
        if values:
            words += [flag, *(f"{x:g}" for x in values)]
    for item in args.set:
        words += ["--set", item]
    if args.out:
        words += ["--out", args.out]
    return shlex.join(words)


def run(args: argparse.Namespace) -> int:
    from auvjax.hull import HullError
    from auvjax.io import atomic_write_text
    from auvjax.vehicle_file import dump_vehicle, load_thrusters, parse_vehicle

    if args.cd is not None and len(args.cd) not in (1, 3):
        raise HullError(f"--cd: expected 1 or 3 numbers, got {len(args.cd)}")
    if args.inertia is not None and len(args.inertia) not in (3, 9):
        n = len(args.inertia)
        raise HullError(f"--inertia: expected 3 numbers (Ixx Iyy Izz) or 9, got {n}")
    outputs.check_outputs([("--out", args.out)], inputs=[("the --thrusters file", args.thrusters)])
    thrusters = load_thrusters(args.thrusters) if args.thrusters else None
    vehicle, comments = _estimate(args, thrusters)
    if args.set:
        vehicle = _apply_set(vehicle, comments, args.set)

    text = dump_vehicle(vehicle, comments=comments, header=_header(args))
    target = args.out or "<stdout>"
    parse_vehicle(tomllib.loads(text), target)  # the file must load (same rules as simulate)
    if args.out:
        atomic_write_text(args.out, text)
        print(f"wrote {args.out} (vehicle {vehicle.name!r}, {vehicle.n_thrusters} thrusters)")
    else:
        try:
            sys.stdout.write(text)
            sys.stdout.flush()
        except BrokenPipeError:  # `auvjax estimate ... | head`: the reader left, not an error
            sys.stdout = None
    return 0


def _estimate(args: argparse.Namespace, thrusters):
    """The estimated vehicle and its provenance notes (to become the file's comments)."""
    from auvjax.hull import HullError, estimate_vehicle

    try:
        est = estimate_vehicle(
            args.box,
            args.mass,
            name=args.name,
            rho=args.rho,
            g=args.g,
            ca_surge=args.ca_surge,
            cd=1.07 if args.cd is None else args.cd,
            fore_cp_z=args.fore_cp_z,
            cg=args.cg,
            cb=args.cb,
            inertia=args.inertia,
            buoyancy=args.buoyancy,
            thrusters=thrusters,
            thrusters_source=f"from {args.thrusters}" if args.thrusters else None,
        )
    except HullError as exc:  # name the option: "dimensions (L W H): ..." -> "--box: ..."
        raise HullError(_option_message(str(exc))) from None
    return est.vehicle, dict(est.provenance)


def _apply_set(vehicle, comments: dict[str, str], assignments: list[str]):
    """``vehicle`` with the --set values; each one noted in ``comments`` (updated in place)."""
    values = arguments.parse_assignments(vehicle, assignments)
    vehicle = arguments.apply_overrides(vehicle, values)
    for path, value in values.items():
        key = path.split("[", 1)[0]
        note = f"{path} = {value:g} set by --set"
        comments[key] = f"{comments[key]}; {note}" if comments.get(key) else note
    return vehicle


def _header(args: argparse.Namespace) -> str:
    """The file's opening comment: the command that made it, the method, the thrusters."""
    from auvjax import __version__

    if args.thrusters:
        origin = f"Thrusters: from {args.thrusters}."
    else:
        origin = (
            "Thrusters: the AUViking thrusters (auvjax/data/auviking.toml), since no "
            "--thrusters file was given; replace them for another vehicle."
        )
    return "\n".join(
        [
            f"Vehicle estimated from a hull box by auvjax estimate (auvjax {__version__}):",
            f"  {_command_line(args)}",
            "Hull coefficients: strip theory and the 2D drag tables of shared/reference/model.md",
            "(seed eqs. 12-15); each comment says how its number was obtained.",
            "SI units, body axes at the CG (x fwd, y stbd, z down); positions from the CG.",
            origin,
        ]
    )


_OPTIONS = {
    "dimensions (L W H)": "--box",
    "mass": "--mass",
    "rho": "--rho",
    "g": "--g",
    "ca_surge": "--ca-surge",
    "cd": "--cd",
    "fore_cp_z": "--fore-cp-z",
    "cg": "--cg",
    "cb": "--cb",
    "inertia": "--inertia",
    "buoyancy": "--buoyancy",
    "thrusters": "--thrusters",
}


def _option_message(message: str) -> str:
    for name, flag in _OPTIONS.items():
        if message.startswith(name + ":"):
            return flag + message[len(name) :]
    return message
