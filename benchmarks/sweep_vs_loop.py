"""A design sweep from the CLI against the same variants run one by one, measured in one run.

    python benchmarks/sweep_vs_loop.py [--per-axis 32] [--duration 30] [--fold-loops]
                                       [--json out.json]

1. ``auvjax sweep`` (a subprocess, as a user runs it; one JAX device per core) over
   ``--per-axis``^2 variants (default 32 x 32 = 1,024) of the surge scenario: tied horizontal
   thruster height x fore-plane CP height. Its wall time is the subprocess's, imports and
   compile included; the command's own report splits out the compile.
2. The same variants one by one through the jit-compiled single simulation
   (``auvjax.simulate``) in a Python loop, in this process (one device, as a script would run
   them), each followed by its metrics (``auvjax.metrics.compute``, jitted); the first call's
   compile is timed apart.
3. A check that the loop's metrics equal the sweep file's rows (the file keeps 12 digits).

Prints both wall times and throughputs (variant-steps per second) and their ratio, and writes
them as JSON with ``--json``. The persistent compilation cache is off so compile times are
real. On 2 cores the loop over 1,024 x 30 s takes about two minutes.

Both measurements run with XLA:CPU's loop folding (``auvjax.configure_xla()`` here, the CLI's
entry point for the sweep: each time loop compiled into one kernel instead of its body
dispatched kernel by kernel; the sweep unfolds its loops itself when it runs on several
devices). ``--fold-loops`` only adds the same flag to XLA_FLAGS explicitly (kept for older
measurements).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ["AUVJAX_CACHE_DIR"] = ""  # no persistent XLA cache: compile times are real

H = "thrusters.port.position[2],thrusters.starboard.position[2]"
CP = "drag.cp_pos[0][2]"


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-axis", type=int, default=32, help="grid points per axis (32 -> 1024)")
    ap.add_argument("--duration", type=float, default=30.0, help="surge duration [s]")
    ap.add_argument("--json", help="write the numbers here")
    ap.add_argument("--keep", help="keep the sweep CSV here (default: a temporary folder)")
    ap.add_argument(
        "--fold-loops",
        action="store_true",
        help="XLA:CPU folds small while loops into one kernel (both measurements)",
    )
    return ap.parse_args(argv)


def run_sweep(args: argparse.Namespace, vary: list[str]):
    """``auvjax sweep`` in a subprocess, timed: (wall s, its stdout, header, rows), or None
    if it failed (its stderr printed)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.keep) if args.keep else Path(tmp) / "sweep.csv"
        cmd = [
            sys.executable,
            "-m",
            "auvjax.cli",
            "sweep",
            "auviking",
            "--scenario",
            "surge",
            "--duration",
            f"{args.duration:g}",
            "--vary",
            vary[0],
            "--vary",
            vary[1],
            "--out",
            str(out),
        ]
        print("sweep:", " ".join(cmd[2:]), flush=True)
        t0 = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True)
        sweep_wall = time.perf_counter() - t0
        if p.returncode:
            print(p.stderr, file=sys.stderr)
            return None
        print(p.stdout.strip())
        rows = list(csv.reader(ln for ln in out.read_text().splitlines() if not ln.startswith("#")))
    return sweep_wall, p.stdout, rows[0], rows[1:]


def run_loop(duration: float, vary: list[str]) -> dict:
    """The same variants one by one through ``simulate`` and the jitted metrics, timed."""
    import jax

    jax.config.update("jax_enable_x64", True)

    import auvjax

    auvjax.configure_xla()
    from auvjax import BUILTIN_SCENARIOS, load_vehicle, set_values, simulate
    from auvjax import metrics as mt
    from auvjax.design import sweep as sw

    vehicle = load_vehicle("auviking")
    sc = BUILTIN_SCENARIOS["surge"].with_times(duration)
    variants = sw.parse_vary(vehicle, vary)
    steps = round(sc.duration / sc.dt)
    profile = sc.profile(vehicle)
    compute = jax.jit(mt.compute)

    def one(i):
        veh = set_values(vehicle, variants.assignments(i))
        traj = simulate(veh, profile, sc.duration, sc.dt, sc.output_dt)
        return {k: float(v) for k, v in compute(traj.t, traj.x, traj.volts, veh).items()}

    t0 = time.perf_counter()
    first = one(0)
    first_s = time.perf_counter() - t0
    loop_metrics = [first]
    t0 = time.perf_counter()
    for i in range(1, len(variants)):
        loop_metrics.append(one(i))
        if i % 128 == 0:
            el = time.perf_counter() - t0
            print(f"loop: {i}/{len(variants)} variants, {el:.1f} s", file=sys.stderr, flush=True)
    loop_rest_s = time.perf_counter() - t0
    return dict(
        jax_version=jax.__version__,
        n_variants=len(variants),
        duration_s=sc.duration,
        steps=steps,
        first_s=first_s,
        loop_s=first_s + loop_rest_s,
        per_run=loop_rest_s / max(len(variants) - 1, 1),
        metrics=loop_metrics,
    )


