"""Hull coefficients from geometry (auvjax.hull) and the ``auvjax estimate`` command.

Reference numbers: the seed's worked examples (X_udot = 14.893 kg with F = 2.0, CDL1 = 2.093,
CDL2 = 2.646) and model.md's table of AUViking estimates.
"""

import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import hull, load_vehicle, simulate
from auvjax.cli import main
from auvjax.vehicle import VehicleError
from auvjax.vehicle_file import load_thrusters

BOX = (0.5969, 0.4445, 0.14605)  # AUViking, 23.5 x 17.5 x 5.75 in
L, W, H = BOX
MASS = 32.0
RTOL = 5e-5  # model.md's numbers carry 5-6 significant digits; 4 are pinned, with margin


def close(actual, expected, rtol=RTOL):
    np.testing.assert_allclose(np.asarray(actual), np.asarray(expected), rtol=rtol, atol=0)


# --------------------------------------------------------------------------------------------
# Tables


def test_seed_cdl_interpolations():
    # The seed's own formulas for the moment about x (rotational drag, Fig. 11 table).
    cdl1 = (1.9 - 2.3) / (0.1 - 0.4) * (H / L - 0.1) + 1.9
    cdl2 = (2.7 - 2.1) / (0.7 - 1.2) * (W / L - 0.7) + 2.7
    assert round(H / L, 3) == 0.245 and round(W / L, 3) == 0.745
    cd = hull.rectangular_cylinder_drag_coefficient
    close(cd(H / L), 2.093, rtol=2e-4)
    close(cd(W / L), 2.646, rtol=2e-4)
    close(cd(H / L), cdl1, rtol=1e-12)
    close(cd(W / L), cdl2, rtol=1e-12)


def test_tables_hit_their_points_and_hold_the_ends():
    for table, fn in (
        (hull.ADDED_MASS_TABLE, hull.rectangle_added_mass_coefficient),
        (hull.CYLINDER_DRAG_TABLE, hull.rectangular_cylinder_drag_coefficient),
    ):
        xp, fp = table
        close(fn(jnp.asarray(xp)), fp, rtol=1e-12)
        # Outside the range the end value is held, with zero slope.
        assert float(fn(xp[0] / 10)) == fp[0] and float(fn(xp[-1] * 10)) == fp[-1]
        assert float(jax.grad(fn)(xp[0] / 10)) == 0.0
        assert float(jax.grad(fn)(xp[-1] * 10)) == 0.0
        # Linear in between: the midpoint of the first interval.
        close(fn((xp[0] + xp[1]) / 2), (fp[0] + fp[1]) / 2, rtol=1e-12)


def test_surge_section_coefficient_from_the_table():
    close(hull.rectangle_added_mass_coefficient(H / L), 1.938, rtol=2e-4)  # 1.93830


# --------------------------------------------------------------------------------------------
# Strip theory, drag, rigid body: model.md's AUViking table


def test_surge_added_mass_seed_example():
    # The seed: A11 = F rho pi (H/2)^2 integrated over W, F = 2.0 read off its chart.
    close(hull.added_mass(BOX)[0], 14.893)
    close(hull.added_mass(BOX, ca_surge=2.0)[0], 2.0 * 1000 * np.pi * (H / 2) ** 2 * W, 1e-12)
    # The table's Ca = 1.938 instead.
    close(hull.added_mass(BOX, ca_surge=None)[0], 14.434)


def test_all_six_added_mass_terms():
    close(hull.added_mass(BOX), [14.893, 18.600, 121.14, 2.6775, 3.6615, 0.7975])


def test_yaw_added_mass_uses_the_surge_coefficient():
    # N_rdot's surge strips W^3/12 A(H | L) take the surge Ca: 0.7975 with F = 2.0 (model.md),
    # 0.78990 with the table's 1.938; the other five rows do not depend on it.
    seed, table = hull.added_mass(BOX), hull.added_mass(BOX, ca_surge=None)
    close(table[5], 0.78990)
    close(seed[1:5], table[1:5], rtol=1e-15)
    sway = hull.section_added_mass(H, W)
    close(seed[5] - L**3 / 12 * sway, W**3 / 12 * 2.0 * 1000 * np.pi * (H / 2) ** 2, 1e-12)


