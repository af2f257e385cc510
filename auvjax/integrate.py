"""Fixed-step RK4 integration of the model on ``lax.scan``.

The integrator knows nothing of vehicles: :func:`rk4_step` takes any ``f(y, u, *args)`` with the
inputs u at the start, middle and end of the step; :func:`imex_step` (ARK4(3)6L[2]SA) treats the
trailing part of the state implicitly, for the model the thrusters' stiff Ua and Omega
(``method="imex"`` of :func:`rollout` and :func:`simulate`; :mod:`auvjax.stepsize` picks the
step). The model meets it in :func:`step` and
:func:`rollout`, which take the state with optional trailing batch axes (batch-last), and in
:func:`simulate`, the checked entry point that raises :class:`SimulationError` instead of
returning a non-finite trajectory.

The run boundary: a :class:`PreparedRun` (initial state, stage inputs, output times, step), made
once by :func:`prepare_run` (a profile) or :func:`prepare_scenario`, is what :func:`simulate`,
sweeps, design by gradient and feature fits roll out; :func:`stage_voltages` is the one place
stage inputs are made, and :func:`status_message`/:func:`raise_for_status` the one decoding of
a :class:`Status`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from auvjax import attitude, dynamics
from auvjax import state as st
from auvjax.errors import UserError
from auvjax.fields import batched_field
from auvjax.inputs import InputError, VoltageProfile
from auvjax.timegrid import positive_seconds, time_grid
from auvjax.vehicle import Vehicle
from auvjax.vehicle_file import load_vehicle

if TYPE_CHECKING:
    from auvjax.scenarios import Scenario

__all__ = [
    "rk4_step",
    "imex_step",
    "rk4_rollout",
    "model_step",
    "RK4_B",
    "RK4_C",
    "step",
    "rollout",
    "stage_voltages",
    "host_stage_voltages",
    "host_stage_means",
    "PreparedRun",
    "prepare_run",
    "prepare_scenario",
    "status_message",
    "raise_for_status",
    "simulate",
    "Trajectory",
    "Status",
    "SimulationError",
    "time_grid",
    "THETA_LIMIT_DEG",
]

THETA_LIMIT_DEG = 89.0  # |theta| at which T (eq. 6) is declared singular and the run stops
OK, NON_FINITE, SINGULAR = 0, 1, 2
# |state element| beyond which a run has diverged (an unstable step): no state of this model
# comes near it (Omega ~ 1e3 rad/s, positions ~ 1e3 m), and a finite but absurd state would
# otherwise pass, its derived outputs (thrust, current: squares) overflowing to inf and NaN
DIVERGED = 1e12
_REASONS = {
    NON_FINITE: "state became non-finite (or diverged past 1e12)",
    SINGULAR: "pitch reached the Euler-angle singularity (|theta| >= {limit:g} deg)",
}


def rk4_step(f, y, dt, u0, uh, u1, *args):
    """One classic fourth-order Runge-Kutta step.

    Args:
        f: ``f(y, u, *args) -> dy/dt``.
        y: state at the start of the step.
        dt: step [s].
        u0, uh, u1: inputs at the start, middle and end of the step.
    """
    k1 = f(y, u0, *args)
    k2 = f(y + (0.5 * dt) * k1, uh, *args)
    k3 = f(y + (0.5 * dt) * k2, uh, *args)
    k4 = f(y + dt * k3, u1, *args)
    return y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


# ARK4(3)6L[2]SA (Kennedy & Carpenter 2003, Appl. Numer. Math. 44, table 5 and 6): a fourth-
# order additive Runge-Kutta pair, explicit (ERK) for the vehicle, an L-stable, stiffly accurate
# ESDIRK (diagonal 1/4) for the thruster states; both share c and b.
ARK_C = (0.0, 1.0 / 2.0, 83.0 / 250.0, 31.0 / 50.0, 17.0 / 20.0, 1.0)
ARK_B = (82889.0 / 524892.0, 0.0, 15625.0 / 83664.0, 69875.0 / 102672.0, -2260.0 / 8211.0, 0.25)
ARK_AE = (
    (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    (0.5, 0.0, 0.0, 0.0, 0.0, 0.0),
    (13861.0 / 62500.0, 6889.0 / 62500.0, 0.0, 0.0, 0.0, 0.0),
    (-116923316275.0 / 2393684061468.0, -2731218467317.0 / 15368042101831.0,
     9408046702089.0 / 11113171139209.0, 0.0, 0.0, 0.0),
    (-451086348788.0 / 2902428689909.0, -2682348792572.0 / 7519795681897.0,
     12662868775082.0 / 11960479115383.0, 3355817975965.0 / 11060851509271.0, 0.0, 0.0),
    (647845179188.0 / 3216320057751.0, 73281519250.0 / 8382639484533.0,
     552539513391.0 / 3454668386233.0, 3354512671639.0 / 8306763924573.0, 4040.0 / 17871.0, 0.0),
)
ARK_AI = (
    (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    (0.25, 0.25, 0.0, 0.0, 0.0, 0.0),
    (8611.0 / 62500.0, -1743.0 / 31250.0, 0.25, 0.0, 0.0, 0.0),
    (5012029.0 / 34652500.0, -654441.0 / 2922500.0, 174375.0 / 388108.0, 0.25, 0.0, 0.0),
    (15267082809.0 / 155376265600.0, -71443401.0 / 120774400.0, 730878875.0 / 902184768.0,
     2285395.0 / 8070912.0, 0.25, 0.0),
    ARK_B,
)


def _input_at(c, u0, uh, u1):
    """Input at the fraction c of a step, linear between its start, middle and end values (exact
    for a piecewise-linear profile whose breakpoints fall on them)."""
    lo = u0 + (2.0 * c) * (uh - u0)
    hi = uh + (2.0 * c - 1.0) * (u1 - uh)
    return jnp.where(c <= 0.5, lo, hi)


def imex_step(f, solve, y, dt, u0, uh, u1, *args, n_explicit: int, stage_loop: bool = True):
    """One step of ARK4(3)6L[2]SA, explicit in y[:n_explicit], implicit in the rest.

    The stage values of the explicit part come from the ERK's rows; those of the implicit part
    from z_i = y_imp + dt sum_(j<i) a^I_ij k_j + dt a^I_ii g(z_i), solved by ``solve``; the
    implicit rates enter as (z_i - base_i) / (dt a^I_ii) (no amplified Newton residual); the
    step's end is y + dt sum_j b_j k_j for both parts (b shared; for the implicit part, the
    stiffly accurate last stage).

    Args:
        f: ``f(y, u, *args) -> dy/dt`` (the whole state).
        solve: ``solve(y_explicit, base, hg, u, *args, z0) -> (dy/dt, z)``: the implicit part
            z of the stage, z = base + hg g(y_explicit, z) (hg = dt a^I_ii), and f there.
        y: state at the start of the step; dt: step; u0, uh, u1: inputs at its start, middle
            and end (inputs at the other stage times linear between them).
        n_explicit: how many leading elements of y are explicit.
        stage_loop: the six stages as a ``fori_loop`` (one copy of f and solve to compile) or
            unrolled.
    """
    E = n_explicit
    dtype = y.dtype
    C = jnp.asarray(ARK_C, dtype)
    AE = jnp.asarray(ARK_AE, dtype)
    AI = jnp.asarray(ARK_AI, dtype)
    ye, yi = y[:E], y[E:]
    bshape = y.shape[1:]

    def stage(i, carry):
        Ke, Ki, z_prev = carry
        ae = AE[i].reshape((6,) + (1,) * (y.ndim))
        ai = AI[i].reshape((6,) + (1,) * (y.ndim))
        ye_i = ye + dt * jnp.sum(ae * Ke, axis=0)
        base = yi + dt * jnp.sum(ai * Ki, axis=0)
        hg = dt * AI[i, i]
        u = _input_at(C[i], u0, uh, u1)
        k, z = solve(ye_i, base, hg, u, *args, z0=z_prev)  # stage 0: hg = 0, z = base
        k_imp = jnp.where(hg > 0, (z - base) / jnp.where(hg > 0, hg, 1.0), k[E:])
        return Ke.at[i].set(k[:E]), Ki.at[i].set(k_imp), z

    if not stage_loop:
        return _imex_unrolled(f, solve, y, dt, u0, uh, u1, args, E)
    init = (jnp.zeros((6, E) + bshape, dtype), jnp.zeros((6, y.shape[0] - E) + bshape, dtype), yi)
    Ke, Ki, _ = jax.lax.fori_loop(0, 6, stage, init)
    b = jnp.asarray(ARK_B, dtype).reshape((6,) + (1,) * y.ndim)
    return jnp.concatenate([ye + dt * jnp.sum(b * Ke, axis=0), yi + dt * jnp.sum(b * Ki, axis=0)])


def _imex_unrolled(f, solve, y, dt, u0, uh, u1, args, E):
    """:func:`imex_step` with its stages written out: the coefficients as Python numbers, zero
    terms skipped, no stage buffers (a batch's step costs a fraction of the looped form's)."""
    ye, yi = y[:E], y[E:]

    def combine(y0, rows, ks):
        terms = [a * k for a, k in zip(rows, ks, strict=False) if a != 0.0]
        return y0 + dt * sum(terms[1:], terms[0]) if terms else y0

    Ke, Ki, z = [], [], yi
    for i in range(6):
        c = ARK_C[i]
        u = u0 if c == 0.0 else uh if c == 0.5 else u1 if c == 1.0 else _input_at(c, u0, uh, u1)
        ye_i = combine(ye, ARK_AE[i], Ke)
        base = combine(yi, ARK_AI[i], Ki)
        if i == 0:
            k = f(y, u, *args)
            k_imp = k[E:]
        else:
            hg = dt * ARK_AI[i][i]
            k, z = solve(ye_i, base, hg, u, *args, z0=z)
            k_imp = (z - base) / hg
        Ke.append(k[:E])
        Ki.append(k_imp)
    return jnp.concatenate([combine(ye, ARK_B, Ke), combine(yi, ARK_B, Ki)])


def _model(x, volts, c):
    return dynamics.derivative(x, c, volts)


NEWTON_ITERATIONS = 2  # 3 changes no position by more than 1e-12 m on the seed's runs


def _thrusters(x_vehicle, base, hg, volts, c, z0):
    ev, z = dynamics.implicit_stage(x_vehicle, base, hg, volts, c, z0, NEWTON_ITERATIONS)
    return ev.xdot, z


def model_step(method: str = "rk4", stage_loop: bool = True):
    """The model's step as ``step(x, dt, v0, vh, v1, c)``, c = ``dynamics.coefficients``:
    ``rk4`` (:func:`rk4_step`) or ``imex`` (:func:`imex_step` with the thrusters implicit);
    stages looped or unrolled."""
    if method == "rk4":
        rk4 = _rk4_stage_loop if stage_loop else rk4_step
        return lambda x, dt, v0, vh, v1, c: rk4(_model, x, dt, v0, vh, v1, c)
    if method == "imex":
        return lambda x, dt, v0, vh, v1, c: imex_step(
            _model, _thrusters, x, dt, v0, vh, v1, c, n_explicit=st.BODY, stage_loop=stage_loop)
    raise ValueError(f"method must be 'rk4' or 'imex', got {method!r}")


def _coefficient_step(x, dt, v0, vh, v1, c):
    return rk4_step(_model, x, dt, v0, vh, v1, c)


@jax.jit
def step(vehicle: Vehicle, x: jax.Array, dt, v0, vh, v1) -> jax.Array:
    """One jit-compiled RK4 step of the model.

    Args:
        vehicle: parameters (unbatched, or batch-last with the state).
        x: state (12 + 2n,) or (12 + 2n, B).
        dt: step [s].
        v0, vh, v1: voltages (n,) or (n, B) at the start, middle and end of the step [V].

    ``jax.vmap`` over x and the vehicle (``in_axes`` pytree) gives the same as a loop.
    """
    return _coefficient_step(x, dt, v0, vh, v1, dynamics.coefficients(vehicle))


class Status(NamedTuple):
    """Outcome of a rollout, per run (batch-shaped for a batch)."""

    code: jax.Array  # 0 ok, 1 non-finite, 2 Euler singularity
    step: jax.Array  # RK4 step index (1-based) after which the failure was detected; -1 if ok


class Trajectory(NamedTuple):
    """A simulated run at its output times.

    Attributes:
        t: output times [s], shape (T,).
        x: states, shape (T, 12 + 2n) (time-major).
        volts: thruster voltages at the output times [V], shape (T, n).
    """

    t: jax.Array
    x: jax.Array
    volts: jax.Array


class SimulationError(UserError):
    """A run that diverged or reached the Euler singularity, with the time it happened."""

    exit_code = 1

    def __init__(self, message: str, time: float, code: int):
        super().__init__(message)
        self.time = time
        self.code = code


def status_message(code: int, theta_limit_deg: float = THETA_LIMIT_DEG) -> str:
    """Why a run stopped, from its :class:`Status` code ("" for ``OK``): the words that
    :func:`simulate`'s error, the stand's and a sweep file's ``reason`` cell use."""
    if code == OK:
        return ""
    return _REASONS[code].format(limit=theta_limit_deg)


