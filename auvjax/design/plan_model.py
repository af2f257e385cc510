"""The planner's model: the input grid of a tank-test run and the information a run gives.

Each thruster's voltage is piecewise linear on a knot grid (:class:`InputGrid`: 0 V at t = 0,
|V| <= vmax, 0 V during a final rest); the logs are sampled by a sensor suite
(:mod:`identification.sensors`). :class:`ExperimentModel` gives a run's information about the
free coefficients: the Gauss-Newton (Fisher) information of the weighted residuals that
``auvjax fit`` minimises, in the fitted variables (log of each coefficient: the information's
inverse is the relative covariance), with the run's initial pose and velocities free as
nuisance (marginalised: the Schur complement), the same as
:func:`auvjax.design.planning.predict` computes from simulated logs. Everything here is
traceable: the information is differentiable in the knots (reverse mode over the forward-mode
sensitivities). :func:`coefficient_draws` gives the coefficient values a robust plan is
judged at.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from auvjax import integrate, timegrid
from auvjax import state as st
from auvjax.design.plan_errors import PlanInputError
from auvjax.vehicle import Vehicle
from identification.models import FreeModel
from identification.parameters import ParameterSpace
from identification.sensors import Sensor, expand_sensors

__all__ = ["NUISANCE", "InputGrid", "ExperimentModel", "coefficient_draws"]

NUISANCE = ("x", "y", "z", "phi", "theta", "psi",
            "xdot", "ydot", "zdot", "phidot", "thetadot", "psidot")


@dataclass(frozen=True)
class InputGrid:
    """Piecewise-linear voltages on a knot grid: knots at 0, h, 2h, ..., duration.

    The voltage at t = 0 is 0 (every run starts at rest); the others are free within
    [-vmax, vmax] through V = vmax tanh(a) (a unconstrained), except those of the last ``rest``
    seconds, which are 0 (the run ends with the thrusters off; ``--rest``).
    """

    duration: float
    knot_dt: float
    vmax: float
    n_thrusters: int
    rest: float = 0.0

    @property
    def times(self) -> np.ndarray:
        n = int(round(self.duration / self.knot_dt))
        return np.linspace(0.0, self.duration, n + 1)

    @property
    def n_knots(self) -> int:
        return len(self.times)

    @property
    def free_knots(self) -> np.ndarray:
        """(K,) True at the knots whose voltage is free: not t = 0, not in the final rest."""
        t = self.times
        if not self.rest > 0:
            return t > 0
        return (t > 0) & (t < self.duration - self.rest - 1e-9 * self.duration)

    def check(self) -> None:
        if not (math.isfinite(self.knot_dt) and self.knot_dt > 0):
            raise PlanInputError(f"{{knot_dt}} must be a positive number of seconds, got "
                                 f"{self.knot_dt!r}")
        if not (math.isfinite(self.duration) and 0 < self.duration / 0.01 < timegrid.MAX_STEPS):
            raise PlanInputError(f"{{duration}} {self.duration:g} s: must be a positive number of "
                                 f"seconds, not more than {timegrid.MAX_STEPS:.0e} of the "
                                 "planner's 0.01 s steps")
        n = self.duration / self.knot_dt
        if not (abs(n - round(n)) < 1e-9 * max(n, 1) and round(n) >= 1):
            raise PlanInputError(f"{{knot_dt}} {self.knot_dt:g} s does not divide the run's "
                                 f"{self.duration:g} s into a whole number of intervals")
        if not (math.isfinite(self.vmax) and self.vmax > 0):
            raise PlanInputError(f"{{vmax}} must be a positive voltage, got {self.vmax!r}")
        k = self.rest / self.knot_dt
        # a free knot needs duration - rest > knot_dt (a knot strictly inside)
        if not (math.isfinite(self.rest) and 0 <= self.rest < self.duration - self.knot_dt
                - 1e-9 * self.duration and abs(k - round(k)) < 1e-9 * max(k, 1)):
            raise PlanInputError(f"{{rest}} {self.rest:g} s: must be a whole number of {{knot_dt}} "
                                 f"({self.knot_dt:g} s) intervals, >= 0 and leaving at least one "
                                 f"free knot in the {self.duration:g} s run")

    def volts(self, a):
        """Knot voltages (K, n) from the free values a (K - 1, n)."""
        v = self.vmax * jnp.tanh(a)
        if self.rest > 0:
            v = v * jnp.asarray(self.free_knots[1:], v.dtype)[:, None]
        return jnp.concatenate([jnp.zeros((1, self.n_thrusters), v.dtype), v], axis=0)

    def interpolation(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Matrices (N + 1, K) and (N, K) giving the voltages at every step's start and middle
        from the knot voltages (linear interpolation is linear in the knot values)."""
        n_steps = int(round(self.duration / dt))
        eye = np.eye(self.n_knots)
        tk = self.times
        i = np.arange(n_steps + 1, dtype=np.float64)

        def at(t):
            return np.stack([np.interp(t, tk, eye[j]) for j in range(self.n_knots)], axis=1)

        return at(i * dt), at((i[:-1] + 0.5) * dt)

    def breakpoints(self, v_knots, digits: int = 3) -> dict[int, tuple]:
        """{thruster number (1-based): ((t, V), ...)} for a scenario, voltages rounded to
        ``digits`` decimals (mV: what a thruster driver resolves)."""
        v = np.round(np.asarray(v_knots, np.float64), digits)
        return {k + 1: tuple((float(t), float(v[j, k])) for j, t in enumerate(self.times))
                for k in range(self.n_thrusters)}


