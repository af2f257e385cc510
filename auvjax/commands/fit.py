"""``auvjax fit VEHICLE LOG.csv [LOG.csv ...] --free PATHS --out fitted.toml
--report fit.json --plot fit.png``

Fits the free coefficients of a vehicle to tank (free-swimming) and bench logs (formats.md)
with Levenberg-Marquardt or BFGS through the simulator, and reports standard errors,
correlations, identifiability, per-channel fit quality, figures and the fitted vehicle file.
Every input (vehicle, logs, paths, options) is checked before anything is computed.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from auvjax import state as st
from auvjax.commands import common
from auvjax.errors import UserError

HELP = "fit vehicle / thruster coefficients to tank and bench logs"

# A channel's noise is estimated from third differences of its consecutive, evenly spaced
# samples unless --noise gives it; fewer than this many and the estimate means nothing (a
# 3-row log gave 3e-12), so the command refuses the channel instead.
MIN_NOISE_DIFFERENCES = 8

class FittedVehicleError(UserError):
    """A fit whose result the vehicle-file rules refuse: a failed run (exit status 1)."""

    exit_code = 1


def _bound(text: str):
    """``LO:HI`` with either side optional -> (lo | None, hi | None)."""
    if ":" not in text:
        raise ValueError("expected LOWER:UPPER (either side may be empty)")
    lo, hi = text.split(":", 1)
    num = common.finite_number
    return (num(lo) if lo.strip() else None, num(hi) if hi.strip() else None)


def register(sub) -> None:
    p = sub.add_parser("fit", help=HELP, description=HELP + ".")
    common.add_vehicle_argument(p)
    _add_problem_arguments(p)
    _add_simulation_arguments(p)
    _add_search_arguments(p)
    _add_verdict_arguments(p)
    _add_output_arguments(p)
    p.set_defaults(func=run)


def _add_problem_arguments(p) -> None:
    """The logs, what is fitted (free values, ties, bounds, transforms) and the noise."""
    p.add_argument(
        "logs", nargs="+", metavar="LOG.csv", help="log files (formats.md), free or bench mode"
    )
    p.add_argument(
        "--free",
        required=True,
        metavar="PATHS",
        help="comma-separated field paths / globs to fit, e.g. "
        "drag.cd,drag.rotational,thrusters.*.gamma,thrusters.*.dbeta",
    )
    p.add_argument(
        "--tie",
        action="append",
        default=[],
        metavar="GLOB",
        help="the matches of this glob share one fitted value (repeatable)",
    )
    p.add_argument(
        "--bound",
        action="append",
        default=[],
        metavar="GLOB=LO:HI",
        help="keep values inside (LO, HI) by a scaled sigmoid (either side may be "
        "empty: one-sided log map); repeatable",
    )
    p.add_argument(
        "--transform",
        action="append",
        default=[],
        metavar="GLOB=NAME",
        help="reparameterisation: log, softplus, upper, bounded or linear",
    )
    p.add_argument(
        "--noise",
        action="append",
        default=[],
        metavar="CHANNEL=STD",
        help="noise std of a channel (or of every Omega<k> with Omega=...); "
        "channels not given are estimated from the data and the residuals",
    )

def _add_simulation_arguments(p) -> None:
    """The optimiser, and how the logs are simulated: step, interpolation, pieces, shooting,
    free initial states."""
    p.add_argument("--optimizer", choices=("lm", "bfgs"), default="lm",
                   help="lm: Levenberg-Marquardt (default); bfgs: jax.scipy BFGS")
    p.add_argument("--gradient", choices=("forward", "reverse"), default="forward",
                   help="BFGS gradient: forward mode J^T r (default) or reverse mode")
    p.add_argument("--dt", default="auto",
                   help="the fit's step [s] (RK4), or auto (default): the largest IMEX step "
                   "that meets --tol on the logs' inputs, dividing their sample interval")
    p.add_argument("--method", choices=("rk4", "imex"), default=None,
                   help="the integrator with a given --dt (default rk4; imex: stable where "
                   "stiff thrusters limit RK4's step, e.g. the T200's 2-3 ms)")
    common.add_tol_argument(p)
    p.add_argument("--workers", default="1", metavar="N",
                   help="split the logs into up to N groups balanced by duration, simulated and "
                   "linearised in N threads (one core each): about N times faster per "
                   "iteration on N free cores, at a compile per group; auto: the usable "
                   "cores (default 1)")
    p.add_argument(
        "--interpolation",
        choices=("cubic", "linear"),
        default="cubic",
        help="for samples between RK4 steps (default cubic)",
    )
    p.add_argument(
        "--piece",
        type=float,
        default=5.0,
        help="logs are simulated in pieces of this many seconds (default 5)",
    )
    p.add_argument(
        "--segment",
        type=float,
        default=None,
        help="multiple shooting: segments of this many seconds with free initial "
        "states tied by continuity (default: single shooting)",
    )
    p.add_argument(
        "--free-initial",
        default="auto",
        metavar="NAMES",
        help="initial state elements to fit in every log: names (xdot, psi, "
        "Omega1, ...) or all, pose, velocities, body, thrusters, none (default auto: the "
        "pose and velocities of every free-swimming log)",
    )
    p.add_argument(
        "--initial-window",
        type=float,
        default=0.25,
        help="a channel's sample within this many seconds of a log's start gives its initial "
        "value (default 0.25)",
    )
    p.add_argument(
        "--bias",
        default="none",
        metavar="CHANNELS",
        help="channels with a constant per-log offset fitted in every log that measures them: "
        "p, q, r, ax, ay, az, depth, or gyro (p q r), accelerometer (ax ay az), imu (both), "
        "none (default)",
    )
    p.add_argument(
        "--skip",
        default="",
        metavar="CHANNELS",
        help="measured channels to leave out of the fit, comma-separated (e.g. ax,ay,az)",
    )
    p.add_argument(
        "--time-offset",
        type=float,
        default=None,
        metavar="S",
        help="the measurements are stamped S seconds later than the commands (a sample at t "
        "is compared with the simulation at t - S; default: the vehicle's [instruments] "
        "time_offset, else 0)",
    )

def _add_search_arguments(p) -> None:
    """When the fit stops, its global stage and its noise rounds."""
    p.add_argument("--max-iterations", type=int, default=500,
                   help="iteration limit of each final fit (default 500; the fit stops on "
                   "convergence)")
    p.add_argument("--time-limit", type=float, default=1800.0,
                   help="seconds after which the fit stops, NOT converged (default 1800)")
    p.add_argument("--global-starts", type=int, default=24,
                   help="random starts of the global stage, tried when the local fit does not "
                   "reach the data's noise (default 24; 0: none)")
    p.add_argument("--no-continuation", action="store_true",
                   help="fit the whole logs at once (default: their first 4, 8, 16 ... s first)")
    p.add_argument("--seed", type=common.seed_argument, default=0,
                   help="of the global stage's draws")
    p.add_argument(
        "--noise-rounds",
        type=int,
        default=3,
        help="refits while estimating the noise of channels whose data show none from the "
        "residuals (default 3); channels with a given or visible noise keep it",
    )

def _add_verdict_arguments(p) -> None:
    """Identifiability thresholds, starting values, overrides and the --truth comparison."""
    p.add_argument(
        "--rse-threshold",
        type=float,
        default=0.02,
        help="relative std error above which a value is not identifiable (default 0.02: "
        "an identifiable value is then known to about 6%% at 3 std errors)",
    )
    p.add_argument(
        "--corr-threshold",
        type=float,
        default=0.95,
        help="|correlation| above which both values are not identifiable (default 0.95)",
    )
    p.add_argument(
        "--start",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="start a free parameter from VALUE instead of the vehicle's",
    )
    common.add_set_argument(p)
    p.add_argument(
        "--truth",
        metavar="VEHICLE",
        help="synthetic studies: compare the fit with this vehicle (report + table)",
    )

def _add_output_arguments(p) -> None:
    """The files written and what is printed."""
    p.add_argument("--out", help="fitted vehicle TOML to write")
    p.add_argument("--report", help="fit.json to write")
    p.add_argument(
        "--plot", help="overview figure; one figure per log is written beside it (NAME-<log>.png)"
    )
    common.add_yes_argument(p)
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")


class _Options(NamedTuple):
    """The parsed values of the repeatable NAME=VALUE options and --free-initial."""

    bounds: dict
    transforms: dict
    noise: dict
    start: dict
    free_initial: tuple
    bias: tuple


def run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    check_options(args)
    opts = parse_options(args)

    from auvjax.logfile import log_warnings
    from auvjax.vehicle import load_vehicle
    from identification import read_log
    from identification.parameters import ParameterSpace
    from identification.settings import expand_state_names

    vehicle = common.load_vehicle_with_overrides(args.vehicle, args.set)
    truth = load_vehicle(args.truth) if args.truth else None
    check_distinct_logs(args.logs)
    logs = [read_log(path, vehicle) for path in args.logs]
    if args.skip:
        skip = [c.strip() for c in args.skip.split(",") if c.strip()]
        logs = [log.without([c for c in skip if c in log.channels]) for log in logs]
    check_output_paths(args, logs)
    for log in logs:
        for line in log_warnings(log, vehicle.name):
            common.warn(f"{log.path}: {line}")
    elements = expand_state_names(opts.free_initial, vehicle.n_thrusters, vehicle.attitude)
    space = ParameterSpace(vehicle, args.free, tie=args.tie, bounds=opts.bounds,
                           transforms=opts.transforms)
    check_start(vehicle, space, opts.start)
    check_truth(args.truth, truth, space)
    check_data(args, logs, space, elements, opts.noise, vehicle.n_thrusters)
    common.enable_compilation_cache()
    say = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    method = choose_step(args, opts, vehicle, logs, space, elements, say)
    result = run_fit(args, opts, vehicle, logs, method, say)
    written = write_outputs(args, result, truth)
    if not args.quiet:
        print_result(result, truth, written, t_start)
    return 0 if result.converged else 1


def check_options(args: argparse.Namespace) -> None:
    """--dt (a number or auto: made a float or "auto" in ``args``) and the numeric options."""
    if str(args.dt).strip().lower() == "auto":
        args.dt = "auto"
    else:
        try:
            args.dt = float(args.dt)
        except ValueError:
            raise UserError(f"--dt must be a positive number of seconds or auto, got "
                            f"{args.dt!r}") from None
    for name in ("dt", "piece", "initial_window"):
        v = getattr(args, name)
        if v == "auto" and name == "dt":
            continue
        if not (math.isfinite(v) and v > 0):
            raise UserError(f"--{name.replace('_', '-')} must be a positive number, got {v!r}")
    if args.time_offset is not None and (not math.isfinite(args.time_offset)
                                         or abs(args.time_offset) > 10.0):
        raise UserError(f"--time-offset must be a number of seconds within +-10, got "
                        f"{args.time_offset!r}")
    if args.segment is not None and not (math.isfinite(args.segment) and args.segment > 0):
        raise UserError(f"--segment must be a positive number, got {args.segment!r}")
    workers(args.workers)
    if args.method is not None and args.dt == "auto":
        raise UserError("--method goes with a given --dt (--dt auto chooses the method too)")
    if args.max_iterations < 1 or args.noise_rounds < 1:
        raise UserError("--max-iterations and --noise-rounds must be at least 1")
    if not (math.isfinite(args.time_limit) and args.time_limit > 0):
        raise UserError(f"--time-limit must be a positive number, got {args.time_limit!r}")
    if args.global_starts < 0:
        raise UserError(f"--global-starts must be 0 or more, got {args.global_starts}")
    if not 0 < args.rse_threshold or not 0 < args.corr_threshold <= 1:
        raise UserError("--rse-threshold must be > 0 and --corr-threshold in (0, 1]")


def parse_options(args: argparse.Namespace) -> _Options:
    """--bound, --transform, --noise, --start and --free-initial, parsed."""
    return _Options(
        bounds=common.assignments(args.bound, "bound", _bound),
        transforms=common.assignments(args.transform, "transform", str),
        noise=common.assignments(args.noise, "noise", common.finite_number),
        start=common.assignments(args.start, "start", common.finite_number),
        free_initial=tuple(n.strip() for n in args.free_initial.split(",") if n.strip()),
        bias=common.bias_channels(args.bias),
    )



def choose_step(args: argparse.Namespace, opts: _Options, vehicle, logs, space, elements,
                say) -> str:
    """The fit's method; with --dt auto, the step chosen on the logs' inputs (set in
    ``args.dt``) and the memory check at that step."""
    if args.dt != "auto":
        return args.method or "rk4"
    from auvjax.stepsize import DT_MAX, StepError, parse_tol
    from identification.steps import choose_fit_step

    n_samples = sum(int(np.count_nonzero(~np.isnan(y))) for log in logs
                    for y in log.channels.values())
    n_free = space.n + sum(len(elements) for log in logs if log.mode == "free")
    # before the step is probed on the logs: at the largest step auto may take, the least
    # memory any choice needs (a time column in microseconds is a million times longer)
    check_memory(args, logs, n_free, n_samples, vehicle.n_thrusters, dt=DT_MAX)
    ahead = _compile_ahead(args, opts, vehicle, logs)
    try:
        args.dt, method, _ = choose_fit_step(vehicle, logs, parse_tol(args.tol), say)
    except StepError as exc:  # (a run that diverges at every step: exit status 1)
        raise type(exc)(f"{', '.join(str(p) for p in args.logs)}: {exc}") from None
    check_memory(args, logs, n_free, n_samples, vehicle.n_thrusters)
    if ahead is not None and ahead[0] == (args.dt, method):
        ahead[1].join()  # the fit then finds its programs compiled
    return method


def _compile_ahead(args, opts: _Options, vehicle, logs):
    """((dt, method) guessed, thread): the fit's programs for the first step the choice tries,
    compiled while it probes (one core each); None where it probes nothing (bench logs)."""
    from identification.fit import compile_ahead
    from identification.steps import first_candidate

    dt = first_candidate(logs)
    if dt is None:
        return None
    thread = compile_ahead(vehicle, logs, args.free, tie=args.tie, bounds=opts.bounds,
                           transforms=opts.transforms, noise=opts.noise,
                           settings=fit_settings(args, opts, dt, "rk4"))
    return (dt, "rk4"), thread


def fit_settings(args: argparse.Namespace, opts: _Options, dt: float, method: str):
    """The fit's :class:`~identification.objective.Settings` from the options."""
    from identification import Settings

    return Settings(dt=dt, method=method, interpolation=args.interpolation, piece=args.piece,
                    segment=args.segment, free_initial=opts.free_initial,
                    initial_window=args.initial_window, bias=opts.bias,
                    time_offset=args.time_offset, workers=workers(args.workers))


