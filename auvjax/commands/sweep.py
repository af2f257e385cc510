"""``auvjax sweep [VEHICLE] --scenario surge --vary FIELD=START:STOP:COUNT ... --out sweep.csv``

Runs every variant of a grid (``--vary``, repeatable: the cartesian product, both ends of each
range included) or of a table (``--variants table.csv``, one variant per row, columns = field
paths) as batched, sharded chunks, and writes one row of metrics per variant
(``auvjax.design.sweep``). ``--resume`` keeps the rows already in ``--out`` and runs the rest.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import math
import time
from pathlib import Path

from auvjax import xla
from auvjax.commands import arguments, budget, outputs
from auvjax.errors import UserError
from auvjax.textparse import assignment

HELP = "run many vehicle variants of a manoeuvre as one batched run, one row of metrics each"


def register(sub) -> None:
    p = arguments.scenario_parser(sub, "sweep", HELP)
    p.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="FIELD=START:STOP:COUNT",
        help="vary a vehicle field over COUNT values from START to STOP (both included); "
        "repeat for a grid (cartesian product, the first slowest). FIELD is a path "
        "(drag.cp_pos[0][2]), a glob (thrusters.*.radius) or a comma list "
        "(thrusters.port.position[2],thrusters.starboard.position[2]) set to the same value",
    )
    p.add_argument(
        "--variants",
        metavar="TABLE.csv",
        help="explicit variants: a CSV whose header names the fields, one row each",
    )
    p.add_argument(
        "--out",
        required=True,
        help="sweep CSV to write (whole at the end; rows are appended per chunk to "
        "OUT.unfinished until then)",
    )
    p.add_argument("--plot", help="figure of each metric over the varied field(s) (PNG/SVG/PDF)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep the variants already in --out (and OUT.unfinished) and run only the rest",
    )
    p.add_argument(
        "--metric",
        action="append",
        default=[],
        metavar="NAME=MODULE:FUNCTION",
        help="extra metric fn(traj, vehicle) -> scalar for one variant (jax.numpy), from a "
        "module or a file (NAME=path/to/file.py:fn); repeatable",
    )
    _add_device_arguments(p)
    arguments.add_run_arguments(p, float32=True)
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=run)


def _add_device_arguments(p: argparse.ArgumentParser) -> None:
    """How the variants are spread: chunk size, devices and jax.distributed processes."""
    p.add_argument(
        "--chunk",
        type=int,
        metavar="B",
        help="variants per device per chunk (default 128 on CPU, 1024 on GPU)",
    )
    p.add_argument(
        "--devices",
        type=int,
        metavar="N",
        help="JAX devices to use; on CPU the number of host devices to create "
        "(default: one per core)",
    )
    p.add_argument(
        "--coordinator",
        metavar="HOST:PORT",
        help="jax.distributed coordinator: run as one of --num-processes processes",
    )
    p.add_argument("--num-processes", type=int, help="with --coordinator: processes in all")
    p.add_argument("--process-id", type=int, help="with --coordinator: this process (0-based)")
    p.add_argument("--coordinator-timeout", type=float, default=120.0, metavar="S",
                   help="with --coordinator: how long to wait for the coordinator (process 0) "
                   "to answer, and it for the others [s] (default 120)")


def setup_jax(args) -> None:
    """Devices and processes, before any JAX computation (shared with ``auvjax optimize``)."""
    from auvjax.design.sweep import SweepError, use_host_devices

    if args.devices is not None and args.devices < 1:
        raise SweepError(f"--devices must be >= 1, got {args.devices}")
    use_host_devices(args.devices)
    if getattr(args, "coordinator", None) is not None:
        import jax

        n, i = args.num_processes, args.process_id
        if n is None or i is None:
            raise SweepError("--coordinator needs --num-processes and --process-id")
        if n < 1:
            raise SweepError(f"--num-processes {n}: the number of processes must be at least 1")
        if not 0 <= i < n:
            raise SweepError(f"--process-id {i} is not in 0..{n - 1} (--num-processes {n})")
        timeout = args.coordinator_timeout
        if not (math.isfinite(timeout) and timeout >= 1):
            raise SweepError(f"--coordinator-timeout must be at least 1 s, got {timeout!r}")
        host, port = coordinator_address(args.coordinator)
        if i > 0:  # (jax aborts the whole process when it cannot connect: ask first)
            wait_for_coordinator(host, port, timeout)
        jax.distributed.initialize(args.coordinator, num_processes=n, process_id=i,
                                   initialization_timeout=math.ceil(timeout))
    elif (
        getattr(args, "num_processes", None) is not None
        or getattr(args, "process_id", None) is not None
    ):
        raise SweepError("--num-processes and --process-id need --coordinator")


def coordinator_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[IPv6]:PORT``) -> (host, port), the port in 1..65535."""
    from auvjax.design.sweep import SweepError

    host, sep, port = text.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not sep or not host or not port.isdigit():
        raise SweepError(f"--coordinator {text!r}: expected HOST:PORT, e.g. node0:4711")
    if not 1 <= int(port) <= 65535:
        raise SweepError(f"--coordinator {text!r}: port {port} is not in 1..65535")
    return host, int(port)


