"""Optimal tank-test inputs (auvjax.design.experiment, ``auvjax plan --tank``).

The optimiser's information is checked against the fit's own (``predict``: logs simulated,
read back and linearised by ``FitProblem``), its gradient in the knots against central
differences, the tank box and the constraint penalty against hand-made paths, and the
optimiser against its own screening (the criterion improves, the path stays in the tank).
"""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import load_vehicle
from auvjax import state as st
from auvjax.cli import main
from auvjax.commands.plan import flag_names
from auvjax.design import experiment as ex
from auvjax.design.plan_errors import PlanInputError
from auvjax.design.planning import predict
from auvjax.errors import UserError
from auvjax.fields import get_value, set_values
from auvjax.optimize import Adam
from auvjax.scenarios import Scenario, load_scenario
from identification.sensors import load_sensors

FREE = "drag.cd,drag.rotational,thrusters.*.gamma,thrusters.*.dbeta"
SUITE = {"x": (2, 0.02), "y": (2, 0.02), "z": (20, 0.005), "phi": (50, 0.003),
         "theta": (50, 0.003), "psi": (50, 0.005), "u": (5, 0.005), "v": (5, 0.005),
         "w": (5, 0.005), "Omega": (20, 1.0)}


@pytest.fixture(scope="module")
def suite_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("suite") / "tank.toml"
    p.write_text("[channels]\n" + "".join(f"{c} = {{ rate = {r}, noise = {n} }}\n"
                                          for c, (r, n) in SUITE.items()))
    return p


def model_for(suite_file):
    """The planner's model of these tests: AUViking, 6 s runs on 2 s knots, FREE, SUITE."""
    veh = load_vehicle("auviking")
    suite = load_sensors(str(suite_file), 3, "free", base_rate=100.0)
    grid = ex.InputGrid(6.0, 2.0, 12.0, 3)
    return ex.ExperimentModel(veh, FREE, suite, grid)


@pytest.fixture(scope="module")
def model(suite_file):
    return model_for(suite_file)


@pytest.fixture(scope="module")
def info(model):
    return jax.jit(lambda v: model.run_information(model.vehicle, model.theta0, v))


def design(model, seed):
    return jnp.asarray(np.random.default_rng(seed).normal(0, 0.8, (model.grid.n_knots - 1, 3)))


def test_information_is_the_fits_own(model, info):
    """Relative standard errors from the optimiser's information equal predict's (the fit's
    linearisation of simulated logs) for every coefficient, infinite ones included."""
    v = model.grid.volts(design(model, 3))
    S, _ = info(v)
    mine = ex.relative_std_errors(S)
    sc = Scenario("r", model.grid.duration, model.grid.breakpoints(v, digits=12))
    pr = predict(model.vehicle, [sc], FREE, model.suite)
    theirs = np.array([e.relative_std_error for e in pr.estimates])
    assert np.array_equal(np.isinf(mine), np.isinf(theirs))
    fin = np.isfinite(theirs)
    assert fin.sum() >= 8
    np.testing.assert_allclose(mine[fin], theirs[fin], rtol=2e-3)


def test_knots_and_interpolation(model):
    g = model.grid
    assert np.allclose(g.times, [0, 2, 4, 6])
    a = design(model, 1)
    v = np.asarray(g.volts(a))
    assert np.all(v[0] == 0) and np.all(np.abs(v) <= g.vmax)
    Wf, Wh = g.interpolation(0.01)
    t = np.arange(601) * 0.01
    for k in range(3):
        np.testing.assert_allclose(Wf @ v[:, k], np.interp(t, g.times, v[:, k]), atol=1e-12)
        np.testing.assert_allclose(Wh @ v[:, k], np.interp(t[:-1] + 0.005, g.times, v[:, k]),
                                   atol=1e-12)


def _free_rocking_frequency(veh, axis, seconds=20.0, dt=0.01):
    """The angular frequency of the simulator's free roll (axis 0) or pitch (1) from 1 deg,
    rotational drag off, from its zero crossings."""
    import dataclasses

    from auvjax import integrate

    veh = dataclasses.replace(veh, drag=dataclasses.replace(
        veh.drag, rotational=jnp.zeros(3)))
    n = int(round(seconds / dt))
    x0 = jnp.zeros(st.size(veh.n_thrusters)).at[st.ANGLES.start + axis].set(np.radians(1.0))
    volts = jnp.zeros((n + 1, veh.n_thrusters))
    xs, _ = integrate.rollout(veh, x0, volts, volts[:-1], jnp.asarray(dt), 1)
    a = np.asarray(xs)[:, st.ANGLES.start + axis]
    t = np.arange(len(a)) * dt
    i = np.nonzero(np.sign(a[1:]) != np.sign(a[:-1]))[0]
    tz = t[i] - a[i] * dt / (a[i + 1] - a[i])  # linear interpolation to the crossing
    return np.pi / np.mean(np.diff(tz))


