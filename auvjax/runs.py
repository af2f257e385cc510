"""A run's inputs, made once before it: the stage inputs and the checked :class:`PreparedRun`.

A rollout reads its inputs at every step's start and middle (:func:`stage_voltages`, the one
place stage inputs are made; :func:`host_stage_voltages` in numpy for inputs known before the
run, :func:`host_stage_means` for held commands). A :class:`PreparedRun` (initial state, stage
inputs, output times, step), made once by :func:`prepare_run` (a profile) or
:func:`prepare_scenario`, is what :func:`auvjax.integrate.simulate`, sweeps, design by gradient
and feature fits roll out.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from auvjax import attitude
from auvjax import state as st
from auvjax.fields import batched_field
from auvjax.inputs import InputError, VoltageProfile
from auvjax.rollouts import THETA_LIMIT_DEG
from auvjax.solvers import METHODS
from auvjax.timegrid import positive_seconds, time_grid
from auvjax.vehicle import Vehicle
from auvjax.vehicle_file import load_vehicle

if TYPE_CHECKING:
    from auvjax.scenarios import Scenario

__all__ = [
    "stage_voltages",
    "host_stage_voltages",
    "host_stage_means",
    "PreparedRun",
    "as_vehicle",
    "prepare_run",
    "prepare_scenario",
]


def stage_voltages(inputs, dt, n_steps: int, t0=0.0):
    """Inputs at every step's start and middle: (at t0 + i dt for i = 0..N, at t0 + (i + 1/2) dt
    for i < N), the stage inputs of every rollout (vehicle, stand, fits, sweeps).

    ``inputs``: anything with ``.at(t)`` (a :class:`VoltageProfile`, the stand's
    ``BenchInputs``); the times are in the dtype of its ``times`` where it has them (else the
    default float). Shapes (N + 1, n) and (N, n). Computed once outside the time loop.

    One rule for where it runs: inputs known before the run (a scenario, a log, a sweep's
    profile) go through :func:`host_stage_voltages`, this function in numpy, so that no
    program depends on a profile's breakpoints; inputs that are themselves traced (planned
    knots, a stand's inputs inside its compiled run) call it under the trace, in jnp. The two
    agree to rounding (``tests/test_integrate.py``).
    """
    if not isinstance(dt, jax.core.Tracer):  # a known step is checked (a traced one cannot be)
        positive_seconds("dt", dt)
    if not (isinstance(n_steps, int | np.integer) and n_steps >= 1):
        raise InputError(f"n_steps must be a whole number >= 1, got {n_steps!r}")
    xp = np if isinstance(inputs, _HostProfile) else jnp
    i = xp.arange(n_steps + 1, dtype=getattr(getattr(inputs, "times", None), "dtype", None))
    return inputs.at(t0 + i * dt), inputs.at(t0 + (i[:-1] + 0.5) * dt)


class _HostProfile(NamedTuple):
    """A profile's samples in float64 numpy (times (K,), the columns ``at`` interpolates
    (K, C)), with ``at`` in numpy."""

    times: np.ndarray
    table: np.ndarray

    def at(self, t):
        if not self.table.shape[1]:
            return np.zeros((t.size, 0))
        cols = [np.interp(t, self.times, self.table[:, k]) for k in range(self.table.shape[1])]
        return np.stack(cols, -1)


def host_stage_voltages(inputs, dt: float, n_steps: int, dtype, t0: float = 0.0):
    """:func:`stage_voltages` of concrete inputs in numpy (float64, then cast to ``dtype``).

    ``inputs``: a :class:`VoltageProfile` or anything with ``times`` and ``table()`` (the
    samples of the columns its ``at`` returns, e.g. the stand's ``BenchInputs``)."""
    host = _HostProfile(np.asarray(inputs.times, np.float64),
                        np.asarray(inputs.table(), np.float64))
    v_full, v_half = stage_voltages(host, float(dt), n_steps, float(t0))
    return jnp.asarray(v_full, dtype), jnp.asarray(v_half, dtype)


def host_stage_means(inputs, dt: float, n_steps: int, dtype, t0: float = 0.0):
    """Stage inputs that carry each step's exact impulse: for inputs that jump (commands held
    until the next message), the means of the (piecewise-linear) profile over windows instead
    of its values at points.

    RK4 weighs its start, middle and end inputs by 1/6, 4/6, 1/6: with the start (and end)
    input the mean over [t_i - dt/6, t_i + dt/6] and the middle one the mean over
    [t_i + dt/6, t_i + 5 dt/6], the weights times the window widths tile time, so a step's
    input impulse is the profile's own integral wherever a command switches, and the error a
    switch makes is second order in dt instead of first (point values move the switch to the
    nearest half step). For a profile linear across a window the mean is the point value, so
    between switches nothing changes. Shapes as :func:`host_stage_voltages`.
    """
    times = np.asarray(inputs.times, np.float64)
    table = np.asarray(inputs.table(), np.float64)
    if times.size == 1:  # a constant profile
        return host_stage_voltages(inputs, dt, n_steps, dtype, t0)
    # The running integral F at the breakpoints (trapezoids); held before and after the ends.
    seg = 0.5 * (table[1:] + table[:-1]) * np.diff(times)[:, None]
    F_knots = np.concatenate([np.zeros((1, table.shape[1])), np.cumsum(seg, axis=0)])

    def F(t):
        t = np.asarray(t, np.float64)
        tc = np.clip(t, times[0], times[-1])
        j = np.clip(np.searchsorted(times, tc, side="right") - 1, 0, times.size - 2)
        u_t = np.stack([np.interp(tc, times, table[:, k]) for k in range(table.shape[1])], -1)
        inner = F_knots[j] + 0.5 * (tc - times[j])[:, None] * (table[j] + u_t)
        before = np.minimum(t - times[0], 0.0)[:, None] * table[0]
        after = np.maximum(t - times[-1], 0.0)[:, None] * table[-1]
        return inner + before + after

    def mean(a, b):
        return (F(b) - F(a)) / (b - a)[:, None]

    i = np.arange(n_steps + 1, dtype=np.float64)
    t_i = t0 + i * dt
    v_full = mean(t_i - dt / 6.0, t_i + dt / 6.0)
    v_half = mean(t_i[:-1] + dt / 6.0, t_i[:-1] + 5.0 * dt / 6.0)
    return jnp.asarray(v_full, dtype), jnp.asarray(v_half, dtype)


# The classic RK4 tableau: stage times c_j (fractions of dt) and weights b_j.
RK4_C = (0.0, 0.5, 0.5, 1.0)
RK4_B = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)


