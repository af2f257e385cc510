"""The options of ``auvjax fit``: the logs and what is fitted, how the logs are simulated,
when the search stops, the identifiability verdicts and the outputs (``auvjax.commands.fit``
parses and checks them)."""

from __future__ import annotations

import argparse

from auvjax.commands import arguments, budget

__all__ = ["add_arguments"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Every option of ``auvjax fit``, in the order ``--help`` lists them."""
    arguments.add_vehicle_argument(p)
    _add_problem_arguments(p)
    _add_simulation_arguments(p)
    _add_log_arguments(p)
    _add_search_arguments(p)
    _add_verdict_arguments(p)
    _add_output_arguments(p)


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
    arguments.add_tol_argument(p)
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


def _add_log_arguments(p) -> None:
    """What of the logs is fitted besides the coefficients: initial states, per-log biases,
    the channels left out and the measurements' time stamps."""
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
    p.add_argument("--seed", type=arguments.seed_argument, default=0,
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
    arguments.add_set_argument(p)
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
    budget.add_yes_argument(p)
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
