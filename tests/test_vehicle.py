"""Vehicle files: the shipped AUViking numbers, round trips, every kind of bad file, field paths."""

import math
import re

import jax.numpy as jnp
import numpy as np
import pytest

from auvjax.fields import (
    batch_vehicle,
    batched_field,
    check_values,
    expand_paths,
    get_value,
    scalar_paths,
    set_values,
)
from auvjax.vehicle import VehicleError
from auvjax.vehicle_file import dump_vehicle, load_vehicle, parse_vehicle

SHIPPED = load_vehicle("auviking")
GOOD_TEXT = dump_vehicle(SHIPPED)


def test_shipped_file_has_model_md_reference_numbers(auviking):
    v = auviking
    assert v.name == "AUViking"
    assert float(v.rho) == 1000.0 and float(v.g) == 9.81
    b, d = v.body, v.drag
    assert float(b.mass) == 32.0
    np.testing.assert_array_equal(np.diag(b.inertia), [0.58376, 1.00699, 1.47699])
    np.testing.assert_array_equal(b.inertia - np.diag(np.diag(b.inertia)), 0.0)
    np.testing.assert_array_equal(b.added_mass, [14.893, 18.600, 121.14, 2.6775, 3.6615, 0.7975])
    assert float(b.buoyancy) == pytest.approx(32.0 * 9.81, rel=1e-12)  # neutral
    np.testing.assert_array_equal(b.center_of_buoyancy, [0.0, 0.0, -0.02])
    np.testing.assert_array_equal(b.dimensions, [0.5969, 0.4445, 0.14605])
    np.testing.assert_array_equal(d.cd, [1.07, 1.07, 1.07])
    L, W, H = 0.5969, 0.4445, 0.14605
    np.testing.assert_allclose(d.area, [W * H, L * H, L * W], rtol=5e-5)
    np.testing.assert_array_equal(d.cp_pos, [[L / 2, 0, -0.0254], [0, W / 2, 0], [0, 0, H / 2]])
    np.testing.assert_array_equal(d.cp_neg, [[-L / 2, 0, 0], [0, -W / 2, 0], [0, 0, -H / 2]])
    np.testing.assert_array_equal(d.rotational, [0.97240, 1.81121, 0.44990])
    assert v.thruster_names == ("port", "starboard", "vertical")
    pos = {t.name: np.asarray(t.position) for t in v.thrusters}
    dirs = {t.name: np.asarray(t.direction) for t in v.thrusters}
    np.testing.assert_array_equal(pos["port"], [0, -0.25, 0])
    np.testing.assert_array_equal(pos["starboard"], [0, 0.25, 0])
    np.testing.assert_array_equal(pos["vertical"], [0, 0, 0])
    np.testing.assert_array_equal(dirs["port"], [1, 0, 0])
    np.testing.assert_array_equal(dirs["vertical"], [0, 0, 1])
    for t in v.thrusters:
        assert (float(t.K1), float(t.K2), float(t.Kh)) == (32.34, 1107.5, 18900.0)
        assert float(t.radius) == 0.0381
        assert float(t.pitch) == pytest.approx(math.pi / 4, abs=1e-10)
        assert float(t.duct_area) == pytest.approx(math.pi * 0.0381**2, rel=1e-4)
        assert float(t.duct_length) == 0.10
        assert (float(t.gamma), float(t.dbeta)) == (1.0, 1.0)
        assert (float(t.cl_max), float(t.cd_max)) == (0.4524, 0.5085)


def test_dump_and_parse_round_trip_exactly():
    import tomllib

    again = parse_vehicle(tomllib.loads(GOOD_TEXT), "round-trip")
    for a, b in zip(scalar_paths(SHIPPED), scalar_paths(again), strict=True):
        assert a == b
        assert float(get_value(SHIPPED, a)) == float(get_value(again, b))


def test_dump_writes_comments_and_header():
    text = dump_vehicle(SHIPPED,
                        comments={"body.mass": "weighed", "thrusters.port.gamma": "fitted"},
                        header="made by a test\nsecond line")
    assert text.startswith("# made by a test\n# second line\n")
    assert re.search(r"^mass = 32\.0   # weighed$", text, re.M)
    assert re.search(r"^gamma = 1\.0   # fitted$", text, re.M)


def _edit(text: str, old: str, new: str, count: int = 1) -> str:
    assert old in text, old
    return text.replace(old, new, count)


