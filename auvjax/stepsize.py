"""The step ``--dt auto`` chooses: the largest that meets an accuracy target on the run at hand.

The target is the error of the CG's position [m] and of the Bryant angles [rad] at any time of
the run, against the exact solution of the model (``DEFAULT_TOL``: 1 mm and 1e-4 rad). The error
of a step h is estimated by step doubling on the run itself: the run at h and at h/2, sampled
on a common grid, differ by about 15/16 of the error at h (both methods are fourth order), so
``error(h) = 16/15 max |x_h - x_(h/2)|``. Candidates are tried from the largest down, halving,
until one meets the target; one compiled probe program serves every candidate (the steps per
output and the input stride are traced).

Methods. ``imex`` (:data:`auvjax.solvers.ARK436L2SA`: explicit in the vehicle, L-stable
implicit in the thrusters' Ua, Omega) has no stability limit from the thrusters, so its step is
set by accuracy alone; it is the choice for single runs (simulate, fit), where a step of it
costs about what an RK4 step does. ``rk4`` is the cheaper step in a large batch (sweeps and
design: an IMEX batch step costs more and compiles several times longer,
``benchmarks/README.md``); its stability limit
|h lambda| <= 2.785 on the negative real axis, lambda the thrusters' fastest eigenvalue (the
motor's Omega: eq. 18 with the load torque's slope, -157 1/s at 12 V), is kept with a margin of
``RK4_MARGIN``: h <= 2.785 / (RK4_MARGIN max |lambda|) over the probed run.

A run whose target cannot be met at any step down to ``DT_FLOOR`` raises :class:`StepError`.
"""

from __future__ import annotations

import math
import numbers
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from auvjax import attitude, dynamics
from auvjax import state as st
from auvjax.errors import UserError
from auvjax.inputs import VoltageProfile
from auvjax.integrate import model_step
from auvjax.solvers import pair_jacobians

__all__ = ["DEFAULT_TOL", "DT_MAX", "DT_FLOOR", "RK4_MARGIN", "StepChoice", "StepError",
           "choose_step", "ladder", "parse_tol"]

DEFAULT_TOL = (1e-3, 1e-4)  # position [m], angles [rad]
DT_MAX = 0.05  # [s] largest step tried: inputs are read at its start, middle and end
DT_FLOOR = 2.5e-4  # [s] smallest step tried (the reference step of issue 15's measurements)
RK4_MARGIN = 1.5
RK4_STABILITY = 2.785  # RK4's stability interval on the negative real axis, |h lambda|


class StepError(UserError):
    """No step down to the floor meets the accuracy target."""


class DivergedError(StepError):
    """The run goes non-finite at every step tried: a failed run (exit status 1), not an
    option to change."""

    exit_code = 1


class StepChoice(NamedTuple):
    """The chosen step and what it was chosen on."""

    dt: float  # [s]
    method: str  # "imex" or "rk4"
    error_pos: float  # estimated largest position error over the run(s) at dt [m]
    error_ang: float  # estimated largest angle error [rad]
    tol: tuple  # (position [m], angle [rad]) target
    stable_dt: float | None  # RK4's stability limit over the run (rk4 only) [s]
    tried: tuple  # ((dt, error_pos, error_ang), ...) from the largest down
    states: np.ndarray | None = None  # the runs at dt, every output: (n_out + 1, S, B)

    def describe(self) -> str:
        text = (f"dt = {self.dt:g} s ({self.method}), chosen for an error below "
                f"{self.tol[0]:g} m and {self.tol[1]:g} rad: estimated {self.error_pos:.2g} m, "
                f"{self.error_ang:.2g} rad")
        if self.stable_dt is not None:
            text += f"; RK4 stable below {self.stable_dt:.3g} s"
        return text

    def metadata(self) -> dict[str, str]:
        return {"dt": f"{self.dt:g}", "method": self.method, "dt_choice": "auto",
                "dt_error_pos": f"{self.error_pos:.3g}", "dt_error_ang": f"{self.error_ang:.3g}",
                "dt_tol": f"{self.tol[0]:g},{self.tol[1]:g}"}