def workers(text: str) -> int:
    """``--workers``: a whole number >= 1, or auto (the cores this process may use)."""
    if text == "auto":
        try:
            return max(len(os.sched_getaffinity(0)), 1)
        except AttributeError:  # not on Linux
            return max(os.cpu_count() or 1, 1)
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise UserError(f"--workers {text}: expected a whole number >= 1 or auto")
    return n


def run_fit(args: argparse.Namespace, opts: _Options, vehicle, logs, method: str, say):
    """:func:`identification.fit` with the command's options."""
    from identification import fit

    settings = fit_settings(args, opts, args.dt, method)
    return fit(
        vehicle,
        logs,
        args.free,
        tie=args.tie,
        bounds=opts.bounds,
        transforms=opts.transforms,
        noise=opts.noise,
        optimizer=args.optimizer,
        settings=settings,
        max_iterations=args.max_iterations,
        time_limit=args.time_limit,
        global_starts=args.global_starts,
        continuation=not args.no_continuation,
        seed=args.seed,
        noise_rounds=args.noise_rounds,
        rse_threshold=args.rse_threshold,
        corr_threshold=args.corr_threshold,
        gradient=args.gradient,
        start=opts.start or None,
        progress=say,
    )


def check_distinct_logs(paths) -> None:
    """Each log once, and no two with the same file name (the report, the per-log figures and
    the free initial states are keyed by it)."""
    seen: dict[str, str] = {}
    for p in paths:
        key = Path(p).stem
        if key in seen:
            same = common.same_file(p, seen[key])
            what = "the same log given twice" if same else "another log has the same name"
            raise UserError(f"{p}: {what} ({seen[key]}); give each log once, under its own "
                            "file name")
        seen[key] = str(p)


