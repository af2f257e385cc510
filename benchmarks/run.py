"""auvjax benchmarks: speed, scaling and gradient cost, against what users would otherwise run.

    python benchmarks/run.py [--quick] [--json out.json] [--only SECTION,...]

Prints one row per measurement as it is made, then the targets of issue 6 (met / missed), and
writes everything (rows, machine, settings) as JSON. Every time is a median of repeated runs
after a warm-up (compile times excepted); every ratio is between numbers of the same run.
A row that fails prints its error and the rest go on.

Sections (``--only``): single, numpy, batch, vmap, flops, peak, sharded (a subprocess with two
CPU devices; holds the sweep row too), grad, fit. ``--quick`` runs every row at smaller sizes
(shorter runs, fewer batch sizes, fewer repeats) in a few minutes; numbers from it are
extrapolated per step and marked so.

The common alternative is the plain-numpy model beside this file (``numpy_model.py``, written
from model.md alone): ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-6, atol 1e-9, what the seed
did with ode45) and a fixed-step RK4 loop at 1 ms, sequentially or vectorised over a batch.

This file is the command line; the pieces beside it: ``bench_harness`` (JAX set up for timing,
the sizes ``CONFIG``, the rows, timing, the JSON and markdown formats), ``bench_sections``
(single, numpy, batch, vmap, fit), ``bench_profile`` (flops, peak), ``bench_hlo`` (the jaxpr
and HLO counts), ``bench_grad``, ``bench_sharded`` (the two-device subprocess worker, run as
``run.py --worker``) and ``bench_targets``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import bench_harness  # noqa: F401  (first: sets JAX up: no compilation cache, x64, XLA flags)
from bench_grad import sec_grad
from bench_harness import (
    Bench,
    apply_settings,
    bench_of,
    load_avg,
    machine_info,
    markdown,
    print_targets,
    save_json,
)
from bench_profile import sec_flops, sec_peak
from bench_sections import sec_batch, sec_fit, sec_numpy, sec_single, sec_vmap
from bench_sharded import sec_sharded, worker
from bench_targets import targets

SECTIONS = ("single", "numpy", "batch", "vmap", "flops", "peak", "sharded", "grad", "fit")
SECTION_FNS = dict(single=sec_single, numpy=sec_numpy, batch=sec_batch, vmap=sec_vmap,
                   flops=sec_flops, peak=sec_peak, sharded=sec_sharded, grad=sec_grad,
                   fit=sec_fit)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes (a smoke test)")
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--only", help=f"comma list of sections ({', '.join(SECTIONS)})")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a size setting (see CONFIG), e.g. fit_ls_budget_s=600")
    ap.add_argument("--markdown", help="write the results as a markdown table here")
    ap.add_argument("--from-json", help="only format an earlier --json file (with --markdown)")
    ap.add_argument("--merge", metavar="JSON",
                    help="start from an earlier --json file of the same mode and replace only "
                         "the sections run now (--only): e.g. re-run one section, or finish "
                         "an interrupted run (the file is written after every section)")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    return ap


def reformat(args) -> int:
    """``--from-json``: the targets and markdown of an earlier run."""
    data = json.loads(Path(args.from_json).read_text())
    data["targets"] = targets(bench_of(data["mode"], data["rows"]))
    text = markdown(data)
    if args.markdown:
        Path(args.markdown).write_text(text)
    else:
        print(text)
    return 0


def merged_rows(ap, args, mode: str, only, info: dict) -> list[dict]:
    """The rows kept from ``--merge``'s file (the sections not run now); notes it in ``info``."""
    if not args.merge:
        return []
    old = json.loads(Path(args.merge).read_text())
    if old.get("mode") != mode:
        ap.error(f"--merge {args.merge}: a {old.get('mode')} run, not {mode}")
    kept = [r for r in old["rows"] if r.get("section") not in only]
    done = list(dict.fromkeys(r["section"] for r in kept))  # in their order
    info["merged"] = dict(file=str(args.merge), sections=done, machine=old.get("machine"))
    print(f"keeping the {', '.join(done) or 'no'} rows of {args.merge}")
    return kept


def main(argv=None):
    ap = parser()
    args = ap.parse_args(argv)
    mode = "quick" if args.quick else "full"
    if args.from_json:
        return reformat(args)
    error = apply_settings(mode, args.set)
    if error:
        ap.error(error)
    if args.worker:
        worker(args.worker, mode)
        return 0
    only = SECTIONS if not args.only else tuple(s.strip() for s in args.only.split(","))
    bad = [s for s in only if s not in SECTIONS]
    if bad:
        ap.error(f"unknown section(s) {bad}; known: {', '.join(SECTIONS)}")
    b = Bench(mode)
    info = machine_info()
    kept = merged_rows(ap, args, mode, only, info)
    print(f"auvjax benchmarks ({mode}) on {info['cpu']}, {info['cores']} cores, "
          f"{info['devices']}, jax {info['jax']}; load average {info['load_avg_start']}")

    def collected() -> list[dict]:  # the kept rows, then this run's
        return kept + b.rows

    def save(complete: bool):
        if args.json:
            save_json(args.json, dict(mode=mode, machine=info, config=b.cfg, rows=collected(),
                                      targets=targets(bench_of(mode, collected())),
                                      complete=complete))

    for s in SECTIONS:
        if s in only:
            b.run_section(s, SECTION_FNS[s])
            save(complete=False)
    info["load_avg_end"] = load_avg()
    info["wall_s"] = time.perf_counter() - b.t_start
    every = bench_of(mode, collected())
    tg = targets(every)
    print_targets(tg, mode)
    print(f"\ntotal wall {info['wall_s']:.0f} s; load average at the end {info['load_avg_end']}")
    data = dict(mode=mode, machine=info, config=b.cfg, rows=every.rows, targets=tg)
    if args.json:
        save(complete=True)
        print(f"wrote {args.json}")
    if args.markdown:
        Path(args.markdown).write_text(markdown(json.loads(json.dumps(data, default=str))))
        print(f"wrote {args.markdown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