def raise_for_status(status: Status, dt, theta_limit_deg: float = THETA_LIMIT_DEG,
                     what: str = "simulation") -> None:
    """Raise :class:`SimulationError` (``"<what> stopped: <reason> at t = T s"``, T the failing
    step times dt) for an unbatched run that did not finish; nothing for one that did."""
    code = int(status.code)
    if code != OK:
        t_fail = int(status.step) * dt
        msg = status_message(code, theta_limit_deg)
        raise SimulationError(f"{what} stopped: {msg} at t = {t_fail:.6g} s", t_fail, code)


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


def _rk4_stage_loop(f, y, dt, u0, uh, u1, *args):
    """:func:`rk4_step` with its four stages as a loop: the same method, one copy of ``f``.

    y_(j) = y + c_j dt k_(j-1), k_j = f(y_(j), u_j), y_next = y + dt sum_j b_j k_j; only the
    order of the final sum differs from :func:`rk4_step` (rounding level). The compiled program
    holds one copy of the model instead of four, which is most of what XLA compiles once
    derivatives carry tangents or cotangents through it (a fit's Jacobian: 25.9 s -> 4.1 s).
    """
    C = jnp.asarray(RK4_C, y.dtype)
    Bw = jnp.asarray(RK4_B, y.dtype)
    us = jnp.stack(jnp.broadcast_arrays(u0, uh, uh, u1))

    def stage(j, acc_k):
        acc, k_prev = acc_k
        k_j = f(y + (C[j] * dt) * k_prev, us[j], *args)
        return acc + Bw[j] * k_j, k_j

    zero = jnp.zeros_like(y)
    acc, _ = jax.lax.fori_loop(0, 4, stage, (zero, zero))
    return y + dt * acc


