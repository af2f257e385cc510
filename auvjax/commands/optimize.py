"""``auvjax optimize [VEHICLE] --scenario surge --design FIELD=LOWER:UPPER ... --objective pitch=1``

Design by gradient (``auvjax.design.gradient``): BFGS over the design variables within their bounds,
the gradient of the objective taken through the whole simulated manoeuvre. ``--grid N`` also
evaluates the objective on an N-point-per-variable grid (one batched sweep; ``--grid 21,11``
gives each variable its count) and reports its
best point beside the optimiser's, the check that the optimiser found the better design.
"""

from __future__ import annotations

import argparse
import math
import time

from auvjax import xla
from auvjax.commands import arguments, outputs

HELP = "choose vehicle fields within bounds that minimise an objective of a manoeuvre (BFGS)"


def register(sub) -> None:
    from auvjax.design.gradient import TERMS

    terms = "; ".join(f"{k} [{u}]: {d}" for k, (u, d) in TERMS.items())
    p = arguments.scenario_parser(sub, "optimize", HELP)
    p.add_argument(
        "--design",
        action="append",
        default=[],
        metavar="FIELD=LOWER:UPPER[:START]",
        help="a design variable and its bounds; FIELD is a path, a glob or a comma list of "
        "paths tied to one value (thrusters.port.position[2],thrusters.starboard.position[2]); "
        "START defaults to the vehicle's value; repeatable",
    )
    p.add_argument(
        "--objective",
        action="append",
        default=[],
        metavar="TERM[=WEIGHT]",
        help=f"objective term and weight (default 1); the objective is the weighted sum. {terms}",
    )
    p.add_argument(
        "--objective-fn",
        action="append",
        default=[],
        metavar="MODULE:FUNCTION",
        help="extra objective fn(traj, vehicle) -> scalar (jax.numpy), added with "
        "weight 1; MODULE may be a file.py",
    )
    p.add_argument("--maxiter", type=int, default=40, help="BFGS iterations at most (default 40)")
    p.add_argument(
        "--gtol",
        type=float,
        default=1e-7,
        help="stop when the scaled gradient's largest component is below this",
    )
    p.add_argument(
        "--grid",
        metavar="N[,N...]",
        help="also evaluate the objective on N points per variable (or one count per "
        "variable, comma-separated) in one batched sweep and compare the grid's best with "
        "the optimiser's result",
    )
    p.add_argument("--out", help="write the optimised vehicle (TOML)")
    p.add_argument("--plot", help="figure of the search (PNG/SVG/PDF)")
    p.add_argument(
        "--devices",
        type=int,
        metavar="N",
        help="JAX devices for --grid; on CPU the number of host devices (default: cores)",
    )
    arguments.add_run_arguments(p)
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from auvjax.commands.sweep import setup_jax

    setup_jax(args)

    import jax.numpy as jnp

    from auvjax.design import gradient as ds

    t_start = time.perf_counter()
    vehicle = arguments.load_vehicle_with_overrides(args.vehicle, args.set).astype(jnp.float64)
    scenario = arguments.scenario_with_overrides(args, vehicle)
    outputs.check_run_outputs(
        args, *(("an --objective-fn file", f.rpartition(":")[0]) for f in args.objective_fn))
    variables = ds.parse_design(vehicle, args.design)
    fn = objective_and_limits(args)
    counts = grid_counts(args.grid, len(variables))
    xla.enable_compilation_cache()
    scenario = step_and_sizes(args, scenario, vehicle, len(variables), counts)
    res = ds.optimize(
        vehicle,
        scenario,
        variables,
        fn,
        maxiter=args.maxiter,
        gtol=args.gtol,
        progress=not args.quiet,
    )
    grid = None
    if counts:
        grid = ds.grid_search(
            vehicle,
            scenario,
            variables,
            fn,
            counts,
            devices=args.devices,
            progress=not args.quiet,
        )

    if args.out:
        write_design_vehicle(res, args.out, scenario, fn.__name__)
    if args.plot:
        from auvjax.design.plots import plot_design

        plot_design(
            res,
            grid,
            args.plot,
            f"{vehicle.name}: {scenario.name} ({scenario.duration:g} s), J = {fn.__name__}",
        )
    if not args.quiet:
        print(design_summary(res, grid, fn.__name__, time.perf_counter() - t_start))
        outputs.print_written(args, "out", "plot")
    return 0


