"""Thruster test stand: the vehicle held still, each thruster on the bench in an imposed inflow.

A bench or towing-carriage test (``formats.md``, log mode ``bench``): the thrusters under test
run at their voltages V_k(t) while the water meets them at U_k(t) along their axes (0 on a
static stand, the carriage speed in a towing tank). The vehicle does not move, so each
thruster is a two-state system of its own (model.md "Thruster"; seed eqs. 18, 30-34):

    Omegadot = -K1 Omega + K2 V - Kh tau_L,            tau_L = 0.7 R F_p     (eqs. 18, 30)
    Uadot    = (T - K4 (Ua - U)|Ua - U|) / K3,          K3 = rho A L gamma, K4 = rho A dbeta

with (T, F_p) from the four-quadrant map, exactly as inside the vehicle model
(:func:`auvjax.thruster.thruster_derivative`), integrated by the same fixed-step RK4
(:func:`auvjax.rollouts.fixed_step_rollout`) on ``lax.scan``.

Layouts, for the m thrusters on the bench (``thrusters``: 0-based indices into the vehicle's
thrusters, in the order given):

- state z = [Ua_1, Omega_1, ..., Ua_m, Omega_m], shape (2m, *batch) (the same interleaving as
  the thruster block of :mod:`auvjax.state`);
- inputs u = [V_1, ..., V_m, U_1, ..., U_m], shape (2m, *batch) [V, m/s], linear between the
  logged samples and held beyond the ends (like :class:`auvjax.inputs.VoltageProfile`).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from auvjax import postprocess
from auvjax import thruster as thr
from auvjax.inputs import InputError
from auvjax.rollouts import fixed_step_rollout, raise_for_status
from auvjax.runs import stage_voltages
from auvjax.timegrid import time_grid
from auvjax.vehicle import Vehicle

__all__ = [
    "BenchInputs",
    "BenchTrajectory",
    "bench_coefficients",
    "bench_derivative",
    "bench_rollout",
    "simulate_bench",
    "bench_outputs",
    "check_thrusters",
]


class BenchInputs(NamedTuple):
    """Voltages and inflows of m bench thrusters on a common time grid, linear in between.

    Attributes:
        times: sample times [s], shape (K,), strictly increasing.
        volts: V_k [V], shape (K, m).
        inflow: U_k, the water speed along thruster k's axis [m/s], shape (K, m).
    """

    times: jax.Array
    volts: jax.Array
    inflow: jax.Array

    @property
    def n_thrusters(self) -> int:
        return int(self.volts.shape[1])

    @staticmethod
    def sampled(times, volts, inflow=None) -> BenchInputs:
        """From sampled arrays: times (K,), volts (K, m), inflow (K, m) (default 0)."""
        t = np.asarray(times, dtype=np.float64)
        v = np.asarray(volts, dtype=np.float64)
        v = v[:, None] if v.ndim == 1 else v
        u = np.zeros_like(v) if inflow is None else np.asarray(inflow, dtype=np.float64)
        u = u[:, None] if u.ndim == 1 else u
        if t.ndim != 1 or t.size < 1 or v.shape != (t.size, v.shape[1]) or u.shape != v.shape:
            raise InputError(
                f"bench inputs: times {t.shape}, volts {v.shape} and inflow {u.shape} do not match"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v)) and np.all(np.isfinite(u))):
            raise InputError("bench inputs: non-finite time, voltage or inflow")
        if np.any(np.diff(t) <= 0):
            i = int(np.argmax(np.diff(t) <= 0)) + 1
            raise InputError(f"bench inputs: times not strictly increasing at sample {i}")
        return BenchInputs(jnp.asarray(t), jnp.asarray(v), jnp.asarray(u))

    def table(self):
        """The samples that :meth:`at` interpolates, (K, 2m): [V_1..V_m, U_1..U_m]."""
        return jnp.concatenate([jnp.asarray(self.volts), jnp.asarray(self.inflow)], axis=1)

    def at(self, t) -> jax.Array:
        """Inputs u = [V_1..V_m, U_1..U_m] at times t (any shape): shape (*t.shape, 2m)."""
        t = jnp.asarray(t)
        cols = [jnp.interp(t, self.times, self.volts[:, k]) for k in range(self.n_thrusters)]
        cols += [jnp.interp(t, self.times, self.inflow[:, k]) for k in range(self.n_thrusters)]
        return jnp.stack(cols, axis=-1)


class BenchTrajectory(NamedTuple):
    """A simulated bench run at its output times.

    Attributes:
        t: output times [s], shape (T,).
        z: thruster states [Ua_1, Omega_1, ...], shape (T, 2m).
        inputs: u = [V_1..V_m, U_1..U_m] at the output times, shape (T, 2m).
        thrusters: the vehicle's thruster indices (0-based) on the bench.
    """

    t: jax.Array
    z: jax.Array
    inputs: jax.Array
    thrusters: tuple


def check_thrusters(vehicle: Vehicle, thrusters: Sequence[int]) -> tuple[int, ...]:
    """The bench thruster indices as a tuple, after checking they exist and are distinct.

    Raises:
        InputError: an index out of range, a repeat, or an empty list.
    """
    out = tuple(int(k) for k in thrusters)
    n = vehicle.n_thrusters
    if not out:
        raise InputError("bench: no thruster on the bench")
    for k in out:
        if not 0 <= k < n:
            raise InputError(f"bench: thruster index {k} out of range (vehicle has {n})")
    if len(set(out)) != len(out):
        raise InputError(f"bench: thruster listed twice in {list(out)}")
    return out


def bench_coefficients(vehicle: Vehicle, thrusters: Sequence[int]) -> tuple:
    """The derived constants (:class:`auvjax.thruster.ThrusterCoefficients`) of the bench set."""
    return tuple(thr.coefficients(vehicle.thrusters[k], vehicle.rho) for k in thrusters)


def bench_derivative(z: jax.Array, u: jax.Array, coeffs: tuple) -> jax.Array:
    """dz/dt of the bench thrusters (eqs. 18, 30-34 with the imposed inflow U_k).

    Args:
        z: state [Ua_1, Omega_1, ..., Ua_m, Omega_m], shape (2m, *batch).
        u: inputs [V_1..V_m, U_1..U_m], shape (2m, *batch).
        coeffs: :func:`bench_coefficients`, m entries.
    """
    m = len(coeffs)
    parts = []
    for k, c in enumerate(coeffs):
        Uadot, Omegadot, _, _ = thr.thruster_derivative(z[2 * k], z[2 * k + 1], u[m + k], u[k], c)
        parts += [Uadot, Omegadot]
    return jnp.stack(jnp.broadcast_arrays(*parts))


def bench_rollout(
    vehicle: Vehicle,
    thrusters: Sequence[int],
    z0: jax.Array,
    u_full: jax.Array,
    u_half: jax.Array,
    dt,
    steps_per_output: int,
    checkpoint: bool | str = True,
    stage_loop: bool | None = None,
):
    """Integrate N = len(u_half) RK4 steps of the bench, keeping every k-th state.

    :func:`auvjax.rollouts.fixed_step_rollout` with the bench model: traceable and differentiable;
    after a non-finite step the state is frozen at its last good value and
    :class:`~auvjax.rollouts.Status` records the step (code 1).

    Args:
        vehicle: parameters (unbatched, or batch-last with the state).
        thrusters: the vehicle's thruster indices on the bench (static).
        z0: initial state (2m, *batch).
        u_full: inputs at t_i, (N + 1, 2m) or (N + 1, 2m, *batch).
        u_half: inputs at t_i + dt/2, (N, 2m) or (N, 2m, *batch).
        dt: step [s].
        steps_per_output: k; N must be a multiple of k.
        checkpoint, stage_loop: see :func:`auvjax.rollouts.fixed_step_rollout`.

    Returns:
        (zs, status): zs of shape (N / k + 1, 2m, *batch) including z0.
    """
    return fixed_step_rollout(
        bench_derivative, (bench_coefficients(vehicle, thrusters),), z0, u_full, u_half, dt,
        steps_per_output, checkpoint=checkpoint, stage_loop=stage_loop,
    )


@partial(jax.jit, static_argnames=("thrusters", "n_steps", "steps_per_output"))
def _simulate_bench_jit(vehicle, thrusters, inputs, z0, dt, n_steps, steps_per_output):
    u_full, u_half = stage_voltages(inputs, dt, n_steps)  # BenchInputs.at: (V, U) columns
    zs, status = bench_rollout(vehicle, thrusters, z0, u_full, u_half, dt, steps_per_output)
    return zs, u_full[::steps_per_output], status


def simulate_bench(
    vehicle: Vehicle,
    thrusters: Sequence[int],
    inputs: BenchInputs,
    duration: float,
    dt: float = 1e-3,
    output_dt: float | None = None,
    z0=None,
) -> BenchTrajectory:
    """Simulate a bench (or towing-carriage) test with fixed-step RK4 (jit-compiled, cached).

    Args:
        vehicle: an unbatched vehicle (its dtype sets the run's).
        thrusters: the vehicle's thruster indices (0-based) on the bench, in input order.
        inputs: :class:`BenchInputs` with one column per bench thruster.
        duration: run length [s]; dt: RK4 step [s]; output_dt: interval of the returned
            states (default dt), a whole multiple of dt.
        z0: initial state (2m,), default at rest (Ua = Omega = 0).

    Returns:
        The :class:`BenchTrajectory` at t = 0, output_dt, ..., duration (times relative to
        the inputs' time origin).

    Raises:
        InputError: inputs that do not fit the bench set or the time grid.
        SimulationError: the state became non-finite; carries the time.
    """
    thrusters = check_thrusters(vehicle, thrusters)
    k, n_out = time_grid(duration, dt, output_dt)
    m = len(thrusters)
    if not isinstance(inputs, BenchInputs):
        raise InputError(f"bench inputs must be BenchInputs, got {type(inputs).__name__}")
    if inputs.n_thrusters != m:
        raise InputError(f"bench inputs have {inputs.n_thrusters} columns, bench has {m} thrusters")
    dtype = jnp.asarray(vehicle.rho).dtype
    z0 = jnp.zeros(2 * m, dtype) if z0 is None else jnp.asarray(z0, dtype)
    if z0.shape != (2 * m,):
        raise InputError(f"bench initial state has shape {z0.shape}, expected ({2 * m},)")
    if not np.all(np.isfinite(np.asarray(z0))):
        raise InputError("bench initial state is not finite")
    inputs = BenchInputs(*(jnp.asarray(a, dtype) for a in inputs))
    zs, u_out, status = _simulate_bench_jit(
        vehicle, thrusters, inputs, z0, jnp.asarray(dt, dtype), k * n_out, k
    )
    raise_for_status(status, dt, what="bench simulation")  # no Euler check: non-finite only
    t = jnp.arange(n_out + 1, dtype=dtype) * (k * dt)
    return BenchTrajectory(t, zs, u_out, thrusters)


# The log's name of each bench channel -> its name in :mod:`auvjax.postprocess` (in log order).
_BENCH_OUTPUTS = {"V": "V", "U": "inflow", "Ua": "Ua", "Omega": "Omega", "thrust": "thrust",
                  "current": "current", "rpm": "rpm", "torque": "torque"}


def bench_outputs(vehicle: Vehicle, traj: BenchTrajectory) -> dict[str, np.ndarray]:
    """Log-format channels of a bench run, numpy arrays of shape (T,).

    Keys: ``t``; per bench thruster k (the vehicle's 1-based number): ``V<k>``, ``U<k>``,
    ``Ua<k>``, ``Omega<k>``, ``thrust<k>`` [N], ``current<k>`` [A], ``rpm<k>``,
    ``torque<k>`` (tau_L [N m]); computed by :func:`auvjax.postprocess.bench_channels`
    (``U<k>`` is its ``inflow<k>``).
    """
    names = [(f"{log}{k + 1}", f"{c}{k + 1}") for k in traj.thrusters
             for log, c in _BENCH_OUTPUTS.items()]
    values = postprocess.bench_channels(vehicle, traj.thrusters, traj.z.T, traj.inputs.T,
                                        [c for _, c in names])
    out = {"t": np.asarray(traj.t)}
    out.update({log: np.asarray(v) for (log, _), v in zip(names, values, strict=True)})
    return out
