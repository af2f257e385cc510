"""The statistics and verdicts at a log fit's optimum, and its fit quality per channel.

At the optimum of :func:`identification.fit.fit`:

- covariance of the fitted values from the Gauss-Newton Hessian, Cov = s^2 (J^T J)^-1, with
  s^2 = 2 cost / (M - P) when the noise was estimated (1 when every channel's noise was
  given), mapped to physical units by the delta method (dp/dtheta of each transform);
- standard errors, relative standard errors and the correlation matrix;
- a parameter is *not identifiable* from these logs when its relative standard error exceeds
  ``rse_threshold`` (the marginal error, which carries every correlation); a pair correlated
  beyond ``corr_threshold`` is a note saying which of their sum and difference the logs pin
  (:mod:`.statistics`); the warnings name the unidentifiable values;
- per channel, as MATLAB's ``nlgreyest`` reports fit quality: NRMSE = |y - yhat| /
  |y - mean(y)| and fit % = 100 (1 - NRMSE), over all logs and per log.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from auvjax.optimize import OptimizeResult
from identification.noise import (
    NoiseEstimate,
    channel_checks,
    misfit_warnings,
    raw_residuals,
    residual_std,
)
from identification.objective import FitProblem
from identification.statistics import correlation, covariance, verdicts

__all__ = [
    "FitStatistics",
    "fit_statistics",
    "Verdicts",
    "fit_verdicts",
    "ChannelFit",
    "fit_quality",
    "channel_fits",
    "sample_predictions",
    "CORRELATED_FACTOR",
    "correlated_residuals_note",
]


class FitStatistics(NamedTuple):
    """The statistics at the optimum (:func:`fit_statistics`)."""

    cost: float
    residual_variance: float  # s^2 = 2 cost / (M - P)
    covariance: np.ndarray  # in the optimiser's variables
    values: np.ndarray  # physical values of the parameters
    std_errors: np.ndarray  # of the parameters and state entries, physical units
    state_values: np.ndarray
    state_std_errors: np.ndarray
    correlation: np.ndarray
    corr_names: list
    checks: list  # ChannelCheck per log and channel
    from_residuals: dict  # channel -> std of the residuals
    aux: list  # the final evaluation's aux
    correlation_factor: float  # N / N_eff of the weighted residuals


def fit_statistics(problem: FitProblem, z, noise_est: NoiseEstimate) -> FitStatistics:
    """Covariance (widened by the residual variance, never narrowed), standard errors,
    correlation over parameters and free initial states, and the channel checks, at z."""
    sigma, logs, space = noise_est.sigma, problem.logs, problem.space
    P, E, M = space.n, problem.size - space.n, problem.n_measurements
    r, ok, A, g, aux = problem.linearize(z, problem.weights(sigma))
    checks = channel_checks(problem, aux, sigma, noise_est.n)
    resid = raw_residuals(problem, aux)
    from_residuals = {c: residual_std(resid[c], problem.size, M, logs, c)
                      for c in problem.channel_names}
    cost = 0.5 * float(jnp.sum(r * r))
    s2 = 2.0 * cost / max(M - problem.size, 1)
    # The noise is known (given or seen in the data): the covariance is (J^T J)^-1, widened
    # by the residual variance when the residuals exceed the noise (never narrowed).
    cov = covariance(np.asarray(A)) * max(1.0, s2)
    theta = z[:P]
    dpdth = space.derivatives(theta)
    values = np.asarray(space.values(jnp.asarray(theta)))
    se_theta = np.sqrt(np.diag(cov))
    se = np.abs(np.concatenate([dpdth, np.ones(E)])) * se_theta
    se_states = se_theta[P:] * problem.entry_scales() if E else np.zeros(0)
    # Correlation over parameters, free *initial* states (not shooting segments) and biases.
    keep = list(range(P)) + [P + i for i, (gi, s, _) in enumerate(problem.state_entries)
                             if problem.groups[gi].src_first[s]]
    keep += [P + problem.n_states + j for j in range(len(problem.bias_entries))]
    corr = correlation(cov[np.ix_(keep, keep)])
    corr_names = space.names + [problem.state_entry_name(i - P) for i in keep[P:]]
    return FitStatistics(cost, s2, cov, values, se, problem.state_values(z), se_states, corr,
                         corr_names, checks, from_residuals, aux,
                         problem.correlation_factor(np.asarray(r)))


class Verdicts(NamedTuple):
    """Estimates with their identifiability, warnings, the message and the notes on strong
    correlations."""

    estimates: list
    warnings: list
    message: str
    converged: bool
    notes: list


def fit_verdicts(problem, stats: FitStatistics, last: OptimizeResult, rse_threshold,
                 corr_threshold) -> Verdicts:
    """Identifiability verdicts and correlation notes (only for a converged fit), misfit
    warnings and the message (with advice when the fit did not converge)."""
    space = problem.space
    converged = bool(last.converged)
    not_judged = () if converged else (
        "not judged: the fit did not converge, so these statistics are not those of the "
        "optimum",)
    estimates, notes = verdicts(space.params, stats.values, stats.std_errors,
                                stats.correlation, rse_threshold, corr_threshold, not_judged)
    warnings = [f"not identifiable: {e.name}: " + "; ".join(e.reasons)
                for e in estimates if e.reasons and converged]
    warnings += misfit_warnings(stats.checks)
    message = last.message
    if not converged:
        message += "; " + _advice(last, stats.checks)
        warnings.insert(0, "NOT converged: " + message)
    return Verdicts(estimates, warnings, message, converged, notes if converged else [])


def _advice(res: OptimizeResult, checks) -> str:
    worst = max(checks, key=lambda c: c.rms_ratio, default=None)
    where = (f" (worst: {worst.log} {worst.channel} at {worst.rms_ratio:.1f}x the noise)"
             if worst is not None else "")
    if res.status == 1:
        h = res.history[-10:]
        gain = (h[0]["cost"] - h[-1]["cost"]) / h[0]["cost"] if len(h) > 1 and h[0]["cost"] else 0
        return (f"still improving (the last {len(h)} iterations lowered the cost by "
                f"{100 * gain:.2g}%){where}: raise --max-iterations / --time-limit")
    return (f"no step lowers the cost further{where}: the fit is stuck in a local minimum or the "
            "model cannot explain the data; try --start from other values, --segment 5 "
            "(multiple shooting), fewer free parameters, or check the logs' inputs and units")


@dataclass(frozen=True)
class ChannelFit:
    """Fit quality of one channel: samples, RMSE, NRMSE, fit %, noise std used."""

    n: int
    rmse: float
    nrmse: float
    fit_percent: float
    noise_std: float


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


def channel_fits(preds: dict, sigma: Mapping[str, float]):
    """(per_log, pooled): :func:`fit_quality` per log and channel, and per channel over all
    logs."""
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
    return per_log, channel_fits


def sample_predictions(problem: FitProblem, aux) -> dict:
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


CORRELATED_FACTOR = 4.0  # N / N_eff above which the standard errors get a note (2x)


def correlated_residuals_note(factor: float) -> list[str]:
    """The note (a list of one, or none) on residuals correlated in time: the standard
    errors count every sample as independent, so with N / N_eff = ``factor`` they are about
    sqrt(factor) times too small where the residuals are model error rather than noise."""
    if not factor > CORRELATED_FACTOR:
        return []
    return [f"residuals correlated in time: N/N_eff = {factor:.3g} (integrated autocorrelation "
            "time per log and channel); the standard errors treat every sample as independent, "
            f"so where the residuals are model error they are about {math.sqrt(factor):.2g}x "
            "too small"]
