"""The optimisers, behind one small interface: Levenberg-Marquardt, BFGS and Adam.

The fit (:mod:`identification`), the bench fit of a thruster, the design by gradient
(:mod:`auvjax.design.gradient`) and the tank-test planner (:mod:`auvjax.design.experiment`)
all minimise through this module; where a cost minimised is 1/2 |r(z)|^2 the result is an
:class:`OptimizeResult` (a NamedTuple with a status), whatever the method:

- :func:`levenberg_marquardt` is Gauss-Newton with Marquardt damping (Nielsen's update of the
  damping, Madsen, Nielsen & Tingleff 2004, Alg. 3.16), a host loop on the normal equations
  (J^T J + mu D) h = -J^T r, D = diag(J^T J). A step whose simulation fails, or that does not
  lower the cost, is rejected and the damping raised, so no NaN ever enters the iterate.
  Progress is reported per iteration.
- :func:`minimize_bfgs` (:mod:`auvjax.bfgs`) is the BFGS of ``jax.scipy.optimize.minimize``
  run on the host, for costs evaluated on the host (a compiled simulation called once per
  evaluation); :func:`bfgs` is the fit's adapter around it (preconditioning, normalised cost,
  failed simulations, the scaled-gradient test, progress per evaluation).
- :class:`Adam` is Adam with a step that must lower the objective (accept or refuse).

Convergence (LM and :func:`bfgs`): the scaled gradient max_j |J_j^T r| / (|J_j| |r|) (MINPACK's
gtol test, independent of parameter units) below ``gtol``, or a step below ``xtol`` (relative),
or a relative cost decrease below ``ftol``. At a noise-weighted optimum with M residuals, a
scaled gradient of 1e-6 leaves each value about 1e-6 sqrt(M) of its standard error from the
exact minimum (well-conditioned case): 2e-4 standard errors for M = 5e4.

Progress is a ``Callable[[str], None] | None``: one line of text per iteration or evaluation,
silent when None.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from auvjax.bfgs import BFGS_STATUS, minimize_bfgs

__all__ = [
    "OptimizeResult",
    "Adam",
    "bfgs",
    "levenberg_marquardt",
    "scaled_gradient",
    "BFGS_STATUS",
]

Progress = Callable[[str], None] | None


class OptimizeResult(NamedTuple):
    """Outcome of a minimisation.

    Attributes:
        x: the minimiser (same pytree structure as the start).
        cost: 1/2 |r|^2 at x.
        gradient_norm: max |J^T r| at x.
        scaled_gradient: max_j |J_j^T r| / (|J_j| |r|) at x.
        iterations: optimiser iterations.
        evaluations: residual (or cost) evaluations.
        jacobians: Jacobian (or gradient) evaluations.
        converged: whether a convergence test was met.
        status: 0 converged; 1 iteration limit; 2 could not make progress (line search or
            damping gave up); 3 the starting point itself fails to simulate.
        message: the same in words.
        history: one dict per iteration (LM) or evaluation (BFGS).
        wall_time_s: seconds spent.
    """

    x: object
    cost: float
    gradient_norm: float
    scaled_gradient: float
    iterations: int
    evaluations: int
    jacobians: int
    converged: bool
    status: int
    message: str
    history: tuple
    wall_time_s: float


def scaled_gradient(A, g, cost) -> float:
    """MINPACK's gradient test: max_j |g_j| / (sqrt(A_jj) |r|), with A = J^T J, g = J^T r."""
    A = np.asarray(A)
    g = np.asarray(g)
    rnorm = math.sqrt(max(2.0 * float(cost), 0.0))
    col = np.sqrt(np.maximum(np.diag(A), 0.0))
    ok = col > 0
    if rnorm == 0.0 or not ok.any():
        return 0.0
    return float(np.max(np.abs(g[ok]) / (col[ok] * rnorm)))


@jax.jit
def _damped_step(A, g, mu, d):
    """Solve (A + mu D) h = -g, D = diag(d) floored (Marquardt's scaling); also the
    predicted decrease L(0) - L(h) = 1/2 h^T (mu D h - g)."""
    d = jnp.maximum(d, 1e-12 * jnp.maximum(jnp.max(d), 1e-300))
    M = A + mu * jnp.diag(d)
    h = jnp.linalg.solve(M, -g)
    predicted = 0.5 * jnp.dot(h, mu * d * h - g)
    return h, predicted


