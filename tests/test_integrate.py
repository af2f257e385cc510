"""RK4 integration: convergence order, jit/no-jit, vmap/loop/batch, failures reported with time."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import (
    BUILTIN_SCENARIOS,
    InputError,
    SimulationError,
    VoltageProfile,
    batch_vehicle,
    rollout,
    set_values,
    simulate,
    stage_voltages,
    state,
    state_derivative,
    step,
)

SURGE_PROFILE = VoltageProfile.piecewise_linear({0: [(0, 0), (5, 12)], 1: [(0, 0), (5, 9)]}, 3)


@pytest.mark.slow
def test_rk4_error_falls_16x_when_dt_halves(auviking):
    """Fourth order: a 2 s manoeuvre (smooth inputs, all axes excited) at dt, dt/2 vs dt/16."""
    prof = VoltageProfile.piecewise_linear(
        {0: [(0, 0), (2, 12)], 1: [(0, 0), (2, 6)], 2: [(0, 0), (2, 8)]}, 3)
    x0 = state.zeros(3).at[state.RATES].set(jnp.array([0.3, 0.2, -0.1]))
    end = {}
    for dt in (0.004, 0.002, 0.00025):
        end[dt] = simulate(auviking, prof, 2.0, dt, output_dt=0.5, x0=x0).x[-1]
    e1 = float(jnp.abs(end[0.004] - end[0.00025]).max())
    e2 = float(jnp.abs(end[0.002] - end[0.00025]).max())
    assert 12 < e1 / e2 < 20, (e1, e2)


@pytest.mark.slow
def test_jit_equals_no_jit(auviking):
    x = state.zeros(3).at[state.VEL].set(jnp.array([0.3, 0.1, -0.05])).at[state.BODY:].set(
        jnp.array([0.5, 100.0, -0.2, -50.0, 0.1, 20.0]))
    v0, vh, v1 = jnp.array([1.0, 2.0, 3.0]), jnp.array([1.5, 2.5, 3.5]), jnp.array([2.0, 3.0, 4.0])
    jitted = step(auviking, x, 0.01, v0, vh, v1)
    with jax.disable_jit():
        plain = step(auviking, x, 0.01, v0, vh, v1)
    np.testing.assert_allclose(jitted, plain, rtol=1e-13, atol=1e-13)


@pytest.mark.slow
def test_vmap_of_step_over_states_and_vehicles_equals_a_loop(auviking):
    rng = np.random.default_rng(5)
    X = jnp.asarray(rng.normal(size=(4, 18)) * 0.2)
    gammas = jnp.array([0.6, 0.9, 1.2, 1.5])
    vehicles = batch_vehicle(auviking, {"thrusters.port.gamma": gammas})
    # vmap over the one batched leaf (axis 0 of a (4,) leaf), the rest broadcast
    axes = jax.tree.map(lambda a, b: 0 if a.shape != b.shape else None, vehicles, auviking)
    v = jnp.array([4.0, 2.0, 0.0])
    out = jax.vmap(step, in_axes=(axes, 0, None, None, None, None))(vehicles, X, 0.01, v, v, v)
    for b in range(4):
        one = step(set_values(auviking, {"thrusters.port.gamma": gammas[b]}), X[b], 0.01, v, v, v)
        np.testing.assert_allclose(out[b], one, rtol=1e-13, atol=1e-13)


@pytest.mark.slow
def test_batch_last_rollout_equals_single_runs(auviking):
    heights = jnp.array([-0.05, -0.0254, 0.0])
    bv = batch_vehicle(auviking, {"drag.cp_pos[0][2]": heights})
    vf, vh = stage_voltages(SURGE_PROFILE, 0.01, 300)
    xs, status = jax.jit(lambda v: rollout(v, jnp.zeros((18, 3)), vf, vh, 0.01, 10))(bv)
    assert xs.shape == (31, 18, 3)
    np.testing.assert_array_equal(status.code, 0)
    for b in range(3):
        tr = simulate(set_values(auviking, {"drag.cp_pos[0][2]": heights[b]}), SURGE_PROFILE, 3.0,
                      0.01, 0.1)
        np.testing.assert_allclose(xs[:, :, b], tr.x, rtol=1e-12, atol=1e-12)


@pytest.mark.slow
def test_trajectory_grid_and_voltages(auviking):
    tr = simulate(auviking, SURGE_PROFILE, 1.0, 0.01, 0.05)
    np.testing.assert_allclose(tr.t, np.arange(21) * 0.05, atol=1e-15)
    assert tr.x.shape == (21, 18) and tr.volts.shape == (21, 3)
    np.testing.assert_allclose(tr.volts[:, 0], 12 * tr.t / 5, atol=1e-12)
    np.testing.assert_allclose(tr.volts[:, 1], 9 * tr.t / 5, atol=1e-12)
    np.testing.assert_array_equal(tr.x[0], 0.0)
    full = simulate(auviking, SURGE_PROFILE, 1.0, 0.01)  # every step
    np.testing.assert_allclose(full.x[::5], tr.x, rtol=1e-14, atol=1e-14)


@pytest.mark.slow
def test_float32_follows_float64(auviking):
    prof = BUILTIN_SCENARIOS["surge"].profile(auviking)
    a = simulate(auviking, prof, 10.0, 1e-3, 0.1)
    b = simulate(auviking.astype(jnp.float32), prof, 10.0, 1e-3, 0.1)
    assert b.x.dtype == jnp.float32
    np.testing.assert_allclose(b.x[:, 6], a.x[:, 6], rtol=2e-4, atol=2e-4)


def test_divergence_is_an_error_with_its_time(auviking):
    """A duct with almost no fluid inertia is far too stiff for dt = 10 ms: RK4 blows up.

    The vertical thruster pushes through the CG, so nothing pitches: the state goes non-finite.
    """
    stiff = set_values(auviking, {"thrusters.vertical.gamma": 1e-4})
    dive = VoltageProfile.piecewise_linear({2: [(0, 0), (5, 12)]}, 3)
    with pytest.raises(SimulationError) as info:
        simulate(stiff, dive, 5.0, 0.01, 0.1)
    err = info.value
    assert "non-finite" in str(err) and "t = " in str(err)
    assert 0 < err.time <= 5.0 and err.code == 1


def test_euler_singularity_is_an_error_with_its_time(auviking):
    x0 = state.zeros(3).at[state.RATES].set(jnp.array([0.0, 4.0, 0.0]))  # pitching up fast
    with pytest.raises(SimulationError) as info:
        simulate(auviking, SURGE_PROFILE, 3.0, 0.001, 0.01, x0=x0)
    assert "singularity" in str(info.value)
    # it reached 89 deg at about the time the pitch rate integrates to it
    assert 0.3 < info.value.time < 1.5 and info.value.code == 2


@pytest.mark.parametrize(
    "kwargs, words",
    [(dict(duration=1.0, dt=0.003), "whole multiple"),
     (dict(duration=1.0, dt=0.01, output_dt=0.015), "whole multiple"),
     (dict(duration=-1.0, dt=0.01), "positive"), (dict(duration=1.0, dt=0.0), "positive")],
)
def test_bad_time_grid(auviking, kwargs, words):
    with pytest.raises(InputError, match=words):
        simulate(auviking, SURGE_PROFILE, **kwargs)


def test_bad_inputs(auviking):
    two = VoltageProfile.piecewise_linear({0: [(0, 1)]}, 2)
    with pytest.raises(InputError, match="2 voltages, vehicle has 3"):
        simulate(auviking, two, 1.0, 0.01)
    with pytest.raises(InputError, match="strictly increasing"):
        VoltageProfile.piecewise_linear({0: [(0, 1), (0, 2)]}, 3)
    with pytest.raises(InputError, match="no such thruster"):
        VoltageProfile.piecewise_linear({3: [(0, 1)]}, 3)
    with pytest.raises(InputError, match="initial state"):
        simulate(auviking, SURGE_PROFILE, 1.0, 0.01, x0=jnp.zeros(12))
    with pytest.raises(InputError, match="not finite"):
        simulate(auviking, SURGE_PROFILE, 1.0, 0.01, x0=state.zeros(3).at[0].set(math.nan))


@pytest.mark.slow
def test_gradient_through_rollout_matches_finite_differences(auviking):
    """d(depth and pitch over 3 s)/d(cd, cp height, gamma, dbeta) in float64, reverse mode
    (checkpointed step) and forward mode, against central differences."""
    vf, vh = stage_voltages(SURGE_PROFILE, 0.01, 300)
    paths = ["drag.cd[0]", "drag.cp_pos[0][2]", "thrusters.port.gamma", "thrusters.port.dbeta"]

    def loss(p, checkpoint=True):
        veh = set_values(auviking, dict(zip(paths, p, strict=True)))
        xs, _ = rollout(veh, state.zeros(3), vf, vh, 0.01, 10, checkpoint=checkpoint)
        return jnp.sum(xs[:, 8] ** 2) + 10 * jnp.sum(xs[:, 10] ** 2) + jnp.sum(xs[:, 6])

    p0 = jnp.array([1.07, -0.0254, 1.0, 1.0])
    g = jax.jit(jax.grad(loss))(p0)
    gf = jax.jit(jax.jacfwd(loss))(p0)
    go = jax.jit(jax.grad(lambda p: loss(p, "output")))(p0)
    np.testing.assert_allclose(gf, g, rtol=1e-10)
    np.testing.assert_allclose(go, g, rtol=1e-12)
    f = jax.jit(loss)
    h = 1e-6
    fd = [(f(p0.at[i].add(h)) - f(p0.at[i].add(-h))) / (2 * h) for i in range(4)]
    np.testing.assert_allclose(g, fd, rtol=1e-6)
    # from rest too: the propellers start at Omega = 0 where plain atan2 would NaN the gradient
    assert np.all(np.isfinite(g))


@pytest.mark.slow
def test_stage_loop_equals_unrolled_rk4(auviking):
    """fixed_step_rollout with RK4's stages as a loop is the same method as the unrolled
    step, for the vehicle model and the bench model, failures included."""
    from auvjax.stand import BenchInputs, bench_rollout

    prof = VoltageProfile.piecewise_linear(
        {0: [(0, 8), (0.5, 8), (0.6, 4)], 1: [(0, 4), (0.5, 4), (0.6, 8)], 2: [(0, 0), (0.3, 6)]},
        3,
    )
    vf, vh = stage_voltages(prof, 5e-3, 400)
    x0 = jnp.zeros(18).at[state.VEL.start].set(0.2)
    ref, s_ref = rollout(auviking, x0, vf, vh, 5e-3, 4, stage_loop=False)
    got, s_got = rollout(auviking, x0, vf, vh, 5e-3, 4, stage_loop=True)
    assert got.shape == ref.shape == (101, 18)
    np.testing.assert_allclose(np.asarray(got), np.asarray(ref), rtol=1e-12, atol=1e-12)
    assert int(s_got.code) == int(s_ref.code) == 0

    inp = BenchInputs.sampled([0.0, 0.1, 1.0], [[0.0], [12.0], [-12.0]], [[0.0], [0.5], [-0.5]])
    uf, uh = stage_voltages(inp, 1e-3, 1000)
    ref, _ = bench_rollout(auviking, (0,), jnp.zeros(2), uf, uh, 1e-3, 10, stage_loop=False)
    got, _ = bench_rollout(auviking, (0,), jnp.zeros(2), uf, uh, 1e-3, 10, stage_loop=True)
    np.testing.assert_allclose(np.asarray(got), np.asarray(ref), rtol=1e-12, atol=1e-10)
    # a diverging run is frozen at its last finite state and reports the step either way
    stiff = set_values(auviking, {"thrusters.port.gamma": 1e-9})
    bad, s_bad = bench_rollout(stiff, (0,), jnp.zeros(2), uf, uh, 1e-3, 10, stage_loop=True)
    _, s_ref = bench_rollout(stiff, (0,), jnp.zeros(2), uf, uh, 1e-3, 10, stage_loop=False)
    assert int(s_bad.code) == int(s_ref.code) == 1 and int(s_bad.step) == int(s_ref.step) > 0
    assert np.all(np.isfinite(np.asarray(bad)))


def test_host_stage_voltages_equal_the_traced_ones():
    """simulate's host-side interpolation gives stage_voltages' values: between breakpoints,
    on them, and held past the last one; and an empty (n, 0) profile stays empty."""
    from auvjax.runs import host_stage_voltages

    prof = VoltageProfile.piecewise_linear({0: [(0, 0), (0.013, 12), (0.4, -3)],
                                            2: [(0.1, 5)]}, 3)
    for got, want in zip(host_stage_voltages(prof, 1e-3, 700, jnp.float64),
                         stage_voltages(prof, 1e-3, 700), strict=True):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    empty = VoltageProfile(jnp.asarray([0.0, 1.0]), jnp.zeros((2, 0)))
    vf, vh = host_stage_voltages(empty, 1e-3, 10, jnp.float64)
    assert vf.shape == (11, 0) and vh.shape == (10, 0)
    # a later start (a fit's pieces) and the stand's inputs, whose columns are [V..., U...]
    from auvjax.stand import BenchInputs

    bench = BenchInputs.sampled([0.0, 0.2, 0.5], [[0.0, 1.0], [6.0, 2.0], [-2.0, 0.0]],
                                [[0.0, 0.1], [0.3, 0.2], [0.0, 0.0]])
    for inputs in (prof, bench):
        got = host_stage_voltages(inputs, 2e-3, 100, jnp.float64, t0=0.137)
        want = stage_voltages(inputs, 2e-3, 100, 0.137)
        for g, w in zip(got, want, strict=True):
            assert g.shape == w.shape
            np.testing.assert_allclose(g, w, rtol=0, atol=1e-12)
    assert float(got[0][0, 3]) == pytest.approx(0.1 + (0.2 - 0.1) * 0.137 / 0.2)  # U_2 at t0


def test_prepared_run_of_a_scenario(auviking):
    """prepare_scenario: the stage inputs (V1's ramp at the step starts and middles),
    initial state and output times of a scenario; a bad method refused."""
    from auvjax.runs import prepare_run, prepare_scenario
    from auvjax.scenarios import Scenario

    sc = Scenario("ramp", 0.5, {1: ((0.0, 0.0), (0.13, 12.0))}, initial={"psi": 0.2})
    run = prepare_scenario(auviking, sc)
    assert (run.k, run.n_out, run.n_steps) == (10, 50, 500)
    assert run.v_full.shape == (501, 3) and run.v_half.shape == (500, 3)
    assert run.volts_out.shape == (51, 3) and float(run.t_out[-1]) == pytest.approx(0.5)
    assert float(run.x0[state.ANGLES][2]) == 0.2
    t = np.arange(501) * 1e-3
    np.testing.assert_allclose(run.v_full[:, 0], np.minimum(t / 0.13, 1.0) * 12.0, atol=1e-12)
    np.testing.assert_allclose(run.v_half[:, 0], np.minimum((t[:-1] + 5e-4) / 0.13, 1.0) * 12.0,
                               atol=1e-12)
    assert not np.any(np.asarray(run.v_full[:, [1, 2]]))
    with pytest.raises(InputError, match="method"):
        prepare_run(auviking, sc.profile(auviking), 0.5, 1e-3, 0.01, method="euler")


def test_one_status_decoding():
    """The words of a failed run, and the error that carries its time."""
    from auvjax.rollouts import NON_FINITE, OK, SINGULAR, Status, raise_for_status, status_message

    assert status_message(OK) == ""
    assert status_message(NON_FINITE) == "state became non-finite (or diverged past 1e12)"
    assert status_message(SINGULAR, 60.0) == (
        "pitch reached the Euler-angle singularity (|theta| >= 60 deg)")
    raise_for_status(Status(jnp.asarray(OK), jnp.asarray(-1)), 0.01)
    with pytest.raises(SimulationError, match=r"^bench run stopped: state became non-finite "
                       r"\(or diverged past 1e12\) at "
                       r"t = 0\.07 s$") as err:
        raise_for_status(Status(jnp.asarray(NON_FINITE), jnp.asarray(7)), 0.01, what="bench run")
    assert err.value.time == pytest.approx(0.07) and err.value.code == NON_FINITE


def test_api_inputs_the_python_probe_got_past(auviking):
    """A wrong voltage count was taken silently by step and state_derivative (JAX clamps the
    index: a missing thruster ran on the last voltage); numpy/JAX scalar times were refused
    as "not a positive number"; a batched vehicle and unequal stage inputs failed deep in JAX."""
    from auvjax import integrate as ig
    from auvjax.fields import batch_vehicle
    from auvjax.timegrid import time_grid

    x, v2 = jnp.zeros(18), jnp.array([0.0, 12.0])
    with pytest.raises(ValueError, match=r"voltages have shape \(2,\), expected \(3, ...\)"):
        ig.step(auviking, x, 1e-3, v2, v2, v2)
    with pytest.raises(ValueError, match="one per thruster"):
        state_derivative(x, auviking, v2)
    assert time_grid(np.float32(1.0), jnp.asarray(1e-3)) == (1, 1000)
    for bad in (True, "1", np.ones(2), -1.0):
        with pytest.raises(InputError, match="duration must be a positive number of seconds"):
            time_grid(bad, 1e-3)
    prof = VoltageProfile.piecewise_linear([[(0, 0)], [(0, 12)], [(0, 0)]], 3)
    batched = batch_vehicle(auviking, {"drag.cd[0]": np.array([1.0, 1.1])})
    with pytest.raises(InputError, match=r"unbatched vehicle \(drag.cd has batch axes\)"):
        ig.simulate(batched, prof, 0.01, 1e-3)
    vf, vh = stage_voltages(prof, 1e-3, 10)
    with pytest.raises(ValueError, match=r"expected \(N \+ 1, ...\) and \(N, ...\)"):
        ig.rollout(auviking, x, vf[:-2], vh, 1e-3, 10)


def test_held_inputs_reach_rk4_as_window_means_with_each_steps_exact_impulse():
    """host_stage_means: for a command that jumps between steps, the start, middle and end
    inputs weighted 1/6, 4/6, 1/6 give each step the profile's own integral; for a profile
    linear across the windows they are its point values (host_stage_voltages')."""
    from auvjax.inputs import VoltageProfile
    from auvjax.runs import host_stage_means, host_stage_voltages

    jump = VoltageProfile.sampled([0.0, 0.337 - 1e-9, 0.337, 0.61 - 1e-9, 0.61, 2.0],
                                  [[0.0], [0.0], [1.0], [1.0], [-2.0], [-2.0]])
    dt, n = 0.1, 12
    vf, vh = (np.asarray(a)[:, 0] for a in host_stage_means(jump, dt, n, np.float64))
    impulse = dt * (vf[:-1] / 6 + 4 * vh / 6 + vf[1:] / 6)

    def integral(a, b):  # of 0 before 0.337 s, 1 until 0.61 s, -2 after (the 1 ns edges aside)
        return (max(0.0, min(b, 0.61) - max(a, 0.337)) - 2.0 * max(0.0, b - max(a, 0.61)))

    exact = np.array([integral(i * dt, (i + 1) * dt) for i in range(n)])
    assert abs(impulse.sum() - exact.sum()) < 1e-8  # the windows tile time
    # a step the switch is inside of, or next to, gets (nearly) its own exact impulse
    np.testing.assert_allclose(impulse[[0, 1, 2, 8, 9]], exact[[0, 1, 2, 8, 9]], atol=1e-8)
    assert abs(impulse[3] - exact[3]) < 0.01 and abs(impulse[6] - exact[6]) < 0.04
    ramp = VoltageProfile.sampled([0.0, 2.0], [[0.0], [4.0]])
    a = host_stage_means(ramp, dt, n, np.float64)
    b = host_stage_voltages(ramp, dt, n, np.float64)
    np.testing.assert_allclose(np.asarray(a[1]), np.asarray(b[1]), atol=1e-14)
    np.testing.assert_allclose(np.asarray(a[0])[1:], np.asarray(b[0])[1:], atol=1e-14)
