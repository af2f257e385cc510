"""Feature targets (identification.features) and the calibration to the seed's figures.

Feature values are checked against the post-processed run they summarise, their Jacobian
against central differences, the fit by recovering known coefficients from synthetic
targets; the shipped calibrated vehicle against its own claims (bounds, untouched values).
"""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import load_vehicle, outputs, set_values, simulate
from auvjax.cli import main
from auvjax.fields import expand_paths, get_value, scalar_paths
from auvjax.scenarios import Scenario
from auvjax.studies import calibration_targets
from auvjax.vehicle_file import builtin_vehicles
from identification import FeatureError, Run, Target, fit_features, sensitivity
from identification.features import FeatureProblem, parse_feature
from identification.parameters import ParameterSpace

DIVE = Scenario("short_dive", 3.0, {3: ((0.0, 0.0), (1.0, 12.0))})
SURGE = Scenario("short_surge", 3.0, {1: ((0.0, 0.0), (1.0, 12.0)), 2: ((0.0, 0.0), (1.0, 12.0))})
RUNS = [Run("dive", DIVE), Run("surge", SURGE, {"drag.cp_pos[0][2]": -0.0508})]


def _targets(values=None):
    v = values or {}
    return [
        Target("depth", "dive", "depth_change", v.get("depth", 0.3), 0.03),
        Target("current", "dive", "final:current3", v.get("current", 13.0), 1.3),
        Target("rise", "surge", "rise", v.get("rise", 0.01), 0.001),
        Target("speed", "surge", "top_speed", v.get("speed", 0.2), 0.02),
    ]


@pytest.mark.slow
def test_features_equal_the_post_processed_run(auviking):
    sc = DIVE
    veh = auviking
    traj = simulate(veh, sc.profile(veh), sc.duration, sc.dt, sc.output_dt)
    out = outputs(veh, traj)
    tg = [Target("a", "dive", "depth_change", 1.0, 1.0),
          Target("b", "dive", "final:current3", 1.0, 1.0),
          Target("c", "dive", "max:thrust3", 1.0, 1.0),
          Target("d", "dive", "mean:zdot@1:2", 1.0, 1.0),
          Target("e", "dive", "maxabs:Ua3", 1.0, 1.0),
          Target("f", "dive", lambda tr, v: tr.x[-1, 8] ** 2, 1.0, 1.0)]
    space = ParameterSpace(veh, "drag.cd[2]")
    prob = FeatureProblem(veh, [Run("dive", sc)], tg, space)
    f, ok = prob.features(space.theta0())
    assert ok
    window = (out["t"] >= 1.0 - 1e-9) & (out["t"] <= 2.0 + 1e-9)
    expected = [out["z"][-1] - out["z"][0], out["current3"][-1], out["thrust3"].max(),
                out["zdot"][window].mean(), np.abs(out["Ua3"]).max(), out["z"][-1] ** 2]
    np.testing.assert_allclose(f, expected, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("spec, message", [
    ("nope", "neither a metric"),
    ("final:bogus", "unknown channel"),
    ("median:z", "unknown statistic"),
    ("mean:z@40:50", "holds no sample"),
    ("mean:z@a:b", "window"),
])
def test_bad_feature_specs_fail_before_compute(spec, message):
    with pytest.raises(FeatureError, match=message):
        parse_feature(spec, np.linspace(0, 3, 301), ["z", "current3"], "target 't'")


def test_bad_problem_setups_fail_before_compute(auviking):
    space = ParameterSpace(auviking, "body.buoyancy")
    cases = [
        ([Target("x", "nowhere", "rise", 1.0, 0.1)], {}, [Run("dive", DIVE)], "unknown run"),
        ([Target("x", "dive", "rise", 1.0, 0.0)], {}, [Run("dive", DIVE)], "tolerance"),
        ([Target("x", "dive", "rise", math.nan, 0.1)], {}, [Run("dive", DIVE)], "not finite"),
        ([Target("x", "dive", "rise", 1.0, 0.1)], {"body.buoyancy": ("body.mass", 1.0)},
         [Run("dive", DIVE)], "free parameter"),
        ([Target("x", "dive", "rise", 1.0, 0.1)], {}, [Run("dive", DIVE, {"body.buoyancy": 1.0})],
         "free parameter"),
        ([Target("x", "dive", "rise", 1.0, 0.1)], {}, [Run("dive", DIVE), Run("dive", DIVE)],
         "duplicate"),
        ([], {}, [Run("dive", DIVE)], "no targets"),
    ]
    for targets, links, runs, message in cases:
        with pytest.raises(FeatureError, match=message):
            FeatureProblem(auviking, runs, targets, space, links)
    with pytest.raises(FeatureError, match="no such target"):
        fit_features(auviking, RUNS, _targets(), "body.buoyancy", fitted=["bogus"])


@pytest.mark.slow
def test_jacobian_matches_central_differences(auviking):
    free = ["body.buoyancy", "thrusters.*.cl_max", "body.center_of_buoyancy[2]"]
    space = ParameterSpace(auviking, free, tie=["thrusters.*.cl_max"])
    prob = FeatureProblem(auviking, RUNS, _targets(), space)
    th0 = space.theta0() + np.array([0.001, 0.05, -0.1])
    f, ok, J = prob.linearize(th0)
    assert ok and J.shape == (4, 3)
    h = 1e-5
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        fd = (prob.features(th0 + e)[0] - prob.features(th0 - e)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, j], fd, rtol=2e-5, atol=1e-8 * np.abs(f).max())