def parse_tol(text: str | None) -> tuple[float, float]:
    """``"POS[,ANG]"`` -> (position [m], angle [rad]); None gives :data:`DEFAULT_TOL`."""
    if text is None:
        return DEFAULT_TOL
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) not in (1, 2):
        raise UserError(f"--tol {text!r}: expected POSITION_M[,ANGLE_RAD], e.g. 1e-3,1e-4")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise UserError(f"--tol {text!r}: not a number") from None
    if not all(math.isfinite(v) and v > 0 for v in vals):
        raise UserError(f"--tol {text!r}: tolerances must be positive numbers")
    return (vals[0], vals[1] if len(vals) == 2 else DEFAULT_TOL[1] * vals[0] / DEFAULT_TOL[0])


def ladder(interval: float, cap: float = DT_MAX, floor: float = DT_FLOOR) -> list[float]:
    """Steps tried, largest first: interval / m for the smallest whole m with the step at most
    ``cap``, then halving down to ``floor`` (each divides ``interval``)."""
    m = max(1, math.ceil(interval / cap - 1e-9))
    out = []
    h = interval / m
    while h >= floor * (1 - 1e-9):
        out.append(h)
        h /= 2.0
    if not out:
        raise StepError(f"the interval {interval:g} s is below the smallest step {floor:g} s")
    return out


def _angle_error(chart: str, a, b, mask) -> float:
    """The largest attitude difference of two probes' poses (T, S, B) where ``mask`` (T, B):
    the angles' for the Euler chart; for MRP the rotation angle between the two attitudes
    (sigma and its shadow set are the same attitude), from |R_a - R_b|_F = 2 sqrt(2)
    sin(angle / 2)."""
    if chart == attitude.EULER:
        return float(np.max(np.abs(a - b)[:, st.ANGLES] * mask[:, None, :]))
    Ra = np.asarray(attitude.mrp_rotation(tuple(np.moveaxis(a[:, st.ANGLES], 1, 0))))
    Rb = np.asarray(attitude.mrp_rotation(tuple(np.moveaxis(b[:, st.ANGLES], 1, 0))))
    fro = np.sqrt(np.sum((Ra - Rb) ** 2, axis=(0, 1)))  # (T, B)
    ang = 2.0 * np.arcsin(np.clip(fro / (2.0 * math.sqrt(2.0)), 0.0, 1.0))
    return float(np.max(ang * mask))


def _stiffness(x, c, volts):
    """Largest |eigenvalue| of the thrusters' own 2 x 2 Jacobians (d(Uadot, Omegadot)/d(Ua,
    Omega) at the state's inflow, :func:`auvjax.dynamics.thruster_rates`), per run."""
    g = dynamics.thruster_rates(x[: st.BODY], c, volts)
    _, ((a11, a12), (a21, a22)) = pair_jacobians(g, x[st.BODY:])
    half_tr = 0.5 * (a11 + a22)
    det = a11 * a22 - a12 * a21
    disc = half_tr * half_tr - det
    root = jnp.sqrt(jnp.where(disc > 0, disc, 0.0))
    lam = jnp.where(disc > 0, jnp.abs(half_tr) + root, jnp.sqrt(jnp.abs(det)))
    return jnp.max(jnp.concatenate([jnp.zeros((1,) + x.shape[1:], x.dtype), lam]), axis=0)


def _volts_at(t, ptimes, pvolts):
    """Voltages (n, B) at time t of B profiles padded to P samples: ptimes (B, P), pvolts
    (B, P, n) (:meth:`VoltageProfile.at` of each)."""
    return jax.vmap(lambda tt, vv: VoltageProfile(tt, vv).at(t), out_axes=1)(ptimes, pvolts)


