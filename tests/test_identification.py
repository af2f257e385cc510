"""Identification fits: recovery of known parameters from synthetic logs (noise-free to 1e-4,
noisy within 3 standard errors, a bench log's gamma and dbeta, from 50% off), identifiability,
the Jacobian against finite differences (single and multiple shooting), failure handling,
BFGS against Levenberg-Marquardt, and the CLI.

The logs are short (a few seconds) and the fit's RK4 step is the truth runs' own (5 ms free,
1 ms bench), so a noise-free fit has an exact zero-residual optimum. Compiled problems are
shared through module fixtures (``reuse=``) because compiling dominates the time.
"""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import load_vehicle, simulate
from auvjax.cli import main
from auvjax.logfile import write_log
from auvjax.scenarios import Scenario
from auvjax.vehicle import get_value
from identification import Settings, fit, read_log, synthetic, truth_comparison
from identification.objective import FitProblem, GroupArrays
from identification.parameters import ParameterSpace

DT_FREE = 5e-3
DT_BENCH = 1e-3
FREE = ("drag.cd[0],drag.cd[2],drag.rotational[2],thrusters.port.dbeta,"
        "thrusters.starboard.dbeta,thrusters.vertical.dbeta,drag.rotational[0]")
# A short manoeuvre with all three thrusters and a switch of differential thrust.
MIXED = Scenario("mixed", 4.0, {
    1: ((0.0, 0.0), (0.5, 10.0), (2.0, 10.0), (2.3, 4.0)),
    2: ((0.0, 0.0), (0.5, 5.0), (2.0, 5.0), (2.3, 11.0)),
    3: ((0.0, 0.0), (0.6, 9.0)),
})


SHOOT_FREE = "thrusters.port.gamma,thrusters.port.dbeta,thrusters.port.cl_max"
BENCH_FREE = "thrusters.port.gamma,thrusters.port.dbeta"


TRUE_VALUES = {**synthetic.PERTURBATION, "thrusters.port.cl_max": 0.48}


def _truth(vehicle, free):
    """The vehicle with the free parameters (only those) moved off the file's values."""
    names = [p.strip() for p in free.split(",")]
    return synthetic.perturbed_vehicle(vehicle, {p: TRUE_VALUES[p] for p in names})


@pytest.fixture(scope="module")
def truth(auviking):
    return _truth(auviking, FREE)


@pytest.fixture(scope="module")
def shoot_truth(auviking):
    return _truth(auviking, SHOOT_FREE)


@pytest.fixture(scope="module")
def bench_truth(auviking):
    return _truth(auviking, BENCH_FREE)


def _free_logs(folder, truth, auviking, noise_scale, durations=(4.0,), seed=0):
    logs = []
    for i, d in enumerate(durations):
        cols, meta, order = synthetic.make_free_log(
            truth, MIXED.with_times(d), seed=seed + i, dt=DT_FREE, noise_scale=noise_scale,
            gaps=1,
        )
        path = folder / f"mixed{i}-{noise_scale:g}.csv"
        write_log(path, cols, meta, order)
        logs.append(read_log(path, auviking))
    return logs


@pytest.fixture(scope="module")
def noisy_free(tmp_path_factory, truth, auviking):
    """The noisy fit (its compiled problem is reused by the other free fits)."""
    folder = tmp_path_factory.mktemp("free")
    logs = _free_logs(folder, truth, auviking, 1.0)
    res = fit(auviking, logs, FREE, settings=Settings(dt=DT_FREE, piece=2.0,
                                                        free_initial=("body",)),
              progress=None)
    return res, folder


