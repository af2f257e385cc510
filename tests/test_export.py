"""``auvjax export`` and ``auvjax import-vehicle`` (auvjax/export/, auvjax/commands/export.py,
import_vehicle.py): the Fossen form's damping equivalent and matrices, each format parsed back
by a standard parser and checked by value, the refusals, and the validation: a plain-numpy
Fossen-form simulator (``benchmarks/fossen_model.py``, none of auvjax's code) fed the exported
JSON follows auvjax's own runs of the seed's manoeuvres and the BlueROV2 Heavy's within 2% of
the path length over the run, and von Benzon et al. (2022)'s parameters imported into auvjax
give that model's step responses.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import auvjax
from auvjax import state as st
from auvjax.cli import main
from auvjax.export import damping, fossen, gazebo, importer, stonefish
from benchmarks.export_cases import rise, scenario_commands, step_responses
from benchmarks.fossen_model import FossenModel, path_length, simulate

ROOT = Path(__file__).resolve().parents[1]
VON_BENZON = ROOT / "docs" / "bluerov2" / "von_benzon_2022.json"


# --------------------------------------------------------------------------------------------
# The damping equivalent and the matrices (no thruster model: fast)


def test_equivalent_damping_of_the_centre_of_pressure_drag():
    v = auvjax.load_vehicle("auviking")
    kd = 0.5 * 1000.0 * np.asarray(v.drag.area) * np.asarray(v.drag.cd)
    eq = damping.equivalent_damping(v)
    assert np.allclose(np.diag(eq.D_quadratic), [*kd, *np.asarray(v.drag.rotational)])
    # surge forward only: the fore plane's CP, 1 in above the CG, gives a nose-up moment
    assert eq.D_quadratic[4, 0] == pytest.approx(kd[0] * -0.0254)
    off = eq.D_quadratic.copy()
    off[4, 0] = 0.0
    assert np.allclose(off, np.diag(np.diag(off)))  # nothing else couples
    assert not np.any(eq.D_linear)
    worst = eq.largest()
    assert (worst.axis, worst.moment) == ("u", 1)
    assert worst.worst == pytest.approx((kd[0] * 0.0254, -1.0))  # reversing: the aft face's
    assert worst.worst_in_range[0] == 0.0  # exact over the fitted range
    # a symmetric range takes the mean arm of the two faces
    sym = damping.equivalent_damping(v, damping.parse_ranges("u=-1:1"))
    assert sym.D_quadratic[4, 0] == pytest.approx(kd[0] * -0.0127)
    assert "differs by" in damping.describe(worst)


@pytest.mark.parametrize("text", ["x=0:1", "u=1:0", "u=0", "u=a:b"])
def test_speed_ranges_refuse_bad_text(text):
    with pytest.raises(ValueError):
        damping.parse_ranges(text)


def test_rigid_body_mass_and_the_system_transformation():
    I = np.array([[0.5, 0.01, 0.0], [0.01, 0.8, 0.02], [0.0, 0.02, 1.1]])
    r_g = np.array([0.1, -0.03, 0.05])
    M_cg = fossen.rigid_body_mass(12.0, I, np.zeros(3))
    M_o = fossen.rigid_body_mass(12.0, I, r_g)
    H = fossen.transform(r_g)
    assert np.allclose(M_o, H.T @ M_cg @ H)  # Fossen eq. 3.44 is H^T M H
    assert np.allclose(M_o, M_o.T) and np.all(np.linalg.eigvalsh(M_o) > 0)
    assert np.allclose(fossen.skew(r_g) @ [1.0, 2.0, 3.0], np.cross(r_g, [1.0, 2.0, 3.0]))


def test_thruster_frame_angles_point_x_along_the_thrust():
    for d in ([1, 0, 0], [0, 0, 1], [0, 0, -1], [0.6, -0.8, 0], [0.3, 0.4, -0.866]):
        _, pitch, yaw = stonefish.rpy_of_direction(d)
        ex = [np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)]
        assert np.allclose(ex, np.asarray(d) / np.linalg.norm(d), atol=1e-12)


# --------------------------------------------------------------------------------------------
# Refusals before any compute (fast)


def _run(args, capsys):
    code = main(list(map(str, args)))
    return code, capsys.readouterr()


def test_export_refuses_an_unknown_format(tmp_path, capsys):
    out = tmp_path / "x.sdf"
    code, cap = _run(["export", "auviking", "--format", "sdf", "--out", out], capsys)
    assert code == 2 and "unknown format 'sdf'" in cap.err and len(cap.err.splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_export_refuses_to_overwrite_its_input(tmp_path, capsys):
    src = tmp_path / "vehicle.toml"
    src.write_text((ROOT / "auvjax" / "data" / "auviking.toml").read_text())
    before = src.read_bytes()
    code, cap = _run(["export", src, "--format", "fossen", "--out", src], capsys)
    assert code == 2 and "is also an input" in cap.err
    code, cap = _run(["export", src, "--format", "fossen", "--out", tmp_path / "a.json",
                      "--report", src], capsys)
    assert code == 2 and "--report" in cap.err and "is also an input" in cap.err
    assert src.read_bytes() == before and sorted(tmp_path.iterdir()) == [src]


def test_import_refuses_an_unknown_format_and_its_input(tmp_path, capsys):
    code, cap = _run(["import-vehicle", VON_BENZON, "--format", "urdf", "--out",
                      tmp_path / "v.toml"], capsys)
    assert code == 2 and "unknown format 'urdf'" in cap.err
    copy = tmp_path / "set.json"
    copy.write_text(VON_BENZON.read_text())
    code, cap = _run(["import-vehicle", copy, "--format", "fossen", "--out", copy], capsys)
    assert code == 2 and "is also an input" in cap.err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**json.loads(VON_BENZON.read_text()), "M_A": [[1.0]]}))
    code, cap = _run(["import-vehicle", bad, "--format", "fossen", "--out",
                      tmp_path / "v.toml"], capsys)
    assert code == 2 and "M_A: wrong shape" in cap.err and not (tmp_path / "v.toml").exists()


# --------------------------------------------------------------------------------------------
# Formats parsed back by value (the thruster model's steady states: slow)


@pytest.fixture(scope="module")
def fitted_file(tmp_path_factory):
    """A vehicle file as ``auvjax fit --out`` writes one (fitted values, commented)."""
    from auvjax.vehicle_file import save_vehicle

    v = auvjax.set_values(auvjax.load_vehicle("auviking"),
                          {"drag.cd[0]": 1.21, "drag.rotational[1]": 2.2,
                           "thrusters.port.gamma": 0.83, "drag.cp_pos[0][2]": -0.031})
    path = tmp_path_factory.mktemp("fitted") / "fitted.toml"
    save_vehicle(v, path, header="fitted by auvjax fit (a stand-in for the tests)",
                 comments={"drag.cd": "fitted 1.21 +- 0.01"})
    return path


@pytest.fixture(scope="module")
def exports(tmp_path_factory, fitted_file):
    """Every format of auviking, t200-box, bluerov2-heavy and a fitted file, by the CLI."""
    out = tmp_path_factory.mktemp("exports")
    done = {}
    for name in ("auviking", "t200-box", "bluerov2-heavy", str(fitted_file)):
        key = Path(name).stem
        for fmt, ext in (("fossen", "json"), ("gazebo", "urdf"), ("stonefish", "xml")):
            path = out / f"{key}.{ext}"
            assert main(["export", name, "--format", fmt, "--out", str(path),
                         "--report", str(out / f"{key}.{fmt}.report.json")]) == 0
            done[key, fmt] = path
        done[key, "vehicle"] = auvjax.load_vehicle(name)
    return done


KEYS = ["auviking", "t200-box", "bluerov2-heavy", "fitted"]


@pytest.mark.slow
@pytest.mark.parametrize("key", KEYS)
def test_fossen_json_parses_back_by_value(exports, key):
    v = exports[key, "vehicle"]
    doc = json.loads(exports[key, "fossen"].read_text())
    ff = fossen.parse_fossen(doc, "x")
    b = v.body
    assert np.allclose(ff.M_RB[:3, :3], float(b.mass) * np.eye(3))
    assert np.allclose(ff.M_RB[3:, 3:], np.asarray(b.inertia))
    assert np.allclose(ff.M_A, np.diag(np.asarray(b.added_mass)))
    eq = damping.equivalent_damping(v)
    assert np.allclose(ff.D_quadratic, eq.D_quadratic) and np.allclose(ff.D_linear, 0.0)
    assert ff.W == pytest.approx(float(b.mass) * float(v.g)) and ff.B == float(b.buoyancy)
    assert np.allclose(ff.r_b, np.asarray(b.center_of_buoyancy)) and not np.any(ff.r_g)
    assert [t.name for t in ff.thrusters] == list(v.thruster_names)
    for t, th in zip(ff.thrusters, v.thrusters, strict=True):
        assert np.allclose(t.position, np.asarray(th.position))
        assert np.allclose(t.direction, np.asarray(th.direction))
        c, T = t.curve[:, 0], t.curve[:, 1]
        assert np.all(np.diff(c) > 0) and np.all(np.diff(T) >= -1e-9)
        assert t.command == ("pwm_us" if th.has_esc else "V")
    for key_ in ("M_RB", "M_A", "D_linear", "D_quadratic", "W", "B", "r_g", "r_b", "origin"):
        assert key_ in doc
    assert "coriolis" in doc and "C_A" in doc["coriolis"]
    rep = json.loads(exports[key, "fossen"].with_name(f"{key}.fossen.report.json").read_text())
    assert rep["damping_equivalent"]["ranges_m_s"]["u"] == [0.0, 1.0]


@pytest.mark.slow
def test_the_seed_thruster_curve_is_its_bollard_table():
    """AUViking's curve at 12 V is thruster-parameters.md's bollard point (14.000 N)."""
    from auvjax.export import thrust

    c = thrust.thrust_curve(auvjax.load_vehicle("auviking").thrusters[0], 1000.0, 12.0,
                            inflow=(0.0,))
    assert c.unit == "V" and c.command[-1] == 12.0
    assert c.thrust[-1] == pytest.approx(14.000, abs=2e-3)
    assert np.interp(6.0, c.command, c.thrust) == pytest.approx(5.641, rel=0.02)


@pytest.mark.slow
@pytest.mark.parametrize("key", KEYS)
def test_gazebo_urdf_parses_back_by_value(exports, key):
    ff = fossen.parse_fossen(json.loads(exports[key, "fossen"].read_text()), "x")
    root = ET.parse(exports[key, "gazebo"]).getroot()
    assert root.tag == "robot"
    link = root.find(f"gazebo/plugin[@filename='{gazebo.PLUGIN_HYDRO}']/link")
    model = link.find("hydrodynamic_model")
    assert model.findtext("type") == "fossen"
    nums = lambda el: np.array(el.text.split(), float)  # noqa: E731
    assert np.allclose(nums(model.find("added_mass")).reshape(6, 6), ff.M_A)
    assert np.allclose(nums(model.find("linear_damping")).reshape(6, 6), -ff.D_linear)
    assert np.allclose(nums(model.find("quadratic_damping")), -np.diag(ff.D_quadratic))
    assert np.allclose(nums(link.find("center_of_buoyancy")), gazebo.FLU @ ff.r_b)
    assert float(link.findtext("volume")) == pytest.approx(ff.B / (ff.rho * ff.g))
    inertial = root.find("link[@name='base_link']/inertial")
    assert float(inertial.find("mass").get("value")) == pytest.approx(ff.M_RB[0, 0])
    assert float(inertial.find("inertia").get("iyy")) == pytest.approx(ff.M_RB[4, 4])
    plugins = root.findall(f"gazebo/plugin[@filename='{gazebo.PLUGIN_THRUSTER}']")
    assert len(plugins) == len(ff.thrusters)
    for k, (p, t) in enumerate(zip(plugins, ff.thrusters, strict=True)):
        joint = root.find(f"joint[@name='{p.findtext('jointName')}']")
        assert np.allclose(nums_attr(joint.find("origin"), "xyz"), gazebo.FLU @ t.position)
        assert np.allclose(nums_attr(joint.find("axis"), "xyz"), gazebo.FLU @ t.direction)
        conv = p.find("conversion")
        assert conv.findtext("type") == "LinearInterp" and int(p.findtext("thrusterID")) == k
        assert np.allclose(nums(conv.find("inputValues")), t.curve[:, 0])
        assert np.allclose(nums(conv.find("outputValues")), t.curve[:, 1])


def nums_attr(el, name):
    return np.array(el.get(name).split(), float)


@pytest.mark.slow
@pytest.mark.parametrize("key", KEYS)
def test_stonefish_xml_parses_back_by_value(exports, key):
    v = exports[key, "vehicle"]
    ff = fossen.parse_fossen(json.loads(exports[key, "fossen"].read_text()), "x")
    root = ET.parse(exports[key, "stonefish"]).getroot()
    robot = root.find("robot")
    part = robot.find("base_link/external_part")
    assert np.allclose(nums_attr(part.find("dimensions"), "xyz"), np.asarray(v.body.dimensions))
    assert float(part.find("mass").get("value")) == pytest.approx(float(v.body.mass))
    assert np.allclose(nums_attr(part.find("inertia"), "xyz"), np.diag(np.asarray(v.body.inertia)))
    assert np.allclose(nums_attr(part.find("hydrodynamics"), "quadratic_drag"),
                       np.asarray(v.drag.cd))
    buoy = robot.find("base_link/internal_part")
    r = float(buoy.find("dimensions").get("radius"))
    assert 4 / 3 * np.pi * r**3 * ff.rho * ff.g == pytest.approx(ff.B)
    assert np.allclose(nums_attr(buoy.find("compound_transform"), "xyz"), ff.r_b)
    acts = robot.findall("actuator[@type='thruster']")
    assert [a.get("name") for a in acts] == list(v.thruster_names)
    for a, t in zip(acts, ff.thrusters, strict=True):
        assert np.allclose(nums_attr(a.find("origin"), "xyz"), t.position)
        _, pitch, yaw = nums_attr(a.find("origin"), "rpy")
        ex = [np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)]
        assert np.allclose(ex, t.direction, atol=1e-9)
        model = a.find("thrust_model")
        omega = nums_attr(model.find("input"), "value")
        thrust = nums_attr(model.find("output"), "value")
        assert np.all(np.diff(omega) > 0) and thrust.max() == pytest.approx(t.curve[:, 1].max())


@pytest.mark.slow
def test_export_refuses_thrusters_it_cannot_map(tmp_path, capsys):
    text = (ROOT / "auvjax" / "data" / "auviking.toml").read_text()
    dead = tmp_path / "dead.toml"
    dead.write_text(text.replace("cl_max = 0.4524", "cl_max = 0.0", 1))
    code, cap = _run(["export", dead, "--format", "gazebo", "--out", tmp_path / "d.urdf"], capsys)
    assert code == 2 and "thruster 'port'" in cap.err and "no thrust" in cap.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dead.toml"]


# --------------------------------------------------------------------------------------------
# Validation: the numpy Fossen simulator against auvjax


CASES = [("auviking", "surge"), ("auviking", "dive"), ("auviking", "turn"),
         ("bluerov2-heavy", "bluerov2-surge"), ("bluerov2-heavy", "bluerov2-dive"),
         ("bluerov2-heavy", "bluerov2-yaw")]


@pytest.mark.slow
@pytest.mark.parametrize("name,scenario", CASES)
def test_exported_fossen_form_follows_auvjax_within_2_percent_of_the_path(exports, name,
                                                                          scenario):
    v = auvjax.load_vehicle(name)
    sc = auvjax.get_scenario(scenario, v)
    traj = auvjax.simulate(v, sc.profile(v), sc.duration, 0.01, 0.1, method="imex")
    pos = np.asarray(traj.x)[:, st.POS]
    model = FossenModel.load(exports[name, "fossen"])
    t, X = simulate(model, scenario_commands(sc, v), sc.duration, 0.02, 0.1)
    L = path_length(pos)
    err = np.max(np.linalg.norm(X[:, :3] - pos, axis=1))
    assert err < 0.02 * L, (err, L)
    angles = np.asarray(traj.x)[:, st.ANGLES]
    assert np.max(np.abs(X[:, 3:6] - angles)) < 0.05  # [rad]: the attitude follows too


# --------------------------------------------------------------------------------------------
# import-vehicle


@pytest.mark.slow
def test_import_round_trip_keeps_what_auvjax_can_hold(exports, tmp_path):
    out = tmp_path / "back.toml"
    assert main(["import-vehicle", str(exports["auviking", "fossen"]), "--format", "fossen",
                 "--out", str(out)]) == 0
    a, b = auvjax.load_vehicle("auviking"), auvjax.load_vehicle(out)
    for path in ("body.mass", "body.buoyancy", "rho", "g"):
        assert float(auvjax.get_value(b, path)) == pytest.approx(float(auvjax.get_value(a, path)))
    for key in ("inertia", "added_mass", "center_of_buoyancy", "dimensions"):
        assert np.allclose(getattr(b.body, key), getattr(a.body, key))
    kd = lambda v: np.asarray(v.drag.area) * np.asarray(v.drag.cd)  # noqa: E731
    assert np.allclose(kd(b), kd(a), rtol=1e-9)
    assert np.allclose(b.drag.rotational, a.drag.rotational)
    # the fore plane's CP offset is the coupling, now for both flow directions (Fossen's odd term)
    assert float(b.drag.cp_pos[0][2]) == pytest.approx(-0.0254)
    assert float(b.drag.cp_neg[0][2]) == pytest.approx(-0.0254)
    for ta, tb in zip(a.thrusters, b.thrusters, strict=True):
        assert np.allclose(ta.position, tb.position) and np.allclose(ta.direction, tb.direction)
    text = out.read_text()
    assert "M_RB[0][0]" in text and "the shipped T200" in text


def test_couplings_become_centres_of_pressure():
    import dataclasses

    Dq = np.diag([10.0, 20.0, 30.0, 1.0, 1.0, 1.0])
    Dq[4, 0], Dq[5, 0] = -0.5, 0.3  # pitch and yaw from surge
    Dq[3, 1], Dq[5, 1] = 0.4, -0.2  # roll and yaw from sway
    Dq[3, 2], Dq[4, 2] = 0.6, 0.9  # roll and pitch from heave
    th = auvjax.load_vehicle("auviking").thrusters[0]
    one = fossen.FossenThruster("a", np.zeros(3), np.array([1.0, 0, 0]),
                                np.array([[-1.0, -1.0], [1.0, 1.0]]))
    ff = fossen.FossenForm("t", 1000.0, 9.81, np.zeros(3), np.diag([10.0] * 3 + [1.0] * 3),
                           np.zeros((6, 6)), np.zeros((6, 6)), Dq, 98.1, 98.1, np.zeros(3),
                           np.zeros(3), (one,), np.array([1.0, 0.6, 0.4]))
    v, notes = importer.vehicle_from_fossen(ff, th)
    back = damping.equivalent_damping(v, damping.parse_ranges("u=-1:1"))
    assert np.allclose(back.D_quadratic, Dq)  # every coupling carried exactly
    assert "drag.dropped" not in notes
    Dq2 = Dq.copy()
    Dq2[0, 1] = 0.7  # a force from another axis's flow: not auvjax's form
    v2, notes2 = importer.vehicle_from_fossen(dataclasses.replace(ff, D_quadratic=Dq2), th)
    assert "dropped" in notes2["drag.dropped"]


# --------------------------------------------------------------------------------------------
# von Benzon et al. (2022): their parameters imported, their model's step responses


@pytest.fixture(scope="module")
def von_benzon(tmp_path_factory):
    out = tmp_path_factory.mktemp("vb") / "vb.toml"
    assert main(["import-vehicle", str(VON_BENZON), "--format", "fossen", "--out", str(out),
                 "--fold-speed", "0.3"]) == 0  # the steps' speeds are about 0.8 x 0.3 m/s
    return auvjax.load_vehicle(out), json.loads(VON_BENZON.read_text())


@pytest.mark.slow
def test_imported_von_benzon_parameters_give_their_models_step_responses(von_benzon):
    vehicle, doc = von_benzon
    assert np.allclose(vehicle.body.added_mass, [6.36, 7.12, 18.68, 0.189, 0.135, 0.222])
    tol = 0.01 if importer.has_linear_damping() else 0.02  # folded linear damping: ~1%
    for step, (t, mine, theirs) in step_responses(vehicle, doc).items():
        t_mine, final_mine = rise(t, mine)
        t_ref, final_ref = rise(t, theirs)
        assert final_mine == pytest.approx(final_ref, rel=tol), step
        assert t_mine == pytest.approx(t_ref, rel=2 * tol, abs=0.05), step


@pytest.mark.parametrize("command", ["export", "import-vehicle"])
def test_both_commands_print_their_help(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    assert f"usage: auvjax {command}" in capsys.readouterr().out


@pytest.mark.slow
def test_an_origin_off_the_cg_moves_every_matrix_and_point(exports, tmp_path):
    O = np.array([0.1, -0.02, 0.05])
    out = tmp_path / "o.json"
    assert main(["export", "auviking", "--format", "fossen", "--out", str(out),
                 "--origin", *map(str, O)]) == 0
    doc = json.loads(out.read_text())
    ff = fossen.parse_fossen(doc, "o")
    cg = fossen.parse_fossen(json.loads(exports["auviking", "fossen"].read_text()), "cg")
    H = fossen.transform(-O)  # r_g = CG - O = -O
    assert np.allclose(ff.r_g, -O) and np.allclose(ff.r_b, cg.r_b - O)
    assert doc["origin"]["which"].startswith("given") and np.allclose(ff.origin, O)
    for key in ("M_RB", "M_A", "D_quadratic"):
        assert np.allclose(getattr(ff, key), H.T @ getattr(cg, key) @ H), key
    for a, b in zip(ff.thrusters, cg.thrusters, strict=True):
        assert np.allclose(a.position, b.position - O)
    rep = json.loads(out.with_name("o.report.json").read_text())
    assert "H^T D H" in rep["origin_note"]
    # and back: the import moves everything to the CG again
    back = tmp_path / "back.toml"
    assert main(["import-vehicle", str(out), "--format", "fossen", "--out", str(back)]) == 0
    v, a = auvjax.load_vehicle(back), auvjax.load_vehicle("auviking")
    assert np.allclose(v.body.inertia, a.body.inertia) and np.allclose(v.body.added_mass,
                                                                       a.body.added_mass)
    assert np.allclose(v.body.center_of_buoyancy, a.body.center_of_buoyancy)
    assert np.allclose(v.thrusters[0].position, a.thrusters[0].position)
    assert np.allclose(np.asarray(v.drag.area) * np.asarray(v.drag.cd),
                       np.asarray(a.drag.area) * np.asarray(a.drag.cd))
    assert np.allclose(v.drag.rotational, a.drag.rotational)
    assert float(v.drag.cp_pos[0][2]) == pytest.approx(-0.0254)