@dataclass(frozen=True)
class PreparedRun:
    """One run's inputs, made once and checked (:func:`prepare_run`, :func:`prepare_scenario`):
    all that a rollout of it needs besides the vehicle.

    Attributes:
        x0: initial state (12 + 2n,), in the run's dtype.
        v_full, v_half: the stage inputs, voltages at every step's start (N + 1, n) and middle
            (N, n) (:func:`stage_voltages`).
        t_out: output times (n_out + 1,) [s], 0 to the duration.
        dt: the step [s], as given; k: steps per output; n_out: outputs after t = 0.
        method: ``rk4`` or ``imex``; theta_limit_deg: |theta| that stops the run.
    """

    x0: jax.Array
    v_full: jax.Array
    v_half: jax.Array
    t_out: jax.Array
    dt: float
    k: int
    n_out: int
    method: str
    theta_limit_deg: float

    @property
    def n_steps(self) -> int:
        return self.k * self.n_out

    @property
    def volts_out(self) -> jax.Array:
        """The voltages at the output times, (n_out + 1, n)."""
        return self.v_full[:: self.k]


def as_vehicle(vehicle) -> Vehicle:
    """A :class:`Vehicle` as it is, or the vehicle file or builtin name (``"auviking"``) loaded.

    Raises:
        InputError: anything else, saying what is expected.
        VehicleError: a file or name that does not load.
    """
    if isinstance(vehicle, str | os.PathLike):
        return load_vehicle(vehicle)
    if not isinstance(vehicle, Vehicle):
        raise InputError(f"vehicle: expected a Vehicle (auvjax.load_vehicle), a vehicle file or a "
                         f"builtin name such as 'auviking', got {type(vehicle).__name__}")
    return vehicle