def test_modal_frequencies_are_the_simulators_free_rocking():
    """The natural frequencies the modal starts use: sqrt(B h / (I + added)) by hand for
    AUViking (h = 2 cm), and the frequencies of the simulator's own free roll and pitch."""
    veh = load_vehicle("auviking")
    w = ex.modal_frequencies(veh)
    np.testing.assert_allclose(w, [np.sqrt(313.92 * 0.02 / (0.58376 + 2.6775)),
                                   np.sqrt(313.92 * 0.02 / (1.00699 + 3.6615))], rtol=1e-12)
    for axis in (0, 1):
        np.testing.assert_allclose(_free_rocking_frequency(veh, axis), w[axis], rtol=2e-3)
    level = set_values(veh, {"body.center_of_buoyancy[2]": 0.0})
    assert ex.modal_frequencies(level).size == 0  # no restoring moment: no modal starts


def _steady_and_sine(t, v, w):
    """Least squares of v (T, n) on 1, sin(w t), cos(w t): (coefficients (3, n), residual)."""
    B = np.stack([np.ones_like(t), np.sin(w * t), np.cos(w * t)], 1)
    c, *_ = np.linalg.lstsq(B, v, rcond=None)
    return c, np.sum((B @ c - v) ** 2)


def test_modal_design_rocks_at_a_natural_frequency():
    """A modal start: a steady part plus one sine per thruster at the same frequency (within
    x 0.8..1.05 of a natural one), |V| <= 0.96 vmax, a small steady part for the vertical
    thruster."""
    veh = load_vehicle("auviking")
    grid = ex.InputGrid(30.0, 0.25, 12.0, 3)
    freqs = ex.modal_frequencies(veh)
    dirs = np.stack([np.asarray(t.direction) for t in veh.thrusters])
    rng = np.random.default_rng(4)
    t = grid.times
    for _ in range(6):
        v = np.asarray(grid.volts(ex._modal_design(rng, grid, freqs, dirs)))[1:]
        assert v.shape == (grid.n_knots - 1, 3)
        assert np.all(np.abs(v) <= 0.96 * grid.vmax + 1e-9)
        # the frequency that a steady part plus a sine fits best (unclipped knots), by a scan
        ok = np.all(np.abs(v) < 0.96 * grid.vmax - 1e-6, axis=1)

        scan = np.linspace(0.5, 2.0, 301)
        w_fit = scan[int(np.argmin([_steady_and_sine(t[1:][ok], v[ok], w)[1] for w in scan]))]
        assert min(abs(w_fit / f - np.clip(w_fit / f, 0.8, 1.05)) for f in freqs) < 0.01
        c, _ = _steady_and_sine(t[1:][ok], v[ok], w_fit)
        assert abs(c[0, 2]) <= 0.125 * grid.vmax + 0.05  # the vertical thruster's steady part


def test_modal_design_with_a_rest_builds_the_rocking_up_then_takes_it_out():
    """With a final rest the same draws as without one (frequency, steady parts, amplitudes,
    phases) until 50% of the free time; from 90% of it the input is the plain one negated
    (sine phase flipped at 50-75%, steady part reversed at 80-90%); the rest's knots are 0."""
    veh = load_vehicle("auviking")
    freqs = ex.modal_frequencies(veh)
    dirs = np.stack([np.asarray(t.direction) for t in veh.thrusters])
    plain = ex.InputGrid(30.0, 0.25, 12.0, 3)
    rest = ex.InputGrid(30.0, 0.25, 12.0, 3, rest=5.0)
    t = plain.times[1:]
    free = rest.duration - rest.rest
    for seed in range(4):
        a_plain = np.asarray(ex._modal_design(np.random.default_rng(seed), plain, freqs, dirs))
        a_rest = np.asarray(ex._modal_design(np.random.default_rng(seed), rest, freqs, dirs))
        before, after = t < 0.5 * free, t >= 0.9 * free
        np.testing.assert_allclose(a_rest[before], a_plain[before], rtol=0, atol=1e-12)
        np.testing.assert_allclose(a_rest[after], -a_plain[after], rtol=0, atol=1e-12)
        middle = ~before & ~after
        assert np.any(np.abs(a_rest[middle] - a_plain[middle]) > 1e-3)  # it does change there
        v = np.asarray(rest.volts(jnp.asarray(a_rest)))
        assert np.all(v[rest.times >= free - 1e-9] == 0.0)
        assert np.any(np.abs(v[1:][t < free]) > 1.0)


