"""Design by gradient: vehicle fields within bounds that minimise a smooth objective of a run.

The designer names design variables (each one or more tied field paths with bounds) and an
objective of the trajectory; :func:`optimize` minimises it with BFGS
(:func:`auvjax.bfgs.minimize_bfgs`, jax.scipy's algorithm on the host), given the exact
derivative of the whole RK4 rollout, computed in forward mode (one JVP per variable, see
:func:`_forward_gradient` for why not reverse mode) by a program compiled once.

- **Bounds by reparameterisation**: a variable p in [lower, upper] is p = lower + (upper -
  lower) sigmoid(z) (:mod:`auvjax.transforms`' ``bounded``), and BFGS works on the unbounded
  z. The bounds are never crossed; an optimum on a bound is approached, not reached.
- **Smooth objectives**: the terms of :data:`TERMS` are means of squares or end values, not
  maxima, so that their gradients carry information from the whole run (a max has a
  gradient from one sample only). Each is scaled to a unit a designer reads (deg^2, cm^2, kJ),
  so weights of 1 make 1 deg of rms pitch cost as much as 1 cm of final rise.
- **Objective scale**: BFGS starts from an identity Hessian, so the objective is divided by
  its value at the start (the reported values are not).

Objectives are ``fn(traj, vehicle) -> scalar`` for one run, as the user metrics of a sweep;
:func:`grid_search` evaluates the same function on a grid with :func:`auvjax.design.sweep.sweep`,
the baseline the optimiser is compared with.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from auvjax import state as st
from auvjax.bfgs import BFGSResult, minimize_bfgs
from auvjax.design.variants import (
    SweepError,
    field_targets,
    normalise_directions,
    parse_range,
)
from auvjax.errors import UserError
from auvjax.fields import check_values, get_value, set_values
from auvjax.integrate import Trajectory, rollout
from auvjax.metrics import motor_currents
from auvjax.rollouts import OK, THETA_LIMIT_DEG
from auvjax.runs import prepare_scenario
from auvjax.scenarios import Scenario
from auvjax.transforms import theta_start, transform_value, values_and_derivatives
from auvjax.vehicle import Vehicle, VehicleError

__all__ = [
    "DesignError",
    "DesignRunError",
    "DesignVariable",
    "DesignResult",
    "GridResult",
    "TERMS",
    "objective",
    "parse_design",
    "parse_objective",
    "design_vehicle",
    "DesignProblem",
    "optimize",
    "grid_search",
]


class DesignError(UserError):
    """A design problem that cannot be posed as asked (bad variable, bounds or objective)."""


class DesignRunError(DesignError):
    """A run the optimiser or the grid needed failed (the start diverged, every grid point
    failed): a failed run, exit status 1."""

    exit_code = 1


_DEG = math.pi / 180.0
_CM = 0.01

TERMS: dict[str, tuple[str, str]] = {
    "pitch": ("deg^2", "mean over the run of theta^2"),
    "roll": ("deg^2", "mean over the run of phi^2"),
    "yaw": ("deg^2", "mean over the run of (psi - psi_0)^2"),
    "rise": ("cm^2", "(z_end - z_0)^2, the squared final depth change"),
    "heave": ("cm^2", "mean over the run of (z - z_0)^2"),
    "sway": ("cm^2", "(y_end - y_0)^2, the squared final sideways offset"),
    "energy": ("kJ", "electrical energy drawn, integral of sum_k V_k I_k (trapezoidal)"),
}


def _term(name: str, traj: Trajectory, vehicle: Vehicle):
    x = traj.x  # (T, 12 + 2n)
    pos, ang = x[:, st.POS], x[:, st.ANGLES]
    if name == "pitch":
        return jnp.mean((ang[:, 1] / _DEG) ** 2)
    if name == "roll":
        return jnp.mean((ang[:, 0] / _DEG) ** 2)
    if name == "yaw":
        return jnp.mean(((ang[:, 2] - ang[0, 2]) / _DEG) ** 2)
    if name == "rise":
        return ((pos[-1, 2] - pos[0, 2]) / _CM) ** 2
    if name == "heave":
        return jnp.mean(((pos[:, 2] - pos[0, 2]) / _CM) ** 2)
    if name == "sway":
        return ((pos[-1, 1] - pos[0, 1]) / _CM) ** 2
    if name == "energy":
        power = jnp.sum(traj.volts * motor_currents(x, traj.volts, vehicle), axis=1)
        return jnp.sum(0.5 * (power[1:] + power[:-1]) * jnp.diff(traj.t)) / 1000.0
    raise DesignError(f"objective term {name!r}: unknown (known: {', '.join(TERMS)})")


class Objective:
    """sum_i w_i term_i(traj) + sum_j extra_j(traj, vehicle), for one run (:func:`objective`).

    Equal weights and extras make equal (and equally hashed) objectives, so the compiled
    evaluations (jit caches keyed on the objective) are reused by a problem posed anew.
    """

    def __init__(self, items: tuple[tuple[str, float], ...], extra: tuple[Callable, ...]):
        self.items, self.extra = items, extra
        self.__name__ = " + ".join(
            [f"{w:g}*{n}" for n, w in items] + [getattr(f, "__name__", "fn") for f in extra]
        )

    def __call__(self, traj: Trajectory, vehicle: Vehicle) -> jax.Array:
        total = 0.0
        for name, w in self.items:
            total = total + w * _term(name, traj, vehicle)
        for f in self.extra:
            total = total + f(traj, vehicle)
        return jnp.asarray(total)

    def __eq__(self, other) -> bool:
        return isinstance(other, Objective) and (self.items, self.extra) == (
            other.items,
            other.extra,
        )

    def __hash__(self) -> int:
        return hash((self.items, self.extra))

    def __repr__(self) -> str:
        return f"Objective({self.__name__})"


def _checked(weights: Mapping[str, float]) -> dict[str, float]:
    """The weights, after checking every term is known and every weight a number >= 0."""
    weights = dict(weights)
    for name, w in weights.items():
        if name not in TERMS:
            raise DesignError(f"objective term {name!r}: unknown (known: {', '.join(TERMS)})")
        ok = isinstance(w, int | float) and not isinstance(w, bool) and math.isfinite(w)
        if not (ok and w >= 0):
            raise DesignError(f"objective term {name!r}: weight must be a number >= 0, got {w!r}")
    return weights


def objective(weights: Mapping[str, float], extra: Sequence[Callable] = ()) -> Objective:
    """sum_i w_i term_i(traj) (+ each ``extra`` fn(traj, vehicle)), for one run.

    Args:
        weights: {term of :data:`TERMS`: weight >= 0}.
        extra: user functions fn(traj, vehicle) -> scalar, added with weight 1.

    Raises:
        DesignError: an unknown term, a negative or non-finite weight, or nothing to minimise.
    """
    weights = _checked(weights)
    if not any(w > 0 for w in weights.values()) and not extra:
        raise DesignError("objective: every weight is 0, nothing to minimise")
    return Objective(tuple((n, float(w)) for n, w in weights.items() if w > 0), tuple(extra))


def parse_objective(items: Sequence[str]) -> dict[str, float]:
    """``["pitch=1", "rise=0.5"]`` (or a bare ``pitch`` for weight 1) -> {term: weight}."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, w = item.partition("=")
        name = name.strip()
        try:
            weight = float(w) if sep else 1.0
        except ValueError:
            raise DesignError(
                f"--objective {item!r}: weight {w.strip()!r} is not a number"
            ) from None
        if name in out:
            raise DesignError(f"--objective {item!r}: term {name!r} given twice")
        out[name] = weight
    return _checked(out)


