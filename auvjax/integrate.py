"""The vehicle model on the integrator: its step, its rollout and the checked :func:`simulate`.

The integrator itself knows nothing of vehicles (:mod:`auvjax.solvers`: the tableaux and the
one step; :mod:`auvjax.rollouts`: the time loop and its :class:`Status`; :mod:`auvjax.runs`:
a run's stage inputs and :class:`PreparedRun`). Here the model meets it: :func:`model_step`
and :func:`step`, :func:`rollout`, which take the state with optional trailing batch axes
(batch-last), and :func:`simulate`, the checked entry point that raises
:class:`SimulationError` instead of returning a non-finite trajectory. A run's ``method`` is
``rk4`` (classic RK4, the seed's) or ``imex`` (ARK4(3)6L[2]SA, explicit in the vehicle's 12
states and implicit in the thrusters' stiff Ua and Omega; :mod:`auvjax.stepsize` picks the
step).

"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from auvjax import attitude, dynamics
from auvjax import state as st
from auvjax.inputs import VoltageProfile
from auvjax.rollouts import (
    THETA_LIMIT_DEG,
    fixed_step_rollout,
    raise_for_status,
)
from auvjax.runs import (
    as_vehicle,
    prepare_run,
)
from auvjax.solvers import METHODS, Implicit, rk_step
from auvjax.vehicle import Vehicle

__all__ = [
    "model_step",
    "step",
    "rollout",
    "simulate",
    "Trajectory",
    "NEWTON_ITERATIONS",
]

NEWTON_ITERATIONS = 2  # 3 changes no position by more than 1e-12 m on the seed's runs


def _model(x, volts, c):
    return dynamics.derivative(x, c, volts)


# The thrusters' Ua, Omega as the IMEX method's implicit part (after the vehicle's 12 states).
_THRUSTERS = Implicit(lambda x_vehicle, volts, c: dynamics.thruster_rates(x_vehicle, c, volts),
                      st.BODY, NEWTON_ITERATIONS)


def _method(method: str) -> dict:
    """The step's keywords (tableau and implicit part) of a run's ``method`` name."""
    if method not in METHODS:
        raise ValueError(f"method must be 'rk4' or 'imex', got {method!r}")
    tableau = METHODS[method]
    return {"tableau": tableau, "implicit": None if tableau.a_implicit is None else _THRUSTERS}


def model_step(method: str = "rk4", stage_loop: bool = True):
    """The model's step as ``step(x, dt, v0, vh, v1, c)``, c = ``dynamics.coefficients``:
    ``rk4`` or ``imex`` (the thrusters implicit); stages looped or unrolled
    (:func:`auvjax.solvers.rk_step`)."""
    kw = _method(method)
    return lambda x, dt, v0, vh, v1, c: rk_step(_model, x, dt, v0, vh, v1, c, stage_loop=stage_loop,
                                                **kw)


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
    return rk_step(_model, x, dt, v0, vh, v1, dynamics.coefficients(vehicle))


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



def rollout(vehicle: Vehicle, x0: jax.Array, v_full: jax.Array, v_half: jax.Array, dt,
            steps_per_output: int, theta_limit_deg: float = THETA_LIMIT_DEG,
            checkpoint: bool | str = True, stage_loop: bool | None = None, method: str = "rk4",
            observe=None):
    """Integrate the vehicle model over N = len(v_half) steps, every k-th state kept.

    Traceable and differentiable (no host checks): the building block of :func:`simulate`,
    identification and sweeps (:func:`auvjax.rollouts.fixed_step_rollout` with the model and
    the Euler check).

    Args:
        vehicle: parameters, unbatched or batch-last.
        x0: initial state (12 + 2n, *batch).
        v_full: voltages at t_i, (N + 1, n) or (N + 1, n, *batch).
        v_half: voltages at t_i + dt/2, (N, n) or (N, n, *batch).
        dt: step [s].
        steps_per_output: k; N must be a multiple of k.
        theta_limit_deg, checkpoint, stage_loop, observe: see
            :func:`auvjax.rollouts.fixed_step_rollout`.
        method: ``"rk4"`` (classic RK4, the seed's) or ``"imex"`` (ARK4(3)6L[2]SA, explicit in
            the vehicle's 12 states and implicit in the thrusters' Ua, Omega: stable at steps
            where RK4 is not).

    Returns:
        (xs, status): xs of shape (N / k + 1, 12 + 2n, *batch) including x0.
    """
    euler = vehicle.attitude == attitude.EULER
    v_full, v_half = jnp.asarray(v_full, x0.dtype), jnp.asarray(v_half, x0.dtype)
    return fixed_step_rollout(
        _model, (dynamics.coefficients(vehicle),), x0, v_full, v_half, dt, steps_per_output,
        theta_index=st.ANGLES.start + 1 if euler else None, theta_limit_deg=theta_limit_deg,
        checkpoint=checkpoint, stage_loop=stage_loop, observe=observe,
        project=None if euler else _canonical, **_method(method),
    )


def _canonical(x, c):
    """The state with its angle slots in the chart's canonical set (MRP: the shadow switch)."""
    return x.at[st.ANGLES].set(attitude.canonical(c.attitude, x[st.ANGLES]))


@partial(jax.jit, static_argnames=("steps_per_output", "theta_limit_deg", "method"))
def _simulate_jit(vehicle, x0, v_full, v_half, dt, steps_per_output, theta_limit_deg,
                  method="rk4"):
    return rollout(vehicle, x0, v_full, v_half, dt, steps_per_output, theta_limit_deg,
                   method=method)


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
    """Simulate a manoeuvre with a fixed step, RK4 or IMEX (jit-compiled; reused across calls).

    Args:
        vehicle: an unbatched vehicle (or a vehicle file or builtin name); its dtype (float64
            or float32) sets the run's.
        inputs: per-thruster voltages (:class:`VoltageProfile`).
        duration: run length [s]; dt: the step [s]; output_dt: interval of the returned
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
