"""``auvjax thruster fit FILE.csv ... --format bluerobotics --out t200.toml`` and
``auvjax thruster predict t200.toml FILE.csv --format bluerobotics --out predicted.csv``

Steady-state bench data (published thruster sheets) against the thruster model:

- ``fit`` fits the Healey model with an ESC whose dead band narrows with the supply, reverse
  blade coefficients and the duct's dbeta (``--model healey-start``, the default: the one the
  held-out sheets choose, ``benchmarks/t200_deadband.py``; or ``healey-duct``, ``healey-asym``,
  ``healey``, ``yoerger``) to every sheet at once, by
  Levenberg-Marquardt through the steady-state solve (:mod:`identification.steady`), writes the
  fitted ``[[thrusters]]`` table (the vehicle-file format, each fitted value commented with
  its standard error), a JSON report with the comparison of all the models (parameter
  count, AIC, BIC, and each one's error on every sheet predicted from a fit to the others),
  and a figure of measured and fitted thrust, current and rpm against the command;
- ``predict`` writes, for every row of a sheet in order, what a thruster file predicts:
  ``pwm_us, voltage_V, rpm, current_A, force_kgf``.
"""

from __future__ import annotations

import argparse
import json
import math

from auvjax import xla
from auvjax.commands import outputs

HELP = "fit a thruster model to steady-state bench sheets, or predict them"
FORMATS = ("bluerobotics",)
MODELS = ("healey-start", "healey-duct", "healey-asym", "healey", "yoerger")  # steady.MODELS


def register(sub) -> None:
    p = sub.add_parser("thruster", help=HELP, description=HELP + ".")
    tsub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    f = tsub.add_parser("fit", help="fit a thruster table to bench sheets",
                        description="Fit a thruster model to steady-state bench sheets.")
    f.add_argument("files", nargs="+", metavar="FILE.csv", help="bench sheets, one per supply "
                   "voltage")
    f.add_argument("--format", choices=FORMATS, required=True, help="the sheets' layout")
    f.add_argument("--model", choices=MODELS, default=MODELS[0],
                   help=f"the model written to --out (default {MODELS[0]}; yoerger writes no "
                   "table)")
    f.add_argument("--name", default="t200", help="the thruster's name in the table")
    f.add_argument("--no-compare", action="store_true",
                   help="skip the model comparison and the held-out sheets (faster)")
    f.add_argument("--out", help="thruster table (TOML) to write")
    f.add_argument("--report", help="JSON report to write")
    f.add_argument("--plot", help="figure to write")
    f.set_defaults(func=run_fit)
    q = tsub.add_parser("predict", help="predict a bench sheet from a thruster table",
                        description="Predict every row of a bench sheet from a thruster table.")
    q.add_argument("thrusters", metavar="THRUSTERS.toml",
                   help="a thrusters file ([[thrusters]] tables) or a vehicle file")
    q.add_argument("file", metavar="FILE.csv", help="bench sheet whose commands to predict")
    q.add_argument("--format", choices=FORMATS, required=True)
    q.add_argument("--thruster", help="which thruster of the file (name; default the first)")
    q.add_argument("--out", required=True, help="CSV to write")
    q.set_defaults(func=run_predict)


