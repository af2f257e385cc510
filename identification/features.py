"""Feature targets: fit coefficients to scalar figures of simulated manoeuvres.

A log compares the simulator with a time series. Often all there is about a run is a handful
of numbers, from a report or a spec sheet: "dives 6 m in 30 s", "top speed about 0.7 m/s",
"draws about 14 A". A *feature target* is one such number: a scalar function f of one
simulated run (a :class:`Run`: a manoeuvre on the vehicle, optionally with some fields fixed
to other values), a target value y and a tolerance. The residual of target i is

    r_i = (f_i(theta) - y_i) / tol_i

so a target met within its tolerance adds at most 1/2 to the cost 1/2 |r|^2. The fit is the
package's Levenberg-Marquardt (:func:`identification.optimize.levenberg_marquardt`) over the
package's parameter space (:class:`identification.parameters.ParameterSpace`: log, bounded,
... reparameterisations, ties), with the Jacobian from forward-mode differentiation
(``jax.jacfwd``) through every run, all in one compiled function.

Statistics. Each tolerance counts as one standard deviation of its target (the targets are
taken as independent), so Cov(theta) = (J^T J)^-1, without rescaling by the residual
variance: with as many targets as parameters or barely more, the residual variance would
mean nothing. Standard errors in physical units follow by the delta method, and a value is
flagged *not identifiable* by the same rule as :func:`identification.fit` (relative
standard error above ``rse_threshold``; a |correlation| above ``corr_threshold`` is a note).
:func:`sensitivity` gives, for any set of candidate parameters, which target moves with which
parameter (d r_i / d ln p_j: tolerances per unit relative change) and the relative standard
errors they would have if all were freed at once: the tool for choosing what to calibrate.

Features (:func:`parse_feature`):

- a metric of :data:`auvjax.metrics.METRICS` (``distance``, ``top_speed``, ``rise``,
  ``yaw_change``, ``depth_change``, ``max_abs_pitch``, ...);
- ``STAT:CHANNEL`` or ``STAT:CHANNEL@T0:T1`` with STAT one of :data:`STATS` over any channel
  of :func:`auvjax.postprocess.channels` (``final:current3``, ``final:zdot``,
  ``mean:thrust1@20:30``, ``maxabs:theta``), the window in seconds of the run (both ends
  included);
- a callable ``fn(traj, vehicle) -> scalar`` in ``jax.numpy`` (as a sweep's user metric),
  with ``traj`` an :class:`auvjax.integrate.Trajectory` at the run's output interval.

Links. ``links={dependent path: (source path, factor)}`` set a field to a multiple of
another after the free values are applied: ``{"thrusters.starboard.position[1]":
("thrusters.port.position[1]", -1.0)}`` keeps two thrusters mirror images while their
lateral position is fitted (a tie would give them the same value, not opposite ones).

Every problem in the set-up (unknown run, feature, channel or path, a tolerance that is not
positive, a window outside the run, a link onto a free path) raises :class:`FeatureError`
before anything is compiled.
"""

from __future__ import annotations

import functools
import math
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from auvjax import metrics, postprocess
from auvjax.errors import UserError
from auvjax.integrate import OK, Trajectory, prepare_scenario, rollout
from auvjax.optimize import OptimizeResult, levenberg_marquardt
from auvjax.scenarios import Scenario
from auvjax.vehicle import Vehicle, VehicleError, expand_paths, get_value, set_values
from identification.parameters import ParameterSpace, apply_parameters
from identification.static import Static
from identification.statistics import ParameterEstimate, correlation, covariance, verdicts

__all__ = [
    "FeatureError",
    "Run",
    "Target",
    "TargetResult",
    "FeatureProblem",
    "FeatureFitResult",
    "Sensitivity",
    "STATS",
    "parse_feature",
    "fit_features",
    "sensitivity",
]

STATS = ("final", "initial", "max", "min", "mean", "maxabs")
_AT_BOUND = 1e-3  # a bounded value this close to a bound (fraction of the range) is "at" it