def wait_for_coordinator(host: str, port: int, timeout: float) -> None:
    """Return once something accepts connections at host:port, or raise after ``timeout`` s."""
    import socket

    from auvjax.design.sweep import SweepError

    deadline = time.monotonic() + timeout
    while True:
        try:
            with socket.create_connection((host, port), timeout=min(5.0, timeout)):
                return
        except OSError as exc:
            if time.monotonic() > deadline:
                raise SweepError(f"--coordinator {host}:{port}: no answer within {timeout:g} s "
                                 f"({exc.strerror or exc}): is process 0 running there, and "
                                 "the port open?") from None
            time.sleep(0.5)


def load_function(text: str, where: str):
    """``MODULE:FUNCTION`` or ``path/to/file.py:FUNCTION`` -> the function."""
    from auvjax.design.sweep import SweepError

    mod_name, sep, fn_name = text.rpartition(":")
    if not sep or not mod_name or not fn_name:
        raise SweepError(f"{where}: expected MODULE:FUNCTION or FILE.py:FUNCTION, got {text!r}")
    try:
        if mod_name.endswith(".py"):
            path = Path(mod_name)
            if not path.is_file():
                raise SweepError(f"{where}: no such file {mod_name!r}")
            spec = importlib.util.spec_from_file_location(f"_auvjax_user_{path.stem}", path)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
        else:
            module = importlib.import_module(mod_name)
    except SweepError:
        raise
    except Exception as exc:  # any import failure of user code, reported in one line
        raise SweepError(
            f"{where}: cannot import {mod_name!r}: {type(exc).__name__}: {exc}"
        ) from None
    fn = getattr(module, fn_name, None)
    if not callable(fn):
        raise SweepError(f"{where}: {mod_name!r} has no function {fn_name!r}")
    return fn


def user_metrics(items) -> dict:
    from auvjax.design.sweep import SweepError

    out = {}
    for item in items:
        name, ref = assignment(item, "--metric", "NAME=MODULE:FUNCTION", SweepError)
        if not name.strip():
            raise SweepError(f"--metric {item!r}: expected NAME=MODULE:FUNCTION")
        if name.strip() in out:
            raise SweepError(f"--metric {item!r}: metric {name.strip()!r} given twice")
        out[name.strip()] = load_function(ref.strip(), f"--metric {name.strip()}")
    return out


def checked_variants(args, scenario, vehicle):
    """The variants of ``--vary`` or ``--variants``, their number checked against the machine
    (for ``--vary`` before any array of them is built) and, with ``--plot``, plottable."""
    from auvjax.design import sweep as sw

    if args.vary:  # the size before any array of variants is built
        n = sw.count_vary(args.vary)
        check_sweep_size(args, scenario, vehicle, n, len(args.vary), "--vary")
    variants = (
        sw.parse_vary(vehicle, args.vary) if args.vary else sw.read_table(vehicle, args.variants)
    )
    if args.variants:
        what = f"--variants {args.variants}"
        check_sweep_size(args, scenario, vehicle, len(variants), len(variants.columns), what)
    if args.plot:
        from auvjax.design.plots import check_plottable

        check_plottable(variants, "--plot")
    return variants


