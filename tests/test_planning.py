"""Predicted information (auvjax.design.planning, ``auvjax plan``) against what a fit reports.

The logs are made by the plain-numpy model under solve_ivp (benchmarks/study_cases.py), with
noise and a dropout per channel; the fit is the default one. The prediction is made before
any data, from the same runs, suite and vehicle: each coefficient's predicted standard error
must be what the fit then reports (within the spread the robustness study measured, 0.84 to
1.29x), for every coefficient the design frees.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import study_cases as sc  # noqa: E402

from auvjax.cli import main  # noqa: E402
from auvjax.design.planning import predict  # noqa: E402
from auvjax.scenarios import Scenario  # noqa: E402
from identification import fit, read_log  # noqa: E402
from identification.sensors import load_sensors  # noqa: E402

FREE = "drag.cd[0],drag.cd[2],drag.rotational[2],thrusters.port.gamma,thrusters.vertical.dbeta"
TRUTH = {"drag.cd[0]": 1.3, "drag.cd[2]": 0.9, "drag.rotational[2]": 0.7,
         "thrusters.port.gamma": 1.4, "thrusters.vertical.dbeta": 0.8}
RUNS = [
    ("dive", 12.0, {2: [(0, 0), (1, 0), (3, 12.0), (8, 12.0), (8.3, -8.0)]}),
    ("surge", 12.0, {0: [(0, 0), (1, 0), (2, 12.0), (7, 12.0), (7.2, -8.0)],
                     1: [(0, 0), (1, 0), (1.5, 6.0)]}),
]
POSES = [(0.5, -0.3, 0.4), (-1.0, 0.2, -1.2)]


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    from auvjax.fields import set_values
    from auvjax.logwriter import write_log
    from auvjax.vehicle_file import load_vehicle

    folder = tmp_path_factory.mktemp("plan")
    start = load_vehicle("auviking")
    truth = set_values(start, TRUTH)
    q = sc.nm.prepare(sc.nm.params_from_vehicle(truth))
    rng = np.random.default_rng(3)
    logs = []
    for run, pose in zip(RUNS, POSES, strict=True):
        cols, order, _, _ = sc.make_log(q, run, pose, sc.SUITES["full"], rng)
        path = folder / f"{run[0]}.csv"
        write_log(path, cols, {"vehicle": "AUViking", "mode": "free"}, order)
        logs.append(read_log(path, start))
    return start, truth, fit(start, logs, FREE, progress=None)


@pytest.mark.slow
def test_predicted_standard_errors_are_what_the_fit_reports(fitted):
    start, truth, result = fitted
    assert result.converged and not result.misfit
    runs = [Scenario(name, dur, {k + 1: tuple(map(tuple, pts)) for k, pts in prof.items()},
                     initial={"x": p[0], "y": p[1], "psi": p[2]})
            for (name, dur, prof), p in zip(RUNS, POSES, strict=True)]
    # made at the fitted values, as a team would plan its next test from its estimates
    pr = predict(result.vehicle, runs, FREE, load_sensors("full"))
    for e in result.estimates:
        p = pr.estimate(e.name)
        assert p.value == pytest.approx(e.value, rel=1e-12)
        assert 0.75 <= e.std_error / p.std_error <= 1.35, (e.name, e.std_error, p.std_error)
    assert np.isfinite(pr.log_det) and pr.trace_cov > 0
    assert pr.worst_rse == max(e.relative_std_error for e in pr.estimates)
    # with the other coefficients known: never worse than jointly, and what a prediction
    # that frees that coefficient alone gives (the same runs, initial states still free)
    for e, a in zip(pr.estimates, pr.alone, strict=True):
        assert 0 < a <= e.relative_std_error * (1 + 1e-9), e.name
    one = predict(result.vehicle, runs, "thrusters.port.gamma", load_sensors("full"))
    assert one.estimates[0].relative_std_error == pytest.approx(
        pr.alone[3], rel=1e-6)
    assert one.alone[0] == pytest.approx(one.estimates[0].relative_std_error, rel=1e-9)
    # more of the same runs: the information adds (twice the runs, half the covariance)
    pr2 = predict(result.vehicle, runs + runs, FREE, load_sensors("full"))
    for a, b in zip(pr.estimates, pr2.estimates, strict=True):
        assert b.std_error == pytest.approx(a.std_error / np.sqrt(2), rel=0.02)
    assert pr2.log_det == pytest.approx(pr.log_det + len(pr.estimates) * np.log(2), abs=0.05)


@pytest.mark.slow
def test_plan_cli_prints_and_reports(tmp_path, capsys):
    sc_file = tmp_path / "spin.toml"
    sc_file.write_text('name = "spin"\nduration = 6.0\n[voltages]\n'
                       "V1 = [[0, 0], [1, 0], [1.5, 8]]\nV2 = [[0, 0], [1, 0], [1.5, -8]]\n")
    rep = tmp_path / "plan.json"
    assert main(["plan", "auviking", "--free", "drag.rotational[2],thrusters.port.gamma",
                 "--sensors", "usbl-gyro", "--evaluate", f"{sc_file}", "--report",
                 str(rep)]) == 0
    out = capsys.readouterr().out
    assert "drag.rotational[2]" in out and "criteria: D" in out
    data = json.loads(rep.read_text())
    assert data["runs"] == ["spin"] and set(data["parameters"]) == {
        "drag.rotational[2]", "thrusters.port.gamma"}
    p = data["parameters"]["drag.rotational[2]"]
    assert 0 < p["predicted_std_error"] and p["identifiable"] == (
        p["predicted_relative_std_error"] <= 0.02 and not p["reasons"])


@pytest.mark.parametrize("argv,what", [
    (["--evaluate", "backflip"], "--evaluate 'backflip': not one of"),
    (["--sensors", "nosuch"], "nosuch: no such sensor suite"),
    (["--free", "drag.nothing"], "drag.nothing"),
])
def test_plan_refuses_bad_input_before_compute(argv, what, capsys):
    base = {"--free": "drag.cd[0]", "--sensors": "typical", "--evaluate": "dive"}
    for i in range(0, len(argv), 2):
        base[argv[i]] = argv[i + 1]
    args = ["plan", "auviking"] + [x for kv in base.items() for x in kv]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert what in err and len(err.strip().splitlines()) == 1, err
