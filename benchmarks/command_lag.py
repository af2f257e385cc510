"""Log CSVs with a first-order lag on their held commands: the probe of a thruster/ESC lag
that benchmarks/README.md ("The BlueROV of the LiU campaign") reports.

    python benchmarks/command_lag.py IN_DIR OUT_DIR [--tau 0.15] [--dt 0.02]

Every ``*.csv`` log in IN_DIR (as ``auvjax import`` writes them) is written to OUT_DIR with
its ``C<k>`` command columns replaced by the commands (zero-order hold) passed through
y' = (u - y) / tau, exactly discretised on a ``--dt`` grid from the first command; the
measurements and the header are kept. Fit and predict the filtered logs as fit.sh does.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np


def lagged(text: str, tau: float, dt: float) -> str:
    """One log's text with its command columns lagged (see the module docstring)."""
    lines = text.splitlines()
    head = [ln for ln in lines if ln.startswith("#")]
    cols = lines[len(head)].split(",")
    rows = [ln.split(",") for ln in lines[len(head) + 1:]]
    ci = [i for i, c in enumerate(cols) if re.fullmatch(r"C\d+", c)]
    cmd = [r for r in rows if r[ci[0]] != ""]
    tc = np.array([float(r[0]) for r in cmd])
    uc = np.array([[float(r[i]) for i in ci] for r in cmd])
    t_end = max(float(r[0]) for r in rows)
    grid = np.arange(tc[0], t_end + 1e-9, dt)
    held = uc[np.maximum(np.searchsorted(tc, grid, side="right") - 1, 0)]
    a, y = np.exp(-dt / tau), uc[0].copy()
    by_time = {}
    for g, u in zip(grid, held, strict=True):
        r = [""] * len(cols)
        r[0] = f"{g:.6f}"
        for n, i in enumerate(ci):
            r[i] = f"{y[n]:.3f}"
        by_time[round(g, 6)] = r
        y = a * y + (1 - a) * u
    for r in rows:
        if r[ci[0]] != "":
            continue  # the logged commands give way to the lagged ones
        key = round(float(r[0]), 6)
        old = by_time.get(key)
        by_time[key] = r if old is None else [x or o for x, o in zip(r, old, strict=True)]
    body = [",".join(by_time[k]) for k in sorted(by_time)]
    return "\n".join(head + [",".join(cols)] + body) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("in_dir", type=Path)
    ap.add_argument("out_dir", type=Path)
    ap.add_argument("--tau", type=float, default=0.15, help="time constant [s]")
    ap.add_argument("--dt", type=float, default=0.02, help="grid of the lagged commands [s]")
    args = ap.parse_args(argv)
    if args.in_dir.resolve() == args.out_dir.resolve():
        ap.error("OUT_DIR must not be IN_DIR (the logs would be overwritten)")
    if not (args.tau > 0 and args.dt > 0):
        ap.error("--tau and --dt must be positive")
    args.out_dir.mkdir(parents=True, exist_ok=True)
    for src in sorted(args.in_dir.glob("*.csv")):
        (args.out_dir / src.name).write_text(lagged(src.read_text(), args.tau, args.dt))
        print(f"wrote {args.out_dir / src.name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
