"""Runge-Kutta methods as data: a :class:`Tableau` and the one step function it drives.

The step knows nothing of vehicles: :func:`rk_step` steps any ``f(y, u, *args) -> dy/dt`` by
an explicit tableau (:data:`RK4`, the seed's) or by an additive (IMEX) one
(:data:`ARK436L2SA`), explicit in the leading part of y and implicit in the rest, whose own
rates an :class:`Implicit` gives; each implicit stage is solved by Newton's method
(:func:`newton_pairs`). Inputs u are given at the
step's start, middle and end (``u0, uh, u1``: the stage inputs of :mod:`auvjax.runs`); a stage
at another time c reads them linearly (:func:`input_at`).

A tableau is checked when it is made: its rows sum to c and its weights meet the classical
order conditions up to its order (and, for an additive pair, the coupling conditions), so a
mistyped coefficient fails at import, not as a slowly wrong run.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Tableau",
    "Implicit",
    "RK4",
    "ARK436L2SA",
    "METHODS",
    "order_residuals",
    "coupling_residuals",
    "input_at",
    "pair_jacobians",
    "newton_pairs",
    "rk_step",
]

ORDER_TOL = 1e-10  # the coefficients are rationals rounded to doubles: residuals ~1e-16


def order_residuals(a, b, c, order: int = 4) -> list[float]:
    """Residuals of the classical (Butcher) order conditions up to ``order`` (at most 4) of
    one tableau (a (s, s), b (s,), c (s,)): zero for a method of that order."""
    a, b, c = (np.asarray(v, np.float64) for v in (a, b, c))
    conditions = [
        (1, b.sum() - 1),
        (2, b @ c - 1 / 2),
        (3, b @ c**2 - 1 / 3), (3, b @ (a @ c) - 1 / 6),
        (4, b @ c**3 - 1 / 4), (4, b @ (c * (a @ c)) - 1 / 8), (4, b @ (a @ c**2) - 1 / 12),
        (4, b @ (a @ (a @ c)) - 1 / 24),
    ]
    if order > 4:
        raise ValueError(f"order conditions are written up to order 4, not {order}")
    return [float(r) for p, r in conditions if p <= order]


def coupling_residuals(a_explicit, a_implicit, b, c) -> list[float]:
    """Residuals of an additive pair's coupling conditions at orders 3 and 4 (every mix of its
    two matrices X, Y; shared b and c): zero for a pair of order 4 as a whole."""
    b, c = np.asarray(b, np.float64), np.asarray(c, np.float64)
    out = []
    mats = (np.asarray(a_explicit, np.float64), np.asarray(a_implicit, np.float64))
    for X, Y in itertools.product(mats, repeat=2):
        out += [b @ (X @ c) - 1 / 6, b @ (X @ (Y @ c)) - 1 / 24, b @ (c * (X @ c)) - 1 / 8,
                b @ (X @ c**2) - 1 / 12]
    return [float(r) for r in out]


@dataclass(frozen=True)
class Tableau:
    """A Runge-Kutta method's coefficients (Butcher tableau), checked when made.

    Attributes:
        name: what it is called (``"rk4"``).
        c: stage times as fractions of the step (s,).
        b: weights (s,).
        a: the explicit part, strictly lower triangular, s rows of s.
        order: the order its coefficients are checked to.
        a_implicit: None for an explicit method; for an additive (IMEX) pair the implicit
            part, lower triangular with a zero first diagonal entry (an ESDIRK's explicit
            first stage), sharing b and c.

    Raises:
        ValueError: shapes that do not fit, rows that do not sum to c, a non-zero entry on
            or above the explicit part's diagonal (or above the implicit part's), or an order
            (or coupling) condition missed by more than :data:`ORDER_TOL`.
    """

    name: str
    c: tuple
    b: tuple
    a: tuple
    order: int
    a_implicit: tuple | None = None

    def __post_init__(self):
        s = len(self.c)
        parts = [("a", self.a, 0)] + ([] if self.a_implicit is None else
                                      [("a_implicit", self.a_implicit, 1)])
        if len(self.b) != s:
            raise ValueError(f"{self.name}: {len(self.b)} weights for {s} stages")
        for label, A, diagonal in parts:
            A = np.asarray(A, np.float64)
            if A.shape != (s, s):
                raise ValueError(f"{self.name}: {label} has shape {A.shape}, expected ({s}, {s})")
            if np.any(np.triu(A, diagonal)) or (diagonal and A[0, 0]):
                raise ValueError(f"{self.name}: {label} has a non-zero entry where the step "
                                 "cannot use one (on or above the diagonal it may not have)")
            if not np.allclose(A.sum(1), self.c, atol=ORDER_TOL, rtol=0):
                raise ValueError(f"{self.name}: the rows of {label} do not sum to c")
            worst = max(map(abs, order_residuals(A, self.b, self.c, self.order)))
            if worst > ORDER_TOL:
                raise ValueError(f"{self.name}: {label} misses an order-{self.order} condition "
                                 f"by {worst:.3g}")
        if self.a_implicit is not None and self.order >= 3:
            worst = max(map(abs, coupling_residuals(self.a, self.a_implicit, self.b, self.c)))
            if worst > ORDER_TOL:
                raise ValueError(f"{self.name}: a coupling condition is missed by {worst:.3g}")

    @property
    def stages(self) -> int:
        return len(self.c)

    @property
    def one_back(self) -> bool:
        """Explicit, each stage reading only the one before it (a_ij = 0 for j != i - 1), as
        RK4's: a loop over the stages need carry only that stage's rates."""
        return self.a_implicit is None and all(
            a == 0.0 for i, r in enumerate(self.a) for j, a in enumerate(r) if j != i - 1)


# The classic fourth-order Runge-Kutta method (Kutta 1901), the seed's.
RK4 = Tableau(
    name="rk4",
    c=(0.0, 0.5, 0.5, 1.0),
    b=(1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0),
    a=((0.0, 0.0, 0.0, 0.0), (0.5, 0.0, 0.0, 0.0), (0.0, 0.5, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0)),
    order=4,
)

# ARK4(3)6L[2]SA (Kennedy & Carpenter 2003, Appl. Numer. Math. 44, tables 5 and 6): a fourth-
# order additive Runge-Kutta pair, explicit (ERK) for the vehicle, an L-stable, stiffly accurate
# ESDIRK (diagonal 1/4) for the thruster states; both share c and b.
_ARK_B = (82889.0 / 524892.0, 0.0, 15625.0 / 83664.0, 69875.0 / 102672.0, -2260.0 / 8211.0,
          0.25)
ARK436L2SA = Tableau(
    name="imex",
    c=(0.0, 1.0 / 2.0, 83.0 / 250.0, 31.0 / 50.0, 17.0 / 20.0, 1.0),
    b=_ARK_B,
    a=(
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        (0.5, 0.0, 0.0, 0.0, 0.0, 0.0),
        (13861.0 / 62500.0, 6889.0 / 62500.0, 0.0, 0.0, 0.0, 0.0),
        (-116923316275.0 / 2393684061468.0, -2731218467317.0 / 15368042101831.0,
         9408046702089.0 / 11113171139209.0, 0.0, 0.0, 0.0),
        (-451086348788.0 / 2902428689909.0, -2682348792572.0 / 7519795681897.0,
         12662868775082.0 / 11960479115383.0, 3355817975965.0 / 11060851509271.0, 0.0, 0.0),
        (647845179188.0 / 3216320057751.0, 73281519250.0 / 8382639484533.0,
         552539513391.0 / 3454668386233.0, 3354512671639.0 / 8306763924573.0,
         4040.0 / 17871.0, 0.0),
    ),
    order=4,
    a_implicit=(
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        (0.25, 0.25, 0.0, 0.0, 0.0, 0.0),
        (8611.0 / 62500.0, -1743.0 / 31250.0, 0.25, 0.0, 0.0, 0.0),
        (5012029.0 / 34652500.0, -654441.0 / 2922500.0, 174375.0 / 388108.0, 0.25, 0.0, 0.0),
        (15267082809.0 / 155376265600.0, -71443401.0 / 120774400.0, 730878875.0 / 902184768.0,
         2285395.0 / 8070912.0, 0.25, 0.0),
        _ARK_B,  # stiffly accurate: the last stage is the step's end
    ),
)

METHODS = {t.name: t for t in (RK4, ARK436L2SA)}  # the ``method`` names of a run


class Implicit(NamedTuple):
    """The implicit part of a system stepped by an additive tableau: y = (y_E, z), z implicit.

    Attributes:
        rates: ``rates(y_E, u, *args) -> g``, g(z) = dz/dt at y_E (what does not depend on z
            computed once per stage), z made of independent pairs (z[2k], z[2k + 1]) whose
            rates depend on their own pair only (the thrusters' Ua, Omega): the Newton solve
            is pair by pair (:func:`newton_pairs`).
        n_explicit: how many leading elements of y are y_E.
        iterations: Newton steps per implicit stage.
    """

    rates: Callable
    n_explicit: int
    iterations: int = 2


def input_at(c, u0, uh, u1):
    """Input at the fraction c of a step, linear between its start, middle and end values (exact
    for a piecewise-linear profile whose breakpoints fall on them)."""
    lo = u0 + (2.0 * c) * (uh - u0)
    hi = uh + (2.0 * c - 1.0) * (u1 - uh)
    return jnp.where(c <= 0.5, lo, hi)


def pair_jacobians(g, z):
    """g(z) and the 2 x 2 Jacobian blocks of g over z (2m, *batch) made of independent pairs
    (see :class:`Implicit`): ((g1, g2), ((a11, a12), (a21, a22))), each (m, *batch), g1 and a1j
    the pairs' first components' (two forward-mode products for all pairs at once)."""
    Ua, Om = z[0::2], z[1::2]
    one, nil = jnp.ones_like(Ua), jnp.zeros_like(Ua)

    def pairs(Ua, Om):
        r = g(jnp.stack([Ua, Om], axis=1).reshape(z.shape))
        return r[0::2], r[1::2]

    (g1, g2), (a11, a21) = jax.jvp(pairs, (Ua, Om), (one, nil))
    _, (a12, a22) = jax.jvp(pairs, (Ua, Om), (nil, one))
    return (g1, g2), ((a11, a12), (a21, a22))


def newton_pairs(g, base, hg, z0, iterations: int):
    """z solving z = base + hg g(z) by ``iterations`` Newton steps from z0, for z (2m, *batch)
    made of independent pairs (see :class:`Implicit`): each pair a 2 x 2 system with its
    exact Jacobian (:func:`pair_jacobians`), differentiable as written. hg = 0 returns
    z = base."""
    b1, b2 = base[0::2], base[1::2]
    z = z0
    for _ in range(iterations):
        Ua, Om = z[0::2], z[1::2]
        (g1, g2), ((a11, a12), (a21, a22)) = pair_jacobians(g, z)
        r1, r2 = Ua - b1 - hg * g1, Om - b2 - hg * g2
        j11, j12, j21, j22 = 1.0 - hg * a11, -hg * a12, -hg * a21, 1.0 - hg * a22
        det = j11 * j22 - j12 * j21
        det = jnp.where(jnp.abs(det) > 1e-12, det, 1e-12)
        Ua = Ua - (j22 * r1 - j12 * r2) / det
        Om = Om - (j11 * r2 - j21 * r1) / det
        z = jnp.stack([Ua, Om], axis=1).reshape(z0.shape)
    return z


def rk_step(f, y, dt, u0, uh, u1, *args, tableau: Tableau = RK4, implicit: Implicit | None = None,
            stage_loop: bool = False):
    """One step of a Runge-Kutta ``tableau``: y_i = y + dt sum_j a_ij k_j, k_i = f(y_i, u(c_i)),
    y_next = y + dt sum_j b_j k_j.

    For an additive tableau (``implicit`` given) the stage values of y_E come from ``a``, those
    of z from z_i = base_i + dt a^I_ii g(z_i), base_i = z + dt sum_(j<i) a^I_ij k_j, solved by
    :func:`newton_pairs` (g: ``implicit.rates``); the implicit rates enter as (z_i - base_i) /
    (dt a^I_ii) (no amplified Newton residual); both parts end with the shared b (for a
    stiffly accurate pair, the implicit part's last stage).

    Args:
        f: ``f(y, u, *args) -> dy/dt`` (the whole state).
        y: state at the start of the step (S, *batch).
        dt: step [s].
        u0, uh, u1: inputs at the start, middle and end of the step.
        tableau: the method (default :data:`RK4`).
        implicit: the implicit part (additive tableaux only).
        stage_loop: the stages as a ``fori_loop`` (one copy of f to compile: most of what XLA
            compiles once derivatives carry tangents or cotangents through it, a fit's
            Jacobian 25.9 s -> 4.1 s) rather than unrolled at trace time (the coefficients as
            Python numbers, zero terms skipped, no stage buffers: a batch's step costs a
            fraction of the looped form's). The same method; the sums' order differs (rounding
            level).
    """
    if (tableau.a_implicit is not None) != (implicit is not None):
        raise ValueError(f"tableau {tableau.name!r} "
                         + ("needs" if implicit is None else "takes no") + " implicit part")
    E = y.shape[0] if implicit is None else implicit.n_explicit
    stage = _stage_function(f, implicit, y, dt, u0, uh, u1, args, tableau, E)
    if stage_loop:
        return _looped(stage, y, dt, tableau, E)
    Ks = ([], [])
    z = y[E:]
    for i in range(tableau.stages):
        k_e, k_i, z = stage(i, Ks, z)
        Ks[0].append(k_e)
        Ks[1].append(k_i)
    return _end(y, dt, tableau.b, Ks, E)


def _combine(y0, dt, row, ks):
    """y0 + dt sum_j row_j ks_j: over lists with the row's zeros skipped (unrolled), over
    stage buffers (s, ...) with a traced row (looped), or (a loop of a ``one_back`` tableau)
    the previous stage's rates alone with row its coefficient."""
    if not isinstance(ks, list) and ks.ndim == y0.ndim:
        return y0 + (row * dt) * ks
    if isinstance(ks, list):
        terms = [a * k for a, k in zip(row, ks, strict=False) if a != 0.0]
        return y0 + dt * sum(terms[1:], terms[0]) if terms else y0
    return y0 + dt * jnp.sum(row.reshape((-1,) + (1,) * (ks.ndim - 1)) * ks, axis=0)


def _stage_function(f, implicit, y, dt, u0, uh, u1, args, tableau: Tableau, E: int):
    """``stage(i, Ks, z_prev) -> (k_E, k_I, z)``: stage i's rates from the earlier ones (Ks: the
    explicit and implicit parts' lists, unrolled with a Python i, or buffers with a traced i)
    and the implicit stage value z (z_prev the Newton guess; y's own empty tail for an
    explicit tableau)."""
    ye, yi = y[:E], y[E:]
    dtype = y.dtype
    # each stage's input, made once (no interpolation at the start, middle and end); a loop
    # reads them from one stacked buffer
    us = [{0.0: u0, 0.5: uh, 1.0: u1}.get(c) for c in tableau.c]
    us = [input_at(c, u0, uh, u1) if u is None else u for c, u in zip(tableau.c, us, strict=True)]
    stacked = jnp.stack(jnp.broadcast_arrays(*us))

    sub = jnp.asarray([0.0] + [tableau.a[i][i - 1] for i in range(1, tableau.stages)], dtype)

    def row(i, A):
        if isinstance(i, int):
            return A[i]
        return sub[i] if tableau.one_back else jnp.asarray(A, dtype)[i]

    def stage(i, Ks, z_prev):
        u = us[i] if isinstance(i, int) else stacked[i]
        y_i = _combine(ye, dt, row(i, tableau.a), Ks[0])
        if implicit is None:
            return f(y_i, u, *args), yi, yi
        base = _combine(yi, dt, row(i, tableau.a_implicit), Ks[1])
        if isinstance(i, int) and i == 0:  # the explicit first stage: z = y's own
            k = f(jnp.concatenate([y_i, base]), u, *args)
            return k[:E], k[E:], base
        hg = dt * row(i, tableau.a_implicit)[i]
        g = implicit.rates(y_i, u, *args)
        z = newton_pairs(g, base, hg, z_prev, implicit.iterations)  # hg = 0 (stage 0): z = base
        k = f(jnp.concatenate([y_i, z]), u, *args)
        k_i = (z - base) / hg if isinstance(i, int) else jnp.where(
            hg > 0, (z - base) / jnp.where(hg > 0, hg, 1.0), k[E:])
        return k[:E], k_i, z

    return stage


def _looped(stage, y, dt, tableau: Tableau, E: int):
    """The stages of :func:`rk_step` as a ``fori_loop`` over stage buffers; for a ``one_back``
    tableau over the previous stage's rates and the weighted sum alone (RK4: three kernels
    fewer a stage in a loop that is overhead-bound)."""
    s, bshape = tableau.stages, y.shape[1:]
    b = jnp.asarray(tableau.b, y.dtype)
    if tableau.one_back:
        def body(i, carry):
            acc, k_prev = carry
            k, _, _ = stage(i, (k_prev, None), None)
            return acc + b[i] * k, k

        zero = jnp.zeros_like(y)
        acc, _ = jax.lax.fori_loop(0, s, body, (zero, zero))
        return y + dt * acc

    def body(i, carry):  # noqa: F811  the general form of the loop above
        Ke, Ki, z_prev = carry
        k_e, k_i, z = stage(i, (Ke, Ki), z_prev)
        return Ke.at[i].set(k_e), Ki.at[i].set(k_i), z

    init = (jnp.zeros((s, E) + bshape, y.dtype), jnp.zeros((s, y.shape[0] - E) + bshape, y.dtype),
            y[E:])
    Ke, Ki, _ = jax.lax.fori_loop(0, s, body, init)
    return _end(y, dt, b, (Ke, Ki), E)


def _end(y, dt, b, Ks, E: int):
    """The step's end y + dt sum_j b_j k_j, both parts (b shared)."""
    ye = _combine(y[:E], dt, b, Ks[0])
    if E == y.shape[0]:
        return ye
    return jnp.concatenate([ye, _combine(y[E:], dt, b, Ks[1])])
