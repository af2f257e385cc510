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
    "geared",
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
    lift = c.qL * (c.s2p * diff + c.c2p * UaUp2)  # 1/2 rho A CL V^2 sin(2 alpha_e)
    drag = c.qD * (Ua2 + Up2 + c.c2p * diff - c.s2p * UaUp2)  # 1/2 rho A CD V^2 (1 - cos 2a_e)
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


def bollard(th: Thruster, rho, volts, inflow=0.0, iterations: int = 60):
    """Steady state (Ua, Omega) of a thruster at constant voltage and inflow, by Newton's method.

    Solves Uadot = Omegadot = 0 (vehicle held, thruster sees inflow U). Starts from the
    no-load motor speed; converges quadratically for the AUViking map.

    Returns:
        (Ua, Omega, T, tau_L, current), each shaped like ``volts``.
    """
    c = coefficients(th, rho)
    volts = jnp.asarray(volts, dtype=jnp.result_type(float))
    inflow = jnp.broadcast_to(jnp.asarray(inflow, volts.dtype), volts.shape)

    def residual(z, v, u):
        Uad, Omd, _, _ = thruster_derivative(z[0], z[1], u, v, c)
        return jnp.stack([Uad, Omd])

    def solve(v, u):
        sgn = jnp.where(v >= 0, 1.0, -1.0)
        z0 = jnp.stack([u + 0.1 * sgn, c.K2 * v / c.K1 * 0.8])

        def body(_, z):
            J = jax.jacfwd(residual)(z, v, u)
            return z - jnp.linalg.solve(J, residual(z, v, u))

        return jax.lax.fori_loop(0, iterations, body, z0)

    z = jax.vmap(solve)(volts.ravel(), inflow.ravel())
    Ua, Om = z[:, 0].reshape(volts.shape), z[:, 1].reshape(volts.shape)
    T, Fp = propeller_forces(Ua, Om, c)
    return Ua, Om, T, c.up_per_omega * Fp, motor_current(volts, Om, th)
