"""Design by gradient: objective terms against their definitions, the gradient against central
finite differences (float64), the optimiser against a grid sweep that costs more simulations,
the optimize CLI, and bad design input rejected in one line before any compute.
"""

import math

import numpy as np
import pytest

from auvjax import load_vehicle, outputs, set_values, simulate
from auvjax.cli import main
from auvjax.design import gradient as ds
from auvjax.scenarios import Scenario

H = "thrusters.port.position[2],thrusters.starboard.position[2]"
DURATION = 2.0
# Full thrust within 0.3 s, so that 2 s of surge pitch the vehicle measurably (the builtin
# surge ramps over 5 s).
FAST = Scenario("surge-fast", DURATION, {k: ((0.0, 0.0), (0.3, 12.0)) for k in (1, 2)})
TURN = Scenario("turn-fast", DURATION, {1: ((0.0, 0.0), (0.3, 12.0))})
FAST_TOML = """name = "surge-fast"
duration = 2.0
[voltages]
V1 = [[0, 0], [0.3, 12]]
V2 = [[0, 0], [0.3, 12]]
"""
ALL_TERMS = {"pitch": 1, "roll": 2, "yaw": 3, "rise": 4, "heave": 5, "sway": 6, "energy": 7}


def terms_by_numpy(vehicle, traj):
    """Every objective term from a single simulation, by numpy from postprocess.outputs."""
    out = outputs(vehicle, traj)
    deg, cm = math.pi / 180, 0.01
    power = out["power_elec1"] + out["power_elec2"] + out["power_elec3"]
    return {
        "pitch": np.mean((out["theta"] / deg) ** 2),
        "roll": np.mean((out["phi"] / deg) ** 2),
        "yaw": np.mean(((out["psi"] - out["psi"][0]) / deg) ** 2),
        "rise": ((out["z"][-1] - out["z"][0]) / cm) ** 2,
        "heave": np.mean(((out["z"] - out["z"][0]) / cm) ** 2),
        "sway": ((out["y"][-1] - out["y"][0]) / cm) ** 2,
        "energy": np.trapezoid(power, out["t"]) / 1000,
    }


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle("auviking")


@pytest.fixture(scope="module")
def turn_problem(vehicle):
    variables = ds.parse_design(
        vehicle, [f"{H}=-0.05:0.05:0.01", "thrusters.port.radius=0.03:0.05"]
    )
    return ds._problem(vehicle, TURN, variables, ds.objective(ALL_TERMS), 89.0)


@pytest.mark.slow
def test_objective_terms_equal_their_definitions(vehicle, turn_problem):
    p = [0.01, 0.042]
    J, code = turn_problem.value(p)
    veh = set_values(
        vehicle,
        {
            "thrusters.port.position[2]": 0.01,
            "thrusters.starboard.position[2]": 0.01,
            "thrusters.port.radius": 0.042,
        },
    )
    terms = terms_by_numpy(veh, simulate(veh, TURN.profile(veh), DURATION, TURN.dt, TURN.output_dt))
    assert code == 0 and all(v > 0 for v in terms.values()), terms  # every term is exercised
    want = sum(ALL_TERMS[k] * v for k, v in terms.items())
    assert J == pytest.approx(want, rel=1e-10)


@pytest.mark.slow
def test_gradient_matches_central_differences(turn_problem):
    p = np.array([0.01, 0.042])
    J, g = turn_problem.value_and_grad(p)
    assert np.all(np.isfinite(g)) and np.all(g != 0)
    for i, h in enumerate([1e-6, 1e-6]):
        e = np.zeros(2)
        e[i] = h
        fd = (turn_problem.value(p + e)[0] - turn_problem.value(p - e)[0]) / (2 * h)
        assert g[i] == pytest.approx(fd, rel=2e-6), (i, g[i], fd)
    assert J == pytest.approx(turn_problem.value(p)[0], rel=1e-13)


@pytest.mark.slow
def test_gradient_is_finite_from_rest_at_zero_offsets(vehicle):
    # At h = 0 the pitch moment vanishes by symmetry; every derivative must still be a number.
    variables = ds.parse_design(vehicle, [f"{H}=-0.05:0.05:0.0", "thrusters.port.radius=0.03:0.05"])
    prob = ds._problem(vehicle, TURN, variables, ds.objective(ALL_TERMS), 89.0)
    J, g = prob.value_and_grad([0.0, 0.0381])
    assert math.isfinite(J) and np.all(np.isfinite(g))


@pytest.fixture(scope="module")
def height_problem(vehicle):
    variables = ds.parse_design(vehicle, [f"{H}=-0.05:0.05"])
    fn = ds.objective({"pitch": 1, "rise": 1})
    res = ds.optimize(vehicle, FAST, variables, fn)
    grid = ds.grid_search(vehicle, FAST, variables, fn, 21)
    return variables, fn, res, grid


@pytest.mark.slow
def test_optimiser_beats_the_grid_with_fewer_simulations(vehicle, height_problem):
    variables, fn, res, grid = height_problem
    assert res.success and res.code == 0
    assert res.objective < grid.best_objective  # the grid's 5 mm spacing misses the optimum
    # Each evaluation is one tangent rollout per variable (here one); the grid ran 21.
    assert res.evaluations * len(variables) < grid.simulations == 21
    assert res.history.shape == (res.evaluations, 2)
    assert res.history[0, 1] == pytest.approx(res.initial_objective)
    assert res.objective == pytest.approx(res.history[:, 1].min(), rel=1e-12)
    h = res.values[0]
    assert -0.05 < h < 0.05 and abs(h - grid.best[0]) <= 0.005
    # The optimum's J is what a single simulation of the optimised vehicle gives.
    veh = set_values(
        vehicle, {"thrusters.port.position[2]": h, "thrusters.starboard.position[2]": h}
    )
    terms = terms_by_numpy(veh, simulate(veh, FAST.profile(veh), DURATION, FAST.dt, FAST.output_dt))
    assert res.objective == pytest.approx(terms["pitch"] + terms["rise"], rel=1e-9)
    assert float(res.vehicle.thrusters[1].position[2]) == h
    # The grid's objective is the sweep's user metric; its best point evaluates the same.
    i = int(np.nanargmin(grid.objective))
    assert grid.objective[i] == pytest.approx(grid.best_objective, rel=1e-9)


