"""Identification end-to-end: ``identification.fit`` against least_squares + finite differences.

The standard synthetic set (issue 4): the free-swimming dive, surge, turn and zigzag of
``identification.synthetic`` made by the perturbed AUViking (``synthetic.PERTURBATION``), noisy,
multi-rate and gappy; drag, rotational drag, gamma and dbeta free (12 values, log transform).
The noise of every channel is given (the sensors' own std), one noise round, so both fits
minimise the same weighted cost 1/2 sum ((yhat - y) / sigma)^2 over the logged samples. The
settings are those of the README's ``auvjax fit`` command: RK4 at 5 ms (``fit_dt``), and the
initial pose and velocities of each log fitted too (``fit_free_initial``, default ``body``):
taken from the noisy first samples instead, a spurious 1 cm/s heave or surge decays only
through quadratic drag (time constant ~100 s at that speed) and the fit stalls far above the
noise level (cost 3e5 for 5.3e4 samples; the truth itself scores 3.8e5 there).

The alternative is what a user without a differentiable simulator runs:
``scipy.optimize.least_squares`` (trf, 2-point finite-difference Jacobian) over the numpy model
integrated by ``solve_ivp`` (RK45, rtol 1e-6, atol 1e-9) at the logs' sample times, from the
same start, the same initial states and the same parameter transform. It is timed until its
cost first comes within 1e-4 (relative) of the numpy cost at auvjax's answer, or until its
time budget runs out (then the ratio is a lower bound).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import numpy_model as nm

STANDARD_FREE = "drag.cd,drag.rotational,thrusters.*.gamma,thrusters.*.dbeta"
SCENARIOS = ("dive", "surge", "turn", "zigzag")


class _Budget(Exception):
    pass


def make_logs(vehicle, folder: Path, duration: float | None = None):
    """The standard synthetic logs (optionally cut to ``duration`` s each), read back."""
    from auvjax.logwriter import write_log
    from identification import read_log, synthetic

    truth = synthetic.perturbed_vehicle(vehicle)
    logs = []
    for i, name in enumerate(SCENARIOS):
        sc = synthetic.SCENARIOS[name]
        if duration is not None:
            sc = sc.with_times(duration=min(duration, sc.duration))
        cols, meta, order = synthetic.make_free_log(truth, sc, seed=i)
        path = folder / f"{name}.csv"
        write_log(path, cols, meta, order)
        logs.append(read_log(path, vehicle))
    return truth, logs


def initial_states(problem, n_logs: int, z=None) -> list[np.ndarray]:
    """Each log's initial state as the fit has it at z (its first samples, 0 where unmeasured,
    plus any free initial-state entries of z)."""
    x0 = [None] * n_logs
    states = problem.initial_states(problem.z0() if z is None else z)
    for g, xs in zip(problem.groups, states, strict=True):
        for s in range(xs.shape[0]):
            if g.src_first[s]:
                x0[int(g.src_log[s])] = np.asarray(xs[s], dtype=np.float64)
    return x0


class NumpyObjective:
    """The same weighted residuals over the numpy model, integrated by solve_ivp."""

    def __init__(self, vehicle, problem, logs, sigma):
        self.vehicle, self.problem, self.logs = vehicle, problem, logs
        self.space = problem.space
        self.n = vehicle.n_thrusters
        self.sigma = sigma
        self.inputs = []
        for log in logs:
            prof = log.voltage_profile(self.n)
            self.inputs.append((np.asarray(prof.times) - log.t0, np.asarray(prof.volts)))
        self.evaluations = 0
        self.trace: list[tuple[float, float]] = []  # (seconds since start, cost)
        self.t0 = None
        self.budget = None
        self.target = None
        self.reached = None

    def check_budget(self):
        if self.t0 is not None and self.budget is not None:
            if time.perf_counter() - self.t0 > self.budget:
                raise _Budget()

    def residual(self, z):
        """Weighted residuals at z = (theta, free initial-state entries), as the fit's z."""
        self.check_budget()
        z = np.asarray(z, dtype=np.float64)
        vehicle = self.space.apply(self.vehicle, jnp.asarray(z[: self.space.n]))
        x0s = initial_states(self.problem, len(self.logs), z)
        q = nm.prepare(nm.params_from_vehicle(vehicle))
        parts = []
        for log, (times, volts), x0 in zip(self.logs, self.inputs, x0s, strict=True):
            t = log.t - log.t0
            sol = nm.solve_ivp_run(q, times, volts, float(t[-1]), t_eval=t, x0=x0,
                                   check=self.check_budget)
            ok = sol.status == 0 and sol.y.shape[1] == t.size
            V = nm.voltages_at(times, volts, t)
            out = nm.channels(sol.y.T, V, q) if ok else {}
            for c, y in log.channels.items():
                if c not in self.sigma:
                    continue
                valid = ~np.isnan(y)
                yhat = out[c][valid] if ok else np.full(valid.sum(), 1e6)
                parts.append((yhat - y[valid]) / self.sigma[c])
        r = np.concatenate(parts)
        self.evaluations += 1
        if self.t0 is not None:
            cost = 0.5 * float(r @ r)
            now = time.perf_counter() - self.t0
            self.trace.append((now, cost))
            if self.target is not None and self.reached is None and cost <= self.target:
                self.reached = now
        return r


