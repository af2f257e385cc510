"""Validation of a tank-test plan: realised fits of logs made from it, against its prediction.

``auvjax plan --tank ... --out PLAN`` predicts, at the vehicle file's values, what its runs
will identify. Here the runs are driven on vehicles whose true coefficients are away from
those values (the two corners, every free value x 0.7 and x 1.3, then log-uniform draws within
them), logged by the plain-numpy model under ``solve_ivp`` (``numpy_model.py``, DOP853, rtol
1e-9; never auvjax) with the plan's sensor suite (its rates and white noise, one dropout per
channel), and fitted by ``identification.fit`` (what ``auvjax fit`` runs) from the vehicle
file's values. The same for the standard dive, surge, turn and zigzag with the same sensors and
total duration. Per design, truth and coefficient: the realised error in fitted standard errors,
the fitted standard error over the predicted one (at the planning values) and over the one
predicted at the truth (``predict`` knowing the true values), and the true path's least margin
to the tank (walls, floor, surface).

    python benchmarks/plan_validation.py PLAN [--truths 4] [--seed 0] [--out FILE.json]

Writes the JSON (whole, resumable: finished fits are kept and skipped on a rerun), prints a
table and draws ``FILE.png`` (error / se and se ratio per coefficient, plan vs standard).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import study_cases as sc  # noqa: E402

from auvjax import load_vehicle  # noqa: E402
from auvjax.io import atomic_write_text  # noqa: E402
from auvjax.scenarios import load_scenario  # noqa: E402
from identification import synthetic  # noqa: E402
from identification.sensors import load_sensors  # noqa: E402


def draw_truths(vehicle, space, n: int, spread: float, seed: int) -> list[dict]:
    """{path: value} of n truths: the two corners, then log-uniform draws within them."""
    vals = np.asarray(space.values(space.theta0()))
    rng = np.random.default_rng(seed)
    facs = [np.full(space.n, 1 - spread), np.full(space.n, 1 + spread)]
    while len(facs) < n:
        facs.append(np.exp(rng.uniform(-1, 1, space.n) * math.log1p(spread)))
    out = []
    for f in facs[:n]:
        out.append({q: float(vals[i] * f[i]) for i, p in enumerate(space.params)
                    for q in p.paths})
    return out


def as_run(scenario):
    """A scenario as study_cases' run: (name, duration, {thruster index: [(t, V), ...]})."""
    prof = {k - 1: list(pts) for k, pts in scenario.voltages.items()}
    return scenario.name, scenario.duration, prof


def fit_design(vehicle, truth_values, runs, free, suite, tank, rng, folder: Path) -> dict:
    """Logs of ``runs`` on the truth (numpy model), the fit from ``vehicle``, the margins."""
    from auvjax.fields import set_values
    from auvjax.logwriter import write_log
    from identification import fit, read_log

    truth = set_values(vehicle, truth_values)
    q = sc.nm.prepare(sc.nm.params_from_vehicle(truth))
    logs, margins = [], []
    for run in runs:
        cols, order, _, _, clean = sc.make_log(q, run, (0.0, 0.0, 0.0), suite, rng,
                                               return_clean=True)
        path = folder / f"{run[0]}.csv"
        write_log(path, cols, {"vehicle": vehicle.name, "mode": "free"}, order)
        logs.append(read_log(path, vehicle))
        if tank is not None:
            s = np.asarray(tank["start_m"])
            size = np.array([tank["length_m"], tank["width_m"], tank["depth_m"]])
            p = np.stack([clean["x"], clean["y"], clean["z"]], axis=1) + s
            margins.append(float(np.minimum(p, size - p).min()))
    t0 = time.perf_counter()
    res = fit(vehicle, logs, free, progress=None)
    return {"converged": bool(res.converged), "misfit": bool(getattr(res, "misfit", False)),
            "seconds": time.perf_counter() - t0, "margins_m": margins,
            "estimates": {e.name: {"value": e.value, "std_error": e.std_error}
                          for e in res.estimates}}


def compare(entry: dict, predicted: dict, truth: dict, space) -> dict:
    """Per coefficient: (fitted - true) / fitted se and / predicted se (the plan's prediction,
    at the planning values), fitted se / predicted se, and fitted se / the se predicted at
    the truth."""
    out = {}
    for p in space.params:
        e = entry["estimates"][p.name]
        true = truth[p.paths[0]]
        pred = predicted[p.name]["predicted_std_error"]
        at_truth = entry["predicted_at_truth"][p.name]
        se = e["std_error"]
        out[p.name] = {"error_over_se": (e["value"] - true) / se if se else math.inf,
                       "error_over_predicted": (e["value"] - true) / pred if pred else math.inf,
                       "se_over_predicted": se / pred if pred else math.inf,
                       "se_over_predicted_at_truth": se / at_truth if at_truth else math.inf}
        lo, hi = predicted[p.name].get("predicted_std_error_range") or (None, None)
        if lo and hi:  # the plan's range over values x (1 -+ spread): 1 inside, else how far
            out[p.name]["se_over_predicted_range"] = se / hi if se > hi else min(se / lo, 1.0)
    return out


