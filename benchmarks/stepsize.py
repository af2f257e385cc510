"""Issue 15's rows: what ``--dt auto`` and the IMEX step buy, each against a baseline run here.

    python benchmarks/stepsize.py            # everything (about 10 minutes on 2 cores)
    python benchmarks/stepsize.py --quick    # the stability table and the fit only

1. Stability and accuracy: the seed's surge, dive and turn by RK4 and by the IMEX pair at
   5, 10, 20, 25, 50 and 100 ms, largest position and angle error against RK4 at 0.25 ms, and
   RK4's stability limit from the thrusters' eigenvalues (``auvjax.stepsize``).
2. The issue's sweep from the CLI (4,096 variants of the 30 s surge, default settings: the step
   chosen), wall time with compile, and its largest metric difference from the same sweep at a
   0.25 ms step; sequential ``solve_ivp`` RK45 (rtol 1e-6) on the numpy model, timed on a few
   variants and scaled to 4,096.
3. The standard 4-log fit (``auvjax make-logs`` logs) with default settings against
   ``--dt 0.005`` and ``--dt 0.001``: wall time, and the fitted values' change against the 1 ms
   fit in units of its standard errors.

Every CLI run is a fresh process with the compilation cache off (``AUVJAX_CACHE_DIR=``), so
compile is included. Results: ``benchmarks/stepsize.json`` (written whole, temp then rename).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
AUVJAX = [sys.executable, "-m", "auvjax.cli"]
SWEEP = ["sweep", "auviking", "--scenario", "surge", "--duration", "30",
         "--vary", "thrusters.port.position[2]=-0.04:0.04:64",
         "--vary", "drag.cp_pos[0][2]=-0.05:0:64", "--quiet"]
FREE = "drag.cd,drag.rotational,thrusters.*.gamma,thrusters.*.dbeta"


def _cli(args, cwd):
    env = dict(os.environ, AUVJAX_CACHE_DIR="")
    t0 = time.perf_counter()
    out = subprocess.run(AUVJAX + args, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if out.returncode not in (0,):
        raise RuntimeError(f"auvjax {' '.join(args)} failed:\n{out.stdout}\n{out.stderr}")
    return wall, out.stdout


def stability_table():
    import jax

    jax.config.update("jax_enable_x64", True)
    from auvjax import BUILTIN_SCENARIOS, simulate, stepsize
    from auvjax.rollouts import SimulationError
    from auvjax.vehicle_file import builtin_vehicles, load_vehicle

    veh = load_vehicle(builtin_vehicles()["auviking"])
    rows = []
    for name in ("surge", "dive", "turn"):
        sc = BUILTIN_SCENARIOS[name]
        prof = sc.profile(veh)
        ref = np.asarray(simulate(veh, prof, sc.duration, 2.5e-4, 0.1).x)
        lim = stepsize.choose_step(veh, [prof], sc.duration, np.zeros((18, 1)), 0.1,
                                   method="rk4", tol=(1e9, 1e9)).stable_dt
        for dt in (5e-3, 1e-2, 2e-2, 2.5e-2, 5e-2, 1e-1):
            for method in ("rk4", "imex"):
                try:
                    x = np.asarray(simulate(veh, prof, sc.duration, dt, 0.1, method=method).x)
                    e_pos = float(np.max(np.abs(x[:, 6:9] - ref[:, 6:9])))
                    e_ang = float(np.max(np.abs(x[:, 9:12] - ref[:, 9:12])))
                    note = ""
                except SimulationError as exc:
                    e_pos = e_ang = None
                    note = str(exc)
                rows.append(dict(scenario=name, method=method, dt=dt, error_pos=e_pos,
                                 error_ang=e_ang, note=note, rk4_stable_dt=lim))
                print(f"{name:6s} {method:5s} dt {dt:6g}: "
                      + (f"{e_pos:.2e} m {e_ang:.2e} rad" if e_pos is not None else note),
                      flush=True)
    return rows


def sweep_rows(work: Path):
    from auvjax.design.sweep import read_sweep

    wall_auto, out = _cli(SWEEP + ["--out", "auto.csv"], work)
    wall_fine, _ = _cli(SWEEP + ["--out", "fine.csv", "--dt", "0.00025", "--yes"], work)
    wall_1ms, _ = _cli(SWEEP + ["--out", "ms.csv", "--dt", "0.001"], work)
    from auvjax.metrics import METRICS

    def table(name):
        _, header, rows = read_sweep(work / name)
        col = {h: i for i, h in enumerate(header)}
        return {m: np.array([float(r[col[m]]) for r in rows]) for m in METRICS if m in col}

    a, f = table("auto.csv"), table("fine.csv")
    diffs = {m: float(np.nanmax(np.abs(a[m] - f[m]))) for m in a if np.all(np.isfinite(a[m]))}
    rel = {m: float(np.nanmax(np.abs(a[m] - f[m]) / np.maximum(np.abs(f[m]), 1e-300)))
           for m in a if np.all(np.isfinite(a[m]))}
    # sequential solve_ivp on the numpy model, a few variants, scaled to 4,096
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy_model as nm

    from auvjax import BUILTIN_SCENARIOS
    from auvjax.fields import set_values
    from auvjax.vehicle_file import builtin_vehicles, load_vehicle

    veh = load_vehicle(builtin_vehicles()["auviking"])
    prof = BUILTIN_SCENARIOS["surge"].profile(veh)
    times, volts = np.asarray(prof.times), np.asarray(prof.volts)
    n_ivp, t0 = 4, time.perf_counter()
    for z in np.linspace(-0.04, 0.04, n_ivp):
        q = nm.prepare(nm.params_from_vehicle(set_values(veh, {"thrusters.port.position[2]": z})))
        nm.solve_ivp_run(q, times, volts, 30.0, t_eval=np.arange(3001) * 0.01)
    ivp_per = (time.perf_counter() - t0) / n_ivp
    return dict(wall_auto_s=wall_auto, wall_1ms_s=wall_1ms, wall_025ms_s=wall_fine,
                chosen=[ln for ln in out.splitlines() if "chosen" in ln],
                metric_max_abs_diff_vs_025ms=diffs, metric_max_rel_diff_vs_025ms=rel,
                solve_ivp_per_variant_s=ivp_per,
                solve_ivp_4096_s=ivp_per * 4096, speedup_vs_solve_ivp=ivp_per * 4096 / wall_auto)


def fit_rows(work: Path):
    _cli(["make-logs", "--out-dir", "logs"], work)
    logs = [f"logs/{n}.csv" for n in ("dive", "surge", "turn", "zigzag")]
    res = {}
    for dt in ("auto", "0.005", "0.001"):
        wall, out = _cli(["fit", "auviking", *logs, "--free", FREE, "--dt", dt, "--quiet",
                          "--report", f"fit_{dt}.json", "--out", f"fit_{dt}.toml"], work)
        rep = json.loads((work / f"fit_{dt}.json").read_text())
        res[dt] = dict(wall_s=wall, report=rep)
        print(f"fit --dt {dt}: {wall:.1f} s wall", flush=True)
    ref = res["0.001"]["report"]["parameters"]
    out = {}
    for dt, r in res.items():
        p = r["report"]["parameters"]
        out[dt] = dict(wall_s=r["wall_s"], iterations=r["report"]["iterations"],
                       max_change_in_se_vs_1ms=max(abs(p[k]["value"] - ref[k]["value"])
                                                   / ref[k]["std_error"] for k in ref))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    result = {"stability": stability_table()}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        result["fit"] = fit_rows(work)
        if not args.quick:
            result["sweep"] = sweep_rows(work)
    path = HERE / "stepsize.json"
    fd, tmp = tempfile.mkstemp(dir=HERE, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(result, f, indent=1)
    os.replace(tmp, path)
    print(json.dumps({k: v for k, v in result.items() if k != "stability"}, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
