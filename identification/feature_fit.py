"""Fit coefficients to feature targets, and the targets' sensitivity to candidate parameters.

:func:`fit_features` minimises 1/2 |r|^2 over the feature targets' residuals

    r_i = (f_i(theta) - y_i) / tol_i

(:mod:`.features`) by the package's Levenberg-Marquardt
(:func:`auvjax.optimize.levenberg_marquardt`), the Jacobian from the problem's
forward-mode pass through every run.

Statistics. Each tolerance counts as one standard deviation of its target (the targets are
taken as independent), so Cov(theta) = (J^T J)^-1, without rescaling by the residual
variance: with as many targets as parameters or barely more, the residual variance would
mean nothing. Standard errors in physical units follow by the delta method, and a value is
flagged *not identifiable* by the same rule as :func:`identification.fit` (relative
standard error above ``rse_threshold``; a |correlation| above ``corr_threshold`` is a note).
:func:`sensitivity` gives, for any set of candidate parameters, which target moves with which
parameter (d r_i / d ln p_j: tolerances per unit relative change) and the relative standard
errors they would have if all were freed at once: the tool for choosing what to calibrate.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from auvjax.fields import expand_paths, get_value
from auvjax.optimize import OptimizeResult, levenberg_marquardt
from auvjax.vehicle import Vehicle
from identification.features import (
    FeatureError,
    FeatureProblem,
    Run,
    Target,
    compile_key,
    feature_label,
)
from identification.parameters import ParameterSpace
from identification.statistics import ParameterEstimate, correlation, covariance, verdicts

__all__ = [
    "TargetResult",
    "FeatureFitResult",
    "Sensitivity",
    "fit_features",
    "sensitivity",
]


_AT_BOUND = 1e-3  # a bounded value this close to a bound (fraction of the range) is "at" it


@dataclass(frozen=True)
class TargetResult:
    """A target at the start and at the optimum."""

    name: str
    run: str
    feature: str
    target: float
    tolerance: float
    start: float
    value: float
    residual: float  # (value - target) / tolerance
    relative_error: float  # (value - target) / |target|
    fitted: bool = True  # False: computed and reported, not part of the cost
    source: str = ""


@dataclass
class FeatureFitResult:
    """What :func:`fit_features` found.

    Attributes:
        vehicle: the fitted vehicle (links applied, no run overrides).
        start_vehicle: the vehicle it started from.
        space, problem: the parameter space and the compiled problem (reusable).
        theta: the optimum in the optimiser's variables.
        estimates: one :class:`~identification.statistics.ParameterEstimate` per free value.
        correlation: (P, P) correlation of the estimates.
        targets: one :class:`TargetResult` per target.
        jacobian: d r / d theta at the optimum, rows of the fitted targets (M_fitted, P).
        optimizer: the :class:`~auvjax.optimize.OptimizeResult`.
        converged, message, cost, iterations: from the optimiser.
        wall_time_s, compile_time_s: seconds in all, and for the first (compiling)
            linearisation.
        warnings: parameters the targets cannot pin down, and targets missed by more than
            their tolerance.
    """

    vehicle: Vehicle
    start_vehicle: Vehicle
    space: ParameterSpace
    problem: FeatureProblem
    theta: np.ndarray
    estimates: list
    correlation: np.ndarray
    targets: list
    jacobian: np.ndarray
    optimizer: OptimizeResult
    converged: bool
    message: str
    cost: float
    iterations: int
    wall_time_s: float
    compile_time_s: float
    warnings: list = field(default_factory=list)

    def estimate(self, name: str) -> ParameterEstimate:
        """The estimate of a parameter by name (or one of a tied group's paths)."""
        for e in self.estimates:
            if e.name == name or name in e.paths:
                return e
        raise KeyError(name)

    def target(self, name: str) -> TargetResult:
        """A target's result by name."""
        for t in self.targets:
            if t.name == name:
                return t
        raise KeyError(name)


def _statistics(space: ParameterSpace, theta: np.ndarray, J: np.ndarray, rse_threshold: float,
                corr_threshold: float):
    """Estimates (delta method), correlation matrix and warnings from J = d r / d theta."""
    cov = covariance(J.T @ J)
    se_theta = np.sqrt(np.diag(cov))
    dpdth = space.derivatives(theta)
    values = np.asarray(space.values(jnp.asarray(theta)))
    with np.errstate(invalid="ignore"):
        se = np.where(np.isfinite(se_theta), np.abs(dpdth) * se_theta, np.inf)
    corr = correlation(cov)
    bounds = []
    for i, prm in enumerate(space.params):
        bound = []
        if prm.transform == "bounded" and min(values[i] - prm.lower, prm.upper - values[i]) \
                <= _AT_BOUND * (prm.upper - prm.lower):
            side = "lower" if values[i] - prm.lower < prm.upper - values[i] else "upper"
            bound.append(f"at its {side} bound ({prm.lower:g}, {prm.upper:g}): the targets "
                         "push it further")
        bounds.append(tuple(bound))
    estimates, notes = verdicts(space.params, values, se, corr, rse_threshold, corr_threshold,
                                bounds)
    warnings = [f"not identifiable: {e.name}: " + "; ".join(e.reasons)
                for e in estimates if e.reasons]
    warnings += [f"correlated: {n.text}" for n in notes]
    return estimates, corr, warnings


def fit_features(vehicle: Vehicle, runs: Sequence[Run], targets: Sequence[Target], free, *,
                 tie=None, bounds: Mapping[str, tuple] | None = None,
                 transforms: Mapping[str, str] | None = None,
                 links: Mapping[str, tuple[str, float]] | None = None,
                 fitted: Sequence[str] | None = None, start: Mapping[str, float] | None = None,
                 max_iterations: int = 50, rse_threshold: float = 0.1,
                 corr_threshold: float = 0.95, reuse: FeatureProblem | None = None,
                 progress: Callable | None = print) -> FeatureFitResult:
    """Fit free vehicle values so that the runs reproduce the targets.

    Args:
        vehicle: the starting vehicle; everything not freed keeps its value.
        runs: the manoeuvres; targets: the numbers they should give.
        free, tie, bounds, transforms: the parameter space
            (:class:`~identification.parameters.ParameterSpace`).
        links: {dependent path: (source path, factor)} applied after the free values.
        fitted: names of the targets that enter the cost (default: all); the others are
            computed and reported at the optimum only (to show what a fit without them
            gives for them).
        start: {parameter name: starting value} other than the vehicle's.
        max_iterations: Levenberg-Marquardt iterations.
        rse_threshold: relative standard error above which a value counts as not identifiable
            (default 10%: the targets themselves are known to about 10%).
        corr_threshold: |correlation| above which both values count as not identifiable.
        reuse: a :class:`FeatureProblem` of an earlier fit with the same vehicle, runs,
            targets, parameter space and links, whose compilations this fit shares (e.g. to
            refit with another choice of ``fitted``); checked, else :class:`FeatureError`.
        progress: receives lines of progress text (None: silent).

    Returns:
        :class:`FeatureFitResult`.

    Raises:
        FeatureError, VehicleError: a bad set-up, before anything is compiled.
    """
    t_start = time.perf_counter()
    say = progress or (lambda s: None)
    space = ParameterSpace(vehicle, free, tie=tie, bounds=bounds, transforms=transforms)
    problem = _problem_for(vehicle, runs, targets, space, links, reuse)
    names = [t.name for t in problem.targets]
    mask = _fitted_mask(names, fitted)
    theta0 = _starting_theta(space, start)
    say(f"feature fit: {int(mask.sum())} of {len(names)} targets over {len(problem.runs)} runs "
        f"({', '.join(r.name for r in problem.runs)}); {space.n} free parameter(s)")
    t_c = time.perf_counter()
    f0, ok0, _ = first = problem.linearize(theta0)
    compile_time = time.perf_counter() - t_c
    say(f"  compiled and linearised in {compile_time:.1f} s")
    evaluate, linearize, residual = _least_squares(problem, space.n, mask, theta0, first)
    if not ok0:
        raise FeatureError("the runs fail at the starting parameters (non-finite state or "
                           "Euler singularity); start elsewhere or bound the parameters")
    res = levenberg_marquardt(residual, linearize, theta0, max_iterations=max_iterations,
                              progress=say)
    return _fit_result(vehicle, problem, res, evaluate(np.asarray(res.x, np.float64)), f0,
                       mask, say, rse_threshold, corr_threshold, t_start=t_start,
                       compile_time_s=compile_time)


def _fit_result(vehicle, problem: FeatureProblem, res: OptimizeResult, at_optimum, f0, mask,
                say, rse_threshold, corr_threshold, *, t_start, compile_time_s):
    """The :class:`FeatureFitResult` at the optimiser's result ``res`` (``at_optimum``: the
    problem's linearisation there), its warnings said; wall time counted from ``t_start``."""
    space = problem.space
    theta = np.asarray(res.x, np.float64)
    f, _, Jf = at_optimum
    J = (Jf / problem.tol[:, None])[mask]
    estimates, corr, warnings = _statistics(space, theta, J, rse_threshold, corr_threshold)
    results = _target_results(problem, f0, f, mask, warnings)
    for w in warnings:
        say("  warning: " + w)
    fitted = problem.vehicle_at(jnp.asarray(theta))
    fitted = jax.tree_util.tree_map(lambda a: jnp.asarray(np.asarray(a)), fitted)
    return FeatureFitResult(
        vehicle=fitted, start_vehicle=vehicle, space=space, problem=problem, theta=theta,
        estimates=estimates, correlation=corr, targets=results, jacobian=J, optimizer=res,
        converged=bool(res.converged), message=res.message, cost=float(res.cost),
        iterations=int(res.iterations), wall_time_s=time.perf_counter() - t_start,
        compile_time_s=compile_time_s, warnings=warnings,
    )


def _problem_for(vehicle, runs, targets, space, links, reuse) -> FeatureProblem:
    """A new :class:`FeatureProblem`, checked to share ``reuse``'s compilations if given."""
    problem = FeatureProblem(vehicle, runs, targets, space, links)
    if reuse is not None and compile_key(problem) != compile_key(reuse):
        raise FeatureError("reuse: the problem was built for another vehicle, runs, "
                           "targets, parameter space or links")
    return problem


def _fitted_mask(names: Sequence[str], fitted: Sequence[str] | None) -> np.ndarray:
    """Which targets enter the cost (all by default), after checking the names."""
    fitted = list(names if fitted is None else fitted)
    unknown = [n for n in fitted if n not in names]
    if unknown:
        raise FeatureError(f"fitted {unknown[0]!r}: no such target ({', '.join(names)})")
    if not fitted:
        raise FeatureError("no target to fit (fitted is empty)")
    return np.array([n in fitted for n in names])


def _starting_theta(space: ParameterSpace, start: Mapping[str, float] | None) -> np.ndarray:
    """theta at the vehicle's values, or at ``start`` after checking its names."""
    if not start:
        return space.theta0()
    unknown = [k for k in start if k not in space.names]
    if unknown:
        raise FeatureError(f"start {unknown[0]!r}: not a free parameter "
                           f"({', '.join(space.names)})")
    return space.theta_of(start)


def _least_squares(problem: FeatureProblem, n: int, mask, theta0, first):
    """(evaluate, linearize, residual) of the fitted targets for Levenberg-Marquardt, the
    last linearisation cached (``first`` at theta0)."""
    cache = {"key": np.asarray(theta0, np.float64).tobytes(), "out": first}

    def evaluate(th):
        th = np.asarray(th, np.float64)
        if cache["key"] != th.tobytes():
            cache["key"], cache["out"] = th.tobytes(), problem.linearize(th)
        return cache["out"]

    def linearize(th):
        f, ok, Jf = evaluate(th)
        r = problem.residuals(f)[mask]
        J = (Jf / problem.tol[:, None])[mask]
        if not (ok and np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
            return r, False, np.zeros((n, n)), np.zeros(n)
        return r, True, J.T @ J, J.T @ r

    def residual(th):
        r, ok, _, _ = linearize(th)
        return r, ok

    return evaluate, linearize, residual


def _target_results(problem: FeatureProblem, f0, f, mask, warnings: list) -> list[TargetResult]:
    """Each target at the start and the optimum; a warning appended for each fitted target
    more than one tolerance off."""
    r = problem.residuals(f)
    results = []
    for i, tg in enumerate(problem.targets):
        results.append(TargetResult(
            name=tg.name, run=tg.run, feature=feature_label(tg.feature), target=float(tg.value),
            tolerance=float(tg.tolerance), start=float(f0[i]), value=float(f[i]),
            residual=float(r[i]),
            relative_error=float((f[i] - tg.value) / abs(tg.value)) if tg.value else math.inf,
            fitted=bool(mask[i]), source=tg.source,
        ))
        if mask[i] and abs(r[i]) > 1.0:
            warnings.append(f"target {tg.name}: {f[i]:.4g} against {tg.value:.4g} "
                            f"({r[i]:+.2f} tolerances)")
    return results


@dataclass(frozen=True)
class Sensitivity:
    """Which target moves with which parameter, at one vehicle.

    Attributes:
        parameters: the parameters (columns): scalar paths, or tied globs.
        targets: the target names (rows).
        matrix: S_ij = d r_i / d ln p_j = (p_j / tol_i) d f_i / d p_j: tolerances of target
            i per unit relative change of parameter j (a 10% change moves it 0.1 S_ij
            tolerances), shape (M, P).
        relative_std_error: of each parameter, if all P were fitted at once to the fitted
            targets (inf: the targets cannot separate it from the others).
        correlation: (P, P) if all were fitted.
        values: the parameters' values.
        features: the targets' feature values at this vehicle.
    """

    parameters: tuple
    targets: tuple
    matrix: np.ndarray
    relative_std_error: np.ndarray
    correlation: np.ndarray
    values: np.ndarray
    features: np.ndarray


def sensitivity(vehicle: Vehicle, runs: Sequence[Run], targets: Sequence[Target],
                paths: Sequence[str] | str,
                links: Mapping[str, tuple[str, float]] | None = None,
                fitted: Sequence[str] | None = None) -> Sensitivity:
    """Sensitivities of the targets to candidate parameters, and their joint identifiability.

    Each entry of ``paths`` is one parameter (a column): a scalar path, or a glob whose
    matches are tied to one value (``thrusters.*.cl_max``: the same change in every
    thruster). Each is freed with a linear transform scaled by its value, p = p0 + |p0|
    theta, so that d r / d theta is the change in tolerances per unit relative change.
    The joint standard errors use the rows of ``fitted`` (target names; default all).

    Raises:
        FeatureError, VehicleError: as :class:`FeatureProblem`; a parameter whose value is 0.
    """
    names = [t.name for t in targets]
    unknown = [n for n in (fitted or ()) if n not in names]
    if unknown:
        raise FeatureError(f"sensitivity: fitted {unknown[0]!r}: no such target")
    rows = np.array([n in (names if fitted is None else fitted) for n in names])
    entries = [paths] if isinstance(paths, str) else list(paths)
    tie = [p for p in entries if len(expand_paths(vehicle, p)) > 1]
    p_all = expand_paths(vehicle, entries)
    zero = [p for p in p_all if float(get_value(vehicle, p)) == 0.0]
    if zero:
        raise FeatureError(f"sensitivity: {zero[0]} is 0; a relative sensitivity needs a "
                           "non-zero value")
    space = ParameterSpace(vehicle, entries, tie=tie, transforms={p: "linear" for p in entries})
    problem = FeatureProblem(vehicle, runs, targets, space, links)
    f, ok, Jf = problem.linearize(space.theta0())
    if not ok:
        raise FeatureError("sensitivity: the runs fail at this vehicle")
    S = Jf / problem.tol[:, None]
    cov = covariance(S[rows].T @ S[rows])
    rse = np.sqrt(np.diag(cov))
    corr = correlation(cov)
    return Sensitivity(
        parameters=tuple(space.names), targets=tuple(t.name for t in problem.targets),
        matrix=S, relative_std_error=rse, correlation=corr,
        values=np.array([prm.initial for prm in space.params]), features=f,
    )