def predicted_at(vehicle, truth: dict, scenarios, free, suite) -> dict:
    """{coefficient: std error} that ``auvjax.design.planning.predict`` gives for the runs
    when it knows the true values: what separates the prediction's own accuracy from the
    effect of planning at values 30% off."""
    from auvjax.design.planning import predict
    from auvjax.fields import set_values

    pr = predict(set_values(vehicle, truth), scenarios, free, suite)
    return {e.name: float(e.std_error) for e in pr.estimates}


def _fingerprint(rep: dict, files, n_truths: int, seed: int) -> str:
    """sha256 of what a design's fits depend on: the vehicle, free set, sensors, run length,
    spread, truths and seed, and the run files' bytes."""
    import hashlib

    h = hashlib.sha256(json.dumps([rep["vehicle"], rep["free"], rep["sensors"], rep["runs"],
                                   rep["run_duration_s"], rep.get("spread", 0.3), n_truths,
                                   seed]).encode())
    for f in files:
        h.update(Path(f).read_bytes())
    return h.hexdigest()


def run_all(plan_dir: Path, n_truths: int, seed: int, out: Path) -> dict:
    from identification.parameters import ParameterSpace

    rep = json.loads((plan_dir / "report.json").read_text())
    vehicle = load_vehicle(rep["vehicle"])
    space = ParameterSpace(vehicle, rep["free"])
    suite = load_sensors(rep["sensors"], vehicle.n_thrusters, "free", base_rate=sc.BASE_RATE)
    plan = [load_scenario(plan_dir / f, vehicle) for f in rep["plan"]["files"]]
    each = rep["runs"] * rep["run_duration_s"] / len(synthetic.SCENARIOS)
    std = [synthetic.SCENARIOS[n].with_times(duration=each) for n in synthetic.SCENARIOS]
    designs = {"plan": (plan, rep["plan"]["parameters"], rep["tank"]),
               "standard": (std, rep["standard"]["parameters"], None)}
    truths = draw_truths(vehicle, space, n_truths, rep.get("spread", 0.3), seed)
    done = json.loads(out.read_text()) if out.exists() else {}
    results = done.get("results", {})
    # a finished fit is kept only for the same runs, vehicle, free set, sensors and truths
    key_of = {"plan": _fingerprint(rep, [plan_dir / f for f in rep["plan"]["files"]],
                                   n_truths, seed),
              "standard": _fingerprint(rep, [], n_truths, seed)}
    stale = [k for k in results
             if done.get("fingerprints", {}).get(k.split("/")[0]) != key_of[k.split("/")[0]]]
    for k in stale:
        del results[k]
    if stale:
        print(f"{out}: {len(stale)} earlier fit(s) of other runs or settings dropped")
    for i, truth in enumerate(truths):
        for name, (runs, predicted, tank) in designs.items():
            key = f"{name}/{i}"
            if key in results and "predicted_at_truth" in results[key]:
                results[key]["compare"] = compare(results[key], predicted, truth, space)
                continue
            if key in results:  # a fit of an earlier run of this script: add the prediction
                entry = results[key]
            else:
                rng = np.random.default_rng(1000 * seed + 10 * i + (name == "plan"))
                with tempfile.TemporaryDirectory() as tmp:
                    entry = fit_design(vehicle, truth, [as_run(r) for r in runs], rep["free"],
                                       suite, tank, rng, Path(tmp))
            entry["truth"] = truth
            entry["predicted_at_truth"] = predicted_at(vehicle, truth, runs, rep["free"], suite)
            entry["compare"] = compare(entry, predicted, truth, space)
            results[key] = entry
            worst = max(abs(c["error_over_se"]) for c in entry["compare"].values())
            print(f"{key}: converged {entry['converged']}, {entry['seconds']:.0f} s, largest "
                  f"|error|/se {worst:.2f}, margins {entry['margins_m']}", flush=True)
            doc = {"plan": str(plan_dir), "truths": n_truths, "seed": seed,
                   "fingerprints": key_of, "results": results}
            atomic_write_text(out, json.dumps(doc, indent=1) + "\n")
    doc = {"plan": str(plan_dir), "truths": n_truths, "seed": seed, "fingerprints": key_of,
           "results": results}
    atomic_write_text(out, json.dumps(doc, indent=1) + "\n")  # the comparisons, recomputed
    return doc