def _comments(fit) -> dict:
    name = fit.thruster.name
    notes = {}
    for e in fit.estimates:
        key = e.name
        if key in ("Kb", "Ra"):
            continue
        notes[f"thrusters.{name}.{key}"] = (
            f"fitted {e.value:.6g} +- {e.std_error:.2g} to steady bench points"
            + ("" if e.identifiable else " (NOT identifiable: " + "; ".join(e.reasons) + ")"))
    kb = next(e for e in fit.estimates if e.name == "Kb")
    ra = next(e for e in fit.estimates if e.name == "Ra")
    motor = (f"from the fitted Kb = {kb.value:.6g} +- {kb.std_error:.2g} V s/rad and "
             f"Ra = {ra.value:.6g} +- {ra.std_error:.2g} ohm (K2 = Kb Kh / Ra, K1 = Kb K2)")
    notes[f"thrusters.{name}.K1"] = notes[f"thrusters.{name}.K2"] = motor
    notes[f"thrusters.{name}.Kh"] = "1/J: rotor inertia estimate; a steady point does not see it"
    edges = ("read off the data: midway between the last command that turns nothing and the "
             "first that does")
    if fit.model.start:
        notes[f"thrusters.{name}.esc_deadband"] = (f"{edges}, the narrowest over the sheets "
                                                   "(the duty line starts here)")
        notes[f"thrusters.{name}.esc_start_deadband"] = notes[
            f"thrusters.{name}.esc_start_voltage"] = (
            f"{edges}, per sheet, fitted as a + b / supply: a = esc_start_deadband, "
            "b = esc_start_voltage (esc_span - a)")
    else:
        notes[f"thrusters.{name}.esc_deadband"] = edges
    for key, value in fit.model.held:
        notes[f"thrusters.{name}.{key}"] = (f"held at {value:g}: at a bollard the blade map and "
                                            "the duct give two numbers per direction, so one of "
                                            "them is held")
    for key in ("gamma", "duct_length", "dbeta", "pitch", "radius", "duct_area"):
        notes.setdefault(f"thrusters.{name}.{key}",
                         "kept from the template: steady bollard points do not separate it")
    return notes


def run_fit(args: argparse.Namespace) -> int:
    import dataclasses

    from auvjax.errors import UserError
    from auvjax.io import atomic_write_text
    from auvjax.vehicle_file import THRUSTER_NAME, dump_thrusters
    from identification import steady as sd

    if not THRUSTER_NAME.fullmatch(args.name):
        raise UserError(f"--name {args.name!r}: a thruster's name is letters, digits, '_' or '-' "
                        "(starting with a letter or '_')")
    outputs.check_outputs([("--out", args.out), ("--report", args.report),
                           ("--plot", args.plot, "plot")],
                         [("bench sheet", f) for f in args.files])
    if args.out and args.model == "yoerger":
        raise UserError("--out: the yoerger model is not a Healey thruster, it has no "
                        "[[thrusters]] table; use another --model, or no --out")
    points = [sd.read_bluerobotics(p) for p in args.files]
    by_supply: dict = {}
    for path, p in zip(args.files, points, strict=True):
        if float(p.supply[0]) in by_supply:
            raise UserError(f"{path}: the same supply voltage ({p.supply[0]:g} V) as "
                            f"{by_supply[float(p.supply[0])]}: one sheet per supply voltage")
        by_supply[float(p.supply[0])] = path
    xla.enable_compilation_cache()
    print(f"thruster fit: {len(points)} sheet(s), {sum(len(p) for p in points)} points "
          f"({', '.join(f'{p.supply[0]:g} V' for p in points)}); model {args.model}", flush=True)
    template = dataclasses.replace(sd.t200_template(), name=args.name)
    fit = sd.fit_steady(points, args.model, template=template)
    print(f"  {fit.model.description}: {fit.message}; {fit.iterations} iterations")
    for e in fit.estimates:
        print(f"  {e.name:18s} {e.value:12.6g} +- {e.std_error:9.2g}"
              + ("" if e.identifiable else "  NOT identifiable"))
    for n in fit.notes:
        print(f"  note: correlated: {n.text}")
    print("  rms error: " + ", ".join(f"{c} {v:.3g}" for c, v in fit.rms.items()))
    comparison = [] if args.no_compare else compare(points, template, say=print)
    if args.out:
        header = (f"{args.name}: fitted by auvjax thruster fit ({fit.model.description}) to "
                  f"{', '.join(args.files)}; {'converged' if fit.converged else 'NOT converged'}")
        atomic_write_text(args.out, dump_thrusters((fit.thruster,), _comments(fit), header))
        print(f"wrote {args.out}")
    if args.report:
        atomic_write_text(args.report, json.dumps(report(fit, comparison, args.files), indent=1))
        print(f"wrote {args.report}")
    if args.plot:
        from identification.plots import plot_bench_sheets

        plot_bench_sheets(points, fit, args.plot)
        print(f"wrote {args.plot}")
    return 0 if fit.converged else 1