@dataclass(frozen=True)
class DesignVariable:
    """One design variable: the field paths it sets (tied) and its bounds.

    Attributes:
        name: as given (a path, glob or comma list).
        paths: scalar paths set to the variable's value.
        lower, upper: bounds (lower < upper), in the fields' units.
        initial: starting value, strictly inside the bounds.
    """

    name: str
    paths: tuple[str, ...]
    lower: float
    upper: float
    initial: float


def parse_design(vehicle: Vehicle, items: Sequence[str]) -> tuple[DesignVariable, ...]:
    """``FIELD=LOWER:UPPER`` or ``FIELD=LOWER:UPPER:START`` options -> design variables.

    The start defaults to the vehicle's value of the first path, moved inside the bounds
    (to 1 % of the range from a bound) when it is on or outside them.

    Raises:
        DesignError: bad syntax, unknown field, a field in two variables, LOWER >= UPPER,
            or a bound outside the vehicle-file rules (e.g. a negative mass).
    """
    if not items:
        raise DesignError("no design variables (give --design FIELD=LOWER:UPPER)")
    out, owner = [], {}
    for item in items:
        where = f"--design {item!r}"
        spec, sep, rng = item.partition("=")
        if not sep or not spec.strip():
            raise DesignError(f"{where}: expected FIELD=LOWER:UPPER[:START]")
        try:
            paths = field_targets(vehicle, spec, where)
        except SweepError as exc:
            raise DesignError(str(exc)) from None
        parts = rng.split(":")
        if len(parts) not in (2, 3):
            raise DesignError(f"{where}: expected LOWER:UPPER or LOWER:UPPER:START after '='")
        try:
            nums = [float(p) for p in parts]
        except ValueError:
            raise DesignError(f"{where}: bounds must be numbers, got {rng!r}") from None
        if not all(math.isfinite(v) for v in nums):
            raise DesignError(f"{where}: bounds must be finite")
        lo, hi = nums[0], nums[1]
        if not lo < hi:
            raise DesignError(f"{where}: LOWER must be < UPPER, got {lo:g}:{hi:g}")
        span = hi - lo
        if len(nums) == 3:
            start = nums[2]
            if not lo < start < hi:
                raise DesignError(f"{where}: START {start:g} must be strictly inside the bounds")
        else:
            start = float(get_value(vehicle, paths[0]))
            start = min(max(start, lo + 0.01 * span), hi - 0.01 * span)
        for p in paths:
            if p in owner:
                raise DesignError(f"{where}: {p} is already set by --design {owner[p]!r}")
            owner[p] = spec.strip()
        try:
            check_values(vehicle, {p: [lo, hi] for p in paths}, where)
        except VehicleError as exc:
            raise DesignError(str(exc)) from None
        out.append(DesignVariable(spec.strip(), paths, lo, hi, start))
    return tuple(out)