def test_roll_added_mass_is_eq13():
    # eq. (13): int y^2 A33 dy + int z^2 A22 dz with the x-z section heaving (L | H) and the
    # x-y section swaying (L | W); hand-evaluated from the table.
    ca_heave = 1.36 - 0.15 * (L / H - 2) / 3  # a/b = L/H between 2 and 5
    ca_sway = 1.51 - 0.15 * (L / W - 1)  # a/b = L/W between 1 and 2
    A33 = ca_heave * 1000 * np.pi * (L / 2) ** 2
    A22 = ca_sway * 1000 * np.pi * (L / 2) ** 2
    close(hull.added_mass(BOX)[3], A33 * W**3 / 12 + A22 * H**3 / 12, 1e-12)


def test_rotational_drag():
    close(hull.rotational_drag(BOX), [0.97240, 1.81121, 0.44990])


def test_areas_and_centres_of_pressure():
    close(hull.drag_areas(BOX), [0.064919, 0.087177, 0.265322])
    cp_pos, cp_neg = hull.centres_of_pressure(BOX)
    np.testing.assert_allclose(cp_pos, [[L / 2, 0, -0.0254], [0, W / 2, 0], [0, 0, H / 2]])
    np.testing.assert_allclose(cp_neg, [[-L / 2, 0, 0], [0, -W / 2, 0], [0, 0, -H / 2]])
    cp_pos, _ = hull.centres_of_pressure(BOX, fore_cp_z=-0.0508)
    assert float(cp_pos[0, 2]) == -0.0508


def test_uniform_box_inertia():
    close(np.diag(hull.box_inertia(BOX, MASS)), [0.58376, 1.00699, 1.47699])
    I = np.asarray(hull.box_inertia(BOX, MASS))
    assert np.all(I == np.diag(np.diag(I)))


