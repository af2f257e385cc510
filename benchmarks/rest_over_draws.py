"""Issue 13's left-over: can the planned rest hold over the coefficient draws? Measured, not built.

    python benchmarks/rest_over_draws.py   # about a minute on 2 cores

The four runs of ``benchmarks/plan_auviking_rest`` (``--rest 2.5``), their knots read back from
the run files, with the planner's 8 constraint draws (``coefficient_draws``, spread 0.3, the
corners included): each run's largest end |velocity| and |Euler rate| at the planning values
and over the draws, as planned and after a Levenberg-Marquardt correction of the last three
free knots on the end state of all 9 (least squares over the draws, the correction
``DesignObjective.settle`` makes at the planning values alone). Results:
``benchmarks/rest_over_draws.json`` (written whole, temp then rename).
"""

from __future__ import annotations

import json
import sys
import tomllib
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
PLAN = HERE / "plan_auviking_rest"
FREE = "drag.cd,drag.rotational,thrusters.*.gamma,thrusters.*.dbeta"


def _ends(r):
    r = np.abs(np.asarray(r))
    return dict(speed_planning=float(r[0, :3].max()), rate_planning=float(r[0, 3:].max()),
                speed_draws=float(r[1:, :3].max()), rate_draws=float(r[1:, 3:].max()))


def main() -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import auvjax

    auvjax.configure_xla()
    from auvjax import load_vehicle
    from auvjax.design import experiment as ex
    from identification.sensors import load_sensors

    rep = json.loads((PLAN / "report.json").read_text())
    veh = load_vehicle("auviking")
    suite = load_sensors(rep["sensors"], veh.n_thrusters, "free", base_rate=100.0)
    grid = ex.InputGrid(rep["run_duration_s"], rep["knot_dt_s"], rep["vmax_V"],
                        veh.n_thrusters, rest=rep["rest_s"])
    em = ex.ExperimentModel(veh, FREE, suite, grid)
    ps = ex.PlanSettings()
    draws = jnp.asarray(ex.coefficient_draws(em.space, ps.constraint_draws, rep["spread"],
                                             rep["seed"] + 2, corners=True))
    thetas = jnp.concatenate([em.theta0[None], draws])
    rows = jnp.asarray(np.flatnonzero(grid.free_knots[1:])[-3:])

    def end_all(b, a):
        v = grid.volts(a.at[rows].set(b))
        r = jax.vmap(lambda th: em.paths(em.vehicle, th, v)[-1, :6])(thetas)
        return r, r

    @jax.jit
    def end_and_jacobian(a):
        J, r = jax.jacfwd(end_all, has_aux=True)(a[rows], a)
        return r, J.reshape(r.shape[0] * r.shape[1], -1)

    out = []
    for k in range(1, rep["runs"] + 1):
        run = tomllib.loads((PLAN / f"run{k}.toml").read_text())
        V = np.stack([np.asarray(run["voltages"][f"V{i}"])[:, 1]
                      for i in range(1, veh.n_thrusters + 1)], 1)
        a = jnp.asarray(np.arctanh(np.clip(V[1:] / grid.vmax, -0.999999, 0.999999)))
        r, J = (np.asarray(x) for x in end_and_jacobian(a))
        row = dict(run=k, planned=_ends(r))
        res, lam = r.reshape(-1), 1e-3
        for _ in range(8):
            JtJ = J.T @ J
            step = np.linalg.solve(JtJ + lam * np.diag(np.diag(JtJ)), J.T @ res)
            a1 = a.at[rows].set(jnp.asarray(np.clip(np.asarray(a[rows])
                                                    - step.reshape(len(rows), -1), -3, 3)))
            r1, J1 = (np.asarray(x) for x in end_and_jacobian(a1))
            if np.all(np.isfinite(r1)) and r1.reshape(-1) @ r1.reshape(-1) < res @ res:
                a, r, J, res, lam = a1, r1, J1, r1.reshape(-1), lam / 3
            else:
                lam *= 4
        row["braked_over_draws"] = _ends(r)
        out.append(row)
        print(json.dumps(row), flush=True)
    target = HERE / "rest_over_draws.json"
    tmp = target.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(out, indent=1) + "\n")
    tmp.replace(target)
    print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
