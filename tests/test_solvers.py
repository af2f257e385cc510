"""The tableaux and the one step: order conditions checked when a tableau is made, RK4 as the
classic formula, the IMEX step at a stored value of the hand-written step it replaced, looped
and unrolled stages the same method, and the Newton solve's fixed point."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from auvjax import dynamics, integrate
from auvjax import state as st
from auvjax.solvers import (
    ARK436L2SA,
    METHODS,
    RK4,
    Tableau,
    newton_pairs,
    order_residuals,
    rk_step,
)

# The state and step of test_integrate's jit test: motion on every axis, thrusters spinning.
X = st.zeros(3).at[st.VEL].set(jnp.array([0.3, 0.1, -0.05])).at[st.BODY:].set(
    jnp.array([0.5, 100.0, -0.2, -50.0, 0.1, 20.0]))
V0, VH, V1 = jnp.array([1.0, 2.0, 3.0]), jnp.array([1.5, 2.5, 3.5]), jnp.array([2.0, 3.0, 4.0])

# model_step("imex") at X, dt = 0.01, by the hand-written ARK4(3)6L[2]SA step of 2b981c0 (stages
# looped, the thrusters' Newton solve inside auvjax.dynamics).
IMEX_2B981C0 = [
    0.3000089042699889, 0.09991099089763492, -0.0499308630303797, 3.641238088936942e-09,
    0.00017010673262145753, 0.004720239365308839, 0.0030003555020227096, 0.0009995507578760005,
    -0.0004997119321100273, 9.761579279329648e-12, 8.505573572930233e-07, 2.7893966474191552e-05,
    0.5758833636214296, 69.37512658653651, -0.1877139853875035, -9.77477005075833,
    0.11311914392436327, 44.29029404616028,
]


def test_the_methods_meet_their_order_conditions():
    for tab in (RK4, ARK436L2SA):
        for A in (tab.a, tab.a_implicit):
            if A is not None:
                assert max(map(abs, order_residuals(A, tab.b, tab.c, 4))) < 1e-12
    assert METHODS == {"rk4": RK4, "imex": ARK436L2SA}
    assert ARK436L2SA.a_implicit[-1] == ARK436L2SA.b  # stiffly accurate


def test_a_tableau_that_misses_its_order_is_refused_when_made():
    b = list(RK4.b)
    b[1] += 1e-6  # a mistyped weight
    with pytest.raises(ValueError, match="order-4 condition"):
        Tableau("rk4-typo", RK4.c, tuple(b), RK4.a, 4)
    with pytest.raises(ValueError, match="do not sum to c"):
        Tableau("shifted", (0.0, 0.5, 0.6, 1.0), RK4.b, RK4.a, 4)
    with pytest.raises(ValueError, match="on or above the diagonal"):
        Tableau("implicit-in-a", (0.0, 1.0), (0.5, 0.5), ((0.0, 0.0), (0.5, 0.5)), 2)
    Tableau("heun", (0.0, 1.0), (0.5, 0.5), ((0.0, 0.0), (1.0, 0.0)), 2)  # second order: fine
    with pytest.raises(ValueError, match="order-3 condition"):
        Tableau("heun", (0.0, 1.0), (0.5, 0.5), ((0.0, 0.0), (1.0, 0.0)), 3)
    ai = [list(r) for r in ARK436L2SA.a_implicit]
    ai[2][0] += 1e-6
    ai[2][2] -= 1e-6  # rows still sum to c
    with pytest.raises(ValueError, match="a_implicit misses|coupling"):
        Tableau("ark-typo", ARK436L2SA.c, ARK436L2SA.b, ARK436L2SA.a, 4,
                tuple(map(tuple, ai)))


def test_rk4_step_is_the_classic_formula(auviking):
    c = dynamics.coefficients(auviking)
    f = lambda y, u: dynamics.derivative(y, c, u)
    dt = 0.01
    k1 = f(X, V0)
    k2 = f(X + (0.5 * dt) * k1, VH)
    k3 = f(X + (0.5 * dt) * k2, VH)
    k4 = f(X + dt * k3, V1)
    classic = X + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    for loop in (False, True):
        got = jax.jit(lambda x: rk_step(f, x, dt, V0, VH, V1, stage_loop=loop))(X)  # noqa: B023
        np.testing.assert_allclose(got, classic, rtol=1e-14, atol=1e-15)


@pytest.mark.slow
def test_imex_step_equals_the_hand_written_one_it_replaced(auviking):
    c = dynamics.coefficients(auviking)
    for loop in (True, False):
        got = jax.jit(lambda x: integrate.model_step("imex", loop)(x, 0.01, V0, VH, V1, c))(X)  # noqa: B023
        np.testing.assert_allclose(got, IMEX_2B981C0, rtol=1e-14, atol=1e-16)
    # and on a batch (unrolled, the sweeps' form), column by column
    Xb = jnp.stack([X, X.at[0].set(0.5)], -1)
    Vb = [jnp.stack([v, v], -1) for v in (V0, VH, V1)]
    got = integrate.model_step("imex", False)(Xb, 0.01, *Vb, c)
    np.testing.assert_allclose(got[:, 0], IMEX_2B981C0, rtol=1e-14, atol=1e-16)


def test_newton_pairs_reaches_the_implicit_stage_and_hg_zero_returns_base(auviking):
    c = dynamics.coefficients(auviking)
    g = dynamics.thruster_rates(X[: st.BODY], c, V1)
    base, hg = X[st.BODY:], 0.01 * 0.25
    z = newton_pairs(g, base, hg, base, 6)
    np.testing.assert_allclose(z, base + hg * g(z), rtol=1e-13, atol=1e-12)
    assert np.array_equal(newton_pairs(g, base, 0.0, base, 2), base)
    # the implicit part's rates are the model's own for the thrusters
    np.testing.assert_array_equal(g(base), dynamics.derivative(X, c, V1)[st.BODY:])


def test_a_method_and_its_system_must_fit():
    with pytest.raises(ValueError, match="needs implicit part"):
        rk_step(lambda y, u: y, X, 0.01, V0, VH, V1, tableau=ARK436L2SA)
    with pytest.raises(ValueError, match="method must be 'rk4' or 'imex'"):
        integrate.model_step("euler")