def test_estimate_equals_the_shipped_auviking_file():
    shipped = load_vehicle("auviking")
    v = hull.estimate_vehicle(BOX, MASS).vehicle
    close(v.body.added_mass, shipped.body.added_mass)
    close(np.diag(v.body.inertia), np.diag(shipped.body.inertia))
    np.testing.assert_array_equal(v.body.inertia - np.diag(np.diag(v.body.inertia)), 0)
    close(v.drag.area, shipped.drag.area)
    close(v.drag.rotational, shipped.drag.rotational)
    np.testing.assert_allclose(v.drag.cp_pos, shipped.drag.cp_pos, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(v.drag.cp_neg, shipped.drag.cp_neg, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(v.drag.cd, shipped.drag.cd)
    for group, keys in (("body", ("mass", "buoyancy", "center_of_buoyancy", "dimensions")),):
        for k in keys:
            np.testing.assert_allclose(
                getattr(getattr(v, group), k), getattr(getattr(shipped, group), k), rtol=1e-12
            )
    assert float(v.rho) == float(shipped.rho) and float(v.g) == float(shipped.g)
    # Defaulted thrusters are the shipped ones, leaf for leaf.
    assert v.thruster_names == shipped.thruster_names
    for a, b in zip(v.thrusters, shipped.thrusters, strict=True):
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
            np.testing.assert_array_equal(x, y)


# --------------------------------------------------------------------------------------------
# Gradients with respect to the box


def _flat(dims):
    hc = hull.hull_coefficients(dims, MASS)
    return jnp.concatenate([jnp.ravel(a) for a in hc])


@pytest.mark.slow
def test_gradients_match_finite_differences():
    dims = jnp.asarray(BOX)
    J = jax.jacfwd(_flat)(dims)
    assert J.shape == (6 + 3 + 9 + 9 + 3 + 9, 3)
    assert bool(jnp.all(jnp.isfinite(J)))
    J_rev = jax.jacrev(_flat)(dims)
    np.testing.assert_allclose(J_rev, J, rtol=1e-12, atol=1e-12)
    h = 1e-6  # the ratios stay off the tables' kinks within +-h
    fd = np.stack(
        [(_flat(dims.at[k].add(h)) - _flat(dims.at[k].add(-h))) / (2 * h) for k in range(3)], axis=1
    )
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-8)
    # Every coefficient that depends on a dimension has a non-zero derivative.
    assert np.count_nonzero(np.asarray(J)) > 30


def test_vmap_over_boxes_equals_a_loop():
    boxes = jnp.asarray([BOX, (1.0, 0.3, 0.2), (0.2, 0.2, 0.2)])
    batched = jax.vmap(hull.added_mass)(boxes)
    for k in range(3):
        np.testing.assert_allclose(batched[k], hull.added_mass(boxes[k]), rtol=1e-14)


# --------------------------------------------------------------------------------------------
# Overrides


def test_overrides():
    est = hull.estimate_vehicle(
        BOX,
        30.0,
        ca_surge=None,
        cd=(1.0, 1.1, 1.2),
        fore_cp_z=-0.0508,
        buoyancy=300.0,
        inertia=(0.6, 1.0, 1.5),
        rho=1025.0,
    )
    v = est.vehicle
    close(v.body.added_mass[0], 14.434 * 1.025)
    np.testing.assert_allclose(v.drag.cd, [1.0, 1.1, 1.2])
    assert float(v.drag.cp_pos[0, 2]) == -0.0508
    assert float(v.body.buoyancy) == 300.0 and float(v.body.mass) == 30.0
    np.testing.assert_allclose(v.body.inertia, np.diag([0.6, 1.0, 1.5]))
    assert "given" in est.provenance["body.inertia"]
    # Default buoyancy is neutral for any mass.
    v = hull.estimate_vehicle(BOX, 30.0).vehicle
    close(v.body.buoyancy, 30.0 * 9.81, 1e-14)


def test_moved_cg_makes_positions_relative_to_it():
    cg = np.array([0.01, -0.005, 0.02])
    v = hull.estimate_vehicle(BOX, MASS, cg=cg).vehicle
    ref = hull.estimate_vehicle(BOX, MASS).vehicle
    np.testing.assert_allclose(v.drag.cp_pos, ref.drag.cp_pos - cg[None, :], atol=1e-15)
    np.testing.assert_allclose(v.drag.cp_neg, ref.drag.cp_neg - cg[None, :], atol=1e-15)
    np.testing.assert_allclose(v.body.center_of_buoyancy, np.array(hull.SEED_CB) - cg, atol=1e-15)
    for a, b in zip(v.thrusters, ref.thrusters, strict=True):
        np.testing.assert_allclose(a.position, b.position - cg, atol=1e-15)
    # Inertia, added mass and rotational drag are kept as the box's.
    np.testing.assert_array_equal(v.body.inertia, ref.body.inertia)
    np.testing.assert_array_equal(v.body.added_mass, ref.body.added_mass)
    np.testing.assert_array_equal(v.drag.rotational, ref.drag.rotational)
    v = hull.estimate_vehicle(BOX, MASS, cg=cg, cb=(0.0, 0.0, -0.01)).vehicle
    np.testing.assert_allclose(v.body.center_of_buoyancy, np.array([0, 0, -0.01]) - cg, atol=1e-15)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(dimensions=(0.5, 0.0, 0.1)), "dimensions (L W H): must be > 0"),
        (dict(mass=-1.0), "mass: must be > 0"),
        (dict(cg=(0.0, 0.0, 0.1)), "cg: 0 0 0.1 lies outside the box"),
        (dict(inertia=[[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]), "inertia: must be symmetric"),
        (dict(inertia=(1.0, -1.0, 1.0)), "inertia: must be positive definite"),
        (dict(cd=(1.0, -1.0, 1.0)), "cd: must be >= 0"),
        (dict(ca_surge=0.0), "ca_surge: must be > 0"),
        (dict(buoyancy=float("inf")), "buoyancy: must be finite"),
    ],
)
def test_bad_estimate_inputs(kwargs, message):
    args = dict(dimensions=BOX, mass=MASS) | kwargs
    with pytest.raises(hull.HullError, match=message.replace("(", r"\(").replace(")", r"\)")):
        hull.estimate_vehicle(args.pop("dimensions"), args.pop("mass"), **args)