@dataclass
class ExperimentModel:
    """The traceable pieces of the design problem for one vehicle, suite and free set.

    ``information(a_run)`` gives one run's marginalised information (P, P) and its path;
    every function here is built once and reused (compiled on first call).
    """

    vehicle: Vehicle
    free: object
    suite: Mapping[str, Sensor]
    grid: InputGrid
    dt: float = 0.01
    tie: object = None
    space: ParameterSpace = field(init=False)

    def __post_init__(self):
        self.space = ParameterSpace(self.vehicle, self.free, tie=self.tie)
        n = self.vehicle.n_thrusters
        self.model = FreeModel(self.vehicle)
        sensors = expand_sensors(self.suite, range(n))
        avail = set(self.model.channels_available())
        self.channels = [c for c in sensors if c in avail]
        unknown = [c for c in sensors if c not in avail]
        if unknown:
            raise PlanInputError(f"{{suite}}: channel(s) {', '.join(unknown)} cannot be predicted "
                                 "for a free run")
        if not self.grid.knot_dt >= self.dt * (1 - 1e-9):
            raise PlanInputError(f"{{knot_dt}} {self.grid.knot_dt:g} s: must be at least the "
                                 f"planner's step, {self.dt:g} s")
        steps = int(round(self.duration / self.dt))
        self.n_steps = steps
        # weights (C, T): 1/sigma at the samples each sensor takes, 0 elsewhere
        t = np.arange(steps + 1) * self.dt
        w = np.zeros((len(self.channels), steps + 1))
        for i, c in enumerate(self.channels):
            stride = 1.0 / (sensors[c].rate * self.dt)  # steps between two samples
            if abs(stride - round(stride)) > 1e-9 or round(stride) < 1:
                raise PlanInputError(f"{{suite}}: {c} at {sensors[c].rate:g} Hz is not sampled on "
                                     f"the {self.dt:g} s step")
            w[i, ::round(stride)] = 1.0 / sensors[c].noise
        self.weights = jnp.asarray(w)
        self.times = t
        W_full, W_half = self.grid.interpolation(self.dt)
        self.W_full, self.W_half = jnp.asarray(W_full), jnp.asarray(W_half)
        names = st.names(n)
        self.nuisance_index = np.array([names.index(q) for q in NUISANCE])
        self.x_rest = jnp.zeros(st.size(n))
        self.theta0 = jnp.asarray(self.space.theta0())

    @property
    def duration(self) -> float:
        return self.grid.duration

    def _rollout(self, veh, x0, v_knots):
        """States (T, S) and step-start voltages of one run from its knot voltages. No
        checkpointing: the reverse pass keeps every step's tangents (about half a GB for a
        30 s run) rather than recomputing them, which was several times slower."""
        v_full = self.W_full @ v_knots
        xs, _ = integrate.rollout(veh, x0, v_full, self.W_half @ v_knots,
                                  jnp.asarray(self.dt), 1, checkpoint=False, stage_loop=True)
        return xs, v_full

    def _channels(self, vehicle, theta, q, v_knots):
        """Weighted channels (C, T) of the run at coefficients theta and nuisance q."""
        veh = self.space.apply(vehicle, theta)
        xs, v_full = self._rollout(veh, self.x_rest.at[self.nuisance_index].add(q), v_knots)
        y = self.model.channels(veh, xs, v_full, self.channels)
        return y * self.weights, xs

    def run_information(self, vehicle, theta, v_knots):
        """(S (P, P), xs (T, S)): the run's information with the nuisance marginalised, and its
        states."""
        q0 = jnp.zeros(len(NUISANCE))

        def f(th, q):
            return self._channels(vehicle, th, q, v_knots)

        (Jt, Jq), xs = jax.jacfwd(f, argnums=(0, 1), has_aux=True)(theta, q0)
        P, Q = Jt.shape[-1], Jq.shape[-1]
        Jt = Jt.reshape(-1, P)
        Jq = Jq.reshape(-1, Q)
        Ftt, Ftq, Fqq = Jt.T @ Jt, Jt.T @ Jq, Jq.T @ Jq
        ridge = 1e-12 * jnp.trace(Fqq) * jnp.eye(Q)
        S = Ftt - Ftq @ jnp.linalg.solve(Fqq + ridge, Ftq.T)
        return S, xs

    def paths(self, vehicle, theta, v_knots):
        """States (T, S) of one run, without sensitivities (for the constraints)."""
        return self._rollout(self.space.apply(vehicle, theta), self.x_rest, v_knots)[0]


def coefficient_draws(space: ParameterSpace, n: int, spread: float, seed: int,
                      corners: bool) -> np.ndarray:
    """Fitted-variable values (n [+ 2], P) of coefficients drawn log-uniformly within
    x/(1 + spread) around the planning values (for log-transformed values; others move by the
    same relative amount), with the two corners first when ``corners``."""
    theta0 = np.asarray(space.theta0())
    vals0 = np.asarray(space.values(theta0))
    rng = np.random.default_rng(seed)
    facs = []
    if corners:
        facs += [np.full(space.n, 1.0 - spread), np.full(space.n, 1.0 + spread)]
    for _ in range(n):
        facs.append(np.exp(rng.uniform(-1, 1, space.n) * math.log1p(spread)))
    out = [space.theta_of({nm: vals0[i] * f[i] for i, nm in enumerate(space.names)})
           for f in facs]
    return np.asarray(out).reshape(len(facs), space.n)
