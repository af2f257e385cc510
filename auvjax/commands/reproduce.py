"""``auvjax reproduce [--out docs/reproduction/]``

Runs the seed report's manoeuvres (dive; surge with the fore CP 1 in and 2 in above the CG;
turn) on the reference and the calibrated vehicle, and writes the table of the seed's
figures beside both models' (``README.md``), one 16-panel figure per run and focused figures
in the spirit of the seed's Figs. 19-27 (``auvjax/studies/reproduction.py``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from auvjax import xla
from auvjax.commands import outputs

HELP = "reproduce the seed report's manoeuvres: table of its figures beside the model's, figures"
DEFAULT_OUT = "docs/reproduction"


def register(sub) -> None:
    p = sub.add_parser("reproduce", help=HELP, description=HELP + ".")
    p.add_argument("--out", default=DEFAULT_OUT,
                   help=f"folder for README.md and the figures (default: {DEFAULT_OUT}/)")
    p.add_argument("--reference", default="auviking",
                   help="reference vehicle (default: the builtin auviking)")
    p.add_argument("--calibrated", default="auviking-calibrated",
                   help="calibrated vehicle (default: the builtin auviking-calibrated)")
    p.add_argument("--no-figures", action="store_true", help="write the table only")
    p.add_argument("--dpi", type=int, default=90, help="resolution of the PNGs (default 90)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from auvjax.errors import UserError
    from auvjax.io import atomic_write_text
    from auvjax.plotting import plot_run
    from auvjax.studies import reproduction, reproduction_plots
    from auvjax.vehicle_file import load_vehicle

    t_start = time.perf_counter()
    say = (lambda s: None) if args.quiet else print
    out = Path(args.out)
    outputs.check_output_folder("--out", args.out)
    if not 30 <= args.dpi <= 300:
        raise UserError(f"--dpi must be between 30 and 300, got {args.dpi}")
    v_ref = load_vehicle(args.reference)
    v_cal = load_vehicle(args.calibrated)
    xla.enable_compilation_cache()
    say(f"reproduce: {len(reproduction.CASES)} runs on {v_ref.name} and {v_cal.name}")
    rows, runs, vehicles = reproduction.reproduce(v_ref, v_cal, progress=say)
    t_runs = time.perf_counter() - t_start
    written: list[tuple[str, str]] = []
    t_fig = time.perf_counter()
    if not args.no_figures:
        for fname, fn in reproduction_plots.FIGURES:
            written.append((fname, fn(runs, out / fname, dpi=args.dpi)))
        for which, veh in vehicles.items():
            for case in reproduction.CASES:
                fname = f"run_{which}_{case.name}.png"
                title = f"{veh.name}: {case.title}"
                plot_run(runs[which][case.name], out / fname, veh.thruster_names, title,
                         dpi=args.dpi)
                written.append((fname, f"all channels, {which}: {case.title}"))
        say(f"  {len(written)} figures in {time.perf_counter() - t_fig:.1f} s")
    command = "auvjax reproduce" + ("" if args.out.rstrip("/") == DEFAULT_OUT else
                                    f" --out {args.out}")
    text = reproduction.readme_markdown(rows, vehicles, written, command)
    atomic_write_text(out / "README.md", text)
    if not args.quiet:
        for r in rows:
            f = r.figure
            print(f"  {f.case:9s} {f.label:40s} seed {f.seed_text:>14s} | ref "
                  f"{reproduction.mark(r.reference):11s} | cal {reproduction.mark(r.calibrated)}")
        print(f"wrote {out / 'README.md'}; runs {t_runs:.1f} s, total "
              f"{time.perf_counter() - t_start:.1f} s")
    return 0