class FeatureError(UserError):
    """Feature targets that cannot be used (unknown run, feature or path, bad tolerance)."""


@dataclass(frozen=True)
class Run:
    """One simulated manoeuvre the targets read.

    Attributes:
        name: label the targets refer to (``surge_2in``).
        scenario: the manoeuvre (voltages, duration, dt, output interval, initial state).
        overrides: {scalar path: value} fixed for this run only (``drag.cp_pos[0][2]``),
            applied after the free values.
    """

    name: str
    scenario: Scenario
    overrides: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Target:
    """A number a run should reproduce.

    Attributes:
        name: label (``dive_current``).
        run: the :class:`Run`'s name.
        feature: a feature spec (module docstring) or ``fn(traj, vehicle) -> scalar``.
        value: the target y.
        tolerance: tol > 0, in the feature's unit: the residual is (f - y) / tol, and tol
            counts as one standard deviation of y.
        source: where the number comes from (free text, for reports).
    """

    name: str
    run: str
    feature: str | Callable
    value: float
    tolerance: float
    source: str = ""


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


def _windowed(t: np.ndarray, window: tuple[float, float] | None, where: str) -> np.ndarray:
    if window is None:
        return np.arange(t.size)
    t0, t1 = window
    idx = np.flatnonzero((t >= t0 - 1e-9) & (t <= t1 + 1e-9))
    if not t0 <= t1 or idx.size == 0:
        raise FeatureError(f"{where}: window {t0:g}:{t1:g} s holds no sample of the run "
                           f"(0 to {t[-1]:g} s)")
    return idx


_SPEC = re.compile(r"(?P<stat>[a-z]+):(?P<chan>[A-Za-z_]+\d*)(@(?P<t0>[^:]+):(?P<t1>[^:]+))?")


def parse_feature(spec: str | Callable, t: np.ndarray, channel_names: Sequence[str],
                  where: str = "feature") -> Callable:
    """A feature spec as ``f(traj, vehicle) -> scalar`` (traceable).

    Args:
        spec: a metric name, ``STAT:CHANNEL[@T0:T1]`` or a callable (module docstring).
        t: the run's output times [s] (to check and resolve a window).
        channel_names: the channels :func:`auvjax.postprocess.channels` gives.
        where: prefix for error messages.

    Raises:
        FeatureError: an unknown metric, statistic or channel, or an empty window.
    """
    if callable(spec):
        return _Custom(spec)
    if not isinstance(spec, str):
        raise FeatureError(f"{where}: expected a feature name or a callable, got {spec!r}")
    if spec in metrics.METRICS:
        return _Metric(spec)
    m = _SPEC.fullmatch(spec.strip())
    if not m:
        raise FeatureError(
            f"{where}: {spec!r} is neither a metric ({', '.join(metrics.METRICS)}) nor "
            "STAT:CHANNEL[@T0:T1]"
        )
    stat, chan = m.group("stat"), m.group("chan")
    if stat not in STATS:
        raise FeatureError(f"{where}: unknown statistic {stat!r} (one of {', '.join(STATS)})")
    if chan not in channel_names:
        raise FeatureError(f"{where}: unknown channel {chan!r} (one of {', '.join(channel_names)})")
    window = None
    if m.group("t0") is not None:
        try:
            window = (float(m.group("t0")), float(m.group("t1")))
        except ValueError:
            raise FeatureError(f"{where}: window in {spec!r} is not T0:T1 in seconds") from None
    idx = _windowed(np.asarray(t), window, f"{where} {spec!r}")  # consecutive samples
    return _Statistic(stat, chan, int(idx[0]), int(idx[-1]) + 1)


_REDUCE = {
    "final": lambda y: y[-1],
    "initial": lambda y: y[0],
    "max": jnp.max,
    "min": jnp.min,
    "mean": jnp.mean,
    "maxabs": lambda y: jnp.max(jnp.abs(y)),
}