def design_vehicle(vehicle: Vehicle, variables: Sequence[DesignVariable], values) -> Vehicle:
    """The vehicle with every variable's paths set to its value (traceable)."""
    assign = {p: values[i] for i, v in enumerate(variables) for p in v.paths}
    return normalise_directions(set_values(vehicle, assign), list(assign))


class DesignProblem(NamedTuple):
    """A design problem ready to evaluate: J(values) for one run, jit-compiled."""

    vehicle: Vehicle
    scenario: Scenario
    variables: tuple[DesignVariable, ...]
    fn: Callable
    args: tuple  # (x0, v_full, v_half, t_out, dt)
    k: int
    theta_limit: float

    def value(self, values) -> tuple[float, int]:
        """(J, status code) at the given variable values."""
        J, code = _value(
            jnp.asarray(values, self.args[0].dtype), self.vehicle, *self.args, **self._statics()
        )
        return float(J), int(code)

    def value_and_grad(self, values) -> tuple[float, np.ndarray]:
        """(J, dJ/dvalues) at the given variable values (forward mode, exact)."""
        J, g, _ = _value_and_grad(
            jnp.asarray(values, self.args[0].dtype), self.vehicle, *self.args, **self._statics()
        )
        return float(J), np.asarray(g)

    def _statics(self):
        names = tuple(v.paths for v in self.variables)
        return dict(paths=names, k=self.k, fn=self.fn, theta_limit=self.theta_limit)


