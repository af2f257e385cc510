"""Fit vehicle and thruster coefficients to logs, with standard errors and identifiability.

:func:`fit` does the whole job: build the least-squares problem (:mod:`.objective`), weight each
channel by its noise standard deviation (given, or estimated: first from the data's own
third differences, then from the fit's residuals, refitting until the weights settle), run the
optimiser (:mod:`.optimize`), and derive the statistics at the optimum:

- covariance of the fitted values from the Gauss-Newton Hessian, Cov = s^2 (J^T J)^-1, with
  s^2 = 2 cost / (M - P) when the noise was estimated (1 when every channel's noise was
  given), mapped to physical units by the delta method (dp/dtheta of each transform);
- standard errors, relative standard errors and the correlation matrix;
- a parameter is *not identifiable* from these logs when its relative standard error exceeds
  ``rse_threshold`` or its correlation with another fitted value exceeds ``corr_threshold``
  in magnitude; the warnings name it and its partners;
- per channel, as MATLAB's ``nlgreyest`` reports fit quality: NRMSE = |y - yhat| /
  |y - mean(y)| and fit % = 100 (1 - NRMSE), over all logs and per log.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import jax.numpy as jnp
import numpy as np

from auvjax.vehicle import Vehicle, get_value
from identification.logs import Log
from identification.objective import FitSetupError, Problem, Settings
from identification.optimize import OptimizeResult, bfgs, levenberg_marquardt
from identification.parameters import ParameterSpace

__all__ = [
    "fit",
    "FitResult",
    "ParameterEstimate",
    "StateEstimate",
    "ChannelFit",
    "noise_from_data",
    "fit_quality",
    "OPTIMIZERS",
    "truth_comparison",
]

OPTIMIZERS = ("lm", "bfgs")


@dataclass(frozen=True)
class ParameterEstimate:
    """One fitted value (a path, or a tied group of paths).

    Attributes:
        name: path or tie pattern; paths: the scalar paths it sets.
        value, initial: fitted and starting physical values.
        std_error: standard error in physical units (inf if the data do not constrain it).
        relative_std_error: std_error / |value|.
        identifiable: False when the data cannot pin it down (see ``reasons``).
        reasons: why not (relative error above threshold, correlated partners).
        transform: the reparameterisation used.
    """

    name: str
    paths: tuple
    value: float
    initial: float
    std_error: float
    relative_std_error: float
    identifiable: bool
    reasons: tuple
    transform: str


@dataclass(frozen=True)
class StateEstimate:
    """A fitted initial (or shooting-segment) state element."""

    name: str
    value: float
    initial: float
    std_error: float


@dataclass(frozen=True)
class ChannelFit:
    """Fit quality of one channel: samples, RMSE, NRMSE, fit %, noise std used."""

    n: int
    rmse: float
    nrmse: float
    fit_percent: float
    noise_std: float


@dataclass
class FitResult:
    """Everything a fit produced (see :func:`fit`)."""

    vehicle: Vehicle
    start_vehicle: Vehicle
    space: ParameterSpace
    problem: Problem
    z: np.ndarray
    estimates: list
    states: list
    correlation: np.ndarray  # over estimates + free initial states (names in corr_names)
    corr_names: list
    covariance_theta: np.ndarray  # (P_total, P_total) in the optimiser's variables
    channels: dict  # name -> ChannelFit over all logs
    per_log: dict  # log name -> {channel: ChannelFit}
    noise: dict  # channel -> std used in the final weights
    noise_estimated: dict  # channel -> bool
    noise_from_data: dict  # channel -> std from third differences of the data (diagnostic)
    noise_from_residuals: dict  # channel -> std of the final residuals (diagnostic)
    residual_variance: float  # s^2 = 2 cost / (M - P)
    rounds: list  # OptimizeResult per noise round
    optimizer: str
    cost: float
    iterations: int
    converged: bool
    message: str
    wall_time_s: float
    compile_time_s: float
    warnings: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    # log -> channel -> dict(t, y, yhat, t_sim, sim)
    predictions: dict = field(default_factory=dict)
    settings: Settings | None = None
    rse_threshold: float = 0.02
    corr_threshold: float = 0.95

    def estimate(self, name: str) -> ParameterEstimate:
        """The estimate of a parameter by name (or by one of a tied group's paths)."""
        for e in self.estimates:
            if e.name == name or name in e.paths:
                return e
        raise KeyError(name)


def noise_from_data(logs: Sequence[Log], channel: str) -> float | None:
    """Noise std of a channel from its samples alone (before any fit).

    Third differences d3 = y[i+3] - 3 y[i+2] + 3 y[i+1] - y[i] of consecutive, equally spaced
    samples: white noise of std s gives var(d3) = 20 s^2, while a smooth signal contributes
    only h^3 d^3y/dt^3, so s = 1.4826 median(|d3|) / sqrt(20) (the median makes the rare
    transients, steps in a voltage for instance, count for nothing). Pooled over logs; None if no
    four consecutive equally spaced samples exist.
    """
    d3_all = []
    for log in logs:
        if channel not in log.channels:
            continue
        t, y = log.samples(channel)
        if t.size < 4:
            continue
        h = np.diff(t)
        even = (np.abs(h[:-2] - h[1:-1]) <= 1e-6 * h[1:-1]) & (
            np.abs(h[2:] - h[1:-1]) <= 1e-6 * h[1:-1]
        )
        d3 = (y[3:] - 3.0 * y[2:-1] + 3.0 * y[1:-2] - y[:-3])[even]
        d3_all.append(d3)
    if not d3_all or not sum(d.size for d in d3_all):
        return None
    d3 = np.concatenate(d3_all)
    return float(1.4826 * np.median(np.abs(d3)) / math.sqrt(20.0))


def fit_quality(y: np.ndarray, yhat: np.ndarray, noise_std: float = math.nan) -> ChannelFit:
    """NRMSE = |y - yhat| / |y - mean(y)| and fit % = 100 (1 - NRMSE) (nlgreyest's)."""
    e = y - yhat
    dev = float(np.linalg.norm(y - np.mean(y))) if y.size else 0.0
    nrmse = float(np.linalg.norm(e)) / dev if dev > 0 else math.inf
    return ChannelFit(
        n=int(y.size),
        rmse=float(np.sqrt(np.mean(e * e))) if y.size else math.nan,
        nrmse=nrmse,
        fit_percent=100.0 * (1.0 - nrmse) if math.isfinite(nrmse) else -math.inf,
        noise_std=float(noise_std),
    )


def _given_noise(noise: Mapping[str, float] | None, channels: Sequence[str]) -> dict:
    """{channel: std} from user input keyed by channel (``z``) or per-thruster prefix
    (``Omega`` = every Omega<k>)."""
    out = {}
    for key, value in (noise or {}).items():
        value = float(value)
        if not (value > 0 and math.isfinite(value)):
            raise FitSetupError(f"noise {key}={value!r}: must be a positive number")
        hits = [c for c in channels if c == key or (c.startswith(key) and c[len(key):].isdigit())]
        if not hits:
            raise FitSetupError(f"noise {key!r}: no such channel in the logs "
                                f"({', '.join(channels)})")
        for c in hits:
            out[c] = value
    return out


def _correlation(cov: np.ndarray) -> np.ndarray:
    """Correlation matrix of a covariance; undefined entries (infinite variance) are NaN."""
    sd = np.sqrt(np.diag(cov))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)
    return corr


