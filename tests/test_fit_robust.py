"""Identification on logs auvjax did not make: the plain-numpy model under solve_ivp (rtol 1e-9).

Sensor suites unlike the synthetic study's (no gyros, position at 2 Hz with 5 cm noise, DVL at
5 Hz; or gyros and motor currents with position at 1 Hz, no tachometers), fitted with the
default settings of :func:`identification.fit` (continuation, free initial pose and
velocities, the data's own noise). Each test asserts on every coefficient its design frees:
they are the ones its manoeuvres excite (the others are set to the truth).
"""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import study_cases as sc  # noqa: E402

from identification import fit, read_log, truth_comparison  # noqa: E402

FREE = "drag.cd[0],drag.cd[2],drag.rotational[2],thrusters.port.gamma,thrusters.port.dbeta"
TRUTH = {"drag.cd[0]": 1.45, "drag.cd[1]": 0.8, "drag.cd[2]": 0.75,
         "drag.rotational[0]": 0.5, "drag.rotational[1]": 2.4, "drag.rotational[2]": 0.9,
         "thrusters.port.gamma": 1.6, "thrusters.starboard.gamma": 0.7,
         "thrusters.vertical.gamma": 1.2, "thrusters.port.dbeta": 0.7,
         "thrusters.starboard.dbeta": 1.3, "thrusters.vertical.dbeta": 0.9}


def _runs():
    """A dive, a surge with a reversal through zero thrust, and a turn, 12 s each."""
    return [
        ("dive", 12.0, {2: [(0, 0), (1, 0), (3, 12.0)]}),
        ("surge", 12.0, {0: [(0, 0), (1, 0), (2, 12.0), (7, 12.0), (7.2, -8.0)],
                         1: [(0, 0), (1, 0), (2, 12.0), (7, 12.0), (7.2, -8.0)]}),
        ("turn", 12.0, {0: [(0, 0), (1, 0), (1.5, 6.0), (8, 6.0), (8.3, -6.0)],
                        1: [(0, 0), (1, 0), (1.5, 2.0)]}),
    ]


def _write(folder, suite):
    from auvjax.fields import expand_paths, get_value, set_values
    from auvjax.logwriter import write_log
    from auvjax.vehicle_file import load_vehicle

    truth = set_values(load_vehicle("auviking"), TRUTH)
    # the start: the file's values for the freed coefficients, the truth for the rest
    vehicle = set_values(truth, {p: float(get_value(load_vehicle("auviking"), p))
                                 for p in expand_paths(truth, FREE)})
    q = sc.nm.prepare(sc.nm.params_from_vehicle(truth))
    rng = np.random.default_rng(7)
    paths = []
    for run, pose in zip(_runs(), [(0.5, -0.3, 0.4), (-1.0, 0.2, -1.2), (0.0, 0.0, 2.0)],
                         strict=True):
        cols, order, _, _ = sc.make_log(q, run, pose, sc.SUITES[suite], rng)
        path = folder / f"{run[0]}.csv"
        write_log(path, cols, {"vehicle": "AUViking", "mode": "free"}, order)
        paths.append(path)
    return vehicle, truth, paths


@pytest.fixture(scope="module")
def no_gyro_logs(tmp_path_factory):
    """Depth, AHRS and tachometers at 50 Hz, DVL at 5 Hz, x y at 2 Hz (5 cm); no gyros."""
    return _write(tmp_path_factory.mktemp("nogyro"), "ahrs-dvl-tach")


@pytest.fixture(scope="module")
def gyro_current_logs(tmp_path_factory):
    """Gyros, AHRS at 25 Hz, depth at 10 Hz, currents, x y at 1 Hz (10 cm); no DVL or rpm."""
    return _write(tmp_path_factory.mktemp("gyrocur"), "gyro-current")


def _check(result, truth, k=3.0):
    assert result.converged, result.message
    assert not result.misfit, [c for c in result.checks if not c.ok]
    cmp = truth_comparison(result, truth)
    for e in result.estimates:
        assert abs(cmp[e.name]["error_in_std_errors"]) <= k, (e.name, e.value, cmp[e.name])
        assert e.relative_std_error < 0.1, e


