"""The model adapters: what a piece of a log simulates and how its outputs map to channels.

Two kinds, each equal (and hashed) by its kind, thrusters and which inputs are commands, so
that equal models share compilations (:class:`FreeModel`, :class:`BenchModel`). yhat, the
simulator's output for a log's channel: positions and angles straight from the state; body
velocities v_B = R^T v_I and rates omega_B = T^-1 betadot (seed eqs. 4-6); Omega and Ua from
the thruster states; thrust from the four-quadrant map and current I = (V - Kb Omega) / Ra
(model.md) -- in free mode through the full vehicle (:func:`auvjax.integrate.rollout`), in
bench mode through the held-vehicle thruster model (:func:`auvjax.stand.bench_rollout`), both
fixed-step RK4 in float64.

Instruments. A gyro's ``p q r``, an accelerometer's ``ax ay az`` and a pressure sensor's
``depth`` are read where the vehicle's ``[instruments]`` puts them
(:mod:`auvjax.postprocess`). Logs whose thrusters are driven by pulse-width commands
(``C<k>``) are simulated with the voltages the ESC makes of them, duty(pwm) x supply
(:mod:`auvjax.esc`), computed inside the compiled functions so that the supply (the log's
``# supply:``, else the vehicle's ``supply``) and the ESC keys can be fitted.

Each model also gives a log's initial state at a time from its samples there
(:meth:`FreeModel.initial_state`), in the units of :data:`STATE_SCALES`.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from auvjax import attitude, esc, integrate, postprocess, stand
from auvjax import kinematics as kin
from auvjax import state as st
from auvjax.vehicle import Vehicle
from identification.logs import Log, measured_channels

__all__ = ["FreeModel", "BenchModel", "STATE_SCALES"]


# Typical magnitudes of state elements: the unit of a free state's entry in the parameter
# vector, and (times the continuity tolerance) the std of a continuity residual.
STATE_SCALES = {
    "vel": 0.1,  # m/s
    "rates": 0.1,  # rad/s
    "pos": 1.0,  # m
    "angles": 0.1,  # rad
    "Ua": 1.0,  # m/s
    "Omega": 100.0,  # rad/s
}


def _state_scales(names: list[str], chart: str = "euler") -> np.ndarray:
    """:data:`STATE_SCALES` of the elements of these names (``auvjax.state.names``); in the MRP
    chart an angle slot's unit is a quarter of the angles' (sigma ~ angle / 4)."""
    body = st.names(0, chart)
    part = {}
    for key, sl in (("vel", st.VEL), ("rates", st.RATES), ("pos", st.POS), ("angles", st.ANGLES)):
        scale = STATE_SCALES[key] * (0.25 if key == "angles" and chart == "mrp" else 1.0)
        part.update(dict.fromkeys(body[sl], scale))
    out = []
    for name in names:
        if name.startswith("Omega"):
            out.append(STATE_SCALES["Omega"])
        elif name.startswith("Ua"):
            out.append(STATE_SCALES["Ua"])
        else:
            out.append(part[name])
    return np.asarray(out, dtype=np.float64)


def _measured_at(log: Log, channel: str, t: float, window: float) -> float | None:
    """The channel's value at time t from its samples: the sample at t, else linear
    interpolation between the samples on either side when both lie within ``window``
    seconds, else the nearest sample within ``window``; None if none is that close.

    At a log's start this is its first sample ("initial state from the first samples"), noise
    included: free the initial state (``free_initial``) when that noise matters.
    """
    if channel not in log.channels:
        return None
    ts, ys = log.samples(channel)
    j = int(np.searchsorted(ts, t - 1e-12))
    if j < ts.size and abs(ts[j] - t) <= 1e-9:
        return float(ys[j])
    before = j - 1 if j > 0 and t - ts[j - 1] <= window else None
    after = j if j < ts.size and ts[j] - t <= window else None
    if before is not None and after is not None:
        f = (t - ts[before]) / (ts[after] - ts[before])
        return float(ys[before] + f * (ys[after] - ys[before]))
    if after is not None or before is not None:
        return float(ys[after if after is not None else before])
    return None


class _Model:
    """Equal (and hashed) by kind, thrusters and which inputs are commands: a compiled
    function's static layout holds its model, so equal models share compilations."""

    kind = ""
    thrusters: tuple = ()
    held: tuple = ()

    def __eq__(self, other):
        return (type(other) is type(self) and other.thrusters == self.thrusters
                and other.held == self.held)

    def __hash__(self):
        return hash((self.kind, self.thrusters, self.held))

    def voltages(self, vehicle, u, supply):
        """The model's stage inputs from a log's (no commands: the inputs themselves)."""
        return u