# Each bad file: (edit of the good text, the key the error must name, words it must contain).
BAD_FILES = {
    "toml_syntax": (lambda s: s.replace("mass = 32.0", "mass = = 32.0", 1), "", "TOML syntax"),
    "missing_key": (lambda s: re.sub(r"^buoyancy = .*\n", "", s, count=1, flags=re.M),
                    "[body].buoyancy", "missing"),
    "missing_table": (lambda s: s[: s.index("[drag]")] + s[s.index("[[thrusters]]"):],
                      "drag", "missing"),
    "unknown_key": (lambda s: _edit(s, "[drag]\n", "[drag]\ncd_total = 3.0\n"),
                    "[drag].cd_total", "unknown key"),
    "unknown_thruster_key": (lambda s: _edit(s, 'name = "starboard"\n',
                                             'name = "starboard"\nefficiency = 0.5\n'),
                             "(starboard).efficiency", "unknown key"),
    "wrong_shape": (lambda s: re.sub(r"^cd = .*$", "cd = [1.07, 1.07]", s, count=1, flags=re.M),
                    "[drag].cd", "wrong shape"),
    "wrong_shape_matrix": (lambda s: re.sub(r"^inertia = .*$", "inertia = [0.5, 1.0, 1.4]", s,
                                            count=1, flags=re.M), "[body].inertia", "wrong shape"),
    "not_a_number": (lambda s: _edit(s, "rho = 1000.0", 'rho = "water"'), "rho", "expected"),
    "non_finite": (lambda s: _edit(s, "g = 9.81", "g = nan"), "g", "non-finite"),
    "non_finite_in_array": (lambda s: re.sub(r"^rotational = \[([^,]*),", "rotational = [inf,",
                                             s, count=1, flags=re.M),
                            "[drag].rotational", "non-finite"),
    "non_positive_mass": (lambda s: _edit(s, "mass = 32.0", "mass = 0.0"), "[body].mass", "> 0"),
    "negative_inertia": (lambda s: _edit(s, "[[0.58376,", "[[-0.58376,"),
                         "[body].inertia", "> 0"),
    "inertia_not_pd": (
        lambda s: re.sub(r"^inertia = .*$",
                         "inertia = [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
                         s, count=1, flags=re.M),
        "[body].inertia", "positive definite",
    ),
    "inertia_not_symmetric": (
        lambda s: re.sub(r"^inertia = .*$",
                         "inertia = [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
                         s, count=1, flags=re.M),
        "[body].inertia", "symmetric",
    ),
    "non_positive_area": (lambda s: re.sub(r"^area = \[[^,]*,", "area = [-0.06,", s, count=1,
                                           flags=re.M), "[drag].area", "> 0"),
    "zero_direction": (lambda s: _edit(s, "direction = [0.0, 0.0, 1.0]",
                                       "direction = [0.0, 0.0, 0.0]"),
                       "(vertical).direction", "zero-length"),
    "non_positive_gamma": (lambda s: _edit(s, "gamma = 1.0", "gamma = -1.0"),
                           "(port).gamma", "> 0"),
    "duplicate_thruster": (lambda s: _edit(s, 'name = "starboard"', 'name = "port"'),
                           ".name", "duplicate"),
    "unknown_attitude": (lambda s: _edit(s, "g = 9.81", 'g = 9.81\nattitude = "quaternion"'),
                         "attitude", "expected one of"),
    "non_positive_supply": (lambda s: _edit(s, "g = 9.81", "g = 9.81\nsupply = 0.0"),
                            "supply", "> 0"),
    "negative_linear_damping": (lambda s: _edit(s, "[drag]\n", "[drag]\nlinear = [1, -2, 3]\n"),
                                "[drag].linear", ">= 0"),
    "instruments_unknown_key": (lambda s: s + "\n[instruments]\ngps_position = [0, 0, 0]\n",
                                "[instruments].gps_position", "unknown key"),
    "instruments_wrong_shape": (lambda s: s + "\n[instruments]\ndepth_position = [0, 0]\n",
                                "[instruments].depth_position", "wrong shape"),
}


@pytest.mark.parametrize("kind", sorted(BAD_FILES))
def test_bad_vehicle_file_fails_naming_file_and_key(kind, tmp_path):
    edit, key, words = BAD_FILES[kind]
    path = tmp_path / f"{kind}.toml"
    path.write_text(edit(GOOD_TEXT))
    with pytest.raises(VehicleError) as info:
        load_vehicle(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(path)), msg
    assert key in msg, msg
    assert words in msg, msg


def test_unreadable_file_names_it(tmp_path):
    with pytest.raises(VehicleError, match="cannot read vehicle file"):
        load_vehicle(tmp_path / "nope.toml")


def test_optional_keys_parse_round_trip_and_are_field_paths(tmp_path):
    """attitude, supply, drag.linear / rotational_linear and [instruments]: absent they are
    None (model.md's vehicle, unchanged); present they load, dump back identically and are
    field paths a fit can free."""
    assert SHIPPED.attitude == "euler" and SHIPPED.supply is None
    assert SHIPPED.drag.linear is None and SHIPPED.instruments is None
    text = _edit(GOOD_TEXT, "g = 9.81", 'g = 9.81\nattitude = "mrp"\nsupply = 15.5')
    text = _edit(text, "[drag]\n", "[drag]\nlinear = [1.0, 2.0, 3.0]\n"
                 "rotational_linear = [0.1, 0.2, 0.3]\n")
    text += "\n[instruments]\nimu_position = [0.1, 0.0, -0.05]\ndepth_position = [-0.15, 0, 0]\n"
    p = tmp_path / "v.toml"
    p.write_text(text)
    v = load_vehicle(p)
    assert v.attitude == "mrp" and float(v.supply) == 15.5
    np.testing.assert_array_equal(v.drag.linear, [1, 2, 3])
    np.testing.assert_array_equal(v.instruments.imu_rotation, [0, 0, 0])  # defaulted
    np.testing.assert_array_equal(v.instruments.depth_position, [-0.15, 0, 0])
    again = tmp_path / "again.toml"
    again.write_text(dump_vehicle(v))
    assert dump_vehicle(load_vehicle(again)) == dump_vehicle(v)
    paths = expand_paths(v, "supply,drag.linear,drag.rotational_linear[2],instruments.*")
    assert paths[:5] == ["supply", "drag.linear[0]", "drag.linear[1]", "drag.linear[2]",
                         "drag.rotational_linear[2]"]
    assert "instruments.depth_position[2]" in paths
    w = set_values(v, {"supply": 14.0, "instruments.depth_position[2]": 0.05})
    assert float(w.supply) == 14.0 and float(w.instruments.depth_position[2]) == 0.05
    with pytest.raises(VehicleError, match="supply"):
        expand_paths(SHIPPED, "supply")  # no such field without the key
    with pytest.raises(VehicleError, match="supply: must be > 0"):
        check_values(v, {"supply": -1.0})


