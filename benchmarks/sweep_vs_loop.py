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


def main(argv=None) -> int:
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
    args = ap.parse_args(argv)
    if args.fold_loops:
        option = "xla_cpu_small_while_loop_byte_threshold=1000000000"
        flags = os.environ.get("XLA_FLAGS", "")
        os.environ["XLA_FLAGS"] = f"{flags} --xla_backend_extra_options={option}".strip()
    n = args.per_axis
    vary = [f"{H}=-0.05:0.05:{n}", f"{CP}=-0.05:0:{n}"]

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
            return 1
        print(p.stdout.strip())
        rows = list(csv.reader(ln for ln in out.read_text().splitlines() if not ln.startswith("#")))
        header, rows = rows[0], rows[1:]

    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    import auvjax

    auvjax.configure_xla()
    from auvjax import BUILTIN_SCENARIOS, load_vehicle, set_values, simulate
    from auvjax import metrics as mt
    from auvjax.design import sweep as sw

    vehicle = load_vehicle("auviking")
    sc = BUILTIN_SCENARIOS["surge"].with_times(args.duration)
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
    loop_s = first_s + loop_rest_s
    per_run = loop_rest_s / max(len(variants) - 1, 1)

    # The loop's metrics against the file's rows.
    worst = 0.0
    for i, r in enumerate(rows):
        cells = dict(zip(header, r, strict=True))
        for k in mt.METRICS:
            a, b = float(cells[k]) if cells[k] else float("nan"), loop_metrics[i][k]
            if np.isfinite(b) and b != 0:
                worst = max(worst, abs(a - b) / abs(b))

    vs = len(variants) * steps
    sweep_line = next((ln for ln in p.stdout.splitlines() if ln.startswith("computed")), "")
    result = {
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "jax": jax.__version__,
        },
        "variants": len(variants),
        "duration_s": sc.duration,
        "rk4_steps_per_variant": steps,
        "sweep_cli_wall_s": sweep_wall,
        "sweep_cli_report": sweep_line,
        "sweep_variant_steps_per_s": vs / sweep_wall,
        "loop_wall_s": loop_s,
        "loop_first_call_s": first_s,
        "loop_per_run_s": per_run,
        "loop_variant_steps_per_s": vs / loop_s,
        "speedup_wall": loop_s / sweep_wall,
        "max_rel_difference_loop_vs_file": worst,
    }
    print()
    print(f"{len(variants)} variants x {steps} RK4 steps ({sc.duration:g} s surge)")
    print(
        f"  sweep CLI (subprocess, all cores):   {sweep_wall:8.1f} s wall   "
        f"{vs / sweep_wall:10.3g} variant-steps/s   (imports + compile included)"
    )
    print(
        f"  loop of simulate (one device):       {loop_s:8.1f} s wall   "
        f"{vs / loop_s:10.3g} variant-steps/s   (first call {first_s:.1f} s, then "
        f"{per_run * 1e3:.0f} ms per run)"
    )
    print(
        f"  sweep / loop speedup: {loop_s / sweep_wall:.1f}x; largest relative difference "
        f"of the loop's metrics from the file: {worst:.1e}"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
