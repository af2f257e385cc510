"""Parameter transforms: the maps from an unconstrained variable theta to a physical value.

An optimiser works on theta (any real number); the value it stands for is p(theta), which keeps
its constraint by construction, never by clipping (``jnp.clip`` has zero gradient at its bounds
and stalls a gradient-based search there). One set of maps serves the fit's free parameters
(:mod:`identification.parameters`), the bench fit of a thruster (:mod:`identification.steady`)
and the design variables of :mod:`auvjax.design.gradient`:

========== ======================================= ===========================================
transform  p(theta)                                use
========== ======================================= ===========================================
log        lo + (p0 - lo) exp(theta)               p > lo (lo = 0: positive coefficients);
                                                   theta is a log-ratio
softplus   lo + (p0 - lo) softplus(theta + a)      p > lo, linear far from the bound;
           with a = log(e - 1), softplus(a) = 1
upper      hi - (hi - p0) exp(-theta)              p < hi
bounded    lo + (hi - lo) sigmoid(theta)           lo < p < hi (scaled sigmoid)
linear     p0 + s theta, s = |p0| (or 1 if p0 = 0) signed quantities (positions, CPs, ...)
========== ======================================= ===========================================

p0 is the starting value, so theta = 0 is the start for every transform but ``bounded``, whose
start is :func:`theta_start` (the logit of p0's place between the bounds); theta is
dimensionless and O(1) for all of them. ``value`` is traceable (jit, grad, vmap); the inverse
and the start are host arithmetic on floats.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

__all__ = ["TRANSFORMS", "linear_scale", "theta_start", "transform_value", "transform_inverse",
           "values_and_derivatives"]

TRANSFORMS = ("log", "softplus", "upper", "bounded", "linear")
SOFTPLUS_SHIFT = math.log(math.e - 1.0)  # softplus(a) = 1


def linear_scale(p0: float) -> float:
    """s of the ``linear`` transform: |p0|, or 1 where p0 = 0 (a zero scale would freeze p)."""
    return abs(p0) if p0 != 0.0 else 1.0


def theta_start(transform: str, p0: float, lower=None, upper=None) -> float:
    """theta at the starting value p0: 0, but the logit of (p0 - lo) / (hi - lo) for
    ``bounded``."""
    if transform == "bounded":
        f = (p0 - lower) / (upper - lower)
        return math.log(f / (1.0 - f))
    return 0.0


def transform_value(transform: str, theta, p0, lower=None, upper=None, scale=None):
    """p(theta) (traceable); ``scale`` of ``linear`` defaults to :func:`linear_scale` of p0."""
    lo, hi = lower, upper
    if transform == "log":
        return lo + (p0 - lo) * jnp.exp(theta)
    if transform == "softplus":
        return lo + (p0 - lo) * jax.nn.softplus(theta + SOFTPLUS_SHIFT)
    if transform == "upper":
        return hi - (hi - p0) * jnp.exp(-theta)
    if transform == "bounded":
        return lo + (hi - lo) * jax.nn.sigmoid(theta)
    if transform == "linear":
        return p0 + (linear_scale(p0) if scale is None else scale) * theta
    raise ValueError(f"unknown transform {transform!r} (one of {', '.join(TRANSFORMS)})")


def transform_inverse(transform: str, value: float, p0: float, lower=None, upper=None,
                      scale=None) -> float:
    """The inverse map: theta for a physical value (which must satisfy the constraint)."""
    lo, hi = lower, upper
    if transform == "log":
        return math.log((value - lo) / (p0 - lo))
    if transform == "softplus":
        y = (value - lo) / (p0 - lo)
        return math.log(math.expm1(y)) - SOFTPLUS_SHIFT
    if transform == "upper":
        return -math.log((hi - value) / (hi - p0))
    if transform == "bounded":
        f = (value - lo) / (hi - lo)
        return math.log(f / (1.0 - f))
    return (value - p0) / (linear_scale(p0) if scale is None else scale)


def values_and_derivatives(transform: str, theta, p0, lower=None, upper=None):
    """(p(theta), dp/dtheta), elementwise over arrays theta, p0, lower, upper of one shape:
    the chain rule's factor for an optimiser that works on theta but is handed dJ/dp."""
    theta = jnp.asarray(theta)
    return jax.jvp(lambda t: transform_value(transform, t, p0, lower, upper), (theta,),
                   (jnp.ones_like(theta),))
