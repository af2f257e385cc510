"""Instruments in the fit's observation model, on logs made by the plain-numpy model
(benchmarks/numpy_model.py under solve_ivp), not by auvjax: a gyro and an accelerometer off
the CG in a rotated IMU, a pressure sensor aft, each with its own constant bias per log, the
measurements stamped late against the commands; and a vehicle driven by ESC pulse widths
(held commands) whose supply voltage the fit finds. The fits run in the MRP attitude chart.
"""

import dataclasses
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import numpy_model as nm  # noqa: E402

from auvjax.fields import set_values
from auvjax.logwriter import write_log  # noqa: E402
from auvjax.vehicle import Instruments
from auvjax.vehicle_file import load_vehicle  # noqa: E402
from identification import Settings, fit, read_log, truth_comparison  # noqa: E402

MOUNT = dict(imu_position=(0.10, -0.05, 0.04), imu_rotation=(0.02, -0.03, 0.05),
             depth_position=(-0.20, 0.0, 0.05))
BIASES = [dict(p=0.03, q=-0.065, r=0.02, ax=0.10, ay=-0.20, az=0.15, depth=0.03),
          dict(p=-0.02, q=-0.06, r=0.01, ax=-0.05, ay=0.12, az=-0.10, depth=-0.02)]
LATE = 0.04  # [s] the measurements are stamped this much after the commands
RATE = 100.0
NOISE = dict(p=0.003, q=0.003, r=0.003, ax=0.05, ay=0.05, az=0.05, depth=0.005)


def _mounted(vehicle):
    ins = Instruments(**{k: jnp.asarray(v, jnp.float64) for k, v in MOUNT.items()})
    return dataclasses.replace(vehicle, instruments=ins)


def _held(t, times, values):
    """Zero-order hold of (times, values (K, n)) at t."""
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)
    return values[i]


def _run(q, inputs, edges, t_eval, x0):
    """solve_ivp (DOP853, rtol 1e-9) of the numpy model under voltages ``inputs(t)``, piece by
    piece between ``edges`` (where the inputs jump or kink), states at t_eval (sorted)."""
    ys, x = [], np.asarray(x0, float)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = (t_eval >= a) & ((t_eval < b) if b < edges[-1] else (t_eval <= b))
        f = lambda t, y: nm.rhs(y, inputs(t), q)  # noqa: E731
        sol = solve_ivp(f, (a, b), x, method="DOP853", rtol=1e-9, atol=1e-11, dense_output=True)
        ys.append(sol.sol(t_eval[sel]).T)
        x = sol.y[:, -1]
    return np.concatenate(ys)


def _log(path, q, switch_t, volts, duration, bias, rng, commands=None):
    """A log of the inputs switched at ``switch_t``: pulse widths ``commands`` (held, written
    on their switch rows only) through the ESC voltages ``volts``, or the voltages ``volts``
    written on every row (a voltage log is linear between its samples, so the numpy model
    runs on that same profile); the instruments sampled at RATE (noisy, biased, each read at
    t - LATE)."""
    t = np.round(np.arange(round(duration * RATE) + 1) / RATE, 9)
    rows_v = _held(t, switch_t, volts)
    if commands is not None:
        def inputs(tt):
            return _held(np.atleast_1d(tt), switch_t, volts)[0]
        edges = np.unique(np.concatenate([[0.0, duration], switch_t[switch_t < duration]]))
    else:
        def inputs(tt):
            return np.array([np.interp(tt, t, rows_v[:, k]) for k in range(q["n"])])
        edges = t[::50] if t[-1] in t[::50] else np.append(t[::50], t[-1])
    t_true = np.clip(t - LATE, 0.0, None)
    x0 = np.zeros(12 + 2 * q["n"])
    x0[8] = 2.0
    t_u, back = np.unique(t_true, return_inverse=True)
    xs = _run(q, inputs, edges, t_u, x0)[back]
    u = np.stack([inputs(tt) for tt in t_true])
    clean = nm.instruments(xs, u, q, **MOUNT)
    cols = {"t": t}
    if commands is not None:
        on_switch = np.isin(t, np.round(switch_t, 9))
        for k in range(q["n"]):
            cols[f"C{k + 1}"] = np.where(on_switch, _held(t, switch_t, commands)[:, k], np.nan)
    else:
        cols.update({f"V{k + 1}": rows_v[:, k] for k in range(q["n"])})
    for c in ("p", "q", "r", "ax", "ay", "az", "depth"):
        y = clean[c] + bias[c] + NOISE[c] * rng.standard_normal(t.size)
        cols[c] = np.where(t >= LATE, y, np.nan)  # nothing stamped before the first sample
    write_log(path, cols, {"mode": "free"})
    return path


