"""Predicted information of an experiment: what a set of runs will identify, before the tank.

For a vehicle (the current estimates), free coefficients, a sensor suite
(:mod:`identification.sensors`) and candidate inputs (scenarios), :func:`predict` simulates
the runs and samples every channel as the suite's sensors would (noise-free), then forms the
Gauss-Newton (Fisher) information of the same weighted residuals ``auvjax fit`` minimises:
forward-mode sensitivities through the simulator, each sample weighted by its sensor's noise,
every run's initial pose and velocities free as nuisance (the fit's default). Its inverse is
the Cramer-Rao bound: the standard errors a fit of such logs reports at its optimum (the
robustness study finds the reported ones 0.84-1.29x this bound on logs of an independent
model), the correlations, and the same verdicts as the fit (``identification.statistics``:
not identifiable above the relative standard error threshold; correlations beyond the
correlation threshold as notes).

Criteria (for comparing and optimising designs): D = log det of the coefficients' information
in the fitted variables (log transform by default), with the nuisance marginalised; A = the
trace of their covariance; and the largest relative standard error.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from auvjax.errors import UserError
from auvjax.logwriter import write_log
from auvjax.scenarios import Scenario
from auvjax.vehicle import Vehicle
from identification.logs import read_log
from identification.objective import FitProblem
from identification.parameters import ParameterSpace
from identification.sensors import Sensor, expand_sensors
from identification.settings import Settings
from identification.statistics import ParameterEstimate, correlation, covariance, verdicts
from identification.synthetic import make_free_log

__all__ = ["Prediction", "predict"]


@dataclass(frozen=True)
class Prediction:
    """What the runs will identify.

    Attributes:
        estimates: per free value: the current value, the predicted standard error,
            relative standard error and identifiability (with reasons).
        correlation: predicted correlation matrix of the free values.
        log_det: D-criterion, log det of the free values' information in the fitted
            variables (nuisance marginalised; -inf when some value is not constrained).
        trace_cov: A-criterion, trace of their covariance in the fitted variables.
        worst_rse: the largest relative standard error.
        samples: logged samples the runs give; duration: their total length [s].
        dt, method: the step the runs were simulated and linearised with.
        alone: per free value, the relative standard error the runs would give it if every
            other free coefficient were known (the initial states still fitted): how much of
            its error is correlation with the others (alone << joint) and how much the runs'
            excitation (alone close to joint).
        notes: the pairs correlated beyond the threshold (``statistics.CorrelationNote``).
    """

    estimates: tuple
    correlation: np.ndarray
    log_det: float
    trace_cov: float
    worst_rse: float
    samples: int
    duration: float
    dt: float
    method: str
    alone: tuple = ()
    notes: tuple = ()

    def estimate(self, name: str) -> ParameterEstimate:
        return next(e for e in self.estimates if e.name == name)


def predict(vehicle: Vehicle, scenarios: Sequence[Scenario], free, suite: Mapping[str, Sensor],
            *, tie=None, transforms=None, free_initial=("auto",), rate: float = 100.0,
            dt: float = 5e-3, fit_dt: float = 0.01, fit_method: str = "rk4",
            rse_threshold: float = 0.02, corr_threshold: float = 0.95) -> Prediction:
    """The predicted information of ``scenarios`` logged by ``suite`` (see the module).

    Args:
        vehicle: the current estimates (the runs are simulated with them).
        scenarios: the runs (each from its own initial state).
        free: the coefficients to identify (``auvjax fit --free`` syntax); tie, transforms:
            as for the fit.
        suite: {channel or per-thruster prefix: Sensor}, every noise > 0.
        free_initial: initial-state elements fitted as nuisance (the fit's default).
        rate: the logs' row rate [Hz] (every sensor rate divides it); dt: the step the runs
            are simulated with (only the samples' values come from it, and the first samples
            give the initial states; the sensitivities are the fit's own); fit_dt,
            fit_method: the step the information is computed with (what ``auvjax fit --dt
            auto`` chooses on such logs: 10 ms RK4).

    Raises:
        UserError: a sensor without noise (its weight would be infinite), or no runs.
    """
    if not scenarios:
        raise UserError("predict: no runs given")
    for name, s in suite.items():
        if not s.noise > 0:
            raise UserError(f"sensor {name}: noise 0 gives an infinite weight; give its "
                            "standard deviation")
    space = ParameterSpace(vehicle, free, tie=tie, transforms=transforms)
    logs = _simulated_logs(vehicle, scenarios, suite, rate, dt)
    settings = Settings(dt=fit_dt, method=fit_method, free_initial=tuple(free_initial))
    prob = FitProblem(vehicle, logs, space, settings)
    sensors = expand_sensors(suite, range(vehicle.n_thrusters))
    noise = {c: sensors[c].noise for c in prob.channel_names}
    z = prob.z0()
    A = np.asarray(prob.linearize(z, prob.weights(noise))[2])
    cov = covariance(A)
    P = space.n
    cov_p = cov[:P, :P]
    se_theta = np.sqrt(np.diag(cov_p))
    values = np.asarray(space.values(z[:P]))
    dvalue = np.abs(np.asarray(space.derivatives(z[:P])))  # d value / d fitted variable
    se = dvalue * se_theta
    corr = correlation(cov)[:P, :P]
    estimates, notes = verdicts(space.params, values, se, corr, rse_threshold, corr_threshold)
    estimates = tuple(estimates)
    alone = tuple(_alone(A, i, P, values[i], dvalue[i]) for i in range(P))
    finite = bool(np.all(np.isfinite(cov_p)))
    return Prediction(
        estimates=estimates, correlation=corr, log_det=_log_det_information(cov_p),
        trace_cov=float(np.trace(cov_p)) if finite else math.inf,
        worst_rse=max(e.relative_std_error for e in estimates),
        samples=int(sum(int(np.count_nonzero(~np.isnan(y))) for lg in logs
                        for y in lg.channels.values())),
        duration=float(sum(sc.duration for sc in scenarios)), dt=fit_dt, method=fit_method,
        alone=alone, notes=tuple(notes))


def _log_det_information(cov_p: np.ndarray) -> float:
    """log det of the information, -log det of the covariance (-inf where not finite or not
    positive definite)."""
    if not np.all(np.isfinite(cov_p)):
        return -math.inf
    sign, logdet_cov = np.linalg.slogdet(cov_p)
    return -float(logdet_cov) if sign > 0 else -math.inf


def _simulated_logs(vehicle: Vehicle, scenarios, suite, rate: float, dt: float) -> list:
    """Noise-free logs of the scenarios as ``suite`` samples them, written and read back as
    the fit reads a log (so the information is the fit's own)."""
    with tempfile.TemporaryDirectory() as tmp:
        logs = []
        for i, sc in enumerate(scenarios):
            cols, meta, order = make_free_log(vehicle, sc, seed=i, sensors=suite, rate=rate,
                                              dt=dt, gaps=0, noise_scale=0.0)
            path = Path(tmp) / f"{i:02d}-{sc.name}.csv"
            write_log(path, cols, meta, order)
            logs.append(read_log(path, vehicle))
    return logs


def _alone(A: np.ndarray, i: int, P: int, value: float, dvalue: float) -> float:
    """Coefficient i's relative standard error from the information A with the other P - 1
    coefficients known: the block of i and the nuisance (rows P onwards) inverted; dvalue:
    |d value / d fitted variable|."""
    keep = [i, *range(P, A.shape[0])]
    se = float(dvalue) * math.sqrt(covariance(A[np.ix_(keep, keep)])[0, 0])
    return se / abs(value) if value != 0 else math.inf