@pytest.mark.slow
def test_noisy_free_fit_within_three_standard_errors(noisy_free, truth):
    res, _ = noisy_free
    assert res.converged, res.message
    cmp = truth_comparison(res, truth)
    for e in res.estimates:
        if e.identifiable:
            assert abs(cmp[e.name]["error_in_std_errors"]) < 3.0, (e, cmp[e.name])
            assert abs(cmp[e.name]["relative_error"]) < 0.05, (e, cmp[e.name])
    ident = {e.name for e in res.estimates if e.identifiable}
    assert {"drag.cd[0]", "drag.rotational[2]", "thrusters.port.dbeta",
            "thrusters.starboard.dbeta", "thrusters.vertical.dbeta"} <= ident
    # Roll is barely excited by this manoeuvre: flagged, and named in a warning.
    roll = res.estimate("drag.rotational[0]")
    assert not roll.identifiable and roll.relative_std_error > res.rse_threshold
    assert any("drag.rotational[0]" in w for w in res.warnings)
    # The weights ended near the sensors' true noise (where there are samples enough to tell).
    for c, s in res.noise.items():
        if res.channels[c].n >= 100:
            true_s = synthetic.FREE_SENSORS[c.rstrip("0123456789")].noise
            assert s == pytest.approx(true_s, rel=0.2), c
    # Fit quality as nlgreyest reports it, per channel.
    f = res.channels["z"]
    assert f.fit_percent == pytest.approx(100 * (1 - f.nrmse))
    assert f.fit_percent > 90


@pytest.mark.slow
def test_noise_free_fit_recovers_to_1e4(noisy_free, truth, auviking):
    res, folder = noisy_free
    logs = _free_logs(folder, truth, auviking, 0.0)
    clean = fit(auviking, logs, FREE, settings=res.settings, noise=res.noise, reuse=res.problem,
                progress=None)
    assert clean.converged, clean.message
    cmp = truth_comparison(clean, truth)
    for e in clean.estimates:
        if e.name == "drag.rotational[0]":
            # This 4 s manoeuvre barely rolls (the noisy fit flags it): its information is
            # below the whole-log fit's weak prior (a factor 20 around the file's value), which
            # holds it between the file's value and the truth, within its standard error.
            start = float(get_value(auviking, e.name))
            assert min(start, cmp[e.name]["truth"]) <= e.value <= max(start, cmp[e.name]["truth"])
            assert abs(cmp[e.name]["error"]) < e.std_error
            continue
        assert e.value == pytest.approx(cmp[e.name]["truth"], rel=1e-4), e.name


@pytest.mark.slow
def test_start_fifty_percent_off_converges(noisy_free, truth, auviking):
    res, _ = noisy_free
    start = {e.name: (1.5 if i % 2 else 0.5) * e.value for i, e in enumerate(res.estimates)}
    far = fit(auviking, res.problem.logs, FREE, settings=res.settings, start=start,
              reuse=res.problem, progress=None)
    assert far.converged, far.message
    for a, b in zip(far.estimates, res.estimates, strict=True):
        assert a.value == pytest.approx(b.value, rel=1e-4, abs=1e-3 * b.std_error), a.name


# --------------------------------------------------------------------------------------------
# The Jacobian: forward mode, compressed state directions, blocked normal equations.


@pytest.fixture(scope="module")
def shooting_problem(tmp_path_factory, shoot_truth, auviking):
    """Multiple shooting over two bench logs (the same pieces / sources / continuity machinery
    as a free-swimming fit, on the cheap-to-compile thruster model)."""
    folder = tmp_path_factory.mktemp("shoot")
    logs = []
    for i, d in enumerate((2.0, 1.5)):
        cols, meta, order = synthetic.make_bench_log(
            shoot_truth, 0, seed=20 + i, duration=d, dt=DT_BENCH, step=0.4, tow_period=0.9,
            noise_scale=0.0, gaps=1)
        write_log(folder / f"b{i}.csv", cols, meta, order)
        logs.append(read_log(folder / f"b{i}.csv", auviking))
    space = ParameterSpace(auviking, SHOOT_FREE)
    settings = Settings(dt=DT_BENCH, segment=0.25, free_initial=("thrusters",))
    prob = FitProblem(auviking, logs, space, settings)
    prob.initialise_segments()
    return prob, logs, space, settings