# --------------------------------------------------------------------------------------------
# Thrusters files


THRUSTER = """
[[thrusters]]
name = "aft"
position = [-0.3, 0.0, 0.0]
direction = [2.0, 0.0, 0.0]
K1 = 32.34
K2 = 1107.5
Kh = 18900.0
radius = 0.0381
pitch = 0.7853981634
duct_area = 0.0045604
duct_length = 0.10
gamma = 1.0
dbeta = 1.0
cl_max = 0.4524
cd_max = 0.5085
"""


def test_thrusters_file(tmp_path):
    path = tmp_path / "thr.toml"
    path.write_text(THRUSTER)
    (t,) = load_thrusters(path)
    assert t.name == "aft"
    np.testing.assert_allclose(t.direction, [1.0, 0.0, 0.0])  # normalised, as in vehicle files
    est = hull.estimate_vehicle(BOX, MASS, thrusters=(t,), thrusters_source=f"from {path}")
    assert est.vehicle.thruster_names == ("aft",)
    assert est.provenance["thrusters.aft.name"] == f"from {path}"


@pytest.mark.parametrize(
    "text, message",
    [
        (
            THRUSTER.replace("Kh = 18900.0", "Kh = -1.0"),
            r"\[\[thrusters\]\] #1 \(aft\)\.Kh: must be > 0",
        ),
        (THRUSTER.replace("cd_max = 0.5085\n", ""), r"#1 \(aft\)\.cd_max: missing required key"),
        (THRUSTER + THRUSTER, r"#2\.name: duplicate thruster name 'aft'"),
        ('name = "x"\n' + THRUSTER, "name: unknown key"),
        ("description = 'none'\n", "no \\[\\[thrusters\\]\\] tables"),
        ("[[thrusters]\n", "TOML syntax error"),
    ],
)
def test_bad_thrusters_file_names_file_and_key(tmp_path, text, message):
    path = tmp_path / "thr.toml"
    path.write_text(text)
    with pytest.raises(VehicleError, match=f"^{tmp_path}/thr.toml: .*{message}"):
        load_thrusters(path)


# --------------------------------------------------------------------------------------------
# The CLI

AUVIKING_ARGS = ["estimate", "--box", "0.5969", "0.4445", "0.14605", "--mass", "32"]