class _Trial(NamedTuple):
    """The outcome of one iteration's damped steps (:func:`_damped_trial`)."""

    x: np.ndarray | None  # the accepted point; None when the loop ended the fit instead
    cost: float  # its cost
    step: float  # |h| of the last step tried
    rejected: int  # steps rejected before it
    evaluations: int  # residual evaluations spent
    mu: float  # the damping after the trial
    nu: float  # its growth factor after the trial
    stop: tuple | None  # (status, message) when no step was accepted


class _Rule(NamedTuple):
    """How :func:`_damped_trial` damps and steps (:func:`levenberg_marquardt`'s options)."""

    damping: str  # "nielsen" or "fixed"
    project: Callable | None  # maps a trial point into the feasible set
    budget: float  # residual evaluations left


def _step(A, g, mu, d_scale, damping: str):
    """(h, predicted decrease) of the damped normal equations: Nielsen's damping solves them
    compiled, with D floored (:func:`_damped_step`); the fixed rule on the host, unfloored."""
    if damping == "fixed":
        return np.linalg.solve(A + mu * np.diag(d_scale), -g), math.nan
    h, predicted = _damped_step(jnp.asarray(A), jnp.asarray(g), mu, jnp.asarray(d_scale))
    return np.asarray(h), float(predicted)


def _damped_trial(residual, x, A, g, cost, mu, nu, d_scale, xtol, rule: _Rule) -> _Trial:
    """Steps of growing damping from x until one lowers the cost (Nielsen's update: on success
    mu shrinks by max(1/3, 1 - (2 rho - 1)^3) and nu resets to 2; on failure, a failed
    simulation included, mu grows by nu and nu doubles; the fixed rule: mu / 3 on success,
    x 4 on failure), a step below ``xtol`` (converged), damping beyond 1e16 / 30 rejections
    (no progress), or no evaluations left (the limit). Each trial point is ``rule.project``ed
    first, where given."""
    rejected = evaluations = 0
    hnorm = 0.0
    fixed = rule.damping == "fixed"
    while True:
        if evaluations >= rule.budget:
            return _Trial(None, cost, hnorm, rejected, evaluations, mu, nu,
                          (1, "evaluation limit reached"))
        h, predicted = _step(A, g, mu, d_scale, rule.damping)
        hnorm = float(np.linalg.norm(h))
        if hnorm <= xtol * (float(np.linalg.norm(x)) + xtol):
            return _Trial(None, cost, hnorm, rejected, evaluations, mu, nu,
                          (0, f"converged: step {hnorm:.2e} below xtol"))
        x_new = x + h if rule.project is None else rule.project(x + h)
        r_new, ok_new = residual(x_new)
        evaluations += 1
        cost_new = 0.5 * float(jnp.sum(r_new * r_new)) if ok_new else math.inf
        rho = (cost - cost_new) / predicted if predicted > 0 and ok_new else -1.0
        if ok_new and math.isfinite(cost_new) and (cost_new < cost if fixed else rho > 0):
            mu = mu / 3.0 if fixed else mu * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            return _Trial(x_new, cost_new, hnorm, rejected, evaluations, mu, 2.0, None)
        rejected += 1
        mu, nu = (mu * 4.0, nu) if fixed else (mu * nu, nu * 2.0)
        if mu > 1e16 or rejected > 30:
            return _Trial(None, cost, hnorm, rejected, evaluations, mu, nu,
                          (2, "damping grew without a cost decrease (no progress)"))


def _scaling(damping: str, A, d_prev=None):
    """The damping's D = diag(d): Nielsen's the largest (J^T J)_jj seen so far (MINPACK), the
    fixed rule's diag(J^T J) here plus 1e-12 of its trace."""
    if damping == "fixed":
        return np.diag(A) + 1e-12 * np.trace(A)
    return np.diag(A).copy() if d_prev is None else np.maximum(d_prev, np.diag(A))