def _judge(prm, value, se, corr, i, names, rse_threshold, corr_threshold, reasons=()):
    """The :class:`ParameterEstimate` of parameter ``prm`` (row ``i`` of ``corr``, whose
    columns are ``names``), not identifiable for any of ``reasons``, a relative standard error
    above ``rse_threshold`` or a correlation beyond ``corr_threshold`` with another."""
    rse = se / abs(value) if value != 0 else math.inf
    reasons = list(reasons)
    if not rse <= rse_threshold:
        reasons.append(f"relative std error {_pct(rse)} > {_pct(rse_threshold)}")
    partners = [(names[j], corr[i, j]) for j in range(len(names))
                if j != i and np.isfinite(corr[i, j]) and abs(corr[i, j]) > corr_threshold]
    if partners:
        reasons.append("correlated with " + ", ".join(f"{n} ({c:+.3f})" for n, c in partners))
    return ParameterEstimate(
        name=prm.name, paths=prm.paths, value=float(value), initial=prm.initial,
        std_error=float(se), relative_std_error=float(rse), identifiable=not reasons,
        reasons=tuple(reasons), transform=prm.transform,
    )


def _covariance(A: np.ndarray) -> np.ndarray:
    """(J^T J)^-1 with unconstrained directions mapped to infinite variance.

    Scaled to unit diagonal first (the correlation form, whose conditioning is what matters),
    then inverted by eigen-decomposition; eigenvalues below 1e-13 of the largest count as 0,
    and variance along them as infinite for every parameter that has a component there.
    """
    n = A.shape[0]
    d = np.sqrt(np.maximum(np.diag(A), 0.0))
    ok = d > 0
    cov = np.full((n, n), np.nan)
    if not ok.any():
        np.fill_diagonal(cov, np.inf)
        return cov
    Ao = A[np.ix_(ok, ok)] / np.outer(d[ok], d[ok])
    lam, V = np.linalg.eigh(Ao)
    good = lam > 1e-13 * lam.max()
    Ci = (V[:, good] / lam[good]) @ V[:, good].T
    C = Ci / np.outer(d[ok], d[ok])
    bad_dirs = V[:, ~good]
    inf_par = np.any(np.abs(bad_dirs) > 1e-6, axis=1) if bad_dirs.size else np.zeros(ok.sum(), bool)
    C = C.copy()
    C[inf_par, :] = np.nan
    C[:, inf_par] = np.nan
    C[inf_par, inf_par] = np.inf
    idx = np.flatnonzero(ok)
    cov[np.ix_(idx, idx)] = C
    for i in np.flatnonzero(~ok):
        cov[i, i] = np.inf
    return cov