def check_truth(name, truth, space) -> None:
    """Every fitted path exists in the --truth vehicle (else the comparison would fail after
    the fit, with some outputs written)."""
    from auvjax.vehicle import get_value

    if truth is None:
        return
    for path in space.paths:
        try:
            get_value(truth, path)
        except UserError as exc:
            raise UserError(f"--truth {name}: {exc}") from None


def write_outputs(args: argparse.Namespace, result, truth) -> list[str]:
    """--out (only a vehicle that loading would accept), --report, --plot: the files written."""
    from identification.report import save_fitted_vehicle, write_report

    if args.out:  # never write a vehicle file that loading it would refuse
        from auvjax.vehicle import VehicleError, check_vehicle

        try:
            check_vehicle(result.vehicle, "fitted vehicle")
        except VehicleError as exc:
            raise FittedVehicleError(
                f"{exc}; the fit ended outside the vehicle-file rules, so nothing is written "
                "(bound the value with --bound, or check the data)"
            ) from None
    written = []
    if args.out:
        save_fitted_vehicle(result, args.out)
        written.append(args.out)
    if args.report:
        write_report(result, args.report, truth)
        written.append(args.report)
    if args.plot:
        from identification.plots import plot_fit

        written += [str(p) for p in plot_fit(result, args.plot, truth)]
    return written


