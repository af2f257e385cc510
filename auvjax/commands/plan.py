"""``auvjax plan [VEHICLE] --free SPEC --sensors SUITE --evaluate RUNS [--report plan.json]``

What a tank experiment will identify, before the vehicle gets wet: the runs (``--evaluate``:
the standard identification manoeuvres ``dive``, ``surge``, ``turn``, ``zigzag`` of
``auvjax make-logs``, or scenario TOML files), logged by a sensor suite (``--sensors``: a
shipped name or a suite TOML), simulated with the vehicle file's values; printed and written
(``--report``): per free value the predicted standard error, relative standard error,
identifiability and why not, the correlations beyond the threshold, and the design criteria
(D: log det of the information, A: trace of the covariance, the largest relative standard
error). :mod:`auvjax.design.planning` says how. The optimisation of the inputs themselves
(``--runs``, ``--tank``) is not built yet (issue 13).
"""

from __future__ import annotations

import argparse
import json
import math
import time

from auvjax.commands import common

HELP = "predict what a tank experiment's logs will identify (standard errors, identifiability)"


def register(sub) -> None:
    p = sub.add_parser("plan", help=HELP, description=HELP + ".")
    common.add_vehicle_argument(p, optional=True)
    p.add_argument("--free", required=True,
                   help="the coefficients to identify, as for auvjax fit (comma list, globs)")
    p.add_argument("--tie", action="append", default=[], metavar="GLOB",
                   help="fit the paths matching GLOB as one value (repeatable)")
    p.add_argument("--sensors", required=True, metavar="SUITE",
                   help="sensor suite: a shipped name (typical, ahrs-dvl-tach, gyro-current, "
                   "full, camera-tach-current, usbl-gyro) or a suite TOML file")
    p.add_argument("--evaluate", required=True, metavar="RUNS",
                   help="the runs: comma list of dive, surge, turn, zigzag (make-logs' "
                   "manoeuvres) and scenario TOML files")
    p.add_argument("--report", help="JSON report to write")
    p.add_argument("--rse-threshold", type=float, default=0.02,
                   help="largest relative std error of an identifiable value (default 0.02)")
    p.add_argument("--corr-threshold", type=float, default=0.95,
                   help="largest |correlation| of an identifiable value (default 0.95)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def _runs(vehicle, spec: str):
    from auvjax.errors import UserError
    from auvjax.scenarios import load_scenario
    from identification import synthetic

    runs = []
    for item in (s.strip() for s in spec.split(",")):
        if not item:
            continue
        if item in synthetic.SCENARIOS:
            runs.append(synthetic.SCENARIOS[item])
        elif item.endswith(".toml"):
            runs.append(load_scenario(item, vehicle))
        else:
            raise UserError(f"--evaluate {item!r}: not one of {', '.join(synthetic.SCENARIOS)} "
                            "nor a scenario .toml file")
    if not runs:
        raise UserError("--evaluate: no runs given")
    return runs


def run(args: argparse.Namespace) -> int:
    from auvjax.errors import UserError
    from auvjax.io import atomic_write_text
    from identification.parameters import ParameterSpace
    from auvjax.design.planning import predict
    from identification.sensors import load_sensors

    t0 = time.perf_counter()
    if not (0 < args.rse_threshold and math.isfinite(args.rse_threshold)
            and 0 < args.corr_threshold <= 1):
        raise UserError("--rse-threshold must be > 0 and --corr-threshold in (0, 1]")
    vehicle = common.load_vehicle_with_overrides(args.vehicle, [])
    suite = load_sensors(args.sensors, vehicle.n_thrusters, "free", base_rate=100.0)
    for name, s in suite.items():
        if not s.noise > 0:
            raise UserError(f"--sensors {args.sensors}: channels.{name}.noise: 0 gives an "
                            "infinite weight; give the sensor's standard deviation")
    runs = _runs(vehicle, args.evaluate)
    ParameterSpace(vehicle, args.free, tie=args.tie or None)  # --free checked before compute
    common.check_outputs([("--report", args.report)],
                         inputs=[("the vehicle file", common.vehicle_input(args.vehicle))])
    common.enable_compilation_cache()
    pr = predict(vehicle, runs, args.free, suite, tie=args.tie or None,
                 rse_threshold=args.rse_threshold, corr_threshold=args.corr_threshold)
    if not args.quiet:
        print(summary(pr, vehicle, runs, args))
        print(f"plan: {time.perf_counter() - t0:.1f} s")
    if args.report:
        atomic_write_text(args.report, json.dumps(report(pr, runs, args), indent=1) + "\n")
        if not args.quiet:
            print(f"wrote {args.report}")
    return 0


def summary(pr, vehicle, runs, args) -> str:
    lines = [f"{vehicle.name}: {len(runs)} run(s) ({', '.join(r.name for r in runs)}), "
             f"{pr.duration:g} s, {pr.samples} samples from sensors {args.sensors}; the fit's "
             f"step {pr.dt:g} s ({pr.method}); initial pose and velocities free",
             f"  {'parameter':28s} {'value':>10s} {'pred. std err':>13s} {'rel':>9s}  ident.",
             ]
    for e in pr.estimates:
        lines.append(f"  {e.name:28s} {e.value:10.4g} {e.std_error:13.3g} "
                     f"{100 * e.relative_std_error:8.3g}%  {'yes' if e.identifiable else 'NO'}")
    for e in pr.estimates:
        if not e.identifiable:
            lines.append(f"  not identifiable: {e.name}: {'; '.join(e.reasons)}")
    lines.append(f"  criteria: D (log det information) {pr.log_det:.4g}, A (trace covariance) "
                 f"{pr.trace_cov:.3g}, largest relative std error {100 * pr.worst_rse:.3g}%")
    return "\n".join(lines)


def report(pr, runs, args) -> dict:
    def num(x):
        return x if math.isfinite(x) else None

    return {
        "runs": [r.name for r in runs], "sensors": args.sensors, "free": args.free,
        "duration_s": pr.duration, "samples": pr.samples, "dt": pr.dt, "method": pr.method,
        "criteria": {"log_det_information": num(pr.log_det), "trace_covariance":
                     num(pr.trace_cov), "largest_relative_std_error": num(pr.worst_rse)},
        "parameters": {e.name: {"value": e.value, "predicted_std_error": num(e.std_error),
                                "predicted_relative_std_error": num(e.relative_std_error),
                                "identifiable": e.identifiable, "reasons": list(e.reasons)}
                       for e in pr.estimates},
        "correlation": [[num(float(c)) for c in row] for row in pr.correlation],
    }