class FreeModel(_Model):
    """The free-swimming vehicle: state (12 + 2n,), inputs the n voltages or, for thrusters
    whose ``held`` flag is set, their pulse-width commands (voltages through the ESC)."""

    kind = "free"

    def __init__(self, vehicle: Vehicle, held: tuple = ()):
        self.n = vehicle.n_thrusters
        self.chart = vehicle.attitude
        self.thrusters = tuple(range(self.n))
        self.held = tuple(held) if any(held) else ()
        self.element_names = st.names(self.n, self.chart)
        self.size = st.size(self.n)
        self.n_inputs = self.n
        self.scales = _state_scales(self.element_names, self.chart)

    def key(self):
        return ("free", self.held)

    def label(self) -> str:
        if not self.held:
            return "free"
        return "free (commands " + ",".join(f"C{k + 1}" for k, h in enumerate(self.held)
                                           if h) + ")"

    def channels_available(self) -> list[str]:
        return measured_channels("free", self.thrusters)

    def input_profile(self, log: Log):
        return log.input_profile(self.n)[0]

    def voltages(self, vehicle, u, supply):
        """Stage inputs (T, n) as voltages: a held column's pulse widths through its
        thruster's ESC at ``supply`` (this piece's, NaN: the vehicle's)."""
        if not self.held:
            return u
        vs = vehicle.supply if vehicle.supply is not None else jnp.nan
        sup = jnp.where(jnp.isnan(supply), vs, supply)
        cols = [esc.motor_voltage(u[:, k], sup, vehicle.thrusters[k]) if h else u[:, k]
                for k, h in enumerate(self.held)]
        return jnp.stack(cols, axis=1)

    def rollout(self, vehicle, x0, u_full, u_half, dt, k, checkpoint, stage_loop=True,
                method="rk4"):
        return integrate.rollout(vehicle, x0, u_full, u_half, dt, k, checkpoint=checkpoint,
                                 stage_loop=stage_loop, method=method)

    def channels(self, vehicle: Vehicle, xs, u, names) -> jax.Array:
        """Channel values (C, T) from states xs (T, S) and inputs u (T, n)."""
        out = postprocess.state_channels(vehicle, xs.T, u.T, names)
        return jnp.stack(jnp.broadcast_arrays(*out))

    def initial_state(self, log: Log, t: float, window: float, fallback=None):
        """State at time t from the log's samples near t; other elements from ``fallback``
        (a state, e.g. a simulation's) or 0. Returns (x (S,), names of measured elements)."""
        fb = np.zeros(self.size) if fallback is None else np.asarray(fallback, np.float64)
        got = {c: _measured_at(log, c, t, window) for c in self.channels_available()}
        measured = []

        def pick(name, default):
            if got.get(name) is not None:
                measured.append(name)
                return got[name]
            return default

        fb_e = attitude.state_to_euler(fb[None], self.chart)[0] if fallback is not None else fb
        ang_fb = _tilt_from_gravity(log, t, window, fb_e[st.ANGLES])
        angles = [pick(c, float(ang_fb[i])) for i, c in enumerate(("phi", "theta", "psi"))]
        vB_fb, wB_fb = (np.asarray(a).tolist() for a in
                        _body_velocities(fb_e[st.ANGLES], fb_e[st.VEL], fb_e[st.RATES]))
        v_B = [pick(c, vB_fb[i]) for i, c in enumerate("uvw")]
        w_B = [pick(c, wB_fb[i]) for i, c in enumerate("pqr")]
        v_I, betadot = (np.asarray(a) for a in _state_velocities(np.asarray(angles), v_B, w_B))
        x = fb_e.copy()
        x[st.VEL] = v_I
        x[st.RATES] = betadot
        pos = [pick(c, float(fb_e[st.POS][i])) for i, c in enumerate("xyz")]
        if "z" not in measured and got.get("depth") is not None:
            pos[2] = got["depth"]  # the sensor's depth; its offset from the CG is small
            measured.append("depth")
        x[st.POS] = pos
        x[st.ANGLES] = angles
        for k in range(self.n):
            x[st.ua_index(k)] = pick(f"Ua{k + 1}", float(fb[st.ua_index(k)]))
            x[st.omega_index(k)] = pick(f"Omega{k + 1}", float(fb[st.omega_index(k)]))
        return attitude.state_from_euler(x, self.chart), measured