SMALL_TANK = dict(text="2x1.2x1.2", margin=0.3)
SETTINGS = dict(runs=2, iterations=12, starts=3, constraint_draws=1, seed=2)


@pytest.mark.slow
def test_the_compiled_planner_gradient_without_loop_folding(tmp_path):
    """The planner's compiled gradient (tests/plan_gradient_checks.py: against central
    differences, with and without the verdict term; and the optimiser on it in a small tank),
    in a fresh process with XLA's loop folding off (``AUVJAX_FOLD_LOOPS=0``). Folding changes
    how XLA:CPU compiles loops, not what they compute; off, this reverse-over-forward program
    compiles in about 46 s instead of 124-270 s (benchmarks/plan_compile.py), the suite's
    largest compile."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    here = Path(__file__).resolve().parent
    env = {**os.environ, "AUVJAX_FOLD_LOOPS": "0"}
    env.pop("XLA_FLAGS", None)
    out = subprocess.run([sys.executable, str(here / "plan_gradient_checks.py"), str(tmp_path)],
                         env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert out.stdout.split() == ["gradient", "ok", "optimizer", "ok"], out.stdout


def test_verdict_excess_on_a_known_covariance():
    """The distance from the fit's verdict, by hand: relative errors 1% and 3.6% (aim 1.8%:
    (1 - 1.8 / 3.6)^2 = 0.25) and correlation 0.95 (aim 0.9: ((0.95 - 0.9) / 0.1)^2 = 0.25); 0
    inside both aims; finite gradient in F."""
    s1, s2, rho = 0.01, 0.036, 0.95
    cov = np.array([[s1 * s1, rho * s1 * s2], [rho * s1 * s2, s2 * s2]])
    F = jnp.asarray(np.linalg.inv(cov))
    assert float(ex.verdict_excess(F, 0.018, 0.9)) == pytest.approx(0.25 + 0.25, rel=1e-6)
    cov_ok = np.array([[s1 * s1, -0.5 * s1 * 0.015], [-0.5 * s1 * 0.015, 0.015 ** 2]])
    assert float(ex.verdict_excess(jnp.asarray(np.linalg.inv(cov_ok)), 0.018, 0.9)) == 0.0
    g = np.asarray(jax.grad(lambda F: ex.verdict_excess(F, 0.018, 0.9))(F))
    assert np.all(np.isfinite(g)) and np.abs(g).max() > 0


def test_criteria_and_relative_errors_on_a_known_information():
    F = jnp.diag(jnp.array([1e4, 1e2, 25.0]))  # relative std errors 1%, 10%, 20%
    np.testing.assert_allclose(ex.relative_std_errors(F), [0.01, 0.1, 0.2], rtol=1e-9)
    assert float(ex.criterion_value(F, "D")) == pytest.approx(-np.log(1e4 * 1e2 * 25), rel=1e-9)
    assert float(ex.criterion_value(F, "A")) == pytest.approx(1e-4 + 1e-2 + 0.04, rel=1e-9)
    w = float(ex.criterion_value(F, "worst"))
    assert 0.2 <= w <= 0.2 * (1 + 0.05 * np.log(3) + 1e-9)
    sing = jnp.diag(jnp.array([1e4, 0.0, 25.0]))
    assert np.isinf(ex.relative_std_errors(sing)[1])


def test_adam_step_grows_to_its_cap_and_halves_on_refusal():
    """A step that lowers the objective lets the next one be 1.2x longer, up to the cap (the
    planner's slow progress at a fixed 0.05 came from never growing); a refused one halves."""
    opt = Adam(jnp.zeros(3), 0.05, 0.4)
    lrs = []
    for _ in range(14):
        a, state = opt.trial(jnp.ones(3))
        opt.accept(a, state)
        lrs.append(opt.lr)
    assert lrs[0] == pytest.approx(0.06) and lrs[-1] == 0.4
    assert all(x <= y for x, y in zip(lrs, lrs[1:], strict=False))
    opt.refuse()
    assert opt.lr == 0.2
    # and forgets its moments: the next trial from the same knots is along -sign(gradient),
    # not 0.9 of the refused direction (which, uphill, would be refused at every step size)
    a0 = opt.a
    a, _ = opt.trial(jnp.array([1.0, -2.0, 0.5]))
    np.testing.assert_allclose(np.asarray(a - a0), [-0.2, 0.2, -0.2], rtol=1e-6)
    assert Adam(jnp.zeros(3), 0.05).lr_max == 0.05  # no cap given: the first step's


def test_tank_box_and_margins():
    tank = ex.parse_tank("20x8x4", "5,4,1", margin=0.5)
    np.testing.assert_allclose(tank.box(), [[-4.5, 14.5], [-3.5, 3.5], [-0.5, 2.5]])
    assert ex.parse_tank("20X8X4").start_point() == (10.0, 4.0, 2.0)
    xs = np.zeros((1, 3, st.size(3)))  # one run: start, then 1 m short of the far wall
    xs[0, 1, st.POS] = [14.0, 0.0, 0.0]
    xs[0, 2, st.POS] = [0.0, 0.0, 2.6]  # 0.4 m off the floor
    assert ex.path_margins(xs, tank)[0] == pytest.approx(0.4)
    for bad, what in [("20x8", "LENGTHxWIDTHxDEPTH"), ("20x-8x4", "width"),
                      ("20xax4", "LENGTHxWIDTHxDEPTH")]:
        with pytest.raises(UserError, match=what):
            ex.parse_tank(bad)
    with pytest.raises(UserError, match="closer than the margin"):
        ex.parse_tank("20x8x4", "0.2,4,2")


def test_depth_range_narrows_the_box_and_is_checked():
    """--depth 1,2.5 from a start at 2 m: the allowed heave is -1..+0.5 m (the range inside
    the margin-less-surface 0.5..3.5 m); the violation counts the range; the range, the start
    outside it and a malformed value are refused by name."""
    tank = ex.parse_tank("20x8x4", margin=0.5, depth="1,2.5")
    np.testing.assert_allclose(tank.box(), [[-9.5, 9.5], [-3.5, 3.5], [-1.0, 0.5]])
    np.testing.assert_allclose(ex.parse_tank("20x8x4", depth="0.2,3.9").box()[2], [-1.5, 1.5])
    xs = np.zeros((2, st.size(3)))
    xs[1, st.POS] = [0.0, 0.0, 0.7]  # 2.7 m deep: 0.2 m below the range
    v = np.asarray(ex.violation(jnp.asarray(xs), jnp.asarray(tank.box()), 0.5))
    assert v.max() == pytest.approx(0.2)
    for depth, what in [("1", "SHALLOWEST,DEEPEST"), ("2,1", "shallowest < deepest"),
                        ("1,5", "<= the tank's depth 4"), ("2.5,3", "start depth 2 m")]:
        with pytest.raises(UserError, match=f"--depth.*{what}"), flag_names():
            ex.parse_tank("20x8x4", depth=depth)
        with pytest.raises(PlanInputError, match=f"^depth_range .*{what}"):  # the field's name
            ex.parse_tank("20x8x4", depth=depth)


def test_report_says_which_runs_keep_the_depth_range():
    from auvjax.design.plan_report import depth_lines

    plan = {"files": ["run1.toml", "run2.toml"], "depth_span_m": [[1.2, 2.4], [0.9, 2.0]]}
    line = depth_lines({"tank": {"depth_range_m": [1.0, 2.5]}}, plan)[-1]
    assert line == ("Depth range 1-2.5 m (`--depth`); the runs' depths at the planning values: "
                    "run1.toml 1.20-2.40 m, run2.toml 0.90-2.00 m; **outside it: run2.toml**.")
    assert depth_lines({"tank": {}}, plan) == []


def test_penalty_acts_from_the_slack_and_violation_counts_the_limits():
    """A path 3 cm inside the far wall's margin and at 29.8 deg of pitch (limit 30): no
    violation of the limits, yet a penalty from 5 cm and 0.5 deg inside them, of the size the
    hand computation gives; outside, both."""
    box = jnp.asarray(ex.parse_tank("20x8x4").box())  # x within [-9.5, 9.5]
    lim = np.radians(30.0)
    xs = np.zeros((2, st.size(3)))
    xs[1, st.POS] = [9.47, 0.0, 0.0]
    xs[1, st.ANGLES.start + 1] = np.radians(29.8)
    p, vmax = ex.constraint_penalty(jnp.asarray(xs), box, lim, 0.01, 0.05, np.radians(0.5))
    assert float(vmax) == 0.0
    tilt = np.radians(0.3) / lim
    assert float(p) == pytest.approx(0.01 * (0.02 ** 2 + tilt ** 2), rel=1e-9)
    assert float(ex.constraint_penalty(jnp.asarray(xs), box, lim, 0.01)[0]) == 0.0
    xs[1, st.POS] = [9.6, 0.0, 0.0]
    p, vmax = ex.constraint_penalty(jnp.asarray(xs), box, lim, 0.01, 0.05, np.radians(0.5))
    assert float(vmax) == pytest.approx(0.1) and float(p) > 0.01 * 0.15 ** 2


def test_rest_knots_are_zero_and_checked():
    """--rest 4 on a 10 s run: the knots from t = 6 s on at 0 V (the voltage ramps down from the
    last free knot at 4 s), the others free; a rest that is not a whole number of knot
    intervals, or leaves no free knot, is refused by name."""
    g = ex.InputGrid(10.0, 2.0, 12.0, 3, rest=4.0)
    g.check()
    assert g.free_knots.tolist() == [False, True, True, False, False, False]
    v = np.asarray(g.volts(jnp.ones((g.n_knots - 1, 3))))
    assert np.all(v[[0, 3, 4, 5]] == 0) and np.all(v[1:3] == pytest.approx(12 * np.tanh(1.0)))
    Wf, _ = g.interpolation(0.01)
    assert np.all((Wf @ v)[600:] == 0.0)  # 0 V from t = 6 s on
    assert ex.InputGrid(10.0, 2.0, 12.0, 3).free_knots.sum() == 5
    for rest in (3.0, 10.0, -2.0, 8.0):  # 8: the knots at 2 s and on all at rest
        with pytest.raises(UserError, match="--rest"), flag_names():
            ex.InputGrid(10.0, 2.0, 12.0, 3, rest=rest).check()
        with pytest.raises(PlanInputError, match="^rest .* whole number of knot_dt "):
            ex.InputGrid(10.0, 2.0, 12.0, 3, rest=rest).check()


def test_end_rest_penalty_on_a_hand_made_end_state():
    """At rest at the end: nothing; 0.045 m/s (inside 0.05, above 0.8 x 0.05): a penalty but no
    violation; 0.1 rad/s of yaw: both, the violation the excess 0.05."""
    xs = np.zeros((3, st.size(3)))
    assert [float(x) for x in ex.end_rest_penalty(jnp.asarray(xs), 0.05)] == [0.0, 0.0]
    xs[-1, 0] = 0.045
    p, v = ex.end_rest_penalty(jnp.asarray(xs), 0.05)
    assert float(p) == pytest.approx(100 * 0.005 ** 2) and float(v) == 0.0
    xs[-1, 5] = -0.1
    p, v = ex.end_rest_penalty(jnp.asarray(xs), 0.05)
    assert float(p) == pytest.approx(100 * (0.005 ** 2 + 0.06 ** 2))
    assert float(v) == pytest.approx(0.05)
    xs[1, 0] = 5.0  # only the last state counts
    assert float(ex.end_rest_penalty(jnp.asarray(xs), 0.05)[1]) == pytest.approx(0.05)


def _screen_gradient(obj, a, F_rest, mu, aim, h=1e-5):
    """DesignObjective.gradient's value and gradient from central differences of the
    screening value (no constraint draws: the screening is then the whole objective)."""
    val, c, vmax, S = obj.screen(a, F_rest, mu, aim=aim)
    g = np.zeros(a.shape)
    for idx in np.ndindex(*a.shape):
        e = np.zeros(a.shape)
        e[idx] = h
        g[idx] = (float(obj.screen(a + e, F_rest, mu, aim=aim)[0])
                  - float(obj.screen(a - e, F_rest, mu, aim=aim)[0])) / (2 * h)
    return (val, (c, 0.0, vmax, S)), jnp.asarray(g)


@pytest.mark.slow
def test_plan_with_a_rest_ends_every_run_at_rest(suite_file):
    """--rest 1 on 4 s runs: a random start ends moving (> 0.05 m/s or rad/s); settled (its
    last free knots corrected by Levenberg-Marquardt on the end state) it ends at rest; after
    three descent iterations (that moved the screened knots) the plan's last second is at 0 V
    and its run at rest at the end (speeds and Euler rates within 0.05 at the planning values)
    and inside the tank."""
    veh = load_vehicle("auviking")
    suite = load_sensors(str(suite_file), 3, "free", base_rate=100.0)
    grid = ex.InputGrid(4.0, 1.0, 12.0, 3, rest=1.0)
    em = ex.ExperimentModel(veh, "thrusters.*.dbeta", suite, grid)
    tank = ex.parse_tank("20x8x4")
    ps = ex.PlanSettings(runs=1, iterations=3, starts=2, constraint_draws=0, spread=0.0,
                         seed=1)
    obj = ex.DesignObjective(em, tank, ps)
    # a random start at 40% of the planner's spread (its full-size ones can leave a 4 s run
    # yawing at 1 rad/s with two free knots to stop it)
    a = 0.4 * ex._random_design(np.random.default_rng(1), (grid.n_knots - 1, 3))
    moving = np.abs(np.asarray(obj.states(a))[0, -1, :6]).max()
    settled = obj.settle(a)
    assert moving > 0.1 and np.abs(np.asarray(obj.states(settled))[0, -1, :6]).max() <= 0.025
    # the descent's steps from central differences of the screening value (the reverse-mode
    # gradient is tested above; its compile is the suite's slowest, and what is tested here is
    # that every trial of the descent is settled, whatever direction it came from)
    lines = []
    obj.gradient = lambda a, F_rest, mu, aim=False: _screen_gradient(obj, a, F_rest, mu, aim)
    res = ex.optimize_inputs(em, tank, ps, progress=lines.append, objective=obj)
    assert len(lines) == 1 + 3
    screened = ex.optimize_inputs(em, tank, dataclasses.replace(ps, iterations=0),
                                  progress=None, objective=obj)
    assert np.abs(res.volts - screened.volts).max() > 1e-3  # the descent moved the knots
    assert np.all(res.volts[:, -2:] == 0.0) and np.any(res.volts[:, 1:-2] != 0.0)
    assert np.all(res.end_rates <= 0.05) and np.all(res.margins > 0.0)
    xs_end = res.paths[:, -1, :6]
    np.testing.assert_allclose(res.end_rates[:, 0], np.abs(xs_end[:, :3]).max(axis=1))
    np.testing.assert_allclose(res.end_rates[:, 1], np.abs(xs_end[:, 3:]).max(axis=1))
    assert np.all(res.end_rates_draws >= res.end_rates)  # the planning values among them


def test_settings_and_grid_are_checked():
    with pytest.raises(UserError, match="criterion"):
        ex.PlanSettings(criterion="E").check()
    with pytest.raises(UserError, match="runs"):
        ex.PlanSettings(runs=0).check()
    with pytest.raises(UserError, match="spread"):
        ex.PlanSettings(spread=1.2).check()
    with pytest.raises(UserError, match="max_learning_rate"):
        ex.PlanSettings(learning_rate=0.5, max_learning_rate=0.4).check()
    with pytest.raises(UserError, match="corr_aim"):
        ex.PlanSettings(corr_aim=1.0).check()
    with pytest.raises(UserError, match="slack"):
        ex.PlanSettings(slack=-0.1).check()
    with pytest.raises(UserError, match="knot-dt"), flag_names():
        ex.InputGrid(30.0, 7.0, 12.0, 3).check()
    with pytest.raises(PlanInputError, match="^knot_dt 7 s does not divide"):
        ex.InputGrid(30.0, 7.0, 12.0, 3).check()
    with pytest.raises(UserError, match="vmax"):
        ex.InputGrid(30.0, 2.5, 0.0, 3).check()


@pytest.mark.slow
def test_plan_command_writes_runs_report_and_figures(suite_file, tmp_path, capsys):
    """``auvjax plan --tank`` (screening only, --iterations 0): the run files load as
    scenarios, the report's predictions are those of the runs written, and the figures exist."""
    out = tmp_path / "plan"
    rc = main(["plan", "auviking", "--free", "drag.cd,thrusters.*.dbeta", "--sensors",
               str(suite_file), "--tank", "20x8x4", "--runs", "2", "--duration", "4",
               "--knot-dt", "2", "--iterations", "0", "--starts", "2", "--out", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "run 2/2: best of 2 starts" in printed
    veh = load_vehicle("auviking")
    runs = [load_scenario(out / f"run{r}.toml", veh) for r in (1, 2)]
    assert all(r.duration == 4.0 and r.initial == {"x": 10.0, "y": 4.0, "z": 2.0}
               for r in runs)
    assert all(not r.dt_given for r in runs)
    rep = json.loads((out / "report.json").read_text())
    suite = load_sensors(str(suite_file), 3, "free", base_rate=100.0)
    pr = predict(veh, runs, "drag.cd,thrusters.*.dbeta", suite)
    corner = predict(set_values(veh, {p: 1.3 * get_value(veh, p) for p in (
        "drag.cd[0]", "drag.cd[1]", "drag.cd[2]", "thrusters.port.dbeta",
        "thrusters.starboard.dbeta", "thrusters.vertical.dbeta")}), runs,
        "drag.cd,thrusters.*.dbeta", suite)
    for e, c in zip(pr.estimates, corner.estimates, strict=True):
        p = rep["plan"]["parameters"][e.name]
        assert p["predicted_relative_std_error"] == pytest.approx(e.relative_std_error, rel=1e-9)
        lo, hi = p["predicted_std_error_range"]  # over the values, x 0.7 and x 1.3
        assert lo <= e.std_error <= hi and lo <= c.std_error <= hi
        assert lo < hi  # 30% on every value moves every standard error
    assert rep["standard"]["runs"] == ["dive", "surge", "turn", "zigzag"]
    assert set(rep["standard"]["parameters"]) == set(rep["plan"]["parameters"])
    assert len(rep["plan"]["tank_margin_m"]) == 2 and min(rep["plan"]["tank_margin_m"]) > 0
    md = (out / "report.md").read_text()
    assert md.count("| drag.cd[") == 3 and "| plan, values x (1 -+ 0.3) |" in md
    for f in ("inputs.png", "paths.png", "errors.png"):
        assert (out / f).stat().st_size > 10_000
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_report_ranges_span_the_planning_values_and_the_corners():
    """Each standard error's range in the report: the least and largest over the prediction
    at the planning values and those at every value x (1 -+ spread)."""
    from types import SimpleNamespace as NS

    from auvjax.design.plan_report import _parameters, _with_range

    def pred(se):
        return NS(estimates=[NS(name=n, value=1.0, std_error=s, relative_std_error=s,
                                identifiable=True, reasons=())
                             for n, s in zip("ab", se, strict=True)], alone=())

    at, lo, hi = pred([0.02, 0.5]), pred([0.01, 0.7]), pred([0.03, 0.4])
    got = _with_range(_parameters(at), at, [lo, hi])
    assert got["a"]["predicted_std_error_range"] == [0.01, 0.03]
    assert got["b"]["predicted_relative_std_error_range"] == [0.4, 0.7]
    assert _with_range(_parameters(at), at, [])["b"]["predicted_std_error_range"] == [0.5, 0.5]


def test_report_says_why_a_coefficient_is_not_reached():
    """not_reached names each unidentifiable coefficient with the fit's verdict, the
    coefficient it is most correlated with, and for rotational drag the attitude reached and
    the thrusters' moment arm: AUViking's thrusters (along x at y = +-0.25 m, along z at the
    CG) have none about the roll and pitch axes, 0.25 m about yaw."""
    from types import SimpleNamespace as NS

    import numpy as np

    from auvjax.design.plan_report import not_reached

    veh = load_vehicle("auviking")
    est = [NS(name="drag.rotational[0]", relative_std_error=0.075, identifiable=False,
              reasons=("relative std error 7.5% > 2%",)),
           NS(name="drag.rotational[1]", relative_std_error=0.05, identifiable=False,
              reasons=("relative std error 5% > 2%",)),
           NS(name="drag.cd[0]", relative_std_error=0.003, identifiable=True, reasons=()),
           NS(name="drag.rotational[2]", relative_std_error=0.03, identifiable=False,
              reasons=("relative std error 3% > 2%",)),
           NS(name="thrusters.vertical.gamma", relative_std_error=0.031, identifiable=False,
              reasons=("relative std error 3.1% > 2%",))]
    corr = np.array([[1.0, 0.2, -0.6, 0.0, 0.0], [0.2, 1.0, 0.1, 0.0, 0.0],
                     [-0.6, 0.1, 1.0, 0.3, 0.0], [0.0, 0.0, 0.3, 1.0, 0.0],
                     [0.0, 0.0, 0.0, 0.0, 1.0]])
    result = NS(attitude=np.array([[1.8, 2.1], [4.8, 5.4]]), times=np.arange(0.0, 31.0, 2.5))
    nr = not_reached(NS(estimates=est, correlation=corr,
                        alone=(0.05, 0.05, 0.003, 0.03, 0.03)), veh, result, 30.0)
    assert [d["name"] for d in nr] == ["drag.rotational[0]", "drag.rotational[1]",
                                       "drag.rotational[2]", "thrusters.vertical.gamma"]
    roll, pitch, yaw, gamma = (d["reason"] for d in nr)
    assert gamma.endswith("on 2.5 s knots the inputs change slowly: finer knots (--knot-dt) "
                          "excite it more")
    assert "knots" not in roll + pitch + yaw
    assert roll.startswith("relative std error 7.5% > 2%; most correlated with drag.cd[0] (-0.60)")
    assert ("with every other coefficient known the runs would give it 5% (the correlations "
            "with the others multiply its error by 1.5, the rest") in roll
    assert "multiply its error by 1," in yaw
    assert "at most 4.8 deg of roll of the 30 deg limit" in roll
    assert "no thruster has a moment arm about the body's roll axis" in roll
    assert "most correlated with drag.rotational[0] (+0.20)" in pitch
    assert "at most 5.4 deg of pitch" in pitch and "moment arm about the body's pitch" in pitch
    assert yaw.startswith("relative std error 3% > 2%; most correlated with drag.cd[0] (+0.30)")
    assert yaw.endswith("the thrusters' largest moment arm about that axis is 0.25 m")
    assert "--rest" not in roll + pitch + yaw
    roll_r, pitch_r, yaw_r, _ = (d["reason"] for d in not_reached(
        NS(estimates=est, correlation=corr, alone=(0.05, 0.05, 0.003, 0.03, 0.03)), veh,
        result, 30.0, rest=2.5))
    for r, axis in ((roll_r, "roll"), (pitch_r, "pitch")):
        assert r.endswith(f"every run must end at rest (--rest 2.5), and {axis} that the "
                          "inputs cannot stop dies out slowly by itself (quadratic damping), "
                          "so the runs can rock little; without --rest they may")
    assert "--rest" not in yaw_r  # the thrusters can stop a yaw


def test_report_says_which_runs_end_at_rest():
    """With --rest, the report's line on the runs' ends: the largest speed and rate of each,
    and the runs over the tolerance named; nothing without --rest."""
    from auvjax.design.plan_report import rest_lines

    plan = {"files": ["run1.toml", "run2.toml"], "end_speed_m_s": [0.01, 0.07],
            "end_rate_rad_s": [0.02, 0.003]}
    line = " ".join(rest_lines({"rest_s": 2.5, "rest_tolerance": 0.05}, plan))
    assert "the last 2.5 s at 0 V" in line and "0.01, 0.07 m/s" in line
    assert "0.02, 0.003 rad/s" in line and "**not at rest at the end of run2.toml**" in line
    plan["end_speed_m_s"][1] = 0.04
    assert rest_lines({"rest_s": 2.5, "rest_tolerance": 0.05}, plan)[-1].endswith(
        "every run ends at rest.")
    plan.update(end_speed_over_draws_m_s=[0.03, 0.2], end_rate_over_draws_rad_s=[0.1, 0.01])
    assert rest_lines({"rest_s": 2.5, "rest_tolerance": 0.05}, plan)[-1].endswith(
        "every run ends at rest. Over the coefficient draws (the inputs are open loop, planned "
        "to stop the vehicle at the planning values): largest |velocity| 0.03, 0.2 m/s, "
        "largest |Euler rate| 0.1, 0.01 rad/s.")
    assert rest_lines({"rest_s": 0.0, "rest_tolerance": 0.05}, plan) == []


def test_plan_command_refuses_bad_input_before_compute(suite_file, tmp_path, capsys):
    base = ["plan", "auviking", "--free", "drag.cd", "--sensors", str(suite_file)]
    cases = [([], "give --tank"), (["--tank", "20x8x4"], "--out DIR is required"),
             (["--tank", "20x8", "--out", str(tmp_path / "p")], "LENGTHxWIDTHxDEPTH"),
             (["--tank", "20x8x4", "--duration", "30", "--knot-dt", "7", "--out",
               str(tmp_path / "p")], "knot-dt"),
             (["--tank", "20x8x4", "--evaluate", "dive"], "give --tank"),
             (["--tank", "20x8x4", "--duration", "30", "--rest", "2", "--out",
               str(tmp_path / "p")], "--rest 2 s: must be a whole number of --knot-dt (1.25 s)"),
             (["--tank", "20x8x4", "--rest", "2.5", "--rest-tolerance", "0", "--out",
               str(tmp_path / "p")], "--rest-tolerance must be > 0"),
             (["--tank", "20x8x4", "--depth", "3,1", "--out", str(tmp_path / "p")],
              "--depth 3,1: need 0 <= shallowest < deepest")]
    for extra, what in cases:
        assert main(base + extra) == 2
        err = capsys.readouterr().err
        assert what in err, (extra, err)
    assert not (tmp_path / "p").exists()
    # an existing --out folder whose run file would overwrite the vehicle file read
    folder = tmp_path / "plan"
    folder.mkdir()
    veh = folder / "run1.toml"
    from auvjax.vehicle_file import builtin_vehicles
    veh.write_bytes(builtin_vehicles()["auviking"].read_bytes())
    before = veh.read_bytes()
    assert main(["plan", str(veh), "--free", "drag.cd", "--sensors", str(suite_file),
                 "--tank", "20x8x4", "--out", str(folder)]) == 2
    assert "is also an input" in capsys.readouterr().err
    assert veh.read_bytes() == before