def fit(
    vehicle: Vehicle,
    logs: Sequence[Log],
    free,
    *,
    tie=None,
    bounds: Mapping[str, tuple] | None = None,
    transforms: Mapping[str, str] | None = None,
    noise: Mapping[str, float] | None = None,
    optimizer: str = "lm",
    settings: Settings | None = None,
    max_iterations: int = 50,
    noise_rounds: int = 3,
    rse_threshold: float = 0.02,
    corr_threshold: float = 0.95,
    gradient: str = "forward",
    start: Mapping[str, float] | None = None,
    reuse: Problem | None = None,
    progress: Callable | None = print,
) -> FitResult:
    """Fit free vehicle parameters to logs.

    Args:
        vehicle: the starting vehicle; everything not freed keeps its value.
        logs: parsed logs (:func:`identification.logs.read_log`), free and/or bench mode.
        free: paths / globs to fit (``"drag.cd,thrusters.*.gamma"``).
        tie: globs whose matches share one value.
        bounds: {glob: (lower, upper)}; transforms: {glob: transform name}.
        noise: {channel or prefix: std}; channels not given are estimated.
        optimizer: ``lm`` (Levenberg-Marquardt) or ``bfgs``.
        settings: simulation and comparison options (:class:`~.objective.Settings`).
        max_iterations: per noise round.
        noise_rounds: most fits while re-estimating the noise (1: keep the first estimate).
        rse_threshold: relative standard error above which a value is not identifiable.
        corr_threshold: |correlation| above which both values are not identifiable.
        gradient: BFGS gradient by ``forward`` mode (J^T r, the default) or ``reverse`` mode.
        start: {parameter name: starting value} overriding the vehicle's (for tests of
            convergence from far away).
        reuse: a problem (``result.problem`` of an earlier fit) whose compiled functions to
            reuse: logs of the same layout with other measured values, same everything else.
        progress: receives lines of progress text (None: silent).

    Returns:
        :class:`FitResult`.
    """
    t_start = time.perf_counter()
    say = progress or (lambda s: None)
    if optimizer not in OPTIMIZERS:
        raise FitSetupError(f"optimizer {optimizer!r}: expected one of {', '.join(OPTIMIZERS)}")
    if gradient not in ("forward", "reverse"):
        raise FitSetupError(f"gradient {gradient!r}: expected 'forward' or 'reverse'")
    settings = settings or Settings()
    space = ParameterSpace(vehicle, free, tie=tie, bounds=bounds, transforms=transforms)
    notes = list(space.notes)
    for log in logs:
        notes += [f"{log.name}: {n}" for n in log.notes]
    problem = Problem(vehicle, list(logs), space, settings, compile_from=reuse)
    t_compile = time.perf_counter()
    problem.initialise_segments()  # (compiles the linearisation, when it has work to do)
    channels = problem.channel_names
    given = _given_noise(noise, channels)
    from_data = {c: noise_from_data(logs, c) for c in channels}
    sigma = {}
    for c in channels:
        if c in given:
            sigma[c] = given[c]
        else:
            scale = _channel_scale(logs, c)
            s0 = from_data[c] if from_data[c] is not None else 1e-3 * scale
            sigma[c] = max(s0, 1e-9 * scale, 1e-12)
    estimated = {c: c not in given for c in channels}

    M = problem.n_measurements
    P = space.n
    E = problem.size - P
    say(f"fit: {len(logs)} log(s) ({', '.join(log.name for log in logs)}), {M} samples of "
        f"{len(channels)} channels; {P} free parameter(s)"
        + (f" + {E} free state entries" if E else "")
        + f"; {optimizer.upper()}; dt = {settings.dt:g} s"
        + ("" if settings.segment is None else f", shooting segments of {settings.segment:g} s"))
    for g in problem.groups:
        say(f"  {g.model.label()}: {g.n_pieces} pieces of {g.L * settings.dt:g} s, states kept "
            f"every {g.k} step(s)" + ("" if g.k > 1 or _aligned(g) else
                                       f", {settings.interpolation} interpolation between steps"))
    z = problem.z0()
    if start:
        unknown = [k for k in start if k not in space.names]
        if unknown:
            raise FitSetupError(
                f"start {unknown[0]!r}: not a free parameter ({', '.join(space.names)})"
            )
        z[:P] = space.theta_of(start)

    rounds: list[OptimizeResult] = []
    from_residuals: dict = {}
    weights = problem.weights(sigma)
    first = problem.linearize(z, weights)
    first[0].block_until_ready()
    compile_time = time.perf_counter() - t_compile
    say(f"  compiled and linearised "
        f"{'once' if not problem.groups[0].pair_a.size else 'per segment'}"
        f" in {compile_time:.1f} s")
    if not bool(first[1]):
        raise FitSetupError(
            "the simulation of the logs fails at the starting parameters (non-finite state or "
            "Euler singularity); start closer or bound the parameters"
        )
    # Every evaluation is a linearisation (one compiled function): a trial step that the
    # optimiser accepts needs its Jacobian next anyway; only rejected steps waste one.
    cache = {"key": z.tobytes(), "out": first}

    def evaluate(zz):
        zz = np.asarray(zz, dtype=np.float64)
        if cache["key"] != zz.tobytes():
            cache["key"], cache["out"] = zz.tobytes(), problem.linearize(zz, weights)
        return cache["out"]

    def linearize(zz):
        return evaluate(zz)[:4]

    def residual(zz):
        r, ok, _, _ = linearize(zz)
        return r, bool(ok)

    def value_and_grad(zz):
        if gradient == "reverse":
            c, ok, g = problem.value_and_grad_reverse(zz, weights)
            return float(c), np.asarray(g), bool(ok), {}
        r, ok, A, g = linearize(zz)
        cost = 0.5 * float(jnp.sum(r * r)) if bool(ok) else math.inf
        return cost, np.asarray(g), bool(ok), {"A": np.asarray(A)}

    for rnd in range(max(1, noise_rounds)):
        if rnd:
            say(f"  noise round {rnd + 1}: re-weighted from the residuals")
        if optimizer == "lm":
            res = levenberg_marquardt(residual, linearize, z, max_iterations=max_iterations,
                                      progress=say)
        else:
            # Precondition by the Gauss-Newton curvature at the round's start (unit curvature
            # along every axis), and minimise the plain cost 1/2 |r|^2 in those variables.
            A0 = np.asarray(evaluate(z)[2])
            dg = np.sqrt(np.maximum(np.diag(A0), 0.0))
            dg = np.maximum(dg, 1e-8 * max(float(dg.max()), 1e-300))
            res = bfgs(value_and_grad, jnp.asarray(z), max_iterations=max_iterations,
                       precondition=dg, gtol=1e-6, progress=say)
        rounds.append(res)
        z = np.asarray(res.x, dtype=np.float64)
        say(f"  {optimizer.upper()}: {res.message}; {res.iterations} iterations, cost "
            f"{res.cost:.8g}, {res.wall_time_s:.1f} s")
        # Noise std per channel from this fit's residuals (dof-corrected).
        resid = _raw_residuals(problem, evaluate(z)[4])
        for c in channels:
            e = resid[c]
            dof = max(e.size - problem.size * e.size / max(M, 1), 1.0)
            s = math.sqrt(float(np.sum(e * e)) / dof)
            from_residuals[c] = max(s, 1e-9 * _channel_scale(logs, c), 1e-12)
        if not any(estimated.values()) or rnd == noise_rounds - 1 or not res.converged:
            break
        changed = max(abs(math.log(from_residuals[c] / sigma[c])) for c in channels if estimated[c])
        if changed < math.log(1.25):
            say(f"  noise estimates settled (the residuals' differ by at most "
                f"{100 * (math.exp(changed) - 1):.0f}% from the weights used)")
            break
        sigma = {c: from_residuals[c] if estimated[c] else sigma[c] for c in channels}
        weights = problem.weights(sigma)
        cache["key"] = None

    # Statistics at the optimum with the weights it was found with.
    r, ok, A, g, aux = evaluate(z)
    A = np.asarray(A)
    cost = 0.5 * float(jnp.sum(r * r))
    dof = max(M - problem.size, 1)
    s2 = 2.0 * cost / dof
    scale_cov = s2 if any(estimated.values()) else 1.0
    cov = _covariance(A) * scale_cov
    theta = z[:P]
    dpdth = space.derivatives(theta)
    values = np.asarray(space.values(jnp.asarray(theta)))
    se_theta = np.sqrt(np.diag(cov))
    se = np.abs(np.concatenate([dpdth, np.ones(E)])) * se_theta
    # State entries: d x / d s = scale.
    state_vals = problem.state_values(z)
    state_scales = np.asarray([problem.groups[gi].model.scales[problem.groups[gi].free_el[f]]
                               for gi, _, f in problem.state_entries])
    se_states = se_theta[P:] * state_scales if E else np.zeros(0)
    # Correlation over parameters and free *initial* states (not shooting segments).
    keep = list(range(P)) + [P + i for i, (gi, s, _) in enumerate(problem.state_entries)
                             if problem.groups[gi].src_first[s]]
    corr = _correlation(cov[np.ix_(keep, keep)])
    corr_names = space.names + [problem.state_entry_name(i - P) for i in keep[P:]]

    estimates, warnings = [], []
    for i, prm in enumerate(space.params):
        est = _judge(prm, values[i], se[i], corr, i, corr_names, rse_threshold, corr_threshold)
        estimates.append(est)
        if est.reasons:
            warnings.append(f"not identifiable: {prm.name}: " + "; ".join(est.reasons))
    states = [StateEstimate(problem.state_entry_name(i), float(state_vals[i]),
                            float(_state_initial(problem, i)), float(se_states[i]))
              for i in range(E)]

    # Fit quality and predictions.
    preds = _predictions(problem, aux)
    per_log, pooled = {}, {}
    for log_name, chans in preds.items():
        per_log[log_name] = {}
        for c, p in chans.items():
            per_log[log_name][c] = fit_quality(p["y"], p["yhat"], sigma[c])
            pooled.setdefault(c, ([], []))
            pooled[c][0].append(p["y"])
            pooled[c][1].append(p["yhat"])
    channel_fits = {c: fit_quality(np.concatenate(a), np.concatenate(b), sigma[c])
                    for c, (a, b) in pooled.items()}
    for c in channels:
        res_s = from_residuals.get(c, sigma[c])
        if from_data[c] and res_s > 3.0 * from_data[c]:
            warnings.append(
                f"channel {c}: residual std {res_s:.3g} is {res_s / from_data[c]:.1f}x the "
                f"sensor noise seen in the data ({from_data[c]:.3g}): the model does not explain it"
            )
    fitted = space.apply(vehicle, jnp.asarray(theta))
    total_iter = sum(r.iterations for r in rounds)
    last = rounds[-1]
    for w in warnings:
        say("  warning: " + w)
    return FitResult(
        vehicle=_concrete(fitted),
        start_vehicle=vehicle,
        space=space,
        problem=problem,
        z=z,
        estimates=estimates,
        states=states,
        correlation=corr,
        corr_names=corr_names,
        covariance_theta=cov,
        channels=channel_fits,
        per_log=per_log,
        noise=sigma,
        noise_estimated=estimated,
        noise_from_data={c: v for c, v in from_data.items() if v is not None},
        noise_from_residuals=from_residuals,
        residual_variance=s2,
        rounds=rounds,
        optimizer=optimizer,
        cost=cost,
        iterations=total_iter,
        converged=bool(last.converged),
        message=last.message,
        wall_time_s=time.perf_counter() - t_start,
        compile_time_s=compile_time,
        warnings=warnings,
        notes=notes,
        predictions=preds,
        settings=settings,
        rse_threshold=rse_threshold,
        corr_threshold=corr_threshold,
    )


