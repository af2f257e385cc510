"""``auvjax simulate [VEHICLE] --scenario dive|surge|turn|FILE.toml --out run.csv --plot run.png``
"""

from __future__ import annotations

import argparse
import time

from auvjax import xla
from auvjax.commands import arguments, outputs

HELP = "simulate a manoeuvre, write the log CSV and a summary figure"


def register(sub) -> None:
    p = arguments.scenario_parser(
        sub, "simulate", HELP,
        scenario_help="builtin dive | surge | turn (the seed's cases), or a scenario TOML file "
        "(default: surge)",
    )
    p.add_argument("--out", help="log CSV to write (formats.md, mode free)")
    p.add_argument("--plot", help="figure to write (PNG, SVG or PDF)")
    arguments.add_run_arguments(p, float32=True)
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def probed_run(choice, scenario, profile):
    """The run ``--dt auto`` accepted (the probe ran it at the chosen step with the same method,
    every output kept) as a Trajectory; None if it reached the Euler-angle limit (then the
    checked :func:`auvjax.integrate.simulate` runs it and says when)."""
    import math

    import jax.numpy as jnp
    import numpy as np

    from auvjax import state as st
    from auvjax.integrate import Trajectory
    from auvjax.rollouts import THETA_LIMIT_DEG

    xs = np.asarray(choice.states)[:, :, 0]
    theta = xs[:, st.ANGLES.start + 1]
    if not np.all(np.isfinite(xs)) or np.any(np.abs(theta) >= math.radians(THETA_LIMIT_DEG)):
        return None
    n_out = round(scenario.duration / scenario.output_dt)
    if xs.shape[0] != n_out + 1:
        return None
    t = jnp.arange(n_out + 1, dtype=jnp.float64) * scenario.output_dt
    return Trajectory(t, jnp.asarray(xs), profile.at(t))


def run(args: argparse.Namespace) -> int:
    import jax.numpy as jnp

    from auvjax import postprocess
    from auvjax.integrate import simulate

    t_start = time.perf_counter()
    vehicle = arguments.load_vehicle_with_overrides(args.vehicle, args.set)
    scenario = arguments.scenario_with_overrides(args, vehicle)
    outputs.check_run_outputs(args)
    dtype = jnp.float32 if args.float32 else jnp.float64
    xla.enable_compilation_cache()
    arguments.check_run(args, scenario, vehicle)  # with --dt auto: at the largest candidate
    scenario, choice = arguments.choose_step(args, scenario, vehicle, "imex", quiet=args.quiet)
    if choice is not None:
        arguments.check_run(args, scenario, vehicle)
    vehicle = vehicle.astype(dtype)
    profile = scenario.profile(vehicle)
    x0 = scenario.initial_state(vehicle, dtype)

    t0 = time.perf_counter()
    traj = None
    if choice is not None and choice.states is not None and dtype == jnp.float64:
        traj = probed_run(choice, scenario, profile)  # the accepted probe run: the same run
    if traj is None:
        traj = simulate(vehicle, profile, scenario.duration, scenario.dt, scenario.output_dt,
                        x0, method=scenario.method)
    traj.x.block_until_ready()
    t_sim = time.perf_counter() - t0
    out = postprocess.outputs(vehicle, traj)

    s = postprocess.summary(out, vehicle.n_thrusters)
    warn_peak_currents(s, vehicle)
    write_outputs(args, out, vehicle, scenario, choice)
    if not args.quiet:
        print(f"{vehicle.name}, scenario {scenario.name}: {scenario.duration:g} s at dt = "
              f"{scenario.dt:g} s ({round(scenario.duration / scenario.dt)} {scenario.method} "
              "steps)")
        print(outputs.format_summary(s, vehicle.thruster_names))
        print(f"simulate: {t_sim:.3f} s (including any compile); command total "
              f"{time.perf_counter() - t_start:.2f} s after imports")
        outputs.print_written(args, "out", "plot")
    return 0


def warn_peak_currents(s: dict, vehicle) -> None:
    """A warning per thruster whose peak motor current is above the warning level."""
    for k, name in enumerate(vehicle.thruster_names, start=1):
        peak = s[f"peak_current{k}"]
        if peak > arguments.CURRENT_WARNING_A:
            arguments.warn(
                f"thruster {name}: peak motor current {peak:.4g} A (more than "
                f"{arguments.CURRENT_WARNING_A:g} A): check the voltages and motor constants"
            )


def write_outputs(args, out, vehicle, scenario, choice) -> None:
    """The log CSV (``--out``, with the run's metadata) and the figure (``--plot``)."""
    from auvjax.logchannels import log_columns
    from auvjax.logwriter import write_log

    if args.out:
        meta = {
            "vehicle": vehicle.name,
            "mode": "free",
            "scenario": scenario.name,
            "dt": f"{scenario.dt:g}",
            "method": scenario.method,
            "generator": "auvjax simulate",
        }
        if choice is not None:
            meta.update(choice.metadata())
        if args.set:
            meta["overrides"] = " ".join(args.set)
        write_log(args.out, out, meta, log_columns(vehicle.n_thrusters))
    if args.plot:
        from auvjax.plotting import plot_run

        title = f"{vehicle.name}: {scenario.name} ({scenario.duration:g} s, dt {scenario.dt:g} s)"
        if args.set:
            title += "  [" + ", ".join(args.set) + "]"
        plot_run(out, args.plot, vehicle.thruster_names, title)
