"""The state derivative of model.md: each force against its formula, energy, gradients at rest."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import dynamics, kinematics, state
from auvjax.fields import set_values
from auvjax.solvers import rk_step
from auvjax.vehicle_file import load_vehicle

V = load_vehicle("auviking")
L, W, H = 0.5969, 0.4445, 0.14605
m = 32.0
Xu, Yv, Zw, Kp, Mq, Nr = 14.893, 18.600, 121.14, 2.6775, 3.6615, 0.7975
Ixx, Iyy, Izz = 0.58376, 1.00699, 1.47699
KD = [0.5 * 1000 * a * 1.07 for a in (0.064919, 0.087177, 0.265322)]  # 1/2 rho A Cd


def body_state(u=(0, 0, 0), omega=(0, 0, 0), angles=(0, 0, 0), thr=(0.0,) * 6, pos=(0, 0, 0)):
    """A state from body velocities and rates (mapped to the inertial state)."""
    tr = kinematics.trig(*jnp.asarray(angles, float))
    R = np.array(kinematics.rotation(tr))
    T = np.array(kinematics.euler_rate_map(tr))
    x = np.concatenate([R @ np.asarray(u, float), T @ np.asarray(omega, float), pos, angles, thr])
    return jnp.asarray(x)


def body_accel(x, vehicle=V, volts=(0.0, 0.0, 0.0)):
    ev = dynamics.evaluate(x, dynamics.coefficients(vehicle), jnp.asarray(volts))
    return np.array(ev.vdot_B), np.array(ev.omegadot_B), ev


def test_rest_state_is_an_equilibrium():
    xdot = dynamics.state_derivative(state.zeros(3), V, jnp.zeros(3))
    np.testing.assert_array_equal(xdot, 0.0)


def test_surge_drag_at_fore_cp_pitches_the_nose_up():
    """F_x = -1/2 rho A Cd u|u| at cp_pos[0] = (L/2, 0, -1 in): M_y = r_z F_x > 0 (eq. 14)."""
    u = 0.8
    vd, wd, _ = body_accel(body_state(u=(u, 0, 0)))
    Fx = -KD[0] * u * u
    assert vd[0] == pytest.approx(Fx / (m + Xu), rel=1e-12)
    assert wd[1] == pytest.approx(-0.0254 * Fx / (Iyy + Mq), rel=1e-12)
    np.testing.assert_allclose([vd[1], vd[2], wd[0], wd[2]], 0.0, atol=1e-15)
    # backwards, the drag acts at the aft face centre (on the x axis): no moment
    vd, wd, _ = body_accel(body_state(u=(-u, 0, 0)))
    assert vd[0] == pytest.approx(-Fx / (m + Xu), rel=1e-12)
    np.testing.assert_allclose(wd, 0.0, atol=1e-15)


@pytest.mark.parametrize(
    "axis, M_tot, cp", [(1, m + Yv, (0, W / 2, 0)), (2, m + Zw, (0, 0, H / 2))]
)
def test_sway_and_heave_drag(axis, M_tot, cp):
    u = [0.0, 0.0, 0.0]
    u[axis] = 0.5
    vd, wd, _ = body_accel(body_state(u=u))
    assert vd[axis] == pytest.approx(-KD[axis] * 0.25 / M_tot, rel=1e-12)
    np.testing.assert_allclose(wd, 0.0, atol=1e-14)  # face centres on the axis of the force


def test_cp_moment_for_an_off_axis_centre_of_pressure():
    veh = set_values(V, {"drag.cp_neg[1][0]": 0.1})  # port face CP 10 cm forward of the CG
    vd, wd, _ = body_accel(body_state(u=(0, -0.5, 0)), veh)
    Fy = KD[1] * 0.25  # moving to port: drag to starboard, +y
    # M = r x F = (0.1, -W/2, 0) x (0, Fy, 0) = (0, 0, 0.1 Fy)
    assert wd[2] == pytest.approx(0.1 * Fy / (Izz + Nr), rel=1e-12)


@pytest.mark.parametrize("i, I_tot, K", [(0, Ixx + Kp, 0.97240), (1, Iyy + Mq, 1.81121),
                                         (2, Izz + Nr, 0.44990)])
def test_rotational_drag_eq15(i, I_tot, K):
    w = [0.0, 0.0, 0.0]
    w[i] = -0.6
    _, wd, _ = body_accel(body_state(omega=w))
    assert wd[i] == pytest.approx(K * 0.36 / I_tot, rel=1e-12)


def test_optional_linear_damping_adds_minus_k_times_velocity():
    """drag.linear (F_i = -X_u nu_i at the CG) and drag.rotational_linear (M_i = -K_p w_i):
    absent, nothing changes (model.md); present, the acceleration changes by exactly that."""
    import dataclasses

    lin, rlin = np.array([3.0, 4.0, 5.0]), np.array([0.2, 0.3, 0.4])
    dr = dataclasses.replace(V.drag, linear=jnp.asarray(lin), rotational_linear=jnp.asarray(rlin))
    V2 = dataclasses.replace(V, drag=dr)
    x = body_state(u=(0.4, -0.3, 0.2), omega=(0.5, -0.2, 0.3), angles=(0.1, -0.2, 0.3))
    vd, wd, _ = body_accel(x)
    vd2, wd2, _ = body_accel(x, V2)
    np.testing.assert_allclose(vd2 - vd, -lin * [0.4, -0.3, 0.2] / [m + Xu, m + Yv, m + Zw],
                               rtol=1e-12)
    I_tot = np.asarray(V.body.inertia) + np.diag([Kp, Mq, Nr])
    np.testing.assert_allclose(wd2 - wd, np.linalg.solve(I_tot, -rlin * [0.5, -0.2, 0.3]),
                               rtol=1e-10)


def test_restoring_moment_rights_the_vehicle():
    """CB 2 cm above the CG: qdot = -h B sin(theta) / (Iyy + M_q); pdot likewise in roll."""
    B, h = 313.92, 0.02
    _, wd, _ = body_accel(body_state(angles=(0, 0.3, 0)))
    assert wd[1] == pytest.approx(-h * B * np.sin(0.3) / (Iyy + Mq), rel=1e-12)
    _, wd, _ = body_accel(body_state(angles=(-0.2, 0, 0)))
    assert wd[0] == pytest.approx(-h * B * np.sin(-0.2) * np.cos(0) / (Ixx + Kp), rel=1e-12)


def test_net_weight_acts_down_in_the_inertial_frame():
    veh = set_values(V, {"body.buoyancy": 300.0, "body.center_of_buoyancy[2]": 0.0})
    x = body_state(angles=(0.4, -0.3, 1.1))
    xdot = dynamics.state_derivative(x, veh, jnp.zeros(3))
    a_I = np.array(xdot[state.VEL])
    W = 32 * 9.81
    # the rigid body has different added mass per axis, so compare the body-frame force
    R = np.array(kinematics.rotation(kinematics.trig(*x[state.ANGLES])))
    a_B = R.T @ a_I
    F_B = a_B * np.array([m + Xu, m + Yv, m + Zw])
    np.testing.assert_allclose(R @ F_B, [0, 0, W - 300.0], atol=1e-10)


def test_port_thrust_yaws_to_starboard_and_inflow_sees_rotation():
    """Port at y = -0.25 pushing +x: F_x = T, M_z = 0.25 T; U = d.(v + w x r) = u + 0.25 r."""
    x = body_state(u=(0.2, 0, 0), omega=(0, 0, 0.0), thr=(1.0, 150.0, 0, 0, 0, 0))
    vd, wd, ev = body_accel(x)
    T = float(ev.thrust[0])
    assert T > 0
    assert wd[2] == pytest.approx(0.25 * T / (Izz + Nr), rel=1e-12)
    Fx = (m + Xu) * vd[0]
    assert Fx == pytest.approx(T - KD[0] * 0.04, rel=1e-12)
    x = body_state(u=(0.2, 0, 0), omega=(0, 0, 0.4), thr=(1.0, 150.0, 0, 0, 0, 0))
    _, _, ev = body_accel(x)
    assert float(ev.inflow[0]) == pytest.approx(0.2 + 0.25 * 0.4, rel=1e-12)
    assert float(ev.inflow[1]) == pytest.approx(0.2 - 0.25 * 0.4, rel=1e-12)
    assert float(ev.inflow[2]) == pytest.approx(0.0, abs=1e-15)  # vertical: d = z, w = 0


def test_coriolis_with_full_inertia():
    """C_RB nu = (m w x v, w x I w) with a non-diagonal inertia and nothing else acting."""
    I = np.array([[0.6, 0.05, -0.02], [0.05, 1.0, 0.03], [-0.02, 0.03, 1.5]])
    veh = set_values(V, {"drag.cd[0]": 0.0, "drag.cd[1]": 0.0, "drag.cd[2]": 0.0,
                         "drag.rotational[0]": 0.0, "drag.rotational[1]": 0.0,
                         "drag.rotational[2]": 0.0, "body.center_of_buoyancy[2]": 0.0,
                         "body.inertia[0][1]": 0.05, "body.inertia[0][2]": -0.02,
                         "body.inertia[1][2]": 0.03, "body.inertia[0][0]": 0.6,
                         "body.inertia[1][1]": 1.0, "body.inertia[2][2]": 1.5})
    v, w = np.array([0.3, -0.2, 0.1]), np.array([0.2, 0.5, -0.4])
    vd, wd, _ = body_accel(body_state(u=v, omega=w, angles=(0.1, 0.2, 0.3)), veh)
    np.testing.assert_allclose(vd * np.array([m + Xu, m + Yv, m + Zw]), -m * np.cross(w, v),
                               atol=1e-13)
    np.testing.assert_allclose((I + np.diag([Kp, Mq, Nr])) @ wd, -np.cross(w, I @ w), atol=1e-13)


def test_map_back_eqs_7_8():
    """xdot[VEL] = R (w x v + vdot), xdot[RATES] = Tdot w + T wdot, and the kinematic rows."""
    x = body_state(u=(0.4, 0.1, -0.2), omega=(0.1, -0.3, 0.2), angles=(0.2, -0.4, 0.7),
                   thr=(0.8, 120.0, -0.3, -60.0, 0.2, 40.0))
    c = dynamics.coefficients(V)
    volts = jnp.array([6.0, -3.0, 2.0])
    ev = dynamics.evaluate(x, c, volts)
    f = lambda x: dynamics.derivative(x, c, volts)
    s = state.split(x)
    np.testing.assert_array_equal(ev.xdot[state.POS], s.vel)
    np.testing.assert_array_equal(ev.xdot[state.ANGLES], s.rates)

    def body(x):
        tr = kinematics.trig(*x[state.ANGLES])
        R = kinematics.rotation(tr)
        return jnp.concatenate([jnp.array(kinematics.matTvec(R, tuple(x[state.VEL]))),
                                jnp.array(kinematics.matvec(kinematics.euler_rate_map_inv(tr),
                                                            tuple(x[state.RATES])))])

    # d/dt (v_B, w_B) along xdot must equal (vdot_B, omegadot_B)
    nudot = jax.jvp(body, (x,), (f(x),))[1]
    np.testing.assert_allclose(nudot, np.concatenate([ev.vdot_B, ev.omegadot_B]), rtol=1e-12,
                               atol=1e-13)


def test_kinetic_energy_conserved_without_drag_thrusters_or_restoring_moment():
    """E = 1/2 v (M + M_A) v + 1/2 w (I + M_A) w is invariant under the rigid-body terms alone."""
    from auvjax.fields import expand_paths
    from auvjax.vehicle import Vehicle

    veh = set_values(V, {p: 0.0 for p in expand_paths(V, "drag.cd,drag.rotational,"
                                                         "body.center_of_buoyancy")})
    veh = Vehicle(name="no thrusters", rho=veh.rho, g=veh.g, body=veh.body, drag=veh.drag,
                  thrusters=())
    veh = set_values(veh, {"body.inertia[0][1]": 0.04, "body.inertia[1][2]": -0.03})
    c = dynamics.coefficients(veh)
    I = np.array(veh.body.inertia)
    Mlin = np.array([m + Xu, m + Yv, m + Zw])
    Mrot = I + np.diag([Kp, Mq, Nr])

    def energy(x):
        _, _, ev = body_accel(x, veh, ())
        v, w = np.array(ev.v_B), np.array(ev.omega_B)
        return 0.5 * v @ (Mlin * v) + 0.5 * w @ Mrot @ w

    x = body_state(u=(0.5, -0.2, 0.15), omega=(0.4, 0.3, -0.6), angles=(0.1, 0.2, -0.3),
                   thr=())
    E0 = energy(x)
    step = jax.jit(lambda x: rk_step(lambda y, u: dynamics.derivative(y, c, u), x, 1e-3,
                                      jnp.zeros(0), jnp.zeros(0), jnp.zeros(0)))
    for _ in range(3000):
        x = step(x)
    assert abs(energy(x) - E0) / E0 < 1e-9
    assert abs(float(x[state.ANGLES][1])) < 1.5  # it tumbled but stayed clear of the singularity


@pytest.mark.slow
def test_derivative_is_finite_with_finite_gradients_at_rest():
    """All-zero state (props stopped, no flow): value 0, and d/dx, d/dparams finite and equal to
    central finite differences (the plain sqrt / atan2 would give NaN here).

    At rest the quadratic terms (u|u|, the map's V^2 forces) make the central difference
    differ from the derivative by O(h): the error must fall in proportion to h.
    """
    x0 = state.zeros(3)
    volts = jnp.zeros(3)
    f = lambda x, veh: dynamics.state_derivative(x, veh, volts)
    J, Jv = jax.jacfwd(f, argnums=(0, 1))(x0, V)
    for leaf in jax.tree.leaves((J, Jv)):
        assert np.all(np.isfinite(np.asarray(leaf)))
    gv = jax.grad(lambda veh: jnp.sum(f(x0, veh) * jnp.arange(1.0, 19.0)))(V)
    for leaf in jax.tree.leaves(gv):
        assert np.all(np.isfinite(np.asarray(leaf)))

    def fd(h):
        return np.stack([(f(x0.at[i].add(h), V) - f(x0.at[i].add(-h), V)) / (2 * h)
                         for i in range(18)], axis=1)

    err = [np.abs(fd(h) - J).max() for h in (1e-5, 1e-6, 1e-7)]
    assert err[2] < 1e-4
    assert 5 < err[0] / err[1] < 20 and 5 < err[1] / err[2] < 20


@pytest.mark.slow
def test_full_jacobian_matches_finite_differences_at_a_moving_state():
    x = body_state(u=(0.4, 0.1, -0.2), omega=(0.1, -0.3, 0.2), angles=(0.2, -0.4, 0.7),
                   thr=(0.8, 120.0, -0.3, -60.0, 0.2, 40.0))
    volts = jnp.array([6.0, -3.0, 2.0])
    f = lambda x: dynamics.state_derivative(x, V, volts)
    J = jax.jacfwd(f)(x)
    h = 1e-6
    fd = np.stack([(f(x.at[i].add(h)) - f(x.at[i].add(-h))) / (2 * h) for i in range(18)], axis=1)
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-5)


@pytest.mark.slow
def test_batch_last_equals_per_sample_and_vmap():
    rng = np.random.default_rng(3)
    X = jnp.asarray(
        rng.normal(size=(18, 5)) * np.array([0.3] * 6 + [1] * 6 + [0.5, 80] * 3)[:, None]
    )
    Vv = jnp.asarray(rng.uniform(-12, 12, size=(3, 5)))
    from auvjax.fields import batch_vehicle

    cds = jnp.array([0.8, 1.0, 1.07, 1.2, 1.5])
    bv = batch_vehicle(V, {"drag.cd[0]": cds})
    batched = dynamics.state_derivative(X, bv, Vv)
    for b in range(5):
        one = dynamics.state_derivative(X[:, b], set_values(V, {"drag.cd[0]": cds[b]}), Vv[:, b])
        np.testing.assert_allclose(batched[:, b], one, rtol=1e-13, atol=1e-13)
    vm = jax.vmap(
        lambda x, u, cd: dynamics.state_derivative(x, set_values(V, {"drag.cd[0]": cd}), u),
        in_axes=(1, 1, 0), out_axes=1,
    )(X, Vv, cds)
    np.testing.assert_allclose(vm, batched, rtol=1e-13, atol=1e-13)
