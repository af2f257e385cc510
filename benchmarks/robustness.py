"""Robustness study of identification (issue 11): ``auvjax fit`` with its default settings on
logs that auvjax did not make.

Each case (``study_cases.py``: a vehicle layout, a truth drawn from plausible ranges, a sensor
suite and a manoeuvre set; logs by the plain-numpy model under ``solve_ivp`` at rtol 1e-9) is
fitted from the vehicle file's values by

    auvjax fit vehicle.toml LOGS --free drag.cd,drag.rotational,thrusters.*.gamma,thrusters.*.dbeta

and nothing else. The yardstick does not come from the fit: the Cramér-Rao bound at the truth
(the Gauss-Newton information of the same residuals with the sensors' true noise, at the true
coefficients and initial states, the initial pose and velocities of every log free as
nuisance parameters) says which coefficients these logs can identify (relative standard error
at most 2%, no correlation beyond 0.95 in magnitude) and how well. A case succeeds when the
fit exits 0 (converged), and every coefficient the bound calls identifiable lies within 3
reported standard errors of the truth with its reported standard error within 2x of the
bound's.

    python benchmarks/robustness.py [--quick] [--cases N] [--out benchmarks/robustness.json]

Logs are written once per case under ``benchmarks/study/`` (they depend only on the case's
seed) and reused; each case's result is saved as it finishes (``--resume`` is the default:
cases already in the output are skipped), so an interrupted study continues where it
stopped. ``--quick``: the first 10 cases.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import study_cases as sc  # noqa: E402

RSE = 0.02
CORR = 0.95


def crb(case_dir: Path, case: sc.Case, info: dict):
    """{name: (truth, crb std error, identifiable, reason)} at the truth of a case."""
    from auvjax import state as st
    from auvjax.vehicle_file import load_vehicle
    from identification import FitProblem, Settings, read_log
    from identification.parameters import ParameterSpace
    from identification.settings import expand_state_names
    from identification.statistics import correlation, covariance

    truth = load_vehicle(case_dir / "truth.toml")
    logs = [read_log(case_dir / lg["path"], truth) for lg in info["logs"]]
    space = ParameterSpace(truth, sc.FREE)
    settings = Settings()
    prob = FitProblem(truth, logs, space, settings)
    z = prob.z0()
    n = truth.n_thrusters
    names = st.names(n)
    for i, (gi, s, f) in enumerate(prob.state_entries):
        g = prob.groups[gi]
        e = g.free_el[f]
        log_index = int(g.src_log[s])
        x_true = np.zeros(st.size(n))
        x_true[names.index("x")], x_true[names.index("y")], x_true[names.index("psi")] = (
            case.start_pose[log_index])
        z[space.n + i] = (x_true[e] - g.x0_base[s, e]) / g.model.scales[e]
    noise = {}
    for c in prob.channel_names:
        key = next(k for k in info["noise"] if c == k or (c.startswith(k) and c[len(k):].isdigit()))
        noise[c] = info["noise"][key]
    A = np.asarray(prob.linearize(z, prob.weights(noise))[2])
    cov = covariance(A)
    P = space.n
    se_th = np.sqrt(np.diag(cov))[:P]
    dp = space.derivatives(z[:P])
    values = np.asarray(space.values(z[:P]))
    se = np.abs(dp) * se_th
    corr = correlation(cov)[:P, :]
    out = {}
    expand_state_names(("auto",), n)
    for i, name in enumerate(space.names):
        rse = se[i] / abs(values[i])
        c = np.abs(np.delete(corr[i], i))
        cmax = float(np.nanmax(c)) if c.size else 0.0
        ident = bool(rse <= RSE and cmax <= CORR)
        out[name] = dict(truth=float(values[i]), crb=float(se[i]), crb_rse=float(rse),
                         max_corr=cmax, identifiable=ident)
    return out


def run_case(seed: int, root: Path) -> dict:
    from auvjax.cli import main

    case = sc.draw_case(seed)
    folder = root / f"case{seed:03d}"
    info = sc.write_case(case, folder)
    report = folder / "fit.json"
    if report.exists():
        report.unlink()
    argv = ["fit", str(folder / "vehicle.toml"), *[str(folder / lg["path"]) for lg in info["logs"]],
            "--free", sc.FREE, "--report", str(report), "--out", str(folder / "fitted.toml")]
    buf = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(buf):
        status = main(argv)
    wall = time.perf_counter() - t0
    (folder / "fit.txt").write_text(buf.getvalue())
    rep = json.loads(report.read_text()) if report.exists() else {}
    bound = crb(folder, case, info)
    rows, causes = {}, []
    for name, b in bound.items():
        p = rep.get("parameters", {}).get(name, {})
        value, se = p.get("value"), p.get("std_error")
        err_se = (value - b["truth"]) / se if value is not None and se else math.inf
        ratio = se / b["crb"] if se and b["crb"] > 0 else math.inf
        rows[name] = dict(**b, value=value, std_error=se, error_in_se=err_se, se_over_crb=ratio)
        if b["identifiable"]:
            if not abs(err_se) <= 3.0:
                causes.append(f"{name} {err_se:+.1f} se from the truth")
            if not 0.5 <= ratio <= 2.0:
                causes.append(f"{name} std error {ratio:.2f}x the bound")
    if status != 0:
        causes.insert(0, f"exit status {status}: {rep.get('message', 'no report')}")
    misfit = [w for w in rep.get("warnings", []) if w.startswith("misfit")]
    return dict(seed=seed, layout=case.layout, suite=case.suite, manoeuvres=case.manoeuvres,
                status=status, converged=rep.get("converged"), wall_s=wall,
                iterations=rep.get("iterations"), success=not causes, causes=causes,
                misfit=misfit, n_identifiable=sum(b["identifiable"] for b in bound.values()),
                parameters=rows)


def summarise(results: list) -> dict:
    ok = [r for r in results if r["success"]]
    walls = np.array([r["wall_s"] for r in results])
    by = {}
    for key in ("layout", "suite", "manoeuvres"):
        by[key] = {}
        for r in results:
            d = by[key].setdefault(r[key], [0, 0])
            d[0] += r["success"]
            d[1] += 1
    return dict(cases=len(results), successes=len(ok),
                success_rate=len(ok) / max(len(results), 1),
                median_wall_s=float(np.median(walls)) if walls.size else None,
                worst_wall_s=float(walls.max()) if walls.size else None,
                total_wall_s=float(walls.sum()), by=by,
                failures=[dict(seed=r["seed"], causes=r["causes"]) for r in results
                          if not r["success"]])


def markdown(results: list, root: Path | None = None) -> str:
    """The study's summary table and per-group success counts, for benchmarks/README.md."""
    s = summarise(results)
    lines = [
        f"{s['successes']} of {s['cases']} cases succeed ({100 * s['success_rate']:.0f}%); "
        f"wall time per case (imports excluded, compile included): median "
        f"{s['median_wall_s']:.0f} s, worst {s['worst_wall_s']:.0f} s, all "
        f"{s['total_wall_s'] / 60:.0f} min.",
        "",
        "| group | value | successes / cases |",
        "| --- | --- | --- |",
    ]
    for key, groups in s["by"].items():
        for name, (k, n) in sorted(groups.items()):
            lines.append(f"| {key} | {name} | {k} / {n} |")
    ident = [p for r in results for p in r["parameters"].values() if p["identifiable"]]
    err = np.abs([p["error_in_se"] for p in ident if p["value"] is not None])
    rat = np.asarray([p["se_over_crb"] for p in ident if p["value"] is not None])
    if err.size:
        lines += [
            "",
            f"Coefficients the bound calls identifiable: {len(ident)} (of "
            f"{sum(len(r['parameters']) for r in results)} fitted); |error| / reported std "
            f"error: median {np.median(err):.2f}, 95th percentile {np.percentile(err, 95):.2f}, "
            f"largest {err.max():.2f}; reported std error / bound: {rat.min():.2f} to "
            f"{rat.max():.2f} (median {np.median(rat):.2f}).",
        ]
    if root is not None:
        texts = [(root / f"case{r['seed']:03d}" / "fit.txt") for r in results]
        g = [t for t in texts if t.exists() and "global stage:" in t.read_text()]
        lines += ["", f"The global stage (random starts) ran in {len(g)} of {len(results)} "
                  "cases; the others converged to the noise from the file's values by "
                  "continuation alone."]
    if s["failures"]:
        lines += ["", "Failures:", ""]
        for f in s["failures"]:
            lines.append(f"- case {f['seed']}: {'; '.join(f['causes'])}")
    return "\n".join(lines)