def rk4_rollout(
    f,
    args,
    x0: jax.Array,
    u_full: jax.Array,
    u_half: jax.Array,
    dt,
    steps_per_output: int,
    *,
    theta_index: int | None = None,
    theta_limit_deg: float = THETA_LIMIT_DEG,
    checkpoint: bool | str = True,
    stage_loop: bool | None = None,
    method: str = "rk4",
    solve=None,
    n_explicit: int | None = None,
    observe=None,
    project=None,
):
    """Fixed-step RK4 of dx/dt = f(x, u, *args) over N = len(u_half) steps, every k-th state kept.

    With ``method="imex"`` the step is :func:`imex_step` instead (``solve`` and ``n_explicit``
    as it takes them): the same inputs, the same outputs.

    Generic (it knows nothing of vehicles) and traceable: no host checks, differentiable in
    every argument. After a step whose state is non-finite (or, with ``theta_index``, whose
    |x[theta_index]| reaches the Euler limit) the state is frozen at its last good value and
    the returned :class:`Status` records the step.

    Args:
        f: ``f(x, u, *args) -> dx/dt``, shape-polymorphic over trailing batch axes.
        args: constant arguments of f (e.g. coefficients derived outside the loop).
        x0: initial state (S, *batch).
        u_full: inputs at t_i, (N + 1, n_u, ...); u_half: at t_i + dt/2, (N, n_u, ...).
        dt: step [s].
        steps_per_output: k; N must be a multiple of k.
        theta_index: index of the pitch angle in x, or None for no singularity check.
        theta_limit_deg: |theta| that counts as the Euler singularity.
        checkpoint: True (or ``"step"``) wraps each step in ``jax.checkpoint``: reverse mode
            then stores the carry (state, ~150 bytes) of every step and recomputes each step's
            intermediates. ``"output"`` also checkpoints each output interval, so reverse mode
            stores only one carry per output (memory grows with the saved outputs, not the
            steps) for one more forward pass. No effect on a forward run or forward-mode
            derivatives. False stores every
            intermediate and, with XLA's loop folding on (``auvjax.xla``), takes minutes to
            compile.
        stage_loop: RK4's four stages as a loop (one copy of f to compile) rather than
            unrolled (:func:`rk4_step`); the same method. Default: looped for a single run
            (compiles in a fraction of the time, as fast with XLA's loop folding), unrolled for
            a batch (faster per variant-step). For reverse-mode gradients of a single run pass
            False (a cheaper gradient for a longer compile). Forward-mode Jacobians
            (``jax.jacfwd``) compile much faster looped. The measurements:
            ``benchmarks/README.md``, "Numbers behind the code's choices".
        observe: None, or ``(acc0, fn)`` to fold the states instead of keeping them: at every
            output ``acc, y = fn(acc, x)``, in order (x0 is not passed; start acc0 from it).
        project: None, or ``project(x, *args) -> x`` applied to every step's result: a change
            of coordinates to the same point (the MRP chart's shadow switch,
            :func:`auvjax.attitude.canonical`), never a change of the solution.

    Returns:
        (xs, status): xs of shape (N / k + 1, S, *batch), including x0; with ``observe``,
        ((acc, ys), status): the last acc and the ys of every output (N / k, ...).
    """
    n_steps = u_half.shape[0]
    k = int(steps_per_output)
    if u_full.shape[0] != n_steps + 1 or u_full.shape[1:] != u_half.shape[1:]:
        raise ValueError(f"inputs at the steps' starts have shape {u_full.shape}, at their "
                         f"middles {u_half.shape}: expected (N + 1, ...) and (N, ...), the same "
                         "trailing shape")
    if n_steps % k:
        raise ValueError(f"{n_steps} steps is not a multiple of steps_per_output = {k}")
    if checkpoint not in (True, False, "step", "output"):
        raise ValueError(f"checkpoint must be True, False, 'step' or 'output', got {checkpoint!r}")
    if stage_loop is None:
        stage_loop = x0.ndim == 1
    rk4 = _stepper(method, stage_loop, solve, n_explicit)
    one = _guarded_step(rk4, f, args, dt, theta_index, math.radians(theta_limit_deg), project)
    return _scan_outputs(one, x0, u_full, u_half, k, checkpoint, observe)


