"""``auvjax calibrate [VEHICLE] --out auviking-calibrated.toml --report calibration.md``

Fits AUViking's estimated coefficients (model.md) to the seed report's figures within
physically plausible bounds (``auvjax/studies/calibration_targets.py`` holds the targets, the
bounds and their justification), and writes the calibrated vehicle file and a report
(markdown, with a JSON twin beside it).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from auvjax import xla
from auvjax.commands import arguments, outputs

HELP = "calibrate the estimated coefficients to the seed report's figures"


def register(sub) -> None:
    p = sub.add_parser("calibrate", help=HELP,
                       description=HELP + " (auvjax/studies/calibration_targets.py).")
    arguments.add_vehicle_argument(p, optional=True)
    p.add_argument("--out", help="calibrated vehicle TOML to write "
                   "(the shipped one: auvjax/data/auviking-calibrated.toml)")
    p.add_argument("--report", help="markdown report to write (and the same as JSON beside it, "
                   "suffix .json), e.g. docs/reproduction/calibration.md")
    p.add_argument("--include", action="append", default=[], metavar="TARGET",
                   help="fit a target the calibration leaves out (dive_power, surge_thrust, "
                   "turn_top_speed); repeatable")
    p.add_argument("--exclude", action="append", default=[], metavar="TARGET",
                   help="leave a fitted target out; repeatable")
    p.add_argument("--no-checks", action="store_true",
                   help="skip the refits with each left-out target added (the evidence)")
    p.add_argument("--max-iterations", type=int, default=50,
                   help="Levenberg-Marquardt iterations per fit (default 50)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from auvjax.errors import UserError
    from auvjax.io import atomic_write_text
    from auvjax.studies import calibration, calibration_report
    from auvjax.vehicle_file import load_vehicle, save_vehicle

    t_start = time.perf_counter()
    say = (lambda s: None) if args.quiet else print
    if args.max_iterations < 1:
        raise UserError(f"--max-iterations must be at least 1, got {args.max_iterations}")
    if args.report and not args.report.endswith(".md"):
        raise UserError(f"--report {args.report!r}: expected a .md file (a .json twin is "
                        "written beside it)")
    twin = str(Path(args.report).with_suffix(".json")) if args.report else None
    outputs.check_outputs(
        [("--out", args.out), ("--report", args.report), ("--report (its .json twin)", twin)],
        inputs=[("the vehicle file", outputs.vehicle_input(args.vehicle))],
    )
    vehicle = load_vehicle(args.vehicle)
    xla.enable_compilation_cache()
    result = calibration.calibrate(vehicle, include=args.include, exclude=args.exclude,
                                   checks=not args.no_checks,
                                   max_iterations=args.max_iterations, progress=say)
    fit = result.fit
    if not args.quiet:
        print("\ncalibrated values (+- standard error, each seed figure known to 10%):")
        for e in fit.estimates:
            print(f"  {e.name:32s} {e.initial:10.5g} -> {e.value:10.5g} +- {e.std_error:.2g}"
                  + ("" if e.identifiable else "   (" + "; ".join(e.reasons) + ")"))
        print("targets (seed, calibrated, residual in tolerances):")
        for t in fit.targets:
            print(f"  {t.name:16s} {t.target:8.4g} {t.value:9.4g} {t.residual:+6.2f}"
                  + ("" if t.fitted else "   (not fitted)"))
    if args.out:
        save_vehicle(result.vehicle, args.out, comments=calibration.vehicle_comments(result),
                     header=calibration.HEADER)
        say(f"wrote {args.out}")
    if args.report:
        rep = calibration_report.report(result)
        atomic_write_text(args.report, calibration_report.report_markdown(rep))
        twin = str(Path(args.report).with_suffix(".json"))
        atomic_write_text(twin, json.dumps(rep, indent=1, allow_nan=True) + "\n")
        say(f"wrote {args.report} and {twin}")
    say(f"calibrate: {time.perf_counter() - t_start:.0f} s")
    return 0 if fit.converged else 1
