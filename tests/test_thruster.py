"""The Healey thruster (seed eqs. 18-34).

Map forms, symmetry, rest, bollard points, motor constants.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import thruster as thr
from auvjax.fields import set_values
from auvjax.vehicle_file import load_vehicle

V = load_vehicle("auviking")
TH = V.thrusters[0]
C = thr.coefficients(TH, V.rho)
RNG = np.random.default_rng(7)
# points in all four quadrants of (Ua, Omega), and on the axes
POINTS = np.concatenate([
    RNG.uniform([-3, -250], [3, 250], size=(40, 2)),
    [[1.2, 0.0], [-1.2, 0.0], [0.0, 150.0], [0.0, -150.0]],
])


def seed_form(Ua, Omega, th, rho):
    """Eqs. (22)-(29) as the seed codes them: atan(Ua/Up) and a switch on the sign of Omega."""
    Up = 0.7 * th.radius * Omega
    V2 = Ua**2 + Up**2
    base = np.pi / 2 if Omega >= 0 else 3 * np.pi / 2
    alpha = (base - th.pitch) - np.arctan(Ua / Up)
    lift = 0.5 * rho * V2 * th.duct_area * th.cl_max * np.sin(2 * alpha)
    drag = 0.5 * rho * V2 * th.duct_area * th.cd_max * (1 - np.cos(2 * alpha))
    theta = np.pi / 2 - th.pitch - alpha  # eq. (27)
    T = np.cos(theta) * lift - np.sin(theta) * drag  # eqs. (28)-(29)
    Fp = np.sin(theta) * lift + np.cos(theta) * drag
    return T, Fp


def test_algebraic_map_equals_atan2_form_in_all_quadrants():
    Ua, Om = jnp.asarray(POINTS[:, 0]), jnp.asarray(POINTS[:, 1])
    T, Fp = thr.propeller_forces(Ua, Om, C)
    T2, Fp2 = thr.propeller_forces_atan2(Ua, Om, TH, V.rho)
    np.testing.assert_allclose(T, T2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(Fp, Fp2, rtol=1e-12, atol=1e-12)


def test_atan2_form_equals_the_seeds_quadrant_switch():
    for Ua, Om in POINTS[:40]:  # Omega != 0 there (the seed's form divides by Up)
        T, Fp = thr.propeller_forces(jnp.asarray(Ua), jnp.asarray(Om), C)
        Ts, Fps = seed_form(Ua, Om, jax.tree.map(np.asarray, TH), float(V.rho))
        assert float(T) == pytest.approx(Ts, rel=1e-10, abs=1e-12)
        assert float(Fp) == pytest.approx(Fps, rel=1e-10, abs=1e-12)


def test_antisymmetry():
    Ua, Om = jnp.asarray(POINTS[:, 0]), jnp.asarray(POINTS[:, 1])
    T, Fp = thr.propeller_forces(Ua, Om, C)
    Tm, Fpm = thr.propeller_forces(-Ua, -Om, C)
    np.testing.assert_allclose(Tm, -T, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(Fpm, -Fp, rtol=1e-14, atol=1e-14)


def test_first_quadrant_signs():
    """Spinning forward at bollard pushes forward and loads the motor."""
    T, Fp = thr.propeller_forces(jnp.asarray(0.5), jnp.asarray(150.0), C)
    assert float(T) > 0 and float(Fp) > 0


def test_rest_is_zero_with_finite_gradients():
    def total(z, th):
        c = thr.coefficients(th, V.rho)
        Uad, Omd, T, Fp = thr.thruster_derivative(z[0], z[1], z[2], z[3], c)
        return Uad + Omd + T + Fp

    z0 = jnp.zeros(4)
    assert float(total(z0, TH)) == 0.0
    gz, gth = jax.grad(total, argnums=(0, 1))(z0, TH)
    for leaf in jax.tree.leaves((gz, gth)):
        assert np.all(np.isfinite(leaf))
    # at rest the map's forces are quadratic, so only the motor's linear terms remain:
    # d/dOmega = -K1, d/dV = K2 (eq. 18); d/dUa = d/dU = 0
    np.testing.assert_allclose(gz, [0.0, -float(TH.K1), 0.0, float(TH.K2)])
    # and the parameters that NaN in the plain atan2 form are finite here
    for name in ("gamma", "dbeta", "cl_max", "cd_max"):
        assert np.isfinite(float(getattr(gth, name)))


def test_gradient_matches_finite_differences_away_from_rest():
    def T_of(p):
        th = set_values(V, {"thrusters.port.cl_max": p[0], "thrusters.port.cd_max": p[1],
                            "thrusters.port.pitch": p[2]}).thrusters[0]
        return thr.propeller_forces(
            jnp.asarray(-0.7), jnp.asarray(120.0), thr.coefficients(th, V.rho)
        )[0]

    p = jnp.array([0.4524, 0.5085, 0.7])
    g = jax.grad(T_of)(p)
    h = 1e-6
    fd = [(T_of(p.at[i].add(h)) - T_of(p.at[i].add(-h))) / (2 * h) for i in range(3)]
    np.testing.assert_allclose(g, fd, rtol=1e-7)


def test_motor_constants_match_model_md():
    Kb, J, Ra = thr.motor_constants(TH)
    assert float(Kb) == pytest.approx(0.029201, rel=5e-5)
    assert float(J) == pytest.approx(5.2910e-5, rel=5e-5)
    assert float(Ra) == pytest.approx(0.49833, rel=5e-5)


# thruster-parameters.md: V, Ua, Omega, T, I, tau_L
BOLLARD = [
    (3, 0.680, 66.76, 2.108, 2.108, 0.062),
    (6, 1.112, 109.20, 5.641, 5.641, 0.165),
    (12, 1.752, 172.03, 14.000, 14.000, 0.409),
    (-12, -1.752, -172.03, -14.000, -14.000, -0.409),
]


@pytest.mark.slow
@pytest.mark.parametrize("row", BOLLARD, ids=[f"{r[0]}V" for r in BOLLARD])
def test_bollard_steady_states_to_3_significant_digits(row):
    volts, *expected = row
    got = [float(a) for a in thr.bollard(TH, V.rho, jnp.asarray(float(volts)))]
    Ua, Om, T, tau, I = got
    # the table's values as printed (3 significant digits or more; tau_L to 3 decimals)
    for g, e, decimals in zip((Ua, Om, T, I, tau), expected, (3, 2, 3, 3, 3), strict=True):
        assert round(g, decimals) == pytest.approx(e, abs=1e-12), (g, e)
    # it is a steady state of eqs. (18) and (31) at U = 0
    c = thr.coefficients(TH, V.rho)
    Uad, Omd, _, _ = thr.thruster_derivative(jnp.asarray(Ua), jnp.asarray(Om), 0.0, float(volts), c)
    assert abs(float(Uad)) < 1e-9 and abs(float(Omd)) < 1e-6


@pytest.mark.slow
def test_bollard_thrust_per_amp_is_one():
    """At U = 0 the map scales with Omega: T/I is the same at every voltage (1 N/A here)."""
    _, _, T, _, I = thr.bollard(TH, V.rho, jnp.asarray([2.0, 5.0, 9.0, 12.0]))
    np.testing.assert_allclose(T / I, 1.0, rtol=2e-4)


def test_duct_flow_dynamics_eq31():
    """K3 Uadot = -K4 (Ua - U)|Ua - U| + T with K3 = rho A L gamma, K4 = rho A dbeta."""
    th = set_values(V, {"thrusters.port.gamma": 0.8, "thrusters.port.dbeta": 1.3}).thrusters[0]
    c = thr.coefficients(th, V.rho)
    Ua, Om, U, volts = 0.9, 140.0, 1.4, 7.0
    Uad, Omd, T, Fp = thr.thruster_derivative(Ua, Om, U, volts, c)
    A, L, rho = 0.0045604, 0.10, 1000.0
    K3, K4 = rho * A * L * 0.8, rho * A * 1.3
    assert float(Uad) == pytest.approx((-K4 * (Ua - U) * abs(Ua - U) + float(T)) / K3, rel=1e-12)
    tau = 0.7 * 0.0381 * float(Fp)
    assert float(Omd) == pytest.approx(-32.34 * Om + 1107.5 * volts - 18900.0 * tau, rel=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("ratio", [1.0, 2.0, 3.5])
def test_geared_motor_balances_torque_through_the_gear(ratio):
    """An ideal gear of N motor turns per propeller turn: at a steady bollard point the motor
    torque Km I, times N, carries the propeller torque, and the motor turns N times faster,
    so I = tau_L / (N Km) and V = Ra I + Kb N Omega with the ungeared motor's Kb, Km, Ra."""
    Kb, J, Ra = thr.motor_constants(TH)
    g = thr.geared(TH, ratio)
    Kb_g, J_g, Ra_g = thr.motor_constants(g)
    np.testing.assert_allclose([Kb_g, J_g, Ra_g], [ratio * Kb, ratio**2 * J, Ra], rtol=1e-12)
    Ua, Om, T, tau, current = thr.bollard(g, V.rho, jnp.asarray([6.0, 12.0]))
    np.testing.assert_allclose(current, tau / (ratio * Kb), rtol=1e-9)
    np.testing.assert_allclose(12.0, Ra * current[1] + Kb * ratio * Om[1], rtol=1e-9)
    if ratio == 1.0:
        np.testing.assert_allclose(T, thr.bollard(TH, V.rho, jnp.asarray([6.0, 12.0]))[2])
    else:  # the seed's insight 1: geared down, the motor draws less current at 12 V
        assert current[1] < thr.bollard(TH, V.rho, 12.0)[4]
