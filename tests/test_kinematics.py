"""Bryant-angle kinematics (seed eqs. 4-8): R orthonormal and Z-Y-X, T consistent with R."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import kinematics as kin

RNG = np.random.default_rng(4)
ANGLES = [tuple(a) for a in RNG.uniform([-np.pi, -1.4, -np.pi], [np.pi, 1.4, np.pi], size=(20, 3))]


def R_of(angles):
    return jnp.array(kin.rotation(kin.trig(*jnp.asarray(angles))))


def T_of(angles):
    return jnp.array(kin.euler_rate_map(kin.trig(*jnp.asarray(angles))))


def rot(axis, a):
    c, s = np.cos(a), np.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


@pytest.mark.parametrize("angles", ANGLES[:8])
def test_R_is_orthonormal_and_the_zyx_product(angles):
    phi, theta, psi = angles
    R = np.asarray(R_of(angles))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    # first psi about z, then theta about the new y, then phi about the new x (seed text)
    np.testing.assert_allclose(R, rot("z", psi) @ rot("y", theta) @ rot("x", phi), atol=1e-14)


def test_seed_eq4_as_printed_is_not_orthogonal():
    """model.md: the seed prints R[1][2] with a plus sign; that matrix is not a rotation."""
    phi, theta, psi = 0.3, 0.2, 0.5
    R = np.asarray(R_of((phi, theta, psi))).copy()
    cphi, sphi, sth, cpsi, spsi = (np.cos(phi), np.sin(phi), np.sin(theta),
                                   np.cos(psi), np.sin(psi))
    assert R[1, 2] == pytest.approx(cphi * sth * spsi - sphi * cpsi)
    R[1, 2] = cphi * sth * spsi + sphi * cpsi  # the printed entry
    assert np.abs(R @ R.T - np.eye(3)).max() > 0.1


@pytest.mark.parametrize("angles", ANGLES[8:14])
def test_T_is_consistent_with_R(angles):
    """d/dt R(beta(t)) = R S(omega_B) when betadot = T omega_B (the kinematics of eq. 5-6)."""
    beta = jnp.asarray(angles)
    omega = jnp.array([0.3, -0.7, 0.45])
    betadot = T_of(beta) @ omega
    Rdot = jax.jvp(R_of, (beta,), (betadot,))[1]
    S = jnp.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
    np.testing.assert_allclose(Rdot, R_of(beta) @ S, atol=1e-12)


@pytest.mark.parametrize("angles", ANGLES[14:])
def test_T_inverse_and_T_dot(angles):
    tr = kin.trig(*jnp.asarray(angles))
    T = np.array(kin.euler_rate_map(tr))
    Tinv = np.array(kin.euler_rate_map_inv(tr))
    np.testing.assert_allclose(T @ Tinv, np.eye(3), atol=1e-12)
    betadot = jnp.array([0.2, -0.5, 0.9])
    Tdot = np.array(kin.euler_rate_map_dot(tr, tuple(betadot)))
    fd = jax.jvp(T_of, (jnp.asarray(angles),), (betadot,))[1]
    np.testing.assert_allclose(Tdot, fd, atol=1e-10)


def test_inv3_and_batched_components():
    A = np.array([[2.0, 0.3, -0.1], [0.3, 1.5, 0.2], [-0.1, 0.2, 1.1]])
    np.testing.assert_allclose(np.array(kin.inv3(kin.mat(jnp.asarray(A)))), np.linalg.inv(A),
                               atol=1e-14)
    # the same helpers on a trailing batch axis give the per-sample results
    angles = jnp.asarray(ANGLES[:5]).T  # (3, B)
    Rb = np.array(kin.rotation(kin.trig(*angles)))  # (3, 3, B)
    for b in range(5):
        np.testing.assert_allclose(Rb[:, :, b], R_of(ANGLES[b]), atol=1e-15)


def test_polynomial_sincos_matches_libm():
    x = np.concatenate([np.linspace(-300.0, 300.0, 600_001), RNG.normal(size=20_000) * 1e-3,
                        [0.0, -0.0, np.pi / 4, np.pi / 2, np.pi, 1e-300]])
    s, c = jax.jit(kin.sincos)(jnp.asarray(x))
    np.testing.assert_allclose(s, np.sin(x), rtol=0, atol=3e-16)
    np.testing.assert_allclose(c, np.cos(x), rtol=0, atol=3e-16)
    s32, c32 = jax.jit(kin.sincos)(jnp.asarray(x, jnp.float32))
    assert s32.dtype == jnp.float32
    np.testing.assert_allclose(s32, np.sin(x.astype(np.float32).astype(float)), atol=3e-7)
    np.testing.assert_allclose(c32, np.cos(x.astype(np.float32).astype(float)), atol=3e-7)
    # derivatives: d sin = cos, d cos = -sin
    pts = jnp.asarray([-7.0, -0.3, 0.0, 0.2, 2.5, 40.0])
    ds = jax.vmap(jax.grad(lambda a: kin.sincos(a)[0]))(pts)
    dc = jax.vmap(jax.grad(lambda a: kin.sincos(a)[1]))(pts)
    np.testing.assert_allclose(ds, np.cos(pts), atol=1e-15)
    np.testing.assert_allclose(dc, -np.sin(pts), atol=1e-15)