def compare(points, template, say=print) -> list:
    """Every model fitted to all sheets (k, AIC, BIC) and to all but each sheet (its errors)."""
    from identification import steady as sd

    rows = []
    for name in sd.MODELS:
        f = sd.fit_steady(points, name, template=template)
        held = sd.heldout(points, name, template=template) if len(points) > 2 else []
        rows.append(dict(model=name, description=f.model.description, parameters=len(f.values),
                         aic=f.aic, bic=f.bic, cost=f.cost, converged=f.converged,
                         rms=f.rms, heldout=held))
        say(f"  {name:12s} k = {len(f.values)}  AIC {f.aic:9.1f}  BIC {f.bic:9.1f}  held out: "
            + ", ".join(f"{h['supply']:g} V rpm {100 * h['omega']:.1f}% I "
                        f"{100 * h['current']:.1f}% T {100 * h['thrust']:.1f}%" for h in held))
    return rows


def report(fit, comparison, files) -> dict:
    def num(x):
        return float(x) if math.isfinite(float(x)) else None

    return dict(
        model=fit.model.name, description=fit.model.description, files=list(files),
        converged=fit.converged, message=fit.message, iterations=fit.iterations,
        parameters={e.name: dict(value=num(e.value), std_error=num(e.std_error),
                                 identifiable=e.identifiable, reasons=list(e.reasons))
                    for e in fit.estimates},
        held={k: float(getattr(fit.template, k)) for k in
              ("esc_deadband", "esc_start_deadband", "esc_start_voltage",
               *(key for key, _ in fit.model.held))
              if getattr(fit.template, k) is not None},
        correlation_notes=[n.as_dict() for n in fit.notes],
        rms=fit.rms, weights_std=fit.sigma, aic=fit.aic, bic=fit.bic, warnings=fit.warnings,
        comparison=comparison,
    )


def _is_vehicle(path: str) -> bool:
    """A builtin vehicle name, or a file whose TOML has a [body] table (a vehicle file)."""
    import tomllib

    from auvjax.io import read_input
    from auvjax.vehicle_file import builtin_vehicles

    if path.lower() in builtin_vehicles():
        return True
    try:
        return "body" in tomllib.loads(read_input(path).decode("utf-8-sig"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def run_predict(args: argparse.Namespace) -> int:
    import numpy as np

    from auvjax.errors import UserError
    from auvjax.io import atomic_write_text
    from auvjax.vehicle import VehicleError
    from auvjax.vehicle_file import load_thrusters, load_vehicle
    from identification import steady as sd

    outputs.check_outputs([("--out", args.out)],
                          [("thrusters file", args.thrusters), ("bench sheet", args.file)])
    try:
        thrusters = load_thrusters(args.thrusters)
        rho = 1000.0
    except VehicleError:
        if not _is_vehicle(args.thrusters):  # a thrusters file's own error, by its key
            raise
        v = load_vehicle(args.thrusters)
        thrusters, rho = v.thrusters, float(v.rho)
    names = [t.name for t in thrusters]
    if args.thruster and args.thruster not in names:
        raise UserError(f"--thruster {args.thruster!r}: not in {args.thrusters} "
                        f"({', '.join(names)})")
    th = thrusters[names.index(args.thruster)] if args.thruster else thrusters[0]
    pts = sd.read_bluerobotics(args.file)
    pred = sd.predict(th, rho, pts.pwm, pts.supply)
    lines = ["pwm_us,voltage_V,rpm,current_A,force_kgf"]
    for i in range(len(pts)):
        lines.append(f"{pts.pwm[i]:.10g},{pts.supply[i]:.10g},"  # (+ 0.0: no "-0" cells)
                     f"{abs(pred['omega'][i]) / sd.RPM + 0.0:.10g},{pred['current'][i] + 0.0:.10g},"
                     f"{pred['thrust'][i] / sd.KGF + 0.0:.10g}")
    if not all(np.isfinite(pred[c]).all() for c in pred):
        raise UserError(f"{args.thrusters}: the prediction is not finite")
    atomic_write_text(args.out, "\n".join(lines) + "\n")
    print(f"wrote {args.out} ({len(pts)} rows)")
    return 0