@pytest.fixture(scope="module")
def no_gyro_fit(no_gyro_logs):
    vehicle, truth, paths = no_gyro_logs
    logs = [read_log(p, vehicle) for p in paths]
    return fit(vehicle, logs, FREE, progress=None), truth, logs


@pytest.mark.slow
def test_no_gyros_two_hz_position_default_fit_reaches_truth(no_gyro_fit):
    result, truth, _ = no_gyro_fit
    _check(result, truth)
    # the weights are the data's noise (third differences), not the residuals'
    assert result.noise["x"] == pytest.approx(0.05, rel=0.35)
    assert result.noise["theta"] == pytest.approx(0.005, rel=0.1)
    assert {c.channel for c in result.checks} >= {"x", "y", "z", "u", "Omega1"}


@pytest.mark.slow
def test_start_twice_off_on_every_coefficient(no_gyro_fit):
    result0, truth, logs = no_gyro_fit
    start = {e.name: 2.0 * e.initial for e in result0.estimates}
    result = fit(result0.start_vehicle, logs, FREE, start=start, reuse=result0.problem,
                 progress=None)
    _check(result, truth)
    for a, b in zip(result.estimates, result0.estimates, strict=True):
        assert a.value == pytest.approx(b.value, abs=0.1 * b.std_error)


@pytest.mark.slow
def test_gyros_and_currents_without_dvl_or_tachometers(gyro_current_logs):
    vehicle, truth, paths = gyro_current_logs
    logs = [read_log(p, vehicle) for p in paths]
    result = fit(vehicle, logs, FREE, progress=None)
    _check(result, truth)


@pytest.mark.slow
def test_misfit_is_reported_per_log_and_channel(no_gyro_fit):
    """A wrong, fixed coefficient (the sway drag 2x off) leaves residuals the noise cannot
    explain: the report names the log and channel instead of raising the noise to match."""
    from auvjax.fields import set_values

    result0, truth, logs = no_gyro_fit
    wrong = set_values(result0.start_vehicle, {"drag.rotational[0]": 0.05,
                                               "drag.cd[1]": 3.0})
    result = fit(wrong, logs, FREE, progress=None, global_starts=0)
    assert result.misfit
    bad = {(c.log, c.channel) for c in result.checks if not c.ok}
    assert ("turn", "y") in bad or ("turn", "v") in bad, bad
    assert any(w.startswith("misfit: turn: channel") for w in result.warnings)
    # the noise used stays the data's
    assert result.noise["v"] == pytest.approx(result0.noise["v"])


@pytest.mark.slow
def test_unconverged_fit_is_loud(no_gyro_logs, tmp_path, capsys):
    """One iteration: exit status 1, NOT converged in the header and the report, the reason and
    what to try, and no identifiability verdicts issued as if at the optimum."""
    import json

    from auvjax.cli import main
    from auvjax.vehicle_file import save_vehicle

    vehicle, truth, paths = no_gyro_logs
    out, rep = tmp_path / "fitted.toml", tmp_path / "fit.json"
    start = tmp_path / "start.toml"
    save_vehicle(vehicle, start)
    status = main(["fit", str(start), *map(str, paths), "--free", FREE, "--max-iterations", "1",
                   "--no-continuation", "--global-starts", "0", "--out", str(out),
                   "--report", str(rep)])
    text = capsys.readouterr().out
    assert status == 1
    assert "NOT converged" in out.read_text().splitlines()[0] + out.read_text()[:400]
    report = json.loads(rep.read_text())
    assert report["converged"] is False
    assert "raise --max-iterations" in report["message"]
    assert all(not p["identifiable"] and p["reasons"][0].startswith("not judged")
               for p in report["parameters"].values())
    assert "fit: NOT converged" in text


# --------------------------------------------------------------------------------------------
# Issue 28: a correlated but well-determined pair is identifiable, with a note