@pytest.mark.slow
def test_normal_equations_match_finite_differences(shooting_problem):
    """J^T J and J^T r from the compressed forward-mode Jacobian against central differences
    of the residual: along every vehicle-parameter column, free initial states of both logs,
    shooting-segment states of several segments, and random mixtures, the Gram matrix
    (J v_i) . (J v_j) and the projections r . (J v_i) must equal v_i^T A v_j and g . v_i."""
    prob, *_ = shooting_problem
    w = prob.weights({c: 1.0 for c in prob.channel_names})
    rng = np.random.default_rng(1)
    z = prob.z0() + 0.02 * rng.standard_normal(prob.size)
    r, ok, A, g, _ = prob.linearize(z, w)
    assert ok
    n, P = prob.size, prob.n_params
    names = [prob.state_entry_name(i) for i in range(n - P)]
    first = [P + i for i, s in enumerate(names) if s.startswith("initial[")]
    seg = [P + i for i, s in enumerate(names) if s.startswith("segment[")]
    logs_with_initial = {names[i - P].split("]")[0] for i in first}
    assert len(logs_with_initial) == 2 and len(seg) >= 10
    cols = list(range(P)) + first + seg[::3]
    V = np.eye(n)[:, cols]
    V = np.concatenate([V, rng.standard_normal((n, 3)) / math.sqrt(n)], axis=1)
    h = 1e-6
    JV = []
    for v in V.T:
        rp, okp, _ = prob.residual(z + h * v, w)
        rm, okm, _ = prob.residual(z - h * v, w)
        assert okp and okm
        JV.append((np.asarray(rp) - np.asarray(rm)) / (2 * h))
    JV = np.stack(JV, axis=1)
    gram_fd = JV.T @ JV
    gram = V.T @ np.asarray(A) @ V
    d = np.sqrt(np.diag(gram_fd))
    np.testing.assert_allclose(gram / np.outer(d, d), gram_fd / np.outer(d, d), atol=2e-6)
    proj_fd = JV.T @ np.asarray(r)
    np.testing.assert_allclose(V.T @ np.asarray(g), proj_fd, rtol=2e-6,
                               atol=2e-6 * np.abs(proj_fd).max())


@pytest.mark.slow
def test_multiple_shooting_recovers_truth_and_closes_the_gaps(shooting_problem, shoot_truth,
                                                              auviking):
    prob, logs, space, settings = shooting_problem
    res = fit(auviking, logs, space.names, settings=settings,
              noise={c: 0.1 for c in prob.channel_names}, reuse=prob, progress=None)
    assert res.converged, res.message
    cmp = truth_comparison(res, shoot_truth)
    for e in res.estimates:
        assert e.value == pytest.approx(cmp[e.name]["truth"], rel=1e-4), e.name
    # Segment starts equal the previous segments' ends: the continuity residuals vanish.
    r = np.asarray(res.problem.linearize(res.z, res.problem.weights(res.noise))[0])
    g = res.problem.groups[0]
    cont = r[g.n_pieces * g.n_rows:] * settings.continuity  # in units of the state scales
    assert g.pair_a.size >= 10 and cont.size == g.pair_a.size * 2
    assert np.max(np.abs(cont)) < 1e-8


# --------------------------------------------------------------------------------------------
# Bench


@pytest.fixture(scope="module")
def bench_log(tmp_path_factory, bench_truth, auviking):
    folder = tmp_path_factory.mktemp("bench")
    cols, meta, order = synthetic.make_bench_log(bench_truth, 0, seed=3, duration=8.0, dt=DT_BENCH,
                                                 step=1.0, tow_period=2.0)
    path = folder / "bench-port.csv"
    write_log(path, cols, meta, order)
    return path


@pytest.fixture(scope="module")
def bench_fit(bench_log, auviking):
    log = read_log(bench_log, auviking)
    return fit(auviking, [log], BENCH_FREE,
               settings=Settings(dt=DT_BENCH, piece=2.0), progress=None)


@pytest.mark.slow
def test_bench_log_recovers_gamma_and_dbeta(bench_fit, bench_truth, bench_log):
    assert "V-U-" in open(bench_log).read()  # the log states its quadrants
    res = bench_fit
    assert res.converged
    cmp = truth_comparison(res, bench_truth)
    for name in ("thrusters.port.gamma", "thrusters.port.dbeta"):
        e = res.estimate(name)
        assert e.identifiable
        assert abs(cmp[name]["relative_error"]) < 0.02
        assert abs(cmp[name]["error_in_std_errors"]) < 3.0