@dataclass(frozen=True, eq=False)
class _Custom:
    """A user's feature function, equal to another only when it is the same function."""

    fn: Callable

    def __call__(self, traj, vehicle):
        return self.fn(traj, vehicle)

    def __eq__(self, other):
        return isinstance(other, _Custom) and other.fn is self.fn

    def __hash__(self):
        return id(self.fn)


@dataclass(frozen=True)
class _Metric:
    """A metric of :data:`auvjax.metrics.METRICS` as a feature (equal by name)."""

    name: str

    def __call__(self, traj, vehicle):
        return metrics.compute(traj.t, traj.x, traj.volts, vehicle)[self.name]


@dataclass(frozen=True)
class _Statistic:
    """``STAT:CHANNEL`` over the run's samples start to stop - 1 (equal by value)."""

    stat: str
    channel: str
    start: int
    stop: int

    def __call__(self, traj, vehicle):
        y = postprocess.channels(vehicle, traj.x, traj.volts, [self.channel])[self.channel]
        return _REDUCE[self.stat](y[self.start:self.stop])


def _feature_label(spec) -> str:
    return spec if isinstance(spec, str) else getattr(spec, "__name__", "custom")


class FeatureProblem:
    """Feature targets over a parameter space; the features and their Jacobian compiled once.

    The compiled functions are module-level: they take the runs' arrays, and static (compared
    by value) the vehicle, the free parameters, links, runs' grids and overrides and the
    parsed features, so JAX's cache compiles them once for every problem of the same layout.

    Args:
        vehicle: the starting vehicle (float64); everything not free keeps its value.
        runs: the manoeuvres (names unique).
        targets: what they should give (every ``run`` among ``runs``).
        space: the free parameters (:class:`~identification.parameters.ParameterSpace`).
        links: {dependent path: (source path, factor)} (module docstring).

    Raises:
        FeatureError: any problem in the set-up, before compiling.
    """

    def __init__(self, vehicle: Vehicle, runs: Sequence[Run], targets: Sequence[Target],
                 space: ParameterSpace, links: Mapping[str, tuple[str, float]] | None = None):
        self.vehicle = vehicle.astype(jnp.float64)
        self.space = space
        self.runs = list(runs)
        self.targets = list(targets)
        names = [r.name for r in self.runs]
        dup = [n for i, n in enumerate(names) if names.index(n) != i]
        if dup:
            raise FeatureError(f"run {dup[0]!r}: duplicate run name")
        if not self.targets:
            raise FeatureError("no targets given")
        free = set(space.paths)
        self.links: dict[str, tuple[str, float]] = {}
        for dep, (src, factor) in (links or {}).items():
            try:
                (d,) = expand_paths(self.vehicle, dep)
                (s,) = expand_paths(self.vehicle, src)
            except ValueError:
                raise FeatureError(f"link {dep!r} <- {src!r}: each side must name one scalar "
                                   "path") from None
            except VehicleError as exc:
                raise FeatureError(f"link {dep!r}: {exc}") from None
            if d in free:
                raise FeatureError(f"link {dep!r}: {d} is a free parameter; a linked path "
                                   "follows another and cannot be free too")
            if not math.isfinite(float(factor)):
                raise FeatureError(f"link {dep!r}: factor {factor!r} is not finite")
            self.links[d] = (s, float(factor))
        self._plans = []
        channel_names = sorted(postprocess.channel_names(self.vehicle.n_thrusters))
        for run in self.runs:
            sc = run.scenario
            try:
                run_names = expand_paths(self.vehicle, list(run.overrides))
            except VehicleError as exc:
                raise FeatureError(f"run {run.name!r}: overrides: {exc}") from None
            bad = [p for p in run_names if p in free]
            if bad:
                raise FeatureError(f"run {run.name!r}: overrides {bad[0]}, which is a free "
                                   "parameter")
            for p, v in run.overrides.items():
                if not math.isfinite(float(v)):
                    raise FeatureError(f"run {run.name!r}: override {p} = {v!r} is not finite")
            prep = prepare_scenario(self.vehicle, sc)
            self._plans.append(dict(
                run=run, k=prep.k, dt=float(prep.dt), t=prep.t_out, n_out=prep.n_out,
                x0=prep.x0, v_full=prep.v_full, v_half=prep.v_half,
                overrides={p: float(v) for p, v in run.overrides.items()}, features=[],
            ))
        by_run = {p["run"].name: p for p in self._plans}
        self._order = []  # (plan index, feature index) per target
        for i, tg in enumerate(self.targets):
            where = f"target {tg.name!r}"
            if tg.run not in by_run:
                raise FeatureError(f"{where}: unknown run {tg.run!r} (runs: {', '.join(names)})")
            if not (math.isfinite(float(tg.value))):
                raise FeatureError(f"{where}: value {tg.value!r} is not finite")
            if not (float(tg.tolerance) > 0 and math.isfinite(float(tg.tolerance))):
                raise FeatureError(f"{where}: tolerance must be a positive number, got "
                                   f"{tg.tolerance!r}")
            plan = by_run[tg.run]
            fn = parse_feature(tg.feature, np.asarray(plan["t"]), channel_names, where)
            plan["features"].append(fn)
            self._order.append((self._plans.index(plan), len(plan["features"]) - 1))
            del i
        self.channel_names = channel_names
        self.y = np.array([float(t.value) for t in self.targets])
        self.tol = np.array([float(t.tolerance) for t in self.targets])
        self._layout = _FeatureLayout(
            vehicle=Static(self.vehicle), params=space.params, links=tuple(self.links.items()),
            order=tuple(self._order),
            plans=tuple(_Plan(p["x0"], p["v_full"], p["v_half"], p["k"], p["dt"], p["n_out"],
                              tuple(p["overrides"].items()), tuple(p["features"]))
                        for p in self._plans))

    def vehicle_at(self, theta, overrides: Mapping[str, float] | None = None) -> Vehicle:
        """The vehicle at theta: free values, then links, then a run's overrides (traceable)."""
        return _vehicle_at(self._layout, theta, tuple((overrides or {}).items()))

    # ---- public, numpy in / out -----------------------------------------------------------

    def features(self, theta) -> tuple[np.ndarray, bool]:
        """(feature values (M,), every run finished) at theta."""
        f, ok = _features_jit(self._layout, jnp.asarray(theta, jnp.float64))
        return np.asarray(f), bool(ok)

    def linearize(self, theta) -> tuple[np.ndarray, bool, np.ndarray]:
        """(features f (M,), ok, df/dtheta (M, P)) from one forward-mode pass."""
        f, ok, J = _linearize_jit(self._layout, jnp.asarray(theta, jnp.float64))
        return np.asarray(f), bool(ok), np.asarray(J)

    def residuals(self, f: np.ndarray) -> np.ndarray:
        """(f - y) / tol."""
        return (np.asarray(f) - self.y) / self.tol


