"""Feature targets: scalar figures of simulated manoeuvres, and the problem that computes them.

A log compares the simulator with a time series. Often all there is about a run is a handful
of numbers, from a report or a spec sheet: "dives 6 m in 30 s", "top speed about 0.7 m/s",
"draws about 14 A". A *feature target* is one such number: a scalar function f of one
simulated run (a :class:`Run`: a manoeuvre on the vehicle, optionally with some fields fixed
to other values), a target value y and a tolerance. The residual of target i is

    r_i = (f_i(theta) - y_i) / tol_i

so a target met within its tolerance adds at most 1/2 to the cost 1/2 |r|^2.
:class:`FeatureProblem` computes every target's feature over the package's parameter space
(:class:`identification.parameters.ParameterSpace`: log, bounded, ...
reparameterisations, ties), with the Jacobian from forward-mode differentiation
(``jax.jacfwd``) through every run, all in one compiled function; the fit and the
sensitivities are :mod:`.feature_fit`'s.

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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from auvjax import metrics, postprocess
from auvjax.errors import UserError
from auvjax.fields import expand_paths, get_value, set_values
from auvjax.integrate import Trajectory, rollout
from auvjax.rollouts import OK
from auvjax.runs import prepare_scenario
from auvjax.scenarios import Scenario
from auvjax.vehicle import Vehicle, VehicleError
from identification.parameters import ParameterSpace, apply_parameters
from identification.static import Static

__all__ = [
    "FeatureError",
    "Run",
    "Target",
    "FeatureProblem",
    "STATS",
    "parse_feature",
    "feature_label",
    "compile_key",
]


STATS = ("final", "initial", "max", "min", "mean", "maxabs")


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


def feature_label(spec) -> str:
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
        self.links = _checked_links(self.vehicle, links, free)
        channel_names = sorted(postprocess.channel_names(self.vehicle.n_thrusters))
        self._plans = [_run_plan(self.vehicle, run, free) for run in self.runs]
        self._order = _target_order(self.targets, self._plans, names, channel_names)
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


def _checked_links(vehicle: Vehicle, links, free: set) -> dict[str, tuple[str, float]]:
    """{dependent path: (source path, factor)} of ``links``, each side one scalar path, the
    dependent one not free, the factor finite."""
    out: dict[str, tuple[str, float]] = {}
    for dep, (src, factor) in (links or {}).items():
        try:
            (d,) = expand_paths(vehicle, dep)
            (s,) = expand_paths(vehicle, src)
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
        out[d] = (s, float(factor))
    return out


def _run_plan(vehicle: Vehicle, run: Run, free: set) -> dict:
    """A run's grid, initial state and stage voltages (:func:`auvjax.runs.prepare_scenario`)
    and its overrides, checked (known paths, none free, finite values); its features are
    added by :func:`_target_order`."""
    try:
        run_names = expand_paths(vehicle, list(run.overrides))
    except VehicleError as exc:
        raise FeatureError(f"run {run.name!r}: overrides: {exc}") from None
    bad = [p for p in run_names if p in free]
    if bad:
        raise FeatureError(f"run {run.name!r}: overrides {bad[0]}, which is a free "
                           "parameter")
    for p, v in run.overrides.items():
        if not math.isfinite(float(v)):
            raise FeatureError(f"run {run.name!r}: override {p} = {v!r} is not finite")
    prep = prepare_scenario(vehicle, run.scenario)
    return dict(
        run=run, k=prep.k, dt=float(prep.dt), t=prep.t_out, n_out=prep.n_out,
        x0=prep.x0, v_full=prep.v_full, v_half=prep.v_half,
        overrides={p: float(v) for p, v in run.overrides.items()}, features=[],
    )


def _target_order(targets, plans: list, run_names, channel_names) -> list:
    """(plan index, feature index) per target, each target checked (known run, finite value,
    positive tolerance) and its feature parsed into its run's plan's ``features``."""
    by_run = {p["run"].name: p for p in plans}
    order = []
    for tg in targets:
        where = f"target {tg.name!r}"
        if tg.run not in by_run:
            raise FeatureError(f"{where}: unknown run {tg.run!r} (runs: {', '.join(run_names)})")
        if not (math.isfinite(float(tg.value))):
            raise FeatureError(f"{where}: value {tg.value!r} is not finite")
        if not (float(tg.tolerance) > 0 and math.isfinite(float(tg.tolerance))):
            raise FeatureError(f"{where}: tolerance must be a positive number, got "
                               f"{tg.tolerance!r}")
        plan = by_run[tg.run]
        fn = parse_feature(tg.feature, np.asarray(plan["t"]), channel_names, where)
        plan["features"].append(fn)
        order.append((plans.index(plan), len(plan["features"]) - 1))
    return order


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


def compile_key(problem: FeatureProblem) -> tuple:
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
