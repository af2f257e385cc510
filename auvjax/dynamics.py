"""The state derivative of model.md: 6-DOF rigid body + added mass + drag + restoring + thrusters.

All forces are expressed in the body frame at the CG, nu = (u, v, w, p, q, r):

    (M_RB + M_A) nudot = tau_thrusters + tau_drag + tau_restoring - C_RB(nu) nu

with M_RB = blockdiag(m I3, I), M_A = diag(X_udot, ..., N_rdot) (positive magnitudes),
C_RB nu = (m omega x v, omega x I omega) (seed eqs. 1-2). The state holds inertial velocities and
Euler rates (seed eq. 35); body quantities are derived, v_B = R^T v_I, omega_B = T^-1 betadot,
and accelerations map back with eqs. (7)-(8): a_I = R (omega x v_B + vdot_B),
betaddot = Tdot omega_B + T omegadot_B. A vehicle with ``attitude = "mrp"`` holds the body rates
and modified Rodrigues parameters in those slots instead (:mod:`auvjax.attitude`); the forces
are the same. Optional terms beyond model.md, each absent (and not computed) unless the vehicle
file has it: linear damping F_i = -X_u nu_i at the CG (``drag.linear``) and M_i = -K_p w_i
(``drag.rotational_linear``).

Everything is written per component over an optional trailing batch shape: a state of shape
(12 + 2n,) or (12 + 2n, B), vehicle leaves unbatched or with a trailing B (see
``vehicle.batch_vehicle``), voltages (n,) or (n, B). ``jax.vmap`` over the unbatched form also
works (style: one sample in, vmap outside); the batch-last form is the fast path on CPU.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from auvjax import attitude as att_
from auvjax import kinematics as kin
from auvjax import state as st
from auvjax import thruster as thr
from auvjax.vehicle import Vehicle

__all__ = [
    "Coefficients",
    "coefficients",
    "derivative",
    "state_derivative",
    "evaluate",
    "Evaluation",
    "thruster_rates",
    "inflow",
    "loads",
    "ThrusterLoads",
    "thruster_loads",
    "drag_loads",
    "restoring_loads",
    "coriolis_loads",
]


class Coefficients(NamedTuple):
    """Constants derived once from a vehicle (outside any time loop)."""

    m: jax.Array  # rigid mass [kg]
    inertia: tuple  # I, 3x3 components [kg m^2]
    inv_mass_lin: tuple  # 1 / (m + X_udot), 1 / (m + Y_vdot), 1 / (m + Z_wdot)
    inv_inertia_tot: tuple  # (I + diag(K_pdot, M_qdot, N_rdot))^-1, 3x3 components
    net_weight: jax.Array  # W - B [N], W = m g
    buoyancy: jax.Array  # B [N]
    r_B: tuple  # centre of buoyancy from the CG [m]
    kd: tuple  # 1/2 rho A_i Cd_i [kg/m]
    cp_pos: tuple  # 3x3: cp_pos[i] where F_i acts when nu_i > 0
    cp_neg: tuple  # 3x3: where F_i acts when nu_i < 0
    K_rot: tuple  # rotational drag K_i [N m s^2]
    thrusters: tuple  # ThrusterCoefficients per thruster
    lin: tuple | None = None  # linear damping X_u, Y_v, Z_w [N s/m] (None: no term)
    rot_lin: tuple | None = None  # linear rotational damping K_p, M_q, N_r [N m s]
    attitude: str = att_.EULER  # the state's attitude chart (static, a Python string)


def coefficients(vehicle: Vehicle) -> Coefficients:
    """Derive the constants of the dynamics from a (possibly batch-last) vehicle."""
    b, dr = vehicle.body, vehicle.drag
    I = kin.mat(b.inertia)
    Ma = b.added_mass
    I_tot = tuple(
        tuple(I[i][j] + (Ma[3 + i] if i == j else 0.0) for j in range(3)) for i in range(3)
    )
    return Coefficients(
        m=b.mass,
        inertia=I,
        inv_mass_lin=tuple(1.0 / (b.mass + Ma[i]) for i in range(3)),
        inv_inertia_tot=kin.inv3(I_tot),
        net_weight=b.mass * vehicle.g - b.buoyancy,
        buoyancy=b.buoyancy,
        r_B=kin.rows(b.center_of_buoyancy),
        kd=tuple(0.5 * vehicle.rho * dr.area[i] * dr.cd[i] for i in range(3)),
        cp_pos=kin.mat(dr.cp_pos),
        cp_neg=kin.mat(dr.cp_neg),
        K_rot=kin.rows(dr.rotational),
        thrusters=tuple(thr.coefficients(t, vehicle.rho) for t in vehicle.thrusters),
        lin=None if dr.linear is None else kin.rows(dr.linear),
        rot_lin=None if dr.rotational_linear is None else kin.rows(dr.rotational_linear),
        attitude=vehicle.attitude,
    )


class Evaluation(NamedTuple):
    """Everything one derivative evaluation computes (for post-processing)."""

    xdot: jax.Array  # (12 + 2n, *batch) state derivative
    v_B: tuple  # body velocity (u, v, w) [m/s]
    omega_B: tuple  # body rates (p, q, r) [rad/s]
    vdot_B: tuple  # body acceleration [m/s^2]
    omegadot_B: tuple  # body angular acceleration [rad/s^2]
    inflow: tuple  # U_k per thruster [m/s]
    thrust: tuple  # T_k per thruster [N]
    blade_force: tuple  # F_p per thruster [N]


def evaluate(x: jax.Array, c: Coefficients, volts: jax.Array) -> Evaluation:
    """Evaluate the model at state x under thruster voltages ``volts`` (n, *batch) [V].

    Stages: kinematics, thrusters, translational and rotational drag, restoring forces,
    rigid-body Coriolis, mass-matrix solve, map back to inertial rates (eqs. 7-8).
    """
    n = len(c.thrusters)
    if x.shape[0] != st.size(n):
        raise ValueError(
            f"state has {x.shape[0]} elements, expected {st.size(n)} for {n} thrusters"
        )
    if jnp.shape(volts)[:1] != (n,):
        raise ValueError(f"voltages have shape {jnp.shape(volts)}, expected ({n}, ...): one per "
                         f"thruster of the vehicle's {n}")
    vel_I, rates = kin.rows(x[st.VEL]), kin.rows(x[st.RATES])

    # Kinematics: body velocities from the inertial state (v_B = R^T v_I; omega_B = T^-1
    # betadot in the Euler chart, the rate slots themselves in the MRP chart).
    att = att_.attitude(c.attitude, rates, kin.rows(x[st.ANGLES]))
    R = att.R
    v, w = kin.body_velocities(R, vel_I, att.omega)
    s = st.split(x)

    # Loads at the CG in body axes, and the thrusters' own dynamics. For a batch they are
    # computed once into buffers: fused into each of the 18 output kernels instead, XLA
    # repeats them in every one (several times the arithmetic written; benchmarks/README.md).
    at_cg = lambda s, v, w, R, volts: loads(s, v, w, R, volts, c)
    F, M, th = kin.materialize(at_cg, s, v, w, R, volts) if x.ndim > 1 else at_cg(s, v, w, R, volts)

    # Solve (M_RB + M_A) nudot = tau (M_A diagonal: the linear block is diagonal).
    vdot = tuple(F[i] * c.inv_mass_lin[i] for i in range(3))
    wdot = kin.matvec(c.inv_inertia_tot, M)

    # Map back: a_I = R (omega x v + vdot); the rate and angle slots' derivatives (Euler:
    # betaddot = Tdot omega + T omegadot and betadot; MRP: omegadot and sigmadot).
    a_I = kin.matvec(R, kin.add(kin.cross(w, v), vdot))
    rates_dot = att_.rate_slots_dot(att, rates, wdot)
    angles_dot = att_.angle_slots_dot(att, rates)

    parts = [*a_I, *rates_dot, *vel_I, *angles_dot, *th.state_dot]
    xdot = jnp.stack(jnp.broadcast_arrays(*parts))
    return Evaluation(xdot, v, w, vdot, wdot, th.inflow, th.thrust, th.blade_force)


def thruster_rates(x_vehicle, c: Coefficients, volts):
    """g with g(z) the thrusters' own rates (Uadot_1, Omegadot_1, ..., Uadot_n, Omegadot_n)
    (2n, *batch) (eqs. 18, 31-34) at their states z = (Ua_1, Omega_1, ...) (2n, *batch),
    under voltages (n, *batch), at the inflow that the vehicle state x_vehicle (12, *batch)
    gives: the implicit part of the IMEX step (:mod:`auvjax.solvers`), whose whole state's
    rates are :func:`derivative`'s. The kinematics are computed once, not in every g(z)."""
    if x_vehicle.shape[0] != st.BODY:
        raise ValueError(f"vehicle state has {x_vehicle.shape[0]} elements, expected {st.BODY}")
    att = att_.attitude(c.attitude, kin.rows(x_vehicle[st.RATES]),
                        kin.rows(x_vehicle[st.ANGLES]))
    v, w = kin.body_velocities(att.R, kin.rows(x_vehicle[st.VEL]), att.omega)
    U = [inflow(tc, v, w) for tc in c.thrusters]

    def g(z):
        out = []
        for k, tc in enumerate(c.thrusters):
            out += thr.thruster_derivative(z[2 * k], z[2 * k + 1], U[k], volts[k], tc)[:2]
        return jnp.stack(jnp.broadcast_arrays(*out))

    return g


