"""identification.synthetic: logs of a known vehicle (profiles, sensors' noise and gaps)."""

import jax.numpy as jnp
import numpy as np
import pytest

from identification import synthetic


def test_bench_profile_visits_all_four_quadrants():
    t, V, U = synthetic.bench_profile()
    q = synthetic.quadrant_fractions(V, U)
    assert set(q) == {"V+U+", "V+U-", "V-U+", "V-U-"}
    assert all(f > 0.15 for f in q.values()), q


def test_zigzag_alternates_differential_thrust(auviking):
    prof = synthetic.SCENARIOS["zigzag"].profile(auviking)
    v = np.asarray(prof.at(jnp.asarray([3.0, 8.0, 13.0, 18.0])))
    diff = v[:, 0] - v[:, 1]
    assert np.all(np.abs(diff) == 6.0) and np.all(np.sign(diff) == [1, -1, 1, -1])
    assert np.all(v[:, 2] == 0.0)


def test_degrade_thins_noises_and_gaps():
    t = np.arange(0, 10.01, 0.01)
    clean = {"z": np.sin(t)}
    out = synthetic.degrade(t, clean, {"z": synthetic.Sensor(20, 0.01)}, np.random.default_rng(0),
                            gaps=2, gap_length=(0.5, 0.5))
    have = ~np.isnan(out["z"])
    assert have[0] and not have[1]  # 20 Hz of a 100 Hz log
    assert abs(have.sum() - (201 - 2 * 10)) <= 2  # two 0.5 s gaps at 20 Hz
    assert np.std(out["z"][have] - clean["z"][have]) == pytest.approx(0.01, rel=0.15)