def print_result(result, truth, written: list[str], t_start: float) -> None:
    """The summary tables, warnings, the fit's outcome and timing, the files written."""
    from identification.fit_statistics import correlated_residuals_note
    from identification.report import format_summary

    print(format_summary(result, truth))
    for w in result.warnings:
        print(f"warning: {w}")
    for n in result.correlation_notes:
        print(f"note: correlated: {n.text}")
    for n in correlated_residuals_note(result.residual_correlation):
        print(f"note: {n}")
    print(
        f"fit: {'converged' if result.converged else 'NOT converged'} ({result.message}); "
        f"{result.iterations} iterations, cost {result.cost:.8g}; "
        f"{result.wall_time_s:.1f} s (compile {result.compile_time_s:.1f} s); command total "
        f"{time.perf_counter() - t_start:.1f} s after imports"
    )
    for w in written:
        print(f"wrote {w}")


def check_output_paths(args: argparse.Namespace, logs) -> None:
    """--out, --report, --plot and the per-log figures beside it: writable, distinct, and
    none of them an input (the vehicle, a log, --truth)."""
    outputs = [("--out", args.out), ("--report", args.report), ("--plot", args.plot, "plot")]
    if args.plot:
        from identification.plots import log_figure_path

        outputs += [("--plot", str(log_figure_path(args.plot, log.name)), "plot") for log in logs]
    common.check_outputs(
        outputs,
        inputs=[
            ("the vehicle file", common.vehicle_input(args.vehicle)),
            ("the --truth vehicle", common.vehicle_input(args.truth)),
            *(("a log", path) for path in args.logs),
        ],
    )