@partial(jax.jit, static_argnames=("n_out", "method"))
def _probe(vehicle, x0, ptimes, pvolts, h, k, n_out, method):
    """Runs (batch-last x0) at step h, k steps per output; returns the state at each output
    (n_out + 1, S, B), whether each run stayed finite, and the largest thruster |eigenvalue|
    met."""
    c = dynamics.coefficients(vehicle)
    one_step = model_step(method)
    step = lambda x, u0, uh, u1: one_step(x, h, u0, uh, u1, c)
    at = lambda t: _volts_at(t, ptimes, pvolts)

    def output(carry, o):
        def inner(i, carry):
            x, ok, lam = carry
            t = (o * k + i) * h
            u0, uh, u1 = at(t), at(t + 0.5 * h), at(t + h)
            lam = jnp.maximum(lam, _stiffness(x, c, u0))
            x_new = step(x, u0, uh, u1)
            if vehicle.attitude != attitude.EULER:  # the MRP chart's shadow switch
                x_new = x_new.at[st.ANGLES].set(attitude.canonical(vehicle.attitude,
                                                                   x_new[st.ANGLES]))
            good = jnp.all(jnp.isfinite(x_new), axis=0)
            return jnp.where(good[None], x_new, x), ok & good, lam

        carry = jax.lax.fori_loop(0, k, inner, carry)
        return carry, carry[0]

    batch = x0.shape[1:]
    init = (x0, jnp.ones(batch, bool), jnp.zeros(batch, x0.dtype))
    (_, ok, lam), poses = jax.lax.scan(output, init, jnp.arange(n_out))
    return jnp.concatenate([x0[None], poses]), ok, lam


def _padded(profiles, P: int | None = None):
    """Profiles padded to one length (at least P): times (B, P), volts (B, P, n)."""
    P = max([int(np.shape(p.times)[0]) for p in profiles] + [P or 0])
    ts, vs = [], []
    for p in profiles:
        t, v = np.asarray(p.times, np.float64), np.asarray(p.volts, np.float64)
        extra = P - t.size
        ts.append(np.concatenate([t, t[-1] + 1e3 * np.arange(1, extra + 1)]))
        vs.append(np.concatenate([v, np.repeat(v[-1:], extra, axis=0)]))
    return np.stack(ts), np.stack(vs)


def _check_runs(vehicle, profiles, x0s, tol, method, duration, interval) -> None:
    """One profile per run with the vehicle's voltage count, x0s (12 + 2n, runs), finite, and
    the target, method and times usable: all before any probe is compiled."""
    try:
        ok = len(tol) == 2 and all(math.isfinite(float(v)) and float(v) > 0 for v in tol)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise UserError(f"choose_step: tol must be (position [m], angle [rad]), two positive "
                        f"numbers, got {tol!r}")
    if method not in ("imex", "rk4"):
        raise UserError(f"choose_step: method must be 'imex' or 'rk4', got {method!r}")
    for name, value in (("duration", duration), ("interval", interval)):
        if not (isinstance(value, numbers.Real) and math.isfinite(value) and value > 0):
            raise UserError(f"choose_step: {name} must be a positive number of seconds, got "
                            f"{value!r}")
    n = vehicle.n_thrusters
    bad = [i for i, p in enumerate(profiles) if p.n_thrusters != n]
    if bad:
        raise UserError(f"choose_step: profile {bad[0]} gives {profiles[bad[0]].n_thrusters} "
                        f"voltages, the vehicle has {n} thrusters")
    want = (st.size(n), len(profiles))
    if np.shape(x0s) != want:
        raise UserError(f"choose_step: initial states have shape {np.shape(x0s)}, expected "
                        f"{want} (state elements, runs)")
    if not np.all(np.isfinite(np.asarray(x0s, np.float64))):
        raise UserError("choose_step: an initial state is not finite")