def run(args: argparse.Namespace) -> int:
    setup_jax(args)

    import jax
    import jax.numpy as jnp

    from auvjax.design import sweep as sw

    t_start = time.perf_counter()
    if bool(args.vary) == bool(args.variants):
        raise sw.SweepError(
            "give --vary FIELD=START:STOP:COUNT (repeatable) or --variants "
            "TABLE.csv, not both and not neither"
        )
    if args.chunk is not None and args.chunk < 1:
        raise sw.SweepError(f"--chunk must be >= 1, got {args.chunk}")
    vehicle = arguments.load_vehicle_with_overrides(args.vehicle, args.set)
    scenario = arguments.scenario_with_overrides(args, vehicle)
    metric_files = [m.split("=", 1)[-1].rpartition(":")[0] for m in args.metric]
    outputs.check_run_outputs(
        args, ("the --variants table", args.variants),
        *(("a --metric file", f) for f in metric_files),
        lock=jax.process_index() == 0,  # the process that writes (and its OUT.unfinished)
    )
    variants = checked_variants(args, scenario, vehicle)
    metrics = user_metrics(args.metric)
    vehicle = vehicle.astype(jnp.float32 if args.float32 else jnp.float64)
    xla.enable_compilation_cache()
    ahead = compile_ahead(args, scenario, vehicle, variants, metrics)
    scenario, choice = arguments.choose_step(args, scenario, vehicle, "rk4",
                                             variants=representatives(vehicle, variants),
                                             quiet=args.quiet)
    if choice is not None:  # the size again, at the chosen step
        check_sweep_size(args, scenario, vehicle, len(variants), len(variants.columns),
                         "--vary" if args.vary else f"--variants {args.variants}")

    res = sw.sweep(
        vehicle,
        scenario,
        variants,
        metrics=metrics,
        out=args.out,
        resume=args.resume,
        block=args.chunk,
        devices=args.devices,
        progress=not args.quiet,
        compiled=ahead,
    )
    show_results(args, res, vehicle, scenario, len(variants), t_start)
    if len(res.variants) and not res.ok.any():
        raise NothingSucceeded(f"every one of the {len(res.variants)} variants failed (variant "
                               f"0: {res.reason(0)}); {args.out} records each one's reason")
    return 0


class NothingSucceeded(UserError):
    """A sweep whose every variant failed (its file is written, with the reasons)."""

    exit_code = 1


def show_results(args, res, vehicle, scenario, n_variants: int, t_start: float) -> None:
    """The plot, the current warning and the summary, on the main process."""
    import jax

    if jax.process_index() != 0:
        return
    if args.plot:
        from auvjax.design.plots import plot_sweep

        title = (
            f"{vehicle.name}: {scenario.name} ({scenario.duration:g} s, dt {scenario.dt:g} s), "
            f"{n_variants} variants"
        )
        plot_sweep(res, args.plot, title)
    warn_peak_current(res)
    if not args.quiet:
        print(summary_text(res, scenario, time.perf_counter() - t_start))
        outputs.print_written(args, "out", "plot")


def compile_ahead(args, scenario, vehicle, variants, metrics):
    """With ``--dt auto``: the chunk program for the largest step the choice tries (the one it
    takes whenever that step is accurate and stable), compiled in a thread while the step is
    chosen (the two compiles take a core each); None with a fixed step."""
    import dataclasses

    from auvjax import stepsize
    from auvjax.design import sweep as sw

    if scenario.dt_given:
        return None
    guess = dataclasses.replace(scenario, dt=stepsize.ladder(scenario.output_dt)[0],
                                method="rk4", dt_given=True)
    return sw.compile_sweep(vehicle, guess, variants, metrics=metrics, block=args.chunk,
                            devices=args.devices, background=True)