def _scan_outputs(one, x0, u_full, u_half, k: int, checkpoint, observe=None):
    """:func:`rk4_rollout`'s loops: k steps ``one`` (checkpointed as asked) per output, each
    output's state kept or (``observe``) folded."""
    n_steps = u_half.shape[0]
    batch = x0.shape[1:]
    if checkpoint:
        one = jax.checkpoint(one)

    def output(carry, u):
        carry, _ = jax.lax.scan(one, carry, u)
        return carry, carry[0]

    if observe is not None:
        fold = observe[1]

        def output(carry, u):  # noqa: F811  the folding form of the loop above
            inner, acc = carry
            inner, _ = jax.lax.scan(one, inner, u)
            acc, y = fold(acc, inner[0])
            return (inner, acc), y

    if checkpoint == "output":
        output = jax.checkpoint(output)

    shape_u = lambda a: a.reshape((n_steps // k, k, *a.shape[1:]))
    us = (shape_u(u_full[:-1]), shape_u(u_half), shape_u(u_full[1:]))
    init = (
        x0,
        jnp.zeros(batch, jnp.int32),
        jnp.full(batch, -1, jnp.int32),
        jnp.zeros((), jnp.int32),
    )
    if observe is not None:
        ((_, code, fail_step, _), acc), ys = jax.lax.scan(output, (init, observe[0]), us)
        return (acc, ys), Status(code, fail_step)
    (_, code, fail_step, _), xs = jax.lax.scan(output, init, us)
    return jnp.concatenate([x0[None], xs], axis=0), Status(code, fail_step)


def _stepper(method: str, stage_loop: bool, solve, n_explicit):
    """The step ``step(f, x, dt, u0, uh, u1, *args)`` of :func:`rk4_rollout`'s ``method``."""
    if method == "rk4":
        return _rk4_stage_loop if stage_loop else rk4_step
    if method == "imex":
        if solve is None or n_explicit is None:
            raise ValueError("method 'imex' needs solve and n_explicit")
        return lambda f, x, dt, u0, uh, u1, *a: imex_step(
            f, solve, x, dt, u0, uh, u1, *a, n_explicit=n_explicit, stage_loop=stage_loop)
    raise ValueError(f"method must be 'rk4' or 'imex', got {method!r}")


def _guarded_step(rk4, f, args, dt, theta_index: int | None, limit: float, project=None):
    """The scan body of :func:`rk4_rollout`: one step on the carry (x, code, fail_step, i),
    the state frozen at its last good value once the run fails (non-finite, or |theta| >=
    limit [rad] with a ``theta_index``), and the step recorded."""

    def one(carry, u):
        x, code, fail_step, i = carry
        x_new = rk4(f, x, dt, *u, *args)
        if project is not None:
            x_new = project(x_new, *args)
        new_code = jnp.where(jnp.all(jnp.abs(x_new) < DIVERGED, axis=0), OK, NON_FINITE)
        if theta_index is not None:
            singular = jnp.abs(x_new[theta_index]) >= limit
            new_code = jnp.where((new_code == OK) & singular, SINGULAR, new_code)
        fresh = (code == OK) & (new_code != OK)
        code = jnp.where(code == OK, new_code, code)
        fail_step = jnp.where(fresh, i + 1, fail_step)
        x = jnp.where((code == OK)[None], x_new, x)
        return (x, code, fail_step, i + 1), None

    return one


def rollout(
    vehicle: Vehicle,
    x0: jax.Array,
    v_full: jax.Array,
    v_half: jax.Array,
    dt,
    steps_per_output: int,
    theta_limit_deg: float = THETA_LIMIT_DEG,
    checkpoint: bool | str = True,
    stage_loop: bool | None = None,
    method: str = "rk4",
    observe=None,
):
    """Integrate the vehicle model over N = len(v_half) RK4 steps, every k-th state kept.

    Traceable and differentiable (no host checks): the building block of :func:`simulate`,
    identification and sweeps (:func:`rk4_rollout` with the model and the Euler check).

    Args:
        vehicle: parameters, unbatched or batch-last.
        x0: initial state (12 + 2n, *batch).
        v_full: voltages at t_i, (N + 1, n) or (N + 1, n, *batch).
        v_half: voltages at t_i + dt/2, (N, n) or (N, n, *batch).
        dt: step [s].
        steps_per_output: k; N must be a multiple of k.
        theta_limit_deg, checkpoint, stage_loop, observe: see :func:`rk4_rollout`.
        method: ``"rk4"`` (classic RK4, the seed's) or ``"imex"`` (ARK4(3)6L[2]SA, explicit in
            the vehicle's 12 states and implicit in the thrusters' Ua, Omega: stable at steps
            where RK4 is not; :func:`imex_step`).

    Returns:
        (xs, status): xs of shape (N / k + 1, 12 + 2n, *batch) including x0.
    """
    euler = vehicle.attitude == attitude.EULER
    v_full, v_half = jnp.asarray(v_full, x0.dtype), jnp.asarray(v_half, x0.dtype)
    return rk4_rollout(
        _model, (dynamics.coefficients(vehicle),), x0, v_full, v_half, dt, steps_per_output,
        theta_index=st.ANGLES.start + 1 if euler else None, theta_limit_deg=theta_limit_deg,
        checkpoint=checkpoint, stage_loop=stage_loop, method=method, solve=_thrusters,
        n_explicit=st.BODY, observe=observe, project=None if euler else _canonical,
    )


def _canonical(x, c):
    """The state with its angle slots in the chart's canonical set (MRP: the shadow switch)."""
    return x.at[st.ANGLES].set(attitude.canonical(c.attitude, x[st.ANGLES]))


@partial(jax.jit, static_argnames=("steps_per_output", "theta_limit_deg", "method"))
def _simulate_jit(vehicle, x0, v_full, v_half, dt, steps_per_output, theta_limit_deg,
                  method="rk4"):
    return rollout(vehicle, x0, v_full, v_half, dt, steps_per_output, theta_limit_deg,
                   method=method)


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


def prepare_run(
    vehicle: Vehicle,
    inputs: VoltageProfile,
    duration: float,
    dt: float = 1e-3,
    output_dt: float | None = None,
    x0=None,
    theta_limit_deg: float = THETA_LIMIT_DEG,
    method: str = "rk4",
) -> PreparedRun:
    """The checked :class:`PreparedRun` of a manoeuvre (:func:`simulate`'s arguments); the
    stage inputs from :func:`host_stage_voltages`.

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
    if method not in ("rk4", "imex"):
        raise InputError(f"method must be 'rk4' or 'imex', got {method!r}")
    t_out = jnp.arange(n_out + 1, dtype=dtype) * (k * dt)
    return PreparedRun(x0, v_full, v_half, t_out, dt, k, n_out, method, float(theta_limit_deg))


def simulate(
    vehicle: Vehicle,
    inputs: VoltageProfile,
    duration: float,
    dt: float = 1e-3,
    output_dt: float | None = None,
    x0=None,
    theta_limit_deg: float = THETA_LIMIT_DEG,
    method: str = "rk4",
) -> Trajectory:
    """Simulate a manoeuvre with fixed-step RK4 (jit-compiled; reused across calls).

    Args:
        vehicle: an unbatched vehicle (or a vehicle file or builtin name); its dtype (float64
            or float32) sets the run's.
        inputs: per-thruster voltages (:class:`VoltageProfile`).
        duration: run length [s]; dt: RK4 step [s]; output_dt: interval of the returned
            states (default dt), a whole multiple of dt.
        x0: initial state (12 + 2n,), default the rest state.
        theta_limit_deg: |theta| treated as the Euler-angle singularity.
        method: ``rk4`` or ``imex`` (:func:`rollout`); :func:`auvjax.stepsize.choose_step`
            finds the step for an accuracy target.

    Returns:
        The :class:`Trajectory` at t = 0, output_dt, ..., duration.

    Raises:
        InputError: inputs that do not fit the vehicle or the time grid.
        SimulationError: the state became non-finite or reached the singularity; the error
            carries the time.
    """
    vehicle = as_vehicle(vehicle)
    run = prepare_run(vehicle, inputs, duration, dt, output_dt, x0, theta_limit_deg, method)
    dtype = run.t_out.dtype
    xs, status = _simulate_jit(vehicle, run.x0, run.v_full, run.v_half,
                               jnp.asarray(run.dt, dtype), run.k, run.theta_limit_deg, method)
    raise_for_status(status, run.dt, theta_limit_deg)
    return Trajectory(run.t_out, xs, run.volts_out)