def test_direction_is_normalised():
    text = _edit(GOOD_TEXT, "direction = [0.0, 0.0, 1.0]", "direction = [0.0, 0.0, 2.5]")
    import tomllib

    v = parse_vehicle(tomllib.loads(text), "x")
    np.testing.assert_array_equal(v.thrusters[2].direction, [0.0, 0.0, 1.0])


def test_field_paths():
    v = SHIPPED
    assert expand_paths(v, "drag.cd") == ["drag.cd[0]", "drag.cd[1]", "drag.cd[2]"]
    assert expand_paths(v, "thrusters.*.gamma") == [
        "thrusters.port.gamma", "thrusters.starboard.gamma", "thrusters.vertical.gamma"]
    assert expand_paths(v, "drag.cp_pos[0]") == ["drag.cp_pos[0][0]", "drag.cp_pos[0][1]",
                                                 "drag.cp_pos[0][2]"]
    assert expand_paths(v, "rho, body.mass,body.mass") == ["rho", "body.mass"]
    assert float(get_value(v, "drag.cp_pos[0][2]")) == -0.0254
    assert float(get_value(v, "thrusters.starboard.position[1]")) == 0.25
    w = set_values(
        v, {"drag.cd[1]": 2.0, "body.inertia[0][1]": 0.01, "thrusters.vertical.dbeta": 0.5}
    )
    assert float(w.drag.cd[1]) == 2.0 and float(w.drag.cd[0]) == 1.07
    assert float(w.body.inertia[1, 0]) == 0.01  # mirrored: stays symmetric
    assert float(w.thrusters[2].dbeta) == 0.5 and float(w.thrusters[0].dbeta) == 1.0
    assert float(v.drag.cd[1]) == 1.07  # the original is untouched (frozen)
    assert len(scalar_paths(v)) == 2 + 1 + 9 + 6 + 1 + 3 + 3 + 3 + 3 + 9 + 9 + 3 + 3 * (3 + 3 + 11)


@pytest.mark.parametrize(
    "path, words",
    [("drag.cdd", "unknown field"), ("drag.cd[3]", "out of range"), ("drag.cd[0][1]", "too many"),
     ("thrusters.bow.gamma", "unknown field"), ("drag..cd", "unknown field"),
     ("9x", "not of the form")],
)
def test_bad_paths(path, words):
    with pytest.raises(VehicleError, match=re.escape(words)):
        expand_paths(SHIPPED, path)


def test_set_values_is_differentiable():
    import jax

    f = lambda cd: jnp.sum(set_values(SHIPPED, {"drag.cd[2]": cd}).drag.cd ** 2)
    assert float(jax.grad(f)(1.5)) == pytest.approx(3.0)


def test_batch_vehicle_layout():
    b = batch_vehicle(SHIPPED, {"drag.cp_pos[0][2]": jnp.array([0.0, -0.01, -0.02]),
                                "body.mass": jnp.array([30.0, 31.0, 32.0])})
    assert b.drag.cp_pos.shape == (3, 3, 3)
    np.testing.assert_array_equal(b.drag.cp_pos[0, 2], [0.0, -0.01, -0.02])
    np.testing.assert_array_equal(b.drag.cp_pos[0, 0], [0.29845] * 3)
    assert b.body.mass.shape == (3,)
    assert b.drag.cd.shape == (3,)  # untouched leaves stay unbatched
    with pytest.raises(VehicleError, match="differ in length"):
        batch_vehicle(SHIPPED, {"body.mass": jnp.ones(2), "rho": jnp.ones(3)})


def test_batch_vehicle_wants_one_value_per_variant():
    veh = load_vehicle("auviking")
    with pytest.raises(VehicleError, match=r"drag.cd\[0\]: expected a 1-D array of values"):
        batch_vehicle(veh, {"drag.cd[0]": 1.0})
    assert batched_field(veh) is None
    assert batched_field(batch_vehicle(veh, {"thrusters.port.gamma": np.ones(2)})) == \
        "thrusters.port.gamma"
