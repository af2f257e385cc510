"""The time loop: a fixed-step rollout of any ``f(x, u, *args)`` on ``lax.scan``, and its outcome.

:func:`fixed_step_rollout` steps by any tableau of :mod:`auvjax.solvers` (RK4 by default),
keeps every k-th state (or folds them), checkpoints for reverse mode as asked, and guards the
run: after a step whose state is non-finite, diverged, or (with a pitch index) at the Euler
singularity, the state is frozen at its last good value and the :class:`Status` records the
step. It knows nothing of vehicles (:func:`auvjax.integrate.rollout` gives it the model).
:func:`status_message` and :func:`raise_for_status` are the one decoding of a :class:`Status`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from auvjax.errors import UserError
from auvjax.solvers import RK4, Implicit, Tableau, rk_step

__all__ = [
    "THETA_LIMIT_DEG",
    "OK",
    "NON_FINITE",
    "SINGULAR",
    "DIVERGED",
    "Status",
    "SimulationError",
    "status_message",
    "raise_for_status",
    "fixed_step_rollout",
]

THETA_LIMIT_DEG = 89.0  # |theta| at which T (eq. 6) is declared singular and the run stops
OK, NON_FINITE, SINGULAR = 0, 1, 2
# |state element| beyond which a run has diverged (an unstable step): no state of this model
# comes near it (Omega ~ 1e3 rad/s, positions ~ 1e3 m), and a finite but absurd state would
# otherwise pass, its derived outputs (thrust, current: squares) overflowing to inf and NaN
DIVERGED = 1e12
_REASONS = {
    NON_FINITE: "state became non-finite (or diverged past 1e12)",
    SINGULAR: "pitch reached the Euler-angle singularity (|theta| >= {limit:g} deg)",
}


class Status(NamedTuple):
    """Outcome of a rollout, per run (batch-shaped for a batch)."""

    code: jax.Array  # 0 ok, 1 non-finite, 2 Euler singularity
    step: jax.Array  # step index (1-based) after which the failure was detected; -1 if ok


class SimulationError(UserError):
    """A run that diverged or reached the Euler singularity, with the time it happened."""

    exit_code = 1

    def __init__(self, message: str, time: float, code: int):
        super().__init__(message)
        self.time = time
        self.code = code


def status_message(code: int, theta_limit_deg: float = THETA_LIMIT_DEG) -> str:
    """Why a run stopped, from its :class:`Status` code ("" for ``OK``): the words that
    :func:`auvjax.integrate.simulate`'s error, the stand's and a sweep file's ``reason`` cell
    use."""
    if code == OK:
        return ""
    return _REASONS[code].format(limit=theta_limit_deg)


def raise_for_status(status: Status, dt, theta_limit_deg: float = THETA_LIMIT_DEG,
                     what: str = "simulation") -> None:
    """Raise :class:`SimulationError` (``"<what> stopped: <reason> at t = T s"``, T the failing
    step times dt) for an unbatched run that did not finish; nothing for one that did."""
    code = int(status.code)
    if code != OK:
        t_fail = int(status.step) * dt
        msg = status_message(code, theta_limit_deg)
        raise SimulationError(f"{what} stopped: {msg} at t = {t_fail:.6g} s", t_fail, code)


def fixed_step_rollout(f, args, x0: jax.Array, u_full: jax.Array, u_half: jax.Array, dt,
                       steps_per_output: int, *, tableau: Tableau = RK4,
                       implicit: Implicit | None = None, theta_index: int | None = None,
                       theta_limit_deg: float = THETA_LIMIT_DEG, checkpoint: bool | str = True,
                       stage_loop: bool | None = None, observe=None, project=None):
    """dx/dt = f(x, u, *args) over N = len(u_half) steps of ``tableau``, every k-th state kept.

    Generic and traceable: no host checks, differentiable in every argument.

    Args:
        f: ``f(x, u, *args) -> dx/dt``, shape-polymorphic over trailing batch axes; args: its
            constant arguments (e.g. coefficients derived outside the loop).
        x0: initial state (S, *batch).
        u_full: inputs at t_i, (N + 1, n_u, ...); u_half: at t_i + dt/2, (N, n_u, ...).
        dt: step [s]; steps_per_output: k, N a multiple of k.
        tableau, implicit: the method (:func:`auvjax.solvers.rk_step`; ``implicit`` for an
            additive tableau).
        theta_index: index of the pitch angle in x, or None for no singularity check;
            theta_limit_deg: |theta| that counts as the Euler singularity.
        checkpoint: True (or ``"step"``) wraps each step in ``jax.checkpoint``: reverse mode
            then stores the carry (state, ~150 bytes) of every step and recomputes each step's
            intermediates. ``"output"`` also checkpoints each output interval (one carry
            stored per output, for one more forward pass). No effect on a forward run or
            forward-mode derivatives. False stores every intermediate and, with XLA's loop
            folding on (``auvjax.xla``), takes minutes to compile.
        stage_loop: the stages as a loop (one copy of f to compile) or unrolled. Default:
            looped for a single run (compiles in a fraction of the time, as fast with XLA's
            loop folding), unrolled for a batch (faster per variant-step). For reverse-mode
            gradients of a single run pass False; forward-mode Jacobians compile much faster
            looped (``benchmarks/README.md``, "Numbers behind the code's choices").
        observe: None, or ``(acc0, fn)`` to fold the states instead of keeping them: at every
            output ``acc, y = fn(acc, x)``, in order (x0 is not passed; start acc0 from it).
        project: None, or ``project(x, *args) -> x`` applied to every step's result: a change
            of coordinates to the same point (the MRP chart's shadow switch), never a change
            of the solution.

    Returns:
        (xs, status): xs of shape (N / k + 1, S, *batch), including x0; with ``observe``,
        ((acc, ys), status): the last acc and the ys of every output (N / k, ...).
    """
    k = int(steps_per_output)
    _check_rollout(u_full, u_half, k, checkpoint)
    if stage_loop is None:
        stage_loop = x0.ndim == 1

    def step(x, u0, uh, u1):
        return rk_step(f, x, dt, u0, uh, u1, *args, tableau=tableau, implicit=implicit,
                       stage_loop=stage_loop)

    limit = math.radians(theta_limit_deg)
    one = _guarded_step(step, args, theta_index, limit, project)
    return _scan_outputs(one, x0, u_full, u_half, k, checkpoint, observe)


def _check_rollout(u_full, u_half, k: int, checkpoint) -> None:
    """The shapes and options :func:`fixed_step_rollout` can run (static: checked at trace)."""
    n_steps = u_half.shape[0]
    if u_full.shape[0] != n_steps + 1 or u_full.shape[1:] != u_half.shape[1:]:
        raise ValueError(f"inputs at the steps' starts have shape {u_full.shape}, at their "
                         f"middles {u_half.shape}: expected (N + 1, ...) and (N, ...), the same "
                         "trailing shape")
    if n_steps % k:
        raise ValueError(f"{n_steps} steps is not a multiple of steps_per_output = {k}")
    if checkpoint not in (True, False, "step", "output"):
        raise ValueError(f"checkpoint must be True, False, 'step' or 'output', got {checkpoint!r}")


def _scan_outputs(one, x0, u_full, u_half, k: int, checkpoint, observe=None):
    """:func:`fixed_step_rollout`'s loops: k steps ``one`` (checkpointed as asked) per output,
    each output's state kept or (``observe``) folded."""
    n_steps = u_half.shape[0]
    batch = x0.shape[1:]
    if checkpoint:
        one = jax.checkpoint(one)

    def output(carry, u):
        carry, _ = jax.lax.scan(one, carry, u)
        return carry, carry[0]

    if observe is not None:
        fold = observe[1]

        def output(carry, u):  # noqa: F811  the folding form of the loop above
            inner, acc = carry
            inner, _ = jax.lax.scan(one, inner, u)
            acc, y = fold(acc, inner[0])
            return (inner, acc), y

    if checkpoint == "output":
        output = jax.checkpoint(output)

    shape_u = lambda a: a.reshape((n_steps // k, k, *a.shape[1:]))
    us = (shape_u(u_full[:-1]), shape_u(u_half), shape_u(u_full[1:]))
    init = (
        x0,
        jnp.zeros(batch, jnp.int32),
        jnp.full(batch, -1, jnp.int32),
        jnp.zeros((), jnp.int32),
    )
    if observe is not None:
        ((_, code, fail_step, _), acc), ys = jax.lax.scan(output, (init, observe[0]), us)
        return (acc, ys), Status(code, fail_step)
    (_, code, fail_step, _), xs = jax.lax.scan(output, init, us)
    return jnp.concatenate([x0[None], xs], axis=0), Status(code, fail_step)


def _guarded_step(step, args, theta_index: int | None, limit: float, project=None):
    """The scan body of :func:`fixed_step_rollout`: one step on the carry (x, code, fail_step,
    i), the state frozen at its last good value once the run fails (non-finite, or |theta| >=
    limit [rad] with a ``theta_index``), and the step recorded."""

    def one(carry, u):
        x, code, fail_step, i = carry
        x_new = step(x, *u)
        if project is not None:
            x_new = project(x_new, *args)
        new_code = jnp.where(jnp.all(jnp.abs(x_new) < DIVERGED, axis=0), OK, NON_FINITE)
        if theta_index is not None:
            singular = jnp.abs(x_new[theta_index]) >= limit
            new_code = jnp.where((new_code == OK) & singular, SINGULAR, new_code)
        fresh = (code == OK) & (new_code != OK)
        code = jnp.where(code == OK, new_code, code)
        fail_step = jnp.where(fresh, i + 1, fail_step)
        x = jnp.where((code == OK)[None], x_new, x)
        return (x, code, fail_step, i + 1), None

    return one