@pytest.mark.slow
def test_bench_from_fifty_percent_off_and_bfgs_agrees(bench_fit, auviking):
    res = bench_fit
    start = {"thrusters.port.gamma": 0.5 * res.estimates[0].value,
             "thrusters.port.dbeta": 1.5 * res.estimates[1].value}
    lm = fit(auviking, res.problem.logs, res.space.names, settings=res.settings, start=start,
             reuse=res.problem, noise=res.noise, noise_rounds=1, progress=None)
    bf = fit(auviking, res.problem.logs, res.space.names, settings=res.settings, start=start,
             reuse=res.problem, noise=res.noise, noise_rounds=1, optimizer="bfgs",
             progress=None)
    assert lm.converged and bf.converged, (lm.message, bf.message)
    for a, b, c in zip(lm.estimates, bf.estimates, res.estimates, strict=True):
        assert a.value == pytest.approx(c.value, rel=1e-6)
        assert b.value == pytest.approx(c.value, rel=1e-5)
        assert b.std_error == pytest.approx(a.std_error, rel=1e-3)


@pytest.mark.slow
def test_dense_jacobian_matches_finite_differences(bench_fit):
    prob = bench_fit.problem
    w = prob.weights(bench_fit.noise)
    z = prob.z0() + np.array([0.1, -0.05])
    r, J, ok = prob.jacobian(z, w)
    assert ok
    h = 1e-6
    for i in range(prob.size):
        e = np.zeros(prob.size)
        e[i] = h
        fd = (
            np.asarray(prob.residual(z + e, w)[0]) - np.asarray(prob.residual(z - e, w)[0])
        ) / (2 * h)
        np.testing.assert_allclose(np.asarray(J[:, i]), fd, atol=1e-6 * np.abs(fd).max())


@pytest.mark.slow
def test_samples_between_steps_are_interpolated_to_fourth_order(tmp_path, bench_truth, auviking):
    """Voltages logged every 10 ms (on the 2 ms RK4 grid), measurements at the 5 ms rows in
    between (2.5 steps from a grid point): at the true parameters the cubic interpolation
    between steps leaves residuals far below the linear one's, and far below the signal."""
    sensors = {"Omega": synthetic.Sensor(200, 0.0), "thrust": synthetic.Sensor(200, 0.0)}
    cols, meta, order = synthetic.make_bench_log(
        bench_truth, 0, duration=2.0, rate=200.0, dt=DT_BENCH, step=0.5, tow_speed=0.0,
        sensors=sensors, gaps=0, noise_scale=0.0)
    on_10ms = np.arange(cols["t"].size) % 2 == 0
    cols["V1"] = np.where(on_10ms, cols["V1"], np.nan)
    cols["U1"] = np.where(on_10ms, cols["U1"], np.nan)
    for c in ("Omega1", "thrust1"):
        cols[c] = np.where(on_10ms, np.nan, cols[c])
    write_log(tmp_path / "b.csv", cols, meta, order)
    log = read_log(tmp_path / "b.csv", auviking)
    space = ParameterSpace(auviking, BENCH_FREE)
    theta = space.theta_of({p: TRUE_VALUES[p] for p in space.names})
    worst = {}
    for interp in ("cubic", "linear"):
        prob = FitProblem(auviking, [log], space,
                          Settings(dt=2e-3, interpolation=interp, piece=1.0))
        g = prob.groups[0]
        assert g.k == 1 and np.sum(g.row_w[g.row_valid] != 0, axis=1).max() == (
            4 if interp == "cubic" else 2)
        r, ok, _ = prob.residual(theta, prob.weights({"Omega1": 1.0, "thrust1": 1.0}))
        assert ok
        worst[interp] = float(np.max(np.abs(np.asarray(r)[g.row_valid.reshape(-1)])))
    omega_range = np.nanmax(np.abs(cols["Omega1"]))
    assert worst["cubic"] < 0.1 * worst["linear"], worst
    assert worst["cubic"] < 1e-4 * omega_range, worst


def test_failed_simulation_gives_no_nan_and_is_reported(bench_fit):
    """A parameter set whose simulation diverges (duct inertia gamma ~ 0 makes the flow
    equation explode) is flagged not-ok, with finite (frozen) residuals."""
    prob = bench_fit.problem
    w = prob.weights(bench_fit.noise)
    z = prob.z0()
    z[0] = math.log(1e-9)  # gamma = 1e-9: stiff far beyond RK4's stability at 1 ms
    r, ok, _ = prob.residual(z, w)
    assert not ok
    assert np.all(np.isfinite(np.asarray(r)))


