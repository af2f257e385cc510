"""The channels of a run, computed by name: body motion, thrust, motor current, torque, power.

One function, :func:`compute_channels`, computes every channel that anything reads from a run
(the simulated log, the fit's residuals, feature targets, figures), and only the ones it is
asked for, each derived quantity once (traceable: inside ``jit``, ``jacfwd`` and fits). Its
adapters take the two layouts a run comes in: a free-swimming state (:func:`state_channels`,
:func:`channels`, :func:`outputs`) and a set of thrusters on the test stand
(:func:`bench_channels`, the layout of :mod:`auvjax.stand`).

Names (``k`` the thruster's 1-based number; the log format's channels, ``formats.md``, are
among them):

- body: ``x y z`` (NED position [m]), ``phi theta psi`` (Bryant angles [rad]), ``u v w``
  (body velocity v_B = R^T v_I [m/s], eq. 5), ``p q r`` (body rates omega_B = T^-1 betadot
  [rad/s], eq. 6), ``udot vdot wdot`` (body acceleration [m/s^2], from the model),
  ``xdot ydot zdot`` (inertial velocity [m/s]);
- instruments (where the vehicle's ``[instruments]`` puts them; at the CG, aligned with the
  body, without one): ``p q r`` are what a gyro reads, omega_B in the IMU's axes
  (R_imu^T omega_B); ``ax ay az`` the accelerometer's specific force in the IMU's axes,
  R_imu^T (a_CG + omegadot x r + omega x (omega x r) - R^T (0, 0, g)) with
  a_CG = vdot_B + omega x v_B and r its position [m/s^2] (a level vehicle at rest reads
  az = -g); ``depth`` the pressure sensor's depth z + (R r_d)_z [m]; each plus the
  instrument's constant offset where the vehicle gives one (gyro_bias, accel_bias,
  depth_offset);
- per thruster: ``V<k>`` (voltage [V]), ``Omega<k>`` (propeller rate [rad/s]), ``rpm<k>``
  (the same in rev/min), ``Ua<k>`` (duct flow [m/s]), ``inflow<k>`` (U, the water's speed
  along the thruster axis [m/s]: from the body motion, or the stand's imposed inflow),
  ``thrust<k>`` [N] (eqs. 19-30), ``current<k>`` (I = (V - Kb Omega) / Ra [A]), ``torque<k>``
  (shaft load tau_L = 0.7 R F_p [N m], eq. 30, 0.7 R being the thruster's ``up_per_omega``),
  ``power_elec<k>`` (V I [W]) and ``power_shaft<k>`` (tau_L Omega [W]).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from auvjax import attitude, dynamics
from auvjax import kinematics as kin
from auvjax import state as st
from auvjax import thruster as thr
from auvjax.integrate import Trajectory
from auvjax.vehicle import Vehicle

__all__ = [
    "BODY_OUTPUTS",
    "THRUSTER_OUTPUTS",
    "channel_names",
    "compute_channels",
    "state_channels",
    "bench_channels",
    "channels",
    "outputs",
    "summary",
]

RPM_PER_RAD_S = 60.0 / (2.0 * np.pi)

BODY_OUTPUTS = ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r",
                "udot", "vdot", "wdot", "xdot", "ydot", "zdot", "ax", "ay", "az")
INSTRUMENT_OUTPUTS = ("p", "q", "r", "ax", "ay", "az", "depth")
THRUSTER_OUTPUTS = ("V", "Omega", "rpm", "Ua", "inflow", "thrust", "current", "torque",
                    "power_elec", "power_shaft")
_PER_THRUSTER = re.compile(rf"({'|'.join(THRUSTER_OUTPUTS)})(\d+)")


def channel_names(n: int) -> list[str]:
    """Every channel of a free-swimming run of n thrusters, body first, then thruster by
    thruster."""
    names = [*BODY_OUTPUTS, "depth"]
    for k in range(1, n + 1):
        names += [f"{c}{k}" for c in THRUSTER_OUTPUTS]
    return names


class _Sources:
    """What one call's channels are computed from; each derived quantity made once, on first
    use (so a subset costs only what it needs)."""

    def __init__(self, vehicle: Vehicle, Ua, Omega, volts, inflow=None, x=None, state=None):
        self.vehicle, self.Ua, self.Omega, self.volts = vehicle, Ua, Omega, volts
        self.imposed_inflow, self.x = inflow, x
        self.memo = {} if state is None else {"state": state}

    def once(self, key, make):
        if key not in self.memo:
            self.memo[key] = make()
        return self.memo[key]

    def state(self) -> st.State:
        if self.x is None:
            raise ValueError("body channels need the vehicle's state (not on the stand)")
        return self.once("state", lambda: st.split(self.x))

    def attitude(self) -> attitude.Attitude:
        """The state's attitude kinematics (R, omega_B) in the vehicle's chart."""
        def make():
            s = self.state()
            return attitude.attitude(self.vehicle.attitude, kin.rows(s.rates),
                                     kin.rows(s.angles))
        return self.once("attitude", make)

    def body_velocity(self):
        """(v_B, omega_B): v_B = R^T v_I (eq. 5), omega_B = T^-1 betadot (eq. 6) or, in the
        MRP chart, the rate slots."""
        def make():
            att = self.attitude()
            return kin.body_velocities(att.R, kin.rows(self.state().vel), att.omega)
        return self.once("body", make)

    def euler_angles(self):
        """Bryant angles: the angle slots, or (MRP chart) from R (:mod:`auvjax.attitude`)."""
        if self.vehicle.attitude == attitude.EULER:
            return self.state().angles
        return self.once("euler", lambda: attitude.euler_angles(self.attitude()))

    def evaluation(self) -> dynamics.Evaluation:
        """The model's derivative evaluation; what it computes on the way (body velocity,
        inflows, thrusts, blade forces) is taken from it, not computed a second time."""
        def make():
            ev = dynamics.evaluate(self.x, dynamics.coefficients(self.vehicle), self.volts)
            self.memo.setdefault("body", (ev.v_B, ev.omega_B))
            for k in range(len(ev.thrust)):
                self.memo.setdefault(("forces", k), (ev.thrust[k], ev.blade_force[k]))
                self.memo.setdefault(("inflow", k), ev.inflow[k])
            return ev
        return self.once("evaluation", make)

    def coefficients(self, k: int) -> thr.ThrusterCoefficients:
        return self.once(("coefficients", k), lambda: thr.coefficients(
            self.vehicle.thrusters[k], self.vehicle.rho))

    def forces(self, k: int):
        """(T, F_p) of thruster k (eqs. 19-30)."""
        return self.once(("forces", k), lambda: thr.propeller_forces(
            self.Ua[k], self.Omega[k], self.coefficients(k)))

    def current(self, k: int):
        return self.once(("current", k), lambda: thr.motor_current(
            self.volts[k], self.Omega[k], self.vehicle.thrusters[k]))

    def torque(self, k: int):
        """tau_L = 0.7 R F_p (eq. 30)."""
        return self.once(("torque", k), lambda: self.coefficients(k).up_per_omega
                         * self.forces(k)[1])

    def inflow(self, k: int):
        """U = d . (v_B + omega_B x r): the water's speed along the axis (or the imposed one)."""
        if self.imposed_inflow is not None:
            return self.imposed_inflow[k]

        def make():
            v_B, w_B = self.body_velocity()
            c = self.coefficients(k)
            return kin.dot(c.d, kin.add(v_B, kin.cross(w_B, c.r)))
        return self.once(("inflow", k), make)

    def instrument(self, key: str):
        """A mounting of the vehicle's ``[instruments]`` (zeros without one)."""
        ins = self.vehicle.instruments
        return (0.0, 0.0, 0.0) if ins is None else kin.rows(getattr(ins, key))

    def imu_axes(self, vec):
        """A body-axis vector in the IMU's axes, R_imu^T vec (aligned: vec itself)."""
        ins = self.vehicle.instruments
        if ins is None:
            return vec
        rot = self.once("imu_rotation", lambda: kin.rotation(kin.trig(*kin.rows(
            ins.imu_rotation))))
        return kin.matTvec(rot, vec)

    def specific_force(self):
        """What the accelerometer reads (module docstring) [m/s^2], IMU axes."""
        def make():
            ev = self.evaluation()
            v, w = self.body_velocity()
            r = self.instrument("imu_position")
            a = kin.add(ev.vdot_B, kin.cross(w, v), kin.cross(ev.omegadot_B, r),
                        kin.cross(w, kin.cross(w, r)))
            R = self.attitude().R
            g = self.vehicle.g
            return self.imu_axes(tuple(a[i] - g * R[2][i] for i in range(3)))
        return self.once("specific_force", make)

    def depth(self):
        """The pressure sensor's depth z + (R r_d)_z [m] (plus its ``depth_offset``)."""
        r = self.instrument("depth_position")
        return self.state().pos[2] + kin.dot(self.attitude().R[2], r) + self.bias("depth_offset")

    def bias(self, key: str, i: int | None = None):
        """An instrument's constant offset (``[instruments]`` gyro_bias, accel_bias,
        depth_offset), 0 where the vehicle has none."""
        ins = self.vehicle.instruments
        b = None if ins is None else getattr(ins, key)
        if b is None:
            return 0.0
        return b if i is None else b[i]

    def body_channel(self, name: str):
        if name == "depth":
            return self.depth()
        i = BODY_OUTPUTS.index(name) % 3  # BODY_OUTPUTS is triples: component i of one
        if name in ("x", "y", "z"):
            return self.state().pos[i]
        if name in ("phi", "theta", "psi"):
            return self.euler_angles()[i]
        if name in ("u", "v", "w"):
            return self.body_velocity()[0][i]
        if name in ("p", "q", "r"):
            return self.imu_axes(self.body_velocity()[1])[i] + self.bias("gyro_bias", i)
        if name in ("ax", "ay", "az"):
            return self.specific_force()[i] + self.bias("accel_bias", i)
        if name in ("udot", "vdot", "wdot"):
            return self.evaluation().vdot_B[i]
        return self.state().vel[i]  # xdot ydot zdot

    def thruster_channel(self, kind: str, k: int):
        per = {
            "V": lambda: self.volts[k],
            "Omega": lambda: self.Omega[k],
            "rpm": lambda: self.Omega[k] * RPM_PER_RAD_S,
            "Ua": lambda: self.Ua[k],
            "inflow": lambda: self.inflow(k),
            "thrust": lambda: self.forces(k)[0],
            "current": lambda: self.current(k),
            "torque": lambda: self.torque(k),
            "power_elec": lambda: self.volts[k] * self.current(k),
            "power_shaft": lambda: self.torque(k) * self.Omega[k],
        }
        return per[kind]()

    def channel(self, name: str):
        if name in BODY_OUTPUTS or name == "depth":
            return self.body_channel(name)
        m = _PER_THRUSTER.fullmatch(name)
        if m is None or not 1 <= int(m.group(2)) <= len(self.vehicle.thrusters):
            raise ValueError(f"unknown channel {name!r}")
        return self.thruster_channel(m.group(1), int(m.group(2)) - 1)


