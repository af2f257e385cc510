"""auvjax.metrics: each figure of merit against its definition on known trajectories, finite
values and gradients at rest (a sweep's rows against single runs: tests/test_sweep.py)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import metrics as mt
from auvjax import state as st


def _synthetic(t, pos, psi, vel, omega, volts, n=3):
    T = t.size
    x = np.zeros((T, st.size(n)))
    x[:, st.VEL] = vel
    x[:, st.POS] = pos
    x[:, st.ANGLES.start + 2] = psi
    x[:, st.omega_index(0) :: 2] = omega[:, None]
    return jnp.asarray(t), jnp.asarray(x), jnp.asarray(volts)


def test_metric_definitions_on_known_trajectories(auviking):
    # A circle of radius R at constant speed U: turn radius R (chords: (w dt)^2/24 short).
    R, U = 2.0, 0.5
    w = U / R
    t = np.linspace(0.0, 10.0, 1001)
    pos = np.stack([R * np.sin(w * t), R * (1 - np.cos(w * t)), 0 * t], axis=1)
    vel = np.stack([U * np.cos(w * t), U * np.sin(w * t), 0 * t], axis=1)
    volts = np.zeros((t.size, 3))
    compute = jax.jit(mt.compute)  # one compile instead of one per operation
    m = compute(*_synthetic(t, pos, w * t, vel, 0 * t, volts), auviking)
    assert float(m["turn_radius"]) == pytest.approx(R, rel=(w * 0.01) ** 2 / 20)
    assert float(m["distance"]) == pytest.approx(U * 10.0, rel=1e-5)
    assert float(m["yaw_change"]) == pytest.approx(w * 10.0, rel=1e-12)
    # A straight line at a speed ramping at 0.1 m/s^2 to 1 m/s: 90 % reached at t = 9 s,
    # between samples, exactly by the linear interpolation.
    t = np.linspace(0.0, 10.0, 41)
    u = np.minimum(0.1 * t, 1.0)
    vel = np.stack([u, 0 * t, 0 * t], axis=1)
    pos = np.stack([0.05 * t**2, 0 * t, -0.01 * t], axis=1)  # rising 1 cm/s
    # Constant 12 V on thruster 1 with Omega = 100 rad/s: I = (V - Kb Omega)/Ra, energy V I T.
    volts = np.zeros((t.size, 3))
    volts[:, 0] = 12.0
    m = compute(*_synthetic(t, pos, 0 * t, vel, 100.0 + 0 * t, volts), auviking)
    assert float(m["time_to_90"]) == pytest.approx(9.0, abs=1e-12)
    assert float(m["top_speed"]) == pytest.approx(1.0, abs=1e-15)
    assert math.isinf(float(m["turn_radius"]))
    assert float(m["rise"]) == pytest.approx(0.1) and float(m["depth_change"]) == pytest.approx(
        -0.1
    )
    th = auviking.thrusters[0]
    Kb, Ra = float(th.K1 / th.K2), float(th.K1 / th.K2 * th.Kh / th.K2)
    I1, I2 = (12.0 - Kb * 100.0) / Ra, (0.0 - Kb * 100.0) / Ra  # thruster 2, 3: 0 V, spun
    assert float(m["energy"]) == pytest.approx(12.0 * I1 * 10.0, rel=1e-12)
    assert float(m["peak_current"]) == pytest.approx(max(abs(I1), abs(I2)), rel=1e-12)


@pytest.mark.slow
def test_metrics_at_rest_are_finite_with_finite_gradients(auviking):
    import jax

    t = jnp.linspace(0.0, 1.0, 11)
    f = lambda s: sum(
        mt.compute(t, s * jnp.zeros((11, 18)), jnp.zeros((11, 3)), auviking)[k]
        for k in ("distance", "top_speed", "time_to_90", "energy", "rise")
    )
    assert float(f(1.0)) == 0.0
    assert np.isfinite(float(jax.grad(f)(1.0)))


def test_folded_metrics_equal_compute_on_the_same_runs(auviking):
    """metrics.folded through rollout(observe=) (what a sweep runs without user metrics:
    no trajectory kept) gives compute's numbers on the kept trajectory: two turning variants
    and a failing variant (frozen after its failure), shared and per-variant voltages."""
    from auvjax.design.variants import block_vehicle, table
    from auvjax.integrate import rollout
    from auvjax.runs import prepare_scenario
    from auvjax.scenarios import Scenario

    # A vanishing duct coefficient makes the vertical thruster's states blow up at 10 ms
    sc = Scenario("mix", 2.0, {1: ((0.0, 0.0), (0.3, 12.0)), 2: ((0.0, 0.0), (0.3, 10.0))},
                  dt=0.01, output_dt=0.02)
    run = prepare_scenario(auviking, sc)
    var = table(auviking, {"thrusters.port.position[2],thrusters.starboard.position[2]":
                           [0.0, 0.0, -0.02], "thrusters.vertical.gamma": [1.0, 1e-9, 1.0]})
    veh = block_vehicle(auviking, var.targets, jnp.asarray(var.values.T))
    x0 = jnp.broadcast_to(run.x0[:, None], (run.x0.size, len(var)))
    volts = run.volts_out
    per_variant = jnp.stack([volts, 0.5 * volts, volts * jnp.asarray([[1.0, 0.2, 1.0]])], -1)

    @jax.jit
    def both(volts, per_variant):  # one compile; RK4's stages looped (less to compile)
        xs, status = rollout(veh, x0, run.v_full, run.v_half, run.dt, run.k, stage_loop=True)
        out = []
        for v_out in (volts, per_variant):
            observe, finish = mt.folded(run.t_out, x0, v_out, veh)
            (acc, speeds), status2 = rollout(veh, x0, run.v_full, run.v_half, run.dt, run.k,
                                             observe=observe, stage_loop=True)
            out.append((mt.compute(run.t_out, xs, v_out, veh), finish(acc, speeds), status2))
        return out, status

    pairs, status = both(volts, per_variant)
    assert np.asarray(status.code).tolist() == [0, 1, 0]  # the middle one: non-finite
    for ref, got, status2 in pairs:
        np.testing.assert_array_equal(status.code, status2.code)
        for name in mt.METRICS:
            np.testing.assert_allclose(np.asarray(got[name]), np.asarray(ref[name]),
                                       rtol=1e-12, atol=1e-15, err_msg=name)
        assert abs(float(ref["yaw_change"][0])) > 1e-3 and np.isfinite(ref["turn_radius"][0])
