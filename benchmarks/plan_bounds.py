"""How far each coefficient a plan leaves above the threshold can be brought when planned for alone.

``auvjax plan`` names the coefficients its plan does not bring to the identifiability
threshold, with the best value its runs reach and why. Whether a coefficient is out of reach
of every admissible input, or only of a plan that must also serve the other coefficients, is a
different question: here the same tank, sensors, runs, knots, voltage limit, attitude limit
and optimiser settings are planned with that coefficient as the only free one (every other
coefficient known; each run's initial pose and velocities still fitted, as in the plan). Its
predicted relative standard error is then a lower bound, for this optimiser, on what a joint
plan can give it: freeing more coefficients can only add to a coefficient's variance.

    python benchmarks/plan_bounds.py PLAN [--coefficients NAME,...] [--iterations 40]
        [--out FILE.json]

``PLAN`` is the folder ``auvjax plan --tank ... --out`` wrote (its ``report.json`` gives the
settings and, by default, the coefficients: its ``not_reached`` list). Writes the JSON whole
after each coefficient (resumable: finished ones are kept and skipped on a rerun) and prints a
table: the joint plan's value, the value alone, the standard manoeuvres' value.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def plan_alone(rep: dict, name: str, iterations: int, progress=print) -> dict:
    """The plan's settings with ``name`` the only free coefficient: its result."""
    from auvjax import load_vehicle
    from auvjax.design import experiment as ex
    from identification.sensors import load_sensors

    vehicle = load_vehicle(rep["vehicle"])
    t = rep["tank"]
    start = ",".join(f"{v:g}" for v in t["start_m"])
    tank = ex.parse_tank(f"{t['length_m']:g}x{t['width_m']:g}x{t['depth_m']:g}", start,
                         t["margin_m"])
    grid = ex.InputGrid(rep["run_duration_s"], rep["knot_dt_s"], rep["vmax_V"],
                        vehicle.n_thrusters)
    ps = ex.PlanSettings(runs=rep["runs"], criterion=rep["criterion"], iterations=iterations,
                         robust=rep["robust_draws"], spread=rep["spread"],
                         attitude_limit_deg=rep["attitude_limit_deg"], seed=rep["seed"])
    suite = load_sensors(rep["sensors"], vehicle.n_thrusters, "free", base_rate=100.0)
    em = ex.ExperimentModel(vehicle, name, suite, grid)
    t0 = time.perf_counter()
    res = ex.optimize_inputs(em, tank, ps, progress=progress)
    return {"relative_std_error": float(res.rse[0]),
            "history": [{"criterion": float(c), "largest_violation": float(v)}
                        for c, v, _ in res.history],
            "tank_margin_m": [float(m) for m in res.margins],
            "max_abs_roll_deg": [float(a[0]) for a in res.attitude],
            "max_abs_pitch_deg": [float(a[1]) for a in res.attitude],
            "iterations": iterations, "seconds": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan", type=Path, help="the folder auvjax plan --out wrote")
    ap.add_argument("--coefficients", help="comma-separated (default: the plan's not_reached)")
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/plan_bounds.json"))
    args = ap.parse_args(argv)
    import auvjax

    auvjax.configure_xla()
    import jax

    jax.config.update("jax_enable_x64", True)
    from auvjax import xla
    from auvjax.io import atomic_write_text

    xla.enable_compilation_cache()
    rep = json.loads((args.plan / "report.json").read_text())
    names = ([n.strip() for n in args.coefficients.split(",") if n.strip()]
             if args.coefficients else [d["name"] for d in rep["not_reached"]])
    doc = json.loads(args.out.read_text()) if args.out.exists() else {}
    if doc.get("plan") != str(args.plan) or doc.get("iterations") != args.iterations:
        doc = {"plan": str(args.plan), "iterations": args.iterations, "results": {}}
    for name in names:
        if name in doc["results"]:
            continue
        t0 = time.perf_counter()
        print(f"{name} alone:", flush=True)
        out = plan_alone(rep, name, args.iterations, progress=lambda m: print(
            f"  [{time.perf_counter() - t0:6.1f} s] {m}", flush=True))
        doc["results"][name] = out
        atomic_write_text(args.out, json.dumps(doc, indent=1) + "\n")
    print("\n| coefficient | joint plan | planned alone | standard manoeuvres |")
    print("| --- | ---: | ---: | ---: |")
    for name in names:
        joint = rep["plan"]["parameters"][name]["predicted_relative_std_error"]
        std = rep["standard"]["parameters"][name]["predicted_relative_std_error"]
        alone = doc["results"][name]["relative_std_error"]
        print(f"| {name} | {100 * joint:.3g}% | {100 * alone:.3g}% | {100 * std:.3g}% |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
