"""auvjax predict (identification.predict): open-loop prediction from a log's inputs and its
first seconds, scored by compare's Fit; on logs of the plain-numpy model (solve_ivp), not of
auvjax."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import numpy_model as nm  # noqa: E402

from auvjax.cli import main  # noqa: E402
from auvjax.fields import set_values
from auvjax.logwriter import write_log  # noqa: E402
from auvjax.vehicle_file import load_vehicle  # noqa: E402
from identification import Settings, read_log  # noqa: E402
from identification.predict import predict  # noqa: E402

GYRO_BIAS = (0.02, -0.04, 0.01)


@pytest.fixture(scope="module")
def turning_log(tmp_path_factory):
    """AUViking turning on its port thruster with the vertical one pulsing, 10 s at 100 Hz:
    gyro (biased), depth; voltages on every row."""
    folder = tmp_path_factory.mktemp("predict")
    v = load_vehicle("auviking")
    q = nm.prepare(nm.params_from_vehicle(v))
    t = np.arange(1001) / 100.0
    V = np.zeros((t.size, 3))
    V[:, 0] = np.interp(t, [0, 1, 2, 6, 7, 10], [0, 0, 8, 8, -6, -6])
    V[:, 2] = np.interp(t, [0, 3, 4, 5, 6, 10], [0, 0, 6, 6, 0, 0])
    x0 = np.zeros(18)
    x0[8], x0[9] = 1.5, 0.05
    sol = nm.solve_ivp_run(q, t, V, 10.0, t_eval=t, x0=x0, method="DOP853", rtol=1e-9,
                           atol=1e-11)
    ins = nm.instruments(sol.y.T, V, q)
    rng = np.random.default_rng(11)
    cols = {"t": t, **{f"V{k + 1}": V[:, k] for k in range(3)}}
    for c, b in zip("pqr", GYRO_BIAS, strict=True):
        cols[c] = ins[c] + b + 0.002 * rng.standard_normal(t.size)
    cols["depth"] = ins["depth"] + 0.003 * rng.standard_normal(t.size)
    path = folder / "turn.csv"
    write_log(path, cols, {"mode": "free"})
    return v, path


@pytest.mark.slow
def test_prediction_of_the_true_vehicle_fits_and_finds_the_start(turning_log):
    """With the vehicle that made the log, the window's estimate finds the start (roll 0.05
    rad, depth 1.5 m, at rest) and the gyro biases, and the prediction after it is at the
    noise on p, q, r (Fit > 98% on the turn's r); a vehicle with 3x the yaw damping predicts
    r clearly worse."""
    v, path = turning_log
    log = read_log(path, v)
    pred = predict(v, log, 2.0, settings=Settings(dt=0.01))
    assert pred.ok
    assert set(pred.channels) == {"p", "q", "r", "depth"}
    for c in ("p", "q", "r"):  # at the noise (0.002 rad/s) over the 8 s after the window
        assert pred.scores[c].rmse < 2.5 * 0.002, (c, pred.scores[c])
        # predicted at the channel's own samples, all of them
        np.testing.assert_array_equal(pred.channels[c]["t"], log.samples(c)[0])
    start = {s.name.split(".", 1)[1]: s.value for s in pred.start}
    assert abs(start["phi"] - 0.05) < 0.01 and abs(start["z"] - 1.5) < 0.01
    for c in ("phidot", "thetadot", "psidot"):  # it started at rest
        assert abs(start[c]) < 0.01, (c, start[c])
    biases = {s.name.split(".")[-1]: s.value for s in pred.start if s.name.startswith("bias")}
    np.testing.assert_allclose([biases[c] for c in "pqr"], GYRO_BIAS, atol=5e-3)
    assert pred.scores["r"].fit_percent > 98.0
    worse = predict(set_values(v, {"drag.rotational[2]": 3 * float(v.drag.rotational[2])}),
                    log, 2.0, settings=Settings(dt=0.01))
    assert worse.scores["r"].fit_percent < pred.scores["r"].fit_percent - 5.0


@pytest.mark.slow
def test_the_command_writes_channels_report_and_figure(turning_log, tmp_path, capsys):
    v, path = turning_log
    out, rep, png = tmp_path / "pred.csv", tmp_path / "pred.json", tmp_path / "pred.png"
    rc = main(["predict", "auviking", str(path), "--window", "2", "--dt", "0.01",
               "--out", str(out), "--report", str(rep), "--plot", str(png)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "Fit over t >= 2 s" in printed
    report = json.loads(rep.read_text())
    assert report["window_s"] == 2.0 and set(report["channels"]) == {"p", "q", "r", "depth"}
    assert report["channels"]["r"]["fit_percent"] > 98.0
    assert png.read_bytes()[:4] == b"\x89PNG"
    # the CSV: t and every channel at its own sample times, the prediction's numbers
    text = out.read_text().splitlines()
    header = [ln for ln in text if not ln.startswith("#")][0].split(",")
    assert header == ["t", "p", "q", "r", "depth"]
    assert "# mode: prediction" in text


@pytest.mark.parametrize("argv, words", [
    (["--window", "0"], "--window must be a positive"),
    (["--window", "20"], "spans only"),
    (["--window", "2", "--dt", "-1"], "--dt must be a positive"),
    (["--window", "2", "--bias", "gps"], "--bias"),
])
def test_bad_options_are_refused_before_compute(turning_log, capsys, argv, words):
    _, path = turning_log
    assert main(["predict", "auviking", str(path), *argv]) == 2
    assert words in capsys.readouterr().err


def test_an_output_over_the_log_and_a_bench_log_are_refused(turning_log, tmp_path, capsys):
    _, path = turning_log
    assert main(["predict", "auviking", str(path), "--out", str(path)]) == 2
    assert "is also an input" in capsys.readouterr().err
    bench = tmp_path / "bench.csv"
    bench.write_text("# mode: bench\nt,V1,thrust1\n0,0,0\n1,1,1\n2,1,1\n3,1,1\n")
    assert main(["predict", "auviking", str(bench)]) == 2
    assert "free-swimming" in capsys.readouterr().err
