"""The planner's design criteria: scalar measures of the information of a tank-test plan.

F (P, P) is the Fisher information of the free coefficients in the fitted variables (log of
each coefficient: its inverse is the relative covariance), as
:class:`auvjax.design.plan_model.ExperimentModel` computes it. Criteria (minimised):
``D`` (-log det F), ``A`` (trace of the relative covariance), ``worst`` (the largest relative
standard error, as a smooth maximum); :func:`verdict_excess` measures how far F is from the
fit's identifiability verdict. All are traceable and differentiable in F.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from identification.statistics import covariance

__all__ = ["CRITERIA", "criterion_value", "verdict_excess", "relative_std_errors"]

CRITERIA = ("D", "A", "worst")


def _regularised(F):
    """F plus a ridge of 1e-12 of its mean diagonal, so that its inverse exists."""
    P = F.shape[0]
    return F + 1e-12 * jnp.trace(F) / P * jnp.eye(P)


def criterion_value(F, kind: str, temperature: float = 0.05):
    """The design criterion to minimise from the information F (P, P) in log variables:
    D: -log det F; A: trace F^-1 (sum of squared relative standard errors); worst: a smooth
    maximum of the relative standard errors (log-sum-exp with relative ``temperature``)."""
    Fr = _regularised(F)
    if kind == "D":
        return -jnp.linalg.slogdet(Fr)[1]
    cov = jnp.linalg.inv(Fr)
    var = jnp.diagonal(cov)
    if kind == "A":
        return jnp.sum(var)
    rse = jnp.sqrt(jnp.maximum(var, 1e-300))
    top = jax.lax.stop_gradient(jnp.max(rse))
    return top * (1.0 + temperature * jax.nn.logsumexp((rse / top - 1.0) / temperature))


def verdict_excess(F, rse_target: float, corr_target: float):
    """How far the information F (P, P) in log variables is from the fit's identifiability
    verdict, with margins: sum over coefficients of (1 - rse_target / rse)^2 where positive,
    plus over pairs of ((|correlation| - corr_target) / (1 - corr_target))^2 where positive.
    0 when every relative standard error is below ``rse_target`` and every correlation within
    ``corr_target``; at most 1 per coefficient and per pair, and flat far from the targets, so
    that a design far from the verdict is steered by the criterion and the constraints (near
    the target, 1 - target / rse ~ rse / target - 1); smooth (C1) in F."""
    P = F.shape[0]
    cov = jnp.linalg.inv(_regularised(F))
    var = jnp.maximum(jnp.diagonal(cov), 1e-300)
    rse = jnp.sqrt(var)
    corr = cov / jnp.sqrt(var[:, None] * var[None, :])
    off = 1.0 - jnp.eye(P)
    e_rse = jnp.maximum(1.0 - rse_target / rse, 0.0)
    e_corr = jnp.maximum(jnp.abs(corr) - corr_target, 0.0) / (1.0 - corr_target) * off
    return jnp.sum(e_rse * e_rse) + 0.5 * jnp.sum(e_corr * e_corr)


def relative_std_errors(F) -> np.ndarray:
    """sqrt(diag(F^-1)) in log variables: the relative standard errors, with the fit's handling
    of unconstrained directions (:func:`identification.statistics.covariance`: infinite)."""
    return np.sqrt(np.diag(covariance(np.asarray(F))))