def objective_and_limits(args: argparse.Namespace):
    """The objective of ``--objective`` and ``--objective-fn``, after checking them and the
    optimiser's limits (``--maxiter``, ``--gtol``)."""
    from auvjax.commands.sweep import load_function
    from auvjax.design import gradient as ds

    if not args.objective and not args.objective_fn:
        raise ds.DesignError("give --objective TERM[=WEIGHT] (repeatable) or --objective-fn")
    weights = ds.parse_objective(args.objective)
    extra = [load_function(f, "--objective-fn") for f in args.objective_fn]
    fn = ds.objective(weights, extra)
    if args.maxiter < 1:
        raise ds.DesignError(f"--maxiter must be >= 1, got {args.maxiter}")
    if not args.gtol > 0:
        raise ds.DesignError(f"--gtol must be > 0, got {args.gtol}")
    return fn


def step_and_sizes(args, scenario, vehicle, n_variables: int, counts):
    """The scenario at its step (as given, or the largest RK4 step meeting --tol on the
    starting design), after checking the run's (and the grid's) size at the largest candidate
    step and again at the chosen one."""
    arguments.check_run(args, scenario, vehicle, tangents=n_variables, repeats=3 * args.maxiter)
    scenario, _ = arguments.choose_step(args, scenario, vehicle, "rk4",
                                        quiet=getattr(args, "quiet", False))
    # One objective and gradient (one tangent per variable) per BFGS evaluation, ~3 per
    # iteration; the grid is a sweep of its points.
    arguments.check_run(args, scenario, vehicle, tangents=n_variables, repeats=3 * args.maxiter)
    if counts:
        from auvjax.commands.sweep import check_sweep_size

        n_grid = math.prod(counts)
        check_sweep_size(args, scenario, vehicle, n_grid, n_variables, f"--grid {args.grid}")
    return scenario


def grid_counts(text: str | None, n_variables: int) -> list[int] | None:
    """``--grid N`` or ``N,N,...`` -> grid points per design variable (None without it).

    Raises:
        DesignError: not whole numbers, a count below 2, or counts that do not match.
    """
    from auvjax.design.gradient import DesignError

    if text is None:
        return None
    try:
        counts = [int(c) for c in text.split(",")]
    except ValueError:
        raise DesignError(f"--grid {text!r}: expected N or N,N,...") from None
    if len(counts) == 1:
        counts = counts * n_variables
    if len(counts) != n_variables or min(counts) < 2:
        raise DesignError(
            f"--grid {text!r}: need counts >= 2, one or one per design variable "
            f"({n_variables})"
        )
    return counts


def write_design_vehicle(res, out, scenario, name: str) -> None:
    """The optimised vehicle file, each changed field commented with its design value."""
    from auvjax.vehicle_file import save_vehicle

    notes: dict[str, list[str]] = {}
    for v, x in zip(res.variables, res.values, strict=True):
        for p in v.paths:
            notes.setdefault(p.split("[")[0], []).append(f"{p} = {x:.6g}")
    comments = {k: "optimised: " + "; ".join(n) for k, n in notes.items()}
    header = (
        f"optimised by auvjax optimize: scenario {scenario.name} "
        f"({scenario.duration:g} s), objective {name} = {res.objective:.6g} "
        f"(start {res.initial_objective:.6g})"
    )
    save_vehicle(res.vehicle, out, comments=comments, header=header)


def design_summary(res, grid, name: str, total_s: float) -> str:
    """The optimiser's result (and the grid's best) as lines for the terminal."""
    lines = [f"objective J = {name}"]
    status = "converged" if res.success else "stopped (maxiter or no further decrease)"
    lines.append(
        f"optimiser: J = {res.objective:.6g} (start {res.initial_objective:.6g}), {status} "
        f"after {res.iterations} BFGS iterations, {res.evaluations} objective+gradient "
        f"evaluations, {res.wall_s:.1f} s (compile {res.compile_s:.1f} s)"
    )
    for v, x, x0 in zip(res.variables, res.values, res.initial_values, strict=True):
        lines.append(f"  {v.name} = {x:.6g}   (start {x0:.6g}, bounds {v.lower:g}..{v.upper:g})")
    if res.code != 0:
        lines.append("  warning: the run of the optimised design failed")
    if grid is not None:
        lines.append(
            f"grid: best J = {grid.best_objective:.6g} of {grid.simulations} simulations "
            f"({' x '.join(str(a.size) for a in grid.axes)}), {grid.wall_s:.1f} s"
        )
        for v, x in zip(res.variables, grid.best, strict=True):
            lines.append(f"  {v.name} = {x:.6g}")
        verdict = "at least as good as" if res.objective <= grid.best_objective else "WORSE than"
        lines.append(f"the optimiser's design is {verdict} the grid's best")
    lines.append(f"command total {total_s:.1f} s after imports")
    return "\n".join(lines)
