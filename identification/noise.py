"""The noise each channel of a fit is weighted by, and whether the fit reaches it.

The noise std of a channel is the one given, else the one its data show: third differences of
consecutive samples (:func:`noise_from_data`), before any fit; residuals never replace it. A
channel whose data show none (a log written by a simulation, at the print precision) is
weighted by the fit's residuals instead (:func:`residual_std`), which are then the model's and
the integration's error. Every channel of every log is then checked against its noise
(:func:`channel_checks`): an rms of the residuals beyond what chance allows is a misfit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from auvjax.logfile import third_differences
from auvjax.optimize import OptimizeResult
from identification.logs import Log
from identification.objective import FitProblem
from identification.settings import FitSetupError

__all__ = [
    "noise_from_data",
    "NoiseEstimate",
    "NOISE_FREE",
    "initial_noise",
    "noise_free_warnings",
    "raw_residuals",
    "residual_std",
    "refine_noise",
    "ChannelCheck",
    "channel_checks",
    "misfit_warnings",
]


def noise_from_data(logs: Sequence[Log], channel: str) -> float | None:
    """Noise std of a channel from its samples alone (before any fit).

    Third differences d3 = y[i+3] - 3 y[i+2] + 3 y[i+1] - y[i] of consecutive, equally spaced
    samples: white noise of std s gives var(d3) = 20 s^2, while a smooth signal contributes
    only h^3 d^3y/dt^3, so s = 1.4826 median(|d3|) / sqrt(20) (the median makes the rare
    transients, steps in a voltage for instance, count for nothing). Samples unevenly spaced
    (a sensor on a jittering clock) use the third divided difference scaled the same way
    (:func:`auvjax.logfile.third_differences`; identical for even spacing). Pooled over logs;
    None if no four consecutive near-evenly spaced samples exist.
    """
    d3_all = [third_differences(*log.samples(channel)) for log in logs
              if channel in log.channels]
    if not d3_all or not sum(d.size for d in d3_all):
        return None
    d3 = np.concatenate(d3_all)
    return float(1.4826 * np.median(np.abs(d3)))


def _noise_from_data(logs, channel):
    """(:func:`noise_from_data`, how many third differences it rests on)."""
    n = 0
    for log in logs:
        if channel in log.channels:
            n += max(log.samples(channel)[0].size - 3, 0)
    return noise_from_data(logs, channel), n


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


class NoiseEstimate(NamedTuple):
    """The noise std per channel and where it came from (:func:`initial_noise`)."""

    sigma: dict  # channel -> std used in the weights
    estimated: dict  # channel -> bool: not given
    from_data: dict  # channel -> std from the data's third differences
    n: dict  # channel -> how many third differences that rests on
    noise_free: dict = {}  # channel -> third-difference std / scale, for data at round-off


# A channel whose third differences are below this fraction of its scale shows no sensor noise
# (no sensor is that clean: a log written by a simulation, at the print precision): its weight
# comes from the residuals, which are then the model's and the integration's error.
NOISE_FREE = 1e-6


def initial_noise(problem, logs, noise) -> NoiseEstimate:
    """The noise std per channel, given or from the data (third differences), whether it was
    estimated, the data's estimate, and how many third differences it rests on."""
    channels = problem.channel_names
    given = _given_noise(noise, channels)
    from_data, noise_n, noise_free = {}, {}, {}
    for c in channels:
        s, n = _noise_from_data(logs, c)
        if s is not None and s >= NOISE_FREE * _channel_scale(logs, c):
            from_data[c], noise_n[c] = s, n
        elif s is not None and c not in given:
            noise_free[c] = s / _channel_scale(logs, c)
    sigma = {}
    for c in channels:
        scale = _channel_scale(logs, c)
        s0 = given.get(c, from_data.get(c, 1e-3 * scale))
        sigma[c] = max(s0, 1e-9 * scale, 1e-12)
        if c in given:
            noise_n.pop(c, None)
    estimated = {c: c not in given for c in channels}
    return NoiseEstimate(sigma, estimated, from_data, noise_n, noise_free)


def noise_free_warnings(noise_est: NoiseEstimate, dt: float) -> list[str]:
    """What the fit says of each channel whose data show no sensor noise."""
    return [f"{c}: the data look noise-free (third differences {f:.1g} of the channel's scale, "
            "round-off): its weight is the residuals' rms, the model's and the integration's "
            f"error (dt {dt:g} s), not a sensor's noise, and its misfit check is judged against "
            "that" for c, f in noise_est.noise_free.items()]


def _channel_scale(logs, c) -> float:
    vals = np.concatenate([log.samples(c)[1] for log in logs if c in log.channels])
    return float(np.std(vals)) + float(np.mean(np.abs(vals))) + 1e-12


def raw_residuals(problem: FitProblem, aux) -> dict:
    """Unweighted residuals yhat - y per channel (pooled over logs), from an evaluation's aux."""
    out: dict = {}
    for g, (yhat, _, _) in zip(problem.groups, aux, strict=True):
        yhat = np.asarray(yhat)
        for ci, c in enumerate(g.channels):
            m = g.row_valid & (g.row_ch == ci)
            out.setdefault(c, []).append(yhat[m] - g.row_y[m])
    return {c: np.concatenate(v) for c, v in out.items()}