@functools.partial(jax.tree_util.register_dataclass, data_fields=["x0", "v_full", "v_half"],
                   meta_fields=["k", "dt", "n_out", "overrides", "features"])
@dataclass(frozen=True)
class _Plan:
    """One run as the compiled functions take it: its arrays traced, the rest static."""

    x0: jax.Array
    v_full: jax.Array
    v_half: jax.Array
    k: int
    dt: float
    n_out: int
    overrides: tuple  # ((path, value), ...)
    features: tuple  # parsed features (equal by value; a callable by identity)


@functools.partial(jax.tree_util.register_dataclass, data_fields=["plans"],
                   meta_fields=["vehicle", "params", "links", "order"])
@dataclass(frozen=True)
class _FeatureLayout:
    """A problem as its compiled functions take it: the runs, and static the starting
    vehicle (:class:`~identification.static.Static`: compared by value, its values constants
    of the program), the free parameters (starting values included), the links and the
    target order ((run, feature) per target). JAX's cache is keyed on it."""

    vehicle: Static
    plans: tuple
    params: tuple
    links: tuple  # ((dependent path, (source path, factor)), ...)
    order: tuple


def _shapes(problem: FeatureProblem) -> tuple:
    """What decides whether two problems share compilations: the layout's static part and
    every array's shape and dtype."""
    leaves, treedef = jax.tree_util.tree_flatten(problem._layout)
    return treedef, tuple((a.shape, a.dtype) for a in leaves)