def choose_step(vehicle, profiles, duration: float, x0s, interval: float, *,
                tol=DEFAULT_TOL, method: str = "imex", cap: float = DT_MAX,
                floor: float = DT_FLOOR, masks=None, say=None,
                stage_profiles=None) -> StepChoice:
    """The largest step of :func:`ladder` (interval) whose estimated error meets ``tol``.

    Args:
        vehicle: the vehicle, unbatched or batch-last over the runs (one per profile).
        profiles: the runs' voltage profiles (:class:`auvjax.inputs.VoltageProfile`), one per
            run; x0s: their initial states, (12 + 2n, B).
        duration: how long to run them [s] (the longest run); interval: the output interval
            every candidate must divide (the errors are compared on its grid).
        tol: (position [m], angle [rad]); method: ``imex`` or ``rk4``.
        masks: optional (n_out + 1, B) booleans: which grid times count for each run (a
            shorter run's padding does not).
        say: progress callback (one line per candidate).
        stage_profiles: optional ``h -> profiles``: the runs' inputs as a step of h is to
            read them (for held commands, :func:`auvjax.runs.host_stage_means` sampled at
            the stage times), instead of ``profiles`` read at the stage times.

    Raises:
        StepError: no candidate down to ``floor`` meets the target.
    """
    _check_runs(vehicle, profiles, x0s, tol, method, duration, interval)
    steps = ladder(interval, cap, floor)
    n_out = max(1, math.ceil(duration / interval - 1e-9))
    dtype = jnp.asarray(vehicle.rho).dtype
    ptimes, pvolts = (jnp.asarray(a, dtype) for a in _padded(profiles))
    x0 = jnp.asarray(x0s, dtype)
    mask = np.ones((n_out + 1, x0.shape[1]), bool) if masks is None else np.asarray(masks)
    width = None if stage_profiles is None else 2 * round(n_out * interval / steps[-1]) + 3

    def run(h):
        k = round(interval / h)
        pt, pv = ptimes, pvolts
        if stage_profiles is not None:  # one padded length for all candidates: one compile
            pt, pv = (jnp.asarray(a, dtype) for a in _padded(stage_profiles(h), width))
        poses, ok, lam = _probe(vehicle, x0, pt, pv, jnp.asarray(h, dtype), k, n_out, method)
        return np.asarray(poses), np.asarray(ok), float(np.max(np.asarray(lam)))

    tried = []
    prev = run(steps[0])
    for i, h in enumerate(steps[:-1]):
        nxt = run(steps[i + 1])
        e_pos, e_ang, stable, ok = _judge(h, prev, nxt, mask, vehicle.attitude, tol, method)
        tried.append((h, e_pos, e_ang))
        if say:
            say(f"  dt {h:g} s: error {e_pos:.2g} m, {e_ang:.2g} rad"
                + ("" if stable is None else f", RK4 stable below {stable:.3g} s")
                + (" -> chosen" if ok else ""))
        if ok:
            return StepChoice(h, method, e_pos, e_ang, tuple(tol), stable, tuple(tried),
                              prev[0])
        prev = nxt
    raise _no_step(tried, steps[-1], tol)


def _judge(h, prev, nxt, mask, chart: str, tol, method: str):
    """Step doubling of the probes at h and h/2 (each (poses, finite, largest |lambda|)): the
    estimated errors at h (inf where a run went non-finite), RK4's stability limit (rk4
    only, else None) and whether h meets the target."""
    diff = np.abs(prev[0] - nxt[0]) * mask[:, None, :]
    e_pos = float(np.max(diff[:, st.POS])) * 16.0 / 15.0
    e_ang = _angle_error(chart, prev[0], nxt[0], mask) * 16.0 / 15.0
    finite = bool(np.all(prev[1]) and np.all(nxt[1]))
    if not finite:
        e_pos = e_ang = math.inf
    stable = None
    ok = finite and e_pos <= tol[0] and e_ang <= tol[1]
    if method == "rk4":
        lam = max(prev[2], nxt[2])
        stable = RK4_STABILITY / lam if lam > 0 else math.inf
        ok = ok and h * RK4_MARGIN <= stable
    return e_pos, e_ang, stable, ok


def _no_step(tried, floor: float, tol) -> StepError:
    """Why no step was chosen: the run diverges at every step (:class:`DivergedError`), or
    the target is out of reach down to the floor."""
    if not all(math.isfinite(e) for _, e, _ in tried[-2:]):
        return DivergedError(
            f"the run does not stay finite at any step down to {floor:g} s: it diverges "
            "whatever the step (look at its initial state, inputs and vehicle), so no "
            "--tol or --dt helps")
    return StepError(
        f"no step down to {floor:g} s meets the accuracy target ({tol[0]:g} m, "
        f"{tol[1]:g} rad): the last estimate at {tried[-1][0]:g} s was {tried[-1][1]:.3g} m, "
        f"{tried[-1][2]:.3g} rad; give a looser --tol or a fixed --dt"
    )
