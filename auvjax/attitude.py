"""The attitude chart of the state: Bryant angles (model.md) or modified Rodrigues parameters.

The state (``auvjax.state``) holds 12 + 2n elements; what its rate and angle slots mean is the
vehicle's ``attitude`` (a static field of :class:`auvjax.vehicle.Vehicle`):

- ``euler`` (model.md, the seed's eq. 35; the default): x[3:6] are the Euler-angle rates
  betadot = (phidot, thetadot, psidot), x[9:12] the Bryant angles beta = (phi, theta, psi).
  Body rates omega_B = T^-1 betadot (eq. 6); T is singular at theta = +-90 deg, so a run that
  pitches through the vertical cannot be integrated in this chart.
- ``mrp``: x[3:6] are the body rates omega_B = (p, q, r) themselves and x[9:12] the modified
  Rodrigues parameters sigma = e tan(Phi / 4) of the body's rotation (axis e, angle Phi)
  relative to NED (Schaub & Junkins, Analytical Mechanics of Space Systems, 4th ed., sec.
  3.8): no singularity short of a full turn, and the integrator switches sigma to its shadow
  set -sigma / |sigma|^2 whenever |sigma| > 1 (:func:`canonical`), so |sigma| <= 1 always.
  For a vehicle that tumbles (the BlueROV's tank runs roll through 180 deg and pitch to 89
  deg). Every force is the same in both charts: they differ only in the kinematics.

The kinematics (component tuples, batch-friendly, as :mod:`auvjax.kinematics`):

    euler: R = R(beta) (eq. 4), omega_B = T^-1 betadot,
           d(betadot)/dt = Tdot omega_B + T omegadot_B (eq. 8)
    mrp:   R = I + (8 [s]^2 + 4 (1 - s.s) [s]) / (1 + s.s)^2  (R maps body to NED; [s] the
           cross-product matrix), sigmadot = 1/4 ((1 - s.s) I + 2 [s] + 2 s s^T) omega_B,
           d(omega_B)/dt = omegadot_B.

Both map the inertial velocity the same way, v_B = R^T v_I, a_I = R (omega x v_B + vdot_B).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from auvjax import kinematics as kin

__all__ = [
    "CHARTS",
    "EULER",
    "MRP",
    "Attitude",
    "attitude",
    "rate_slots_dot",
    "angle_slots_dot",
    "euler_angles",
    "canonical",
    "mrp_rotation",
    "mrp_from_euler",
    "euler_from_mrp",
    "state_from_euler",
    "state_to_euler",
]

EULER = "euler"
MRP = "mrp"
CHARTS = (EULER, MRP)


class Attitude(NamedTuple):
    """The kinematics of one state's attitude, computed once per derivative.

    Attributes:
        chart: ``euler`` or ``mrp`` (static).
        R: body-to-NED rotation (component rows).
        omega: body rates omega_B (p, q, r) [rad/s].
        angles: the angle slots (Bryant angles or sigma).
        trig: sin/cos of the Bryant angles (``euler`` only; None for ``mrp``).
    """

    chart: str
    R: tuple
    omega: tuple
    angles: tuple
    trig: kin.Trig | None


def _cross_matrix(s):
    """[s]: the cross-product matrix, [s] v = s x v."""
    zero = jnp.zeros_like(s[0] + s[1] + s[2])
    return ((zero, -s[2], s[1]), (s[2], zero, -s[0]), (-s[1], s[0], zero))


def mrp_rotation(s) -> tuple:
    """Body-to-NED rotation R of modified Rodrigues parameters s (3 components)."""
    ss = kin.dot(s, s)
    d = 1.0 / ((1.0 + ss) * (1.0 + ss))
    S = _cross_matrix(s)
    S2 = tuple(tuple(s[i] * s[j] - (ss if i == j else 0.0) for j in range(3)) for i in range(3))
    a = 4.0 * (1.0 - ss)
    return tuple(tuple((1.0 if i == j else 0.0) + d * (8.0 * S2[i][j] + a * S[i][j])
                       for j in range(3)) for i in range(3))


def _mrp_rate(s, w):
    """sigmadot = 1/4 ((1 - s.s) w + 2 s x w + 2 s (s.w))."""
    ss, sw = kin.dot(s, s), kin.dot(s, w)
    sxw = kin.cross(s, w)
    return tuple(0.25 * ((1.0 - ss) * w[i] + 2.0 * sxw[i] + 2.0 * s[i] * sw) for i in range(3))


def attitude(chart: str, rates, angles) -> Attitude:
    """The attitude kinematics of a state's rate and angle slots (component tuples)."""
    if chart == EULER:
        tr = kin.trig(*angles)
        return Attitude(chart, kin.rotation(tr), kin.matvec(kin.euler_rate_map_inv(tr), rates),
                        tuple(angles), tr)
    if chart == MRP:
        return Attitude(chart, mrp_rotation(angles), tuple(rates), tuple(angles), None)
    raise ValueError(f"attitude chart must be one of {CHARTS}, got {chart!r}")


def rate_slots_dot(att: Attitude, rates, omegadot):
    """Time derivative of the rate slots given the body angular acceleration: Tdot omega +
    T omegadot (eq. 8) for ``euler``, omegadot itself for ``mrp``."""
    if att.chart == EULER:
        return kin.add(kin.matvec(kin.euler_rate_map_dot(att.trig, rates), att.omega),
                       kin.matvec(kin.euler_rate_map(att.trig), omegadot))
    return tuple(omegadot)


def angle_slots_dot(att: Attitude, rates):
    """Time derivative of the angle slots: the Euler rates themselves for ``euler``, sigmadot
    for ``mrp``."""
    if att.chart == EULER:
        return tuple(rates)
    return _mrp_rate(att.angles, att.omega)