@pytest.mark.slow
def test_fit_recovers_known_coefficients(auviking):
    truth = set_values(auviking, {"body.buoyancy": 313.92 + 2.0,
                                  **{p: 0.38 for p in expand_paths(auviking, "thrusters.*.cl_max")},
                                  "body.center_of_buoyancy[2]": -0.03})
    space = ParameterSpace(truth, "drag.cd[0]")
    measured, ok = FeatureProblem(truth, RUNS, _targets(), space).features(space.theta0())
    assert ok
    targets = _targets(dict(zip(("depth", "current", "rise", "speed"), measured, strict=True)))
    free = ["body.buoyancy", "thrusters.*.cl_max", "body.center_of_buoyancy[2]"]
    res = fit_features(auviking, RUNS, targets, free, tie=["thrusters.*.cl_max"],
                       bounds={"body.buoyancy": (300.0, 330.0),
                               "body.center_of_buoyancy[2]": (-0.06, -0.005)},
                       progress=None)
    assert res.converged
    assert res.estimate("body.buoyancy").value == pytest.approx(315.92, abs=1e-4)
    assert res.estimate("thrusters.*.cl_max").value == pytest.approx(0.38, rel=1e-5)
    assert res.estimate("body.center_of_buoyancy[2]").value == pytest.approx(-0.03, rel=1e-4)
    fitted = res.vehicle
    assert float(get_value(fitted, "thrusters.vertical.cl_max")) == pytest.approx(0.38, rel=1e-5)
    for t in res.targets:
        assert abs(t.residual) < 1e-3
        assert t.fitted
    for e in res.estimates:
        assert 0 < e.std_error < math.inf
    # Refit with one target reported only, reusing the compiled problem.
    again = fit_features(auviking, RUNS, targets, free, tie=["thrusters.*.cl_max"],
                         bounds={"body.buoyancy": (300.0, 330.0),
                                 "body.center_of_buoyancy[2]": (-0.06, -0.005)},
                         fitted=["depth", "current", "rise"], reuse=res.problem, progress=None)
    assert not again.target("speed").fitted
    assert [t.fitted for t in again.targets] == [True, True, True, False]
    f_again, _ = res.problem.features(again.theta)  # the unfitted target is still evaluated
    assert again.target("speed").value == pytest.approx(f_again[3], rel=1e-12)
    assert again.jacobian.shape == (3, 3)
    with pytest.raises(FeatureError, match="reuse"):
        fit_features(auviking, RUNS, targets, ["body.buoyancy"], reuse=res.problem,
                     progress=None)