def _problem(vehicle, scenario, variables, fn, theta_limit_deg) -> DesignProblem:
    if not isinstance(scenario, Scenario):
        raise DesignError(f"scenario must be a Scenario, got {type(scenario).__name__}")
    run = prepare_scenario(vehicle, scenario, theta_limit_deg)
    dtype = run.t_out.dtype
    dt = jnp.asarray(run.dt, dtype)
    prob = DesignProblem(
        vehicle,
        scenario,
        tuple(variables),
        fn,
        (run.x0, run.v_full, run.v_half, run.t_out, dt),
        run.k,
        float(theta_limit_deg),
    )
    n = vehicle.n_thrusters
    traj = Trajectory(
        run.t_out,
        jax.ShapeDtypeStruct((run.n_out + 1, st.size(n)), dtype),
        jax.ShapeDtypeStruct((run.n_out + 1, n), dtype),
    )
    try:
        shape = jax.eval_shape(fn, traj, vehicle)
    except UserError:
        raise
    except Exception as exc:  # a user objective that cannot trace: one line
        raise DesignError(
            f"objective: fails on a trajectory: {str(exc).strip().splitlines()[0]}"
        ) from None
    if getattr(shape, "shape", None) != ():
        raise DesignError(f"objective: must return a scalar, got {getattr(shape, 'shape', shape)}")
    return prob


def _run_objective(values, vehicle, x0, v_full, v_half, t_out, dt, paths, k, fn, theta_limit):
    assign = {p: values[i] for i, ps in enumerate(paths) for p in ps}
    veh = normalise_directions(set_values(vehicle, assign), list(assign))
    xs, status = rollout(veh, x0, v_full, v_half, dt, k, theta_limit)
    return fn(Trajectory(t_out, xs, v_full[::k]), veh), status.code


_STATICS = ("paths", "k", "fn", "theta_limit")


@partial(jax.jit, static_argnames=_STATICS)
def _value(values, vehicle, x0, v_full, v_half, t_out, dt, *, paths, k, fn, theta_limit):
    """(J, status code) of one run at the design values."""
    return _run_objective(values, vehicle, x0, v_full, v_half, t_out, dt, paths, k, fn, theta_limit)


def _forward_gradient(values, args, paths, k, fn, theta_limit):
    """(J, dJ/dvalues, code) by forward mode: one JVP per design variable (``lax.map``).

    Reverse mode through this rollout was an order of magnitude slower per gradient for a
    few variables, and slow to compile (``benchmarks/README.md``), so forward mode is used;
    its cost grows with the number of variables (one tangent rollout each) and needs no
    stored states.
    """
    f = lambda p: _run_objective(p, *args, paths, k, fn, theta_limit)

    def one(e):
        return jax.jvp(f, (values,), (e,), has_aux=True)

    J, dJ, code = jax.lax.map(one, jnp.eye(values.shape[0], dtype=values.dtype))
    return J[0], dJ, code[0]


@partial(jax.jit, static_argnames=_STATICS)
def _value_and_grad(values, vehicle, x0, v_full, v_half, t_out, dt, *, paths, k, fn, theta_limit):
    """(J, dJ/dvalues, code) of one run at the design values."""
    args = (vehicle, x0, v_full, v_half, t_out, dt)
    return _forward_gradient(values, args, paths, k, fn, theta_limit)


class DesignResult(NamedTuple):
    """Outcome of :func:`optimize`.

    Attributes:
        variables: the design variables.
        values: (d,) optimised values; initial_values: (d,) where it started.
        objective: J at ``values``; initial_objective: J at the start.
        code: status of the run at ``values`` (0 ok).
        success: BFGS converged (gradient norm below gtol) without a line-search failure.
        iterations, evaluations: BFGS iterations, and its objective-and-gradient evaluations
            (each d forward-mode rollouts, value and tangent, for d variables).
        history: (evaluations, d + 1) array of [values..., J] in evaluation order.
        wall_s: wall time [s], compile included; compile_s: of that, compiling.
        vehicle: the optimised vehicle.
    """

    variables: tuple[DesignVariable, ...]
    values: np.ndarray
    initial_values: np.ndarray
    objective: float
    initial_objective: float
    code: int
    success: bool
    iterations: int
    evaluations: int
    history: np.ndarray
    wall_s: float
    compile_s: float
    vehicle: Vehicle


