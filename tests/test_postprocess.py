"""auvjax.postprocess: every channel of a run, by name, from one function."""

import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import postprocess
from auvjax import state as st
from auvjax import thruster as thr


def test_channels_by_name_subset_and_bench_agree(auviking):
    """compute_channels gives a subset exactly as the full set has it; a held thruster's
    channels from the stand layout are those of the same (Ua, Omega, V) in a free state."""
    rng = np.random.default_rng(0)
    T = 5
    x = jnp.asarray(rng.normal(size=(T, st.size(3))) * 0.3)
    x = x.at[:, st.ua_index(0):].multiply(50.0)
    volts = jnp.asarray(rng.normal(size=(T, 3)) * 8.0)
    full = postprocess.channels(auviking, x, volts)
    assert list(full) == sorted(postprocess.channel_names(3))
    some = ["current2", "z", "torque1", "q", "inflow3"]
    part = postprocess.channels(auviking, x, volts, some)
    assert list(part) == sorted(some)
    for c in some:
        np.testing.assert_array_equal(np.asarray(part[c]), np.asarray(full[c]))
    # tau_L = 0.7 R F_p through the thruster's own constant; powers from it
    c0 = thr.coefficients(auviking.thrusters[0], auviking.rho)
    _, Fp = thr.propeller_forces(x[:, st.ua_index(0)], x[:, st.omega_index(0)], c0)
    np.testing.assert_allclose(np.asarray(full["torque1"]), 0.7 * 0.0381 * np.asarray(Fp),
                               rtol=1e-12)
    np.testing.assert_allclose(np.asarray(full["power_shaft1"]),
                               np.asarray(full["torque1"] * full["Omega1"]), rtol=1e-12)
    # the bench layout: thruster 3 alone, z = [Ua3, Omega3], inputs = [V3, U3]
    z = jnp.stack([x[:, st.ua_index(2)], x[:, st.omega_index(2)]])
    inputs = jnp.stack([volts[:, 2], jnp.full(T, 0.4)])
    names = ["thrust3", "current3", "Omega3", "Ua3", "rpm3", "torque3", "inflow3"]
    bench = postprocess.bench_channels(auviking, (2,), z, inputs, names)
    for c, v in zip(names[:-1], bench[:-1], strict=True):
        np.testing.assert_allclose(np.asarray(v), np.asarray(full[c]), rtol=1e-14, atol=1e-14)
    np.testing.assert_array_equal(np.asarray(bench[-1]), 0.4)
    with pytest.raises(ValueError, match="unknown channel 'thrust4'"):
        s = st.split(x.T)
        postprocess.compute_channels(auviking, ["thrust4"], s.Ua, s.Omega, volts.T)
    with pytest.raises(ValueError, match="body channels need"):
        postprocess.bench_channels(auviking, (2,), z, inputs, ["u"])


def _with_instruments(vehicle, imu_position=(0.0, 0.0, 0.0), imu_rotation=(0.0, 0.0, 0.0),
                      depth_position=(0.0, 0.0, 0.0)):
    import dataclasses

    from auvjax.vehicle import Instruments

    ins = Instruments(jnp.asarray(imu_position), jnp.asarray(imu_rotation),
                      jnp.asarray(depth_position))
    return dataclasses.replace(vehicle, instruments=ins)


def test_instrument_channels_at_rest_spinning_and_tilted(auviking):
    """At rest, level: az = -g, ax = ay = 0; spinning at w about z, an accelerometer 0.1 m
    ahead of the CG reads the centripetal -0.1 w^2 in x; an IMU yawed 90 deg reads the body's
    roll rate as -q; a pressure sensor 0.15 m aft reads z + 0.15 sin(theta) nose up."""
    from auvjax.fields import expand_paths, set_values

    g = float(auviking.g)
    v = set_values(auviking, {p: 0.0 for p in expand_paths(auviking, "drag.cd,drag.rotational,"
                                                                     "body.center_of_buoyancy")})
    x = jnp.zeros((st.size(3), 1))
    names = ["ax", "ay", "az", "p", "q", "r", "depth"]
    out = dict(zip(names, postprocess.state_channels(v, x, jnp.zeros((3, 1)), names),
                   strict=True))
    np.testing.assert_allclose([float(out[c][0]) for c in ("ax", "ay", "az")], [0, 0, -g],
                               atol=1e-12)
    w = 2.0
    spin = x.at[5, 0].set(w)  # psidot = r at level attitude
    vi = _with_instruments(v, imu_position=(0.1, 0.0, 0.0))
    f = postprocess.state_channels(vi, spin, jnp.zeros((3, 1)), ["ax", "ay", "az"])
    np.testing.assert_allclose([float(a[0]) for a in f], [-0.1 * w * w, 0, -g], atol=1e-12)
    roll = x.at[3, 0].set(0.7)  # phidot = p
    yawed = _with_instruments(v, imu_rotation=(0.0, 0.0, np.pi / 2))
    p, q, r = postprocess.state_channels(yawed, roll, jnp.zeros((3, 1)), ["p", "q", "r"])
    np.testing.assert_allclose([float(p[0]), float(q[0]), float(r[0])], [0, -0.7, 0],
                               atol=1e-12)
    th = 0.3
    tilted = x.at[10, 0].set(th).at[8, 0].set(2.0)
    aft = _with_instruments(v, depth_position=(-0.15, 0.0, 0.0))
    (d,) = postprocess.state_channels(aft, tilted, jnp.zeros((3, 1)), ["depth"])
    np.testing.assert_allclose(float(d[0]), 2.0 + 0.15 * np.sin(th), atol=1e-14)


def test_accelerometer_equals_the_second_derivative_of_its_own_path(auviking):
    """On a run with thrust, rotation and drag, the modelled specific force equals
    R^T (d^2/dt^2 (p_CG + R r) - g e_z) from central differences of the IMU point's NED path
    (independent of the formula's terms: Coriolis, omegadot x r, centripetal)."""
    import auvjax
    from auvjax import attitude

    r_imu = np.array([0.12, -0.05, 0.04])
    v = _with_instruments(auviking, imu_position=r_imu)
    prof = auvjax.BUILTIN_SCENARIOS["turn"].profile(v)
    x0 = np.zeros(18)
    x0[[0, 3, 4, 9, 10]] = [0.3, 0.2, -0.1, 0.2, -0.1]
    dt = 2e-4
    traj = auvjax.simulate(v, prof, 1.0, dt, dt, x0=x0)
    out = {c: np.asarray(a) for c, a in
           postprocess.channels(v, traj.x, traj.volts, ["ax", "ay", "az"]).items()}
    xs = np.asarray(traj.x)
    R = np.moveaxis(np.asarray(attitude.attitude("euler", tuple(xs[:, 3:6].T),
                                                 tuple(xs[:, 9:12].T)).R), -1, 0)
    path = xs[:, 6:9] + R @ r_imu
    i = np.arange(1000, 4001, 1000)
    acc = (path[i + 1] - 2 * path[i] + path[i - 1]) / dt**2
    f = np.einsum("tji,tj->ti", R[i], acc - np.array([0.0, 0.0, float(v.g)]))
    model = np.stack([out[c][i] for c in ("ax", "ay", "az")], axis=1)
    np.testing.assert_allclose(model, f, atol=2e-5)