def inflow(tc: thr.ThrusterCoefficients, v_B, omega_B):
    """U = d . (v_B + omega_B x r): the water's speed along a thruster's axis [m/s]."""
    return kin.dot(tc.d, kin.add(v_B, kin.cross(omega_B, tc.r)))


class ThrusterLoads(NamedTuple):
    """What the thrusters give besides their force: per thruster the inflow U [m/s], thrust T
    [N] and blade force F_p [N], and their own rates."""

    inflow: tuple
    thrust: tuple
    blade_force: tuple
    state_dot: tuple  # (Uadot_1, Omegadot_1, ..., Uadot_n, Omegadot_n)


def loads(s: st.State, v, w, R, volts, c: Coefficients):
    """The loads (F, M) at the CG in body axes for the thruster states in ``s``, and the
    thrusters' :class:`ThrusterLoads`: thrust, drag, restoring and Coriolis terms, summed in
    that order (the stages below)."""
    F, M, th = thruster_loads(s, v, w, volts, c)
    F, M = drag_loads(F, M, v, w, c)
    F, M = restoring_loads(F, M, R, c)
    F, M = coriolis_loads(F, M, v, w, c)
    return F, M, th


def thruster_loads(s: st.State, v, w, volts, c: Coefficients):
    """Each thruster's inflow along its axis, propeller map, motor and duct dynamics (eqs.
    18-34), and its force and moment at the CG: (F, M, :class:`ThrusterLoads`)."""
    F = [0.0, 0.0, 0.0]
    M = [0.0, 0.0, 0.0]
    inflows, thrusts, blade, th_dot = [], [], [], []
    for k, tc in enumerate(c.thrusters):
        U = inflow(tc, v, w)
        Uadot, Omegadot, T, Fp = thr.thruster_derivative(s.Ua[k], s.Omega[k], U, volts[k], tc)
        for i in range(3):
            F[i] = F[i] + T * tc.d[i]
            M[i] = M[i] + T * tc.rxd[i]
        inflows.append(U)
        thrusts.append(T)
        blade.append(Fp)
        th_dot += [Uadot, Omegadot]
    return F, M, ThrusterLoads(tuple(inflows), tuple(thrusts), tuple(blade), tuple(th_dot))


