"""``auvjax make-logs [VEHICLE] --out-dir logs`` : synthetic tank and bench logs from a known
vehicle.

Simulates the truth vehicle (VEHICLE, default auviking, moved off its file values by the
default perturbation of :func:`identification.synthetic.perturbation` (drag, and every
thruster's gamma and dbeta by thruster index) unless ``--unperturbed``;
``--set`` adds or overrides values) through the chosen manoeuvres and bench tests, then samples
each channel at its sensor's rate with its noise and a few gaps, and writes one log CSV per
run plus ``truth.toml`` (the vehicle that made them) into the output folder.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from auvjax.commands import arguments, budget, outputs

HELP = "make noisy, gappy, multi-rate synthetic logs (free and bench) from a known vehicle"


def register(sub) -> None:
    p = sub.add_parser("make-logs", help=HELP, description=HELP + ".")
    arguments.add_vehicle_argument(p, optional=True)
    p.add_argument("--out-dir", required=True, help="folder for the log CSVs and truth.toml")
    p.add_argument("--scenarios", default="dive,surge,turn,zigzag",
                   help="free-swimming manoeuvres (dive, surge, turn, zigzag; '' for none)")
    p.add_argument("--bench", action="append", default=[], metavar="THRUSTER",
                   help="also a four-quadrant bench log of this thruster (name or 1-based "
                   "number); repeatable")
    p.add_argument("--sensors", default="typical", metavar="SUITE",
                   help="sensor suite of the free-swimming logs: a shipped name (typical, "
                   "ahrs-dvl-tach, gyro-current, full, camera-tach-current, usbl-gyro) or a "
                   "suite TOML file (default typical)")
    p.add_argument("--bench-sensors", default="bench", metavar="SUITE",
                   help="sensor suite of the bench logs (default bench)")
    p.add_argument("--unperturbed", action="store_true",
                   help="the truth is VEHICLE as it is (default: the standard perturbation)")
    arguments.add_set_argument(p)
    p.add_argument("--seed", type=arguments.seed_argument, default=0,
                   help="noise and gap seed (default 0)")
    p.add_argument("--noise-scale", type=float, default=1.0,
                   help="multiply every sensor's noise: a number >= 0 (0: noise-free)")
    p.add_argument("--gaps", type=int, default=2, help="dropouts per channel (default 2)")
    p.add_argument("--dt", type=float, default=1e-3,
                   help="RK4 step of the truth runs (default 0.001)")
    p.add_argument("--bench-duration", type=float, default=20.0, help="bench log length [s]")
    budget.add_yes_argument(p)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from auvjax.vehicle_file import load_vehicle, save_vehicle
    from identification import synthetic
    from identification.sensors import load_sensors

    names = check_options(args)
    base = load_vehicle(args.vehicle)
    # rates must divide the logs' 100 Hz row rate (synthetic.make_free_log's base rate)
    sensors = load_sensors(args.sensors, base.n_thrusters, "free", base_rate=100.0)
    bench_sensors = (load_sensors(args.bench_sensors, mode="bench", base_rate=100.0)
                     if args.bench else None)
    check_scaled_noise(args, {**sensors, **(bench_sensors or {})})
    perturbed = {} if args.unperturbed else synthetic.perturbation(base)
    if args.set:
        perturbed.update(arguments.parse_assignments(base, args.set))
    truth = arguments.apply_overrides(base, perturbed, "--set" if args.set else "perturbation")
    bench = bench_thrusters(truth, args.bench)
    out = Path(args.out_dir)
    check_outputs_and_cost(args, truth, names, bench)
    say = (lambda s: None) if args.quiet else print
    changed = synthetic.truth_table(truth, list(perturbed))
    say(f"truth: {args.vehicle}" + (" with " if changed else " as it is") + ", ".join(
        f"{k}={v:g}" for k, v in changed.items()))
    # Every run first, then the files: a run that fails leaves no set of logs half made.
    logs = make_logs(args, truth, names, bench, sensors, bench_sensors)
    write_logs(logs, say)
    save_vehicle(truth, out / "truth.toml",
                 header="truth of a synthetic identification study (auvjax make-logs)")
    say(f"wrote {out / 'truth.toml'}")
    return 0


def check_options(args: argparse.Namespace) -> list[str]:
    """The manoeuvres asked for (known names), and the numeric options."""
    from auvjax.errors import UserError
    from identification import synthetic

    names = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    for s in names:
        if s not in synthetic.SCENARIOS:
            raise UserError(f"--scenarios: unknown {s!r} (known: {', '.join(synthetic.SCENARIOS)})")
    if not (math.isfinite(args.noise_scale) and args.noise_scale >= 0):
        raise UserError(f"--noise-scale: must be a number >= 0 (0: noise-free), "
                        f"got {args.noise_scale!r}")
    for name, v in (("dt", args.dt), ("bench-duration", args.bench_duration)):
        if not (math.isfinite(v) and v > 0):
            raise UserError(f"--{name}: must be a positive number, got {v!r}")
    if args.gaps < 0:
        raise UserError("--gaps must be >= 0")
    return names


def check_scaled_noise(args: argparse.Namespace, sensors: dict) -> None:
    """Every sensor's noise times --noise-scale within what a log may hold."""
    from auvjax.errors import UserError
    from identification.sensors import NOISE_MAX

    for name, s in sensors.items():
        if not s.noise * args.noise_scale <= NOISE_MAX:
            raise UserError(f"--noise-scale {args.noise_scale:g}: makes the noise of {name} "
                            f"{s.noise * args.noise_scale:g}, beyond {NOISE_MAX:g} (a log could "
                            "not hold its samples)")