@pytest.mark.slow
def test_cli_writes_a_file_that_loads_and_simulates(tmp_path, capsys):
    out = tmp_path / "v.toml"
    assert main([*AUVIKING_ARGS, "--out", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    assert [p.name for p in tmp_path.iterdir()] == ["v.toml"]  # no temporary file left behind
    text = out.read_text()
    assert text.startswith("# Vehicle estimated from a hull box by auvjax estimate")
    assert "AUViking thrusters" in text.splitlines()[5]
    added = next(line for line in text.splitlines() if line.startswith("added_mass"))
    assert "seed's chart" in added and "strip theory" in added
    v, shipped = load_vehicle(out), load_vehicle("auviking")
    close(v.body.added_mass, shipped.body.added_mass)
    close(v.drag.rotational, shipped.drag.rotational)
    close(np.diag(v.body.inertia), np.diag(shipped.body.inertia))
    close(v.drag.area, shipped.drag.area)
    np.testing.assert_allclose(v.drag.cp_pos, shipped.drag.cp_pos, atol=1e-15)

    # A short surge run of the estimate matches the shipped file's.
    from auvjax import BUILTIN_SCENARIOS

    sc = BUILTIN_SCENARIOS["surge"]
    runs = [simulate(veh, sc.profile(veh), 1.0, 1e-3, 1e-2) for veh in (v, shipped)]
    assert bool(jnp.all(jnp.isfinite(runs[0].x)))
    np.testing.assert_allclose(runs[0].x, runs[1].x, rtol=1e-4, atol=1e-9)

    # ... and through the simulate command, as the issue asks.
    assert main(["simulate", str(out), "--scenario", "surge", "--duration", "1", "--quiet"]) == 0


def test_cli_prints_to_stdout_without_out(capsys):
    assert main([*AUVIKING_ARGS, "--ca-surge", "table", "--name", "box"]) == 0
    data = tomllib.loads(capsys.readouterr().out)
    assert data["name"] == "box"
    close(data["body"]["added_mass"][0], 14.434)
    close(data["body"]["added_mass"][5], 0.78990)


def test_cli_overrides_and_set(tmp_path, capsys):
    thr = tmp_path / "thr.toml"
    thr.write_text(THRUSTER)
    out = tmp_path / "v.toml"
    argv = [
        *AUVIKING_ARGS,
        "--thrusters",
        str(thr),
        "--cg",
        "0",
        "0",
        "0.01",
        "--inertia",
        "0.6",
        "1.0",
        "1.5",
        "--cd",
        "1.2",
        "--set",
        "drag.cp_neg[0][2]=0.005",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    v = load_vehicle(out)
    assert v.thruster_names == ("aft",)
    np.testing.assert_allclose(v.thrusters[0].position, [-0.3, 0.0, -0.01])
    np.testing.assert_allclose(v.body.center_of_buoyancy, [0.0, 0.0, -0.03])
    np.testing.assert_allclose(v.body.inertia, np.diag([0.6, 1.0, 1.5]))
    np.testing.assert_allclose(v.drag.cd, [1.2, 1.2, 1.2])
    assert float(v.drag.cp_neg[0, 2]) == 0.005
    text = out.read_text()
    assert f"from {thr}" in text and "set by --set" in text


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--box", "0.5", "-0.4", "0.1", "--mass", "32"], "--box: must be > 0"),
        (["--box", "0.5", "0.4", "0.1", "--mass", "0"], "--mass: must be > 0"),
        (["--box", "0.5", "0.4", "--mass", "32"], "argument --box: expected 3 arguments"),
        (["--mass", "32"], "the following arguments are required: --box"),
        (["--box", "a", "0.4", "0.1", "--mass", "32"], "argument --box: invalid float value"),
        (["--box", "nan", "0.4", "0.1", "--mass", "32"], "--box: must be finite"),
        (["--box", "0.5", "0.4", "0.1", "--mass", "3", "--cg", "0", "0", "1"], "--cg: "),
        (
            ["--box", "0.5", "0.4", "0.1", "--mass", "3", "--inertia", "1", "2"],
            "--inertia: expected",
        ),
        (["--box", "0.5", "0.4", "0.1", "--mass", "3", "--cd", "1", "2"], "--cd: expected 1 or 3"),
        (["--box", "0.5", "0.4", "0.1", "--mass", "3", "--ca-surge", "x"], "--ca-surge"),
        (
            ["--box", "0.5", "0.4", "0.1", "--mass", "3", "--thrusters", "/no/such.toml"],
            "/no/such.toml: cannot read thrusters file",
        ),
    ],
)
def test_cli_bad_input_is_one_line(tmp_path, capsys, argv, message):
    out = tmp_path / "v.toml"
    out.write_text("untouched")
    try:
        rc = main(["estimate", *argv, "--out", str(out)])
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    assert rc == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("auvjax estimate: error: ") and message in err
    assert captured.out == ""
    assert out.read_text() == "untouched"  # nothing written on failure
