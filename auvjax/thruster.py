"""Healey et al. four-quadrant thruster (seed eqs. 18-34, model.md "Thruster").

Per thruster, two states: the duct flow speed Ua [m/s] and the propeller rate Omega [rad/s].

- Motor (eq. 18): Omegadot = -K1 Omega + K2 V - Kh tau_L, tau_L = 0.7 R F_p (eq. 30).
- Fluid (eqs. 31-34): K3 Uadot = -K4 (Ua - U)|Ua - U| + T, K3 = rho A L gamma, K4 = rho A dbeta,
  with U the vehicle's velocity at the thruster along its axis.
- Propeller map (eqs. 22-29): Up = 0.7 R Omega, V^2 = Ua^2 + Up^2, theta_f = atan2(Ua, Up),
  alpha_e = (pi/2 - p) - theta_f, Lift = 1/2 rho V^2 A CLmax sin(2 alpha_e),
  Drag = 1/2 rho V^2 A CDmax (1 - cos(2 alpha_e)), T = Lift cos theta_f - Drag sin theta_f,
  F_p = Lift sin theta_f + Drag cos theta_f.

The map is evaluated in its exact algebraic form (performance.md): with c = cos theta_f = Up/V
and s = sin theta_f = Ua/V,

    V^2 sin(2 alpha_e)       = sin 2p (Up^2 - Ua^2) + cos 2p (2 Ua Up)
    V^2 (1 - cos(2 alpha_e)) = V^2 + cos 2p (Up^2 - Ua^2) - sin 2p (2 Ua Up)

so Lift and Drag are quadratics in (Ua, Up) and T, F_p are cubics times one reciprocal square
root 1/V. It equals the atan2 form in all four quadrants (tests: 1e-12), needs no atan2, and is
odd: T(-Ua, -Omega) = -T(Ua, Omega). 1/V is guarded with the double-``where`` pattern so that
value and gradient are 0, not NaN, at rest (Ua = Omega = 0), where every force is 0.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from auvjax.vehicle import Thruster

__all__ = [
    "ThrusterCoefficients",
    "coefficients",
    "propeller_forces",
    "propeller_forces_atan2",
    "thruster_derivative",
    "motor_constants",
    "motor_current",
    "bollard",
    "steady_state",
    "geared",
    "U_BLEND",
]


class ThrusterCoefficients(NamedTuple):
    """Derived constants of one thruster (each an array, scalar or batch-shaped)."""

    r: tuple  # position r_k [m] (3 components)
    d: tuple  # unit direction d_k (3 components)
    rxd: tuple  # r_k x d_k: moment arm of a unit thrust [m]
    up_per_omega: jax.Array  # 0.7 R [m]: Up = 0.7 R Omega; also tau_L = 0.7 R F_p
    qL: jax.Array  # 1/2 rho A CLmax [kg/m]
    qD: jax.Array  # 1/2 rho A CDmax [kg/m]
    s2p: jax.Array  # sin(2 p)
    c2p: jax.Array  # cos(2 p)
    K1: jax.Array
    K2: jax.Array
    Kh: jax.Array
    inv_K3: jax.Array  # 1 / K3 = 1 / (rho A L gamma) [1/kg]
    K4: jax.Array  # rho A dbeta [kg/m]
    qL_rev: jax.Array | None = None  # 1/2 rho A CLmax_reverse (None: symmetric map)
    qD_rev: jax.Array | None = None


# Width of the blend between the forward and the reverse blade coefficients of an asymmetric
# map, in Up = 0.7 R Omega [m/s]: w = (1 + tanh(Up / U_BLEND)) / 2 is 1 forward, 0 in reverse,
# smooth (and NaN-free) through Omega = 0 (0.01 m/s is 4 rad/s for the T200's propeller).
U_BLEND = 0.01


def coefficients(th: Thruster, rho) -> ThrusterCoefficients:
    """Derived constants of a thruster in fluid of density ``rho``."""
    r = (th.position[0], th.position[1], th.position[2])
    d = (th.direction[0], th.direction[1], th.direction[2])
    rxd = (r[1] * d[2] - r[2] * d[1], r[2] * d[0] - r[0] * d[2], r[0] * d[1] - r[1] * d[0])
    half_rho_A = 0.5 * rho * th.duct_area
    return ThrusterCoefficients(
        r=r,
        d=d,
        rxd=rxd,
        up_per_omega=0.7 * th.radius,
        qL=half_rho_A * th.cl_max,
        qD=half_rho_A * th.cd_max,
        s2p=jnp.sin(2.0 * th.pitch),
        c2p=jnp.cos(2.0 * th.pitch),
        K1=th.K1,
        K2=th.K2,
        Kh=th.Kh,
        inv_K3=1.0 / (rho * th.duct_area * th.duct_length * th.gamma),
        K4=rho * th.duct_area * th.dbeta,
        qL_rev=half_rho_A * th.cl_max_reverse if th.asymmetric else None,
        qD_rev=half_rho_A * th.cd_max_reverse if th.asymmetric else None,
    )


def _safe_inv_sqrt(x):
    """1/sqrt(x) for x > 0, and 0 (value and gradient) where x is at or near 0.

    Below eps^2 of the dtype the true forces (of order V^2) are far below rounding, and
    d(x^-1/2)/dx would overflow, so the branch is cut there.
    """
    tiny = jnp.finfo(jnp.result_type(x)).eps ** 2
    ok = x > tiny
    return jnp.where(ok, jax.lax.rsqrt(jnp.where(ok, x, 1.0)), 0.0)


def propeller_forces(Ua, Omega, c: ThrusterCoefficients):
    """Thrust T [N] and blade force F_p [N] from the four-quadrant map (algebraic form).

    Args:
        Ua: duct flow speed [m/s]; Omega: propeller rate [rad/s] (any common shape).
        c: the thruster's coefficients.

    Returns:
        (T, F_p), each of the broadcast shape.
    """
    Up = c.up_per_omega * Omega
    Ua2, Up2, UaUp2 = Ua * Ua, Up * Up, 2.0 * Ua * Up
    diff = Up2 - Ua2
    qL, qD = c.qL, c.qD
    if c.qL_rev is not None:  # asymmetric map: reverse coefficients blended in for Omega < 0
        w = 0.5 * (1.0 + jnp.tanh(Up / U_BLEND))
        qL = c.qL_rev + w * (c.qL - c.qL_rev)
        qD = c.qD_rev + w * (c.qD - c.qD_rev)
    lift = qL * (c.s2p * diff + c.c2p * UaUp2)  # 1/2 rho A CL V^2 sin(2 alpha_e)
    drag = qD * (Ua2 + Up2 + c.c2p * diff - c.s2p * UaUp2)  # 1/2 rho A CD V^2 (1 - cos 2a_e)
    inv_V = _safe_inv_sqrt(Ua2 + Up2)
    T = (lift * Up - drag * Ua) * inv_V  # Lift cos(theta_f) - Drag sin(theta_f)
    Fp = (lift * Ua + drag * Up) * inv_V  # Lift sin(theta_f) + Drag cos(theta_f)
    return T, Fp


def propeller_forces_atan2(Ua, Omega, th: Thruster, rho):
    """The same map in model.md's atan2 form (reference for tests; not gradient-safe at rest)."""
    Up = 0.7 * th.radius * Omega
    V2 = Ua**2 + Up**2
    theta_f = jnp.arctan2(Ua, Up)
    alpha_e = (jnp.pi / 2 - th.pitch) - theta_f
    q = 0.5 * rho * V2 * th.duct_area
    lift = q * th.cl_max * jnp.sin(2 * alpha_e)
    drag = q * th.cd_max * (1 - jnp.cos(2 * alpha_e))
    T = lift * jnp.cos(theta_f) - drag * jnp.sin(theta_f)
    Fp = lift * jnp.sin(theta_f) + drag * jnp.cos(theta_f)
    return T, Fp