def compute_channels(vehicle: Vehicle, names: Sequence[str], Ua, Omega, volts, *,
                     inflow=None, x=None) -> list[jax.Array]:
    """The named channels (module docstring), each computed only if asked for.

    Args:
        vehicle: the vehicle (unbatched or batch-last).
        names: the channels wanted.
        Ua, Omega, volts: per-thruster duct flow [m/s], propeller rate [rad/s] and voltage [V],
            each indexable by the vehicle's thruster index k (0-based) to an array of shape
            (*batch) (time as a batch axis): rows of a free state, or {k: array} for the
            thrusters on a stand.
        inflow: the imposed inflow U_k of each thruster (the stand), indexable like ``Ua``;
            None: from the body motion.
        x: the free state, component-major (12 + 2n, *batch), needed by the body channels
            and ``inflow<k>`` without an imposed inflow; ``volts`` is then the (n, *batch)
            array.

    Returns:
        The channels' values, in the order of ``names``.

    Raises:
        ValueError: an unknown name, or a body channel without a state.
    """
    return _compute(_Sources(vehicle, Ua, Omega, volts, inflow=inflow, x=x), names)


def _compute(src: _Sources, names: Sequence[str]) -> list[jax.Array]:
    if any(c in ("udot", "vdot", "wdot", "ax", "ay", "az") for c in names):
        src.evaluation()  # first, so that what it computes on the way is not computed again
    return [src.channel(c) for c in names]


