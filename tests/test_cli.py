"""``auvjax simulate``: files written, log format, overrides, scenario files, one-line errors."""

import os
import re
import subprocess
import sys

import numpy as np
import pytest
from test_vehicle import BAD_FILES, GOOD_TEXT

from auvjax.cli import main
from auvjax.logchannels import log_columns

FORMATS_MD_FREE_COLUMNS = (
    ["t", "V1", "V2", "V3", "x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r"]
    + [f"{c}{k}" for c in ("Omega", "Ua", "thrust", "current") for k in (1, 2, 3)]
)


def read_log(path):
    lines = path.read_text().splitlines()
    meta = dict(line[2:].split(": ", 1) for line in lines if line.startswith("# "))
    body = [line for line in lines if not line.startswith("#")]
    header = body[0].split(",")
    data = np.array([[float(c) for c in row.split(",")] for row in body[1:]])
    return meta, header, data


def _check_run_figure(saved_figures, png, header, data):
    """The --plot figure: the 4 x 4 panels of plotting.plot_run, their curves the log's
    columns (12 significant digits in the file), labelled with units."""
    ((fig, path),) = saved_figures
    assert path == png and len(fig.axes) == 16
    col = {h: data[:, i] for i, h in enumerate(header)}
    ax = {a.get_title(): a for a in fig.axes}
    names = ["port", "starboard", "vertical"]
    panels = {  # title: (y label, the channels of its lines in order, their legend labels)
        "control signal": ("voltage [V]", ["V1", "V2", "V3"], names),
        "thrust": ("thrust [N]", ["thrust1", "thrust2", "thrust3"], names),
        "motor current": ("current [A]", ["current1", "current2", "current3"], names),
        "duct flow speed": ("duct flow Ua [m/s]", ["Ua1", "Ua2", "Ua3"], names),
        "position (NED)": ("position [m]", ["x", "y", "z"], ["x north", "y east", "z down"]),
        "velocity (body)": ("body velocity [m/s]", ["u", "v", "w"], ["u", "v", "w"]),
    }
    for title, (ylabel, channels, labels) in panels.items():
        a = ax[title]
        assert a.get_ylabel() == ylabel and a.get_xlabel() == "t [s]"
        lines = a.get_lines()
        assert [ln.get_label() for ln in lines] == labels
        for ln, c in zip(lines, channels, strict=True):
            np.testing.assert_allclose(ln.get_xdata(), col["t"], rtol=1e-11, atol=1e-12)
            np.testing.assert_allclose(ln.get_ydata(), col[c], rtol=1e-11, atol=1e-12)
    rpm = ax["propeller rate"]
    for k, ln in enumerate(rpm.get_lines(), start=1):
        np.testing.assert_allclose(ln.get_ydata(), col[f"Omega{k}"] * 60 / (2 * np.pi),
                                   rtol=1e-11, atol=1e-12)
    assert col["Omega1"][-1] > 50  # the rpm curves are not all zero
    top = ax["path, top view"]
    assert (top.get_xlabel(), top.get_ylabel()) == ("y east [m]", "x north [m]")
    np.testing.assert_allclose(top.get_lines()[0].get_xdata(), col["y"], rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(top.get_lines()[0].get_ydata(), col["x"], rtol=1e-11, atol=1e-12)


@pytest.mark.slow
def test_simulate_writes_log_and_plot(tmp_path, capsys, saved_figures):
    out, png = tmp_path / "s.csv", tmp_path / "s.png"
    rc = main(["simulate", "--scenario", "surge", "--duration", "2", "--out", str(out),
               "--plot", str(png)])
    assert rc == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    meta, header, data = read_log(out)
    _check_run_figure(saved_figures, png, header, data)
    assert meta["vehicle"] == "AUViking" and meta["mode"] == "free"
    assert header == log_columns(3) == FORMATS_MD_FREE_COLUMNS
    assert data.shape == (201, len(header))
    t = data[:, 0]
    np.testing.assert_allclose(t, np.arange(201) * 0.01, atol=1e-12)
    col = {h: data[:, i] for i, h in enumerate(header)}
    np.testing.assert_allclose(col["V1"], 12 * t / 5, atol=1e-9)
    assert col["x"][-1] > 0 and col["thrust1"][-1] > 1 and np.all(col["V3"] == 0)
    printed = capsys.readouterr().out
    assert f"wrote {out}" in printed
    # The printed summary is the run's: top and final speed, distance, to the digits shown.
    speed = np.sqrt(col["u"] ** 2 + col["v"] ** 2 + col["w"] ** 2)
    m = re.search(r"top speed (\S+) m/s, final (\S+) m/s", printed)
    assert m, printed
    assert float(m[1]) == pytest.approx(speed.max(), abs=5e-4)
    assert float(m[2]) == pytest.approx(speed[-1], abs=5e-4)
    m = re.search(r"dx ([-+]\S+)", printed)
    assert float(m[1]) == pytest.approx(col["x"][-1] - col["x"][0], abs=5e-4)


@pytest.mark.slow
def test_log_matches_the_library(tmp_path, auviking):
    from auvjax import BUILTIN_SCENARIOS, outputs, simulate

    path = tmp_path / "d.csv"
    assert main(["simulate", "auviking", "--scenario", "dive", "--duration", "1", "--output-dt",
                 "0.1", "--out", str(path), "--quiet"]) == 0
    sc = BUILTIN_SCENARIOS["dive"]
    meta, header, data = read_log(path)
    # no --dt: the command chose the step (and the IMEX method) and says so in the header
    assert meta["dt_choice"] == "auto" and meta["method"] == "imex"
    assert float(meta["dt_error_pos"]) <= 1e-3 and float(meta["dt_error_ang"]) <= 1e-4
    dt = float(meta["dt"])
    ref = outputs(auviking, simulate(auviking, sc.profile(auviking), 1.0, dt, 0.1,
                                     method="imex"))
    for i, h in enumerate(header):
        np.testing.assert_allclose(data[:, i], ref[h], rtol=1e-11, atol=1e-12, err_msg=h)


def test_fixed_dt_is_rk4_as_given(tmp_path, auviking):
    from auvjax import BUILTIN_SCENARIOS, outputs, simulate

    path = tmp_path / "d.csv"
    assert main(["simulate", "auviking", "--scenario", "dive", "--duration", "1", "--output-dt",
                 "0.1", "--dt", "0.001", "--out", str(path), "--quiet"]) == 0
    meta, header, data = read_log(path)
    assert meta["dt"] == "0.001" and meta["method"] == "rk4" and "dt_choice" not in meta
    sc = BUILTIN_SCENARIOS["dive"]
    ref = outputs(auviking, simulate(auviking, sc.profile(auviking), 1.0, 1e-3, 0.1))
    for i, h in enumerate(header):
        np.testing.assert_allclose(data[:, i], ref[h], rtol=1e-11, atol=1e-12, err_msg=h)


def test_set_override_and_scenario_file(tmp_path):
    sc = tmp_path / "zig.toml"
    sc.write_text(
        'name = "zig"\nduration = 1.0\ndt = 0.002\noutput_dt = 0.1\n'
        "[voltages]\nV1 = [[0, 0], [0.5, 12]]\nstarboard = [[0, 6]]\n"
        "[initial]\nxdot = 0.3\npsi = 0.5\n"
    )
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert main(["simulate", "--scenario", str(sc), "--out", str(a), "--quiet"]) == 0
    assert main(["simulate", "--scenario", str(sc), "--out", str(b), "--quiet",
                 "--set", "drag.cp_pos[0][2]=-0.0508", "--set", "thrusters.*.gamma=0.8"]) == 0
    meta, header, da = read_log(a)
    _, _, db = read_log(b)
    assert meta["scenario"] == "zig" and da.shape[0] == 11
    col = {h: i for i, h in enumerate(header)}
    assert da[0, col["psi"]] == 0.5 and da[0, col["V2"]] == 6.0
    # body velocity of an inertial 0.3 m/s north with the nose 0.5 rad to starboard of north
    assert da[0, col["u"]] == pytest.approx(0.3 * np.cos(0.5), rel=1e-9)
    assert da[0, col["v"]] == pytest.approx(-0.3 * np.sin(0.5), rel=1e-9)
    assert np.abs(da[-1] - db[-1]).max() > 1e-4  # the overrides changed the run


@pytest.mark.parametrize("kind", sorted(BAD_FILES))
def test_bad_vehicle_file_is_a_one_line_error(kind, tmp_path, capsys):
    edit, key, words = BAD_FILES[kind]
    path = tmp_path / "bad.toml"
    path.write_text(edit(GOOD_TEXT))
    out = tmp_path / "never.csv"
    assert main(["simulate", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert str(path) in err and key in err and words in err
    assert not out.exists()


@pytest.mark.parametrize(
    "text, words",
    [("duration = 1.0\n", "voltages: missing"),
     ("duration = 1.0\n[voltages]\nV4 = [[0, 1]]\n", "has 3 thrusters"),
     ("duration = 1.0\n[voltages]\nbow = [[0, 1]]\n", "voltages.bow"),
     ("duration = 1.0\n[voltages]\nV1 = [[1, 1], [0, 2]]\n", "strictly increasing"),
     ("duration = -1.0\n[voltages]\nV1 = [[0, 1]]\n", "duration: must be > 0"),
     ("duration = 1.0\nspeed = 2\n[voltages]\nV1 = [[0, 1]]\n", "speed: unknown key"),
     ("duration = 1.0\n[voltages]\nV1 = [[0, 1]]\n[initial]\nw = 1.0\n", "initial.w"),
     ("duration = 1.0\n[voltages]\nV1 = [[0, 1]]\n[initial]\ntheta = 1.56\n", "singularity"),
     ("duration = 1.0\n[voltages\n", "TOML syntax")],
)
def test_bad_scenario_file(tmp_path, capsys, text, words):
    path = tmp_path / "sc.toml"
    path.write_text(text)
    assert main(["simulate", "--scenario", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and words in err, err


def test_unknown_scenario_and_bad_override(capsys):
    assert main(["simulate", "--scenario", "loop"]) == 2
    assert "not a builtin" in capsys.readouterr().err
    assert main(["simulate", "--set", "drag.cx=1"]) == 2
    assert "unknown field" in capsys.readouterr().err
    assert main(["simulate", "--set", "drag.cd[0]=fast"]) == 2
    assert "not a number" in capsys.readouterr().err


def test_failed_run_is_a_one_line_error_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "x.csv"
    rc = main(["simulate", "--scenario", "dive", "--duration", "5", "--dt", "0.01",
               "--set", "thrusters.vertical.gamma=1e-4", "--out", str(out)])
    assert rc == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "non-finite" in err and "t = " in err
    assert not out.exists()


@pytest.mark.slow
def test_console_script_runs(tmp_path):
    exe = [sys.executable, "-m", "auvjax.cli"]
    res = subprocess.run(exe + ["simulate", "--scenario", "turn", "--duration", "0.5",
                                "--out", str(tmp_path / "t.csv")], capture_output=True, text=True,
                         timeout=300, env=os.environ | {"AUVJAX_CACHE_DIR": ""})
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "t.csv").exists()


@pytest.mark.parametrize("command", ["simulate", "sweep", "optimize", "fit", "estimate",
                                     "make-logs", "reproduce", "calibrate", "thruster", "plan"])
def test_every_command_prints_its_help(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    assert f"usage: auvjax {command}" in capsys.readouterr().out