@pytest.fixture(scope="module")
def imu_logs(tmp_path_factory):
    """AUViking turning and diving on its voltages (switched every 1.5 s), 2 logs."""
    folder = tmp_path_factory.mktemp("imu")
    truth = set_values(_mounted(load_vehicle("auviking")),
                       {"drag.rotational[2]": 0.8, "drag.cd[2]": 1.4})
    q = nm.prepare(nm.params_from_vehicle(truth))
    rng = np.random.default_rng(3)
    sw = np.arange(0.0, 12.0, 1.5)
    runs = [np.array([[8, 2, 6], [2, 8, -6], [8, 8, 6], [-4, 6, 0], [6, -2, 8], [2, 8, -8],
                      [8, 4, 4], [0, 0, 0]], float),
            np.array([[4, 8, -8], [8, 0, 8], [-6, 6, 4], [6, 6, -6], [8, 2, 0], [0, 8, 6],
                      [6, -4, -4], [0, 0, 0]], float)]
    paths = [_log(folder / f"run{i}.csv", q, sw, v, 12.0, BIASES[i], rng)
             for i, v in enumerate(runs)]
    return truth, paths


@pytest.mark.slow
def test_gyro_accelerometer_depth_biases_mounting_and_late_stamps(imu_logs):
    """Fit drag coefficients with every bias free, the IMU off the CG and rotated, the
    pressure sensor aft, the 40 ms stamp delay given: every coefficient and every bias within
    3 standard errors of the truth, the channels at their noise."""
    truth, paths = imu_logs
    start = dataclasses.replace(set_values(truth, {"drag.rotational[2]": 0.45,
                                                   "drag.cd[2]": 1.07}), attitude="mrp")
    logs = [read_log(p, start) for p in paths]
    settings = Settings(dt=0.01, bias=("imu", "depth"), time_offset=LATE,
                        free_initial=("z", "mrp1", "mrp2", "mrp3", "p", "q", "r"))
    res = fit(start, logs, "drag.rotational[2],drag.cd[2]", settings=settings,
              global_starts=0, progress=None)
    assert res.converged, res.message
    cmp = truth_comparison(res, truth)
    for e in res.estimates:
        assert abs(cmp[e.name]["error_in_std_errors"]) <= 3.0, (e.name, e.value, cmp[e.name])
    biases = {s.name: s for s in res.states if s.name.startswith("bias[")}
    assert len(biases) == 14  # 7 channels x 2 logs
    for i, b in enumerate(BIASES):
        for c, v in b.items():
            s = biases[f"bias[run{i}].{c}"]
            assert abs(s.value - v) <= 3.0 * s.std_error + 1e-12, (s.name, s.value, v, s)
    assert not res.misfit, [c for c in res.checks if not c.ok]


@pytest.mark.slow
def test_pulse_width_commands_held_and_the_supply_fitted(tmp_path):
    """The t200-box on ESC pulse widths (held, switched every 2 s), logged as C<k>: the fit
    turns them into voltages through the ESC inside the simulation and finds the battery's
    15.2 V from a 16 V start (the numpy model ran on the ESC's voltages at 15.2 V)."""
    truth = _mounted(load_vehicle("t200-box"))
    truth = dataclasses.replace(truth, supply=jnp.asarray(15.2))
    th = truth.thrusters[0]
    esc = dict(neutral=float(th.esc_neutral), span=float(th.esc_span),
               deadband=float(th.esc_deadband), min_duty=float(th.esc_min_duty))
    q = nm.prepare(nm.params_from_vehicle(truth))
    sw = np.arange(0.0, 8.0, 2.0)
    # forward only: the numpy model has model.md's symmetric blade map, the T200 file a
    # reverse one of its own (cl_max_reverse), which forward commands never reach
    pwm = np.array([[1700, 1650, 1600, 1560], [1600, 1720, 1540, 1580], [1650, 1600, 1560, 1640],
                    [1500, 1500, 1500, 1500]], float)
    volts = nm.esc_voltage(pwm, 15.2, **esc)
    rng = np.random.default_rng(5)
    bias = dict.fromkeys(("p", "q", "r", "ax", "ay", "az", "depth"), 0.0)
    path = _log(tmp_path / "esc.csv", q, sw, volts, 8.0, bias, rng, commands=pwm)
    start = dataclasses.replace(truth, supply=jnp.asarray(16.0), attitude="mrp")
    log = read_log(path, start)
    assert set(log.commands) == {0, 1, 2, 3}
    settings = Settings(dt=2e-3, time_offset=LATE,
                        free_initial=("z", "mrp1", "mrp2", "mrp3", "p", "q", "r"))
    res = fit(start, [log], "supply", settings=settings, global_starts=0, progress=None)
    assert res.converged, res.message
    e = res.estimate("supply")
    assert abs(e.value - 15.2) <= 3.0 * e.std_error and e.relative_std_error < 0.01, e
