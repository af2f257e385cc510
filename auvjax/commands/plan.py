"""``auvjax plan``: design a tank test, or predict what given runs will identify.

Planning (``--tank``): ``auvjax plan VEHICLE --free SPEC --sensors SUITE --tank LxWxD --runs 4
--duration 30 --out plan/`` optimises each run's thruster voltages (piecewise linear on a knot
grid, |V| <= ``--vmax``, from rest at ``--start``) for the most information about the free
coefficients (``--criterion`` D, A or worst), keeping the predicted path inside the tank less
``--tank-margin`` (and within ``--depth MIN,MAX`` if given) and the roll and pitch below
``--attitude-limit``, also at coefficients ``--spread`` away from the vehicle file's, and with
``--rest S`` every run's last S seconds at 0 V and the run at rest at its end
(:mod:`auvjax.design.experiment`). It writes ``plan/run1.toml``, ... (scenarios ``auvjax
simulate`` takes), ``plan/report.json`` and ``plan/report.md`` (per coefficient the predicted
relative standard error of the plan and of the standard dive, surge, turn and zigzag with the
same sensors and total duration, the criteria, the margins) and the figures ``inputs.png``,
``paths.png``, ``errors.png``.

Prediction only (``--evaluate RUNS``): the runs (the standard identification manoeuvres
``dive``, ``surge``, ``turn``, ``zigzag`` of ``auvjax make-logs``, or scenario TOML files),
logged by the suite and simulated with the vehicle file's values; printed and written
(``--report``): per free value the predicted standard error, relative standard error,
identifiability and why not, the correlations beyond the threshold, and the design criteria
(D: log det of the information, A: trace of the covariance, the largest relative standard
error). :mod:`auvjax.design.planning` says how.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
from pathlib import Path

from auvjax import xla
from auvjax.commands import arguments, outputs

PLAN_FIGURES = ("inputs.png", "paths.png", "errors.png")
HELP = "predict what a tank experiment's logs will identify (standard errors, identifiability)"


def register(sub) -> None:
    p = sub.add_parser("plan", help=HELP, description=HELP + ".")
    arguments.add_vehicle_argument(p, optional=True)
    p.add_argument("--free", required=True,
                   help="the coefficients to identify, as for auvjax fit (comma list, globs)")
    p.add_argument("--tie", action="append", default=[], metavar="GLOB",
                   help="fit the paths matching GLOB as one value (repeatable)")
    p.add_argument("--sensors", required=True, metavar="SUITE",
                   help="sensor suite: a shipped name (typical, ahrs-dvl-tach, gyro-current, "
                   "full, camera-tach-current, usbl-gyro) or a suite TOML file")
    p.add_argument("--evaluate", metavar="RUNS",
                   help="predict only, for these runs: comma list of dive, surge, turn, zigzag "
                   "(make-logs' manoeuvres) and scenario TOML files")
    p.add_argument("--report", help="JSON report to write")
    p.add_argument("--rse-threshold", type=float, default=0.02,
                   help="largest relative std error of an identifiable value (default 0.02)")
    p.add_argument("--corr-threshold", type=float, default=0.95,
                   help="largest |correlation| of an identifiable value (default 0.95)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    _register_planning(p)
    p.set_defaults(func=run)


def _register_planning(p) -> None:
    g = p.add_argument_group("planning (--tank)")
    g.add_argument("--tank", metavar="LxWxD", help="plan runs in a tank of this size [m], "
                   "e.g. 20x8x4")
    g.add_argument("--start", metavar="X,Y,Z", help="where every run starts, from rest, heading "
                   "along the length [m] (default: the tank's centre)")
    g.add_argument("--tank-margin", type=float, default=0.5, metavar="M",
                   help="distance the path keeps from walls, floor and surface (default 0.5 m)")
    g.add_argument("--depth", metavar="MIN,MAX", help="depths [m] the vehicle keeps between "
                   "besides (a camera's field, a tether; default: the floor and the surface "
                   "less --tank-margin)")
    g.add_argument("--runs", type=int, default=4, help="number of runs (default 4)")
    g.add_argument("--duration", type=float, default=30.0, help="length of each run [s] "
                   "(default 30)")
    g.add_argument("--knot-dt", type=float, default=1.25, metavar="S",
                   help="interval of the voltage knots [s] (default 1.25: four knots per "
                   "period of AUViking's roll and pitch, 4.5 and 5.4 s)")
    g.add_argument("--rest", type=float, default=0.0, metavar="S",
                   help="end every run with its last S seconds at 0 V and at rest (|velocity| "
                   "and |Euler rates| within --rest-tolerance at the end, at the planning "
                   "values: the last free knots brake), so that runs can follow one another; a "
                   "whole number of --knot-dt (default 0: no rest)")
    g.add_argument("--rest-tolerance", type=float, default=0.05, metavar="V",
                   help="with --rest: the largest |velocity| [m/s] and |Euler rate| [rad/s] "
                   "at a run's end that counts as at rest (default 0.05)")
    g.add_argument("--vmax", type=float, default=12.0, metavar="V",
                   help="largest |voltage| of a thruster (default 12 V, the seed's)")
    g.add_argument("--criterion", default="D", choices=("D", "A", "worst"),
                   help="D: log det of the information (default), A: sum of squared relative "
                   "std errors, worst: the largest relative std error")
    g.add_argument("--robust", type=int, metavar="N",
                   help="average the criterion over N >= 1 coefficient draws within --spread "
                   "(default: the planning values alone)")
    g.add_argument("--spread", type=float, default=0.3,
                   help="relative spread of the coefficient draws the tank constraints also "
                   "hold at (default 0.3: the truth up to 30%% away)")
    g.add_argument("--attitude-limit", type=float, default=30.0, metavar="DEG",
                   help="largest |roll| and |pitch| on the path (default 30 deg)")
    g.add_argument("--iterations", type=int, default=40,
                   help="optimiser iterations (default 40)")
    g.add_argument("--starts", type=int, default=32,
                   help="designs screened per run, half white noise and half rocking at the "
                   "vehicle's roll and pitch frequencies (default 32)")
    g.add_argument("--seed", type=arguments.seed_argument, default=0,
                   help="random starts and draws (default 0)")
    g.add_argument("--out", metavar="DIR", help="folder for the run TOMLs, report and figures")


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
            sc = load_scenario(item, vehicle)
            sc.check_times(item)  # (its duration and output_dt, before any array of them)
            runs.append(sc)
        else:
            raise UserError(f"--evaluate {item!r}: not one of {', '.join(synthetic.SCENARIOS)} "
                            "nor a scenario .toml file")
    if not runs:
        raise UserError("--evaluate: no runs given")
    return runs


def run(args: argparse.Namespace) -> int:
    from auvjax.errors import UserError

    if (args.tank is None) == (args.evaluate is None):
        raise UserError("plan: give --tank (and --out) to design runs, or --evaluate RUNS to "
                        "predict what given runs identify")
    if not (0 < args.rse_threshold and math.isfinite(args.rse_threshold)
            and 0 < args.corr_threshold <= 1):
        raise UserError("--rse-threshold must be > 0 and --corr-threshold in (0, 1]")
    with flag_names():
        return _evaluate(args) if args.evaluate is not None else _plan(args)


# The planner's settings (auvjax.design.plan_errors.FIELDS) as this command's flags set them.
PLAN_FLAGS = {"tank": "--tank", "margin": "--tank-margin", "depth_range": "--depth",
              "start": "--start", "knot_dt": "--knot-dt", "duration": "--duration",
              "vmax": "--vmax", "rest": "--rest", "suite": "--sensors",
              "criterion": "--criterion", "runs": "--runs", "starts": "--starts",
              "iterations": "--iterations", "rest_tolerance": "--rest-tolerance",
              "attitude_limit_deg": "--attitude-limit", "robust": "--robust",
              "spread": "--spread"}


@contextlib.contextmanager
def flag_names():
    """Re-raise a planning input's error (which names the library's fields) naming the flags
    of :data:`PLAN_FLAGS` instead: what the user of ``auvjax plan`` set."""
    from auvjax.design.plan_errors import PlanInputError
    from auvjax.errors import UserError

    try:
        yield
    except PlanInputError as exc:
        raise UserError(exc.render(PLAN_FLAGS)) from None


def _suite(args, vehicle):
    from auvjax.errors import UserError
    from identification.sensors import load_sensors

    suite = load_sensors(args.sensors, vehicle.n_thrusters, "free", base_rate=100.0)
    for name, s in suite.items():
        if not s.noise > 0:
            raise UserError(f"--sensors {args.sensors}: channels.{name}.noise: 0 gives an "
                            "infinite weight; give the sensor's standard deviation")
    return suite


def _evaluate(args) -> int:
    from auvjax.design.planning import predict
    from auvjax.io import atomic_write_text
    from identification.parameters import ParameterSpace

    t0 = time.perf_counter()
    vehicle = arguments.load_vehicle_with_overrides(args.vehicle, [])
    suite = _suite(args, vehicle)
    runs = _runs(vehicle, args.evaluate)
    ParameterSpace(vehicle, args.free, tie=args.tie or None)  # --free checked before compute
    outputs.check_outputs([("--report", args.report)],
                          inputs=[("the vehicle file", outputs.vehicle_input(args.vehicle))])
    xla.enable_compilation_cache()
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


def _plan_inputs(args, vehicle):
    """Every planning input checked, before any compute: (tank, grid, settings, model)."""
    from auvjax.design.experiment import ExperimentModel, InputGrid, PlanSettings, parse_tank
    from auvjax.errors import UserError

    if args.out is None:
        raise UserError("plan --tank: --out DIR is required (the run files, report, figures)")
    if args.report:
        raise UserError("plan --tank writes DIR/report.json; --report is for --evaluate")
    tank = parse_tank(args.tank, args.start, args.tank_margin, args.depth)
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise UserError(f"--duration must be a positive number of seconds, got {args.duration}")
    grid = InputGrid(float(args.duration), float(args.knot_dt), float(args.vmax),
                     vehicle.n_thrusters, rest=float(args.rest))
    grid.check()
    ps = PlanSettings(runs=args.runs, criterion=args.criterion, iterations=args.iterations,
                      starts=args.starts, robust=_robust(args.robust), spread=args.spread,
                      attitude_limit_deg=args.attitude_limit, seed=args.seed,
                      rest_tolerance=args.rest_tolerance)
    ps.check()
    em = ExperimentModel(vehicle, args.free, _suite(args, vehicle), grid, tie=args.tie or None)
    outputs.check_output_folder("--out", args.out)
    if Path(args.out).is_dir():  # a folder made here holds no input; an existing one may
        names = [f"run{r + 1}.toml" for r in range(ps.runs)] + ["report.json", "report.md"]
        outs = [("--out", str(Path(args.out) / n)) for n in names]
        outs += [("--out", str(Path(args.out) / n), "plot") for n in PLAN_FIGURES]
        outputs.check_outputs(outs, inputs=[
            ("the vehicle file", outputs.vehicle_input(args.vehicle)),
            ("--sensors", args.sensors)], lock=False)  # (inside the locked folder)
    return tank, grid, ps, em


def _robust(n: int | None) -> int:
    """--robust N: N >= 1 draws; not given: 0 (the planning values alone)."""
    from auvjax.errors import UserError

    if n is not None and n < 1:
        raise UserError(f"--robust {n}: the number of coefficient draws to average over must be "
                        ">= 1 (leave --robust out to plan at the planning values alone)")
    return n or 0


def _plan(args) -> int:
    from auvjax.design.experiment import not_at_rest, optimize_inputs

    t0 = time.perf_counter()
    vehicle = arguments.load_vehicle_with_overrides(args.vehicle, [])
    tank, grid, ps, em = _plan_inputs(args, vehicle)
    xla.enable_compilation_cache()
    say = (lambda m: None) if args.quiet else \
        (lambda m: print(f"[{time.perf_counter() - t0:6.1f} s] {m}", flush=True))
    res = optimize_inputs(em, tank, ps, progress=say)
    if grid.rest > 0:
        late = [f"run{r + 1} ({res.end_rates[r, 0]:.2g} m/s, {res.end_rates[r, 1]:.2g} rad/s)"
                for r in not_at_rest(res.end_rates, ps.rest_tolerance)]
        if late:
            print(f"warning: --rest {grid.rest:g}: not at rest (within {ps.rest_tolerance:g} m/s "
                  f"and rad/s) at the end of {', '.join(late)}; a longer --rest or more "
                  "--iterations may bring them there", file=sys.stderr, flush=True)
    runs, standard = _plan_scenarios(res, grid, tank, ps, vehicle)
    say("predicting the plan and the standard manoeuvres with the fit's own information")
    plan_pred, std_pred, corners = _predictions(args, vehicle, em, runs, standard, ps.spread,
                                                say)
    _write_plan(args, vehicle, tank, grid, ps, res, runs, standard, plan_pred, std_pred,
                corners)
    if not args.quiet:
        print(summary(plan_pred, vehicle, runs, args))
        print(f"standard manoeuvres ({', '.join(r.name for r in standard)}): largest relative "
              f"std error {100 * std_pred.worst_rse:.3g}%, D {std_pred.log_det:.5g}; the "
              f"plan: {100 * plan_pred.worst_rse:.3g}%, D {plan_pred.log_det:.5g}")
        print(f"wrote {args.out}/ (run1.toml ... run{ps.runs}.toml, report.md, report.json, "
              f"figures) in {time.perf_counter() - t0:.0f} s")
    return 0


def _plan_scenarios(res, grid, tank, ps, vehicle):
    """The plan's runs as scenarios (from rest at the start point) and the standard
    manoeuvres with the same total duration."""
    from auvjax.scenarios import Scenario
    from identification import synthetic

    s = tank.start_point()
    runs = [Scenario(f"run{r + 1}", grid.duration, grid.breakpoints(res.volts[r]),
                     initial={"x": s[0], "y": s[1], "z": s[2]},
                     description=f"planned run {r + 1} of {ps.runs} (auvjax plan, criterion "
                     f"{ps.criterion}, seed {ps.seed})")
            for r in range(ps.runs)]
    each = ps.runs * grid.duration / len(synthetic.SCENARIOS)
    standard = [synthetic.SCENARIOS[n].with_times(duration=each) for n in synthetic.SCENARIOS]
    return runs, standard


def _predictions(args, vehicle, em, runs, standard, spread: float, say):
    """(plan, standard, corners): the predictions of the plan's runs and of the standard
    manoeuvres at the vehicle file's values, and of the plan's runs with every free value
    x (1 - spread) and x (1 + spread) (the range its standard errors span when the truth is
    that far away; none when spread is 0)."""
    import numpy as np

    from auvjax.design.planning import predict
    from auvjax.fields import set_values

    def at(veh, scenarios):
        return predict(veh, scenarios, args.free, em.suite, tie=args.tie or None,
                       rse_threshold=args.rse_threshold, corr_threshold=args.corr_threshold)

    plan_pred, std_pred = at(vehicle, runs), at(vehicle, standard)
    corners = []
    if spread > 0:
        say(f"and the plan at every free value x (1 -+ {spread:g})")
        space = em.space
        vals = np.asarray(space.values(space.theta0()))
        for f in (1.0 - spread, 1.0 + spread):  # the values themselves, not via theta
            corner = {q: float(vals[i] * f) for i, p in enumerate(space.params) for q in p.paths}
            corners.append(at(set_values(vehicle, corner), runs))
    return plan_pred, std_pred, corners


def _write_plan(args, vehicle, tank, grid, ps, res, runs, standard, plan_pred, std_pred,
                corners=()):
    """The run TOMLs, the figures, then the report (each file whole or not at all)."""
    import shlex
    import sys

    from auvjax.design import plan_plots
    from auvjax.design.plan_report import plan_report, report_markdown
    from auvjax.io import atomic_path, atomic_write_text
    from auvjax.scenarios import format_scenario

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for sc in runs:
        atomic_write_text(out / f"{sc.name}.toml", format_scenario(sc))
        files.append(f"{sc.name}.toml")
    names = [e.name for e in plan_pred.estimates]
    rse = {e.name: e.relative_std_error for e in std_pred.estimates}
    figures = {"inputs.png": lambda p: plan_plots.plot_inputs(p, res, vehicle.thruster_names),
               "paths.png": lambda p: plan_plots.plot_paths(p, res, tank),
               "errors.png": lambda p: plan_plots.plot_errors(
                   p, names, [e.relative_std_error for e in plan_pred.estimates],
                   [rse[n] for n in names], args.rse_threshold)}
    for name, draw in figures.items():
        with atomic_path(out / name) as tmp:
            draw(tmp)
    rep = plan_report(res, plan_pred, std_pred, vehicle=vehicle, free=args.free,
                      sensors=args.sensors, tank=tank, settings=ps, grid=grid,
                      run_files=files, standard_runs=[r.name for r in standard],
                      corners=corners)
    command = "auvjax plan " + " ".join(shlex.quote(a) for a in sys.argv[2:]) \
        if len(sys.argv) > 2 else "auvjax plan"
    atomic_write_text(out / "report.json", json.dumps(rep, indent=1) + "\n")
    atomic_write_text(out / "report.md", report_markdown(rep, list(figures), command))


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
    lines += [f"  note: correlated: {n.text}" for n in pr.notes]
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
        "correlation_notes": [n.as_dict() for n in pr.notes],
        "correlation": [[num(float(c)) for c in row] for row in pr.correlation],
    }