def prepare_run(vehicle: Vehicle, inputs: VoltageProfile, duration: float, dt: float = 1e-3,
                output_dt: float | None = None, x0=None,
                theta_limit_deg: float = THETA_LIMIT_DEG, method: str = "rk4") -> PreparedRun:
    """The checked :class:`PreparedRun` of a manoeuvre: simulate's checking half, so
    :func:`auvjax.integrate.simulate`'s parameters; the stage inputs from
    :func:`host_stage_voltages`.

    Raises:
        InputError: a time grid, inputs, initial state or method that do not fit.
    """
    k, n_out = time_grid(duration, dt, output_dt)
    duration, dt = positive_seconds("duration", duration), positive_seconds("dt", dt)
    vehicle = as_vehicle(vehicle)
    batched = batched_field(vehicle)
    if batched is not None:
        raise InputError(f"simulate takes an unbatched vehicle ({batched} has batch axes); for "
                         "a batch of variants use auvjax.sweep, or rollout with a batch-last "
                         "state")
    n = vehicle.n_thrusters
    if not isinstance(inputs, VoltageProfile):
        raise InputError(f"inputs must be a VoltageProfile, got {type(inputs).__name__}")
    if inputs.n_thrusters != n:
        raise InputError(f"inputs give {inputs.n_thrusters} voltages, vehicle has {n} thrusters")
    dtype = jnp.asarray(vehicle.rho).dtype
    x0 = _checked_initial_state(x0, n, dtype, theta_limit_deg, vehicle.attitude)
    return _prepared(inputs, x0, dt, k, n_out, method, theta_limit_deg, dtype)


def prepare_scenario(vehicle: Vehicle, scenario: Scenario,
                     theta_limit_deg: float = THETA_LIMIT_DEG, method: str = "rk4") -> PreparedRun:
    """The :class:`PreparedRun` of a scenario (its profile, initial state and times) for this
    vehicle, as :func:`prepare_run`.

    Raises:
        ScenarioError, InputError: a scenario that does not fit the vehicle or its time grid.
    """
    scenario.check(vehicle)
    k, n_out = time_grid(scenario.duration, scenario.dt, scenario.output_dt)
    dtype = jnp.asarray(vehicle.rho).dtype
    x0 = scenario.initial_state(vehicle, dtype)
    prof = scenario.profile(vehicle)
    return _prepared(prof, x0, scenario.dt, k, n_out, method, theta_limit_deg, dtype)


def _checked_initial_state(x0, n: int, dtype, theta_limit_deg: float,
                           chart: str = attitude.EULER) -> jax.Array:
    """x0 (default the rest state) in dtype, after checking its shape, values and pitch (the
    Euler chart's singularity; the MRP chart has none)."""
    if x0 is None:
        x0 = st.zeros(n, dtype)
    x0 = jnp.asarray(x0, dtype)
    if x0.shape != (st.size(n),):
        raise InputError(f"initial state has shape {x0.shape}, expected ({st.size(n)},)")
    if not np.all(np.isfinite(np.asarray(x0))):
        raise InputError("initial state is not finite")
    if chart == attitude.EULER and abs(float(x0[st.ANGLES][1])) >= math.radians(theta_limit_deg):
        raise InputError(f"initial pitch is at or beyond the {theta_limit_deg:g} deg limit")
    return x0


def _prepared(inputs, x0, dt, k, n_out, method, theta_limit_deg, dtype) -> PreparedRun:
    v_full, v_half = host_stage_voltages(inputs, dt, k * n_out, dtype)
    if method not in METHODS:
        raise InputError(f"method must be 'rk4' or 'imex', got {method!r}")
    t_out = jnp.arange(n_out + 1, dtype=dtype) * (k * dt)
    return PreparedRun(x0, v_full, v_half, t_out, dt, k, n_out, method, float(theta_limit_deg))


