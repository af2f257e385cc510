"""The optimisers (auvjax.optimize, auvjax.bfgs) on small known problems, no simulator:
Levenberg-Marquardt on Rosenbrock and next to a region where the model fails, BFGS through its
adapter on a pytree."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from auvjax.optimize import bfgs, levenberg_marquardt


def _rosenbrock_residual(z):
    z = jnp.asarray(z)
    return jnp.stack([10.0 * (z[1] - z[0] ** 2), 1.0 - z[0]])


def _lin(res):
    jac = jax.jit(jax.jacfwd(res))

    def linearize(z):
        r = res(z)
        J = jac(jnp.asarray(z))
        return r, True, J.T @ J, J.T @ r

    return linearize


def test_lm_solves_rosenbrock():
    out = levenberg_marquardt(lambda z: (_rosenbrock_residual(z), True), _lin(_rosenbrock_residual),
                              np.array([-1.2, 1.0]), progress=None)
    assert out.converged and out.status == 0
    np.testing.assert_allclose(out.x, [1.0, 1.0], atol=1e-8)


def test_lm_rejects_failed_simulations_without_nan():
    """Where the 'simulation' fails (ok False) the step is rejected and damped, never taken."""
    target = 1.9  # the minimum is next to the region z > 2 where the model fails

    def residual(z):
        z = np.asarray(z)
        ok = bool(z[0] < 2.0)
        r = (
            jnp.asarray([z[0] - target, 0.1 * (z[0] - target) ** 2])
            if ok
            else jnp.asarray([jnp.nan, jnp.nan])
        )
        return r, ok

    def linearize(z):
        r, ok = residual(z)
        J = jnp.asarray([[1.0], [0.2 * (z[0] - target)]])
        return r, ok, J.T @ J * 1e-4, J.T @ r  # a poor curvature model: first step overshoots

    out = levenberg_marquardt(residual, linearize, np.array([0.0]), progress=None)
    assert out.converged and np.all(np.isfinite(out.x))
    assert out.x[0] == pytest.approx(target, abs=1e-6)
    assert any(h["rejected"] for h in out.history)


def test_bfgs_adapter_on_a_pytree_and_a_failing_region():
    """BFGS (jax.scipy) through the host-callback adapter: pytree start, +inf where the model
    fails (the line search must shrink the step, not produce NaN)."""
    calls = []

    def vg(z):
        calls.append(z)
        a, b = z
        if a > 3.0:  # fails
            return math.inf, np.zeros(2), False, {}
        cost = 0.5 * ((a - 2.5) ** 2 + 4 * (b + 1.0) ** 2)
        return cost, np.array([a - 2.5, 4 * (b + 1.0)]), True, {"A": np.diag([1.0, 4.0])}

    out = bfgs(vg, {"a": jnp.asarray(0.0), "b": jnp.asarray(0.0)}, progress=None)
    assert out.converged, out.message
    assert float(out.x["a"]) == pytest.approx(2.5, abs=1e-6)
    assert float(out.x["b"]) == pytest.approx(-1.0, abs=1e-6)
    assert all(np.all(np.isfinite(c)) for c in calls)


def test_lm_stall_limit_sees_the_cost_and_the_point():
    """A callable ``stall`` is asked at every accepted point with that point's cost and its x
    (the fit widens the limit by the residuals' correlation there); a limit above any fall
    stops the descent after ``stall_window`` iterations, with the fall in the message."""
    seen = []

    def stall(cost, x):
        seen.append((cost, np.asarray(x).copy()))
        return 1e9

    out = levenberg_marquardt(lambda z: (_rosenbrock_residual(z), True), _lin(_rosenbrock_residual),
                              np.array([-1.2, 1.0]), stall=stall, stall_window=3, gtol=0.0,
                              progress=None)
    assert out.converged and out.iterations == 4 and "over the last 3 iterations" in out.message
    assert len(seen) == 1
    cost, x = seen[0]
    np.testing.assert_array_equal(x, out.x)
    assert cost == out.cost == pytest.approx(0.5 * float(np.sum(
        np.asarray(_rosenbrock_residual(out.x)) ** 2)), rel=1e-12)


def test_host_bfgs_takes_the_iterates_of_jax_scipy():
    """auvjax.bfgs.minimize_bfgs on the host and jax.scipy's BFGS under jit on the same JAX
    cost (Rosenbrock in 4-D): the same iterations, evaluations, status and minimiser."""
    import jax.scipy.optimize

    from auvjax.bfgs import minimize_bfgs

    def f(z):
        return jnp.sum(100.0 * (z[1:] - z[:-1] ** 2) ** 2 + (1.0 - z[:-1]) ** 2)

    x0 = jnp.asarray([-1.2, 1.0, -0.5, 0.8])
    ref = jax.jit(lambda z: jax.scipy.optimize.minimize(f, z, method="BFGS",
                                                        options=dict(maxiter=200)))(x0)
    vg = jax.jit(jax.value_and_grad(f))

    def fun(z):
        v, g = vg(jnp.asarray(z))
        return float(v), np.asarray(g), None

    out = minimize_bfgs(fun, np.asarray(x0), max_iterations=200)
    assert (out.nit, out.nfev, out.status, out.success) == (int(ref.nit), int(ref.nfev),
                                                            int(ref.status), bool(ref.success))
    np.testing.assert_allclose(out.x, np.asarray(ref.x), rtol=0, atol=1e-9)
    np.testing.assert_allclose(out.x, np.ones(4), atol=1e-5)


def test_lm_fixed_damping_projects_and_counts_every_trial():
    """The planner's rule (damping="fixed"): trial points projected into a box, the residual
    tolerance as the only test, every trial step counted against max_evaluations."""
    def residual(z):
        return jnp.asarray([z[0] - 5.0, 2.0 * (z[1] - 1.0)]), True

    def linearize(z):
        r, ok = residual(z)
        J = np.diag([1.0, 2.0])
        return r, ok, J.T @ J, J.T @ np.asarray(r)

    out = levenberg_marquardt(residual, linearize, np.zeros(2), gtol=0.0, xtol=0.0, ftol=0.0,
                              damping="fixed", project=lambda z: np.clip(z, -3.0, 3.0),
                              max_evaluations=12, progress=None)
    assert out.x[0] == 3.0 and out.x[1] == pytest.approx(1.0, abs=1e-6)  # on the box's side
    assert out.evaluations == 1 + 12 and out.status == 1 and "evaluation limit" in out.message
    free = levenberg_marquardt(residual, linearize, np.zeros(2), gtol=0.0, xtol=0.0, ftol=0.0,
                               damping="fixed", rtol=1e-3, progress=None)
    assert free.converged and np.max(np.abs(np.asarray(residual(free.x)[0]))) <= 1e-3