def _safe_hypot(a, b):
    """sqrt(a^2 + b^2) with a finite (zero) gradient where both are 0."""
    x = a * a + b * b
    ok = x > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, x, 1.0)), 0.0)


def _safe_atan2(y, x):
    """atan2 with a zero, not NaN, gradient at (0, 0) (only at gimbal lock here)."""
    ok = (x != 0) | (y != 0)
    return jnp.where(ok, jnp.arctan2(y, jnp.where(ok, x, 1.0)), 0.0)


def euler_angles(att: Attitude) -> tuple:
    """Bryant angles (phi, theta, psi) of the attitude [rad]: the slots themselves for
    ``euler``; for ``mrp`` from R (phi, psi in (-pi, pi], theta in [-pi/2, pi/2]; continuous
    in time only up to those wraps, see :func:`state_to_euler` for logs)."""
    if att.chart == EULER:
        return tuple(att.angles)
    R = att.R
    phi = _safe_atan2(R[2][1], R[2][2])
    theta = _safe_atan2(-R[2][0], _safe_hypot(R[2][1], R[2][2]))
    psi = _safe_atan2(R[1][0], R[0][0])
    return phi, theta, psi


def canonical(chart: str, angles):
    """The angle slots in their canonical set: unchanged for ``euler``; for ``mrp`` the shadow
    set -s / |s|^2 where |s| > 1 (the same rotation; keeps |s| <= 1, away from the
    parameters' singularity at a full turn)."""
    if chart != MRP:
        return angles
    s = jnp.asarray(angles)
    ss = jnp.sum(s * s, axis=0)
    far = ss > 1.0
    return jnp.where(far[None], -s / jnp.where(far, ss, 1.0)[None], s)


# ---- host-side conversions (numpy), for initial states and logs -----------------------------


def _rotation_np(phi, theta, psi) -> np.ndarray:
    t = kin.Trig(np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta), np.sin(psi),
                 np.cos(psi))
    return np.asarray(kin.rotation(t), dtype=np.float64)


def mrp_from_euler(phi, theta, psi) -> np.ndarray:
    """Modified Rodrigues parameters (3,) of the rotation with these Bryant angles, in the
    canonical set (|s| <= 1), via the quaternion of R (Shepperd's method)."""
    C = _rotation_np(float(phi), float(theta), float(psi)).T  # NED -> body
    tr = np.trace(C)
    cands = np.array([1 + tr, 1 + 2 * C[0, 0] - tr, 1 + 2 * C[1, 1] - tr, 1 + 2 * C[2, 2] - tr])
    i = int(np.argmax(cands))
    b = np.empty(4)
    b[i] = 0.5 * np.sqrt(cands[i])
    off = {  # Schaub & Junkins eq. (3.95): the other components from the largest one
        0: ((1, C[1, 2] - C[2, 1]), (2, C[2, 0] - C[0, 2]), (3, C[0, 1] - C[1, 0])),
        1: ((0, C[1, 2] - C[2, 1]), (2, C[0, 1] + C[1, 0]), (3, C[2, 0] + C[0, 2])),
        2: ((0, C[2, 0] - C[0, 2]), (1, C[0, 1] + C[1, 0]), (3, C[1, 2] + C[2, 1])),
        3: ((0, C[0, 1] - C[1, 0]), (1, C[2, 0] + C[0, 2]), (2, C[1, 2] + C[2, 1])),
    }[i]
    for j, v in off:
        b[j] = v / (4.0 * b[i])
    if b[0] < 0:
        b = -b
    return b[1:] / (1.0 + b[0])


def euler_from_mrp(s) -> np.ndarray:
    """Bryant angles (3,) of modified Rodrigues parameters s (host, numpy)."""
    R = np.asarray(mrp_rotation(tuple(np.asarray(s, np.float64))), dtype=np.float64)
    phi = np.arctan2(R[2, 1], R[2, 2])
    theta = np.arctan2(-R[2, 0], np.hypot(R[2, 1], R[2, 2]))
    return np.array([phi, theta, np.arctan2(R[1, 0], R[0, 0])])


def state_from_euler(x, chart: str) -> np.ndarray:
    """A state given in the ``euler`` chart (Euler rates and Bryant angles) in ``chart``."""
    x = np.array(x, dtype=np.float64)
    if chart == EULER:
        return x
    beta, betadot = x[9:12], x[3:6]
    t = kin.Trig(*(f(a) for a in beta for f in (np.sin, np.cos)))
    w = np.asarray(kin.matvec(kin.euler_rate_map_inv(t), tuple(betadot)), np.float64)
    x[3:6] = w
    x[9:12] = mrp_from_euler(*beta)
    return x


def state_to_euler(xs, chart: str) -> np.ndarray:
    """States (T, S) in ``chart`` as ``euler`` states: Bryant angles unwrapped in time (so that
    phi and psi are continuous, as the log format wants) and Euler rates (where cos(theta) is
    0 these are not finite: the Euler chart's own singularity)."""
    xs = np.array(xs, dtype=np.float64)
    if chart == EULER:
        return xs
    out = xs.copy()
    ang = np.stack([euler_from_mrp(s) for s in xs[:, 9:12]])
    ang[:, 0] = np.unwrap(ang[:, 0])
    ang[:, 2] = np.unwrap(ang[:, 2])
    for i, (a, w) in enumerate(zip(ang, xs[:, 3:6], strict=True)):
        t = kin.Trig(*(f(v) for v in a for f in (np.sin, np.cos)))
        with np.errstate(divide="ignore", invalid="ignore"):
            out[i, 3:6] = np.asarray(kin.matvec(kin.euler_rate_map(t), tuple(w)), np.float64)
    out[:, 9:12] = ang
    return out