def thruster_derivative(Ua, Omega, U, volts, c: ThrusterCoefficients):
    """(Uadot, Omegadot, T, F_p) of one thruster (eqs. 18, 30-34).

    Args:
        Ua, Omega: thruster state; U: inflow speed along the thruster axis [m/s];
        volts: applied voltage [V]; c: coefficients.
    """
    T, Fp = propeller_forces(Ua, Omega, c)
    tau_L = c.up_per_omega * Fp
    Omegadot = -c.K1 * Omega + c.K2 * volts - c.Kh * tau_L
    dU = Ua - U
    Uadot = (T - c.K4 * dU * jnp.abs(dU)) * c.inv_K3
    return Uadot, Omegadot, T, Fp


def motor_constants(th: Thruster):
    """Kb = Km = K1/K2 [V s/rad], J = 1/Kh [kg m^2], Ra = Km / (K2 J) [ohm] (model.md)."""
    Kb = th.K1 / th.K2
    J = 1.0 / th.Kh
    Ra = Kb / (th.K2 * J)
    return Kb, J, Ra


def motor_current(volts, Omega, th: Thruster):
    """Armature current I = (V - Kb Omega) / Ra [A]."""
    Kb, _, Ra = motor_constants(th)
    return (volts - Kb * Omega) / Ra