def summarise(doc: dict) -> str:
    """A markdown table per design: over truths, the largest |error|/se and the se ratio."""
    lines = []
    for design in ("plan", "standard"):
        entries = [v for k, v in doc["results"].items() if k.startswith(design + "/")]
        if not entries:
            continue
        names = list(entries[0]["compare"])
        conv = sum(e["converged"] for e in entries)
        lines += [f"{design}: {conv}/{len(entries)} fits converged", "",
                  "| coefficient | max abs error/se | max abs error/predicted se "
                  "| se/predicted (min-max) | se/predicted at the truth (min-max) |",
                  "| --- | ---: | ---: | ---: | ---: |"]
        for n in names:
            err = [abs(e["compare"][n]["error_over_se"]) for e in entries]
            errp = [abs(e["compare"][n]["error_over_predicted"]) for e in entries]
            rat = [e["compare"][n]["se_over_predicted"] for e in entries]
            at = [e["compare"][n]["se_over_predicted_at_truth"] for e in entries]
            lines.append(f"| {n} | {max(err):.2f} | {max(errp):.2f} "
                         f"| {min(rat):.2f}-{max(rat):.2f} | {min(at):.2f}-{max(at):.2f} |")
        errp = [abs(e["compare"][n]["error_over_predicted"]) for e in entries for n in names]
        lines.append(f"\nerrors within 3 predicted se (at the planning values): "
                     f"{sum(x <= 3 for x in errp)} of {len(errp)} (largest {max(errp):.2f})")
        rng = [e["compare"][n].get("se_over_predicted_range") for e in entries for n in names]
        if all(r is not None for r in rng):
            inside = sum(r == 1.0 for r in rng)
            within = sum(1 / 1.5 <= r <= 1.5 for r in rng)
            lines.append(f"\nfitted se inside the plan's predicted range (values x (1 -+ "
                         f"spread)): {inside} of {len(rng)}; outside it by a factor "
                         f"{min(rng):.2f}-{max(rng):.2f}; within 1.5x of the range: "
                         f"{within} of {len(rng)}")
        margins = [m for e in entries for m in e["margins_m"]]
        if margins:
            lines.append(f"\nleast tank margin over every run and truth: {min(margins):.2f} m")
        lines.append("")
    return "\n".join(lines)


def plot(doc: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    names = None
    for j, design in enumerate(("standard", "plan")):
        entries = [v for k, v in doc["results"].items() if k.startswith(design + "/")]
        if not entries:
            continue
        names = list(entries[0]["compare"])
        x = np.arange(len(names)) + (j - 0.5) * 0.3
        for e in entries:
            a1.plot(x, [e["compare"][n]["error_over_se"] for n in names], "o",
                    color=f"C{j}", ms=4)
            a2.plot(x, [e["compare"][n]["se_over_predicted"] for n in names], "o",
                    color=f"C{j}", ms=4)
            a2.plot(x + 0.1, [e["compare"][n]["se_over_predicted_at_truth"] for n in names],
                    "o", mfc="none", color=f"C{j}", ms=4)
        a1.plot([], [], "o", color=f"C{j}", label=design)
        a2.plot([], [], "o", mfc="none", color=f"C{j}",
                label=f"{design}: against the se predicted at the truth")
    for y in (-3, 3):
        a1.axhline(y, color="k", ls="--", lw=1)
    for y in (1 / 1.5, 1.5):
        a2.axhline(y, color="k", ls="--", lw=1)
    a1.set_ylabel("(fitted - true) / fitted se")
    a2.set_ylabel("fitted se / predicted se")
    a2.set_yscale("log")
    a2.set_xticks(np.arange(len(names or [])))
    a2.set_xticklabels(names or [], rotation=60, ha="right", fontsize=8)
    a1.legend()
    a2.legend(fontsize=7, loc="lower left")
    a1.set_title("realised fits of logs made from the plan (numpy model) vs its prediction")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan", type=Path, help="the folder auvjax plan --out wrote")
    ap.add_argument("--truths", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/plan_validation.json"))
    args = ap.parse_args(argv)
    import auvjax

    auvjax.configure_xla()
    import jax

    jax.config.update("jax_enable_x64", True)
    doc = run_all(args.plan, args.truths, args.seed, args.out)
    print(summarise(doc))
    plot(doc, args.out.with_suffix(".png"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