def _tilt_from_gravity(log: Log, t: float, window: float, fallback) -> np.ndarray:
    """Bryant angles at t: roll and pitch from the accelerometer's mean over ``window`` after
    t where the log has one and no angle channels (at rest it reads -R^T g: ax = g sin(theta),
    ay = -g cos(theta) sin(phi), az = -g cos(theta) cos(phi)), yaw from ``fallback``."""
    out = np.array(fallback, np.float64)
    if any(c in log.channels for c in ("phi", "theta")) or not all(
            c in log.channels for c in ("ax", "ay", "az")):
        return out
    f = []
    for c in ("ax", "ay", "az"):
        ts, ys = log.samples(c)
        near = (ts >= t - 1e-9) & (ts <= t + window)
        if not near.any():
            return out
        f.append(float(np.mean(ys[near])))
    out[0] = math.atan2(-f[1], -f[2])
    out[1] = math.atan2(f[0], math.hypot(f[1], f[2]))
    return out


@jax.jit
def _body_velocities(angles, v_I, betadot):
    """(v_B, omega_B) of a state's v_I and Bryant-angle rates: v_B = R^T v_I, omega = T^-1
    betadot (model.md), compiled once rather than op by op."""
    tr = kin.trig(angles[0], angles[1], angles[2])
    v_B, w_B = kin.body_velocities(kin.rotation(tr), tuple(v_I), tuple(betadot),
                                   kin.euler_rate_map_inv(tr))
    return jnp.stack(v_B), jnp.stack(w_B)


@jax.jit
def _state_velocities(angles, v_B, w_B):
    """The inverse of :func:`_body_velocities`: (v_I = R v_B, betadot = T omega)."""
    tr = kin.trig(angles[0], angles[1], angles[2])
    v_I = kin.matvec(kin.rotation(tr), tuple(jnp.asarray(v_B)))
    betadot = kin.matvec(kin.euler_rate_map(tr), tuple(jnp.asarray(w_B)))
    return jnp.stack(v_I), jnp.stack(betadot)


class BenchModel(_Model):
    """Thrusters on a bench: state [Ua, Omega] per bench thruster, inputs [V..., U...]."""

    kind = "bench"

    def __init__(self, vehicle: Vehicle, thrusters: tuple):
        self.thrusters = tuple(thrusters)
        m = len(self.thrusters)
        self.element_names = []
        for k in self.thrusters:
            self.element_names += [f"Ua{k + 1}", f"Omega{k + 1}"]
        self.size = 2 * m
        self.n_inputs = 2 * m
        self.scales = np.asarray(
            [STATE_SCALES["Ua"] if n.startswith("Ua") else STATE_SCALES["Omega"]
             for n in self.element_names]
        )

    def key(self):
        return ("bench", self.thrusters)

    def label(self) -> str:
        return "bench " + ",".join(str(k + 1) for k in self.thrusters)

    def channels_available(self) -> list[str]:
        return measured_channels("bench", self.thrusters)

    def input_profile(self, log: Log):
        return log.bench_inputs()

    def rollout(self, vehicle, x0, u_full, u_half, dt, k, checkpoint, stage_loop=True,
                method="rk4"):  # the bench model is integrated by RK4 whatever method says
        return stand.bench_rollout(vehicle, self.thrusters, x0, u_full, u_half, dt, k,
                                   checkpoint=checkpoint, stage_loop=stage_loop)

    def channels(self, vehicle: Vehicle, xs, u, names) -> jax.Array:
        """Channel values (C, T) from states xs (T, 2m) and inputs u (T, 2m)."""
        out = postprocess.bench_channels(vehicle, self.thrusters, xs.T, u.T, names)
        return jnp.stack(jnp.broadcast_arrays(*out))

    def initial_state(self, log: Log, t: float, window: float, fallback=None):
        fb = np.zeros(self.size) if fallback is None else np.asarray(fallback, np.float64)
        x = fb.copy()
        measured = []
        for i, name in enumerate(self.element_names):
            v = _measured_at(log, name, t, window)
            if v is not None:
                x[i] = v
                measured.append(name)
        return x, measured
