"""Quantities derived from a trajectory: body motion, thrust, motor current, torque and power.

Column names follow the log format (``formats.md``): ``u v w p q r``, ``Omega<k> Ua<k>
thrust<k> current<k>`` (k 1-based). Further per-thruster columns: ``rpm<k>`` (propeller rate in
rev/min), ``inflow<k>`` (U, the vehicle's speed along the thruster axis), ``torque<k>``
(shaft load tau_L = 0.7 R F_p [N m]), ``power_elec<k>`` (V I [W]) and ``power_shaft<k>``
(tau_L Omega [W]).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from auvjax import dynamics
from auvjax import state as st
from auvjax import thruster as thr
from auvjax.integrate import Trajectory
from auvjax.vehicle import Vehicle

__all__ = ["outputs", "channels", "LOG_COLUMNS", "log_columns"]

RPM_PER_RAD_S = 60.0 / (2.0 * np.pi)


def log_columns(n: int) -> list[str]:
    """The columns of a free-mode log for n thrusters, in the order written."""
    cols = ["t", *[f"V{k}" for k in range(1, n + 1)], "x", "y", "z", "phi", "theta", "psi"]
    cols += ["u", "v", "w", "p", "q", "r"]
    for name in ("Omega", "Ua", "thrust", "current"):
        cols += [f"{name}{k}" for k in range(1, n + 1)]
    return cols


LOG_COLUMNS = log_columns(3)


@jax.jit
def _derived(vehicle: Vehicle, x: jax.Array, volts: jax.Array) -> dict[str, jax.Array]:
    xs = x.T  # (S, T): time as the batch axis of the component-wise model
    vs = volts.T
    ev = dynamics.evaluate(xs, dynamics.coefficients(vehicle), vs)
    s = st.split(xs)
    out = {
        name: xs[i]
        for i, name in zip(range(6, 12), ("x", "y", "z", "phi", "theta", "psi"), strict=True)
    }
    out.update(dict(zip(("u", "v", "w"), ev.v_B, strict=True)))
    out.update(dict(zip(("p", "q", "r"), ev.omega_B, strict=True)))
    out.update(dict(zip(("udot", "vdot", "wdot"), ev.vdot_B, strict=True)))
    out.update(dict(zip(("xdot", "ydot", "zdot"), xs[st.VEL], strict=True)))
    for k, th in enumerate(vehicle.thrusters):
        j = k + 1
        Om = s.Omega[k]
        tau = 0.7 * th.radius * ev.blade_force[k]
        cur = thr.motor_current(vs[k], Om, th)
        out[f"V{j}"] = vs[k]
        out[f"Omega{j}"] = Om
        out[f"rpm{j}"] = Om * RPM_PER_RAD_S
        out[f"Ua{j}"] = s.Ua[k]
        out[f"inflow{j}"] = ev.inflow[k]
        out[f"thrust{j}"] = ev.thrust[k]
        out[f"current{j}"] = cur
        out[f"torque{j}"] = tau
        out[f"power_elec{j}"] = vs[k] * cur
        out[f"power_shaft{j}"] = tau * Om
    return {k: jnp.broadcast_to(v, xs.shape[1:]) for k, v in out.items()}


def channels(vehicle: Vehicle, x: jax.Array, volts: jax.Array) -> dict[str, jax.Array]:
    """Every derived channel of :func:`outputs` as JAX arrays (traceable: for figures of a
    run computed inside ``jit``, ``jacfwd`` and fits). x: states (T, 12 + 2n); volts (T, n)."""
    return _derived(vehicle, x, volts)


def outputs(vehicle: Vehicle, traj: Trajectory) -> dict[str, np.ndarray]:
    """Every derived channel of a trajectory, as numpy arrays of shape (T,), plus ``t``."""
    d = _derived(vehicle, traj.x, traj.volts)
    out = {"t": np.asarray(traj.t)}
    out.update({k: np.asarray(v) for k, v in d.items()})
    return out


def summary(out: dict[str, np.ndarray], n_thrusters: int) -> dict[str, float]:
    """Headline figures of a run (what the seed reports for its cases).

    Keys: ``duration``, ``distance`` (path length of the CG [m]), ``dx``, ``dy``, ``dz``
    (final minus initial position; dz > 0 is deeper), ``rise`` (largest upward excursion
    above the start, -min(z - z0) [m]), ``top_speed`` (max |v| [m/s]), ``final_speed``,
    ``descent_speed`` (final zdot [m/s]), ``yaw_change`` (psi_end - psi_0 [rad]),
    ``max_abs_roll``, ``max_abs_pitch`` [rad]; per thruster k: ``thrust<k>`` (final [N]),
    ``current<k>`` (final [A]), ``peak_current<k>``, ``power_elec<k>``, ``power_shaft<k>``
    (final [W]), ``rpm<k>`` (final).
    """
    t = out["t"]
    pos = np.stack([out["x"], out["y"], out["z"]], axis=1)
    steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    speed = np.sqrt(out["u"] ** 2 + out["v"] ** 2 + out["w"] ** 2)
    res = {
        "duration": float(t[-1] - t[0]),
        "distance": float(steps.sum()),
        "dx": float(pos[-1, 0] - pos[0, 0]),
        "dy": float(pos[-1, 1] - pos[0, 1]),
        "dz": float(pos[-1, 2] - pos[0, 2]),
        "rise": float(max(0.0, -(pos[:, 2] - pos[0, 2]).min())),
        "top_speed": float(speed.max()),
        "final_speed": float(speed[-1]),
        "descent_speed": float(out["zdot"][-1]),
        "yaw_change": float(out["psi"][-1] - out["psi"][0]),
        "max_abs_roll": float(np.abs(out["phi"]).max()),
        "max_abs_pitch": float(np.abs(out["theta"]).max()),
    }
    for k in range(1, n_thrusters + 1):
        res[f"thrust{k}"] = float(out[f"thrust{k}"][-1])
        res[f"current{k}"] = float(out[f"current{k}"][-1])
        res[f"peak_current{k}"] = float(np.abs(out[f"current{k}"]).max())
        res[f"power_elec{k}"] = float(out[f"power_elec{k}"][-1])
        res[f"power_shaft{k}"] = float(out[f"power_shaft{k}"][-1])
        res[f"rpm{k}"] = float(out[f"rpm{k}"][-1])
    return res