def check_start(vehicle, space, start) -> None:
    """--start values: free parameters, inside their transform's domain and bounds, and
    within the vehicle-file rules (drag.cd >= 0, ...)."""
    from auvjax.errors import UserError
    from auvjax.vehicle import VehicleError, check_values

    params = {p.name: p for p in space.params}
    for name, value in start.items():
        where = f"--start {name}={value:g}"
        if name not in params:
            raise UserError(f"{where}: not a free parameter ({', '.join(params)})")
        p = params[name]
        try:
            check_values(vehicle, {path: value for path in p.paths})
        except VehicleError as exc:
            raise UserError(f"{where}: {exc}") from None
        lo, hi = p.lower, p.upper
        domain = None
        if p.transform in ("log", "softplus") and lo is not None and not value > lo:
            domain = f"above {lo:g}"
        elif p.transform == "upper" and hi is not None and not value < hi:
            domain = f"below {hi:g}"
        elif p.transform == "bounded" and not lo < value < hi:
            domain = f"strictly inside ({lo:g}, {hi:g})"
        if domain:
            raise UserError(f"{where}: must be {domain} (the {p.transform} transform of {name})")


def check_data(args: argparse.Namespace, logs, space, elements, noise, n_thrusters) -> None:
    """Refuse logs too short to fit: fewer samples than free values, or a channel whose noise
    must be estimated (no --noise) with too few evenly spaced samples to estimate it; and a
    fit too big for this machine's memory."""
    from auvjax.errors import UserError
    from auvjax.logfile import noise_differences

    n_samples = sum(int(np.count_nonzero(~np.isnan(y))) for log in logs
                    for y in log.channels.values())
    n_initial = 0
    for log in logs:
        if log.mode == "free":
            n_initial += len(elements)
        else:
            own = {f"{c}{k + 1}" for k in log.thrusters for c in ("Ua", "Omega")}
            n_initial += len([e for e in elements if e in own])
    n_free = space.n + n_initial
    if n_samples <= n_free:
        raise UserError(
            f"{', '.join(args.logs)}: {n_samples} measured samples for {n_free} free values "
            f"({space.n} coefficients + {n_initial} initial-state entries): too few to fit; "
            "give longer logs, fewer --free values or --free-initial none"
        )
    channels = dict.fromkeys(c for log in logs for c in log.channels)
    for key, value in noise.items():  # a given noise must be usable
        if not value > 0:
            raise UserError(f"--noise {key}={value:g}: must be > 0")
        if not any(c == key or (c.startswith(key) and c[len(key):].isdigit()) for c in channels):
            raise UserError(f"--noise {key}: no such channel in the logs ({', '.join(channels)})")
    given = list(noise)
    for c in channels:
        if any(c == k or (c.startswith(k) and c[len(k):].isdigit()) for k in given):
            continue
        n_diff = sum(noise_differences(log, c) for log in logs)
        if n_diff < MIN_NOISE_DIFFERENCES:
            where = [log.path for log in logs if c in log.channels]
            n_c = sum(int(np.count_nonzero(~np.isnan(log.channels[c])))
                      for log in logs if c in log.channels)
            raise UserError(
                f"{', '.join(where)}: column {c!r}: {n_c} samples give {n_diff} third "
                f"differences of evenly spaced samples, too few to estimate its noise (at least "
                f"{MIN_NOISE_DIFFERENCES}); give --noise {c}=STD or a longer log"
            )
    if isinstance(args.dt, float):  # --dt auto: checked once the step is chosen
        check_memory(args, logs, n_free, n_samples, n_thrusters)


def check_memory(args, logs, n_free: int, n_samples: int, n_thrusters: int,
                 dt: float | None = None) -> None:
    """Memory: the states of every step (at ``dt``, default ``--dt``) with one tangent per free
    value, the Jacobian; a refusal says how long the longest log is, in case its time column is
    not in seconds."""
    step = args.dt if dt is None else dt
    steps = sum(log.duration / step for log in logs)  # (float: a span of 1e300 s is inf steps)
    n_state = st.size(n_thrusters)
    nbytes = 8.0 * (steps * n_state * (1 + n_free) + 3 * n_samples * n_free)
    longest = max(logs, key=lambda log: log.duration)
    at = f"--dt {step:g}" if dt is None else f"dt {step:g} s, the largest --dt auto takes"
    hint = (f"; {longest.path} spans {longest.duration / 3600:.3g} h in {len(longest.t):,} rows:"
            " is its time column in seconds?" if longest.duration > 86400 else "")
    common.check_cost(f"the logs ({steps:.4g} steps at {at}, {n_free} free values{hint})", 0.0,
                      nbytes, args.yes)
