"""BFGS on the host: the iterates of ``jax.scipy.optimize.minimize(method="BFGS")``.

The algorithm is jax.scipy's (Nocedal & Wright 1999, Alg. 6.1, from the identity inverse
Hessian, with its strong-Wolfe line search, Alg. 3.5-3.6: the first trial step from the last
decrease, doubling, then a cubic, quadratic or bisection zoom, with its constants and limits),
written with numpy for costs evaluated on the host: a compiled simulation called once per
evaluation. Under ``jit`` such a cost needs a host callback per evaluation, and the compiled
loop buys nothing; on the host each evaluation can also say that its point is good enough (a
test the gradient alone cannot make, such as :func:`auvjax.optimize.bfgs`'s scaled gradient).
Where the cost is itself a JAX function, ``jax.scipy.optimize.minimize`` under ``jit`` is the
same algorithm compiled as a whole.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

__all__ = ["BFGS_STATUS", "BFGSResult", "minimize_bfgs"]

# BFGS status codes (those of jax.scipy.optimize's BFGS).
BFGS_STATUS = {
    0: "converged (gradient below gtol)",
    1: "maximum number of iterations reached",
    3: "line search: zoom failed (no further decrease found)",
    4: "line search: saddle point",
    5: "line search: maximum line-search iterations reached",
    -1: "undefined",
}


def _cubicmin(a, fa, fpa, b, fb, c, fc):
    """The minimiser of the cubic through (a, fa) with slope fpa, (b, fb) and (c, fc)."""
    C = fpa
    db = b - a
    dc = c - a
    denom = (db * dc) ** 2 * (db - dc)
    d1 = np.array([[dc ** 2, -db ** 2], [-dc ** 3, db ** 3]], dtype=np.float64)
    d2 = np.array([fb - fa - C * db, fc - fa - C * dc], dtype=np.float64)
    A, B = np.dot(d1, d2) / denom
    radical = B * B - 3.0 * A * C
    return a + (-B + np.sqrt(radical)) / (3.0 * A)


def _quadmin(a, fa, fpa, b, fb):
    """The minimiser of the parabola through (a, fa) with slope fpa and (b, fb)."""
    db = b - a
    B = (fb - fa - fpa * db) / (db ** 2)
    return a - fpa / (2.0 * B)


class _Point(NamedTuple):
    """One trial step of the line search: a, phi(a), phi'(a), the gradient, the stop flag."""

    a: np.float64
    phi: np.float64
    dphi: np.float64
    g: np.ndarray
    stop: bool | None


def _zoom_step(lo: _Point, hi: _Point, rec: tuple, j: int) -> np.float64:
    """The next trial of the zoom: the cubic's minimiser through lo, hi and the recent point
    when it lies well inside the bracket (not on the first trial), else the parabola's, else
    the bisection."""
    dalpha = hi.a - lo.a
    a, b = np.minimum(hi.a, lo.a), np.maximum(hi.a, lo.a)
    a_cubic = _cubicmin(lo.a, lo.phi, lo.dphi, hi.a, hi.phi, *rec)
    if j > 0 and a + 0.2 * dalpha < a_cubic < b - 0.2 * dalpha:
        return a_cubic
    a_quad = _quadmin(lo.a, lo.phi, lo.dphi, hi.a, hi.phi)
    if a + 0.1 * dalpha < a_quad < b - 0.1 * dalpha:
        return a_quad
    return (lo.a + hi.a) / 2.0


def _zoom(probe, armijo_fails, curvature_holds, lo: _Point, hi: _Point, origin: _Point):
    """Zoom (Nocedal & Wright Alg. 3.6, as jax.scipy): (the point found, or a = 1 with lo's
    values and the origin's gradient when none is; failed; evaluations). Gives up when
    hi - lo is below 1e-10 (the trial then still evaluated; jax's test, signed) or after 30
    trials."""
    rec = ((lo.a + hi.a) / 2.0, (lo.phi + hi.phi) / 2.0)
    star = origin._replace(a=np.float64(1.0), phi=lo.phi, dphi=lo.dphi)
    done = failed = False
    j = 0
    while not done and not failed:
        failed = bool(hi.a - lo.a <= 1e-10)
        p = probe(_zoom_step(lo, hi, rec, j))
        hi_to_j = armijo_fails(p.a, p.phi) or bool(p.phi >= lo.phi)
        star_to_j = curvature_holds(p.dphi) and not hi_to_j
        hi_to_lo = bool(p.dphi * (hi.a - lo.a) >= 0.0) and not hi_to_j and not star_to_j
        if hi_to_j:
            hi, rec = p, (hi.a, hi.phi)
        if star_to_j:
            done, star = True, p
        if hi_to_lo:
            hi, rec = lo, (hi.a, hi.phi)
        elif not hi_to_j and not star_to_j:
            rec = (lo.a, lo.phi)
        if not hi_to_j and not star_to_j:
            lo = p
        j += 1
        failed = failed or j >= 30
    return star, failed, j


