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
from auvjax import xla
from auvjax.commands import arguments, budget, fit_arguments, outputs
from auvjax.errors import UserError
from auvjax.textparse import finite_number, interval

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
    return interval(text, open_ends=True)


def register(sub) -> None:
    p = sub.add_parser("fit", help=HELP, description=HELP + ".")
    fit_arguments.add_arguments(p)
    p.set_defaults(func=run)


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
    from auvjax.vehicle_file import load_vehicle
    from identification import read_log
    from identification.parameters import ParameterSpace
    from identification.settings import expand_state_names

    vehicle = arguments.load_vehicle_with_overrides(args.vehicle, args.set)
    truth = load_vehicle(args.truth) if args.truth else None
    check_distinct_logs(args.logs)
    logs = [read_log(path, vehicle) for path in args.logs]
    if args.skip:
        skip = [c.strip() for c in args.skip.split(",") if c.strip()]
        logs = [log.without([c for c in skip if c in log.channels]) for log in logs]
    check_output_paths(args, logs)
    for log in logs:
        for line in log_warnings(log, vehicle.name):
            arguments.warn(f"{log.path}: {line}")
    elements = expand_state_names(opts.free_initial, vehicle.n_thrusters, vehicle.attitude)
    space = ParameterSpace(vehicle, args.free, tie=args.tie, bounds=opts.bounds,
                           transforms=opts.transforms)
    check_start(vehicle, space, opts.start)
    check_truth(args.truth, truth, space)
    check_data(args, logs, space, elements, opts.noise, vehicle.n_thrusters)
    xla.enable_compilation_cache()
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
        bounds=arguments.assignments(args.bound, "bound", _bound),
        transforms=arguments.assignments(args.transform, "transform", str),
        noise=arguments.assignments(args.noise, "noise", finite_number),
        start=arguments.assignments(args.start, "start", finite_number),
        free_initial=tuple(n.strip() for n in args.free_initial.split(",") if n.strip()),
        bias=arguments.bias_channels(args.bias),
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
    """The fit's :class:`~identification.settings.Settings` from the options."""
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
            same = outputs.same_file(p, seen[key])
            what = "the same log given twice" if same else "another log has the same name"
            raise UserError(f"{p}: {what} ({seen[key]}); give each log once, under its own "
                            "file name")
        seen[key] = str(p)


def check_truth(name, truth, space) -> None:
    """Every fitted path exists in the --truth vehicle (else the comparison would fail after
    the fit, with some outputs written)."""
    from auvjax.fields import get_value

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
        from auvjax.vehicle import VehicleError
        from auvjax.vehicle_file import check_vehicle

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
    files = [("--out", args.out), ("--report", args.report), ("--plot", args.plot, "plot")]
    if args.plot:
        from identification.plots import log_figure_path

        files += [("--plot", str(log_figure_path(args.plot, log.name)), "plot") for log in logs]
    outputs.check_outputs(
        files,
        inputs=[
            ("the vehicle file", outputs.vehicle_input(args.vehicle)),
            ("the --truth vehicle", outputs.vehicle_input(args.truth)),
            *(("a log", path) for path in args.logs),
        ],
    )


def check_start(vehicle, space, start) -> None:
    """--start values: free parameters, inside their transform's domain and bounds, and
    within the vehicle-file rules (drag.cd >= 0, ...)."""
    from auvjax.errors import UserError
    from auvjax.fields import check_values
    from auvjax.vehicle import VehicleError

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
    budget.check_cost(f"the logs ({steps:.4g} steps at {at}, {n_free} free values{hint})", 0.0,
                      nbytes, args.yes)