def _vehicle_at(lay: _FeatureLayout, theta, overrides: tuple = ()) -> Vehicle:
    veh = apply_parameters(lay.params, lay.vehicle.tree, theta)
    if lay.links:
        veh = set_values(veh, {d: f * get_value(veh, s) for d, (s, f) in lay.links})
    if overrides:
        veh = set_values(veh, dict(overrides))
    return veh


def _features(lay: _FeatureLayout, theta):
    """(features (M,), every run finished) (:meth:`FeatureProblem.features`)."""
    per_plan, oks = [], []
    for plan in lay.plans:
        veh = _vehicle_at(lay, theta, plan.overrides)
        xs, status = rollout(veh, plan.x0, plan.v_full, plan.v_half, plan.dt, plan.k)
        t = jnp.arange(plan.n_out + 1, dtype=plan.x0.dtype) * (plan.k * plan.dt)  # the t_out
        traj = Trajectory(t, xs, plan.v_full[:: plan.k])
        per_plan.append([jnp.asarray(fn(traj, veh), jnp.float64) for fn in plan.features])
        oks.append(status.code == OK)
    f = jnp.stack([per_plan[p][j] for p, j in lay.order])
    return f, jnp.all(jnp.stack(oks))


def _linearize(lay: _FeatureLayout, theta):
    J, (f, ok) = jax.jacfwd(lambda th: (lambda out: (out[0], out))(_features(lay, th)),
                            has_aux=True)(theta)
    return f, ok, J


_features_jit = jax.jit(_features)
_linearize_jit = jax.jit(_linearize)


@dataclass
class FeatureFitResult:
    """What :func:`fit_features` found.

    Attributes:
        vehicle: the fitted vehicle (links applied, no run overrides).
        start_vehicle: the vehicle it started from.
        space, problem: the parameter space and the compiled problem (reusable).
        theta: the optimum in the optimiser's variables.
        estimates: one :class:`~identification.fit.ParameterEstimate` per free value.
        correlation: (P, P) correlation of the estimates.
        targets: one :class:`TargetResult` per target.
        jacobian: d r / d theta at the optimum, rows of the fitted targets (M_fitted, P).
        optimizer: the :class:`~identification.optimize.OptimizeResult`.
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


def fit_features(
    vehicle: Vehicle,
    runs: Sequence[Run],
    targets: Sequence[Target],
    free,
    *,
    tie=None,
    bounds: Mapping[str, tuple] | None = None,
    transforms: Mapping[str, str] | None = None,
    links: Mapping[str, tuple[str, float]] | None = None,
    fitted: Sequence[str] | None = None,
    start: Mapping[str, float] | None = None,
    max_iterations: int = 50,
    rse_threshold: float = 0.1,
    corr_threshold: float = 0.95,
    reuse: FeatureProblem | None = None,
    progress: Callable | None = print,
) -> FeatureFitResult:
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
    theta = np.asarray(res.x, np.float64)
    f, _, Jf = evaluate(theta)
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
        compile_time_s=compile_time, warnings=warnings,
    )


def _problem_for(vehicle, runs, targets, space, links, reuse) -> FeatureProblem:
    """A new :class:`FeatureProblem`, checked to share ``reuse``'s compilations if given."""
    problem = FeatureProblem(vehicle, runs, targets, space, links)
    if reuse is not None and _shapes(problem) != _shapes(reuse):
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
            name=tg.name, run=tg.run, feature=_feature_label(tg.feature), target=float(tg.value),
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
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(rse, rse)
    corr[~np.isfinite(corr)] = np.nan
    np.fill_diagonal(corr, 1.0)
    return Sensitivity(
        parameters=tuple(space.names), targets=tuple(t.name for t in problem.targets),
        matrix=S, relative_std_error=rse, correlation=corr,
        values=np.array([prm.initial for prm in space.params]), features=f,
    )
