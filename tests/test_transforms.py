"""The parameter transforms (auvjax.transforms): each map's start, inverse and derivative, and
the linear map's guard at p0 = 0."""

import jax
import numpy as np
import pytest

from auvjax.transforms import (
    TRANSFORMS,
    theta_start,
    transform_inverse,
    transform_value,
    values_and_derivatives,
)

CASES = {"log": (2.0, 0.5, None), "softplus": (2.0, 0.5, None), "upper": (2.0, None, 3.0),
         "bounded": (2.0, 0.5, 3.0), "linear": (-2.0, None, None)}


@pytest.mark.parametrize("name", TRANSFORMS)
def test_start_inverse_and_derivative(name):
    p0, lo, hi = CASES[name]
    t0 = theta_start(name, p0, lo, hi)
    assert float(transform_value(name, t0, p0, lo, hi)) == pytest.approx(p0, rel=1e-14)
    for theta in (-1.3, 0.4, 2.0):
        p = float(transform_value(name, theta, p0, lo, hi))
        assert transform_inverse(name, p, p0, lo, hi) == pytest.approx(theta, rel=1e-10)
        dp = float(jax.grad(lambda t: transform_value(name, t, p0, lo, hi))(theta))
        v, d = values_and_derivatives(name, np.asarray([theta]), p0, lo, hi)
        assert float(v[0]) == pytest.approx(p, rel=1e-14) and float(d[0]) == pytest.approx(dp)
        if lo is not None:
            assert p > lo
        if hi is not None:
            assert p < hi


def test_linear_at_zero_moves_by_one_per_unit():
    """A signed value starting at 0 moves (scale 1): a scale |p0| = 0 would freeze it."""
    assert float(transform_value("linear", 0.25, 0.0)) == 0.25
    assert transform_inverse("linear", 0.25, 0.0) == 0.25
    assert float(transform_value("linear", 0.25, -4.0)) == -3.0  # scale |p0|
