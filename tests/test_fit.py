"""Identification fits: recovery of known parameters from synthetic logs (noise-free to 1e-4,
noisy within 3 standard errors, a bench log's gamma and dbeta, from 50% off), identifiability,
multiple shooting closing its gaps, BFGS against Levenberg-Marquardt, and the fit and
make-logs CLI (the objective's Jacobians: tests/test_objective.py).

The logs are short (a few seconds) and the fit's RK4 step is the truth runs' own (5 ms free,
1 ms bench), so a noise-free fit has an exact zero-residual optimum. Compiled problems are
shared through fixtures (``reuse=``; the bench ones in conftest.py) because compiling
dominates the time.
"""

import json
import re

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import BENCH_FREE, perturbed

from auvjax import load_vehicle, simulate
from auvjax.cli import main
from auvjax.fields import get_value
from auvjax.logwriter import write_log
from auvjax.scenarios import Scenario
from identification import Settings, fit, read_log, synthetic, truth_comparison

DT_FREE = 5e-3
FREE = ("drag.cd[0],drag.cd[2],drag.rotational[2],thrusters.port.dbeta,"
        "thrusters.starboard.dbeta,thrusters.vertical.dbeta,drag.rotational[0]")
# What MIXED excites enough to pin down from 4 s of noisy logs (relative standard error under
# the fit's 2%): surge drag, yaw damping (the switch of differential thrust), each thruster's
# duct loss (each at its own voltages). Heave drag (drag.cd[2]) is excited more weakly (the
# vertical thruster's slow descent: about 4% relative error), roll damping (drag.rotational[0])
# barely; both are free too.
IDENTIFIABLE = ("drag.cd[0]", "drag.rotational[2]", "thrusters.port.dbeta",
                "thrusters.starboard.dbeta", "thrusters.vertical.dbeta")
WEAK = ("drag.cd[2]", "drag.rotational[0]")
# A short manoeuvre with all three thrusters and a switch of differential thrust.
MIXED = Scenario("mixed", 4.0, {
    1: ((0.0, 0.0), (0.5, 10.0), (2.0, 10.0), (2.3, 4.0)),
    2: ((0.0, 0.0), (0.5, 5.0), (2.0, 5.0), (2.3, 11.0)),
    3: ((0.0, 0.0), (0.6, 9.0)),
})


@pytest.fixture(scope="module")
def truth(auviking):
    return perturbed(auviking, FREE)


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
    # Every coefficient the design pins down (IDENTIFIABLE) is marked identifiable and within
    # 3 standard errors and 5% of the truth; the weakly excited heave drag is flagged, and still
    # within 3 of its (larger) standard errors.
    assert set(IDENTIFIABLE) | set(WEAK) == set(res.space.names)
    for name in IDENTIFIABLE:
        e = res.estimate(name)
        assert e.identifiable, (e, e.reasons)
        assert abs(cmp[name]["error_in_std_errors"]) < 3.0, (e, cmp[name])
        assert abs(cmp[name]["relative_error"]) < 0.05, (e, cmp[name])
    heave = res.estimate("drag.cd[2]")
    assert not heave.identifiable and heave.relative_std_error > res.rse_threshold
    assert abs(cmp["drag.cd[2]"]["error_in_std_errors"]) < 3.0, cmp["drag.cd[2]"]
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
def test_compile_ahead_builds_the_fits_own_programs(noisy_free, auviking):
    """compile_ahead (``fit --dt auto`` runs it while it probes) makes the layout the fit
    makes: after the fit, it finds the fit's one program (the linearisation) in JAX's cache
    and compiles nothing; at another step it compiles a program of its own."""
    from identification import objective
    from identification.fit import compile_ahead

    res, _ = noisy_free
    logs = [lg for lg in res.problem.logs]
    before = objective._linearize_group_jit._cache_size()
    compile_ahead(auviking, logs, FREE, settings=res.settings).join()
    assert objective._linearize_group_jit._cache_size() == before
    other = Settings(dt=2 * DT_FREE, piece=2.0, free_initial=("body",))
    compile_ahead(auviking, logs, FREE, settings=other).join()
    assert objective._linearize_group_jit._cache_size() == before + 1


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
def test_correlated_residuals_are_said_to_shrink_the_standard_errors(bench_fit, tmp_path,
                                                                     capsys):
    """The bench fit's residuals are the log's white noise: N / N_eff about 1 and no note.
    The same result with N / N_eff = 230 (the order of a real vehicle's model error): the
    report's factor and notes, the fitted file's header and the printed summary say that
    the standard errors are about sqrt(230) = 15x too small."""
    import dataclasses

    from auvjax.commands.fit import print_result
    from identification.report import report_dict, save_fitted_vehicle

    assert 0.8 < bench_fit.residual_correlation < 2.0, bench_fit.residual_correlation
    assert report_dict(bench_fit)["notes"] == list(bench_fit.notes)
    corr = dataclasses.replace(bench_fit, residual_correlation=230.0)
    rep = report_dict(corr)
    assert rep["residual_correlation_factor"] == 230.0
    (note,) = [n for n in rep["notes"] if n.startswith("residuals correlated in time")]
    assert "N/N_eff = 230" in note and "about 15x too small" in note
    save_fitted_vehicle(corr, tmp_path / "f.toml")
    assert f"# note: {note}" in (tmp_path / "f.toml").read_text()
    print_result(corr, None, [], 0.0)
    assert f"note: {note}" in capsys.readouterr().out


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


# --------------------------------------------------------------------------------------------
# Command line


@pytest.mark.slow
def test_fit_cli_writes_report_vehicle_and_figures(tmp_path, bench_log, monkeypatch, bench_truth):
    monkeypatch.setenv("AUVJAX_CACHE_DIR", "")
    truth_path = tmp_path / "truth.toml"
    from auvjax.vehicle_file import save_vehicle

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
    # Its header gives the fit's optimiser and iterations, each fitted key its value and error.
    text = out.read_text()
    assert re.search(rf"fitted by auvjax fit \(\w+, {data['iterations']} iterations, converged\)",
                     text), text[:300]
    noted = [(float(v), float(e)) for v, e in re.findall(r"fitted (\S+) \+- (\S+)", text)]
    for name in BENCH_FREE.split(","):
        q = data["parameters"][name]
        assert any(v == pytest.approx(q["value"], rel=1e-5)
                   and e == pytest.approx(q["std_error"], rel=0.06) for v, e in noted), name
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