def test_group_is_a_pytree_of_its_arrays_with_the_layout_static(bench_fit):
    """A group's arrays are its pytree leaves (sizes, flags and the model static); a piece's
    stage inputs are the log's inputs at t0 + i dt and t0 + (i + 1/2) dt."""
    g = bench_fit.problem.groups[0]
    leaves, treedef = jax.tree_util.tree_flatten(g)
    assert leaves and all(isinstance(a, np.ndarray) for a in leaves)
    back = jax.tree_util.tree_unflatten(treedef, leaves)
    assert (back.k, back.L, back.channels, back.model) == (g.k, g.L, g.channels, g.model)
    assert back.row_y is g.row_y and g.n_pieces == g.reset.size > 1
    data = g.data()
    assert isinstance(data, GroupArrays)
    assert all(isinstance(a, jax.Array) for a in jax.tree_util.tree_leaves(data))
    dt = bench_fit.problem.settings.dt
    profile = g.logs[0][1].bench_inputs()
    i = np.arange(g.L + 1)
    p = 1
    np.testing.assert_array_equal(g.u_full[p], profile.at(jnp.asarray(g.piece_t0[p] + i * dt)))
    np.testing.assert_array_equal(
        g.u_half[p], profile.at(jnp.asarray(g.piece_t0[p] + (i[:-1] + 0.5) * dt)))


# --------------------------------------------------------------------------------------------
# Command line


@pytest.mark.slow
def test_fit_cli_writes_report_vehicle_and_figures(tmp_path, bench_log, monkeypatch, bench_truth):
    monkeypatch.setenv("AUVJAX_CACHE_DIR", "")
    truth_path = tmp_path / "truth.toml"
    from auvjax.vehicle import save_vehicle

    save_vehicle(bench_truth, truth_path)
    out, rep, fig = tmp_path / "fitted.toml", tmp_path / "fit.json", tmp_path / "fit.png"
    code = main(["fit", "auviking", str(bench_log), "--free", BENCH_FREE, "--dt", "0.001",
                 "--piece", "2",
                 "--out", str(out), "--report", str(rep), "--plot", str(fig),
                 "--truth", str(truth_path), "--quiet"])
    assert code == 0
    data = json.loads(rep.read_text())
    for key in ("parameters", "channels", "iterations", "converged", "cost", "wall_time_s"):
        assert key in data
    p = data["parameters"]["thrusters.port.gamma"]
    for key in ("value", "initial", "std_error", "identifiable"):
        assert key in p
    assert p["identifiable"] is True and abs(p["relative_error"]) < 0.02
    for c in ("Omega1", "thrust1", "current1"):
        assert set(data["channels"][c]) >= {"nrmse", "fit_percent"}
    assert fig.exists() and (tmp_path / "fit-bench-port.png").exists()
    fitted = load_vehicle(out)
    assert float(fitted.thrusters[0].gamma) == pytest.approx(p["value"])
    assert "fitted" in out.read_text()
    # The fitted vehicle runs in the simulator.
    from auvjax import VoltageProfile

    traj = simulate(fitted, VoltageProfile.piecewise_linear({0: [(0, 0), (0.5, 12)]}, 3), 1.0)
    assert np.all(np.isfinite(np.asarray(traj.x)))


def test_fit_cli_bad_log_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("# mode: free\nt,V1,V2,V3,z\n0,0,0,0,0\n0.1,0,0,0,x1\n")
    code = main(["fit", "auviking", str(bad), "--free", "drag.cd"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.count("\n") == 0 and f"{bad}:4:" in err and "column 'z'" in err


def test_fit_cli_bad_free_path_is_exit_2(tmp_path, bench_log, capsys):
    code = main(["fit", "auviking", str(bench_log), "--free", "drag.cdx"])
    assert code == 2 and "drag.cdx" in capsys.readouterr().err


def test_make_logs_cli_bench(tmp_path, auviking):
    code = main(["make-logs", "--out-dir", str(tmp_path), "--scenarios", "", "--bench", "port",
                 "--bench-duration", "2", "--noise-scale", "0", "--quiet"])
    assert code == 0
    log = read_log(tmp_path / "bench-port.csv", auviking)
    assert log.mode == "bench" and log.thrusters == (0,)
    t = load_vehicle(tmp_path / "truth.toml")
    assert float(t.thrusters[0].gamma) == synthetic.PERTURBATION["thrusters.port.gamma"]
    assert jnp.allclose(t.drag.cd, jnp.asarray([0.95, 1.25, 1.18]))
