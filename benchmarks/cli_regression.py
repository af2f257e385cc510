"""The CLI's speed against an earlier commit, measured side by side (issue 14: a restructuring
must leave the commands as fast as they were).

    git worktree add /tmp/base COMMIT
    python benchmarks/cli_regression.py /tmp/base [--reps 2] [--out benchmarks/cli_regression.json]

Each command runs in a fresh process with the compilation cache off (compile included), from
this tree and from the base tree (``PYTHONPATH``), alternating, ``--reps`` times each; the
logs of the fit are made once, by this tree. Prints the median wall times and their ratio
(this tree / base) and writes them (JSON, whole or not at all).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
FREE = "drag.cd,drag.rotational,thrusters.*.gamma,thrusters.*.dbeta"
COMMANDS = {
    "simulate surge (--dt auto)": ["simulate", "auviking", "--scenario", "surge", "--out",
                                   "s.csv", "--quiet"],
    "sweep 256 variants x 30 s surge": ["sweep", "auviking", "--scenario", "surge",
                                        "--duration", "30", "--vary",
                                        "thrusters.port.position[2]=-0.04:0.04:16", "--vary",
                                        "drag.cp_pos[0][2]=-0.05:0:16", "--out", "w.csv",
                                        "--quiet"],
    "fit: standard 4 logs, 12 coefficients": ["fit", "auviking", "logs/dive.csv",
                                              "logs/surge.csv", "logs/turn.csv",
                                              "logs/zigzag.csv", "--free", FREE, "--quiet",
                                              "--out", "f.toml"],
}


def run(tree: Path, args, cwd: Path) -> float:
    env = dict(os.environ, AUVJAX_CACHE_DIR="", PYTHONPATH=str(tree))
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "auvjax.cli", *args], cwd=cwd, env=env,
                         capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"{tree}: auvjax {' '.join(args)}:\n{out.stdout}\n{out.stderr}")
    return wall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", type=Path, help="a checkout of the commit to compare with")
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--out", type=Path, default=HERE / "cli_regression.json")
    args = ap.parse_args(argv)
    here = HERE.parent
    from auvjax.io import atomic_write_text

    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        run(here, ["make-logs", "--out-dir", "logs", "--quiet"], work)
        for name, cmd in COMMANDS.items():
            t = {"this": [], "base": []}
            for _ in range(args.reps):
                for which, tree in (("base", args.base), ("this", here)):
                    t[which].append(run(tree, cmd, work))
            med = {k: statistics.median(v) for k, v in t.items()}
            rows[name] = {"this_s": t["this"], "base_s": t["base"],
                          "ratio_median": med["this"] / med["base"]}
            print(f"{name}: this {med['this']:.1f} s, base {med['base']:.1f} s, ratio "
                  f"{med['this'] / med['base']:.3f}", flush=True)
    doc = {"base": str(args.base), "reps": args.reps, "rows": rows,
           "load_average": os.getloadavg()}
    atomic_write_text(args.out, json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
