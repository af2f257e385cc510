"""auvjax.esc: the ESC's duty, dead band and supply current; the shipped T200 file and vehicle
driven by ESC commands; scenario commands checked against the vehicle's ESC keys."""

import dataclasses
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import esc
from auvjax import thruster as thr
from auvjax.vehicle import dump_thrusters, load_thrusters, load_vehicle, set_values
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
    assert v_end == pytest.approx(float(esc.duty(1700.0, veh.thrusters[0])) * 16.0, rel=1e-12)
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