def state_channels(vehicle: Vehicle, x, volts, names: Sequence[str]) -> list[jax.Array]:
    """The named channels of free states: x (12 + 2n, *batch), volts (n, *batch) (time or a
    sweep's variants as batch axes)."""
    s = st.split(x)
    return _compute(_Sources(vehicle, s.Ua, s.Omega, volts, x=x, state=s), names)


def bench_channels(vehicle: Vehicle, thrusters: Sequence[int], z, inputs,
                   names: Sequence[str]) -> list[jax.Array]:
    """The named thruster channels of thrusters on the stand (:mod:`auvjax.stand`'s layout).

    Args:
        thrusters: the vehicle's indices (0-based) of the m thrusters, in the state's order.
        z: states [Ua_1, Omega_1, ..., Ua_m, Omega_m], shape (2m, *batch).
        inputs: [V_1, ..., V_m, U_1, ..., U_m], shape (2m, *batch); ``inflow<k>`` is U_k.
    """
    m = len(thrusters)
    Ua = {k: z[2 * i] for i, k in enumerate(thrusters)}
    Omega = {k: z[2 * i + 1] for i, k in enumerate(thrusters)}
    volts = {k: inputs[i] for i, k in enumerate(thrusters)}
    inflow = ({k: inputs[m + i] for i, k in enumerate(thrusters)}
              if any(c.startswith("inflow") for c in names) else {})
    return compute_channels(vehicle, names, Ua, Omega, volts, inflow=inflow)


@partial(jax.jit, static_argnames="names")
def _time_major_channels(vehicle: Vehicle, x, volts, names: tuple) -> dict[str, jax.Array]:
    xs = x.T  # (S, T): time as the batch axis
    values = state_channels(vehicle, xs, volts.T, names)
    return {c: jnp.broadcast_to(v, xs.shape[1:]) for c, v in zip(names, values, strict=True)}


def channels(vehicle: Vehicle, x: jax.Array, volts: jax.Array,
             names: Sequence[str] | None = None) -> dict[str, jax.Array]:
    """Channels of a run as JAX arrays of shape (T,) (traceable: for figures of a run computed
    inside ``jit``, ``jacfwd`` and fits). x: states (T, 12 + 2n); volts (T, n); names: the
    channels wanted (default every one, :func:`channel_names`)."""
    names = channel_names(vehicle.n_thrusters) if names is None else names
    return _time_major_channels(vehicle, x, volts, tuple(names))


def outputs(vehicle: Vehicle, traj: Trajectory) -> dict[str, np.ndarray]:
    """Every channel of a trajectory, as numpy arrays of shape (T,), plus ``t``."""
    d = channels(vehicle, traj.x, traj.volts)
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