@pytest.mark.slow
def test_links_mirror_a_fitted_path_and_sensitivity_is_relative(auviking):
    links = {"thrusters.starboard.position[1]": ("thrusters.port.position[1]", -1.0)}
    space = ParameterSpace(auviking, "thrusters.port.position[1]")
    prob = FeatureProblem(auviking, RUNS, _targets(), space, links)
    veh = prob.vehicle_at(jnp.asarray([0.2]))  # linear: p = p0 + |p0| theta = -0.2
    assert float(get_value(veh, "thrusters.port.position[1]")) == pytest.approx(-0.2)
    assert float(get_value(veh, "thrusters.starboard.position[1]")) == pytest.approx(0.2)
    s = sensitivity(auviking, RUNS, _targets(), ["body.buoyancy", "drag.rotational[2]"])
    assert s.parameters == ("body.buoyancy", "drag.rotational[2]")
    # Yaw drag does nothing in a straight dive or surge; buoyancy moves the dive's depth.
    np.testing.assert_allclose(s.matrix[:, 1], 0.0, atol=1e-9)
    assert abs(s.matrix[0, 0]) > 1.0
    assert math.isinf(s.relative_std_error[1])
    # d r / d theta is B dr/dB: compare with a finite difference in B.
    sp = ParameterSpace(auviking, "body.buoyancy", transforms={"body.buoyancy": "linear"})
    pr = FeatureProblem(auviking, RUNS, _targets(), sp)
    d = 1e-6
    fd = (pr.features(np.array([d]))[0] - pr.features(np.array([-d]))[0]) / (2 * d)
    np.testing.assert_allclose(s.matrix[:, 0], fd / pr.tol, rtol=1e-5)


def test_seed_targets_and_unknowns_are_consistent():
    names = [s.target.name for s in calibration_targets.TARGETS]
    assert len(set(names)) == len(names)
    for s in calibration_targets.TARGETS:
        assert s.target.tolerance == pytest.approx(0.1 * abs(s.target.value))
        assert s.fitted or s.reason
        assert s.quote
    for u in calibration_targets.UNKNOWNS:
        lo, hi = u.bounds
        assert lo < hi and u.justification
        assert u.fitted or u.reason
    ref = load_vehicle("auviking")
    for u in calibration_targets.UNKNOWNS:
        lo, hi = u.bounds
        assert lo < calibration_targets.unknown_value(ref, u.name) < hi, u.name
    m = calibration_targets.motor_figures(ref, 2, 12.0, 14.0)
    assert m["electrical"] == pytest.approx(168.0)
    assert m["shaft_max"] == pytest.approx(144.0 / (4 * m["Ra"]))
    assert m["shaft_max"] < 77.0 < m["electrical"]


def test_shipped_calibrated_vehicle_keeps_its_claims():
    ref = load_vehicle("auviking")
    cal = load_vehicle("auviking-calibrated")
    fitted_paths = set()
    for u in calibration_targets.UNKNOWNS:
        if u.fitted:
            lo, hi = u.bounds
            value = calibration_targets.unknown_value(cal, u.name)
            assert lo < value < hi, u.name
            assert value != pytest.approx(calibration_targets.unknown_value(ref, u.name), rel=1e-9)
            fitted_paths |= set(expand_paths(cal, u.name))
    # The mirrored starboard y follows the port one, which is not fitted: unchanged too.
    for p in scalar_paths(ref):
        if p not in fitted_paths:
            assert float(get_value(cal, p)) == float(get_value(ref, p)), p
    raw = builtin_vehicles()["auviking-calibrated"].read_text()
    assert "# Written by: auvjax calibrate --out auvjax/data/auviking-calibrated.toml" in raw
    assert raw.count("fitted ") >= 5
    assert "not calibrated" in raw


def test_calibrate_cli_rejects_bad_input_before_compute(capsys):
    assert main(["calibrate", "--include", "bogus", "--no-checks"]) == 2
    assert "not a seed target" in capsys.readouterr().err
    assert main(["calibrate", "--report", "x.txt"]) == 2
    assert ".md" in capsys.readouterr().err
    assert main(["calibrate", "--max-iterations", "0"]) == 2
    assert "at least 1" in capsys.readouterr().err
    assert main(["calibrate", "nope.toml"]) == 2
    assert "cannot read" in capsys.readouterr().err
