"""The seed's three manoeuvres move the right way, and settle where the force balance says."""

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

from auvjax import thruster as thr


def test_dive_goes_down_and_nothing_else_moves(seed_runs):
    _, _, out = seed_runs["dive"]
    assert out["z"][-1] > 5.0
    assert np.all(np.diff(out["z"]) >= -1e-15)
    for ch in ("x", "y", "phi", "theta", "psi", "u", "v", "p", "q", "r"):
        assert np.abs(out[ch]).max() < 1e-12, ch


@pytest.mark.slow
def test_dive_terminal_speed_is_the_force_balance(seed_runs):
    """At 30 s: vertical thrust (the thruster in steady state with inflow w) = 1/2 rho A Cd w^2."""
    veh, _, out = seed_runs["dive"]
    th = veh.thrusters[2]
    kd = 0.5 * float(veh.rho) * float(veh.drag.area[2]) * float(veh.drag.cd[2])

    def excess(w):
        _, _, T, _, _ = thr.bollard(th, veh.rho, jnp.asarray(12.0), inflow=w)
        return float(T) - kd * w * w

    w = brentq(excess, 0.01, 2.0, xtol=1e-12)
    assert out["w"][-1] == pytest.approx(w, rel=1e-5)
    Ua, Om, T, tau, I = (float(a) for a in thr.bollard(th, veh.rho, jnp.asarray(12.0), inflow=w))
    assert out["current3"][-1] == pytest.approx(I, rel=1e-4)
    assert out["power_elec3"][-1] == pytest.approx(12.0 * I, rel=1e-4)
    assert out["power_shaft3"][-1] == pytest.approx(tau * Om, rel=1e-4)
    assert out["thrust3"][-1] == pytest.approx(T, rel=1e-4)


def test_surge_rises_with_the_fore_cp_above_the_cg_and_more_at_2_in(seed_runs):
    _, _, one = seed_runs["surge"]
    _, _, two = seed_runs["surge_2in"]
    assert one["x"][-1] > 10.0
    rise1, rise2 = -one["z"].min(), -two["z"].min()
    assert rise1 > 0.1 and rise2 > 1.5 * rise1
    assert one["theta"].max() > 0 and two["theta"].max() > one["theta"].max()  # nose up
    for out in (one, two):  # symmetric thrusters: no sway, roll or yaw
        for ch in ("y", "phi", "psi", "v", "p", "r"):
            assert np.abs(out[ch]).max() < 1e-10, ch


def test_surge_pitch_oscillation_is_damped(seed_runs):
    _, _, out = seed_runs["surge"]
    q = out["q"]
    t = out["t"]
    late = t > 8.0
    peaks = [i for i in np.nonzero(late)[0][1:-1] if q[i] > q[i - 1] and q[i] >= q[i + 1]]
    amps = q[peaks]
    assert len(amps) >= 3
    assert np.all(np.diff(amps) < 0)


def test_surge_thrust_lag_then_steady(seed_runs):
    _, _, out = seed_runs["surge"]
    t = out["t"]
    # thrust grows slower than the voltage ramp at first (the motor and duct lag) ...
    early = (t > 0) & (t <= 0.5)
    assert np.all(out["thrust1"][early] / 14.0 < out["V1"][early] / 12.0)
    # ... and is steady at the end
    assert np.ptp(out["thrust1"][t > 25]) < 1e-2 * out["thrust1"][-1]
    np.testing.assert_allclose(out["thrust1"], out["thrust2"], rtol=1e-12, atol=1e-12)


def test_turn_on_the_port_thruster_yaws_to_starboard(seed_runs):
    _, _, out = seed_runs["turn"]
    assert out["psi"][-1] > 1.0
    assert np.all(np.diff(out["psi"][1:]) > 0)
    assert out["r"][-1] > 0
    # slight pitch and roll (the drag-induced moments), nothing large
    assert 0 < np.abs(out["phi"]).max() < np.radians(5)
    assert 0 < np.abs(out["theta"]).max() < np.radians(5)
    speed = np.sqrt(out["u"] ** 2 + out["v"] ** 2)
    assert 0.03 < speed.max() < 0.5
