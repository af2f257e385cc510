"""Sensor-suite files (identification.sensors) and ``auvjax make-logs --sensors``."""

from __future__ import annotations

import numpy as np
import pytest

from auvjax.cli import main
from identification import synthetic
from identification.sensors import Sensor, SensorError, builtin_suites, expand_sensors, load_sensors


def test_shipped_suites_load_and_typical_is_what_make_logs_used():
    names = set(builtin_suites())
    assert {"typical", "ahrs-dvl-tach", "gyro-current", "full", "camera-tach-current",
            "usbl-gyro", "bench"} <= names
    for n in names:
        mode = "bench" if n == "bench" else "free"
        suite = load_sensors(n, n_thrusters=3, mode=mode, base_rate=100.0)
        assert suite and all(s.rate > 0 and s.noise >= 0 for s in suite.values())
    assert load_sensors("typical") == synthetic.FREE_SENSORS
    assert load_sensors("typical")["x"] == Sensor(10.0, 0.01)
    assert load_sensors("ahrs-dvl-tach")["x"] == Sensor(2.0, 0.05)  # issue 11's first set
    assert "p" not in load_sensors("ahrs-dvl-tach") and "u" not in load_sensors("gyro-current")


@pytest.mark.parametrize("text,key,what", [
    ("[channel]\nz = { rate = 1, noise = 1 }\n", "channel", "unknown key"),
    ("name = 'x'\n", "channels", "missing or empty"),
    ("[channels]\nzz = { rate = 1, noise = 1 }\n", "channels.zz", "unknown channel"),
    ("[channels]\nz = { rate = 0, noise = 1 }\n", "channels.z.rate", "positive number of Hz"),
    ("[channels]\nz = { rate = 'fast', noise = 1 }\n", "channels.z.rate", "positive number"),
    ("[channels]\nz = { rate = 10, noise = -1 }\n", "channels.z.noise", "number >= 0"),
    ("[channels]\nz = { rate = 10 }\n", "channels.z", "expected { rate = Hz, noise = std }"),
    ("[channels]\nz = 3\n", "channels.z", "expected { rate = Hz"),
    ("[channels]\ncurrent4 = { rate = 10, noise = 1 }\n", "channels.current4", "3 thrusters"),
    ("[channels]\nz = { rate = 30, noise = 1 }\n", "channels.z.rate", "does not divide"),
    ("[channels\n", "", "TOML syntax error"),
])
def test_bad_suites_name_the_file_and_the_key(tmp_path, text, key, what):
    path = tmp_path / "suite.toml"
    path.write_text(text)
    with pytest.raises(SensorError) as exc:
        load_sensors(path, n_thrusters=3, base_rate=100.0)
    msg = str(exc.value)
    assert msg.startswith(str(path)) and key in msg and what in msg, msg


def test_bench_suites_take_unnumbered_thruster_channels_only(tmp_path):
    path = tmp_path / "b.toml"
    path.write_text("[channels]\nOmega2 = { rate = 100, noise = 1 }\n")
    with pytest.raises(SensorError, match="not a bench channel"):
        load_sensors(path, mode="bench")
    path.write_text("[channels]\nz = { rate = 100, noise = 1 }\n")
    with pytest.raises(SensorError, match="not a bench channel"):
        load_sensors(path, mode="bench")


def test_a_numbered_channel_wins_over_the_generic_in_either_order():
    a = {"current2": Sensor(10, 0.08), "current": Sensor(20, 0.05), "z": Sensor(5, 0.01)}
    b = {"current": Sensor(20, 0.05), "current2": Sensor(10, 0.08), "z": Sensor(5, 0.01)}
    for suite in (a, b):
        out = expand_sensors(suite, [0, 1, 2])
        assert out == {"current1": Sensor(20, 0.05), "current2": Sensor(10, 0.08),
                       "current3": Sensor(20, 0.05), "z": Sensor(5, 0.01)}
    assert expand_sensors(a, [0]) == {"current1": Sensor(20, 0.05), "z": Sensor(5, 0.01)}


def _read(path):
    lines = path.read_text().splitlines()
    meta = dict(ln[2:].split(": ", 1) for ln in lines if ln.startswith("# "))
    body = [ln for ln in lines if not ln.startswith("#")]
    header = body[0].split(",")
    data = np.array([[float(c) if c else np.nan for c in ln.split(",")] for ln in body[1:]])
    return meta, header, data


def test_make_logs_records_exactly_the_suite(tmp_path):
    suite = tmp_path / "mine.toml"
    suite.write_text("[channels]\nz = { rate = 20, noise = 0.002 }\n"
                     "psi = { rate = 50, noise = 0.004 }\ncurrent = { rate = 10, noise = 0.1 }\n"
                     "current2 = { rate = 25, noise = 0.03 }\n")
    out = tmp_path / "logs"
    assert main(["make-logs", "--out-dir", str(out), "--scenarios", "turn", "--sensors",
                 str(suite), "--gaps", "0", "--quiet"]) == 0
    meta, header, data = _read(out / "turn.csv")
    measured = [h for h in header if h != "t" and not h.startswith("V")]
    assert measured == ["z", "psi", "current1", "current2", "current3"]
    t = data[:, 0]
    duration = t[-1] - t[0]
    rates = {"z": 20, "psi": 50, "current1": 10, "current2": 25, "current3": 10}
    for c, rate in rates.items():
        n = int(np.count_nonzero(~np.isnan(data[:, header.index(c)])))
        assert n == round(duration * rate) + 1, c
    assert meta["noise_std"] == ("z=0.002 psi=0.004 current1=0.1 current2=0.03 current3=0.1")
    assert meta["rates_hz"] == "z=20 psi=50 current1=10 current2=25 current3=10"


def test_make_logs_refuses_a_bad_suite_before_running(tmp_path, capsys):
    assert main(["make-logs", "--out-dir", str(tmp_path / "o"), "--sensors", "nosuch"]) == 2
    err = capsys.readouterr().err
    assert "nosuch: no such sensor suite" in err and "typical" in err
    assert not (tmp_path / "o").exists()