def _lm_converged(sg, decrease, cost, hnorm, x, history, *, gtol, ftol, xtol, stall,
                  stall_window) -> tuple | None:
    """(0, message) when an accepted step meets a convergence test, else None: scaled
    gradient, relative cost decrease, the stall over the last iterations, step length, in
    that order."""
    if sg <= gtol:
        return 0, f"converged: scaled gradient {sg:.2e} <= gtol {gtol:g}"
    if decrease <= ftol * cost:
        return 0, f"converged: relative cost decrease {decrease / cost:.1e} <= ftol"
    if stall is not None and len(history) > stall_window:
        fell = history[-1 - stall_window]["cost"] - cost
        limit = stall(cost, x) if callable(stall) else stall
        if fell < limit:
            return 0, (f"converged: the cost fell by {fell:.2g} (< {limit:.2g}) over the last "
                       f"{stall_window} iterations")
    if hnorm <= xtol * (float(np.linalg.norm(x)) + xtol):
        return 0, f"converged: step {hnorm:.2e} below xtol"
    return None


def _lm_line(it, cost, g, sg, trial: _Trial | None = None) -> str:
    """One iteration's progress line."""
    line = (f"  LM iter {it:3d}: cost {cost:.8g}  |grad| {np.max(np.abs(g)):.3e}  "
            f"scaled grad {sg:.2e}")
    if trial is None:
        return line
    return (line + f"  step {trial.step:.3e}  mu {trial.mu:.1e}"
            + (f"  ({trial.rejected} rejected)" if trial.rejected else ""))


def _lm_point(linearize, x):
    """(ok, cost, A, g, scaled gradient, max |r|) at x, A and g as numpy (meaningless where
    not ok)."""
    r, ok, A, g = linearize(x)
    cost = 0.5 * float(jnp.sum(r * r))
    A, g = np.asarray(A), np.asarray(g)
    rmax = float(np.max(np.abs(np.asarray(r)), initial=0.0))
    return ok, cost, A, g, scaled_gradient(A, g, cost), rmax


def levenberg_marquardt(
    residual: Callable, linearize: Callable, x0, *, max_iterations: int = 50,
    gtol: float = 1e-6, xtol: float = 1e-10, ftol: float = 1e-12, tau: float = 1e-3,
    time_limit: float = math.inf, stall: float | None = None, stall_window: int = 5,
    damping: str = "nielsen", project: Callable | None = None, rtol: float = 0.0,
    max_evaluations: float = math.inf, progress: Progress = print,
) -> OptimizeResult:
    """Levenberg-Marquardt on a residual vector.

    The damping is scaled as in MINPACK (Moré 1978): D = diag(d) with d_j the largest
    (J^T J)_jj seen so far, so a parameter whose sensitivity fades along the way (a drag
    coefficient driven towards 0 in log space, say) keeps the step length it had, instead of
    being given an ever longer one. ``damping="fixed"`` is the simpler rule the planner's
    braking correction uses (:meth:`auvjax.design.plan_objective.DesignObjective.settle`):
    mu / 3 after a step that lowers the cost, x 4 after one that does not, D = diag(J^T J)
    at the current point plus 1e-12 of its trace.

    Args:
        residual: ``z -> (r, ok)``: residuals (M,) and whether the simulation succeeded.
        linearize: ``z -> (r, ok, A, g)`` with A = J^T J (n, n) and g = J^T r (n,).
        x0: starting point (n,).
        max_iterations: iteration limit (each accepted step costs one linearisation).
        gtol, xtol, ftol: convergence tolerances (module docstring).
        time_limit: seconds after which no new iteration starts (status 1).
        stall: converged when the cost fell by less than this (absolute, or ``stall(cost,
            x)`` of the current cost and point) over the last ``stall_window`` iterations.
            For noise-weighted residuals the cost is half a chi-square, so 1e-3 means the fit
            is statistically at its optimum: what is left of the descent is a creep along
            directions the data barely see.
        tau: initial damping mu (relative to D = diag(J^T J)).
        damping: ``"nielsen"`` (above) or ``"fixed"``.
        project: maps each trial point into the feasible set (a box: ``np.clip``), or None.
        rtol: converged when max |r| <= rtol (an absolute tolerance on the residuals).
        max_evaluations: trial steps (residual evaluations after the start) at most.
        progress: called with one line of text per iteration (None: silent).

    Returns:
        :class:`OptimizeResult`.
    """
    t_start = time.perf_counter()
    x = np.asarray(x0, dtype=np.float64)
    point = _lm_point(linearize, x)
    if not point[0]:
        return OptimizeResult(x, math.inf, math.inf, math.inf, 0, 1, 1, False, 3,
                              "the simulation fails at the starting point", (),
                              time.perf_counter() - t_start)
    if progress:
        _, cost, _, g, sg, _ = point
        progress(_lm_line(0, cost, g, sg))
    opts = dict(max_iterations=max_iterations, gtol=gtol, xtol=xtol, ftol=ftol, rtol=rtol,
                time_limit=time_limit, stall=stall, stall_window=stall_window,
                max_evaluations=max_evaluations)
    x, (_, cost, _, g, sg, _), it, n_eval, n_jac, history, stop = _lm_iterate(
        residual, linearize, x, point, tau, t_start, progress, _Rule(damping, project, 0), **opts)
    status, message = stop or (1, f"maximum number of iterations ({max_iterations}) reached")
    gn = float(np.max(np.abs(g))) if g.size else 0.0
    return OptimizeResult(x, cost, gn, sg, it, n_eval, n_jac, status == 0, status, message,
                          tuple(history), time.perf_counter() - t_start)


