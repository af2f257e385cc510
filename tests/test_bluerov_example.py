"""examples/bluerov-liu: its files, and the pipeline on the real LiU bags (skipped where
``../shared/data/bluerov-liu`` is absent: the bags have no licence and stay outside)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "bluerov-liu"
DATA = ROOT.parent / "shared" / "data" / "bluerov-liu"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"the LiU bags are absent ({DATA})")

sys.path.insert(0, str(ROOT / "benchmarks"))


def test_the_example_vehicle_loads_and_its_map_is_the_builtin_one():
    """bluerov.toml: six T200s where the thesis puts them, the MRP chart, the pressure sensor
    0.15 m aft; map.toml is the builtin bluerov-liu map (one source of the campaign's facts)."""
    from auvjax.vehicle_file import load_vehicle

    v = load_vehicle(EXAMPLE / "bluerov.toml")
    assert v.attitude == "mrp" and v.n_thrusters == 6 and float(v.body.mass) == 6.621
    np.testing.assert_array_equal(v.instruments.depth_position, [-0.15, 0.0, 0.0])
    pos = np.array([np.asarray(t.position) for t in v.thrusters])
    np.testing.assert_allclose(pos[:5, :2], [[0.19, -0.11], [0.19, 0.11], [0, -0.11], [0, 0.11],
                                             [-0.17, 0]])
    builtin = ROOT / "auvjax" / "data" / "maps" / "bluerov-liu.toml"
    assert (EXAMPLE / "map.toml").read_text() == builtin.read_text()
    assert "#" in (EXAMPLE / "bluerov.toml").read_text().split("cl_max = ")[1].split("\n")[0]


@needs_data
def test_the_example_thrusters_give_the_campaigns_bench_table_at_16_v():
    """The T200 of bluerov.toml (its dead band, minimum duty and blade coefficients fitted to
    measuredthrust.txt at 16 V): bollard thrust within 1.5 N of every one of the table's 81
    points (the table: -40 to +50 N), rms under 0.5 N."""
    import jax.numpy as jnp

    from auvjax import esc
    from auvjax import thruster as thr
    from auvjax.vehicle_file import load_vehicle

    th = load_vehicle(EXAMPLE / "bluerov.toml").thrusters[0]
    d = np.loadtxt(DATA / "measuredthrust.txt", skiprows=1)
    volts = esc.motor_voltage(1500.0 + 400.0 * jnp.asarray(d[:, 1]), 16.0, th)
    T = np.asarray(thr.bollard(th, 1000.0, volts)[2])
    err = T - d[:, 0]
    assert np.abs(err).max() < 1.5 and np.sqrt(np.mean(err**2)) < 0.5, err


@needs_data
@pytest.mark.slow
def test_a_real_run_predicted_from_the_example_vehicle(tmp_path):
    """yaw_2 imported with the example's map and predicted open loop from its first 2 s by the
    (unfitted) example vehicle: the run simulates to its end, and the yaw rate, which the
    telegraph on the side thrusters drives, is predicted better than its mean (Fit > 20%);
    the published model, scored the same way, runs on the same log."""
    import liu_model

    from auvjax.cli import main

    bag = next((DATA / "bags").glob("yaw_2_*.bag"))
    assert main(["import", str(bag), "--map", str(EXAMPLE / "map.toml"), "--out-dir",
                 str(tmp_path)]) == 0
    csv = tmp_path / (bag.stem + ".csv")
    rep = tmp_path / "pred.json"
    assert main(["predict", str(EXAMPLE / "bluerov.toml"), str(csv), "--window", "2",
                 "--dt", "0.02", "--report", str(rep)]) == 0
    import json

    got = json.loads(rep.read_text())
    assert got["ok"] and got["channels"]["r"]["fit_percent"] > 20.0, got["channels"]
    theirs = liu_model.predict(liu_model.read(csv), 2.0, liu_model.thrust_table())
    assert set(theirs["scores"]) == {"p", "q", "r"}
    assert np.isfinite([s["fit_percent"] for s in theirs["scores"].values()]).all()


def test_fit_sh_refuses_a_folder_without_bags(tmp_path):
    out = subprocess.run(["bash", str(EXAMPLE / "fit.sh"), str(tmp_path), str(tmp_path / "o")],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "no .bag files" in out.stderr