def bench_thrusters(truth, items: list[str]) -> list[int]:
    """The --bench thrusters (names or 1-based numbers) as 0-based indices."""
    from auvjax.errors import UserError

    bench = []
    for item in items:
        if item in truth.thruster_names:
            bench.append(truth.thruster_names.index(item))
        elif item.isdigit() and 1 <= int(item) <= truth.n_thrusters:
            bench.append(int(item) - 1)
        else:
            raise UserError(f"--bench {item!r}: not a thruster of {truth.name} "
                            f"({', '.join(truth.thruster_names)} or 1..{truth.n_thrusters})")
    return bench


def check_outputs_and_cost(args: argparse.Namespace, truth, names: list[str],
                           bench: list[int]) -> None:
    """The output folder and files, and each run's steps and memory, before any compute."""
    from auvjax.errors import UserError
    from auvjax.timegrid import time_grid
    from identification import synthetic

    out = Path(args.out_dir)
    outputs.check_output_folder("--out-dir", args.out_dir)
    files = [out / "truth.toml", *(out / f"{n}.csv" for n in names)]
    files += [out / f"bench-{truth.thrusters[k].name}.csv" for k in bench]
    outputs.check_outputs([("--out-dir", f) for f in files],
                          inputs=[("the vehicle file", outputs.vehicle_input(args.vehicle))],
                          lock=False)  # (inside the locked folder)
    runs = [(f"--scenarios {n}", synthetic.SCENARIOS[n].duration) for n in names]
    runs += [(f"--bench-duration {args.bench_duration:g}", args.bench_duration)] * len(bench)
    for what, duration in runs:
        try:  # the logs are sampled at 100 Hz
            k, n_out = time_grid(duration, args.dt, 0.01)
        except UserError as exc:
            raise UserError(f"{what} at --dt {args.dt:g}: {exc}") from None
        seconds, nbytes = budget.run_cost(k * n_out, n_out, truth.n_thrusters)
        budget.check_cost(f"{what} at --dt {args.dt:g}: {k * n_out:,} RK4 steps",
                          seconds, nbytes, args.yes)


def make_logs(args: argparse.Namespace, truth, names: list[str], bench: list[int], sensors,
              bench_sensors) -> list[tuple]:
    """Every log, in memory: [(path, (columns, metadata, order), note)]."""
    from identification import synthetic

    out = Path(args.out_dir)
    logs = []
    for i, name in enumerate(names):
        cols, meta, order = synthetic.make_free_log(
            truth, name, seed=args.seed + i, sensors=sensors, dt=args.dt, gaps=args.gaps,
            noise_scale=args.noise_scale,
        )
        logs.append((out / f"{name}.csv", (cols, meta, order),
                     f"{synthetic.SCENARIOS[name].duration:g} s"))
    for j, k in enumerate(bench):
        cols, meta, order = synthetic.make_bench_log(
            truth, k, seed=args.seed + 100 + j, duration=args.bench_duration, dt=args.dt,
            sensors=bench_sensors, gaps=args.gaps, noise_scale=args.noise_scale,
        )
        logs.append((out / f"bench-{truth.thrusters[k].name}.csv", (cols, meta, order),
                     f"{args.bench_duration:g} s; quadrants {meta['quadrants']}"))
    return logs


def write_logs(logs: list[tuple], say) -> None:
    from auvjax.logwriter import write_log

    for path, log, note in logs:
        write_log(path, *log)
        say(f"wrote {path} ({note})")