def _lm_iterate(residual, linearize, x, point, tau, t_start, progress, rule, *, max_iterations,
                gtol, xtol, ftol, rtol, time_limit, stall, stall_window, max_evaluations):
    """The iterations of :func:`levenberg_marquardt` from x (``point``: its
    :func:`_lm_point`): (x, its point, iterations, evaluations, linearisations, history,
    (status, message) or None at the iteration limit)."""
    _, cost, A, g, sg, rmax = point
    n_eval, n_jac, history, it = 1, 1, [], 0
    mu, nu = tau, 2.0  # mu relative to D = diag(J^T J), which carries each parameter's scale
    d_scale = _scaling(rule.damping, A)
    stop = (0, f"converged: scaled gradient {sg:.2e} <= gtol {gtol:g}") if sg <= gtol else \
        _residual_met(rmax, rtol)
    while stop is None and it < max_iterations:
        if time.perf_counter() - t_start > time_limit:
            stop = (1, f"time limit ({time_limit:g} s) reached")
            break
        it += 1
        trial = _damped_trial(residual, x, A, g, cost, mu, nu, d_scale, xtol,
                              rule._replace(budget=max_evaluations - (n_eval - 1)))
        n_eval += trial.evaluations
        mu, nu = trial.mu, trial.nu
        if trial.x is None:
            stop = trial.stop
            if progress:
                progress(f"  LM stop: {stop[1]}")
            break
        decrease, x = cost - trial.cost, trial.x
        point = _lm_point(linearize, x)
        _, cost, A, g, sg, rmax = point
        n_jac, d_scale = n_jac + 1, _scaling(rule.damping, A, d_scale)
        history.append(dict(iteration=it, cost=cost, gradient_norm=float(np.max(np.abs(g))),
                            scaled_gradient=sg, step=trial.step, damping=mu,
                            rejected=trial.rejected))
        if progress:
            progress(_lm_line(it, cost, g, sg, trial))
        stop = _lm_converged(sg, decrease, cost, trial.step, x, history, gtol=gtol, ftol=ftol,
                             xtol=xtol, stall=stall, stall_window=stall_window)
        stop = stop or _residual_met(rmax, rtol)
    return x, point, it, n_eval, n_jac, history, stop


def _residual_met(rmax: float, rtol: float) -> tuple | None:
    """(0, message) when every residual is within rtol (> 0), else None."""
    if rtol > 0 and rmax <= rtol:
        return 0, f"converged: max |r| {rmax:.2e} <= rtol {rtol:g}"
    return None


# ---- the fit's BFGS adapter -----------------------------------------------------------------