def run_fit_rows(b):
    """Rows: our fit (wall incl. compile, iterations, cost), then least_squares + FD."""
    import jax
    from scipy.optimize import least_squares

    from auvjax import load_vehicle
    from identification import fit, synthetic

    cfg = b.cfg
    veh = load_vehicle("auviking")
    with tempfile.TemporaryDirectory() as tmp:
        truth, logs = make_logs(veh, Path(tmp), cfg.get("fit_log_seconds"))
    noise = {k: s.noise for k, s in synthetic.FREE_SENSORS.items()}
    total = sum(log.duration for log in logs)
    from identification.settings import Settings

    free_initial = tuple(x for x in str(cfg.get("fit_free_initial") or "").split(",") if x)
    jax.clear_caches()  # the fit compiles its own programs from scratch
    res = fit(veh, logs, STANDARD_FREE, noise=noise, noise_rounds=1,
              settings=Settings(free_initial=free_initial, dt=cfg.get("fit_dt", Settings.dt)),
              max_iterations=cfg.get("fit_max_iterations", 50), progress=None)
    extra = res.problem.size - res.space.n
    b.add(f"auvjax fit, {len(logs)} logs ({total:g} s), {res.space.n} parameters"
          + (f" + {extra} initial-state entries" if extra else "") + ": wall incl. compile",
          res.wall_time_s, "s",
          f"compile {res.compile_time_s:.1f} s; {res.iterations} iterations; cost "
          f"{res.cost:.6g}; converged {res.converged} ({res.message})",
          key="fit_wall", iterations=res.iterations, cost=res.cost, converged=res.converged,
          compile_s=res.compile_time_s)
    worst = max(abs(e.value / float(_truth_value(truth, e)) - 1) for e in res.estimates)
    b.add("  largest relative error of a fitted value vs the truth", worst, "",
          "all 12, identifiable or not")
    # The same fit by least_squares + finite differences over the numpy model.
    sigma = {c: _sigma_of(noise, c) for log in logs for c in log.channels}
    sigma = {c: s for c, s in sigma.items() if s is not None}
    obj = NumpyObjective(veh, res.problem, logs, sigma)
    t0 = time.perf_counter()
    r_ours = obj.residual(np.asarray(res.z))
    t_eval = time.perf_counter() - t0
    target = 0.5 * float(r_ours @ r_ours)
    b.add("numpy model's cost at auvjax's fitted values", target, "",
          f"auvjax's own cost {res.cost:.6g} (RK4 at {res.settings.dt:g} s); one numpy "
          f"residual evaluation {t_eval:.1f} s", key="fit_np_cost_at_ours")
    obj.target = target * (1 + 1e-4)
    obj.budget = cfg["fit_ls_budget_s"]
    obj.t0 = time.perf_counter()
    status = "converged"
    try:
        ls = least_squares(obj.residual, res.problem.z0(), jac="2-point", method="trf")
        status = f"{ls.message} ({ls.nfev} evaluations, {ls.njev} Jacobians)"
    except _Budget:
        status = f"stopped at its {obj.budget:g} s budget"
    wall = time.perf_counter() - obj.t0
    best = min(c for _, c in obj.trace) if obj.trace else float("nan")
    reached = obj.reached
    b.add("least_squares + 2-point FD over numpy/solve_ivp: time to auvjax's cost",
          reached if reached is not None else wall, "s",
          ("" if reached is not None else "NOT reached; lower bound; ")
          + f"best cost {best:.6g}; {obj.evaluations} residual evaluations; {status}",
          key="fit_ls_time", reached=reached is not None, best_cost=best, ls_wall=wall)
    ratio = (reached if reached is not None else wall) / res.wall_time_s
    b.add("  speed-up of auvjax's fit (incl. compile)", ratio, "x",
          ("target >= 30x" if reached is not None else "lower bound: least_squares had not "
           "reached the cost"), key="fit_ratio", lower_bound=reached is None)


def _truth_value(truth, estimate):
    from auvjax.fields import get_value

    return get_value(truth, estimate.paths[0])


def _sigma_of(noise, channel):
    if channel in noise:
        return noise[channel]
    for prefix, s in noise.items():
        if channel.startswith(prefix) and channel[len(prefix):].isdigit():
            return s
    return None
