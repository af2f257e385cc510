"""Command-line arguments shared by the CLI commands, and the checks they get before any compute.

The parsers of the commands that run a scenario (:func:`scenario_parser`,
:func:`add_run_arguments`); ``--set`` values checked against the vehicle-file rules
(:func:`load_vehicle_with_overrides`); the scenario's times and voltages
(:func:`scenario_with_overrides`); ``--dt auto`` picks its step here (:func:`choose_step`) and
the run's size is checked at it (:func:`check_run`, with :mod:`auvjax.commands.budget`'s
estimates); the ``NAME=VALUE`` lists of other options are read by :func:`assignments`. Output
paths are :mod:`auvjax.commands.outputs`' job.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

from auvjax.commands import budget
from auvjax.errors import UserError
from auvjax.fields import check_values, expand_paths, set_values
from auvjax.textparse import NotANumber, NotFinite, assignment, finite_number
from auvjax.vehicle import Vehicle, VehicleError
from auvjax.vehicle_file import load_vehicle

__all__ = [
    "add_vehicle_argument",
    "one_line_error",
    "command_parser",
    "positive",
    "seed_argument",
    "step_argument",
    "add_tol_argument",
    "add_time_arguments",
    "add_set_argument",
    "parse_assignments",
    "assignments",
    "bias_channels",
    "load_vehicle_with_overrides",
    "apply_overrides",
    "scenario_with_overrides",
    "scenario_source",
    "choose_step",
    "check_run",
    "scenario_parser",
    "add_run_arguments",
    "add_point_argument",
    "add_format_and_out",
    "warn",
    "VOLTAGE_WARNING_V",
    "CURRENT_WARNING_A",
]

# Plausibility: warned about on stderr, not refused (AUViking's thrusters run at 12 V, ~14 A).
VOLTAGE_WARNING_V = 60.0
CURRENT_WARNING_A = 100.0


def one_line_error(prog: str):
    """An ``ArgumentParser.error`` that fails with one line (and exit status 2), like every
    other bad input."""
    def error(message: str):
        print(f"{prog}: error: {message} (see {prog} --help)", file=sys.stderr)
        sys.exit(2)

    return error


def command_parser(sub, name: str, help_text: str, epilog: str) -> argparse.ArgumentParser:
    """A subcommand's parser: description, a verbatim epilog and one-line errors."""
    p = sub.add_parser(name, help=help_text, description=help_text + ".", epilog=epilog,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.error = one_line_error(p.prog)
    return p


def add_vehicle_argument(p: argparse.ArgumentParser, optional: bool = False) -> None:
    kw = dict(nargs="?", default="auviking") if optional else {}
    p.add_argument(
        "vehicle",
        metavar="VEHICLE",
        help="vehicle TOML file, or a builtin name: auviking, auviking-calibrated, t200-box, "
        "bluerov2-heavy"
        + (" (default: auviking)" if optional else ""),
        **kw,
    )


def positive(text: str) -> float:
    """A positive finite number (an argparse ``type``)."""
    try:
        value = finite_number(text)
    except NotANumber:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    except NotFinite:
        value = math.nan
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def seed_argument(text: str) -> int:
    """A random seed: a whole number >= 0 (numpy's generators refuse negative ones)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def step_argument(text: str):
    """``--dt``: ``auto`` or a positive step [s]."""
    if text.strip().lower() == "auto":
        return "auto"
    return positive(text)


def add_tol_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--tol", metavar="POS[,ANG]",
        help="accuracy target of --dt auto: largest error of the CG's position [m] and of the "
        "angles [rad] over the run (default 1e-3,1e-4)")


def add_time_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--duration", type=positive, help="override the scenario's duration [s]")
    p.add_argument(
        "--dt", type=step_argument,
        help="the step [s], or auto: the largest that meets --tol on this run, printed and "
        "written to the output (default: the scenario file's dt if it has one, else auto)")
    add_tol_argument(p)
    p.add_argument(
        "--output-dt", type=positive, help="override the output interval [s] (default 0.01)"
    )


def scenario_parser(sub, name: str, help_text: str,
                    scenario_help: str = "builtin dive | surge | turn, or a scenario TOML file "
                    "(default: surge)") -> argparse.ArgumentParser:
    """The parser of a command that runs a scenario on a vehicle: VEHICLE (default auviking)
    and ``--scenario`` (default surge)."""
    p = sub.add_parser(name, help=help_text, description=help_text + ".")
    add_vehicle_argument(p, optional=True)
    p.add_argument("--scenario", default="surge", help=scenario_help)
    return p


def add_run_arguments(p: argparse.ArgumentParser, float32: bool = False) -> None:
    """What every simulating command takes: the times, ``--set``, optionally ``--float32``,
    and ``--yes``."""
    add_time_arguments(p)
    add_set_argument(p)
    if float32:
        p.add_argument("--float32", action="store_true",
                       help="integrate in float32 (default float64)")
    budget.add_yes_argument(p)


def add_point_argument(p: argparse.ArgumentParser, flag: str, help_text: str,
                       names: tuple[str, str, str] = ("X", "Y", "Z")) -> None:
    """An option of three numbers (a point, or a box's L W H)."""
    p.add_argument(flag, nargs=3, type=float, metavar=names, help=help_text)


def add_format_and_out(p: argparse.ArgumentParser, formats: str, out_help: str) -> None:
    """The required ``--format`` and ``--out FILE`` of a converting command."""
    p.add_argument("--format", required=True, help=formats)
    p.add_argument("--out", required=True, metavar="FILE", help=out_help)


def add_set_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="override a vehicle field, e.g. --set 'drag.cp_pos[0][2]=-0.0508' "
        "(repeatable; a glob like thrusters.*.gamma sets every match)",
    )


def parse_assignments(vehicle: Vehicle, items: Sequence[str]) -> dict[str, float]:
    """``["drag.cd[0]=1.2", "thrusters.*.gamma=0.8"]`` -> {scalar path: value}."""
    out: dict[str, float] = {}
    for item in items:
        path, text = assignment(item, "--set", "PATH=VALUE", VehicleError)
        try:
            value = finite_number(text)
        except NotANumber as exc:
            raise VehicleError(f"--set {item!r}: {exc}") from None
        except NotFinite:
            raise VehicleError(f"--set {item!r}: value must be finite") from None
        if not path.strip():
            raise VehicleError(f"--set {item!r}: no field before '='")
        try:
            paths = expand_paths(vehicle, path)
        except VehicleError as exc:
            raise VehicleError(f"--set {item!r}: {exc}") from None
        for p in paths:
            out[p] = value
    return out


def assignments(items, what: str, parse):
    """["a=1", "b=2,c=3"] -> {"a": parse("1"), ...} (``--bound`` values are not split at
    commas); a part without '=' or one ``parse`` refuses is a UserError naming ``--what``."""
    out = {}
    for item in items:
        for part in item.split(",") if what != "bound" else [item]:
            part = part.strip()
            if not part:
                continue
            key, text = assignment(part, f"--{what}", "NAME=VALUE", UserError)
            try:
                out[key.strip()] = parse(text.strip())
            except ValueError as exc:
                raise UserError(f"--{what} {part!r}: {exc}") from None
    return out


def bias_channels(text: str) -> tuple:
    """--bias as channel names (checked: unknown names are a UserError naming the option)."""
    from identification.settings import FitSetupError, expand_bias

    try:
        return expand_bias(text.split(","))
    except FitSetupError as exc:
        raise UserError(f"--bias: {exc}") from None


def load_vehicle_with_overrides(name: str, overrides: Sequence[str] = ()) -> Vehicle:
    """The vehicle file (or builtin) with ``--set`` applied, checked by the same rules as the
    file (:func:`auvjax.fields.check_values`: signs, finite values, a positive definite
    inertia, non-zero thruster directions)."""
    vehicle = load_vehicle(name)
    if overrides:
        vehicle = apply_overrides(vehicle, parse_assignments(vehicle, overrides))
    return vehicle


def apply_overrides(vehicle: Vehicle, values, where: str = "--set") -> Vehicle:
    """``set_values`` after checking the values against the vehicle-file rules."""
    check_values(vehicle, values, where)
    return set_values(vehicle, values)


def warn(message: str) -> None:
    """A one-line warning on stderr (``auvjax: warning: ...``)."""
    print(f"auvjax: warning: {message}", file=sys.stderr, flush=True)


def scenario_with_overrides(args: argparse.Namespace, vehicle: Vehicle):
    """The ``--scenario`` with ``--duration``, ``--dt`` and ``--output-dt`` applied, its times
    checked (naming the file and the options) and implausible voltages warned about."""
    import dataclasses

    from auvjax.scenarios import get_scenario

    fixed = args.dt if isinstance(args.dt, float) else None
    scenario = get_scenario(args.scenario, vehicle).with_times(
        args.duration, fixed, args.output_dt
    )
    if args.dt == "auto":
        scenario = dataclasses.replace(scenario, dt_given=False)
    if not scenario.dt_given:  # the largest step auto may take, for the checks; chosen later
        from auvjax.stepsize import ladder

        # the output grid first (an output_dt of 1e308 s is no interval to divide)
        dataclasses.replace(scenario, dt=scenario.output_dt).check_times(scenario_source(args))
        scenario = dataclasses.replace(scenario, dt=ladder(scenario.output_dt)[0])
    scenario.check_times(scenario_source(args))
    for message in scenario.warnings(scenario_source(args, times=False), VOLTAGE_WARNING_V):
        warn(message)
    return scenario


def scenario_source(args: argparse.Namespace, times: bool = True) -> str:
    """How error messages name the scenario: the file or builtin, and the options applied."""
    from auvjax.scenarios import BUILTIN

    name = args.scenario
    where = f"scenario {name!r}" if name in BUILTIN else str(name)
    opts = [
        f"--{flag} {getattr(args, attr):g}"
        for flag, attr in (("duration", "duration"), ("dt", "dt"), ("output-dt", "output_dt"))
        if times and isinstance(getattr(args, attr, None), float)
    ]
    return where + (f" (with {' '.join(opts)})" if opts else "")


def choose_step(args: argparse.Namespace, scenario, vehicle: Vehicle, method: str,
                variants=None, quiet: bool = False):
    """The scenario with its step set: as given, or (``--dt auto`` or none given) the largest
    step meeting ``--tol`` on the run (or on ``variants`` = (batch-last vehicle, B): a few
    representative variants), printed. Returns (scenario, StepChoice or None)."""
    import dataclasses

    import numpy as np

    from auvjax import stepsize

    if scenario.dt_given:
        return scenario, None
    tol = stepsize.parse_tol(getattr(args, "tol", None))
    runs, n_runs = (vehicle, 1) if variants is None else variants
    profile = scenario.profile(vehicle)
    x0 = np.asarray(scenario.initial_state(vehicle, np.float64), np.float64)
    say = None if quiet else (lambda line: print(line, flush=True))
    if say:
        say(f"choosing the step for {scenario_source(args, times=False)} ({method}, "
            f"{n_runs} run{'s' if n_runs > 1 else ''} probed):")
    try:
        choice = stepsize.choose_step(
            runs, [profile] * n_runs, scenario.duration, np.repeat(x0[:, None], n_runs, 1),
            scenario.output_dt, tol=tol, method=method, say=say)
    except stepsize.StepError as exc:  # (a run that diverges at every step: exit status 1)
        raise type(exc)(f"{scenario_source(args)}: {exc}") from None
    if say:
        say(f"  {choice.describe()}")
    return dataclasses.replace(scenario, dt=choice.dt, method=method, dt_given=True), choice


def check_run(
    args: argparse.Namespace, scenario, vehicle: Vehicle, tangents: int = 0, repeats: int = 1
) -> int:
    """:func:`auvjax.commands.budget.check_cost` of one run of the scenario (``repeats`` times,
    with ``tangents`` forward-mode directions: an optimiser's gradients); returns the number of
    RK4 steps."""
    k, n_out = scenario.check_times(scenario_source(args))
    steps = k * n_out
    seconds, nbytes = budget.run_cost(steps, n_out, vehicle.n_thrusters, tangents)
    budget.check_cost(
        f"{scenario_source(args)}: {steps:,} RK4 steps ({scenario.duration:g} s at "
        f"dt = {scenario.dt:g} s)" + (f", {repeats} times" if repeats > 1 else ""),
        seconds * repeats,
        nbytes,
        getattr(args, "yes", False),
    )
    return steps
