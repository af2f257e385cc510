"""``auvjax reproduce``: the table of the seed's figures, the figures, and their numbers."""

import math
from pathlib import Path

import numpy as np
import pytest

from auvjax import BUILTIN_SCENARIOS, load_vehicle, outputs, set_values, simulate
from auvjax.cli import main
from auvjax.studies import reproduction


@pytest.fixture(scope="module")
def reproduced():
    return reproduction.reproduce(progress=None)


@pytest.mark.slow
def test_every_seed_figure_has_a_row(reproduced):
    rows, runs, vehicles = reproduced
    assert {r.figure.case for r in rows} == {"dive", "surge", "surge_2in", "turn"}
    targets = {r.figure.target for r in rows if r.figure.target}
    from auvjax.studies.calibration_targets import TARGETS

    assert targets == {s.target.name for s in TARGETS}
    for r in rows:
        for cell in (r.reference, r.calibrated):
            if r.figure.seed is not None:
                # A number: finite, the one its text shows, its error against the seed's.
                assert math.isfinite(cell.value), r.figure.label
                assert float(cell.text.split()[0]) == pytest.approx(cell.value, rel=0.05)
                assert cell.error == pytest.approx((cell.value - r.figure.seed)
                                                   / abs(r.figure.seed), rel=1e-12)
                assert cell.ok == (abs(cell.value - r.figure.seed) <= 0.1 * abs(r.figure.seed))
            else:
                assert cell.value is None and cell.error is None, r.figure.label


@pytest.mark.slow
def test_table_values_are_the_simulated_ones(reproduced):
    rows, runs, vehicles = reproduced
    by = {r.figure.label: r for r in rows}
    veh = set_values(load_vehicle("auviking-calibrated"), {"drag.cp_pos[0][2]": -0.0508})
    sc = BUILTIN_SCENARIOS["surge"]
    out = outputs(veh, simulate(veh, sc.profile(veh), sc.duration, sc.dt, sc.output_dt))
    rise = max(0.0, -(out["z"] - out["z"][0]).min())
    row = by["rise, fore CP 2 in above the CG [m]"]
    assert row.calibrated.value == pytest.approx(rise, rel=1e-12)
    d = runs["reference"]["dive"]
    assert by["motor current [A]"].reference.value == pytest.approx(d["current3"][-1])


@pytest.mark.slow
def test_calibrated_vehicle_meets_its_fitted_figures(reproduced):
    rows, _, _ = reproduced
    for r in rows:
        if r.fitted:
            assert r.calibrated.ok, (r.figure.label, r.calibrated.text)
        if r.figure.seed is None:
            assert r.calibrated.ok, r.figure.label
    # The figures left out are missed for the reasons the table gives, with numbers.
    why = {r.figure.target: r.why for r in rows if r.figure.target}
    assert "shaft" in why["dive_power"] and "electrical" in why["dive_power"]
    assert "balances drag at 0.90 m/s" in why["surge_thrust"]
    assert "3 V" in why["turn_top_speed"]


@pytest.mark.slow
def test_drag_evidence_for_the_seed_surge_thrust(reproduced):
    _, _, vehicles = reproduced
    v = vehicles["calibrated"]
    k = 0.5 * float(v.rho * v.drag.cd[0] * v.drag.area[0])
    assert math.sqrt(28.0 / k) == pytest.approx(0.898, abs=0.002)  # 2 x 14 N: ~0.9 m/s
    assert k * 0.7**2 / 2 == pytest.approx(8.5, abs=0.05)  # 0.7 m/s: 2 x 8.5 N


@pytest.mark.slow
def test_reproduce_command_writes_table_and_figures(tmp_path, capsys, reproduced, saved_figures):
    out = tmp_path / "repro"
    assert main(["reproduce", "--out", str(out), "--dpi", "40", "--quiet"]) == 0
    text = (out / "README.md").read_text()
    assert text.startswith("# The seed report's manoeuvres, reproduced")
    assert text.count("\n| dive |") == 5 and text.count("\n| turn |") == 3
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert len(pngs) == 7 + 8
    for name in pngs:
        assert f"({name})" in text
    # The figures written are the ones saved, and they plot the runs' numbers.
    figs = {path.name: fig for fig, path in saved_figures}
    assert sorted(figs) == pngs and {path.parent for _, path in saved_figures} == {out}
    _, runs, _ = reproduced
    power = figs["fig19_dive_power.png"].axes
    assert len(power) == 2 and power[1].get_ylabel() == "power [W]"
    lines = {ln.get_label(): ln for ln in power[1].get_lines()}
    for which in ("reference", "calibrated"):
        d = runs[which]["dive"]
        for label, key in (("electrical", "power_elec3"), ("shaft", "power_shaft3")):
            ln = lines[f"{which}: {label}"]
            np.testing.assert_allclose(ln.get_xdata(), d["t"], rtol=1e-12)
            np.testing.assert_allclose(ln.get_ydata(), d[key], rtol=1e-12)
    assert lines["seed: 77 W"].get_ydata()[0] == 77.0
    motor = figs["fig20_dive_motor.png"].axes
    assert [a.get_ylabel() for a in motor] == ["current [A]", "shaft torque [N m]",
                                               "propeller [rpm]"]
    np.testing.assert_allclose(motor[0].get_lines()[1].get_ydata(),
                               runs["calibrated"]["dive"]["current3"], rtol=1e-12)
    for which in ("reference", "calibrated"):
        for case in reproduction.CASES:
            run = figs[f"run_{which}_{case.name}.png"]
            assert len(run.axes) == 16
            thrust = next(a for a in run.axes if a.get_title() == "thrust")
            assert thrust.get_ylabel() == "thrust [N]"
            for k, ln in enumerate(thrust.get_lines(), start=1):
                np.testing.assert_allclose(ln.get_ydata(), runs[which][case.name][f"thrust{k}"],
                                           rtol=1e-12)
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary files left


def test_reproduce_command_rejects_bad_input(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["reproduce", "--out", str(f)]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert main(["reproduce", "--out", str(tmp_path / "o"), "--calibrated", "nope.toml"]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_committed_reproduction_is_current(reproduced):
    """docs/reproduction/README.md holds the table this code computes now."""
    rows, _, _ = reproduced
    path = Path(__file__).resolve().parents[1] / "docs" / "reproduction" / "README.md"
    committed = path.read_text()
    assert reproduction.table_markdown(rows) in committed