def drag_loads(F, M, v, w, c: Coefficients):
    """(F, M) plus the translational drag (eq. 14) at the centre of pressure of the face
    meeting the flow, the rotational drag (eq. 15) and the optional linear damping (not in
    model.md; present only when the vehicle file has it)."""
    F, M = list(F), list(M)
    for i in range(3):
        Fi = -c.kd[i] * v[i] * jnp.abs(v[i])
        ahead = v[i] > 0
        cp = tuple(jnp.where(ahead, c.cp_pos[i][j], c.cp_neg[i][j]) for j in range(3))
        force = tuple(Fi if j == i else 0.0 for j in range(3))
        F[i] = F[i] + Fi
        M = list(kin.add(M, kin.cross(cp, force)))
    for i in range(3):
        M[i] = M[i] - c.K_rot[i] * w[i] * jnp.abs(w[i])
    if c.lin is not None:
        F = [F[i] - c.lin[i] * v[i] for i in range(3)]
    if c.rot_lin is not None:
        M = [M[i] - c.rot_lin[i] * w[i] for i in range(3)]
    return F, M


def restoring_loads(F, M, R, c: Coefficients):
    """(F, M) plus the restoring loads (model.md): f = R^T (0, 0, W - B) at the CG, buoyancy
    R^T (0, 0, -B) at r_B."""
    down_B = (R[2][0], R[2][1], R[2][2])  # R^T e_z: the inertial down axis in body axes
    F = list(kin.add(F, kin.scale(c.net_weight, down_B)))
    M = list(kin.add(M, kin.cross(c.r_B, kin.scale(-c.buoyancy, down_B))))
    return F, M


def coriolis_loads(F, M, v, w, c: Coefficients):
    """(F, M) plus the rigid-body Coriolis and centripetal terms (eqs. 1-2):
    -m omega x v and -omega x (I omega)."""
    F = kin.add(F, kin.scale(-c.m, kin.cross(w, v)))
    M = kin.add(M, kin.scale(-1.0, kin.cross(w, kin.matvec(c.inertia, w))))
    return F, M


def derivative(x: jax.Array, c: Coefficients, volts: jax.Array) -> jax.Array:
    """State derivative from precomputed :class:`Coefficients` (the integrator's hot path)."""
    return evaluate(x, c, volts).xdot


def state_derivative(x: jax.Array, vehicle: Vehicle, volts: jax.Array) -> jax.Array:
    """State derivative dx/dt of model.md.

    Args:
        x: state (12 + 2n, *batch) in seed eq. (35) order (``auvjax.state``).
        vehicle: parameters (leaves unbatched or with the same trailing batch axes).
        volts: thruster voltages (n, *batch) [V].

    Returns:
        dx/dt, shaped like x.
    """
    return derivative(x, coefficients(vehicle), jnp.asarray(volts))
