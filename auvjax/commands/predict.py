"""``auvjax predict VEHICLE LOG.csv --window W --out PRED.csv [--report R.json] [--plot P.png]``

Open-loop prediction of a log from its logged inputs (voltages or pulse-width commands), the
first W seconds of its measurements giving the initial state and the sensors' biases
(:mod:`identification.predict`); every measured channel predicted at its own sample times,
scored per channel over t >= W as the System Identification Toolbox's ``compare`` does:
Fit = 100 (1 - ||y - yhat|| / ||y - mean(y)||).
"""

from __future__ import annotations

import argparse
import math
import time

from auvjax import xla
from auvjax.commands import arguments, outputs
from auvjax.errors import UserError
from auvjax.textparse import finite_number

HELP = "predict a log open loop from its inputs and its first seconds, scored per channel"


def register(sub) -> None:
    p = sub.add_parser("predict", help=HELP, description=HELP + ".")
    arguments.add_vehicle_argument(p)
    p.add_argument("log", metavar="LOG.csv", help="a free-mode log (formats.md)")
    p.add_argument("--window", type=float, default=2.0, metavar="W",
                   help="seconds of the log's start whose samples give the initial state and "
                   "the biases (default 2); the score is over t >= W")
    p.add_argument("--out", help="predicted channels to write (CSV: t and each measured "
                   "channel at its sample times)")
    p.add_argument("--report", help="JSON report to write (scores, initial state, biases)")
    p.add_argument("--plot", help="figure to write: prediction over the data, per channel")
    p.add_argument("--bias", default="auto", metavar="CHANNELS",
                   help="channels whose constant offset the window estimates: auto (default: "
                   "the gyro and accelerometer channels the log has, less those whose offset "
                   "the vehicle's [instruments] gives), none, or names as auvjax fit --bias "
                   "takes them")
    p.add_argument("--noise", action="append", default=[], metavar="CHANNEL=STD",
                   help="noise std weighting a channel in the window's estimate (default: "
                   "from the window's data)")
    p.add_argument("--dt", default="auto", help="the step [s] (IMEX), or auto (default: as "
                   "auvjax fit --dt auto chooses it on the log's inputs)")
    p.add_argument("--tol", default="0.05,0.05", metavar="POS,ANG",
                   help="--dt auto's accuracy target [m, rad] (default 0.05,0.05: a real "
                   "log's prediction is judged at the model's error, not at the millimetre a "
                   "fit of simulated logs needs)")
    p.add_argument("--time-offset", type=float, default=None, metavar="S",
                   help="the measurements are stamped S seconds later than the commands "
                   "(default: the vehicle's [instruments] time_offset, else 0)")
    arguments.add_set_argument(p)
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    from identification import read_log
    from identification.predict import default_bias, predict
    from identification.settings import Settings

    if not (math.isfinite(args.window) and args.window > 0):
        raise UserError(f"--window must be a positive number of seconds, got {args.window!r}")
    if args.time_offset is not None and (not math.isfinite(args.time_offset)
                                         or abs(args.time_offset) > 10.0):
        raise UserError(f"--time-offset must be a number of seconds within +-10, got "
                        f"{args.time_offset!r}")
    noise = arguments.assignments(args.noise, "noise", finite_number)
    vehicle = arguments.load_vehicle_with_overrides(args.vehicle, args.set)
    bias = default_bias(vehicle) if args.bias.strip() == "auto" else arguments.bias_channels(
        args.bias)
    log = read_log(args.log, vehicle)
    if log.mode != "free":
        raise UserError(f"{args.log}: predict takes free-swimming logs, this one is "
                        f"mode {log.mode!r}")
    if not args.window < log.duration:
        raise UserError(f"--window {args.window:g}: the log spans only {log.duration:g} s")
    outputs.check_outputs(
        [("--out", args.out), ("--report", args.report), ("--plot", args.plot, "plot")],
        inputs=[("the vehicle file", outputs.vehicle_input(args.vehicle)), ("the log", args.log)])
    xla.enable_compilation_cache()
    say = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    dt, method = _step(args, vehicle, log, say)
    settings = Settings(dt=dt, method=method, time_offset=args.time_offset)
    say(f"predict: {log.name}, {log.duration:g} s; initial state and biases "
        f"({', '.join(c for c in bias if c in log.channels) or 'none'}) from the first "
        f"{args.window:g} s; dt = {dt:g} s ({method})")
    pred = predict(vehicle, log, args.window, settings=settings, bias=bias, noise=noise,
                   progress=say)
    _write(args, vehicle, pred)
    if not args.quiet:
        _print(pred, time.perf_counter() - t_start)
    if not pred.ok:
        arguments.warn(pred.message)
        return 1
    return 0


def _step(args, vehicle, log, say) -> tuple[float, str]:
    """(dt, method): --dt, or the fit's automatic choice on the log's inputs."""
    if str(args.dt).strip().lower() != "auto":
        try:
            dt = float(args.dt)
        except ValueError:
            dt = math.nan
        if not (math.isfinite(dt) and dt > 0):
            raise UserError(f"--dt must be a positive number of seconds or auto, got "
                            f"{args.dt!r}")
        return dt, "imex"
    from auvjax.stepsize import StepError, parse_tol
    from identification.steps import choose_fit_step

    try:
        dt, method, _ = choose_fit_step(vehicle, [log], parse_tol(args.tol), say)
    except StepError as exc:
        raise UserError(f"{args.log}: {exc}") from None
    return dt, method


def _write(args, vehicle, pred) -> None:
    from identification.report import write_prediction

    if args.out:
        from auvjax.logwriter import write_log

        cols, meta = _table(pred, vehicle)
        write_log(args.out, cols, meta)
    if args.report:
        write_prediction(pred, args.report)
    if args.plot:
        from identification.plots import plot_prediction

        plot_prediction(pred, args.plot)


def _table(pred, vehicle):
    """The prediction CSV's columns: t (the union of the channels' sample times) and each
    channel predicted at its own samples (empty elsewhere), and its metadata."""
    import numpy as np

    t = np.unique(np.concatenate([p["t"] for p in pred.channels.values()]))
    cols = {"t": t}
    for c, p in pred.channels.items():
        col = np.full(t.shape, np.nan)
        col[np.searchsorted(t, p["t"])] = p["yhat"]
        cols[c] = col
    meta = {"mode": "prediction", "vehicle": vehicle.name, "log": pred.log.path,
            "window": f"{pred.window:g}"}
    meta.update({f"fit_{c}": f"{s.fit_percent:.4g}" for c, s in pred.scores.items()})
    return cols, meta


def _print(pred, wall: float) -> None:
    print(f"Fit over t >= {pred.window:g} s (100 (1 - |y - yhat| / |y - mean y|)):")
    for c, s in pred.scores.items():
        print(f"  {c:>6}: {s.fit_percent:7.2f} %  (rmse {s.rmse:.4g}, {s.n} samples)")
    biases = [s for s in pred.start if s.name.startswith("bias[")]
    if biases:
        print("  biases from the window: " + ", ".join(
            f"{s.name.split('.')[-1]} {s.value:+.4g}" for s in biases))
    print(f"predict: {wall:.1f} s")