def _zigzag(duration=8.0):
    """Alternating differential thrust (12 V / 4 V, swapped every 2 s) after 1 s at rest."""
    def side(k0):
        pts = [(0.0, 0.0), (1.0, 0.0)]
        for k in range(int(duration // 2)):
            v = 12.0 if (k + k0) % 2 else 4.0
            pts += [(1.0 + 2 * k + 0.1, v), (1.0 + 2 * k + 2.0, v)]
        return pts
    return ("zigzag", duration, {0: side(0), 1: side(1)})


PAIR = {"thrusters.port.dbeta": 0.8, "thrusters.starboard.dbeta": 1.2}


@pytest.fixture(scope="module")
def dbeta_pair_fit(tmp_path_factory):
    """A zigzag logged by position, AHRS and gyros only (no thruster feedback): its yaw pins the
    difference of the two horizontal thrusters' duct coefficients far better than their sum."""
    from auvjax.fields import set_values
    from auvjax.logwriter import write_log
    from auvjax.vehicle_file import load_vehicle

    truth = set_values(load_vehicle("auviking"), PAIR)
    q = sc.nm.prepare(sc.nm.params_from_vehicle(truth))
    cols, order, _, _ = sc.make_log(q, _zigzag(), (0.0, 0.0, 0.0), sc.SUITES["usbl-gyro"],
                                    np.random.default_rng(3))
    path = tmp_path_factory.mktemp("pair") / "zigzag.csv"
    write_log(path, cols, {"vehicle": "AUViking", "mode": "free"}, order)
    vehicle = load_vehicle("auviking")
    return fit(vehicle, [read_log(path, vehicle)], ",".join(PAIR), progress=None), truth


@pytest.mark.slow
def test_a_correlated_well_determined_pair_is_identifiable_with_a_note(dbeta_pair_fit):
    result, truth = dbeta_pair_fit
    assert result.converged and not result.misfit
    cmp = truth_comparison(result, truth)
    a, b = PAIR
    for e in result.estimates:
        assert abs(cmp[e.name]["error_in_std_errors"]) <= 3, (e, cmp[e.name])
        assert e.relative_std_error < 0.02 and e.identifiable and not e.reasons, e
    assert result.correlation[0, 1] > 0.95  # the old rule called both "not identifiable"
    assert not any(w.startswith("not identifiable") for w in result.warnings), result.warnings
    (note,) = result.correlation_notes
    assert note.names == (a, b) and note.correlation == pytest.approx(result.correlation[0, 1])
    assert note.difference_relative < note.sum_relative  # the yaw pins the difference
    # the standard errors of the combinations follow from the two and their correlation
    ra, rb = (e.relative_std_error for e in result.estimates)
    c = note.correlation
    assert note.sum_relative == pytest.approx(np.sqrt(ra**2 + rb**2 + 2 * c * ra * rb))
    sa, sb = (e.std_error for e in result.estimates)
    assert note.difference_std_error == pytest.approx(np.sqrt(sa**2 + sb**2 - 2 * c * sa * sb))
    assert "pin their difference better than their sum" in note.text


@pytest.mark.slow
def test_the_plan_prediction_gives_the_fit_s_verdicts_and_notes(dbeta_pair_fit):
    """auvjax plan --evaluate (the Cramer-Rao prediction) on the same run and sensors: the
    same verdicts, the same note, standard errors near the fit's."""
    from auvjax.design.planning import predict
    from auvjax.scenarios import Scenario

    result, truth = dbeta_pair_fit
    name, duration, prof = _zigzag()
    scenario = Scenario(name, duration, {k + 1: tuple(p) for k, p in prof.items()})
    pred = predict(truth, [scenario], ",".join(PAIR), sc.SUITES["usbl-gyro"])
    for e, f in zip(pred.estimates, result.estimates, strict=True):
        assert e.identifiable == f.identifiable and e.reasons == f.reasons
        assert e.std_error == pytest.approx(f.std_error, rel=0.3)
    (note,) = pred.notes
    assert note.names == result.correlation_notes[0].names
    assert note.difference_relative < note.sum_relative