def optimize(
    vehicle: Vehicle,
    scenario: Scenario,
    variables: Sequence[DesignVariable],
    fn: Callable[[Trajectory, Vehicle], jax.Array],
    *,
    maxiter: int = 40,
    gtol: float = 1e-7,
    progress: bool | Callable | None = None,
    theta_limit_deg: float = THETA_LIMIT_DEG,
) -> DesignResult:
    """Minimise fn(run of the design) over the variables within their bounds, by BFGS.

    Args:
        vehicle: the base vehicle (unbatched; float64 recommended for gradients).
        scenario: the manoeuvre (fixed inputs: e.g. fixed thruster voltages).
        variables: from :func:`parse_design`.
        fn: objective of one run, e.g. ``objective({"pitch": 1, "rise": 1})``.
        maxiter: BFGS iterations at most.
        gtol: stop when |dJ/dz|_inf / J_start < gtol (z the unbounded variables); BFGS
            also stops when its line search finds no further decrease.
        progress: True prints each evaluation to stderr; or fn(count, values, J).
        theta_limit_deg: |theta| that counts as the Euler-angle singularity.

    Returns:
        A :class:`DesignResult`.
    """
    t0 = time.perf_counter()
    variables = tuple(variables)
    if not variables:
        raise DesignError("no design variables")
    if not (isinstance(maxiter, int) and maxiter >= 1):
        raise DesignError(f"maxiter must be a whole number >= 1, got {maxiter!r}")
    prob = _problem(vehicle, scenario, variables, fn, theta_limit_deg)
    dtype = prob.args[0].dtype
    lo = np.asarray(jnp.asarray([v.lower for v in variables], dtype))
    hi = np.asarray(jnp.asarray([v.upper for v in variables], dtype))
    p_init = np.asarray([v.initial for v in variables], np.float64)
    args = (vehicle, *prob.args)
    # The objective and its gradient are compiled once, ahead of time, and BFGS, on the host,
    # calls them per evaluation.
    t_c = time.perf_counter()
    evaluate = _value_and_grad.lower(jnp.asarray(p_init, dtype), *args,
                                     **prob._statics()).compile()
    compile_s = time.perf_counter() - t_c
    J0 = _starting_value(evaluate, jnp.asarray(p_init, dtype), args)
    history: list[list[float]] = []
    host = _host_objective(evaluate, args, dtype, variables, progress, history)
    res = _bfgs(host, lo, hi, J0, p_init, maxiter, gtol)
    p_final = np.asarray(transform_value("bounded", res.x, None, lo, hi), np.float64)
    J_final, _, code = evaluate(jnp.asarray(p_final, dtype), *args)
    hist = np.asarray(history, np.float64).reshape(-1, len(variables) + 1)
    return DesignResult(
        variables, p_final, p_init, float(J_final), float(J0), int(code), bool(res.success),
        int(res.nit), int(res.nfev), hist, time.perf_counter() - t0, compile_s,
        design_vehicle(vehicle, variables, jnp.asarray(p_final, dtype)),
    )


def _starting_value(evaluate, p_init, args) -> float:
    """J at the start, after checking the run finished and J is finite and > 0 (it scales
    the objective BFGS sees)."""
    J0, _, code0 = evaluate(p_init, *args)
    J0 = float(J0)
    if int(code0) != OK:
        raise DesignRunError(
            "the run of the starting design failed (diverged or reached the "
            "Euler singularity); choose another start"
        )
    if not (math.isfinite(J0) and J0 > 0):
        raise DesignRunError(
            f"objective at the start is {J0!r}; need a finite value > 0 to scale by"
        )
    return J0


