"""Steady-state bench data (identification.steady): the Blue Robotics reader, the
differentiable equilibrium, the reverse blade coefficients, fits that recover known values
(ESC keys included), the real T200 sheets and the thruster CLI (the ESC itself:
tests/test_esc.py)."""

import dataclasses
import glob
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import thruster as thr
from auvjax.stand import BenchInputs, simulate_bench
from auvjax.vehicle_file import load_thrusters, load_vehicle
from identification import steady as sd

T200 = sorted(glob.glob(str(Path(__file__).resolve().parents[2] / "shared/data/t200/*.csv")))
TRUE = dict(K1=19.0, K2=1400.0, cl_max=0.27, cd_max=0.02, cl_max_reverse=0.21,
            cd_max_reverse=0.04, esc_deadband=36.0, esc_min_duty=0.04, esc_idle_current=0.1)


def _truth():
    return dataclasses.replace(sd.t200_template(),
                               **{k: jnp.asarray(v) for k, v in TRUE.items()})


def _sheet(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


GOOD = ("pwm_us,rpm,current_A,voltage_V,power_W,force_kgf,efficiency_g_per_W\n"
        + "".join(f"{1500 + 40 * i},{300 * abs(i)},{0.5 * abs(i)},12,{6 * abs(i)},{0.1 * i},1\n"
                  for i in range(-5, 6)))


def test_reader_converts_units_and_signs(tmp_path):
    p = sd.read_bluerobotics(_sheet(tmp_path, "s12.csv", GOOD))
    assert len(p) == 11 and p.name == "s12"
    assert p.omega[-1] == pytest.approx(1500 * 2 * np.pi / 60)
    assert p.omega[0] == pytest.approx(-1500 * 2 * np.pi / 60)  # rpm unsigned in the file
    assert p.thrust[-1] == pytest.approx(0.5 * 9.80665)
    assert np.all(p.supply == 12) and np.all(p.inflow == 0)


@pytest.mark.parametrize("mutate, message", [
    (lambda t: t.replace("current_A,", "amps,", 1), "column 'current_A': missing"),
    (lambda t: t.replace("1540,300,0.5", "1540,fast,0.5", 1), ":8: column 'rpm': 'fast' is not"),
    (lambda t: t.replace(",12,18,", ",13,18,", 1), "column 'voltage_V': 13 V, but the sheet"),
    (lambda t: t.replace("1540,300,0.5,12,6,0.1,1", "1540,300,0.5,12", 1), ":8: 4 cells"),
    (lambda t: t.replace("1540,300,0.5", "1540,nan,0.5", 1), "column 'rpm': 'nan' is not finite"),
])
def test_reader_errors_name_file_line_and_column(tmp_path, mutate, message):
    p = _sheet(tmp_path, "bad.csv", mutate(GOOD))
    with pytest.raises(sd.BenchFormatError) as e:
        sd.read_bluerobotics(p)
    assert str(p) in str(e.value) and message in str(e.value), str(e.value)


@pytest.mark.slow
@pytest.mark.parametrize("asym", [False, True])
def test_steady_state_equals_a_long_simulation(asym):
    """At constant voltage and inflow, RK4 run for 3 s settles where steady_state says."""
    veh = load_vehicle("auviking")
    th = veh.thrusters[0]
    if asym:
        th = dataclasses.replace(th, cl_max_reverse=jnp.asarray(0.35),
                                 cd_max_reverse=jnp.asarray(0.6))
    veh = dataclasses.replace(veh, thrusters=(th, *veh.thrusters[1:]))
    for V, U in ((12.0, 0.0), (-9.0, 0.0), (6.0, -0.4), (-12.0, 0.5)):
        traj = simulate_bench(veh, (0,), BenchInputs.sampled([0.0], [[V]], [[U]]), 3.0, 1e-3,
                              0.5)
        Ua, Om = thr.steady_state(th, veh.rho, jnp.asarray([V]), jnp.asarray([U]))
        z_end = np.asarray(traj.z)[-1]
        assert z_end[0] == pytest.approx(float(Ua[0]), rel=1e-8, abs=1e-9), (V, U)
        assert z_end[1] == pytest.approx(float(Om[0]), rel=1e-8), (V, U)


@pytest.mark.slow
def test_steady_state_gradient_matches_finite_differences():
    th0 = dataclasses.replace(load_vehicle("auviking").thrusters[0],
                              cl_max_reverse=jnp.asarray(0.35), cd_max_reverse=jnp.asarray(0.6))
    V = jnp.asarray([12.0, -8.0, 3.0, 0.0])
    U = jnp.asarray([0.0, 0.3, -0.2, 0.0])
    keys = ("cl_max", "cd_max", "cl_max_reverse", "dbeta", "K2")

    def f(p):
        th = dataclasses.replace(th0, **{k: p[i] for i, k in enumerate(keys)})
        Ua, Om = thr.steady_state(th, 1000.0, V, U)
        return jnp.concatenate([Ua, Om / 100.0])

    p0 = jnp.asarray([float(getattr(th0, k)) for k in keys])
    J = np.asarray(jax.jacfwd(f)(p0))
    Jr = np.asarray(jax.jacrev(f)(p0))
    assert np.all(np.isfinite(J)) and np.allclose(J, Jr, rtol=1e-9, atol=1e-12)
    for i in range(len(keys)):
        h = 1e-6 * float(p0[i])
        fd = (np.asarray(f(p0.at[i].add(h))) - np.asarray(f(p0.at[i].add(-h)))) / (2 * h)
        assert np.allclose(J[:, i], fd, rtol=1e-5, atol=1e-9), keys[i]
    assert np.all(np.abs(J[[3, 7], :]) < 1e-9)  # at rest (V = U = 0): 0, not NaN


@pytest.mark.slow
def test_reverse_coefficients_are_a_smooth_blend_and_default_to_model_md():
    th = load_vehicle("auviking").thrusters[0]
    c = thr.coefficients(th, 1000.0)
    assert c.qL_rev is None  # a file without the keys: model.md's symmetric map, unchanged
    asym = dataclasses.replace(th, cl_max_reverse=th.cl_max * 0.8, cd_max_reverse=th.cd_max)
    ca = thr.coefficients(asym, 1000.0)
    T_f, _ = thr.propeller_forces(1.5, 170.0, ca)
    T_r, _ = thr.propeller_forces(-1.5, -170.0, ca)
    T_s, _ = thr.propeller_forces(1.5, 170.0, c)
    assert float(T_f) == pytest.approx(float(T_s), rel=1e-12)  # forward: the forward values
    assert -float(T_r) < float(T_f)  # reverse: less thrust at the same speed
    g = jax.grad(lambda om: thr.propeller_forces(0.0, om, ca)[0])(0.0)
    assert np.isfinite(float(g))


@pytest.mark.slow
def test_fit_recovers_esc_and_asymmetry_from_synthetic_points():
    truth = _truth()
    rng = np.random.default_rng(3)
    pwm = np.arange(1100.0, 1901.0, 8.0)
    sheets = []
    for supply in (10.0, 14.0, 18.0):
        pred = sd.predict(truth, 1000.0, pwm, supply)
        noise = {c: 0.003 * np.abs(pred[c]).max() for c in pred}
        sheets.append(sd.BenchPoints(
            f"syn{supply:g}", pwm, np.full(pwm.size, supply), np.zeros(pwm.size),
            *[pred[c] + noise[c] * rng.standard_normal(pwm.size) for c in
              ("omega", "current", "thrust")]))
    f = sd.fit_steady(sheets, "healey-asym", floor=0.003)
    assert f.converged
    th = f.thruster
    Kb_true = TRUE["K1"] / TRUE["K2"]
    for e in f.estimates:
        true = {"Kb": Kb_true, "Ra": Kb_true * float(truth.Kh) / TRUE["K2"]}.get(e.name,
                                                                               TRUE.get(e.name))
        assert abs(e.value - true) <= 3 * e.std_error + 1e-9, (e.name, e.value, true, e.std_error)
        assert e.relative_std_error < 0.1, e
    assert float(th.K1 / th.K2) == pytest.approx(Kb_true, rel=0.01)


@pytest.fixture(scope="module")
def t200():
    assert len(T200) == 4, T200
    return [sd.read_bluerobotics(p) for p in T200]


@pytest.mark.slow
def test_real_t200_held_out_supply_voltage(t200):
    """Leave one voltage out (issue 28): the shipped model fitted to three sheets predicts the
    fourth with rms errors of rpm, current and thrust within 3% of the sheet's largest value at
    12 and 16 V (inside the others) and 4% at 10 and 18 V (beyond them). healey-asym, the model
    before, missed 18 V's rpm (4.15%)."""
    rows = sd.heldout(t200, "healey-start")
    by = {r["supply"]: r for r in rows}
    for c in ("omega", "current", "thrust"):
        assert by[12.0][c] < 0.03 and by[16.0][c] < 0.03, (c, by)
        assert by[10.0][c] < 0.04 and by[18.0][c] < 0.04, (c, by)


@pytest.mark.slow
def test_thruster_cli_fit_and_predict(tmp_path, t200, capsys):
    from auvjax.cli import main

    out, rep = tmp_path / "t200.toml", tmp_path / "t200.json"
    status = main(["thruster", "fit", *T200, "--format", "bluerobotics", "--no-compare",
                   "--out", str(out), "--report", str(rep), "--plot", str(tmp_path / "t.png")])
    assert status == 0, capsys.readouterr()
    (th,) = load_thrusters(out)
    assert th.asymmetric and th.has_esc
    report = json.loads(rep.read_text())
    assert report["converged"] and set(report["parameters"]) >= {"esc_min_duty", "cl_max_reverse"}
    # The thruster file holds the fitted values the report gives (those that are keys of the
    # file; the report also names model constants such as Kb), and says it converged.
    keys = [name for name in report["parameters"] if hasattr(th, name)]
    assert {"esc_min_duty", "cl_max_reverse"} <= set(keys)
    for name in keys:
        q = report["parameters"][name]
        assert float(getattr(th, name)) == pytest.approx(q["value"], rel=1e-6), name
    assert out.read_text().splitlines()[0].endswith("; converged")
    assert report["held"]["esc_deadband"] == pytest.approx(30.0)  # the narrowest edge
    assert report["held"]["cd_max"] == 0.0 and "dbeta" in report["parameters"]
    assert 0.5 < report["held"]["esc_start_voltage"] < 1.0  # (0.76 V)
    pred_csv = tmp_path / "pred.csv"
    assert main(["thruster", "predict", str(out), T200[1], "--format", "bluerobotics",
                 "--out", str(pred_csv)]) == 0
    lines = pred_csv.read_text().splitlines()
    assert lines[0] == "pwm_us,voltage_V,rpm,current_A,force_kgf"
    rows = np.loadtxt(pred_csv, delimiter=",", skiprows=1)
    assert rows.shape == (len(t200[1]), 5)
    assert np.array_equal(rows[:, 0], t200[1].pwm)  # every row, in order
    rel = np.abs(rows[:, 4] - t200[1].thrust / sd.KGF).max() / np.abs(t200[1].thrust).max() * 9.8
    assert rel < 0.5
    # an output that is an input is refused before anything is computed
    assert main(["thruster", "predict", str(out), T200[1], "--format", "bluerobotics",
                 "--out", T200[1]]) == 2
