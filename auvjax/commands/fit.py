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

from auvjax.commands import common

HELP = "fit vehicle / thruster coefficients to tank and bench logs"

# XLA:CPU runs a while loop's body as separate kernels ("thunks"), each dispatched at a fixed
# cost, unless its small-loop pass folds the whole loop into one kernel; the pass only takes
# loops below this many bytes (default 1 kB). A fit's loops (the RK4 scan and its forward-mode
# tangents) are far above that, and folding them made a Jacobian 2.5-8x faster on the 2-core
# machine (residuals 2-4x), so `auvjax fit` raises the limit for its own process unless
# XLA_FLAGS already sets it.
_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold"
_LOOP_BYTES = 1_000_000_000


def compile_loops_as_kernels() -> None:
    """Add the small-while-loop option to XLA_FLAGS (effective if no JAX array exists yet)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if _LOOP_OPTION in flags:
        return
    key = "--xla_backend_extra_options="
    if key in flags:
        flags = flags.replace(key, f"{key}{_LOOP_OPTION}={_LOOP_BYTES},", 1)
    else:
        flags = f"{flags} {key}{_LOOP_OPTION}={_LOOP_BYTES}".strip()
    os.environ["XLA_FLAGS"] = flags


def _assignments(items, what: str, parse):
    """["a=1", "b=2,c=3"] -> {"a": parse("1"), ...}."""
    from auvjax.errors import UserError

    out = {}
    for item in items:
        for part in item.split(",") if what != "bound" else [item]:
            part = part.strip()
            if not part:
                continue
            if "=" not in part:
                raise UserError(f"--{what} {part!r}: expected NAME=VALUE")
            key, text = part.split("=", 1)
            try:
                out[key.strip()] = parse(text.strip())
            except ValueError as exc:
                raise UserError(f"--{what} {part!r}: {exc}") from None
    return out


def _number(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError("must be finite")
    return v


def _bound(text: str):
    """``LO:HI`` with either side optional -> (lo | None, hi | None)."""
    if ":" not in text:
        raise ValueError("expected LOWER:UPPER (either side may be empty)")
    lo, hi = text.split(":", 1)
    return (_number(lo) if lo.strip() else None, _number(hi) if hi.strip() else None)


def register(sub) -> None:
    p = sub.add_parser("fit", help=HELP, description=HELP + ".")
    common.add_vehicle_argument(p)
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
    p.add_argument(
        "--optimizer",
        choices=("lm", "bfgs"),
        default="lm",
        help="lm: Levenberg-Marquardt (default); bfgs: jax.scipy BFGS",
    )
    p.add_argument(
        "--gradient",
        choices=("forward", "reverse"),
        default="forward",
        help="BFGS gradient: forward mode J^T r (default) or reverse mode",
    )
    p.add_argument("--dt", type=float, default=2e-3,
                   help="RK4 step of the fit [s] (default 0.002; choose it to divide the "
                   "sample interval so that samples read the simulation exactly)")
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
    p.add_argument("--seed", type=int, default=0, help="of the global stage's draws")
    p.add_argument(
        "--noise-rounds",
        type=int,
        default=3,
        help="refits while estimating the noise of channels whose data show none from the "
        "residuals (default 3); channels with a given or visible noise keep it",
    )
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
    p.add_argument("--out", help="fitted vehicle TOML to write")
    p.add_argument("--report", help="fit.json to write")
    p.add_argument(
        "--plot", help="overview figure; one figure per log is written beside it (NAME-<log>.png)"
    )
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from auvjax.errors import UserError

    compile_loops_as_kernels()
    t_start = time.perf_counter()
    for name in ("dt", "piece", "initial_window"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise UserError(f"--{name.replace('_', '-')} must be a positive number, got {v!r}")
    if args.segment is not None and not (math.isfinite(args.segment) and args.segment > 0):
        raise UserError(f"--segment must be a positive number, got {args.segment!r}")
    if args.max_iterations < 1 or args.noise_rounds < 1:
        raise UserError("--max-iterations and --noise-rounds must be at least 1")
    if not (math.isfinite(args.time_limit) and args.time_limit > 0):
        raise UserError(f"--time-limit must be a positive number, got {args.time_limit!r}")
    if args.global_starts < 0:
        raise UserError(f"--global-starts must be 0 or more, got {args.global_starts}")
    if not 0 < args.rse_threshold or not 0 < args.corr_threshold <= 1:
        raise UserError("--rse-threshold must be > 0 and --corr-threshold in (0, 1]")

    bounds = _assignments(args.bound, "bound", _bound)
    transforms = _assignments(args.transform, "transform", str)
    noise = _assignments(args.noise, "noise", _number)
    start = _assignments(args.start, "start", _number)
    free_initial = tuple(n.strip() for n in args.free_initial.split(",") if n.strip())

    from auvjax.vehicle import load_vehicle
    from identification import Settings, fit, read_log
    from identification.objective import expand_state_names
    from identification.parameters import ParameterSpace

    vehicle = common.load_vehicle_with_overrides(args.vehicle, args.set)
    truth = load_vehicle(args.truth) if args.truth else None
    logs = [read_log(path, vehicle) for path in args.logs]
    expand_state_names(free_initial, vehicle.n_thrusters)
    ParameterSpace(vehicle, args.free, tie=args.tie, bounds=bounds, transforms=transforms)
    settings = Settings(
        dt=args.dt,
        interpolation=args.interpolation,
        piece=args.piece,
        segment=args.segment,
        free_initial=free_initial,
        initial_window=args.initial_window,
    )
    common.enable_compilation_cache()
    say = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    result = fit(
        vehicle,
        logs,
        args.free,
        tie=args.tie,
        bounds=bounds,
        transforms=transforms,
        noise=noise,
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
        start=start or None,
        progress=say,
    )

    from identification.report import format_summary, save_fitted_vehicle, write_report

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
    if not args.quiet:
        print(format_summary(result, truth))
        for w in result.warnings:
            print(f"warning: {w}")
        print(
            f"fit: {'converged' if result.converged else 'NOT converged'} ({result.message}); "
            f"{result.iterations} iterations, cost {result.cost:.8g}; "
            f"{result.wall_time_s:.1f} s (compile {result.compile_time_s:.1f} s); command total "
            f"{time.perf_counter() - t_start:.1f} s after imports"
        )
        for w in written:
            print(f"wrote {w}")
    return 0 if result.converged else 1