def plot(results: list, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))
    err, rat = [], []
    for r in results:
        for p in r["parameters"].values():
            if p["identifiable"] and p["value"] is not None:
                err.append(p["error_in_se"])
                rat.append(p["se_over_crb"])
    err = np.clip(np.asarray(err, float), -10, 10)
    ax[0].hist(err, bins=np.linspace(-10, 10, 41), color="C0")
    ax[0].axvline(-3, color="k", ls="--")
    ax[0].axvline(3, color="k", ls="--")
    ax[0].set_xlabel("(fitted - truth) / reported std error (identifiable by the bound)")
    ax[0].set_ylabel("coefficients")
    ax[1].hist(np.log2(np.clip(np.asarray(rat, float), 1 / 8, 8)), bins=30, color="C1")
    ax[1].axvline(-1, color="k", ls="--")
    ax[1].axvline(1, color="k", ls="--")
    ax[1].set_xlabel("log2(reported std error / Cramér-Rao bound)")
    for i, r in enumerate(results):
        ax[2].scatter(i, r["wall_s"], color="C2" if r["success"] else "C3",
                      marker={"auviking": "o", "box60-vectored4": "s"}.get(r["layout"], "^"))
    ax[2].set_xlabel("case")
    ax[2].set_ylabel("wall time [s] (green: success, red: failure)")
    s = summarise(results)
    fig.suptitle(f"auvjax fit, default settings, on {s['cases']} independent cases: "
                 f"{s['successes']} succeed ({100 * s['success_rate']:.0f}%); median "
                 f"{s['median_wall_s']:.0f} s, worst {s['worst_wall_s']:.0f} s")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv=None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the first 10 cases")
    ap.add_argument("--cases", type=int, default=50)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--root", default=str(HERE / "study"))
    ap.add_argument("--out", default=str(HERE / "robustness.json"))
    ap.add_argument("--plot", default=str(HERE / "robustness.png"))
    a = ap.parse_args(argv)
    from auvjax.io import atomic_write_text

    n = 10 if a.quick else a.cases
    out = Path(a.out)
    done = {r["seed"]: r for r in json.loads(out.read_text())["results"]} if out.exists() else {}
    for seed in range(a.first, a.first + n):
        if seed in done:
            continue
        r = run_case(seed, Path(a.root))
        done[seed] = r
        print(f"case {seed:3d} {r['layout']:16s} {r['suite']:20s} {r['manoeuvres']:6s} "
              f"{'ok  ' if r['success'] else 'FAIL'} {r['wall_s']:6.1f} s "
              f"{r['iterations']} it  {'; '.join(r['causes'])}", flush=True)
        results = [done[k] for k in sorted(done)]
        atomic_write_text(out, json.dumps(dict(summary=summarise(results), results=results),
                                          indent=1))
    results = [done[k] for k in sorted(done) if a.first <= k < a.first + n]
    s = summarise(results)
    print(json.dumps({k: v for k, v in s.items() if k != "failures"}, indent=1))
    for f in s["failures"]:
        print("failed:", f)
    plot(results, Path(a.plot))
    print(markdown(results, Path(a.root)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