class _BFGSHost:
    """The cost :func:`bfgs` hands :func:`minimize_bfgs`: ``value_and_grad`` at z = y / d,
    every evaluation recorded (the best point, its scaled gradient, the history) and reported
    as progress; the best point so far counts as converged when its scaled gradient is at most
    gtol (with ``A`` in the info; without it the gradient test decides)."""

    def __init__(self, value_and_grad, d, scale, gtol, progress):
        self.value_and_grad, self.d, self.scale = value_and_grad, d, scale
        self.gtol, self.progress = gtol, progress
        self.n = 0
        self.last_x = None
        self.best, self.best_z, self.best_sg = math.inf, None, math.nan
        self.evals = []  # (z, scaled gradient) per finite evaluation
        self.done = None  # the point whose scaled gradient met gtol
        self.history = []

    def __call__(self, y):
        z = np.asarray(y, dtype=np.float64) / self.d
        cost, grad, ok, info = self.value_and_grad(z)
        self.n += 1
        step = 0.0 if self.last_x is None else float(np.linalg.norm(z - self.last_x))
        self.last_x = z
        if not ok or not math.isfinite(cost) or not np.all(np.isfinite(grad)):
            if self.progress:
                self.progress(
                    f"  BFGS eval {self.n:4d}: simulation failed (cost inf), step {step:.3e}"
                )
            self.history.append(dict(evaluation=self.n, cost=math.inf, step=step))
            return math.inf, np.zeros(self.d.size), None
        sg = scaled_gradient(info["A"], grad, cost) if "A" in info else math.nan
        gnorm = float(np.max(np.abs(grad)))
        best = cost <= self.best
        if best:
            self.best, self.best_z, self.best_sg = cost, z, sg
        self.evals.append((z, sg))
        self.history.append(dict(evaluation=self.n, cost=cost, gradient_norm=gnorm,
                                 scaled_gradient=sg, step=step))
        if self.progress:
            self.progress(f"  BFGS eval {self.n:4d}: cost {cost:.8g}  |grad| {gnorm:.3e}  "
                          f"scaled grad {sg:.2e}  step {step:.3e}{' *' if best else ''}")
        stop = None
        if "A" in info:
            stop = bool(best and sg <= self.gtol)
            if stop:
                self.done = z
        return cost / self.scale, np.asarray(grad / (self.scale * self.d)), stop


def _bfgs_verdict(status_raw, f_final, sg, done, gtol, accept_scaled):
    """(status, converged, message) of :class:`OptimizeResult` from the BFGS status code."""
    if not math.isfinite(f_final):
        return 3, False, "the simulation fails at the starting point"
    if status_raw == 0 and done is not None:
        return 0, True, f"converged: scaled gradient {sg:.2e} <= gtol {gtol:g}"
    if status_raw == 0:
        return 0, True, BFGS_STATUS[0]
    if status_raw == 1:
        return 1, False, BFGS_STATUS[1]
    text = BFGS_STATUS.get(status_raw, f"status {status_raw}")
    if sg <= max(accept_scaled, gtol):
        return 0, True, f"converged: {text}, at scaled gradient {sg:.2e} <= {accept_scaled:g}"
    return 2, False, f"stopped: {text} (scaled gradient {sg:.2e})"