def warn_peak_current(res) -> None:
    """A warning when variants draw a peak motor current above the warning level."""
    import numpy as np

    if "peak_current" not in res.names:
        return
    peak = res.column("peak_current")
    high = np.flatnonzero(peak > arguments.CURRENT_WARNING_A)
    if high.size:
        arguments.warn(
            f"{high.size} of {len(peak)} variants draw a peak motor current above "
            f"{arguments.CURRENT_WARNING_A:g} A (variant {high[0]}: {peak[high[0]]:.4g} A): "
            "check the voltages and motor constants"
        )


def representatives(vehicle, variants, most: int = 8):
    """A few variants that span the table (each column's smallest and largest, the first), as
    (batch-last vehicle, count): ``--dt auto`` chooses the step on them."""
    import numpy as np

    from auvjax.design import sweep as sw

    vals = variants.values
    rows = [0]
    for j in range(vals.shape[1]):
        rows += [int(np.argmin(vals[:, j])), int(np.argmax(vals[:, j]))]
    if vals.shape[1] == 2:  # a 2-D grid: its four corners
        lo, hi = vals.min(0), vals.max(0)
        for a in (lo[0], hi[0]):
            for b in (lo[1], hi[1]):
                hit = np.flatnonzero((vals[:, 0] == a) & (vals[:, 1] == b))
                rows += [int(hit[0])] if hit.size else []
    rows = list(dict.fromkeys(rows))[:most]
    picked = vals[rows].T
    return sw.block_vehicle(vehicle, variants.targets, picked), len(rows)


def check_sweep_size(args, scenario, vehicle, n_variants: int, n_columns: int, what: str) -> None:
    """Refuse (or, with --yes, allow) a sweep too big for this machine's memory or time
    (shared with ``auvjax optimize --grid``); ``what`` names the option that sets its size."""
    import jax

    k, n_out = scenario.check_times(arguments.scenario_source(args))
    devices = jax.local_devices()[: args.devices or None]
    seconds, nbytes = budget.sweep_cost(
        k * n_out, n_out, vehicle.n_thrusters, n_variants, n_columns, 2 * n_columns,
        getattr(args, "chunk", None), len(devices), devices[0].platform,
    )
    budget.check_cost(
        f"{what}: {n_variants:,} variants x {k * n_out:,} RK4 steps ({scenario.duration:g} s "
        f"of {arguments.scenario_source(args)} at dt = {scenario.dt:g} s) on {len(devices)} "
        "device(s)", seconds, nbytes, args.yes,
    )


def summary_text(res, scenario, total_s: float) -> str:
    """Counts, failures and speed of a finished sweep, for the terminal."""
    import numpy as np

    n = len(res.variants)
    failed = np.flatnonzero(~res.ok)
    lines = [
        f"{n} variants of {scenario.name} ({scenario.duration:g} s, {res.steps} RK4 steps "
        f"each): {n - failed.size} ok, {failed.size} failed"
    ]
    for i in failed[:5]:
        when = f" at t = {res.fail_time[i]:.6g} s" if np.isfinite(res.fail_time[i]) else ""
        lines.append(f"  variant {i} failed{when}: {res.reason(i)}")
    if res.computed:
        vs = res.computed * res.steps
        lines.append(
            f"computed {res.computed} variants in {res.wall_s:.2f} s: compile "
            f"{res.compile_s:.2f} s, chunks {res.run_s:.2f} s ({vs / res.run_s:.3g} "
            f"variant-steps/s, {res.run_s / vs * 1e9:.0f} ns per variant-step"
            + (f"; {res.padded} run with padding" if res.padded > res.computed else "")
            + f"); {vs / res.wall_s:.3g} variant-steps/s overall"
        )
    else:
        lines.append("nothing left to compute (every variant was already in the file)")
    lines.append(f"command total {total_s:.2f} s after imports")
    return "\n".join(lines)