def _pct(x: float) -> str:
    return f"{100 * x:.3g}%" if math.isfinite(x) else "inf"


def _aligned(g) -> bool:
    return bool(np.all(np.sum(g.row_w != 0, axis=2)[g.row_valid] == 1))


def _channel_scale(logs, c) -> float:
    vals = np.concatenate([log.samples(c)[1] for log in logs if c in log.channels])
    return float(np.std(vals)) + float(np.mean(np.abs(vals))) + 1e-12


def _state_initial(problem: Problem, i: int) -> float:
    gi, s, f = problem.state_entries[i]
    g = problem.groups[gi]
    return float(g.x0_base[s, g.free_el[f]])


def _concrete(vehicle: Vehicle) -> Vehicle:
    import jax

    return jax.tree_util.tree_map(lambda a: jnp.asarray(np.asarray(a)), vehicle)


def _raw_residuals(problem: Problem, aux) -> dict:
    """Unweighted residuals yhat - y per channel (pooled over logs), from an evaluation's aux."""
    out: dict = {}
    for g, (yhat, _, _) in zip(problem.groups, aux, strict=True):
        yhat = np.asarray(yhat)
        for ci, c in enumerate(g.channels):
            m = g.row_valid & (g.row_ch == ci)
            out.setdefault(c, []).append(yhat[m] - g.row_y[m])
    return {c: np.concatenate(v) for c, v in out.items()}