def geared(th: Thruster, ratio) -> Thruster:
    """The thruster with an ideal reduction gear between motor and propeller.

    ``ratio`` is motor turns per propeller turn. Seen at the propeller shaft, the motor's
    back-emf and torque constants become ratio Kb and ratio Km and its rotor inertia
    ratio^2 J (eq. 18 lumps the propeller's inertia with the rotor's; the armature
    resistance Ra is unchanged). In eq. (18)'s constants, K1 = Kb Km / (Ra J) stays,
    K2 = Km / (Ra J) becomes K2 / ratio and Kh = 1 / J becomes Kh / ratio^2, so
    :func:`motor_constants` and :func:`motor_current` give the geared motor's Kb, J, Ra and
    current. Traceable in ``ratio``.
    """
    return dataclasses.replace(th, K2=th.K2 / ratio, Kh=th.Kh / ratio**2)


def steady_state(th: Thruster, rho, volts, inflow=0.0, iterations: int = 60):
    """The equilibrium (Ua, Omega) of a thruster's state equations at constant voltage and
    inflow: Uadot = Omegadot = 0 (eqs. 18, 31-34), vehicle held.

    Batched over every point at once (any common shape of ``volts`` and ``inflow``). Newton's
    method from the no-load motor speed, ``iterations`` steps, outside the derivative
    (``stop_gradient``); then one more Newton step taken with derivatives: at the converged
    point that step is zero and its derivative is exactly the implicit-function theorem's,
    dz/dp = -(dF/dz)^-1 dF/dp, so gradients cost one 2x2 solve per point and do not go through
    the iterations. At rest (V = U = 0, where dF/dz is singular in Ua) the answer is 0 with a
    zero, not NaN, derivative.

    Returns:
        (Ua, Omega), each of the broadcast shape.
    """
    c = coefficients(th, rho)
    volts = jnp.asarray(volts, dtype=jnp.result_type(float))
    shape = jnp.broadcast_shapes(volts.shape, jnp.shape(inflow))
    volts = jnp.broadcast_to(volts, shape)
    inflow = jnp.broadcast_to(jnp.asarray(inflow, volts.dtype), shape)

    def F(z, v, u, cc):
        Uad, Omd, _, _ = thruster_derivative(z[0], z[1], u, v, cc)
        return jnp.stack([Uad / cc.inv_K3, Omd])  # K3 Uadot: a force, no 1/K3 in dF/dz

    def jac(z, v, u, cc):
        Jm = jax.jacfwd(F)(z, v, u, cc)
        det = Jm[0, 0] * Jm[1, 1] - Jm[0, 1] * Jm[1, 0]
        singular = jnp.abs(det) <= 1e-300 + 1e-12 * jnp.abs(Jm[1, 1]) * jnp.abs(Jm).max()
        return jnp.where(singular, -jnp.eye(2, dtype=Jm.dtype), Jm)

    def solve(v, u):
        cs = jax.tree_util.tree_map(jax.lax.stop_gradient, c)
        vs, us = jax.lax.stop_gradient(v), jax.lax.stop_gradient(u)
        sgn = jnp.where(vs >= 0, 1.0, -1.0)
        z0 = jnp.stack([us + 0.1 * sgn, cs.K2 * vs / cs.K1 * 0.8])

        def body(_, z):
            return z - jnp.linalg.solve(jac(z, vs, us, cs), F(z, vs, us, cs))

        z = jax.lax.stop_gradient(jax.lax.fori_loop(0, iterations, body, z0))
        return z - jnp.linalg.solve(jax.lax.stop_gradient(jac(z, vs, us, cs)), F(z, v, u, c))

    z = jax.vmap(solve)(volts.ravel(), inflow.ravel())
    return z[:, 0].reshape(shape), z[:, 1].reshape(shape)


def bollard(th: Thruster, rho, volts, inflow=0.0, iterations: int = 60):
    """Steady state of a thruster at constant voltage and inflow (:func:`steady_state`).

    Returns:
        (Ua, Omega, T, tau_L, current), each shaped like ``volts``.
    """
    c = coefficients(th, rho)
    Ua, Om = steady_state(th, rho, volts, inflow, iterations)
    T, Fp = propeller_forces(Ua, Om, c)
    return Ua, Om, T, c.up_per_omega * Fp, motor_current(jnp.asarray(volts), Om, th)