def _line_search(probe, origin: _Point, old_old_fval, maxiter: int, c1=1e-4, c2=0.9):
    """The strong-Wolfe line search (Nocedal & Wright Alg. 3.5, as jax.scipy's): (the point,
    failed, status (0 passed, 1 zoom failed, 3 maxiter), evaluations). The first trial step
    is 1.01 x the last decrease's quadratic estimate (at most 1), then doubled. ``origin``:
    the iterate (a = 0)."""
    phi_0, dphi_0 = origin.phi, origin.dphi
    candidate = 1.01 * 2 * (phi_0 - old_old_fval) / dphi_0
    start = np.float64(1.0) if candidate > 1 else candidate

    def armijo_fails(a, phi):
        return bool(phi > phi_0 + c1 * a * dphi_0)

    def curvature_holds(dphi):
        return bool(np.abs(dphi) <= -c2 * dphi_0)

    prev = origin
    star, done, failed, i, nfev = prev, False, False, 1, 0
    while not done and i <= maxiter and not failed:
        p = probe(start if i == 1 else prev.a * 2.0)
        nfev += 1
        if armijo_fails(p.a, p.phi) or (bool(p.phi >= prev.phi) and i > 1):
            star, failed, n = _zoom(probe, armijo_fails, curvature_holds, prev, p, origin)
            done, nfev = True, nfev + n
        elif curvature_holds(p.dphi):
            star, done = p, True
        elif p.dphi >= 0.0:
            star, failed, n = _zoom(probe, armijo_fails, curvature_holds, p, prev, origin)
            done, nfev = True, nfev + n
        i += 1
        prev = p
    status = 1 if failed else 3 if i > maxiter else 0
    return star, failed or not done, status, nfev


class BFGSResult(NamedTuple):
    """Outcome of :func:`minimize_bfgs` (jax.scipy.optimize's ``OptimizeResults`` fields).

    Attributes:
        x, fun, jac: the last iterate, its cost and gradient.
        success: converged and no line-search failure.
        status: :data:`BFGS_STATUS`'s code (2 + the line search's on its failure).
        nfev, njev: evaluations (each gives the cost and the gradient); nit: iterations.
    """

    x: np.ndarray
    fun: float
    jac: np.ndarray
    success: bool
    status: int
    nfev: int
    njev: int
    nit: int


def minimize_bfgs(fun: Callable, x0, *, max_iterations: int, gtol: float = 1e-5,
                  line_search_iterations: int = 10) -> BFGSResult:
    """BFGS (Nocedal & Wright 1999, Alg. 6.1) from x0 with the identity as the first inverse
    Hessian: ``jax.scipy.optimize.minimize(method="BFGS")``'s iterates, for a cost evaluated
    on the host.

    Args:
        fun: ``x (n,) -> (cost, gradient (n,), stop)``. ``stop`` None leaves convergence to
            the gradient test; True says the point is converged (the line search then takes
            it if it lowers the cost enough, and BFGS ends there), False that it is not
            (the gradient test off). A failed evaluation returns cost +inf, which the line
            search rejects by shrinking the step.
        x0: the start (n,).
        max_iterations: iterations at most.
        gtol: converged when max |gradient| < gtol (where ``stop`` is None).
        line_search_iterations: the line search's trial steps at most (each doubling the
            last, before its zoom).

    Returns:
        :class:`BFGSResult`. On a line-search failure x is where jax's BFGS would move: a
        point it may never have evaluated (the caller keeps the best evaluated point).
    """
    with np.errstate(all="ignore"):
        return _bfgs_loop(fun, np.asarray(x0, np.float64), max_iterations, gtol,
                          line_search_iterations)


def _bfgs_loop(fun, x, max_iterations, gtol, line_search_iterations) -> BFGSResult:
    """The iterations of :func:`minimize_bfgs`."""
    d = x.size

    def converged(g, stop):
        return bool(np.max(np.abs(g), initial=0.0) < gtol) if stop is None else stop

    f, g, stop = fun(x)
    f, g = np.float64(f), np.asarray(g, np.float64)
    H, nfev, k, failed, ls_status = np.eye(d), 1, 0, False, 0
    done = converged(g, stop)
    old_old_fval = f + np.linalg.norm(g) / 2
    while not done and not failed and k < max_iterations:
        p_k = -np.dot(H, g)

        def probe(t, x=x, p_k=p_k):
            ft, gt, st = fun(x + t * p_k)
            gt = np.asarray(gt, np.float64)
            # a converged point's slope counts as 0: the curvature condition then holds
            return _Point(np.float64(t), np.float64(ft), np.float64(0.0 if st else
                                                                     np.dot(gt, p_k)), gt, st)

        origin = _Point(np.float64(0.0), f, np.dot(g, p_k), g, stop)
        star, failed, ls_status, n = _line_search(probe, origin, old_old_fval,
                                                  line_search_iterations)
        nfev += n
        s_k = star.a * p_k
        y_k = star.g - g
        rho_k = np.reciprocal(np.dot(y_k, s_k))
        w = np.eye(d) - rho_k * np.outer(s_k, y_k)
        H_new = w @ H @ w.T + rho_k * np.outer(s_k, s_k)
        H = H_new if np.isfinite(rho_k) else H
        done = converged(star.g, star.stop)
        k += 1
        old_old_fval, x, f, g, stop = f, x + s_k, star.phi, star.g, star.stop
    status = 0 if done else 1 if k == max_iterations else 2 + ls_status if failed else -1
    return BFGSResult(x, float(f), g, bool(done and not failed), int(status), nfev, nfev, k)