def bfgs(
    value_and_grad: Callable,
    x0,
    *,
    max_iterations: int = 200,
    gtol: float = 1e-8,
    scale: float = 1.0,
    precondition=None,
    line_search_iterations: int = 30,
    accept_scaled: float = 1e-5,
    progress: Progress = print,
) -> OptimizeResult:
    """BFGS (:func:`minimize_bfgs`) on a host-evaluated cost 1/2 |r|^2.

    Args:
        value_and_grad: ``z (n,) numpy -> (cost, gradient (n,), ok, info)``, cost = 1/2 |r|^2;
            ``info`` is a dict that may hold ``A`` (J^T J, for the scaled gradient). Where the
            simulation fails (not ok) the cost is +inf: the line search shrinks the step.
        x0: starting point: an array or any pytree of arrays (raveled, then unraveled).
        max_iterations: BFGS iterations.
        gtol: convergence when the scaled gradient (:func:`scaled_gradient`, needs ``A`` in
            ``info``) of the best point so far is at most this. Without ``A`` it is the test
            on the max-norm of the gradient of cost / scale (in preconditioned units).
        scale: the cost is divided by this (e.g. the number of residuals) so that gtol is
            a per-residual tolerance.
        precondition: optional d (n,) > 0: BFGS runs on y = d * x (flattened), so that with
            d_j = sqrt((J^T J)_jj) the cost has unit curvature along every axis at the start
            (BFGS starts from the identity inverse Hessian: steps far too long or too short
            where the curvatures differ by orders of magnitude).
        line_search_iterations: the line search grows its first trial step by doubling; far
            from the optimum (in preconditioned units) 10, jax's default, is too few.
        accept_scaled: when the line search stops for lack of decrease (usual at a float64
            minimum), the point counts as converged if its scaled gradient is below this.
        progress: one line of text per evaluation (None: silent).

    Returns:
        :class:`OptimizeResult` (x with x0's structure).
    """
    t_start = time.perf_counter()
    flat0, unravel = ravel_pytree(x0)
    flat0, n = np.asarray(flat0, np.float64), flat0.size
    d = np.ones(n) if precondition is None else np.asarray(precondition, np.float64).reshape(n)
    if not np.all(d > 0):
        raise ValueError("precondition must be positive")
    host = _BFGSHost(value_and_grad, d, scale, gtol, progress)
    res = minimize_bfgs(host, flat0 * d, max_iterations=max_iterations, gtol=gtol,
                        line_search_iterations=line_search_iterations)  # gtol: where no A
    x, f_final = res.x / d, res.fun * scale
    if res.status not in (0, 1) and host.best_z is not None:
        # BFGS moves its iterate even when the line search fails, to a point it may never
        # have evaluated: return the best point that was evaluated instead.
        x, f_final = host.best_z, host.best
    # Re-read the final point's diagnostics from the evaluation that produced it.
    sg = next((s for z, s in reversed(host.evals) if np.array_equal(z, x)), math.nan)
    status, converged, message = _bfgs_verdict(res.status, f_final, sg, host.done, gtol,
                                               accept_scaled)
    gn = float(np.max(np.abs(res.jac * d), initial=0.0)) * scale
    return OptimizeResult(unravel(jnp.asarray(x)), f_final, gn, sg, res.nit, res.nfev, res.njev,
                          converged, status, message, tuple(host.history),
                          time.perf_counter() - t_start)


# ---- Adam ---------------------------------------------------------------------------------


class Adam:
    """Adam (Kingma & Ba 2015; beta1 0.9, beta2 0.999, eps 1e-8) with a step that must lower
    the objective: the caller tries :meth:`trial`, then :meth:`accept` it (the step size grows
    by 1.2, up to ``lr_max``) or :meth:`refuse` it (the step size halves and the moments are
    forgotten). The state persists between calls, so that block-coordinate descent can keep
    one per block."""

    def __init__(self, a, lr, lr_max=None):
        self.a, self.lr = a, lr
        self.lr_max = lr if lr_max is None else lr_max
        self.m = jnp.zeros_like(a)
        self.v = jnp.zeros_like(a)
        self.i = 0

    def trial(self, g):
        """(the trial point, the moments it would leave)."""
        b1, b2 = 0.9, 0.999
        i = self.i + 1
        m = b1 * self.m + (1 - b1) * g
        v = b2 * self.v + (1 - b2) * g * g
        mh = m / (1 - b1 ** i)
        vh = v / (1 - b2 ** i)
        return self.a - self.lr * mh / (jnp.sqrt(vh) + 1e-8), (m, v, i)

    def accept(self, a, state) -> None:
        self.a = a
        self.m, self.v, self.i = state
        self.lr = min(self.lr * 1.2, self.lr_max)

    def refuse(self) -> None:
        self.lr *= 0.5
        # the moments too: a trial from the same point would otherwise repeat most of the
        # refused direction (0.9 of the old momentum), which may point uphill whatever the
        # step size; from fresh moments the first step is along -sign(gradient), a descent
        # direction for a small enough step
        self.m = jnp.zeros_like(self.a)
        self.v = jnp.zeros_like(self.a)
        self.i = 0