def largest_difference(header: list[str], rows: list[list[str]], loop_metrics: list[dict]):
    """The largest relative difference of the loop's metrics from the sweep file's rows."""
    import numpy as np

    from auvjax import metrics as mt

    worst = 0.0
    for i, r in enumerate(rows):
        cells = dict(zip(header, r, strict=True))
        for k in mt.METRICS:
            a, b = float(cells[k]) if cells[k] else float("nan"), loop_metrics[i][k]
            if np.isfinite(b) and b != 0:
                worst = max(worst, abs(a - b) / abs(b))
    return worst


def report(result: dict) -> None:
    """The two wall times, throughputs and their ratio, printed."""
    sweep_wall, loop_s = result["sweep_cli_wall_s"], result["loop_wall_s"]
    vs = result["variants"] * result["rk4_steps_per_variant"]
    print()
    print(
        f"{result['variants']} variants x {result['rk4_steps_per_variant']} RK4 steps "
        f"({result['duration_s']:g} s surge)"
    )
    print(
        f"  sweep CLI (subprocess, all cores):   {sweep_wall:8.1f} s wall   "
        f"{vs / sweep_wall:10.3g} variant-steps/s   (imports + compile included)"
    )
    print(
        f"  loop of simulate (one device):       {loop_s:8.1f} s wall   "
        f"{vs / loop_s:10.3g} variant-steps/s   (first call {result['loop_first_call_s']:.1f} "
        f"s, then {result['loop_per_run_s'] * 1e3:.0f} ms per run)"
    )
    print(
        f"  sweep / loop speedup: {loop_s / sweep_wall:.1f}x; largest relative difference "
        f"of the loop's metrics from the file: {result['max_rel_difference_loop_vs_file']:.1e}"
    )


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.fold_loops:
        option = "xla_cpu_small_while_loop_byte_threshold=1000000000"
        flags = os.environ.get("XLA_FLAGS", "")
        os.environ["XLA_FLAGS"] = f"{flags} --xla_backend_extra_options={option}".strip()
    n = args.per_axis
    vary = [f"{H}=-0.05:0.05:{n}", f"{CP}=-0.05:0:{n}"]
    swept = run_sweep(args, vary)
    if swept is None:
        return 1
    sweep_wall, sweep_stdout, header, rows = swept
    loop = run_loop(args.duration, vary)
    worst = largest_difference(header, rows, loop["metrics"])
    vs = loop["n_variants"] * loop["steps"]
    sweep_line = next((ln for ln in sweep_stdout.splitlines() if ln.startswith("computed")), "")
    loop_s = loop["loop_s"]
    result = {
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "jax": loop["jax_version"],
        },
        "variants": loop["n_variants"],
        "duration_s": loop["duration_s"],
        "rk4_steps_per_variant": loop["steps"],
        "sweep_cli_wall_s": sweep_wall,
        "sweep_cli_report": sweep_line,
        "sweep_variant_steps_per_s": vs / sweep_wall,
        "loop_wall_s": loop_s,
        "loop_first_call_s": loop["first_s"],
        "loop_per_run_s": loop["per_run"],
        "loop_variant_steps_per_s": vs / loop_s,
        "speedup_wall": loop_s / sweep_wall,
        "max_rel_difference_loop_vs_file": worst,
    }
    report(result)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