@pytest.mark.slow
def test_optimize_cli_writes_vehicle_and_plot(height_problem, tmp_path, capsys, saved_figures):
    _, _, res, grid = height_problem
    scenario = tmp_path / "fast.toml"
    scenario.write_text(FAST_TOML)
    toml, png = tmp_path / "best.toml", tmp_path / "opt.png"
    rc = main(
        [
            "optimize",
            "auviking",
            "--scenario",
            str(scenario),
            "--design",
            f"{H}=-0.05:0.05",
            "--objective",
            "pitch",
            "--objective",
            "rise=1",
            "--grid",
            "21",
            "--dt",  # the library's step (FAST has none: the command would choose one)
            "0.001",
            "--out",
            str(toml),
            "--plot",
            str(png),
        ]
    )
    assert rc == 0
    printed = capsys.readouterr().out
    assert "at least as good as the grid's best" in printed and "21 simulations" in printed
    best = load_vehicle(toml)
    assert float(best.thrusters[0].position[2]) == pytest.approx(res.values[0], rel=1e-9)
    assert "optimised: thrusters.port.position[2]" in toml.read_text()
    assert png.read_bytes()[:4] == b"\x89PNG"
    # The figure: J per evaluation, and the search over the grid's J with the optimum marked;
    # the same design and grid as the library's run (height_problem) give the same numbers.
    ((fig, path),) = saved_figures
    assert path == png and len(fig.axes) == 2
    evals, search = fig.axes
    assert (evals.get_xlabel(), evals.get_ylabel()) == ("evaluation", "objective J")
    (per_eval,) = [ln for ln in evals.get_lines() if ln.get_label() == "optimiser evaluations"]
    J = per_eval.get_ydata()
    np.testing.assert_array_equal(per_eval.get_xdata(), np.arange(1, J.size + 1))
    assert J.min() == pytest.approx(res.objective, rel=1e-9)
    lines = {ln.get_label(): ln for ln in search.get_lines()}
    assert search.get_xlabel() == f"{H.split(',')[0]} (+1 tied)"
    np.testing.assert_allclose(lines["grid"].get_xdata(), grid.values[:, 0], rtol=1e-12)
    np.testing.assert_allclose(lines["grid"].get_ydata(), grid.objective, rtol=1e-9)
    np.testing.assert_allclose(lines["optimum"].get_xdata(), res.values, rtol=1e-9)
    np.testing.assert_allclose(lines["optimum"].get_ydata(), [res.objective], rtol=1e-9)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--objective", "pitch"], "no design variables"),
        (["--design", H, "--objective", "pitch"], "expected FIELD=LOWER:UPPER[:START]"),
        (["--design", f"{H}=-0.05", "--objective", "pitch"], "expected LOWER:UPPER"),
        (["--design", f"{H}=a:0.05", "--objective", "pitch"], "bounds must be numbers"),
        (["--design", f"{H}=0.05:-0.05", "--objective", "pitch"], "LOWER must be < UPPER"),
        (["--design", f"{H}=-0.05:0.05:0.07", "--objective", "pitch"], "strictly inside"),
        (["--design", "drag.bogus=0:1", "--objective", "pitch"], "unknown field"),
        (["--design", "body.mass=-1:40", "--objective", "pitch"], "must be > 0"),
        (
            [
                "--design",
                f"{H}=-0.05:0.05",
                "--design",
                "thrusters.*.position[2]=-0.1:0.1",
                "--objective",
                "pitch",
            ],
            "already set by --design",
        ),
        (["--design", f"{H}=-0.05:0.05"], "give --objective"),
        (["--design", f"{H}=-0.05:0.05", "--objective", "wobble"], "unknown (known: pitch"),
        (["--design", f"{H}=-0.05:0.05", "--objective", "pitch=-1"], "weight must be"),
        (["--design", f"{H}=-0.05:0.05", "--objective", "pitch=x"], "is not a number"),
        (["--design", f"{H}=-0.05:0.05", "--objective", "pitch=0"], "nothing to minimise"),
        (["--design", f"{H}=-0.05:0.05", "--objective", "pitch", "--grid", "1"], "--grid"),
        (["--design", f"{H}=-0.05:0.05", "--objective", "pitch", "--grid", "5,5"], "one per"),
        (["--design", f"{H}=-0.05:0.05", "--objective", "pitch", "--grid", "x"], "expected N"),
        (["--design", f"{H}=-0.05:0.05", "--objective", "pitch", "--maxiter", "0"], "--maxiter"),
        (["--design", f"{H}=-0.05:0.05", "--objective-fn", "math:nope"], "has no function"),
    ],
)
def test_bad_design_input_fails_in_one_line_before_compute(args, message, capsys, monkeypatch):
    monkeypatch.setattr(ds, "optimize", lambda *a, **k: pytest.fail("compute started"))
    assert main(["optimize", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert err.startswith("auvjax optimize: error:")