def residual_std(e, size, M, logs, c) -> float:
    dof = max(e.size - size * e.size / max(M, 1), 1.0)
    return max(math.sqrt(float(np.sum(e * e)) / dof), 1e-9 * _channel_scale(logs, c), 1e-12)


def refine_noise(fit_once: Callable, problem: FitProblem, z, noise_est: NoiseEstimate,
                 max_rounds: int, say: Callable):
    """(rounds, z): fits (``fit_once(z, sigma)``), each followed, for the channels whose data
    show no noise, by noise stds re-estimated from its residuals (``noise_est.sigma``
    updated), until they settle (within 25%), a fit does not converge, or ``max_rounds``
    fits."""
    logs, sigma = problem.logs, noise_est.sigma
    M = problem.n_measurements
    unseen = [c for c in problem.channel_names
              if noise_est.estimated[c] and c not in noise_est.from_data]
    rounds: list[OptimizeResult] = []
    for rnd in range(max(1, max_rounds)):
        res = fit_once(z, sigma)
        rounds.append(res)
        z = np.asarray(res.x, dtype=np.float64)
        if not unseen or not res.converged or rnd == max_rounds - 1:
            break
        resid = raw_residuals(problem, problem.linearize(z, problem.weights(sigma))[4])
        new = {c: residual_std(resid[c], problem.size, M, logs, c) for c in unseen}
        if max(abs(math.log(new[c] / sigma[c])) for c in unseen) < math.log(1.25):
            break
        say(f"  noise of {', '.join(unseen)} (the data show none) re-estimated from the "
            "residuals; refitting")
        sigma.update(new)
    return rounds, z


@dataclass(frozen=True)
class ChannelCheck:
    """Whether one channel of one log is fitted to its noise.

    Attributes:
        log, channel: which.
        n: samples compared.
        rms_ratio: rms of the residuals over the noise std used (1 at the optimum of a model
            that explains the data).
        limit: the largest ratio chance allows for n samples (3 standard deviations of the
            rms of n normal residuals, plus the uncertainty of the noise estimate itself).
        ok: rms_ratio <= limit.
    """

    log: str
    channel: str
    n: int
    rms_ratio: float
    limit: float
    ok: bool


def channel_checks(problem: FitProblem, aux, sigma: Mapping[str, float],
                   noise_n: Mapping[str, int]) -> list:
    """One :class:`ChannelCheck` per log and channel, at an evaluation's ``aux``.

    With n residuals of a channel whose noise std is sigma, n (rms / sigma)^2 of an optimum
    that explains the data is chi-square with about n degrees of freedom; the limit is its
    upper quantile at probability 1e-3 / (number of checks) (Wilson-Hilferty), so that a fit
    at the optimum passes all checks 999 times in 1,000, times 1 + z 1.5 / sqrt(noise_n) for
    the uncertainty of a noise std estimated from ``noise_n`` third differences (the median's
    efficiency, and their overlap), plus 2%.
    """
    out = []
    n_checks = sum(len(g.channels) * len(g.logs) for g in problem.groups)
    z = _normal_quantile(1.0 - 1e-3 / max(n_checks, 1))
    for g, (yhat, _, _) in zip(problem.groups, aux, strict=True):
        yhat = np.asarray(yhat)
        for gi, log in g.logs:
            in_log = (g.piece_log == gi)[:, None] & g.row_valid
            for ci, c in enumerate(g.channels):
                m = in_log & (g.row_ch == ci)
                n = int(m.sum())
                if not n:
                    continue
                e = yhat[m] - g.row_y[m]
                ratio = float(np.sqrt(np.mean(e * e))) / sigma[c]
                nn = noise_n.get(c, 0)
                a = 2.0 / (9.0 * n)
                chi = math.sqrt(max(1.0 - a + z * math.sqrt(a), 0.0) ** 3)
                limit = 1.02 * chi * (1.0 + (z * 1.5 / math.sqrt(nn) if nn else 0.0))
                out.append(ChannelCheck(log.name, c, n, ratio, limit, bool(ratio <= limit)))
    return out


def _normal_quantile(p: float) -> float:
    """The standard normal quantile (bisection on erf; p in (0.5, 1))."""
    lo, hi = 0.0, 40.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if 0.5 * (1.0 + math.erf(mid / math.sqrt(2.0))) < p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def misfit_warnings(checks) -> list:
    bad = [c for c in checks if not c.ok]
    out = []
    for c in sorted(bad, key=lambda c: -c.rms_ratio):
        out.append(f"misfit: {c.log}: channel {c.channel}: residual rms {c.rms_ratio:.2f}x the "
                   f"noise (chance allows {c.limit:.2f}x for {c.n} samples): the fit is not at "
                   "the optimum, or the model misses something in this log")
    return out
