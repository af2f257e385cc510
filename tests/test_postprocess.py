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