def _host_objective(evaluate, args, dtype, variables, progress, history: list):
    """``host(p) -> (J, dJ/dp)`` (the compiled ``evaluate``) for BFGS: each evaluation
    appended to ``history`` and reported as ``progress`` asks."""

    def host(p):
        J, g, _ = evaluate(jnp.asarray(p, dtype), *args)
        J, g = np.asarray(J, dtype), np.asarray(g, dtype)
        history.append([*np.asarray(p, np.float64).tolist(), float(J)])
        if progress is True:
            vals = ", ".join(
                f"{v.name}={x:.6g}" for v, x in zip(variables, history[-1], strict=False)
            )
            sys.stderr.write(f"optimize: evaluation {len(history)}: J = {float(J):.6g} at {vals}\n")
            sys.stderr.flush()
        elif callable(progress):
            progress(len(history), np.asarray(p), float(J))
        return J, g

    return host


def _bfgs(host, lo, hi, J0: float, p_init, maxiter: int, gtol: float) -> BFGSResult:
    """BFGS on z, p = lo + (hi - lo) sigmoid(z), of host(p)[0] / J0, from the start's z: its
    result. The chain rule on the host: dJ/dz = dJ/dp dp/dz."""
    z0 = np.asarray([theta_start("bounded", p, a, b) for p, a, b in zip(p_init, lo, hi,
                                                                        strict=True)])
    z0 = np.asarray(z0.astype(lo.dtype), np.float64)

    def scaled(z):
        p, dp = values_and_derivatives("bounded", z, None, lo, hi)
        J, g = host(np.asarray(p))
        return J / J0, np.asarray(g / J0 * np.asarray(dp)), None

    return minimize_bfgs(scaled, z0, max_iterations=maxiter, gtol=gtol)


class GridResult(NamedTuple):
    """The objective on a grid (the baseline for :func:`optimize`).

    Attributes:
        axes: per variable, its grid values.
        values: (N, d) grid points; objective: (N,) J (NaN where the run failed).
        best: (d,) best grid point; best_objective: J there (single-run evaluation).
        simulations: N; wall_s: wall time of the sweep [s], compile included.
    """

    axes: tuple[np.ndarray, ...]
    values: np.ndarray
    objective: np.ndarray
    best: np.ndarray
    best_objective: float
    simulations: int
    wall_s: float


def grid_search(
    vehicle: Vehicle,
    scenario: Scenario,
    variables: Sequence[DesignVariable],
    fn: Callable,
    n_per_axis: int | Sequence[int],
    *,
    devices: int | None = None,
    progress: bool | Callable | None = None,
) -> GridResult:
    """Evaluate the objective on an evenly spaced grid over the bounds (one batched sweep).

    The best grid point is evaluated again by the optimiser's own single-run objective, so
    the two results compare like with like.
    """
    from auvjax.design import sweep as sw

    variables = tuple(variables)
    counts = [n_per_axis] * len(variables) if isinstance(n_per_axis, int) else list(n_per_axis)
    if len(counts) != len(variables) or not all(isinstance(c, int) and c >= 1 for c in counts):
        raise DesignError(f"grid: need one count >= 1 per design variable, got {n_per_axis!r}")
    axes = tuple(
        parse_range(f"{v.lower!r}:{v.upper!r}:{c}", f"grid {v.name}")
        if c > 1
        else np.asarray([v.initial])
        for v, c in zip(variables, counts, strict=True)
    )
    # Spell every variable as its explicit comma list of paths so the sweep ties them the same.
    ranges = {",".join(v.paths): ax for v, ax in zip(variables, axes, strict=True)}
    variants = sw.grid(vehicle, ranges)
    t0 = time.perf_counter()
    res = sw.sweep(
        vehicle, scenario, variants, metrics={"objective": fn}, devices=devices, progress=progress
    )
    wall = time.perf_counter() - t0
    J = res.column("objective")
    if not np.isfinite(J).any():
        raise DesignRunError("grid: every run failed")
    best = variants.values[int(np.nanargmin(J))]
    prob = _problem(vehicle, scenario, variables, fn, THETA_LIMIT_DEG)
    J_best, code = prob.value(best)
    if code != OK:
        raise DesignRunError("grid: the best point's single run failed")
    return GridResult(axes, variants.values, J, best, J_best, len(variants), wall)