def _predictions(problem: Problem, aux) -> dict:
    """Per log and channel: samples (t, y, yhat) and the simulated channel on kept steps."""
    dt = problem.settings.dt
    out: dict = {}
    for g, (yhat, Y, _) in zip(problem.groups, aux, strict=True):
        yhat, Y = np.asarray(yhat), np.asarray(Y)
        for gi, log in g.logs:
            chans = out.setdefault(log.name, {})
            pieces = np.flatnonzero(g.piece_log == gi)
            for ci, c in enumerate(g.channels):
                if c not in log.channels:
                    continue
                ts, ys, yh = [], [], []
                tsim, ysim = [], []
                for p in pieces:
                    m = g.row_valid[p] & (g.row_ch[p] == ci)
                    ts.append(g.row_t[p][m])
                    ys.append(g.row_y[p][m])
                    yh.append(yhat[p][m])
                    n_valid = g.valid[p] // g.k + 1
                    tsim.append(g.piece_t0[p] + np.arange(n_valid) * g.k * dt)
                    ysim.append(Y[p, ci, :n_valid])
                t = np.concatenate(ts)
                order = np.argsort(t, kind="stable")
                chans[c] = dict(
                    t=t[order], y=np.concatenate(ys)[order], yhat=np.concatenate(yh)[order],
                    t_sim=np.concatenate(tsim), sim=np.concatenate(ysim),
                )
    return out


def truth_comparison(result: FitResult, truth: Vehicle) -> dict:
    """{parameter name: dict(truth, error, relative_error, error_in_std_errors)} against a
    known vehicle (synthetic studies)."""
    out = {}
    for e in result.estimates:
        tv = float(np.mean([float(get_value(truth, p)) for p in e.paths]))
        err = e.value - tv
        out[e.name] = dict(
            truth=tv,
            error=err,
            relative_error=err / tv if tv else math.inf,
            error_in_std_errors=err / e.std_error if e.std_error > 0 else math.inf,
        )
    return out
