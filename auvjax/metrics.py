"""Figures of merit of a run, computed from its trajectory inside jit (sweeps and design).

Every metric is a function of the states sampled at the output interval (t_0 = 0, t_1, ...,
t_T), so a sweep needs only those states, never every RK4 step: :func:`compute` takes the
trajectory, :func:`folded` the states one at a time as the run makes them (a sweep without
user metrics keeps no trajectory at all). Conventions as in
``model.md``: NED inertial frame (z down, so a rise is a decrease of z), Bryant angles in
radians, SI units. Shapes: ``t`` (T,), states ``xs`` (T, 12 + 2n, *batch), voltages ``volts``
(T, n) shared by the batch or (T, n, *batch); a vehicle unbatched or batch-last
(``vehicle.batch_vehicle``). Each metric has the batch shape.

The metrics (:data:`METRICS`, in the order a sweep writes them):

- ``x_final``, ``y_final``, ``z_final`` [m]: the CG's NED position at the end.
- ``distance`` [m]: path length of the CG, sum of |p_{i+1} - p_i| over the samples
  (as :func:`auvjax.postprocess.summary`).
- ``top_speed``, ``final_speed`` [m/s]: max and final |v| (speed through the water;
  |v_I| = |v_B| since R is a rotation).
- ``time_to_90`` [s]: first time the speed reaches 90 % of ``top_speed``, linear between the
  two samples that bracket it (0 for a run that never moves).
- ``depth_change`` [m]: z_end - z_0 (positive: deeper). ``rise`` [m]: largest rise above the
  start, max(0, z_0 - min z).
- ``max_abs_pitch``, ``max_abs_roll`` [rad]: max |theta|, max |phi|.
- ``yaw_change`` [rad]: psi_end - psi_0 (psi is continuous, not wrapped).
- ``turn_radius`` [m]: mean radius of the horizontal path over the second half of the run
  (after the start-up transient): horizontal distance travelled in that half divided by
  |yaw change| in it, L / |delta psi| (for a steady turn at speed U and yaw rate r this is
  U / r). ``inf`` when the yaw changes by less than 1e-9 rad (a straight run).
- ``energy`` [J]: electrical energy drawn by all thrusters, the integral of sum_k V_k I_k
  (trapezoidal rule over the samples), with I_k = (V_k - Kb Omega_k) / Ra (model.md);
  regenerated energy (V I < 0) counts negative.
- ``peak_current`` [A]: max over thrusters and samples of |I_k|.

The sampled figures converge with the output interval (``benchmarks/README.md``, "Numbers
behind the code's choices", gives how fast on the seed's runs).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from auvjax import postprocess
from auvjax import state as st
from auvjax.vehicle import Vehicle

__all__ = ["METRICS", "compute", "folded", "motor_currents", "safe_norm"]

METRICS: dict[str, tuple[str, str]] = {
    "x_final": ("m", "final x (north)"),
    "y_final": ("m", "final y (east)"),
    "z_final": ("m", "final z (down)"),
    "distance": ("m", "path length of the CG"),
    "top_speed": ("m/s", "max speed through the water"),
    "final_speed": ("m/s", "final speed"),
    "time_to_90": ("s", "time to 90% of top speed"),
    "depth_change": ("m", "z_end - z_0 (+ deeper)"),
    "rise": ("m", "max rise above the start"),
    "max_abs_pitch": ("rad", "max |pitch|"),
    "max_abs_roll": ("rad", "max |roll|"),
    "yaw_change": ("rad", "psi_end - psi_0"),
    "turn_radius": ("m", "mean path radius, 2nd half"),
    "energy": ("J", "electrical energy drawn"),
    "peak_current": ("A", "max motor current"),
}

_MIN_YAW_FOR_RADIUS = 1e-9  # [rad] below this change the path counts as straight


def safe_norm(*components):
    """sqrt(sum c^2) with value and gradient 0 (not NaN) where every component is 0."""
    s = sum(c * c for c in components)
    ok = s > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, s, 1.0)), 0.0)


def motor_currents(xs, volts, vehicle: Vehicle):
    """Armature currents I_k = (V_k - Kb Omega_k) / Ra at every sample, shape (T, n, *batch)
    (the channels ``current<k>`` of :func:`auvjax.postprocess.state_channels`).

    Args:
        xs: states (T, 12 + 2n, *batch); volts: (T, n) or (T, n, *batch) [V];
        vehicle: unbatched or batch-last.
    """

    return jax.vmap(lambda x, v: _currents_at(x, v, vehicle))(xs, volts)


def _currents_at(x, v, vehicle: Vehicle):
    """I_k of one sample: x (S, *batch), v (n,) or (n, *batch) -> (n, *batch)."""
    names = [f"current{k}" for k in range(1, vehicle.n_thrusters + 1)]
    return jnp.stack(jnp.broadcast_arrays(*postprocess.state_channels(vehicle, x, v, names)))


def _lead(a, ndim: int):
    """View an array of shape (T,) as (T, 1, ..., 1) with ``ndim`` dimensions."""
    return a.reshape(a.shape + (1,) * (ndim - a.ndim))


def compute(t, xs, volts, vehicle: Vehicle) -> dict[str, jax.Array]:
    """Every metric of :data:`METRICS` for one run or a batch (see the module docstring).

    Args:
        t: sample times [s], shape (T,), T >= 2, increasing.
        xs: states at those times, (T, 12 + 2n, *batch).
        volts: voltages at those times [V], (T, n) or (T, n, *batch).
        vehicle: parameters, unbatched or batch-last.

    Returns:
        {name: array of the batch shape}, in the order of :data:`METRICS`.
    """
    vel, pos, ang = xs[:, st.VEL], xs[:, st.POS], xs[:, st.ANGLES]
    nd = xs.ndim - 1  # dimensions of one component over time: (T, *batch)
    x, y, z = pos[:, 0], pos[:, 1], pos[:, 2]
    phi, theta, psi = ang[:, 0], ang[:, 1], ang[:, 2]

    speed = safe_norm(vel[:, 0], vel[:, 1], vel[:, 2])  # (T, *batch)
    top = jnp.max(speed, axis=0)
    t90 = _time_to_90(t, speed, top)

    dpos = jnp.diff(pos, axis=0)
    seg = safe_norm(dpos[:, 0], dpos[:, 1], dpos[:, 2])
    seg_h = safe_norm(dpos[:, 0], dpos[:, 1])
    half = (t.shape[0] - 1) // 2
    path_h = jnp.sum(seg_h[half:], axis=0)
    radius = _radius(path_h, jnp.abs(psi[-1] - psi[half]))

    current = motor_currents(xs, volts, vehicle)  # (T, n, *batch)
    v_full = volts if volts.ndim == current.ndim else _lead(volts, current.ndim)
    power = jnp.sum(v_full * current, axis=1)  # (T, *batch) sum_k V_k I_k [W]
    h = _lead(jnp.diff(t), nd)
    energy = jnp.sum(0.5 * (power[1:] + power[:-1]) * h, axis=0)

    out = {
        "x_final": x[-1],
        "y_final": y[-1],
        "z_final": z[-1],
        "distance": jnp.sum(seg, axis=0),
        "top_speed": top,
        "final_speed": speed[-1],
        "time_to_90": t90,
        "depth_change": z[-1] - z[0],
        "rise": jnp.maximum(0.0, z[0] - jnp.min(z, axis=0)),
        "max_abs_pitch": jnp.max(jnp.abs(theta), axis=0),
        "max_abs_roll": jnp.max(jnp.abs(phi), axis=0),
        "yaw_change": psi[-1] - psi[0],
        "turn_radius": radius,
        "energy": energy,
        "peak_current": jnp.max(jnp.abs(current), axis=(0, 1)),
    }
    return {k: out[k] for k in METRICS}


def _time_to_90(t, speed, top):
    """First time the speed (T, *batch) reaches 90 % of ``top``: linear between the first
    sample at or above it and the one before (0 for a run that never moves)."""
    i = jnp.argmax(speed >= 0.9 * top[None], axis=0)
    im1 = jnp.maximum(i - 1, 0)
    s_i = jnp.take_along_axis(speed, i[None], axis=0)[0]
    s_im1 = jnp.take_along_axis(speed, im1[None], axis=0)[0]
    rising = (i > 0) & (s_i > s_im1)
    frac = jnp.where(rising, (0.9 * top - s_im1) / jnp.where(rising, s_i - s_im1, 1.0), 0.0)
    return t[im1] + frac * (t[i] - t[im1])


def _radius(path_h, dpsi):
    """L / |delta psi| of the second half; ``inf`` for a straight run."""
    turning = dpsi > _MIN_YAW_FOR_RADIUS
    return jnp.where(turning, path_h / jnp.where(turning, dpsi, 1.0), jnp.inf)


def _sample_at(x, v, vehicle: Vehicle):
    """What :func:`folded` keeps of one state ``x`` (S, *batch) under the voltages ``v`` (n,)
    or (n, *batch) of its sample: (speed, position, angles, electric power, peak current),
    each (*batch) but position and angles (3, *batch)."""
    vel, pos, ang = x[st.VEL], x[st.POS], x[st.ANGLES]
    current = _currents_at(x, v, vehicle)  # (n, *batch)
    v = v if v.ndim == current.ndim else _lead(v, current.ndim)
    power = jnp.sum(v * current, axis=0)
    peak = jnp.max(jnp.abs(current), axis=0)
    return safe_norm(vel[0], vel[1], vel[2]), pos, ang, power, peak


def folded(t, x0, volts, vehicle: Vehicle):
    """:func:`compute`'s metrics with the states folded in one at a time, for the ``observe``
    of :func:`auvjax.integrate.rollout`: a sweep then keeps each variant's speed at the
    samples (``time_to_90`` needs them all) instead of its whole trajectory.

    Args: ``t`` (T,), ``x0`` the state at t_0 (S, *batch), ``volts`` (T, n) or (T, n, *batch)
    and ``vehicle`` (unbatched or batch-last), as :func:`compute` takes them.

    Returns:
        (observe, finish): ``observe = (acc0, fn)`` for the rollout, and ``finish(acc,
        speeds)`` -> the metrics (speeds: the rollout's ys, (T - 1, *batch) at t_1..t_T-1),
        :func:`compute`'s on the same samples to rounding (its sums here taken in order).
    """
    half = (t.shape[0] - 1) // 2

    speed0, pos0, ang0, power0, peak0 = _sample_at(x0, volts[0], vehicle)
    zero = jnp.zeros_like(speed0)
    acc0 = dict(i=jnp.zeros((), jnp.int32), pos=pos0, ang=ang0, power=power0, dist=zero,
                path_h=zero, psi_half=ang0[2], top=speed0, zmin=pos0[2],
                pitch=jnp.abs(ang0[1]), roll=jnp.abs(ang0[0]), energy=zero, peak=peak0)

    def fn(acc, x):
        i = acc["i"] + 1
        speed, pos, ang, power, peak = _sample_at(x, volts[i], vehicle)
        d = pos - acc["pos"]
        return dict(
            i=i, pos=pos, ang=ang, power=power,
            dist=acc["dist"] + safe_norm(d[0], d[1], d[2]),
            path_h=acc["path_h"] + jnp.where(i - 1 >= half, safe_norm(d[0], d[1]), 0.0),
            psi_half=jnp.where(i == half, ang[2], acc["psi_half"]),
            top=jnp.maximum(acc["top"], speed), zmin=jnp.minimum(acc["zmin"], pos[2]),
            pitch=jnp.maximum(acc["pitch"], jnp.abs(ang[1])),
            roll=jnp.maximum(acc["roll"], jnp.abs(ang[0])),
            energy=acc["energy"] + 0.5 * (power + acc["power"]) * (t[i] - t[i - 1]),
            peak=jnp.maximum(acc["peak"], peak),
        ), speed

    def finish(acc, speeds):
        speed = jnp.concatenate([speed0[None], speeds])
        pos, ang = acc["pos"], acc["ang"]
        out = {
            "x_final": pos[0], "y_final": pos[1], "z_final": pos[2], "distance": acc["dist"],
            "top_speed": acc["top"], "final_speed": speed[-1],
            "time_to_90": _time_to_90(t, speed, acc["top"]),
            "depth_change": pos[2] - pos0[2], "rise": jnp.maximum(0.0, pos0[2] - acc["zmin"]),
            "max_abs_pitch": acc["pitch"], "max_abs_roll": acc["roll"],
            "yaw_change": ang[2] - ang0[2],
            "turn_radius": _radius(acc["path_h"], jnp.abs(ang[2] - acc["psi_half"])),
            "energy": acc["energy"], "peak_current": acc["peak"],
        }
        return {k: out[k] for k in METRICS}

    return (acc0, fn), finish
