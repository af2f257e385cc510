"""The IMEX step (ARK4(3)6L[2]SA, implicit in the thruster states) and ``--dt auto``.

Pinned: the tableau's order conditions; the IMEX rollout agrees with RK4 at 1 ms and stays
stable (and accurate) at steps where RK4 diverges; its gradient matches finite differences and
is finite at rest; the chosen step meets its tolerance against a fine reference on the seed's
cases and on a variant driven near RK4's stability limit; a target no step can meet says so.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import integrate, runs, stepsize
from auvjax import state as st
from auvjax.errors import UserError
from auvjax.fields import set_values
from auvjax.inputs import VoltageProfile
from auvjax.integrate import simulate
from auvjax.rollouts import SimulationError
from auvjax.scenarios import BUILTIN
from auvjax.solvers import ARK436L2SA


def _order_conditions(A, b, c):
    """Residuals of the classical order conditions up to order 4 for one tableau."""
    A, b, c = np.asarray(A), np.asarray(b), np.asarray(c)
    return [
        b.sum() - 1, b @ c - 1 / 2, b @ c**2 - 1 / 3, b @ (A @ c) - 1 / 6,
        b @ c**3 - 1 / 4, b @ (c * (A @ c)) - 1 / 8, b @ (A @ c**2) - 1 / 12,
        b @ (A @ (A @ c)) - 1 / 24,
    ]


ARK_AE, ARK_AI, ARK_B, ARK_C = (ARK436L2SA.a, ARK436L2SA.a_implicit, ARK436L2SA.b,
                                ARK436L2SA.c)


def test_ark_tableau_is_fourth_order_in_each_part_and_coupled():
    for A in (ARK_AE, ARK_AI):
        assert np.allclose(np.asarray(A).sum(1), ARK_C, atol=1e-12)  # row sums = c
        assert np.max(np.abs(_order_conditions(A, ARK_B, ARK_C))) < 1e-10
    # coupling conditions of an additive pair at order 3 and 4: every mix of AE and AI
    b, c = np.asarray(ARK_B), np.asarray(ARK_C)
    for X, Y in itertools.product((np.asarray(ARK_AE), np.asarray(ARK_AI)), repeat=2):
        assert abs(b @ (X @ c) - 1 / 6) < 1e-10
        assert abs(b @ (X @ (Y @ c)) - 1 / 24) < 1e-10
        assert abs(b @ (c * (X @ c)) - 1 / 8) < 1e-10
        assert abs(b @ (X @ c**2) - 1 / 12) < 1e-10
    assert np.allclose(ARK_AI[-1], ARK_B)  # stiffly accurate: the last stage is the step's end


def _pose(traj):
    return np.asarray(traj.x)[:, 6:12]


@pytest.fixture(scope="module")
def surge10(auviking):
    sc = BUILTIN["surge"]
    return sc.profile(auviking), 6.0


@pytest.mark.slow
def test_imex_matches_rk4_at_1ms_and_is_stable_where_rk4_is_not(auviking, surge10):
    prof, T = surge10
    ref = _pose(simulate(auviking, prof, T, 2.5e-4, 0.1))
    rk1 = _pose(simulate(auviking, prof, T, 1e-3, 0.1))
    im1 = _pose(simulate(auviking, prof, T, 1e-3, 0.1, method="imex"))
    assert np.max(np.abs(im1 - rk1)) < 1e-9
    im50 = _pose(simulate(auviking, prof, T, 0.05, 0.1, method="imex"))
    assert np.max(np.abs(im50[:, :3] - ref[:, :3])) < 1e-5  # 50 ms: measured 5e-8 m
    with pytest.raises(SimulationError):  # RK4 at 50 ms: past its stability limit
        simulate(auviking, prof, T, 0.05, 0.1)
    # fourth order: halving the step cuts the error by about 16
    im25 = _pose(simulate(auviking, prof, T, 0.025, 0.1, method="imex"))
    ratio = np.max(np.abs(im50 - ref)) / np.max(np.abs(im25 - ref))
    assert 8 < ratio < 40


@pytest.mark.slow
def test_imex_gradient_matches_finite_differences_and_is_finite_at_rest(auviking):
    dt, N = 0.05, 30

    @jax.jit
    def loss(p, vf, vh):
        v = set_values(auviking, {"drag.cd[0]": p[0], "thrusters.port.gamma": p[1],
                                  "thrusters.vertical.dbeta": p[2]})
        xs, _ = integrate.rollout(v, jnp.zeros(18), vf, vh, dt, 1, method="imex")
        pose = jnp.sum(xs[:, st.POS] ** 2) + jnp.sum(xs[:, st.ANGLES] ** 2)
        return pose + 1e-4 * jnp.sum(xs[:, st.BODY :] ** 2)

    grad, jac = jax.jit(jax.grad(loss)), jax.jit(jax.jacfwd(loss))
    for volts in (0.0, 6.0):
        prof = VoltageProfile(jnp.array([0.0, 0.5, 1.5]),
                              jnp.array([[0, 0, 0], [volts, -volts, volts],
                                         [volts, 0.5 * volts, -volts]], dtype=jnp.float64))
        vf, vh = runs.host_stage_voltages(prof, dt, N, jnp.float64)
        p = jnp.array([0.9, 1.1, 0.9])
        g_rev, g_fwd = grad(p, vf, vh), jac(p, vf, vh)
        assert np.all(np.isfinite(g_rev)) and np.all(np.isfinite(g_fwd))
        fd = np.array([(loss(p.at[i].add(1e-6), vf, vh) - loss(p.at[i].add(-1e-6), vf, vh))
                       / 2e-6 for i in range(3)])
        scale = max(np.max(np.abs(fd)), 1e-12)
        assert np.max(np.abs(np.asarray(g_rev) - fd)) <= 1e-5 * scale + 1e-12
        assert np.max(np.abs(np.asarray(g_fwd) - np.asarray(g_rev))) <= 1e-9 * scale + 1e-12
        if volts == 0.0:
            assert np.all(np.asarray(g_rev) == 0.0)  # at rest nothing moves


def _true_error(vehicle, prof, T, choice, interval):
    ref = _pose(simulate(vehicle, prof, T, 2.5e-4, interval))
    got = _pose(simulate(vehicle, prof, T, choice.dt, interval, method=choice.method))
    return np.max(np.abs(got[:, :3] - ref[:, :3])), np.max(np.abs(got[:, 3:] - ref[:, 3:]))


@pytest.mark.slow
@pytest.mark.parametrize("name,method", [("turn", "imex"), ("surge", "rk4")])
def test_chosen_step_meets_its_tolerance(auviking, name, method):
    sc = BUILTIN[name]
    prof, T, interval = sc.profile(auviking), 5.0, 0.1
    tol = (1e-5, 1e-5)
    ch = stepsize.choose_step(auviking, [prof], T, np.zeros((18, 1)), interval, tol=tol,
                              method=method)
    e_pos, e_ang = _true_error(auviking, prof, T, ch, interval)
    assert e_pos <= tol[0] and e_ang <= tol[1]
    assert ch.tried and ch.tried[-1][0] == ch.dt
    if method == "imex":  # no stability limit: every larger step missed the target
        assert len(ch.tried) > 1  # (0.05 and 0.025 s miss it here)
        assert all(not (ep <= tol[0] and ea <= tol[1]) for d, ep, ea in ch.tried[:-1])
    else:  # the target or RK4's stability margin, not the step's ceiling, binds RK4
        assert ch.dt < stepsize.DT_MAX
    # the estimate is an estimate of that error, not a bound pulled from nowhere
    assert ch.error_pos <= tol[0] and ch.error_ang <= tol[1]
    assert ch.error_pos >= 0.2 * e_pos and ch.error_ang >= 0.2 * e_ang


@pytest.mark.slow
def test_rk4_step_keeps_clear_of_the_stability_limit_near_it(auviking):
    # 24 V doubles the motor speed: the thrusters' fastest eigenvalue grows, RK4's limit drops
    prof = VoltageProfile.piecewise_linear({0: ((0.0, 0.0), (1.0, 24.0)),
                                            1: ((0.0, 0.0), (1.0, 24.0))}, 3)
    T, interval = 4.0, 0.04
    ch = stepsize.choose_step(auviking, [prof], T, np.zeros((18, 1)), interval, method="rk4")
    assert ch.stable_dt is not None and ch.dt * stepsize.RK4_MARGIN <= ch.stable_dt
    assert ch.tried[0][0] * stepsize.RK4_MARGIN > ch.stable_dt  # the first candidate was refused
    simulate(auviking, prof, T, ch.dt, interval)  # runs
    e_pos, e_ang = _true_error(auviking, prof, T, ch, interval)
    assert e_pos <= stepsize.DEFAULT_TOL[0] and e_ang <= stepsize.DEFAULT_TOL[1]
    over = ch.tried[0][0]  # the limit is real: RK4 at the refused candidate diverges
    assert over > 1.3 * ch.stable_dt
    with pytest.raises(SimulationError):
        simulate(auviking, prof, T, over, interval)


@pytest.mark.slow
def test_unreachable_tolerance_says_so(auviking):
    prof = BUILTIN["turn"].profile(auviking)
    with pytest.raises(stepsize.StepError, match="no step down to .* meets the accuracy target"):
        stepsize.choose_step(auviking, [prof], 2.0, np.zeros((18, 1)), 0.1, tol=(1e-15, 1e-15),
                             floor=0.01)


def test_parse_tol():
    assert stepsize.parse_tol(None) == stepsize.DEFAULT_TOL
    assert stepsize.parse_tol("2e-3,5e-4") == (2e-3, 5e-4)
    assert stepsize.parse_tol("2e-3") == (2e-3, 2e-4)
    for bad in ("x", "1,2,3", "-1", "0,1e-4", "nan"):
        with pytest.raises(UserError):
            stepsize.parse_tol(bad)


def test_ladder_divides_the_interval():
    steps = stepsize.ladder(0.1)
    assert steps[0] == pytest.approx(0.05) and steps[-1] >= stepsize.DT_FLOOR
    for h in steps:
        assert abs(0.1 / h - round(0.1 / h)) < 1e-9
    assert stepsize.ladder(0.01)[0] == pytest.approx(0.01)


@pytest.mark.slow
def test_unreachable_tolerance_from_the_cli_exits_2_with_the_reason(tmp_path):
    """``auvjax fit`` with a tolerance no step meets: one line naming the logs and the
    target, exit status 2, nothing written, also while the fit's linearisation is still
    compiling ahead in its thread (a process ending inside that compile must not abort)."""
    import os
    import subprocess
    import sys

    from auvjax.cli import main

    assert main(["make-logs", "--out-dir", str(tmp_path), "--scenarios", "dive", "--quiet"]) == 0
    log = tmp_path / "dive.csv"
    out = subprocess.run([sys.executable, "-m", "auvjax.cli", "fit", "auviking", str(log),
                          "--free", "drag.cd", "--tol", "1e-14", "--out", str(tmp_path / "f.toml")],
                         capture_output=True, text=True,
                         env={**os.environ, "AUVJAX_CACHE_DIR": ""})
    assert out.returncode == 2, out.stderr[-2000:]
    err = out.stderr.strip().splitlines()
    assert err[-1].startswith(f"auvjax fit: error: {log}: no step down to ")
    assert "meets the accuracy target (1e-14 m" in err[-1] and "terminate" not in out.stderr
    assert not (tmp_path / "f.toml").exists()


def test_choose_step_checks_its_runs_before_probing(auviking):
    prof = VoltageProfile.piecewise_linear([[(0, 0)], [(0, 12)], [(0, 0)]], 3)
    two = VoltageProfile.piecewise_linear([[(0, 0)], [(0, 12)]], 2)
    cases = [([two], np.zeros((18, 1)), "profile 0 gives 2 voltages, the vehicle has 3"),
             ([prof], np.zeros(18), r"shape \(18,\), expected \(18, 1\)"),
             ([prof, prof], np.zeros((18, 1)), r"expected \(18, 2\)"),
             ([prof], np.full((18, 1), np.nan), "not finite")]
    for profiles, x0s, words in cases:
        with pytest.raises(UserError, match=words):
            stepsize.choose_step(auviking, profiles, 1.0, x0s, 0.05)
