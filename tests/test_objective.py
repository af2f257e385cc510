"""identification.objective: the fit problem's residuals and Jacobians through the simulator
(forward mode, compressed state directions, blocked normal equations) against central
differences, interpolation between steps, failed simulations, a group's pytree layout.

The compiled problems (a bench fit, multiple shooting over two bench logs) are the session
fixtures of conftest.py that tests/test_fit.py fits with."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import BENCH_FREE, DT_BENCH, TRUE_VALUES

from auvjax.logwriter import write_log
from identification import Settings, read_log, synthetic
from identification.objective import FitProblem
from identification.parameters import ParameterSpace
from identification.pieces import GroupArrays
from identification.settings import FitSetupError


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
    # the host-side stage inputs (numpy) against the profile's own interpolation (jnp)
    np.testing.assert_allclose(g.u_full[p], profile.at(jnp.asarray(g.piece_t0[p] + i * dt)),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        g.u_half[p], profile.at(jnp.asarray(g.piece_t0[p] + (i[:-1] + 0.5) * dt)),
        rtol=0, atol=1e-12)


def test_static_compares_a_vehicle_by_value(auviking):
    """identification.static.Static (how a fit's layout holds its vehicle): equal, with one
    hash, for equal values in other objects; unequal for one changed value or another
    dtype, so JAX's cache compiles anew exactly when the vehicle's constants change."""
    from auvjax.fields import set_values
    from identification.static import Static

    a, b = Static(auviking), Static(set_values(auviking, {"drag.cd[0]": 1.07}))
    assert a == b and hash(a) == hash(b) and a.tree is auviking
    c = Static(set_values(auviking, {"drag.cd[0]": 1.07 + 1e-15}))
    assert a != c
    assert a != Static(auviking.astype(jnp.float32)) and a != auviking


@pytest.mark.slow
def test_workers_split_logs_into_groups_with_the_same_normal_equations(shooting_problem,
                                                                       auviking):
    """settings.workers = 2 puts the two logs in two groups, run in two threads: the same
    free entries in the same order, and the same cost, J^T J and J^T r as the one group
    (to rounding; the residual vector's padding differs); workers = 0 refused by name."""
    import dataclasses

    prob, logs, space, settings = shooting_problem
    two = FitProblem(auviking, logs, space, dataclasses.replace(settings, workers=2))
    two.initialise_segments()
    assert len(prob.groups) == 1 and len(two.groups) == 2
    assert sorted(len(g.logs) for g in two.groups) == [1, 1]
    names = [prob.state_entry_name(i) for i in range(prob.size - prob.n_params)]
    assert [two.state_entry_name(i) for i in range(two.size - two.n_params)] == names
    z = prob.z0() + 0.02 * np.random.default_rng(3).standard_normal(prob.size)
    sigma = {c: 1.0 for c in prob.channel_names}
    r1, ok1, A1, g1, aux1 = prob.linearize(z, prob.weights(sigma))
    r2, ok2, A2, g2, aux2 = two.linearize(z, two.weights(sigma))
    assert ok1 and ok2 and len(aux1) == 1 and len(aux2) == 2
    A1, A2 = np.asarray(A1), np.asarray(A2)
    np.testing.assert_allclose(A2, A1, rtol=1e-9, atol=1e-12 * np.abs(A1).max())
    np.testing.assert_allclose(g2, g1, rtol=1e-9, atol=1e-12 * np.abs(g1).max())
    c1, c2 = float(np.sum(np.square(r1))), float(np.sum(np.square(r2)))
    assert c2 == pytest.approx(c1, rel=1e-12)
    rr, okr, _ = two.residual(z, two.weights(sigma))
    assert okr and float(np.sum(np.square(rr))) == pytest.approx(c1, rel=1e-12)
    with pytest.raises(FitSetupError, match="workers"):
        FitProblem(auviking, logs, space, dataclasses.replace(settings, workers=0))


def test_correlation_factor_counts_independent_samples(tmp_path, bench_truth, auviking):
    """FitProblem.correlation_factor (what the fit's stall test widens the standard errors by)
    on residual vectors laid out as the problem's own, two logs with shooting segments (the
    continuity rows after each group's measurements): white noise counts every sample (factor
    about 1), a constant offset one sample per log and channel (factor N / series), a sine of
    period T sampled every h about T / (pi h) samples per independent one."""
    logs = []
    for i, d in enumerate((1.0, 0.8)):
        cols, meta, order = synthetic.make_bench_log(bench_truth, 0, seed=40 + i, duration=d,
                                                     dt=DT_BENCH, step=0.3, tow_period=0.5)
        write_log(tmp_path / f"b{i}.csv", cols, meta, order)
        logs.append(read_log(tmp_path / f"b{i}.csv", auviking))
    prob = FitProblem(auviking, logs, ParameterSpace(auviking, BENCH_FREE),
                      Settings(dt=DT_BENCH, segment=0.25, free_initial=("thrusters",)))
    (g,) = prob.groups
    assert g.pair_a.size > 0 and len(np.unique(g.piece_log)) == 2
    n_cont = g.pair_end_piece.size * len(g.model.scales)

    def vector(values):  # measurement rows (padding 0), then continuity rows (large: ignored)
        return np.concatenate([np.where(g.row_valid, values, 0.0).reshape(-1),
                               np.full(n_cont, 1e3)])

    rng = np.random.default_rng(5)
    n = int(g.row_valid.sum())
    series = 2 * len(g.channels)
    white = prob.correlation_factor(vector(rng.standard_normal(g.row_valid.shape)))
    assert 0.8 < white < 1.4, white  # 50-sample series: leading positive lags add ~0.2
    const = prob.correlation_factor(vector(np.full(g.row_valid.shape, 0.3)))
    np.testing.assert_allclose(const, n / series, rtol=0.02)
    h = np.median(np.diff(logs[0].samples(g.channels[0])[0]))
    period = 0.1
    sine = prob.correlation_factor(vector(np.sin(2 * np.pi * np.nan_to_num(g.row_t) / period)))
    assert 0.6 * period / (np.pi * h) < sine < 1.5 * period / (np.pi * h), (sine, h)
