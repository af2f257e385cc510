"""Bryant-angle kinematics (seed eqs. 3-8), written component by component.

Vectors are tuples of three arrays and matrices tuples of three rows, each entry an array of
any common (batch) shape: the same code serves one state (scalars) and a batch of states
(trailing axis B) without ``vmap``, which on CPU is what makes batches vectorise
(``shared/reference/performance.md``).

R maps body to inertial (NED) coordinates, v_I = R v_B (eq. 5). The seed's eq. (4) prints
R[1][2] = c(phi)s(theta)s(psi) + s(phi)c(psi); the Z-Y-X rotation its text describes, and the
orthogonal matrix, has a minus sign there (model.md). T maps body rates to Euler rates (eq. 6),
betadot = T omega_B; it is singular at theta = +-90 deg. T^-1 is not, so omega_B = T^-1 betadot
needs no division.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

Vec = tuple  # (a0, a1, a2)
Mat = tuple  # ((a00, a01, a02), (a10, ...), (a20, ...))


class Trig(NamedTuple):
    """sin and cos of the three Bryant angles."""

    sphi: jax.Array
    cphi: jax.Array
    sth: jax.Array
    cth: jax.Array
    spsi: jax.Array
    cpsi: jax.Array


def trig(phi, theta, psi) -> Trig:
    """sin/cos of the Bryant angles, evaluated once per derivative.

    For a batch (angles of shape (B,)), the trig goes through :func:`materialize`; for a single
    state the boundary costs more than the duplicated scalar trig (``benchmarks/README.md``),
    so it is left out.
    """
    a = jnp.stack(jnp.broadcast_arrays(phi, theta, psi))
    s, c = materialize(sincos, a) if a.ndim > 1 else sincos(a)
    return Trig(s[0], c[0], s[1], c[1], s[2], c[2])


# fdlibm's __kernel_sin / __kernel_cos minimax coefficients on [-pi/4, pi/4] (< 1 ulp there).
_SIN = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
        2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_COS = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
        -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)
# pi/2 split so that k * part is exact for the k of any angle this model meets (Cody-Waite).
_PIO2 = {
    8: (1.57079632673412561417e00, 6.07710050630396597660e-11, 2.02226624871116645580e-21),
    4: (1.5703125, 4.8375129699707031e-04, 7.5497899548918821e-08),
}


def sincos(x):
    """(sin x, cos x) by range reduction and two polynomials, within 2 ulp of libm.

    XLA:CPU's sin and cos inside a loop cost a large share of a batched RK4 step of this model
    (24 per step); this form costs a fraction of that (``benchmarks/README.md``).
    x = k pi/2 + r with |r| <= pi/4 (three-part pi/2, accurate to |x| ~ 1e5 rad), then
    fdlibm's kernels for sin r and cos r and the quadrant of k. Its derivative is the
    polynomials' (cos, -sin to ~1 ulp); k has zero derivative.
    """
    x = jnp.asarray(x)
    p1, p2, p3 = _PIO2[8 if x.dtype == jnp.float64 else 4]
    k = jnp.round(x * (2.0 / math.pi))
    r = ((x - k * p1) - k * p2) - k * p3
    z = r * r
    S, C = _SIN, _COS
    s = r + r * z * (S[0] + z * (S[1] + z * (S[2] + z * (S[3] + z * (S[4] + z * S[5])))))
    c = 1.0 - 0.5 * z + z * z * (
        C[0] + z * (C[1] + z * (C[2] + z * (C[3] + z * (C[4] + z * C[5]))))
    )
    q = jnp.mod(k, 4.0)
    sin = jnp.where(q == 0, s, jnp.where(q == 1, c, jnp.where(q == 2, -s, -c)))
    cos = jnp.where(q == 0, c, jnp.where(q == 1, -s, jnp.where(q == 2, -c, s)))
    return sin, cos


def materialize(fn, *args):
    """fn(*args), computed once and stored, not re-computed inside each consumer.

    XLA:CPU fuses cheap producers into every consumer kernel, and treats sin/cos as cheap
    enough to duplicate: the optimised HLO held several times the trig written (performance.md,
    ``benchmarks/README.md``). The branches of a ``lax.cond`` are a fusion boundary, so the
    results are computed once. The predicate (``probe == probe``) is true for every non-NaN
    probe and unknown to the compiler; both branches are the same function, so whichever
    runs, the value (and its jit, vmap and gradient) is exactly fn(*args).
    """
    probe = jnp.ravel(jax.tree_util.tree_leaves(args)[0])[0]
    return lax.cond(probe == probe, fn, fn, *args)


def rotation(tr: Trig) -> Mat:
    """Body-to-inertial rotation R (seed eq. 4, with the row 2 column 3 sign corrected)."""
    sphi, cphi, sth, cth, spsi, cpsi = tr
    return (
        (cth * cpsi, sphi * sth * cpsi - cphi * spsi, cphi * sth * cpsi + sphi * spsi),
        (cth * spsi, sphi * sth * spsi + cphi * cpsi, cphi * sth * spsi - sphi * cpsi),
        (-sth, sphi * cth, cphi * cth),
    )


def euler_rate_map(tr: Trig) -> Mat:
    """T with betadot = T omega_B (seed eq. 6). Singular at cos(theta) = 0."""
    sphi, cphi, sth, cth, _, _ = tr
    sec = 1.0 / cth
    tth = sth * sec
    zero = jnp.zeros_like(sphi)
    one = jnp.ones_like(sphi)
    return (
        (one, sphi * tth, cphi * tth),
        (zero, cphi, -sphi),
        (zero, sphi * sec, cphi * sec),
    )


def euler_rate_map_inv(tr: Trig) -> Mat:
    """T^-1 with omega_B = T^-1 betadot; defined at every attitude."""
    sphi, cphi, sth, cth, _, _ = tr
    zero = jnp.zeros_like(sphi)
    one = jnp.ones_like(sphi)
    return (
        (one, zero, -sth),
        (zero, cphi, sphi * cth),
        (zero, -sphi, cphi * cth),
    )


def euler_rate_map_dot(tr: Trig, betadot: Vec) -> Mat:
    """dT/dt = dT/dphi phidot + dT/dtheta thetadot, for eq. (8)."""
    sphi, cphi, sth, cth, _, _ = tr
    phid, thd, _ = betadot
    sec = 1.0 / cth
    tth = sth * sec
    sec2 = sec * sec
    zero = jnp.zeros_like(sphi * phid)
    return (
        (zero, cphi * tth * phid + sphi * sec2 * thd, -sphi * tth * phid + cphi * sec2 * thd),
        (zero, -sphi * phid, -cphi * phid),
        (
            zero,
            cphi * sec * phid + sphi * tth * sec * thd,
            -sphi * sec * phid + cphi * tth * sec * thd,
        ),
    )


def body_velocities(R: Mat, vel_I: Vec, rates: Vec, rate_map_inv: Mat | None = None):
    """The inertial-to-body velocity transform: (v_B, omega_B), v_B = R^T v_I (eq. 5) and
    omega_B = T^-1 betadot (eq. 6) with ``rate_map_inv`` = T^-1 (:func:`euler_rate_map_inv`)
    where the rate slots hold Euler rates, or the rates as they are where they are body rates
    already (None: the MRP chart's slots, or omega_B computed before)."""
    w = tuple(rates) if rate_map_inv is None else matvec(rate_map_inv, rates)
    return matTvec(R, vel_I), w


# ---- small component-wise linear algebra ---------------------------------------------------


def matvec(M: Mat, v: Vec) -> Vec:
    return tuple(M[i][0] * v[0] + M[i][1] * v[1] + M[i][2] * v[2] for i in range(3))


def matTvec(M: Mat, v: Vec) -> Vec:
    return tuple(M[0][i] * v[0] + M[1][i] * v[1] + M[2][i] * v[2] for i in range(3))


def cross(a: Vec, b: Vec) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def dot(a: Vec, b: Vec):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def add(*vs: Vec) -> Vec:
    return tuple(sum(v[i] for v in vs) for i in range(3))


def scale(s, v: Vec) -> Vec:
    return tuple(s * vi for vi in v)


def inv3(M: Mat) -> Mat:
    """Inverse of a 3x3 matrix by its adjugate (component-wise, batch-friendly)."""
    (a, b, c), (d, e, f), (g, h, i) = M
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    r = 1.0 / det
    return (
        (A * r, (c * h - b * i) * r, (b * f - c * e) * r),
        (B * r, (a * i - c * g) * r, (c * d - a * f) * r),
        (C * r, (b * g - a * h) * r, (a * e - b * d) * r),
    )


def rows(a) -> Vec:
    """A (3, *batch) array as a component tuple."""
    return (a[0], a[1], a[2])


def mat(a) -> Mat:
    """A (3, 3, *batch) array as a component tuple of rows."""
    return tuple((a[i][0], a[i][1], a[i][2]) for i in range(3))
