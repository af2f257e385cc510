"""auvjax.esc: the ESC's duty, dead band and supply current; the shipped T200 file and vehicle
driven by ESC commands; scenario commands checked against the vehicle's ESC keys."""

import dataclasses
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import esc
from auvjax import thruster as thr
from auvjax.fields import set_values
from auvjax.vehicle_file import dump_thrusters, load_thrusters, load_vehicle
from identification import steady as sd

TRUE = dict(K1=19.0, K2=1400.0, cl_max=0.27, cd_max=0.02, cl_max_reverse=0.21,
            cd_max_reverse=0.04, esc_deadband=36.0, esc_min_duty=0.04, esc_idle_current=0.1)


def _truth():
    """The T200 template with ESC keys (as tests/test_steady.py's fits' truth)."""
    return dataclasses.replace(sd.t200_template(),
                               **{k: jnp.asarray(v) for k, v in TRUE.items()})


def test_esc_duty_dead_band_and_supply_current():
    th = _truth()
    pwm = jnp.asarray([1100.0, 1465.0, 1500.0, 1537.0, 1900.0, 1950.0])
    d = np.asarray(esc.duty(pwm, th))
    assert d[1] == d[2] == 0.0 and d[0] == -1.0 and d[4] == 1.0 and d[5] == 1.0
    assert d[3] == pytest.approx(0.04 + 0.96 * 1.0 / 364.0)
    cur = np.asarray(esc.supply_current(pwm, jnp.asarray([-20.0, 5, 5, 5, 20, 20]), th))
    assert cur[0] == pytest.approx(20.1) and cur[1] == 0.0 and cur[4] == pytest.approx(20.1)


def test_start_voltage_narrows_the_dead_band_with_the_supply():
    """esc_start_voltage (issue 28): the motor stays still until supply x (|x| - a) / (span - a)
    reaches V0, so the band is max(db, a + (span - a) V0 / supply); outside it the duty is the
    line of the file's other keys, at every supply."""
    base = _truth()  # esc_deadband 36 us, no start voltage: the band is 36 us at every supply
    th = dataclasses.replace(base, esc_deadband=jnp.asarray(20.0),
                             esc_start_voltage=jnp.asarray(0.8),
                             esc_start_deadband=jnp.asarray(10.0))
    x = np.arange(0.0, 80.0, 0.5)
    for supply in (10.0, 16.0, 20.0):
        d = np.asarray(esc.duty(1500.0 + x, th, supply))
        band = max(20.0, 10.0 + 390.0 * 0.8 / supply)
        assert np.all(d[x <= band - 1e-9] == 0) and np.all(d[x > band + 0.5] > 0), supply
        line = 0.04 + 0.96 * (x - 20.0) / 380.0
        on = d > 0
        assert np.allclose(d[on], line[on], rtol=0, atol=1e-12)
        assert np.array_equal(np.asarray(esc.duty(1500.0 - x, th, supply)), -d)
    with pytest.raises(ValueError, match="depends on the supply"):
        esc.duty(1700.0, th)
    # without the key: the band of esc_deadband at any supply, no supply needed
    assert float(esc.duty(1536.0, base)) == 0.0 and float(esc.duty(1537.0, base)) > 0.0
    assert float(esc.duty(1537.0, base, 10.0)) == float(esc.duty(1537.0, base))


def test_start_voltage_keys_are_checked(tmp_path):
    from auvjax.vehicle import VehicleError

    src = dump_thrusters((_truth(),))
    path = tmp_path / "t.toml"
    path.write_text(src + "esc_start_voltage = 0.8\n")
    (th,) = load_thrusters(path)
    assert float(th.esc_start_voltage) == 0.8 and float(th.esc_start_deadband) == 0.0
    voltages = "\n".join(ln for ln in src.splitlines() if not ln.startswith("esc_"))
    for text, words in ((voltages + "\nesc_start_voltage = 0.8\n", "needs the ESC keys"),
                        (src + "esc_start_voltage = -1\n", "esc_start_voltage: must be >= 0"),
                        (src + "esc_start_deadband = 400\n", "is not below esc_span")):
        path.write_text(text)
        with pytest.raises(VehicleError, match=words):
            load_thrusters(path)


@pytest.mark.slow
def test_shipped_t200_file_and_vehicle_simulate_from_esc_commands():
    from auvjax import simulate
    from auvjax.scenarios import get_scenario

    (th,) = load_thrusters(Path(thr.__file__).parent / "data" / "thrusters" / "t200.toml")
    assert th.has_esc and th.asymmetric
    veh = load_vehicle("t200-box")
    assert all(t.has_esc for t in veh.thrusters)
    sc = get_scenario("surge-esc", veh)
    traj = simulate(veh, sc.profile(veh), 6.0, 1e-3, 0.1)
    x = np.asarray(traj.x)
    assert np.all(np.isfinite(x)) and x[-1, 0] > 0.3  # under way, forwards
    # the commands reach the motors through the ESC: duty(1700 us) x 16 V at the ramp's end
    v_end = float(np.asarray(traj.volts)[-1, 0])
    assert v_end == pytest.approx(float(esc.duty(1700.0, veh.thrusters[0], 16.0)) * 16.0,
                                  rel=1e-12)
    assert np.asarray(traj.volts)[-1, 2] == 0.0
    text = dump_thrusters(veh.thrusters)
    assert "esc_deadband" in text and "cl_max_reverse" in text
    v2 = set_values(veh, {"thrusters.aft_port.esc_deadband": 30.0})
    assert float(v2.thrusters[0].esc_deadband) == 30.0


@pytest.mark.parametrize("vehicle, text, message", [
    ("auviking", 'duration = 5\nsupply = 16\n[commands]\nC1 = [[0, 1500], [2, 1700]]\n',
     "commands.C1: thruster 'port' has no ESC keys"),
    ("t200-box", 'duration = 5\n[commands]\nC1 = [[0, 1500], [2, 1700]]\n',
     "supply: required"),
    ("t200-box", 'duration = 5\nsupply = 16\n[commands]\nC1 = [[0, 1500]]\n[voltages]\nV1 = '
     '[[0, 3]]\n', "thruster 1 has both voltages and commands"),
    ("t200-box", 'duration = 5\nsupply = 16\n[commands]\nC9 = [[0, 1500]]\n', "has 4 thrusters"),
])
def test_scenario_commands_are_checked(tmp_path, vehicle, text, message):
    from auvjax.scenarios import ScenarioError, load_scenario

    p = tmp_path / "sc.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as e:
        load_scenario(p, load_vehicle(vehicle))
    assert str(p) in str(e.value) and message in str(e.value), str(e.value)
